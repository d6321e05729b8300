"""The benchmark's reports: results.csv, the OMPL logs, summary.md, the plain-text summary,
the combined table over several runs (``make bench``), and writing them all at once."""

from __future__ import annotations

import csv
import io
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from worldmodel.errors import InputError

from .omplog import status_index

if TYPE_CHECKING:
    from .omplog import PlannerRuns
    from .run import BenchResult


CSV_COLUMNS = ("scene", "robot", "representation", "planner", "checker", "primitives", "triangles", "memory_bytes",
               "build_seconds", "collision_check_us_median", "collision_check_us_p90", "collision_check_us_near_median",
               "collision_check_us_free_median", "validity_query_us_median", "runs", "success_rate",
               "planning_seconds_median", "planning_seconds_p90", "total_seconds_median", "path_length_median",
               "validity_checks_median", "valid_against_raw", "valid_against_truth")


def csv_text(results: dict[str, Any]) -> str:
    """results.csv: one row per representation x planner."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for rep in results["representations"]:
        for planner, s in rep["planners"].items():
            w.writerow([results["scene"], results["robot"], rep["name"], planner, rep["checker"], rep["primitives"],
                        rep["triangles"], rep["memory_bytes"], _num(rep["build_seconds"]),
                        _num(rep["collision_check_us"]["median"]), _num(rep["collision_check_us"]["p90"]),
                        _num(rep["collision_check_us_near"]["median"]), _num(rep["collision_check_us_free"]["median"]),
                        _num(rep["validity_query_us"]["median"]), s["runs"], _num(s["success_rate"]),
                        _num(s["planning_seconds"]["median"]), _num(s["planning_seconds"]["p90"]),
                        _num(s["total_seconds"]["median"]), _num(s["path_length"]["median"]),
                        _num(s["validity_checks"]["median"]), _num(s["valid_against_raw"]),
                        _num(s["valid_against_truth"])])
    return buf.getvalue()


def _num(v: float | str | None) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def ompl_logs(result: BenchResult) -> dict[str, tuple[str, list[PlannerRuns]]]:
    """Per representation: (experiment name, list of :class:`~planning.bench.omplog.PlannerRuns`)."""
    from planning.planner import default_resolution

    from .omplog import PlannerRuns

    res = result.results
    reps = {r["name"]: r for r in res["representations"]}
    out = {}
    motion_res = default_resolution(result.robot)
    for name in result.checkers:
        rep = reps[name]
        planners = []
        for planner in result.config.planners:
            runs = []
            for r in result.records:
                if r["representation"] != name or r["planner"] != planner:
                    continue
                runs.append({
                    "time": r["plan_seconds"], "solved": r["solved"],
                    "approximate solution": r["solved"] and not r["exact"],
                    "solution length": r["path_length"], "validity checks": r["validity_checks"],
                    "collision check us": rep["collision_check_us"]["median"],
                    "valid against raw": r["valid_against_raw"], "status": status_index(r["status"]),
                    "simplification time": r["simplify_seconds"], "motion checks": r["motion_checks"],
                    "problem": r["problem"],
                })
            settings = {"representation": ("VARCHAR(128)", name), "motion resolution m": ("REAL", motion_res),
                        "checker": ("VARCHAR(128)", rep["checker"])}
            planners.append(PlannerRuns(f"geometric_{planner}", settings, runs))
        out[name] = (f"{res['scene']}_{res['robot'].replace(':', '_')}_{name}", planners)
    return out


def summary_markdown(results: dict[str, Any]) -> str:
    """The two tables (representations; data reduction) as Markdown."""
    m = results["machine"]
    lines = [(f"Scene `{results['scene']}`, robot `{results['robot']}`, planners {', '.join(results['planners'])}"
             f"{' (compiled engine on the compiled checkers)' if results.get('engine') == 'compiled' else ''}, "
             f"{results['problems']} problems x {results['runs']} runs, {results['time_limit']:g} s limit, "
             f"seed {results['seed']}; model source `{results['model_source']}` ({results['model_note']})."),
             (f"Machine: {m['cpu']}, {m['nproc']} cores, load average at start "
             f"{', '.join(f'{x:.1f}' for x in (m.get('load_average_start') or []))}."), "",
             ("| representation | checker | primitives | triangles | memory | check us (median / p90) | near / free us "
             "| batch us | validity query us | motion check us | plan ms (median / p90) | plan + simplify ms "
             "| success | valid vs raw | valid vs truth "
             "| path length |"),
             "| --- | --- " + "| ---: " * 14 + "|"]
    for r in results["representations"]:
        lines.append(
            f"| {r['name']} | {r['checker']} | {r['primitives']} | {r['triangles']} | {_mem(r['memory_bytes'])} "
            f"| {_f(r['collision_check_us']['median'])} / {_f(r['collision_check_us']['p90'])} "
            f"| {_f(r['collision_check_us_near']['median'])} / {_f(r['collision_check_us_free']['median'])} "
            f"| {_f(r['batch_check_us'])} | {_f(r['validity_query_us']['median'])} "
            f"| {_f(r['motion_check_us']['median'], 1)} "
            f"| {_ms(r['planning_seconds']['median'])} / {_ms(r['planning_seconds']['p90'])} "
            f"| {_ms(r['total_seconds']['median'])} "
            f"| {_f(r['success_rate'], 2)} | {_f(r['valid_against_raw'], 2)} | {_f(r['valid_against_truth'], 2)} "
            f"| {_f(r['path_length']['median'], 3)} |")
    d = results["data_reduction"]
    lines += ["", ("| input points | raw triangles | model primitives | model parameters | model triangles "
                  "| triangle reduction | point-to-parameter reduction |"),
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
              (f"| {d['input_points']} | {d['raw_triangles']} | {d['model_primitives']} | {d['model_parameters']} "
              f"| {d['model_triangles']} | {_f(d['triangle_reduction'], 0)}:1 "
              f"| {_f(d['point_to_parameter_reduction'], 0)}:1 |")]
    c = results["comparisons"]
    lines += ["", "Against the raw mesh: " + "; ".join(
        f"{k.split('_vs_')[0]} checks {_f(v['collision_check_speedup'], 1)}x, batched checks "
        f"{_f(v['batch_check_speedup'], 1)}x, validity queries {_f(v['validity_query_speedup'], 1)}x, motion checks "
        f"{_f(v['motion_check_speedup'], 1)}x, planning {_f(v['planning_speedup'], 1)}x (with simplification "
        f"{_f(v['planning_with_simplification_speedup'], 1)}x) faster"
        for k, v in c.items()) + "."]
    return "\n".join(lines) + "\n"


def _f(v: float | None, digits: int = 2) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}"


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1000:.1f}"


def _mem(n: int) -> str:
    for unit, size in (("MB", 1 << 20), ("kB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} B"


def write_outputs(result: BenchResult, output: str | os.PathLike) -> list[Path]:
    """Write results.json, results.csv, the OMPL logs, summary.md and the plots, all at
    once: they are staged beside ``output`` and moved in together (an interrupted run leaves
    ``output`` as it was)."""
    from worldmodel.atomic import staged_directory

    final = Path(output)
    if final.exists() and not final.is_dir():
        raise InputError(f"output {str(final)!r} exists and is not a directory", final)
    with staged_directory(final) as stage:
        names = [p.name for p in _write_all(result, stage)]
    return [final / n for n in names]


def _write_all(result: BenchResult, out: Path) -> list[Path]:
    from worldmodel.atomic import write_text

    from .omplog import write_log
    from .plots import write_plots

    res = result.results
    written = []
    for name, (experiment, planners) in ompl_logs(result).items():
        p = out / f"{name}.log"
        setup = (f"worldmodel bench: scene {res['scene']} ({res['model_source']} model), robot {res['robot']}, "
                 f"representation {name}, margin k {res['margin_k']}, clearance {res['clearance']} m")
        write_log(p, experiment, planners, time_limit=result.config.time_limit, seed=result.config.seed,
                  total_seconds=result.seconds, setup=setup)
        written.append(p)
    written += write_plots(res, out)
    write_text(out / "results.csv", csv_text(res))
    write_text(out / "summary.md", summary_markdown(res))
    write_text(out / "results.json", json.dumps(res, indent=1, default=_json_default) + "\n")
    written += [out / "results.csv", out / "summary.md", out / "results.json"]
    return written


def _json_default(o: object) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def print_summary(results: dict[str, Any], file: TextIO | None = None) -> None:
    """The summary and data-reduction tables, plain text."""
    f = file or sys.stdout
    head = (f"{'representation':<14} {'checker':<7} {'prims':>5} {'tris':>7} {'memory':>9} {'check us':>15} "
            f"{'near/free us':>13} {'batch us':>8} {'valid us':>8} {'motion us':>9} {'plan ms med/p90':>17} "
            f"{'+simpl ms':>9} {'succ':>5} {'raw ok':>6} "
            f"{'true ok':>7} {'length':>7}")
    print(f"worldmodel bench: {results['scene']}, robot {results['robot']}, {results['problems']} problems "
          f"({results['hard_problems']} with a blocked straight line) x {results['runs']} runs x "
          f"{', '.join(results['planners'])}, {results['time_limit']:g} s limit; model: {results['model_source']}",
          file=f)
    print(head, file=f)
    for r in results["representations"]:
        cc, pl = r["collision_check_us"], r["planning_seconds"]
        print(f"{r['name']:<14} {r['checker']:<7} {r['primitives']:>5} {r['triangles']:>7} "
              f"{_mem(r['memory_bytes']):>9} "
              f"{_f(cc['median']):>7}/{_f(cc['p90']):<7} "
              f"{_f(r['collision_check_us_near']['median']):>6}/{_f(r['collision_check_us_free']['median']):<6} "
              f"{_f(r['batch_check_us']):>8} {_f(r['validity_query_us']['median'], 1):>8} "
              f"{_f(r['motion_check_us']['median'], 1):>9} "
              f"{_ms(pl['median']):>8}/{_ms(pl['p90']):<8} {_ms(r['total_seconds']['median']):>9} "
              f"{_f(r['success_rate']):>5} "
              f"{_f(r['valid_against_raw']):>6} {_f(r['valid_against_truth']):>7} "
              f"{_f(r['path_length']['median'], 3):>7}", file=f)
    d = results["data_reduction"]
    print(f"data reduction: {d['input_points']} input points, {d['raw_triangles']} raw triangles -> "
          f"{d['model_primitives']} primitives, {d['model_parameters']} parameters, {d['model_triangles']} display "
          f"triangles (triangles {_f(d['triangle_reduction'], 0)}:1, points to parameters "
          f"{_f(d['point_to_parameter_reduction'], 0)}:1)", file=f)
    for k, v in results["comparisons"].items():
        print(f"{k}: collision check {_f(v['collision_check_speedup'], 1)}x, batch "
              f"{_f(v['batch_check_speedup'], 1)}x, motion check {_f(v['motion_check_speedup'], 1)}x, validity query "
              f"{_f(v['validity_query_speedup'], 1)}x, planning {_f(v['planning_speedup'], 1)}x "
              f"(with simplification {_f(v['planning_with_simplification_speedup'], 1)}x)", file=f)



def combined_markdown(result_files: Sequence[str | os.PathLike]) -> str:
    """One Markdown table over several ``results.json`` files (the standard set of
    ``make bench``): per scene and robot, the model's fast path and the raw mesh side by side,
    and the data reduction."""
    docs = [json.loads(Path(p).read_text(encoding="utf-8")) for p in result_files]
    lines = [("| scene | robot | model | check us: model_fast / model (FCL) / raw_mesh / octree | check speedup "
             "| plan ms (median): model_fast / model_margin / model / raw_mesh / octree | planning speedup "
             "| plan + simplify ms: model_fast / raw_mesh (speedup) "
             "| success: fast / margin / raw | valid vs raw: fast / margin / raw | valid vs truth: fast / margin / raw "
             "| points / raw triangles -> primitives (triangle reduction) |"),
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for d in docs:
        by = {r["name"]: r for r in d["representations"]}
        c = d["comparisons"]["model_fast_vs_raw_mesh"]
        red = d["data_reduction"]

        def us(n: str, by: dict = by) -> str:
            return _f(by[n]["collision_check_us"]["median"], 1)

        def plan_s(n: str, by: dict = by) -> str:
            return _ms(by[n]["planning_seconds"]["median"])

        lines.append(
            f"| {d['scene']} | {d['robot']} | {d['model_source'].replace('_', ' ')} "
            f"| {us('model_fast')} / {us('model')} / {us('raw_mesh')} / {us('octree')} "
            f"| {_f(c['collision_check_speedup'], 1)}x "
            f"| {plan_s('model_fast')} / {plan_s('model_margin')} / {plan_s('model')} / {plan_s('raw_mesh')} / "
            f"{plan_s('octree')} | {_f(c['planning_speedup'], 1)}x "
            f"| {_ms(by['model_fast']['total_seconds']['median'])} / {_ms(by['raw_mesh']['total_seconds']['median'])} "
            f"({_f(c.get('planning_with_simplification_speedup'), 1)}x) "
            f"| {_f(by['model_fast']['success_rate'])} / {_f(by['model_margin']['success_rate'])} / "
            f"{_f(by['raw_mesh']['success_rate'])} "
            f"| {_f(by['model_fast']['valid_against_raw'])} / {_f(by['model_margin']['valid_against_raw'])} / "
            f"{_f(by['raw_mesh']['valid_against_raw'])} "
            f"| {_f(by['model_fast'].get('valid_against_truth'))} / "
            f"{_f(by['model_margin'].get('valid_against_truth'))} / "
            f"{_f(by['raw_mesh'].get('valid_against_truth'))} "
            f"| {red['input_points']} / {red['raw_triangles']} -> {red['model_primitives']} "
            f"({_f(red['triangle_reduction'], 0)}:1) |")
    lines += ["", ("| scene | robot | success: model / bare / raw | valid vs raw: model / bare / raw "
              "| valid vs truth: model / bare / raw | missed (raw collides, model free): model / bare "
              "| over-conservative (model collides, raw free): model / bare | residual obstacles (points) "
              "| check us: model / bare | max support ratio |"),
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for d in docs:
        by = {r["name"]: r for r in d["representations"]}
        if "model_bare" not in by:
            continue
        saf = d.get("model_safety") or {}

        def three(key: str, by: dict = by) -> str:
            return " / ".join(_f(by[n].get(key)) for n in ("model_fast", "model_bare", "raw_mesh"))

        def agree(key: str, by: dict = by) -> str:
            return " / ".join(f"{100 * (by[n]['agreement_with_raw'][key] or 0):.1f} %" for n in ("model_fast", "model_bare"))

        lines.append(
            f"| {d['scene']} | {d['robot']} | {three('success_rate')} | {three('valid_against_raw')} "
            f"| {three('valid_against_truth')} | {agree('collides_only_in_raw')} | {agree('collides_only_here')} "
            f"| {saf.get('residual_obstacles', '-')} ({saf.get('residual_points', '-')}) "
            f"| {_f(by['model_fast']['collision_check_us']['median'], 1)} / "
            f"{_f(by['model_bare']['collision_check_us']['median'], 1)} | {_f(saf.get('max_support_ratio'))} |")
    if docs:
        m = docs[0]["machine"]
        lines += ["", (f"Machine: {m['cpu']}, {m['nproc']} cores, Python {m['python']}, OMPL {m['ompl']}, "
                      f"python-fcl {m['python-fcl']}, numba {m['numba']}.")]
    return "\n".join(lines) + "\n"
