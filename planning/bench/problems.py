"""Planning problems: seeded start/goal pairs free (with clearance) in every representation,
preferring pairs whose straight motion collides in the raw scan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from worldmodel.errors import InputError

from .config import (
    BASELINE,
    CANDIDATES_PER_PROBLEM,
    DEFAULT_CLEARANCE,
    PAIRS_PER_PROBLEM,
    Checker,
)

if TYPE_CHECKING:
    from planning.collision.screened import TruthScene
    from planning.robots import Robot

@dataclass(frozen=True)
class Problem:
    """A start/goal pair free (with clearance) in every representation.

    ``straight_collides``: the straight motion between them collides in the raw scan
    (the planner has work to do).
    """

    start: list[float]
    goal: list[float]
    straight_collides: bool

    def to_dict(self) -> dict:
        return {"start": self.start, "goal": self.goal, "straight_collides": self.straight_collides}


def free_in_all(checkers: dict[str, Checker], robot: Robot, qs: np.ndarray, clearance: float) -> np.ndarray:
    """(B,) bool: valid (bounds, self-collision) and at least ``clearance`` from the scene
    in every checker."""
    ok = np.ones(len(qs), dtype=bool)
    valid = {name: c.validity_checker(robot) for name, c in checkers.items()}
    for i, q in enumerate(qs):
        for name, c in checkers.items():
            if not valid[name](q):
                ok[i] = False
                break
            if clearance > 0 and c.distance(robot, q) < clearance:
                ok[i] = False
                break
    return ok


def make_problems(checkers: dict[str, Checker], robot: Robot, n: int, seed: int,
                  clearance: float = DEFAULT_CLEARANCE, baseline: str = BASELINE,
                  truth: TruthScene | None = None) -> list[Problem]:
    """``n`` seeded start/goal pairs free in every checker (and outside the ground truth's
    solids, when ``truth`` is given), preferring pairs whose straight motion collides in
    ``baseline``.

    Raises
    ------
    InputError
        When fewer than ``2 n`` free configurations turn up (a scene the robot does not fit).
    """
    from planning.planner import default_resolution

    rng = np.random.default_rng([seed, 2])
    pool: list[np.ndarray] = []
    drawn = 0
    budget = CANDIDATES_PER_PROBLEM * n * 50
    # cheap pre-filter: the fast model checker first, then every representation
    pre = checkers.get("model_fast")
    while len(pool) < CANDIDATES_PER_PROBLEM * n // 4 + 2 * n and drawn < budget:
        qs = robot.random_configurations(rng, 4 * n)
        drawn += len(qs)
        if pre is not None:
            qs = qs[~pre.collide_batch(robot, qs)]
        if truth is not None and len(qs):
            qs = qs[~truth.collide_batch(robot, qs)]
        ok = free_in_all(checkers, robot, qs, clearance)
        pool.extend(qs[ok])
    if len(pool) < 2 * n:
        raise InputError(f"only {len(pool)} of {drawn} sampled configurations of robot {robot.name} are free "
                         f"(clearance {clearance} m) in every representation; {2 * n} needed")
    base = checkers[baseline]
    res = default_resolution(robot)
    used = np.zeros(len(pool), dtype=bool)
    hard: list[Problem] = []
    easy: list[Problem] = []
    order = rng.permutation(len(pool))
    tries = 0
    for a_i in range(len(order)):
        if len(hard) >= n or tries >= PAIRS_PER_PROBLEM * n:
            break
        a = order[a_i]
        if used[a]:
            continue
        for b_i in range(a_i + 1, len(order)):
            b = order[b_i]
            if used[b]:
                continue
            tries += 1
            ok, _ = base.motion_valid(robot, pool[a], pool[b], res)
            p = Problem(pool[a].tolist(), pool[b].tolist(), not ok)
            if not ok:
                hard.append(p)
                used[a] = used[b] = True
                break
            if len(easy) < n:
                easy.append(p)
            if tries >= PAIRS_PER_PROBLEM * n:
                break
    problems = hard[:n]
    for p in easy:
        if len(problems) >= n:
            break
        problems.append(p)
    # easy pairs may share configurations with each other; with no hard pair at all the
    # pool still gives n distinct pairs
    k = 0
    while len(problems) < n:
        problems.append(Problem(pool[order[k]].tolist(), pool[order[k + 1]].tolist(), False))
        k += 2
    return problems

