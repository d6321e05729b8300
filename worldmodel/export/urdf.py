"""URDF: a fixed link per primitive, and under it a fixed link per solid with its ``<collision>`` and ``<visual>``.

One solid per link lets a reader tell which solid a contact is with (PyBullet reports the link).

Boxes, cylinders (along the local z axis, centred) and spheres are native; every other solid
(plane slabs, convex hulls, cone frusta, ellipsoids as circumscribed polytopes, half-spaces as
large boxes) is a convex binary STL in ``<stem>_meshes/`` beside the URDF, referenced by a
relative path. A quadric patch is one closed slab mesh marked ``concave="yes"`` (PyBullet
then collides it as a static triangle mesh, as FCL does; other readers ignore the attribute).
Origins use URDF's fixed-axis ``rpy``. Loaded by yourdfpy and PyBullet's ``loadURDF``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from ._xml import material_name, rgba, sub, write_stl, write_xml
from .solids import Solid, fmt, halfspace_box, rpy_from_matrix, scene_bounds, solid_mesh


def _origin(parent: ET.Element, rotation, translation) -> None:
    sub(parent, "origin", xyz=fmt(translation), rpy=fmt(rpy_from_matrix(rotation)))


def _fixed_link(robot: ET.Element, name: str, parent: str) -> ET.Element:
    link = sub(robot, "link", name=name)
    inertial = sub(link, "inertial")  # massless: a static world (PyBullet would assume 1 kg)
    sub(inertial, "mass", value="0")
    sub(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    joint = sub(robot, "joint", name=f"{name}_joint", type="fixed")
    sub(joint, "parent", link=parent)
    sub(joint, "child", link=name)
    return link


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (URDF) and its mesh folder; return the number of collision elements."""
    stem = out.target.stem
    mesh_dir_name = f"{stem}_meshes"
    scene = scene_bounds(solids)
    robot = ET.Element("robot", name="worldmodel")
    for name in sorted({material_name(s) for s in solids}):
        s0 = next(s for s in solids if material_name(s) == name)
        m = sub(robot, "material", name=name)
        sub(m, "color", rgba=rgba(s0))
    sub(robot, "link", name="world")
    links: dict[str, ET.Element] = {}
    count = 0
    for s in solids:
        if s.primitive_name not in links:
            links[s.primitive_name] = _fixed_link(robot, s.primitive_name, "world")
        link = _fixed_link(robot, s.name, s.primitive_name)
        rotation, translation = s.rotation, s.translation
        concave = s.kind == "patch"
        if s.kind == "box":
            geom = ("box", {"size": fmt(2 * s.params["half"])})
        elif s.kind == "sphere":
            geom = ("sphere", {"radius": fmt(s.params["radius"])})
        elif s.kind == "cylinder":
            geom = ("cylinder", {"radius": fmt(s.params["radius"]), "length": fmt(2 * s.params["half_height"])})
        elif s.kind == "halfspace":
            rotation, translation, half = halfspace_box(s, *scene)
            geom = ("box", {"size": fmt(2 * half)})
        else:
            v, f = solid_mesh(s)
            mesh_dir = out.sidecar(mesh_dir_name)
            write_stl(mesh_dir / f"{s.name}.stl", v, f)
            geom = ("mesh", {"filename": f"{mesh_dir_name}/{s.name}.stl"})
        for tag in ("visual", "collision"):
            el = sub(link, tag, name=s.name)
            if tag == "collision" and concave:
                el.set("concave", "yes")
            _origin(el, rotation, translation)
            g = sub(el, "geometry")
            sub(g, geom[0], **geom[1])
            if tag == "visual":
                sub(el, "material", name=material_name(s))
        count += 1
    write_xml(robot, out.main, "worldmodel export: one fixed link per primitive; units metres, radians")
    return count
