"""Certified motion checks (conservative advancement) answer exactly as the dense check at
the same resolution, with fewer evaluated states; compiled shortcutting keeps paths valid."""

import numpy as np
import pytest

from fixtures.kinds import every_kind
from planning.collision import FastChecker
from planning.planner import plan
from planning.robots import make_robot
from worldmodel.errors import InputError


def _model():
    # a table top under the arm's reach, a tilted box, a post and a ball around it
    return every_kind()[:4]


@pytest.fixture(scope="module")
def checkers():
    prims = _model()
    return {"spheres": FastChecker(prims), "capsules": FastChecker(prims, cover="capsules")}


def _robot(spec):
    robot = make_robot(spec)
    if spec == "panda":
        # mounted 5 cm above the table top: the lower links stay close to it
        return make_robot("panda", base=[0.0, 0.0, 0.05])
    return robot.with_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])


def _near_starts(robot, fast, rng, n, near=0.06):
    """Valid configurations whose cover is within ``near`` metres of the model."""
    valid = fast.validity_checker(robot)
    out = []
    while len(out) < n:
        qs = robot.random_configurations(rng, 200)
        for q in qs:
            if valid(q) and fast.min_distance(robot, q) < near:
                out.append(q)
    return out[:n]


@pytest.mark.parametrize("spec", ["sphere:0.1", "box:0.3,0.2,0.1", "panda"])
@pytest.mark.parametrize("cover", ["spheres", "capsules"])
def test_certified_motion_checks_answer_as_dense_checks(checkers, rng, spec, cover):
    """Property: on motions from random poses near obstacles (contact within 6 cm) to random
    goals at random fractions of the way, the certified check never accepts a motion the
    dense check at the same resolution rejects, and rejects none it accepts (every state of
    the dense check is evaluated or certified); it evaluates at most the dense check's
    states plus the start."""
    robot = _robot(spec)
    fast = checkers[cover]
    starts = _near_starts(robot, fast, rng, 40)
    verdicts = {True: 0, False: 0}
    saved = 0
    for clearance in (0.0, 0.03):
        for a in starts:
            b = robot.random_configurations(rng, 1)[0]
            for f in (0.05, 0.3, 1.0):
                g = a + f * (b - a) if robot.space != "se3" else b
                res = 0.01
                dense_ok, dense_n = fast.motion_valid(robot, a, g, res, clearance)
                if clearance > 0 and not fast.validity_checker(robot, clearance)(a):
                    continue
                cert_ok, cert_n = fast.certified_motion_valid(robot, a, g, res, clearance)
                assert cert_ok == dense_ok, (a.tolist(), g.tolist(), clearance)
                n_states = len(np.atleast_1d(fast_motion_states(fast, robot, a, g, res)))
                assert cert_n <= n_states + 1
                verdicts[dense_ok] += 1
                if dense_ok:
                    saved += n_states - cert_n
    # both verdicts occur, so the property is exercised both ways
    assert verdicts[True] > 10 and verdicts[False] > 10
    # and certification saves evaluations on the valid motions (observed: thousands over the
    # sample for every robot and cover; zero would mean it never certifies a state)
    assert saved > 0


def fast_motion_states(fast, robot, a, g, res):
    from planning.collision import motion_parameters

    return motion_parameters(robot, a, g, res)


def test_certified_check_evaluates_an_invalid_start():
    ball = make_robot("sphere:0.1").with_bounds([-1, -1, 0], [1, 1, 1])
    fast = FastChecker(_model())
    inside = [0.0, -0.6, 0.5]  # in the ball obstacle
    ok, n = fast.certified_motion_valid(ball, inside, [0.9, 0.9, 1.0], 0.01)
    assert not ok and n == 2  # the free end first, then the start


