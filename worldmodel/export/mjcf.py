"""MJCF (MuJoCo): a static world of geoms, one body per primitive under the worldbody.

``<compiler angle="radian"/>``; sizes are MuJoCo's half-sizes (box half edges, cylinder
radius and half length, ellipsoid semi-axes); orientations are quaternions ``w x y z``.
Boxes, spheres, cylinders and ellipsoids are native; a half-space is a ``plane`` geom
(MuJoCo collides a plane as the half-space below it). Every other solid is a mesh asset with
its vertices inline: plane slabs, convex hulls and cone frusta are convex already; a quadric
patch is split into one convex prism per triangle, because MuJoCo collides a mesh as its
convex hull. Bodies are static (no joints), so nothing moves when simulated. Mesh
inertia is ``shell`` (MuJoCo >= 3.2), so thin slabs compile whatever their volume.
Loaded by ``mujoco.MjModel.from_xml_path``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ..primitives import orthonormal_frame
from ._xml import rgba, sub, write_xml
from .solids import Solid, fmt, patch_convex_pieces, quat_wxyz_from_matrix


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (MJCF); return the number of geoms."""
    root = ET.Element("mujoco", model="worldmodel")
    sub(root, "compiler", angle="radian", autolimits="true")
    # A mesh's inertia is not needed (the world is static); "shell" accepts thin slabs.
    default = sub(root, "default")
    sub(default, "mesh", inertia="shell")
    asset = sub(root, "asset")
    world = sub(root, "worldbody")
    bodies: dict[str, ET.Element] = {}
    count = 0
    for s in solids:
        body = bodies.get(s.primitive_name)
        if body is None:
            body = bodies[s.primitive_name] = sub(world, "body", name=s.primitive_name)
        common = {"rgba": rgba(s)}
        pose = {"pos": fmt(s.translation), "quat": fmt(quat_wxyz_from_matrix(s.rotation))}
        p = s.params
        if s.kind == "box":
            sub(body, "geom", name=s.name, type="box", size=fmt(p["half"]), **pose, **common)
        elif s.kind == "sphere":
            sub(body, "geom", name=s.name, type="sphere", size=fmt(p["radius"]), pos=pose["pos"], **common)
        elif s.kind == "cylinder":
            sub(body, "geom", name=s.name, type="cylinder", size=fmt([p["radius"], p["half_height"]]),
                **pose, **common)
        elif s.kind == "ellipsoid":
            sub(body, "geom", name=s.name, type="ellipsoid", size=fmt(p["radii"]), **pose, **common)
        elif s.kind == "halfspace":
            n = p["normal"] / np.linalg.norm(p["normal"])
            # the plane's z axis is its normal; size 0 0 spacing: infinite, drawn with a grid
            sub(body, "geom", name=s.name, type="plane", size="0 0 0.1", pos=fmt(n * p["offset"]),
                quat=fmt(quat_wxyz_from_matrix(orthonormal_frame(n))), **common)
        elif s.kind == "convex":
            sub(asset, "mesh", name=s.name, vertex=fmt(p["vertices"]), face=" ".join(str(int(i)) for i in np.ravel(p["faces"])))
            sub(body, "geom", name=s.name, type="mesh", mesh=s.name, **pose, **common)
        elif s.kind == "patch":
            for k, verts in enumerate(patch_convex_pieces(s)):
                name = f"{s.name}_{k}"
                sub(asset, "mesh", name=name, vertex=fmt(verts))
                sub(body, "geom", name=name, type="mesh", mesh=name, **pose, **common)
                count += 1
            continue
        else:  # pragma: no cover - export_solids makes only the kinds above
            raise ValueError(f"unknown solid kind {s.kind!r}")
        count += 1
    write_xml(root, out.main, "worldmodel export: static geoms; units metres, radians; quaternions w x y z")
    return count
