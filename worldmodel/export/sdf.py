"""SDFormat 1.9: a world holding one static model, a link per primitive, a collision per solid.

Version 1.9 (libsdformat 12, Gazebo Fortress; later Gazebo releases read it too) has every
shape used here: ``box`` (full sizes), ``sphere``, ``cylinder`` (along z, centred),
``ellipsoid`` (``radii``, since 1.8) and ``mesh``. Plane slabs, convex hulls and cone frusta
are convex binary STL files in ``<stem>_meshes/`` (relative URIs); a half-space is a large
box behind its plane; a quadric patch is its closed slab mesh. Poses are ``x y z roll pitch
yaw`` (fixed axes, radians), relative to the link, whose pose is the identity.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ._xml import sub, write_stl, write_xml
from .solids import Solid, fmt, halfspace_box, rpy_from_matrix, scene_bounds, solid_mesh

SDF_VERSION = "1.9"


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (SDF) and its mesh folder; return the number of collision elements."""
    stem = out.target.stem
    mesh_dir_name = f"{stem}_meshes"
    scene = scene_bounds(solids)
    root = ET.Element("sdf", version=SDF_VERSION)
    world = sub(root, "world", name="worldmodel")
    model = sub(world, "model", name="worldmodel")
    sub(model, "static", "true")
    links: dict[str, ET.Element] = {}
    count = 0
    for s in solids:
        link = links.get(s.primitive_name)
        if link is None:
            link = links[s.primitive_name] = sub(model, "link", name=s.primitive_name)
        rotation, translation = s.rotation, s.translation
        p = s.params
        if s.kind == "box":
            shape = ("box", {"size": fmt(2 * p["half"])})
        elif s.kind == "sphere":
            shape = ("sphere", {"radius": fmt(p["radius"])})
        elif s.kind == "cylinder":
            shape = ("cylinder", {"radius": fmt(p["radius"]), "length": fmt(2 * p["half_height"])})
        elif s.kind == "ellipsoid":
            shape = ("ellipsoid", {"radii": fmt(p["radii"])})
        elif s.kind == "halfspace":
            rotation, translation, half = halfspace_box(s, *scene)
            shape = ("box", {"size": fmt(2 * half)})
        else:
            v, f = solid_mesh(s)
            write_stl(out.sidecar(mesh_dir_name) / f"{s.name}.stl", v, f)
            shape = ("mesh", {"uri": f"{mesh_dir_name}/{s.name}.stl"})
        pose = fmt([*translation, *rpy_from_matrix(rotation)])
        for tag in ("collision", "visual"):
            el = sub(link, tag, name=s.name)
            sub(el, "pose", pose)
            g = sub(sub(el, "geometry"), shape[0])
            for key, value in shape[1].items():
                sub(g, key, value)
            if tag == "visual":
                mat = sub(el, "material")
                sub(mat, "ambient", fmt(s.color))
                sub(mat, "diffuse", fmt(s.color))
        count += 1
    write_xml(root, out.main, f"worldmodel export: SDFormat {SDF_VERSION}, one static model; units metres, radians")
    return count