@pytest.mark.parametrize("spec", ["sphere:0.1", "panda"])
def test_shortcut_keeps_paths_valid_shorter_and_deterministic(rng, spec):
    robot = _robot(spec)
    fast = FastChecker(_model())
    r = plan(robot, fast, *_problem(robot, fast, rng), time_limit=5.0, seed=3, simplify=False)
    assert r.exact and len(r.states) > 2
    states = np.array(r.states)
    res = r.resolution
    out, motions, evaluated = fast.shortcut(robot, states, res, seed=7)
    again = fast.shortcut(robot, states, res, seed=7)[0]
    np.testing.assert_array_equal(out, again)
    np.testing.assert_array_equal(out[0], states[0])
    np.testing.assert_array_equal(out[-1], states[-1])
    assert motions > 0 and evaluated > 0

    def length(p):
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    assert length(out) <= length(states) + 1e-12
    valid = fast.validity_checker(robot)
    for a, b in zip(out[:-1], out[1:]):
        assert valid(a) and fast.motion_valid(robot, a, b, res)[0]
    dense = fast.shortcut(robot, states, res, seed=7, certified=False)[0]
    for a, b in zip(dense[:-1], dense[1:]):
        assert fast.motion_valid(robot, a, b, res)[0]


def _problem(robot, fast, rng):
    """A start and goal, both valid, whose straight motion collides."""
    valid = fast.validity_checker(robot)
    while True:
        a, b = robot.random_configurations(rng, 2)
        if valid(a) and valid(b) and not fast.motion_valid(robot, a, b, 0.01)[0]:
            return a, b


def test_planner_modes_on_the_fast_checker(rng):
    robot = _robot("panda")
    fast = FastChecker(_model())
    a, b = _problem(robot, fast, rng)
    for mc, simp in (("certified", "compiled"), ("dense", "ompl"), ("dense", "compiled"), ("auto", "auto")):
        r = plan(robot, fast, a, b, time_limit=5.0, seed=1, motion_check=mc, simplifier=simp)
        assert r.exact
        for p, q in zip(r.states[:-1], r.states[1:]):
            assert fast.motion_valid(robot, p, q, r.resolution)[0]
    with pytest.raises(InputError, match="motion check"):
        plan(robot, fast, a, b, motion_check="sometimes")
    with pytest.raises(InputError, match="simplifier"):
        plan(robot, fast, a, b, simplifier="magic")


def test_link_culled_sphere_queries_are_exactly_the_plain_ones(rng):
    """spheres_min_linked and spheres_min_each (link culling) return exactly spheres_min's
    minimum, over all spheres and per sphere, at caps from contact to unbounded."""
    from planning.kernels import (
        S_LK_LOCAL,
        S_LK_ORDER,
        S_LK_R,
        S_LK_START,
        spheres_min,
        spheres_min_each,
        spheres_min_linked,
    )

    robot = _robot("panda")
    fast = FastChecker(_model())
    fb, ib = fast.program(robot)

    def ints(slot):
        o, *dims = (int(v) for v in ib[5 * slot:5 * slot + 5])
        return ib[o:o + int(np.prod(dims))]

    def floats(slot, shape):
        o, *dims = (int(v) for v in ib[5 * slot:5 * slot + 5])
        return fb[o:o + int(np.prod(dims))].reshape(shape)

    start, order = ints(S_LK_START), ints(S_LK_ORDER)
    radius = floats(S_LK_R, (-1,))
    local = floats(S_LK_LOCAL, (-1, 3))
    links = robot.link_transforms_batch(robot.random_configurations(rng, 200))
    idx = fast._moving(robot)
    centres_local = np.asarray(robot.sphere_centres_local)[idx]
    radii = np.ascontiguousarray(np.asarray(robot.sphere_radii)[idx])
    sphere_links = np.asarray(robot.sphere_links)[idx]
    group_links = [sphere_links[order[start[g]]] for g in range(len(radius))]
    g = fast._geometry
    for T in links:
        c = np.ascontiguousarray(np.einsum("kij,kj->ki", T[sphere_links, :3, :3], centres_local) + T[sphere_links, :3, 3])
        lc = np.ascontiguousarray(np.einsum("kij,kj->ki", T[group_links, :3, :3], local) + T[group_links, :3, 3])
        for cap in (0.0, 0.05, np.inf):
            plain = spheres_min(c, radii, *g, cap, -np.inf)
            assert spheres_min_linked(c, radii, lc, radius, start, order, *g, cap, -np.inf) == plain
        each = np.full(len(radii), np.inf)
        assert spheres_min_each(c, radii, each.copy(), each, lc, radius, start, order, *g, -np.inf)
        per = [spheres_min(c[k:k + 1], radii[k:k + 1], *g, np.inf, -np.inf) for k in range(len(radii))]
        np.testing.assert_array_equal(each, per)
