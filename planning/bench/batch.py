"""The planning benchmark on a Dask cluster: one scene's problems in chunks, or many scenes.

One scene (``worldmodel bench SCENE -o DIR --workers N`` or ``--scheduler ADDR``): the client
builds the scene, times the collision queries (uncontended, as in a serial run) and draws
the problems; the planning of problems x representations x planners then goes out in
chunks of consecutive problems. python-fcl objects cannot be pickled, so a task carries the
benchmark's configuration and its problems, and each worker builds the scene and its five
representations itself, once per scene (:func:`worker_scene` keeps them for the worker's
later chunks). Every plan restarts OMPL's seed stream
(:func:`planning.planner.restart_ompl_stream`), so the records are those of a serial run of
the same seeds, timings aside.

Several scenes (``worldmodel bench SCENE SCENE... -o DIR``): one task per scene, each a whole
benchmark written to ``DIR/<scene>/`` by its worker, and ``DIR/summary.md`` over all of them
(the table of ``python -m planning.bench``). Serially in this process without an engine.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from planning.collision.screened import ScreenedMesh, TruthScene
from worldmodel.batch import run_tasks
from worldmodel.errors import InputError
from worldmodel.progress import silenced

from .config import BASELINE, BenchConfig, Checker
from .problems import Problem
from .report import combined_markdown, write_outputs
from .run import BenchResult, PlanningRunner, run_benchmark, run_planning
from .scenes import bench_robot, build_representations, load_bench_scene

if TYPE_CHECKING:
    from distributed import Client

    from planning.robots import Robot

#: Chunks per worker when the chunk size is not given: small enough to even out the
#: workers' loads (problems differ in cost), large enough to keep task overhead low. Measured
#: on 40 corner problems x 6 representations, 2 warm workers, idle machine, four rounds: 5
#: problems a chunk (4 per worker) 1.81x serial, 2 problems (10 per worker) 1.93x, 1 problem
#: 1.79x (median speed-ups).
CHUNKS_PER_WORKER = 10
#: Scenes a worker keeps built (each holds a raw mesh's BVH and an octree).
SCENES_KEPT = 4

_SCENES: dict[tuple, tuple] = {}


def load_kernels() -> None:
    """Load the planning layer's compiled (numba, cached) kernels: what each Dask worker of a
    batch benchmark does once when it joins (``batch_client(also_warm=load_kernels)``)."""
    import planning.kernels  # noqa: F401


def _scene_key(config: BenchConfig) -> tuple:
    return (config.scene, config.seed, config.rays, config.robot, tuple(config.base or ()), config.margin_k,
            config.octree_resolution, config.model_source)


def worker_scene(config: BenchConfig) -> tuple[Robot, dict[str, Checker], ScreenedMesh, TruthScene | None]:
    """The robot, representations, raw-path screen and ground truth of ``config``'s scene,
    built once per process (as :func:`planning.bench.run.run_benchmark` builds them)."""
    key = _scene_key(config)
    if key not in _SCENES:
        with silenced():
            scene = load_bench_scene(config.scene, config.seed, config.rays, config.model_source, config.units)
            robot = bench_robot(config.robot, scene, config.base)
            checkers = build_representations(scene, config.margin_k, config.octree_resolution, config.seed)
            screen = ScreenedMesh(checkers[BASELINE], scene.vertices, scene.faces, robot)
            truth = TruthScene(scene.sim) if scene.sim is not None else None
        while len(_SCENES) >= SCENES_KEPT:
            _SCENES.pop(next(iter(_SCENES)))
        _SCENES[key] = (robot, checkers, screen, truth)
    return _SCENES[key]


@dataclass(frozen=True)
class PlanChunk:
    """Consecutive problems of one benchmark, numbered from ``first_problem``."""

    config: BenchConfig
    first_problem: int
    problems: tuple[Problem, ...]


def plan_chunk(chunk: PlanChunk) -> dict[str, Any]:
    """Plan one chunk on this worker's copy of the scene: the records of
    :func:`planning.bench.run.run_planning` and the raw-path screen's counts."""
    from worldmodel.batch import worker_name

    cfg = chunk.config
    robot, checkers, screen, truth = worker_scene(cfg)
    s0, p0 = screen.screened, screen.passed
    with silenced():
        records = run_planning(checkers, robot, list(chunk.problems), cfg.planners, cfg.runs, cfg.time_limit,
                               cfg.seed, screen, truth, first_problem=chunk.first_problem, engine=cfg.engine)
    return {"records": records, "screened": screen.screened - s0, "passed": screen.passed - p0,
            "worker": worker_name()}


def workers_of(client: Client) -> int:
    try:
        return max(1, len(client.scheduler_info()["workers"]))
    except Exception:  # noqa: BLE001 - no scheduler info: plan as for one worker
        return 1


