"""planning.bench: the ``worldmodel bench`` benchmark (model vs raw scan vs octree).

It owns the benchmark's configuration and defaults (``config``), its scenes and
representations (``scenes``), the collision-cost timing (``timing``), the planning problems
(``problems``), the planning runs and the whole measurement (``run``), the results.json
document (``results``, ``stats``), the reports (``report``: CSV, Markdown, plain text, OMPL
logs through ``omplog``, PNG plots through ``plots``), the Dask batch bench (``batch``) and
the command handlers (``command``, the only module that reads parsed arguments; ``python
-m planning.bench`` runs its ``main``). It may import ``worldmodel``, ``fixtures`` (simulated
scenes with ground truth), ``planning.collision``, ``planning.robots``, ``planning.planner``
and ``planning.validate``; nothing in ``planning`` outside the commands imports it. The
names below load their module on first use, so ``planning.bench.config`` (the option
defaults) stays cheap to import for the command parser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the names for type checkers; at run time __getattr__ loads them
    from .command import config_from_args, main, run_batch_bench, run_bench
    from .config import (
        BASELINE,
        DEFAULTS,
        FIXTURE_SCENES,
        MODEL_SOURCES,
        NEAR_BAND,
        QUICK,
        REPRESENTATIONS,
        BenchConfig,
    )
    from .problems import Problem, make_problems
    from .report import CSV_COLUMNS, combined_markdown, print_summary, write_outputs
    from .run import BenchResult, run_benchmark, run_planning
    from .scenes import BenchScene, bench_robot, build_representations, load_bench_scene
    from .timing import MOTION_FRACTION, digest, sample_motions, sample_query_sets

#: Public name -> the module of this package that defines it.
_HOME = {
    "config_from_args": "command",
    "main": "command",
    "run_batch_bench": "command",
    "run_bench": "command",
    "BASELINE": "config",
    "DEFAULTS": "config",
    "FIXTURE_SCENES": "config",
    "MODEL_SOURCES": "config",
    "NEAR_BAND": "config",
    "QUICK": "config",
    "REPRESENTATIONS": "config",
    "BenchConfig": "config",
    "Problem": "problems",
    "make_problems": "problems",
    "CSV_COLUMNS": "report",
    "combined_markdown": "report",
    "print_summary": "report",
    "write_outputs": "report",
    "BenchResult": "run",
    "run_benchmark": "run",
    "run_planning": "run",
    "BenchScene": "scenes",
    "bench_robot": "scenes",
    "build_representations": "scenes",
    "load_bench_scene": "scenes",
    "MOTION_FRACTION": "timing",
    "digest": "timing",
    "sample_motions": "timing",
    "sample_query_sets": "timing",
}

__all__ = [
    "BASELINE",
    "CSV_COLUMNS",
    "DEFAULTS",
    "FIXTURE_SCENES",
    "MODEL_SOURCES",
    "MOTION_FRACTION",
    "NEAR_BAND",
    "QUICK",
    "REPRESENTATIONS",
    "BenchConfig",
    "BenchResult",
    "BenchScene",
    "Problem",
    "bench_robot",
    "build_representations",
    "combined_markdown",
    "config_from_args",
    "digest",
    "load_bench_scene",
    "main",
    "make_problems",
    "print_summary",
    "run_batch_bench",
    "run_bench",
    "run_benchmark",
    "run_planning",
    "sample_motions",
    "sample_query_sets",
    "write_outputs",
]


def __getattr__(name: str) -> Any:
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
