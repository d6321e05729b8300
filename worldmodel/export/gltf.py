"""glTF 2.0 (``.glb`` binary, or ``.gltf`` with its buffer embedded): the model for display.

Units are metres. glTF is +Y up, the scan's frame is whatever the scanner had (Z up for the
simulated scenes): the root ``worldmodel`` holds one node, ``scan_frame``, whose matrix turns
the scan's +Z into glTF's +Y (a -90 degree turn about X), so coordinates below it are the
model's own. Under it: one node per primitive, named ``{type}_{id}``, and under that one
mesh node per solid (``{type}_{id}_{k}``), each a closed triangle mesh with a PBR colour by
primitive type (residual obstacles grey). Smooth shapes are circumscribed polytopes
(:func:`~worldmodel.export.solids.solid_mesh`); a half-space is a large box behind its plane.
"""

from __future__ import annotations

import numpy as np

from .solids import Solid, scene_bounds, solid_mesh

# scan frame (Z up) -> glTF (Y up): (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
ROOT = "worldmodel"
SCAN_FRAME = "scan_frame"


def build_scene(solids: list[Solid]):
    """The ``trimesh.Scene`` that is written (root, scan frame, primitive and solid nodes)."""
    import trimesh
    from trimesh.visual.material import PBRMaterial

    scene = trimesh.Scene(base_frame=ROOT)
    scene.graph.update(frame_from=ROOT, frame_to=SCAN_FRAME, matrix=Z_UP_TO_Y_UP)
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

    scene = build_scene(solids)
    if out.target.suffix.lower() == ".gltf":
        files = export_gltf(scene, embed_buffers=True)
        out.main.write_bytes(files["model.gltf"])
    else:
        out.main.write_bytes(export_glb(scene))
    return len(solids)
