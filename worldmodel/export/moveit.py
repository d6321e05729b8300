"""MoveIt's ``.scene`` text format: writer and strict reader.

The format is the one of ``PlanningScene::saveGeometryToStream`` and
``loadGeometryFromStream`` (MoveIt 1 Noetic and MoveIt 2), with the shape records of
``shapes::saveAsText`` / ``constructShapeFromText`` (geometric_shapes)::

    SCENE NAME                      one line
    * OBJECT ID                     per object: '*', a space, the id (rest of the line)
    x y z                           the object's pose: translation
    qx qy qz qw                     and rotation (quaternion, w last)
    N                               number of shapes, then N times:
      TYPE                          box | sphere | cylinder | cone | plane | mesh
      DIMENSIONS                    box: sx sy sz (full sizes); sphere: r; cylinder, cone: r length
                                    (along z, centred); plane: a b c d (ax + by + cz + d = 0);
                                    mesh: V T, then V lines 'x y z', then T lines 'i j k'
      x y z                         the shape's pose, relative to the object
      qx qy qz qw
      r g b a                       the object's colour (0 0 0 0 = none)
    S                               number of subframes, then S times: NAME, x y z, qx qy qz qw
    .                               end of the scene

The old format (before object poses and subframes) is recognised as MoveIt does: it is the
new one when the line after the first ``*`` line holds a space.

Written here: one object per primitive (id ``{type}_{id}``, identity pose), one shape per
solid in world coordinates. Boxes, spheres and cylinders are native. Every other solid is a
``mesh``: MoveIt collides meshes through FCL as triangle surfaces (BVH), exactly as our own
FCL scene collides a quadric patch, whose two offset sheets are written as they are. A
half-space becomes a large box (MoveIt's ``plane`` is a two-sided FCL plane, not a solid).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..pieces import vertex_normals
from .solids import (
    Solid,
    fmt,
    halfspace_box,
    quat_wxyz_from_matrix,
    scene_bounds,
    solid_mesh,
)

SHAPE_TYPES = ("box", "sphere", "cylinder", "cone", "plane", "mesh")


def _pose_lines(rotation: np.ndarray, translation: np.ndarray) -> list[str]:
    w, x, y, z = quat_wxyz_from_matrix(rotation)
    return [fmt(translation), fmt([x, y, z, w])]


def patch_sheets(solid: Solid) -> tuple[np.ndarray, np.ndarray]:
    """The patch as FCL holds it: the surface itself, or its two offset sheets when it has a margin."""
    v, f, m = solid.params["vertices"], solid.params["faces"], solid.params["margin"]
    if m <= 0:
        return v, f
    n = vertex_normals(v, f)
    return np.vstack([v + m * n, v - m * n]), np.vstack([f, f + len(v)])


def write(solids: list[Solid], out) -> int:
    """Write ``out.main`` (.scene); return the number of shapes."""
    scene = scene_bounds(solids)
    lines = ["worldmodel"]
    groups: dict[str, list[Solid]] = {}
    for s in solids:
        groups.setdefault(s.primitive_name, []).append(s)
    count = 0
    for name, group in groups.items():
        lines += [f"* {name}", "0 0 0", "0 0 0 1", str(len(group))]
        for s in group:
            rotation, translation, p = s.rotation, s.translation, s.params
            if s.kind == "box":
                lines += ["box", fmt(2 * p["half"])]
            elif s.kind == "sphere":
                lines += ["sphere", fmt(p["radius"])]
            elif s.kind == "cylinder":
                lines += ["cylinder", fmt([p["radius"], 2 * p["half_height"]])]
            elif s.kind == "halfspace":
                rotation, translation, half = halfspace_box(s, *scene)
                lines += ["box", fmt(2 * half)]
            else:
                v, f = patch_sheets(s) if s.kind == "patch" else solid_mesh(s)
                lines += ["mesh", f"{len(v)} {len(f)}"]
                lines += [fmt(row) for row in v]
                lines += [" ".join(str(int(i)) for i in row) for row in f]
            lines += _pose_lines(rotation, translation)
            lines.append(fmt(s.color))
            count += 1
        lines.append("0")  # subframes
    lines.append(".")
    out.main.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return count


# ---- reader ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SceneShape:
    """One shape of a MoveIt scene object.

    ``type`` is one of SHAPE_TYPES; ``dims`` its numbers (box sizes, radius, radius and
    length, plane coefficients); ``vertices`` / ``triangles`` for a mesh; ``pose`` (4, 4)
    object-from-shape; ``world`` (4, 4) world-from-shape; ``color`` (4,).
    """

    type: str
    dims: np.ndarray
    pose: np.ndarray
    world: np.ndarray
    color: np.ndarray
    vertices: np.ndarray | None = None
    triangles: np.ndarray | None = None


@dataclass(frozen=True)
class SceneObject:
    id: str
    pose: np.ndarray
    shapes: tuple[SceneShape, ...]
    subframes: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class MoveItScene:
    name: str
    objects: tuple[SceneObject, ...]
    new_format: bool

    @property
    def shape_count(self) -> int:
        return sum(len(o.shapes) for o in self.objects)


class _Lines:
    def __init__(self, text: str, path: str | None) -> None:
        self.lines = text.split("\n")
        if self.lines and self.lines[-1] == "":
            self.lines.pop()
        self.i = 0
        self.path = path

    def error(self, message: str, line: int | None = None) -> InputError:
        n = self.i if line is None else line
        return InputError(f"line {n}: {message}", self.path)

    def next(self, what: str) -> str:
        if self.i >= len(self.lines):
            raise self.error(f"the file ends where {what} was expected (no '.' end marker?)", len(self.lines))
        line = self.lines[self.i].rstrip("\r")
        self.i += 1
        return line

    def numbers(self, what: str, count: int) -> np.ndarray:
        tokens = self.next(what).split()
        if len(tokens) != count:
            raise self.error(f"{what}: expected {count} numbers, got {len(tokens)}")
        try:
            values = np.array([float(t) for t in tokens])
        except ValueError:
            raise self.error(f"{what}: not a number in {' '.join(tokens)!r:.60}") from None
        if not np.all(np.isfinite(values)):
            raise self.error(f"{what}: non-finite number")
        return values

    def count(self, what: str) -> int:
        token = self.next(what).strip()
        if not token.isdigit():
            raise self.error(f"{what}: expected a non-negative integer, got {token!r:.40}")
        return int(token)

    def pose(self, what: str) -> np.ndarray:
        t = self.numbers(f"{what} translation", 3)
        q = self.numbers(f"{what} rotation (qx qy qz qw)", 4)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-6:
            raise self.error(f"{what} rotation: quaternion norm {norm:.9g}, not a unit quaternion")
        from scipy.spatial.transform import Rotation

        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
        m[:3, 3] = t
        return m


def _shape(r: _Lines, object_pose: np.ndarray) -> SceneShape:
    kind = r.next("a shape type").strip()
    if kind not in SHAPE_TYPES:
        raise r.error(f"unknown shape type {kind!r:.40} (one of {', '.join(SHAPE_TYPES)})")
    vertices = triangles = None
    if kind == "box":
        dims = r.numbers("box size", 3)
    elif kind == "sphere":
        dims = r.numbers("sphere radius", 1)
    elif kind in ("cylinder", "cone"):
        dims = r.numbers(f"{kind} radius and length", 2)
    elif kind == "plane":
        dims = r.numbers("plane coefficients a b c d", 4)
        if not np.any(dims[:3]):
            raise r.error("plane normal (a, b, c) is zero")
    else:
        nv, nt = (int(x) for x in _mesh_counts(r))
        vertices = np.array([r.numbers(f"mesh vertex {k}", 3) for k in range(nv)]).reshape(nv, 3)
        tri = []
        for k in range(nt):
            row = r.numbers(f"mesh triangle {k}", 3)
            if np.any(row != np.round(row)) or np.any(row < 0) or np.any(row >= nv):
                raise r.error(f"mesh triangle {k}: indices must be integers in [0, {nv})")
            tri.append(row.astype(np.int64))
        triangles = np.array(tri, dtype=np.int64).reshape(nt, 3)
        dims = np.array([nv, nt], dtype=np.float64)
    if kind != "plane" and kind != "mesh" and np.any(dims < 0):
        raise r.error(f"{kind}: negative size")
    pose = r.pose(f"{kind} pose")
    color = r.numbers("colour r g b a", 4)
    return SceneShape(kind, dims, pose, object_pose @ pose, color, vertices, triangles)


def _mesh_counts(r: _Lines) -> tuple[int, int]:
    tokens = r.next("mesh vertex and triangle counts").split()
    if len(tokens) != 2 or not all(t.isdigit() for t in tokens):
        raise r.error("mesh: expected 'VERTICES TRIANGLES' (two non-negative integers)")
    return int(tokens[0]), int(tokens[1])


def parse_scene(text: str, path: str | os.PathLike | None = None) -> MoveItScene:
    """Read a MoveIt ``.scene`` text strictly.

    Every line must hold exactly the tokens the grammar gives it; numbers must be finite,
    rotations unit quaternions, mesh indices in range, and the scene must end with ``.``
    (only blank lines may follow).

    Raises
    ------
    InputError
        Naming the file and the line of the first problem.

    Examples
    --------
    >>> s = parse_scene("demo\\n* box1\\n0 0 0\\n0 0 0 1\\n1\\nbox\\n1 2 3\\n0 0 0.5\\n0 0 0 1\\n0 0 0 0\\n0\\n.\\n")
    >>> s.objects[0].id, s.objects[0].shapes[0].type, s.objects[0].shapes[0].dims.tolist()
    ('box1', 'box', [1.0, 2.0, 3.0])
    """
    p = None if path is None else os.fspath(path)
    r = _Lines(text, p)
    name = r.next("the scene name").rstrip("\r")
    # MoveIt's own test for the format: the line after the first '*' line holds a space
    new_format = True
    for k in range(r.i, len(r.lines)):
        if r.lines[k].startswith("*"):
            new_format = k + 1 < len(r.lines) and " " in r.lines[k + 1].strip()
            break
    objects = []
    seen: set[str] = set()
    while True:
        line = r.next("'* OBJECT_ID' or the end marker '.'")
        if line.strip() == ".":
            rest = [x for x in r.lines[r.i:] if x.strip()]
            if rest:
                raise r.error(f"text after the end marker '.': {rest[0]!r:.40}", r.i + 1)
            break
        if not line.startswith("* ") or not line[2:].strip():
            raise r.error(f"expected '* OBJECT_ID' or '.', got {line!r:.40}")
        oid = line[2:].strip()
        if oid in seen:
            raise r.error(f"object {oid!r} appears twice")
        seen.add(oid)
        pose = r.pose(f"object {oid} pose") if new_format else np.eye(4)
        n = r.count(f"object {oid} shape count")
        shapes = tuple(_shape(r, pose) for _ in range(n))
        subframes = {}
        if new_format:
            for _ in range(r.count(f"object {oid} subframe count")):
                sname = r.next("a subframe name").strip()
                if not sname or " " in sname:
                    raise r.error(f"bad subframe name {sname!r:.40}")
                subframes[sname] = r.pose(f"subframe {sname} pose")
        objects.append(SceneObject(oid, pose, shapes, subframes))
    return MoveItScene(name, tuple(objects), new_format)


def read_scene(path: str | os.PathLike) -> MoveItScene:
    """:func:`parse_scene` of a file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file (a MoveIt .scene is UTF-8 text)", path) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", path) from None
    return parse_scene(text, path)


def check_scene_file(path: str | os.PathLike) -> str:
    """Parse a .scene file strictly; a one-line summary, or InputError."""
    s = read_scene(path)
    kinds: dict[str, int] = {}
    for o in s.objects:
        for sh in o.shapes:
            kinds[sh.type] = kinds.get(sh.type, 0) + 1
    detail = ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) or "no shapes"
    fmt_name = "" if s.new_format else " (old format)"
    return f"{path}: MoveIt scene {s.name!r}{fmt_name}, {len(s.objects)} objects, {s.shape_count} shapes ({detail})"
