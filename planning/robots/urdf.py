"""The URDF reader of the arm: links, joints (revolute, continuous, prismatic, fixed, mimic,
held), collision geometry (spheres, cylinders, capsules, boxes, meshes).

Every problem of the file is an :class:`~worldmodel.errors.InputError` naming it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worldmodel.errors import InputError

from .shapes import Shape, load_mesh, pose_matrix, readonly


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str  # revolute, continuous, prismatic, fixed
    parent: str
    child: str
    origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,) unit
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # (joint, multiplier, offset)


def _floats(text: str | None, n: int, what: str, path: Path, default: Sequence[float] | None = None) -> np.ndarray:
    if text is None:
        if default is None:
            raise InputError(f"{what} is missing", path)
        return np.array(default, dtype=np.float64)
    try:
        v = np.array([float(t) for t in text.split()], dtype=np.float64)
    except ValueError:
        raise InputError(f"{what} must be {n} numbers, got {text!r}", path) from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{what} must be {n} finite numbers, got {text!r}", path)
    return v


def _float(el: ET.Element, attr: str, what: str, path: Path, default: float | None = None) -> float:
    text = el.get(attr)
    if text is None and default is not None:
        return default
    return float(_floats(text, 1, f"{what} {attr!r}", path)[0])


def _origin(el: ET.Element | None, what: str, path: Path) -> np.ndarray:
    o = None if el is None else el.find("origin")
    if o is None:
        return np.eye(4)
    return pose_matrix(_floats(o.get("xyz"), 3, f"{what} origin xyz", path, (0, 0, 0)),
                       _floats(o.get("rpy"), 3, f"{what} origin rpy", path, (0, 0, 0)))


def _resolve_mesh(filename: str, urdf: Path) -> Path:
    """A mesh file name of a URDF: relative to the URDF, ``file://``, or ``package://pkg/rel``
    looked up as ``rel`` beside the URDF and in its parent directories."""
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    if filename.startswith("package://"):
        rel = filename[len("package://"):].split("/", 1)
        rel_path = rel[1] if len(rel) == 2 else rel[0]
        for d in [urdf.parent, *urdf.parent.parents]:
            for cand in (d / rel_path, d / filename[len("package://"):]):
                if cand.is_file():
                    return cand
        return urdf.parent / rel_path
    p = Path(filename)
    return p if p.is_absolute() else urdf.parent / p



def _geometry(el: ET.Element, link: int, local: np.ndarray, what: str, path: Path) -> Shape:
    g = el.find("geometry")
    if g is None or len(g) == 0:
        raise InputError(f"{what} has no geometry", path)
    geo = g[0]
    kind = geo.tag

    def positive(value: float, attr: str) -> float:
        if not value > 0:
            raise InputError(f"{what} {kind} {attr} must be positive, got {value}", path)
        return value

    if kind == "sphere":
        return Shape("sphere", link, local, radius=positive(_float(geo, "radius", what, path), "radius"))
    if kind in ("cylinder", "capsule"):
        return Shape(kind, link, local, radius=positive(_float(geo, "radius", what, path), "radius"),
                     length=positive(_float(geo, "length", what, path), "length"))
    if kind == "box":
        size = _floats(geo.get("size"), 3, f"{what} box size", path)
        if not np.all(size > 0):
            raise InputError(f"{what} box size must be positive, got {size.tolist()}", path)
        return Shape("box", link, local, size=size)
    if kind == "mesh":
        filename = geo.get("filename")
        if not filename:
            raise InputError(f"{what} mesh has no filename", path)
        scale = _floats(geo.get("scale"), 3, f"{what} mesh scale", path, (1, 1, 1))
        mesh_path = _resolve_mesh(filename, path)
        if not mesh_path.is_file():
            raise InputError(f"{what} mesh file {filename!r} not found (looked for {mesh_path})", path)
        v, f = load_mesh(mesh_path, scale)
        return Shape("mesh", link, local, vertices=v, faces=f)
    raise InputError(f"{what} has unsupported geometry <{kind}>", path)



def _joint_motion(kind: int, axis: np.ndarray, value: float) -> np.ndarray:
    t = np.eye(4)
    if kind == 1:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        t[:3, :3] = np.eye(3) + math.sin(value) * k + (1 - math.cos(value)) * (k @ k)
    elif kind == 2:
        t[:3, 3] = axis * value
    return t




@dataclass(frozen=True, eq=False)
class UrdfChain:
    """What :func:`parse_urdf` reads: the links in depth-first order (parents before
    children) and each link's joint to its parent.

    Attributes
    ----------
    link_names : list of str
    joint_names : list of str
        The active joints, one per configuration coordinate.
    lower, upper : (dof,) float64
        Joint limits (continuous joints: -pi, pi).
    parent : (L,) int64
        Parent link index (-1 for the root).
    origin : (L, 4, 4) float64
        Joint frame in the parent link frame.
    jtype : (L,) int64
        0 fixed (or held), 1 revolute, 2 prismatic.
    axis : (L, 3) float64
        Unit joint axis in the joint frame.
    travel : (L,) float64
        Largest absolute value of a prismatic joint, metres.
    moving : (L,) bool
        The link's own joint moves.
    A, c : (L, dof), (L,) float64
        Joint value of each link ``A @ q + c`` (held joints constant, mimic joints follow).
    shapes : list of Shape
    """

    link_names: list[str]
    joint_names: list[str]
    lower: np.ndarray
    upper: np.ndarray
    parent: np.ndarray
    origin: np.ndarray
    jtype: np.ndarray
    axis: np.ndarray
    travel: np.ndarray
    moving: np.ndarray
    A: np.ndarray
    c: np.ndarray
    shapes: list[Shape]

    @property
    def dof(self) -> int:
        return len(self.joint_names)


def parse_urdf(path: Path, hold: dict[str, float]) -> UrdfChain:
    """The kinematic tree and collision shapes of a URDF file, with the ``hold`` joints
    (name -> value) fixed at their values.

    Raises InputError naming the file and the problem.
    """
    if not path.is_file():
        raise InputError("URDF file not found", path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(f"not valid XML: {e}", path) from None
    if root.tag != "robot":
        raise InputError(f"URDF root element must be <robot>, got <{root.tag}>", path)
    link_els = {}
    for el in root.findall("link"):
        n = el.get("name")
        if not n:
            raise InputError("a <link> has no name", path)
        if n in link_els:
            raise InputError(f"link {n!r} is defined twice", path)
        link_els[n] = el
    if not link_els:
        raise InputError("URDF has no links", path)
    joints: dict[str, _Joint] = {}
    by_child: dict[str, _Joint] = {}
    for el in root.findall("joint"):
        jn = el.get("name")
        kind = el.get("type")
        if not jn:
            raise InputError("a <joint> has no name", path)
        what = f"joint {jn!r}"
        if kind not in ("revolute", "continuous", "prismatic", "fixed"):
            raise InputError(f"{what} has unsupported type {kind!r} (revolute, continuous, prismatic, fixed)", path)
        p_el, c_el = el.find("parent"), el.find("child")
        parent = None if p_el is None else p_el.get("link")
        child = None if c_el is None else c_el.get("link")
        for role, ln in (("parent", parent), ("child", child)):
            if ln not in link_els:
                raise InputError(f"{what} {role} link {ln!r} is not defined", path)
        if child in by_child:
            raise InputError(f"link {child!r} is the child of two joints", path)
        a_el = el.find("axis")
        axis = _floats(None if a_el is None else a_el.get("xyz"), 3, f"{what} axis", path, (1, 0, 0))
        if kind != "fixed" and np.linalg.norm(axis) < 1e-9:
            raise InputError(f"{what} axis must be non-zero", path)
        axis = axis / max(np.linalg.norm(axis), 1e-300)
        lower, upper = -math.pi, math.pi
        if kind in ("revolute", "prismatic"):
            lim = el.find("limit")
            if lim is None:
                raise InputError(f"{what} ({kind}) needs a <limit>", path)
            lower = _float(lim, "lower", what + " limit", path, 0.0)
            upper = _float(lim, "upper", what + " limit", path, 0.0)
            if lower > upper:
                raise InputError(f"{what} limit lower {lower} > upper {upper}", path)
        m_el = el.find("mimic")
        mimic = None
        if m_el is not None and kind != "fixed":
            mimic = (m_el.get("joint") or "", _float(m_el, "multiplier", what + " mimic", path, 1.0),
                     _float(m_el, "offset", what + " mimic", path, 0.0))
        j = _Joint(jn, kind, parent, child, _origin(el, what, path), axis, lower, upper, mimic)
        if jn in joints:
            raise InputError(f"joint {jn!r} is defined twice", path)
        joints[jn] = j
        by_child[child] = j
    for jn in hold:
        if jn not in joints or joints[jn].kind == "fixed":
            raise InputError(f"cannot hold joint {jn!r}: no such movable joint", path)
    roots = [n for n in link_els if n not in by_child]
    if len(roots) != 1:
        raise InputError(f"URDF must have exactly one root link, found {len(roots)}: {roots[:5]}", path)
    children: dict[str, list[_Joint]] = {n: [] for n in link_els}
    for j in joints.values():
        children[j.parent].append(j)
    order: list[str] = []
    stack = [roots[0]]
    while stack:
        n = stack.pop()
        order.append(n)
        stack.extend(j.child for j in reversed(children[n]))
    if len(order) != len(link_els):
        raise InputError("URDF link graph has a cycle or disconnected links", path)
    index = {n: i for i, n in enumerate(order)}
    L = len(order)
    parent = np.full(L, -1, dtype=np.int64)
    origins = np.broadcast_to(np.eye(4), (L, 4, 4)).copy()
    jtype = np.zeros(L, dtype=np.int64)  # 0 fixed, 1 revolute, 2 prismatic
    axes = np.zeros((L, 3))
    travel = np.zeros(L)  # largest |value| of a prismatic joint
    # Active joints in link order.
    active = [by_child[n] for n in order[1:] if by_child[n].kind != "fixed"
              and by_child[n].mimic is None and by_child[n].name not in hold]
    joint_names = [j.name for j in active]
    dof = len(active)
    if dof == 0:
        raise InputError("URDF has no movable joints", path)
    lower_bounds = readonly(np.array([j.lower for j in active]))
    upper_bounds = readonly(np.array([j.upper for j in active]))
    col = {j.name: k for k, j in enumerate(active)}
    # Each joint's value is A @ q + c (held joints: constant; mimic joints: follow).
    affine: dict[str, tuple[np.ndarray, float]] = {}

    def value_map(jn: str, seen: tuple[str, ...] = ()) -> tuple[np.ndarray, float]:
        if jn in affine:
            return affine[jn]
        if jn in seen or jn not in joints:
            raise InputError(f"mimic joint chain {' -> '.join(seen + (jn,))} is broken or cyclic", path)
        j = joints[jn]
        row = np.zeros(dof)
        if j.name in hold:
            res = (row, float(hold[j.name]))
        elif j.kind == "fixed":
            res = (row, 0.0)
        elif j.mimic is not None:
            m_row, m_c = value_map(j.mimic[0], seen + (jn,))
            res = (j.mimic[1] * m_row, j.mimic[1] * m_c + j.mimic[2])
        else:
            row[col[jn]] = 1.0
            res = (row, 0.0)
        affine[jn] = res
        return res

    A = np.zeros((L, dof))
    c = np.zeros(L)
    shapes = []
    moving = np.zeros(L, dtype=bool)
    for i, n in enumerate(order):
        for k, cel in enumerate(link_els[n].findall("collision")):
            what = f"link {n!r} collision {k}"
            shapes.append(_geometry(cel, i, _origin(cel, what, path), what, path))
        if i == 0:
            continue
        j = by_child[n]
        parent[i] = index[j.parent]
        row, const = value_map(j.name)
        kind = 0 if j.kind == "fixed" else (2 if j.kind == "prismatic" else 1)
        origin = j.origin.copy()
        if kind and not np.any(row):
            # A held joint (or a mimic of one) is a fixed joint at its value.
            origin = origin @ _joint_motion(kind, j.axis, const)
            kind, const = 0, 0.0
        jtype[i], axes[i], origins[i] = kind, j.axis, origin
        A[i], c[i] = row, const
        moving[i] = kind != 0
        if kind == 2:
            travel[i] = float(np.abs(row) @ np.maximum(np.abs(lower_bounds), np.abs(upper_bounds))) + abs(const)
    if not shapes:
        raise InputError("URDF has no collision geometry", path)
    return UrdfChain(link_names=order, joint_names=joint_names, lower=lower_bounds, upper=upper_bounds,
                     parent=readonly(parent), origin=readonly(origins), jtype=readonly(jtype), axis=readonly(axes),
                     travel=readonly(travel), moving=readonly(moving), A=readonly(A), c=readonly(c), shapes=shapes)
