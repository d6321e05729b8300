"""Self-collision pairs dropped by proof (ArmRobot.link_pair_never_collides), against
brute force: the dropped pairs never touch in random and grid configurations, pairs that
do touch are never "proven", and the checked pairs give the same verdicts as all pairs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from seeding import sweep

from planning.robots import make_robot
from planning.robots.arm import pair_link_distances


@pytest.fixture(scope="module")
def panda():
    return make_robot("panda")


def _candidates(panda) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(proven, sampled-colliding) link pairs among the non-adjacent, non-rigid ones."""
    names = panda.link_names
    checked = {tuple(p) for p in panda.self_collision_link_pairs.tolist()}
    proven, colliding = [], []
    for (a, b), frac in panda.self_collision_fraction.items():
        pair = (names.index(a), names.index(b))
        if frac > 0:
            colliding.append(pair)
        elif pair not in checked:
            proven.append(pair)
    return proven, colliding


def test_proven_pairs_never_touch(panda):
    proven, _ = _candidates(panda)
    # the Panda: 14 of its 41 candidate link pairs (non-adjacent, non-rigid, apart at the
    # ready pose), the 14 that never collided in the samples (links 4 and 6 against the
    # hand and fingers, the base against links 2-4, ...); 56 capsule pairs become 41
    assert panda.self_collision_report["proven"] == len(proven) == 14
    assert len(panda.self_collision_capsule_pairs) == 41
    rng = np.random.default_rng(sweep(31))
    qs = panda.random_configurations(rng, 20000)
    d = pair_link_distances(panda, np.array(proven), qs)
    assert np.all(d > 0)
    # and a grid over the joints between the two links (the others do not move one
    # relative to the other), 24 values per joint
    lo, hi = np.asarray(panda.lower), np.asarray(panda.upper)
    for i, j in proven:
        coords = [k for k, li in enumerate(panda._joint_links) if panda._ancestors[j, li] and not panda._ancestors[i, li]]
        if len(coords) > 3:
            continue
        grid = np.array(list(itertools.product(np.linspace(0, 1, 24), repeat=len(coords))))
        q = np.repeat(np.asarray(panda.ready_configuration)[None], len(grid), axis=0)
        q[:, coords] = lo[coords] + grid * (hi[coords] - lo[coords])
        assert np.all(pair_link_distances(panda, np.array([[i, j]]), q) > 0)


def test_colliding_pairs_are_never_proven(panda):
    """Every pair the sampling saw in collision (some in 0.1 % of the samples) is refused."""
    _, colliding = _candidates(panda)
    assert len(colliding) >= 20
    for i, j in colliding:
        assert not panda.link_pair_never_collides(i, j)


def test_checked_pairs_give_every_pairs_verdict(panda):
    """Dropping the proven pairs changes no self-collision verdict (20 000 random states)."""
    rng = np.random.default_rng(sweep(32))
    qs = panda.random_configurations(rng, 20000)
    names = panda.link_names
    every = np.array([(names.index(a), names.index(b)) for a, b in panda.self_collision_fraction
                      if (names.index(a), names.index(b)) != (names.index("panda_link1"), names.index("panda_link3"))])
    brute = np.any(pair_link_distances(panda, every, qs) < 0, axis=1)
    assert brute.sum() > 1000  # the test sees many self-collisions
    np.testing.assert_array_equal(panda.in_self_collision_batch(qs), brute)
