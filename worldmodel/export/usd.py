"""USD (``.usda`` text, ``.usd`` / ``.usdc`` binary), written with Pixar's ``usd-core``.

Stage metadata: ``metersPerUnit = 1``, ``upAxis = "Z"`` (the scan's frame), default prim
``/World``. Under it one ``Xform`` per primitive (``/World/{type}_{id}``) and one geometric
prim per solid, posed by translate / orient / scale ops: ``Cube`` (size 2, scaled to the
half sizes), ``Sphere``, ``Cylinder`` (axis Z), ellipsoids as a unit ``Sphere`` scaled to its
semi-axes, and ``Mesh`` for plane slabs, convex hulls, cone frusta, quadric patch slabs and
the large box a half-space becomes. Every solid has ``UsdPhysics.CollisionAPI``; meshes
also ``MeshCollisionAPI`` with ``convexHull`` approximation (``none``, the triangles, for a
quadric patch), and a ``displayColor``. Opened by ``Usd.Stage.Open``.

``usd-core`` is an optional dependency: ``pip install 'worldmodel[export]'``.
"""

from __future__ import annotations

import numpy as np

from ..optional import require
from .solids import Solid, quat_wxyz_from_matrix, scene_bounds, solid_mesh


def _pxr():
    require("pxr.Usd", extra="export", feature="USD export (usd-core)")
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt

    return Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt


def _pose(xf, rotation: np.ndarray, translation: np.ndarray, scale=None) -> None:
    Gf, _, _, UsdGeom, _, _ = _pxr()
    double = UsdGeom.XformOp.PrecisionDouble
    xf.AddTranslateOp(precision=double).Set(Gf.Vec3d(*map(float, translation)))
    w, x, y, z = quat_wxyz_from_matrix(rotation)
    xf.AddOrientOp(precision=double).Set(Gf.Quatd(float(w), Gf.Vec3d(float(x), float(y), float(z))))
    if scale is not None:
        xf.AddScaleOp(precision=double).Set(Gf.Vec3d(*map(float, scale)))


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (USD); return the number of geometric prims."""
    Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt = _pxr()
    stage = Usd.Stage.CreateNew(str(out.main))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    stage.GetRootLayer().documentation = "worldmodel export: the collision solids of a world model; metres, Z up"
    bounds = scene_bounds(solids)
    count = 0
    for s in solids:
        parent = f"/World/{s.primitive_name}"
        if not stage.GetPrimAtPath(parent):
            UsdGeom.Xform.Define(stage, parent)
        path = f"{parent}/{s.name}"
        p = s.params
        mesh_api = None
        if s.kind == "box":
            g = UsdGeom.Cube.Define(stage, path)
            g.CreateSizeAttr(2.0)
            _pose(g, s.rotation, s.translation, p["half"])
            g.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
        elif s.kind == "sphere":
            g = UsdGeom.Sphere.Define(stage, path)
            r = float(p["radius"])
            g.CreateRadiusAttr(r)
            g.CreateExtentAttr([(-r, -r, -r), (r, r, r)])
            _pose(g, s.rotation, s.translation)
        elif s.kind == "ellipsoid":
            g = UsdGeom.Sphere.Define(stage, path)
            g.CreateRadiusAttr(1.0)
            g.CreateExtentAttr([(-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)])
            _pose(g, s.rotation, s.translation, p["radii"])
        elif s.kind == "cylinder":
            g = UsdGeom.Cylinder.Define(stage, path)
            r, h = float(p["radius"]), float(2 * p["half_height"])
            g.CreateRadiusAttr(r)
            g.CreateHeightAttr(h)
            g.CreateAxisAttr(UsdGeom.Tokens.z)
            g.CreateExtentAttr([(-r, -r, -h / 2), (r, r, h / 2)])
            _pose(g, s.rotation, s.translation)
        else:
            v, f = solid_mesh(s, bounds)
            g = UsdGeom.Mesh.Define(stage, path)
            g.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(v, dtype=np.float32)))
            g.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, dtype=np.int32)))
            g.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(f, dtype=np.int32).ravel()))
            g.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            lo, hi = np.min(v, axis=0), np.max(v, axis=0)
            g.CreateExtentAttr([tuple(map(float, lo)), tuple(map(float, hi))])
            if s.kind == "halfspace":
                _pose(g, np.eye(3), np.zeros(3))
            else:
                _pose(g, s.rotation, s.translation)
            mesh_api = UsdPhysics.MeshCollisionAPI.Apply(g.GetPrim())
            mesh_api.CreateApproximationAttr(UsdPhysics.Tokens.none if s.kind == "patch"
                                             else UsdPhysics.Tokens.convexHull)
        UsdPhysics.CollisionAPI.Apply(g.GetPrim())
        g.CreateDisplayColorAttr([Gf.Vec3f(*map(float, s.color[:3]))])
        g.CreateDisplayOpacityAttr([float(s.color[3])])
        count += 1
    stage.GetRootLayer().Save()
    return count
