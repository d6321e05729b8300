"""glTF 2.0 (``.glb`` binary, or ``.gltf`` with its buffer embedded): the model for display.

Units are metres. glTF is +Y up, the scan's frame is whatever the scanner had (Z up for the
simulated scenes, a camera's frame for the mug): the root ``worldmodel`` holds one node,
``scan_frame``, whose matrix turns the scan's up direction (``--up``, default +Z) onto glTF's
+Y (for +Z a -90 degree turn about X), so coordinates below it are the model's own. Under
it: one node per primitive, named ``{type}_{id}``, and under that one mesh node per solid
(``{type}_{id}_{k}``), each a closed triangle mesh with a PBR colour by
primitive type (residual obstacles grey). Smooth shapes are circumscribed polytopes
(:func:`~worldmodel.export.solids.solid_mesh`); a half-space is a large box behind its plane.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .solids import Solid, scene_bounds, solid_mesh

# scan frame (Z up) -> glTF (Y up): (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
ROOT = "worldmodel"
SCAN_FRAME = "scan_frame"


def up_to_y(up: np.ndarray) -> np.ndarray:
    """(4, 4) rotation taking the unit vector ``up`` to +Y: the shortest turn of ``up`` onto
    +Z, then :data:`Z_UP_TO_Y_UP` (so +Z up gives exactly that matrix)."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    c = float(u @ z)
    if c < -1 + 1e-12:  # upside down: half a turn about X
        q = np.diag([1.0, -1.0, -1.0])
    else:
        v = np.cross(u, z)
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        q = np.eye(3) + k + k @ k / (1 + c)  # Rodrigues, rotating u onto z
    m = np.eye(4)
    m[:3, :3] = q
    return Z_UP_TO_Y_UP @ m


def build_scene(solids: list[Solid], up: Sequence[float] = (0.0, 0.0, 1.0)):
    """The ``trimesh.Scene`` that is written (root, scan frame, primitive and solid nodes)."""
    import trimesh
    from trimesh.visual.material import PBRMaterial

    scene = trimesh.Scene(base_frame=ROOT)
    scene.graph.update(frame_from=ROOT, frame_to=SCAN_FRAME, matrix=up_to_y(up))
    bounds = scene_bounds(solids)
    materials: dict[tuple, PBRMaterial] = {}
    added: set[str] = set()
    for s in solids:
        if s.primitive_name not in added:
            scene.graph.update(frame_from=SCAN_FRAME, frame_to=s.primitive_name, matrix=np.eye(4))
            added.add(s.primitive_name)
        v, f = solid_mesh(s, bounds)
        transform = np.eye(4) if s.kind == "halfspace" else s.transform
        key = (s.source, s.primitive_type)
        if key not in materials:
            name = "residual" if s.source == "residual" else s.primitive_type
            materials[key] = PBRMaterial(name=name, baseColorFactor=np.asarray(s.color, dtype=np.float64),
                                         metallicFactor=0.0, roughnessFactor=0.8)
        mesh = trimesh.Trimesh(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64), process=False,
                               visual=trimesh.visual.TextureVisuals(material=materials[key]))
        scene.add_geometry(mesh, node_name=s.name, geom_name=s.name, parent_node_name=s.primitive_name,
                           transform=transform)
    return scene


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (.glb, or .gltf with embedded buffers); return the number of mesh nodes."""
    from trimesh.exchange.gltf import export_glb, export_gltf

    scene = build_scene(solids, out.up)
    if out.target.suffix.lower() == ".gltf":
        files = export_gltf(scene, embed_buffers=True)
        out.main.write_bytes(files["model.gltf"])
    else:
        out.main.write_bytes(export_glb(scene))
    return len(solids)
