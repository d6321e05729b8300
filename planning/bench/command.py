"""The ``worldmodel bench`` handlers and ``python -m planning.bench``: the only module of the
benchmark that reads parsed arguments."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from worldmodel.errors import InputError

from .config import DEFAULTS, QUICK, BenchConfig, planner_list
from .report import combined_markdown, print_summary, write_outputs
from .run import run_benchmark


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """A :class:`~planning.bench.config.BenchConfig` from the ``worldmodel bench``
    arguments: an option left out (None) takes its :data:`~planning.bench.config.DEFAULTS`,
    or the :data:`~planning.bench.config.QUICK` preset with ``--quick``."""
    preset = {**DEFAULTS, **QUICK} if args.quick else DEFAULTS

    def pick(name: str, value: object) -> object:
        return preset[name] if value is None else value

    return BenchConfig(
        scene=args.scene, robot=args.robot, planners=planner_list(args.planners),
        problems=int(pick("problems", args.problems)), runs=int(pick("runs", args.runs)),
        time_limit=float(pick("time", args.time)), seed=int(args.seed),
        queries=int(pick("queries", args.queries)), motions=int(pick("motions", args.motions)),
        margin_k=float(pick("margin_k", args.margin_k)), octree_resolution=args.octree_resolution,
        clearance=float(pick("clearance", args.clearance)), rays=args.rays, base=args.base,
        model_source=str(pick("model_source", args.model_source)), units=args.units,
        engine=str(pick("engine", args.engine)))


def _check_output(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"output {str(out)!r} exists and is not a directory", out)


def run_bench(args: argparse.Namespace) -> int:
    """The ``worldmodel bench`` handler: measure, write ``args.output``, print the tables."""
    config = config_from_args(args)
    config.check()
    out = Path(args.output)
    _check_output(out)
    result = run_benchmark(config)
    write_outputs(result, out)
    print_summary(result.results)
    print(f"wrote {out}/results.json, results.csv, summary.md, {len(result.checkers)} OMPL logs and plots "
          f"({result.seconds:.0f} s)")
    return 0


def run_batch_bench(args: argparse.Namespace) -> int:
    """``worldmodel bench`` with several scenes or an engine (:mod:`planning.bench.batch`)."""
    from worldmodel.batch import EXIT_OK, EXIT_SOME_FAILED, batch_client, engine_name

    from .batch import bench_distributed, bench_many, load_kernels

    scenes = list(args.scene) or ["corner"]
    if args.chunk is not None and args.chunk < 1:
        raise InputError(f"--chunk must be at least 1, got {args.chunk}")
    configs = []
    for scene in scenes:
        c = config_from_args(argparse.Namespace(**{**vars(args), "scene": scene}))
        c.check()
        configs.append(c)
    out = Path(args.output)
    _check_output(out)
    with batch_client(args.workers, args.scheduler, also_warm=load_kernels) as client:
        engine = engine_name(client)
        if len(configs) == 1:
            t0 = time.perf_counter()
            result = bench_distributed(configs[0], client, args.chunk)
            write_outputs(result, out)
            print_summary(result.results)
            print(f"wrote {out}/results.json, results.csv, summary.md, {len(result.checkers)} OMPL logs and plots "
                  f"({time.perf_counter() - t0:.0f} s on {engine})")
            return EXIT_OK
        done = bench_many(configs, out, client)
    for d in done:
        if d["status"] == "ok":
            print(f"{d['scene']}: {d['output']} ({d['seconds']:.0f} s)")
        else:
            print(f"{d['scene']}: FAILED")
            print(f"worldmodel bench: error: {d['error']}", file=sys.stderr)
    failed = [d for d in done if d["status"] != "ok"]
    print(f"{out}/summary.md: {len(done) - len(failed)} of {len(done)} scenes on {engine}")
    return EXIT_SOME_FAILED if failed else EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m planning.bench DIR...``: the combined table of several benchmark outputs
    (printed; also written to a Markdown file with ``-o``)."""
    p = argparse.ArgumentParser(prog="python -m planning.bench", description=main.__doc__)
    p.add_argument("dirs", nargs="+", help="benchmark output folders (each with results.json)")
    p.add_argument("-o", "--output", help="also write the table to this Markdown file (default: print only)")
    a = p.parse_args(argv)
    files = [Path(d) / "results.json" for d in a.dirs]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        print(f"python -m planning.bench: error: no results.json in {', '.join(missing)}", file=sys.stderr)
        return 2
    text = combined_markdown(files)
    print(text, end="")
    if a.output:
        from worldmodel.atomic import write_text

        write_text(a.output, text)
    return 0
