"""Our OMPL benchmark logs are read back by OMPL's own ompl_benchmark_statistics."""

import sqlite3

from planning.bench.omplog import PlannerRuns, write_log


def test_log_parsed_by_ompl_script(tmp_path, capsys):
    from ompl import tools as ot

    runs = [
        {"time": 0.12, "solved": True, "approximate solution": False, "solution length": 2.5,
         "graph states": 40, "validity checks": 1200, "collision check us": 1.5, "valid against raw": True, "status": 6},
        {"time": 1.0, "solved": False, "approximate solution": False, "solution length": None,
         "graph states": 400, "validity checks": 9000, "collision check us": 1.6, "valid against raw": None, "status": 4},
    ]
    planners = [PlannerRuns("geometric_RRTConnect", {"range": ("REAL", 0.0)}, runs),
                PlannerRuns("geometric_PRM", {}, runs[:1])]
    log = tmp_path / "model.log"
    write_log(log, "corner model", planners, time_limit=1.0, seed=7, total_seconds=1.2, setup="corner scene")
    db = tmp_path / "bench.db"
    ot.readBenchmarkLog(str(db), [str(log)], False)
    con = sqlite3.connect(db)
    (name, seed, limit), = con.execute("SELECT name, seed, timelimit FROM experiments").fetchall()
    assert (name, seed, limit) == ("corner_model", "7", 1.0)
    rows = con.execute(
        "SELECT plannerConfigs.name, time, solved, validity_checks, solution_length FROM runs "
        "JOIN plannerConfigs ON runs.plannerid = plannerConfigs.id ORDER BY runs.id").fetchall()
    assert rows == [("geometric_RRTConnect", 0.12, 1, 1200, 2.5), ("geometric_RRTConnect", 1.0, 0, 9000, None),
                    ("geometric_PRM", 0.12, 1, 1200, 2.5)]
    statuses = dict(con.execute("SELECT value, description FROM enums WHERE name='status'").fetchall())
    assert statuses[6] == "exact solution"