def chunked_planning(config: BenchConfig, client: Client | None, chunk: int | None = None) -> PlanningRunner:
    """A ``planning_runner`` for :func:`planning.bench.run.run_benchmark` that plans the problems
    in chunks on ``client`` (in this process, chunk by chunk, when ``client`` is None)."""

    def runner(checkers, robot, problems, planners, runs, time_limit, seed, screen, truth) -> list[dict]:
        n = len(problems)
        size = chunk or max(1, math.ceil(n / (CHUNKS_PER_WORKER * (workers_of(client) if client else 1))))
        cfg = replace(config, planners=list(planners), runs=int(runs), time_limit=float(time_limit), seed=int(seed))
        chunks = [PlanChunk(cfg, i, tuple(problems[i:i + size])) for i in range(0, n, size)]
        outs = run_tasks(plan_chunk, chunks, client, desc="plan chunks",
                         keys=[f"plan-{config.scene}-{c.first_problem}-{os.urandom(4).hex()}" for c in chunks])
        screen.screened += sum(o["screened"] for o in outs)
        screen.passed += sum(o["passed"] for o in outs)
        # chunks hold consecutive problems: in chunk order the records are in run_planning's order
        return [r for o in outs for r in o["records"]]

    return runner


def bench_distributed(config: BenchConfig, client: Client | None, chunk: int | None = None) -> BenchResult:
    """:func:`planning.bench.run.run_benchmark` with the planning in chunks on ``client``.

    Examples
    --------
    >>> cfg = BenchConfig(scene="corner", problems=2, runs=1, queries=20, rays=3000)
    >>> a = bench_distributed(cfg, None, chunk=1)   # serially, chunk by chunk
    >>> len(a.records)   # 2 problems x 1 run x 6 representations x 1 planner
    12
    """
    return run_benchmark(config, planning_runner=chunked_planning(config, client, chunk))


# ---- many scenes -------------------------------------------------------------------------

@dataclass(frozen=True)
class SceneJob:
    config: BenchConfig
    output: str


def bench_scene(job: SceneJob) -> dict[str, Any]:
    """One whole benchmark, written to ``job.output``; a failure is returned, not raised."""
    from worldmodel.batch import worker_name

    t0 = time.perf_counter()
    try:
        with silenced():
            result = run_benchmark(job.config)
            write_outputs(result, job.output)
        return {"scene": job.config.scene, "status": "ok", "output": job.output, "seconds": time.perf_counter() - t0,
                "worker": worker_name(), "error": None}
    except KeyboardInterrupt:
        raise
    except Exception as e:  # noqa: BLE001 - one scene's failure must not stop the others
        msg = str(e) if isinstance(e, InputError) else f"internal error: {e.__class__.__name__}: {e}"
        if not msg.startswith(job.config.scene):
            msg = f"{job.config.scene}: {msg}"
        return {"scene": job.config.scene, "status": "failed", "output": None, "seconds": time.perf_counter() - t0,
                "worker": worker_name(), "error": msg}


def scene_jobs(configs: Sequence[BenchConfig], out_dir: str | os.PathLike) -> list[SceneJob]:
    """One job per scene: ``out_dir/<scene name or file stem>/``.

    Raises
    ------
    InputError
        Two scenes with the same folder name.
    """
    out = Path(out_dir).absolute()
    names: dict[str, str] = {}
    jobs = []
    for c in configs:
        name = Path(c.scene).stem if os.path.exists(c.scene) else c.scene
        if name in names:
            raise InputError(f"two scenes would write {name}/: {names[name]} and {c.scene}", c.scene)
        names[name] = c.scene
        scene = str(Path(c.scene).absolute()) if os.path.exists(c.scene) else c.scene
        jobs.append(SceneJob(replace(c, scene=scene), str(out / name)))
    return jobs


def bench_many(configs: Sequence[BenchConfig], out_dir: str | os.PathLike, client: Client | None = None
               ) -> list[dict]:
    """Benchmark several scenes (one task each) into ``out_dir/<scene>/`` and write
    ``out_dir/summary.md`` over those that succeeded; returns one record per scene."""
    from worldmodel.atomic import write_text

    for c in configs:
        c.check()
    jobs = scene_jobs(configs, out_dir)
    done = run_tasks(bench_scene, jobs, client, desc="scenes",
                     keys=[f"bench-{Path(j.output).name}-{os.urandom(4).hex()}" for j in jobs])
    ok = [d for d in done if d["status"] == "ok"]
    if ok:
        write_text(Path(out_dir) / "summary.md", combined_markdown([Path(d["output"]) / "results.json" for d in ok]))
    return done
