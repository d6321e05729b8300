"""The advance motion check (per-element conservative advancement, planning.kernels.advance_check)
gives the dense check's verdict at the same states, from fewer evaluated states; its motion
bounds hold against dense sampling; plans with it are the dense check's plans."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fixtures.kinds import every_kind
from planning.collision import FastChecker
from planning.collision.motion import motion_parameters
from planning.kernels import S_V_LEVER, S_V_PROF, advance_count, pair_levers, program_view
from planning.planner import default_resolution
from planning.robots import make_robot
from planning.robots.base import capsule_pair_distances


def _model():
    # a table top under the arm's reach, a tilted box, a post and a ball around it
    return every_kind()[:4]


@pytest.fixture(scope="module")
def fast():
    return FastChecker(_model())


def _robot(spec):
    if spec == "panda":
        # mounted 5 cm above the table top: the lower links stay close to it
        return make_robot("panda", base=[0.0, 0.0, 0.05])
    return make_robot(spec).with_bounds([-1.0, -1.0, 0.0], [1.0, 1.0, 1.2])


def _near_starts(robot, fast, rng, n, near=0.06):
    """Valid configurations whose cover is within ``near`` metres of the model."""
    valid = fast.validity_checker(robot)
    out = []
    while len(out) < n:
        for q in robot.random_configurations(rng, 200):
            if valid(q) and fast.min_distance(robot, q) < near:
                out.append(q)
    return out[:n]


@pytest.mark.parametrize("spec", ["sphere:0.1", "panda"])
def test_advance_check_gives_the_dense_verdict(fast, rng, spec):
    """Property: on motions from random poses near obstacles (within 6 cm) to random goals at
    random fractions of the way, at the planner's resolution and coarser ones, with and
    without clearance, the advance check accepts exactly the motions the dense check at the
    same resolution accepts (never one it rejects: every dense state is evaluated or
    certified), evaluates at most the dense states plus the start, and with ``check_start``
    also rejects an invalid start."""
    robot = _robot(spec)
    starts = _near_starts(robot, fast, rng, 25)
    verdicts = {True: 0, False: 0}
    saved = 0
    for clearance in (0.0, 0.03):
        valid = fast.validity_checker(robot, clearance)
        for res in (default_resolution(robot, clearance), 0.05):
            for a in starts:
                b = robot.random_configurations(rng, 1)[0]
                for f in (0.05, 0.3, 1.0):
                    g = a + f * (b - a)
                    dense_ok, dense_n = fast.motion_valid(robot, a, g, res, clearance)
                    ok, n = fast.advance_motion_valid(robot, a, g, res, clearance)
                    assert ok == dense_ok, (a.tolist(), g.tolist(), res, clearance)
                    states = motion_parameters(robot, a, g, res)
                    assert n <= len(np.atleast_1d(states)) + 1
                    start_ok, _ = fast.advance_motion_valid(robot, a, g, res, clearance, check_start=True)
                    assert start_ok == (dense_ok and valid(a))
                    verdicts[dense_ok] += 1
                    if dense_ok:
                        saved += dense_n - n
    # both verdicts occur, so the property is exercised both ways (worst over seeds 0-4 and
    # both robots: 106 accepted, 121 rejected of 300; the threshold leaves 5x)
    assert verdicts[True] > 20 and verdicts[False] > 20
    # and the advance check saves evaluations on the valid motions (worst over seeds 0-4: 811
    # states for the ball, 1 905 for the Panda; none would mean it never certifies a stretch)
    assert saved > 100


def test_motion_bounds_hold_against_dense_sampling(fast, rng):
    """The bounds the advance check certifies with: each checked sphere's displacement profile
    bounds its centre's path length between any two parameters, and each self-collision
    pair's lever bound bounds how fast its capsules' distance changes, both measured at 2 000
    steps along random Panda motions (observed over seeds 0-4: the profile at least 1.19x and
    typically 1.8x the centre's whole path, the spheres' radii included in it; the levers at
    least 1.25x and typically 6-8x the fastest change of a pair's distance)."""
    robot = _robot("panda")
    fb, ib = fast.program(robot)
    keep = fast._moving(robot)
    prof_view = program_view(fb, ib, S_V_PROF, 2)
    lever_view = program_view(fb, ib, S_V_LEVER, 1)
    pairs = np.asarray(robot.self_collision_capsule_pairs).reshape(-1, 2)
    t = np.linspace(0.0, 1.0, 2001)
    for a, b in zip(robot.random_configurations(rng, 12), robot.random_configurations(rng, 12)):
        _, m = advance_count(a, b, 0.01, fb, ib)
        prof = prof_view[: m + 1].copy()
        pair_levers(a, b, fb, ib)
        lever = lever_view.copy()
        qs = a[None] + t[:, None] * (b - a)[None]
        centres = robot.spheres_batch(qs)[0][:, keep]
        steps = np.linalg.norm(np.diff(centres, axis=0), axis=2)
        travelled = np.vstack([np.zeros(len(keep)), np.cumsum(steps, axis=0)])
        knots = np.linspace(0.0, 1.0, m + 1)
        for e, k in enumerate(keep):
            bound = np.interp(t, knots, prof[:, k])
            # the path length between any two parameters: the profile's increment covers it
            assert np.all(np.diff(bound) >= np.diff(travelled[:, e]) - 1e-12)
        d = capsule_pair_distances(robot, pairs, qs)
        rate = np.abs(np.diff(d, axis=0)) / np.diff(t)[:, None]
        speed = lever[0::2] + lever[1::2]
        assert np.all(rate.max(axis=0) <= speed * (1 + 1e-9) + 1e-9), (rate.max(axis=0) / speed).max()


_PLANS = """
import json, sys
import numpy as np
sys.path.insert(0, "tests")
from test_advance import _model, _robot
from planning.collision import FastChecker
from planning.planner import plan, restart_ompl_stream

spec = sys.argv[1]
robot, fast = _robot(spec), FastChecker(_model())
rng = np.random.default_rng(int(sys.argv[2]))
valid = fast.validity_checker(robot)
while True:
    a, b = robot.random_configurations(rng, 2)
    if valid(a) and valid(b) and not fast.motion_valid(robot, a, b, 0.01)[0]:
        break
out = {}
for mode in ("auto", "dense", "auto-again"):
    restart_ompl_stream(0)
    r = plan(robot, fast, a, b, time_limit=5.0, seed=0, motion_check=mode.split("-")[0])
    out[mode] = {"exact": r.exact, "states": r.states, "checks": r.validity_checks, "resolution": r.resolution}
out["segments_dense_valid"] = all(fast.motion_valid(robot, p, q, out["auto"]["resolution"])[0]
                                  for p, q in zip(out["auto"]["states"][:-1], out["auto"]["states"][1:]))
for k in ("compiled", "compiled-again"):
    restart_ompl_stream(0)
    r = plan(robot, fast, a, b, time_limit=5.0, seed=0, engine="compiled")
    out[k] = {"exact": r.exact, "states": r.states}
print(json.dumps(out))
"""


@pytest.mark.parametrize("spec", ["sphere:0.1", "panda"])
def test_plans_with_the_advance_check_are_the_dense_plans(spec):
    """The planner's default (``auto``: the advance check and shortcuts on it) plans exactly
    the paths of ``motion_check="dense"`` (the same verdicts, so the same OMPL run and the same
    shortcuts) from fewer evaluated states, reproducibly under the seed; the compiled engine
    likewise. Every segment passes the dense check. (In a fresh process: OMPL's seed can be
    set once per process, and this suite's other planning tests rely on theirs.)"""
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run([sys.executable, "-c", _PLANS, spec, "4"], cwd=root, capture_output=True, text=True,
                          check=False, env={**os.environ, "PYTHONPATH": str(root)})
    assert done.returncode == 0, done.stderr[-2000:]
    runs = json.loads(done.stdout.strip().splitlines()[-1])
    assert runs["auto"]["exact"] and runs["dense"]["exact"]
    assert runs["auto"]["states"] == runs["dense"]["states"] == runs["auto-again"]["states"]
    assert runs["auto"]["checks"] == runs["auto-again"]["checks"] < runs["dense"]["checks"]
    assert runs["segments_dense_valid"]
    assert runs["compiled"]["exact"] and runs["compiled"]["states"] == runs["compiled-again"]["states"]
