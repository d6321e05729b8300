"""Robots from their command-line specs (``sphere:R``, ``box:X,Y,Z``, ``mesh:PATH``,
``urdf:PATH``, ``panda``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from worldmodel.errors import InputError

from .arm import ArmRobot
from .base import Robot
from .rigid import RigidBodyRobot
from .shapes import Shape, load_mesh, pose_matrix
from .sphere import SphereRobot

# The standard Panda "ready" pose (franka_ros / MoveIt), radians.
#: The bundled Franka Panda (sphere/cylinder collisions, Apache-2.0: data/panda/LICENSE).
PANDA_URDF = Path(__file__).resolve().parent / "data" / "panda" / "panda_collision.urdf"
PANDA_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
PANDA_FINGER_JOINT = "panda_finger_joint1"
PANDA_DEFAULT_OPENING = 0.04


def _base_matrix(base: Sequence[float] | None) -> np.ndarray:
    if base is None:
        return np.eye(4)
    b = np.array(base, dtype=np.float64).ravel()
    if b.size not in (3, 6) or not np.all(np.isfinite(b)):
        raise InputError(f"robot base must be x,y,z or x,y,z,roll,pitch,yaw (finite), got {b.tolist()}")
    return pose_matrix(b[:3], b[3:] if b.size == 6 else (0.0, 0.0, 0.0))


def _spec_numbers(spec: str, text: str, n: int) -> list[float]:
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        v = []
    if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
        raise InputError(f"robot spec {spec!r}: expected {n} positive number{'s' if n > 1 else ''} after the colon")
    return v


@lru_cache(maxsize=16)
def _arm(urdf: str, base: tuple[float, ...], hold: tuple[tuple[str, float], ...], name: str,
         ready: tuple[float, ...] | None) -> ArmRobot:
    # The self-collision filter samples thousands of configurations; build each arm once.
    return ArmRobot(urdf, base=np.array(base).reshape(4, 4), hold=dict(hold), name=name, ready=ready)


def make_robot(spec: str, base: Sequence[float] | None = None) -> Robot:
    """A robot from its command-line spec.

    Parameters
    ----------
    spec : str
        ``sphere:R`` (ball of radius R in R^3), ``box:X,Y,Z`` (box of full edges X, Y, Z in
        SE(3)), ``mesh:PATH`` (a mesh file's body in SE(3)), ``urdf:PATH`` (an arm, every
        non-mimic joint active), ``panda`` or ``panda:OPENING`` (the bundled Franka Panda,
        7 dof, fingers held at OPENING metres each, default 0.04).
    base : sequence of float, optional
        Base pose ``x, y, z[, roll, pitch, yaw]`` (metres, radians, URDF rpy) placing the
        arm's root, or the sphere/body workspace origin, in the scene.

    Returns
    -------
    Robot
        Sphere and rigid-body robots come with infinite bounds; set them with
        ``with_bounds``. Arms are cached: equal specs share one (immutable) robot.

    Raises
    ------
    InputError
        A spec that does not parse, names a missing file, or has bad numbers.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"robot spec {spec!r}: expected sphere:R, box:X,Y,Z, mesh:PATH, urdf:PATH or panda")
    b = _base_matrix(base)
    kind, _, arg = spec.strip().partition(":")
    kind = kind.lower()
    if kind == "sphere":
        (r,) = _spec_numbers(spec, arg, 1)
        return SphereRobot(r, base=b, name=spec)
    if kind == "box":
        size = _spec_numbers(spec, arg, 3)
        return RigidBodyRobot(Shape("box", 0, np.eye(4), size=np.array(size)), name=spec, base=b)
    if kind == "mesh":
        if not arg:
            raise InputError(f"robot spec {spec!r}: expected mesh:PATH")
        v, f = load_mesh(arg)
        return RigidBodyRobot(Shape("mesh", 0, np.eye(4), vertices=v, faces=f), name=spec, base=b)
    if kind == "urdf":
        if not arg:
            raise InputError(f"robot spec {spec!r}: expected urdf:PATH")
        p = Path(arg).resolve()
        if not p.is_file():
            raise InputError(f"robot spec {spec!r}: URDF file not found", arg)
        return _arm(str(p), tuple(b.ravel()), (), spec, None)
    if kind == "panda":
        opening = PANDA_DEFAULT_OPENING
        if arg:
            try:
                opening = float(arg)
            except ValueError:
                opening = math.nan
            if not 0.0 <= opening <= 0.04:
                raise InputError(f"robot spec {spec!r}: the finger opening must be in [0, 0.04] metres")
        return _arm(str(PANDA_URDF), tuple(b.ravel()), ((PANDA_FINGER_JOINT, opening),), spec, PANDA_READY)
    raise InputError(f"robot spec {spec!r}: unknown robot kind {kind!r} (sphere:R, box:X,Y,Z, mesh:PATH, urdf:PATH, panda)")
