"""OMPL benchmark logs: the text format of ``ompl::tools::Benchmark::saveResultsToFile``.

The logs this module writes are read by OMPL's own ``ompl_benchmark_statistics.py`` into a
Planner Arena database, so results can be compared with any other OMPL benchmark.
"""

from __future__ import annotations

import math
import os
import platform
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from worldmodel.atomic import write_text

# OMPL's property types: REAL, INTEGER, BOOLEAN, ENUM, VARCHAR(...)
RUN_PROPERTIES: tuple[tuple[str, str], ...] = (
    ("time", "REAL"),
    ("solved", "BOOLEAN"),
    ("approximate solution", "BOOLEAN"),
    ("solution length", "REAL"),
    ("solution clearance", "REAL"),
    ("graph states", "INTEGER"),
    ("valid segment fraction", "REAL"),
    ("validity checks", "INTEGER"),
    ("collision check us", "REAL"),
    ("valid against raw", "BOOLEAN"),
    ("status", "ENUM"),
    ("simplification time", "REAL"),
    ("motion checks", "INTEGER"),
    ("problem", "INTEGER"),
)
STATUS_ENUM = ("status", ("unknown status", "invalid start", "invalid goal", "unrecognized goal type",
                          "timeout", "approximate solution", "exact solution", "crash", "abort", "infeasible"))


def status_index(status: str) -> int:
    """Index of an OMPL planner status text in :data:`STATUS_ENUM`."""
    s = status.strip().lower()
    for i, name in enumerate(STATUS_ENUM[1]):
        if s.startswith(name):
            return i
    return 0


@dataclass
class PlannerRuns:
    """All runs of one planner: a list of dicts keyed by the names of :data:`RUN_PROPERTIES`."""

    name: str
    settings: dict[str, tuple[str, object]] = field(default_factory=dict)  # name -> (TYPE, value)
    runs: list[dict[str, object]] = field(default_factory=list)


def _fmt(value: object, kind: str) -> str:
    if value is None:
        return ""
    if kind == "BOOLEAN":
        return "1" if value else "0"
    if kind == "INTEGER" or kind == "ENUM":
        return str(int(value))  # type: ignore[arg-type]
    v = float(value)  # type: ignore[arg-type]
    return "inf" if math.isinf(v) else ("nan" if math.isnan(v) else repr(v))


def format_log(experiment: str, planners: Sequence[PlannerRuns], *, time_limit: float, seed: int,
               total_seconds: float, setup: str = "", memory_limit_mb: float = 0.0,
               experiment_properties: dict[str, tuple[str, object]] | None = None) -> str:
    """The text of one OMPL benchmark log (one experiment, several planners)."""
    import ompl

    version = getattr(ompl, "__version__", None) or "2.0.0"
    props = experiment_properties or {}
    runs_per = max((len(p.runs) for p in planners), default=0)
    lines = [
        f"OMPL version {version}",
        # OMPL's reader takes the last token as the name: no spaces.
        f"Experiment {'_'.join(experiment.split())}",
        f"{len(props)} experiment properties",
        *[f"{k} {t} = {_fmt(v, t) if t != 'VARCHAR(512)' else v}" for k, (t, v) in props.items()],
        f"Running on {socket.gethostname() or 'localhost'}",
        f"Starting at {time.strftime('%Y-%m-%d %H:%M:%S')}",
        "<<<|", setup.rstrip("\n"), "|>>>",
        "<<<|", f"{platform.processor() or platform.machine()} x {os.cpu_count()} cores", "|>>>",
        f"{seed} is the random seed",
        f"{time_limit} seconds per run",
        f"{memory_limit_mb} MB per run",
        f"{runs_per} runs per planner",
        f"{total_seconds} seconds spent to collect the data",
        "1 enum types",
        "|".join((STATUS_ENUM[0], *STATUS_ENUM[1])),
        f"{len(planners)} planners",
    ]
    for p in planners:
        lines.append(p.name)
        lines.append(f"{len(p.settings)} common properties")
        lines.extend(f"{k} {t} = {v}" for k, (t, v) in p.settings.items())
        lines.append(f"{len(RUN_PROPERTIES)} properties for each run")
        lines.extend(f"{name} {kind}" for name, kind in RUN_PROPERTIES)
        lines.append(f"{len(p.runs)} runs")
        for r in p.runs:
            lines.append("".join(_fmt(r.get(name), kind) + "; " for name, kind in RUN_PROPERTIES))
        lines.append(".")
    return "\n".join(lines) + "\n"


def write_log(path: str | os.PathLike, experiment: str, planners: Sequence[PlannerRuns], **kw) -> None:
    """Write :func:`format_log` atomically to ``path``."""
    write_text(path, format_log(experiment, planners, **kw))
