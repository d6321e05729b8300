"""``worldmodel plan`` exits 3 with one line saying why when it finds no path (start or goal
in collision, time limit), 0 with a path; OMPL's own log only with --verbose."""

import json

import pytest

from worldmodel.cli import main
from worldmodel.model import WorldModel
from worldmodel.primitives import Box


def _model(tmp_path, closed: bool = False):
    """A room split by a wall at x = 1: with a gap near y = 1.7, or closed."""
    if closed:
        prims = [Box(id=0, center=[1.0, 1.0, 0.5], size=[0.1, 2.4, 1.4])]
    else:
        prims = [Box(id=0, center=[1.0, 0.7, 0.5], size=[0.1, 1.4, 1.0]),
                 Box(id=1, center=[1.0, 1.95, 0.5], size=[0.1, 0.1, 1.0])]
    path = tmp_path / ("closed.json" if closed else "wall.json")
    WorldModel(primitives=prims).save(path)
    return str(path)


def _plan(tmp_path, model, start, goal, *extra):
    out = tmp_path / "path.json"
    code = main(["plan", model, "--robot", "sphere:0.1", f"--start={start}", f"--goal={goal}",
                 "--bounds", "0,0,0.2,2,2,0.8", "-o", str(out), *extra])
    return code, json.loads(out.read_text())


def _reason(capfd) -> str:
    err = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err  # one line, nothing from OMPL
    assert err[0].startswith("worldmodel plan: no path: ")
    return err[0]


@pytest.mark.parametrize("which", ["start", "goal"])
def test_start_or_goal_in_collision_exits_3_at_once(tmp_path, capfd, which):
    inside, free = "1.0,0.5,0.5", "0.5,0.5,0.5"
    start, goal = (inside, free) if which == "start" else (free, inside)
    code, d = _plan(tmp_path, _model(tmp_path), start, goal, "--time", "30")
    assert code == 3
    line = _reason(capfd)
    assert f"the {which} configuration is in collision with the model" in line
    assert d["solved"] is False and d["states"] == [] and d["seconds"] < 1.0  # not the 30 s limit


def test_clearance_is_named_in_the_reason(tmp_path, capfd):
    # the goal sphere (r 0.1) is 0.01 m from the wall's face at x = 0.95: free, but too close
    code, _ = _plan(tmp_path, _model(tmp_path), "0.5,0.5,0.5", "0.84,0.5,0.5", "--clearance", "0.02")
    assert code == 3
    assert "closer than --clearance 0.02 m" in _reason(capfd)


def test_time_limit_exits_3(tmp_path, capfd):
    code, d = _plan(tmp_path, _model(tmp_path, closed=True), "0.5,0.5,0.5", "1.5,0.5,0.5", "--time", "0.2")
    assert code == 3
    assert "time limit of 0.2 s" in _reason(capfd)
    assert d["exact"] is False


def test_solved_exits_0_and_ompl_speaks_only_when_verbose(tmp_path, capfd):
    model = _model(tmp_path)
    code, d = _plan(tmp_path, model, "0.5,0.5,0.5", "1.5,0.5,0.5")
    assert code == 0 and d["exact"] is True
    assert capfd.readouterr().err.strip() == ""
    code, _ = _plan(tmp_path, model, "0.5,0.5,0.5", "1.5,0.5,0.5", "--verbose")
    assert code == 0
    got = capfd.readouterr()
    assert "RRTConnect" in got.out + got.err  # OMPL's info log (it writes to stdout)
