"""The console script's quick exit after ``plan`` (worldmodel.quickexit): the same exit codes,
complete stdout and stderr through pipes, the path written, exit handlers run; not taken
while other threads are alive, and never by in-process callers of main()."""

import json
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from worldmodel import quickexit
from worldmodel.model import WorldModel
from worldmodel.primitives import Box


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    path = tmp_path_factory.mktemp("quickexit") / "wall.json"
    box = Box(id=0, inliers=100, rms=0.001, center=np.array([0.0, 0.0, 0.5]), size=np.array([0.2, 1.0, 1.0]))
    WorldModel([box]).save(path)
    return path


def _plan(model, out, start, extra=()):
    cmd = [sys.executable, "-m", "worldmodel", "--quiet", "plan", str(model), "--robot", "sphere:0.1",
           f"--start={start}", "--goal=0.5,0,0.5", "--bounds=-1,-1,0,1,1,1", "--time", "1", "-o", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_plan_through_the_console_script_exits_as_main_returns(wall, tmp_path):
    out = tmp_path / "path.json"
    done = _plan(wall, out, "-0.5,0,0.5")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # nothing from a skipped teardown (nanobind's leak report, ...)
    lines = done.stdout.splitlines()
    assert lines[0].startswith("solved: exact") and lines[-1] == f"wrote {out}"
    path = json.loads(out.read_text())
    assert path["solved"] and len(path["states"]) >= 3  # around the wall, not through it
    # no path (the start inside the wall): exit 3 and its one line, also through the quick exit
    done = _plan(wall, tmp_path / "none.json", "0,0,0.5")
    assert done.returncode == 3
    assert done.stderr.count("\n") == 1 and "start configuration is in collision" in done.stderr
    assert json.loads((tmp_path / "none.json").read_text())["solved"] is False


def test_run_keeps_exit_handlers_and_the_code(wall, tmp_path):
    script = textwrap.dedent(f"""
        import atexit, sys
        atexit.register(lambda: print("exit handler ran", flush=True))
        sys.argv = ["worldmodel", "--quiet", "plan", {str(wall)!r}, "--robot", "sphere:0.1", "--start=0,0,0.5",
                    "--goal=0.5,0,0.5", "--bounds=-1,-1,0,1,1,1", "-o", {str(tmp_path / "p.json")!r}]
        from worldmodel.cli import run
        run()
        print("not reached")
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == 3
    assert done.stdout.splitlines()[-1] == "exit handler ran" and "not reached" not in done.stdout


def test_not_taken_while_threads_run_or_in_process(wall, tmp_path, capsys):
    from worldmodel.cli import main

    assert main(["--quiet", "plan", str(wall), "--robot", "sphere:0.1", "--start=-0.5,0,0.5", "--goal=0.5,0,0.5",
                 "--bounds=-1,-1,0,1,1,1", "-o", str(tmp_path / "p.json")]) == 0  # and this process goes on
    capsys.readouterr()
    quickexit.request()
    stop = threading.Event()
    worker = threading.Thread(target=stop.wait)
    worker.start()
    try:
        assert not quickexit.requested()  # a thread to join: the normal exit
    finally:
        stop.set()
        worker.join()
    assert quickexit.requested() == (threading.active_count() == 1)
