"""The floor every checker stands on: what a checker reads of a robot's state.

Bounds, the conversion of a configuration to the (dof,) float64 array the fused kernels
take, whether a robot checks self-collision, which links move, and which links of a
mounted robot are not checked against the environment (the test both checkers and the
raw-scan re-check share); and the label of a scene's inflation, for its stats.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence

import numpy as np

from .protocol import RobotLike

# Mounted-robot filter (see ignored_links): samples, seed, and the "always" fraction.
MOUNT_SAMPLES = 100
MOUNT_SEED = 0
ALWAYS_FRACTION = 0.95
# moving_links per robot (robots are immutable once built; a copy is another key)
_MOVING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def moving_links(robot: RobotLike) -> np.ndarray:
    """(L,) bool: the links some joint moves (compared at a few configurations).

    The links fixed to the base (the arm's ``panda_link0``) are not checked against the
    environment: they rest on it by construction (the base stands on the floor), so they
    would make every configuration invalid; MoveIt's setup assistant allows the same
    contacts. Every robot that moves as a whole (sphere, rigid body) checks all its shapes.
    """
    try:
        return _MOVING[robot]
    except KeyError:
        pass
    rng = np.random.default_rng(0)
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    n = len(lo)
    u = rng.uniform(0.0, 1.0, size=(4, n))
    finite = np.isfinite(lo) & np.isfinite(hi)
    pos = np.where(finite, np.where(finite, lo, 0.0) + u * np.where(finite, hi - lo, 0.0), u * 2.0 - 1.0)
    if robot.space == "se3":
        quat = rng.normal(size=(4, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        qs = np.hstack([pos, quat])
    else:
        qs = pos
    t = np.asarray(robot.link_transforms_batch(qs))
    moving = np.any(np.abs(t - t[:1]) > 1e-12, axis=(0, 2, 3))
    if not np.any(moving):  # nothing moves (a zero-dof robot): check everything
        moving[:] = True
    moving.setflags(write=False)
    _MOVING[robot] = moving
    return moving


def ignored_links(robot: RobotLike, link_hits: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """(L,) bool: the links of a mounted robot not checked against the environment.

    A robot with a fixed base (an arm) stands on the scene: its base link does not move and
    the lowest links may touch the mounting surface in every configuration (the Panda's
    link 1 cylinder reaches its base plate, which rests on the floor). As MoveIt's setup
    assistant marks link pairs that collide in nearly every sample as "always" colliding,
    a link that touches the environment in at least ``ALWAYS_FRACTION`` of
    ``MOUNT_SAMPLES`` seeded random configurations counts as mounted, and is skipped with
    the static links. Robots that move as a whole (sphere, rigid body) skip nothing.

    Parameters
    ----------
    link_hits : callable
        ``qs (B, dof) -> (B, L) bool``: which links touch the environment.
    """
    moving = moving_links(robot)
    if np.all(moving):
        return np.zeros(len(moving), dtype=bool)
    qs = robot.random_configurations(np.random.default_rng(MOUNT_SEED), MOUNT_SAMPLES)
    always = np.asarray(link_hits(qs), dtype=bool).mean(axis=0) >= ALWAYS_FRACTION
    return ~moving | always


def within_bounds(robot: RobotLike, q: np.ndarray) -> bool:
    """Joint limits (or, for an SE(3) body, the position box) of ``robot`` hold at ``q``."""
    lo = np.asarray(robot.lower, dtype=np.float64)
    hi = np.asarray(robot.upper, dtype=np.float64)
    n = len(lo)
    x = q[:n]
    return bool(np.all(x >= lo) and np.all(x <= hi))


def has_self_collision(robot: RobotLike) -> bool:
    """Whether ``robot`` checks any pair of its own shapes for self-collision."""
    return len(robot.self_collision_pairs) > 0


def admissible(robot: RobotLike, q: np.ndarray, self_check: bool) -> bool:
    """``q`` lies within the robot's bounds and (when ``self_check``, see
    :func:`has_self_collision`) is free of self-collision: what every checker's validity test
    asks before it looks at the world."""
    return within_bounds(robot, q) and not (self_check and robot.in_self_collision(q))


def state_array(robot: RobotLike, q: Sequence[float]) -> np.ndarray:
    """``q`` as a writable, C-contiguous (dof,) float64 array, the form the fused kernels
    take (``q`` itself when it is one already).

    Raises ValueError for a configuration of another size (the caller's mistake: user
    configurations are checked by ``robot.check_configuration`` first).
    """
    x = np.asarray(q, dtype=np.float64)
    if x.shape != (int(robot.dof),):
        raise ValueError(f"robot {robot.name}: a configuration needs {robot.dof} values, got shape {x.shape}")
    if not (x.flags.c_contiguous and x.flags.writeable):
        x = x.copy()
    return x


def margin_label(margin: float | None, margin_metres: float | None) -> str | float:
    """How a scene's pieces were inflated, for its stats: ``"model"`` (own margins), k (x rms)
    or ``"<x> m"``."""
    if margin_metres is not None:
        return f"{float(margin_metres):g} m"
    return "model" if margin is None else float(margin)

