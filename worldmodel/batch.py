"""Batch fit: many scans -> one model each and an index, serially or on a Dask cluster.

``worldmodel fit SCAN... -o DIR/`` runs :func:`fit_many` (:mod:`worldmodel.commands`). Each
scan is one task: the task reads the scan from its path and writes
``DIR/<stem>.json`` (and ``--point-labels`` ``PLDIR/<stem>.npy``) itself, so only paths and
a small result record travel between the client and the workers, never point arrays. The
task runs the single-scan fit (:func:`worldmodel.fitfile.fit_file`) with the batch's
options, so a batch model is byte for byte what ``worldmodel fit SCAN -o MODEL.json`` writes
(timing fields aside).

Engines (:func:`batch_client`): none (serial, in this process, Dask never imported), a
``LocalCluster`` of ``N`` worker processes with one thread each (``--workers N``), or an
existing cluster (``--scheduler tcp://HOST:PORT``; its workers must see the same paths, a
shared file system). Every worker imports and exercises the fitting code once when it joins
(:func:`warm_up`), so no scan pays the start-up cost.

``DIR/index.json`` (format ``worldmodel-batch``, version 1) is rewritten atomically after
every finished scan, so an interrupted batch leaves a consistent index of what is done and
``--resume`` skips those scans.
"""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from .atomic import write_text
from .errors import InputError
from .fitfile import FitOptions, fit_file
from .jsonfile import read_json
from .optional import require
from .progress import silenced

INDEX_NAME = "index.json"
INDEX_FORMAT = "worldmodel-batch"
INDEX_VERSION = 1

#: Exit codes of a batch ``worldmodel fit``.
EXIT_OK = 0
EXIT_USAGE = 2
EXIT_SOME_FAILED = 4

#: Seconds to wait for a ``--scheduler`` before giving up (the contract: one line within 15 s).
CONNECT_TIMEOUT = 8.0

# ---- scans and jobs ---------------------------------------------------------------------

def _scan_suffixes() -> tuple[str, ...]:
    from .io import READERS

    return tuple(READERS)


def expand_scans(specs: Iterable[str | os.PathLike]) -> list[Path]:
    """The scan files that files, directories and glob patterns name, in a stable order.

    A directory contributes its files with a scan suffix (``.pcd``, ``.ply``, ``.npy``, ...;
    not recursive), sorted by name; a glob pattern (``*``, ``?``, ``[``; ``**`` recurses)
    the matching files with a scan suffix, sorted. Any other path is taken as it is (a
    missing file then fails as that scan's error). A file named twice is fitted once.

    Raises
    ------
    InputError
        A directory without scans, or a pattern that matches none.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> for name in ("b.pcd", "a.npy", "notes.md"):
    ...     _ = (d / name).write_text("")
    >>> [p.name for p in expand_scans([d])]
    ['a.npy', 'b.pcd']
    >>> [p.name for p in expand_scans([str(d / "*.pcd"), d / "a.npy"])]
    ['b.pcd', 'a.npy']
    """
    suffixes = _scan_suffixes()
    out: list[Path] = []
    for spec in specs:
        text = os.fspath(spec)
        p = Path(text)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in suffixes)
            if not found:
                raise InputError(f"no scans in this directory (looked for {', '.join(suffixes)})", text)
            out.extend(found)
        elif not p.exists() and glob.has_magic(text):
            found = sorted(Path(q) for q in glob.glob(text, recursive=True)
                           if Path(q).is_file() and Path(q).suffix.lower() in suffixes)
            if not found:
                raise InputError("no scans match this pattern", text)
            out.extend(found)
        else:
            out.append(p)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.absolute()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


@dataclass(frozen=True)
class FitJob:
    """One scan of a batch: where to read it, where its outputs go, how to fit it.

    Attributes
    ----------
    scan : str
        Absolute path of the scan (workers may run in another directory).
    model : str
        Absolute path of the model JSON to write.
    point_labels : str or None
        Absolute path of the per-point primitive ids (NPY) to write, if asked.
    options : tuple of (name, value)
        The single-scan fit's options (``seed``, ``no_raw_mesh``, ...), as
        ``worldmodel fit`` would parse them.
    """

    scan: str
    model: str
    point_labels: str | None = None
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def stem(self) -> str:
        return Path(self.model).stem


@dataclass(frozen=True)
class FitResult:
    """What became of one scan of a batch (one entry of ``index.json``).

    Attributes
    ----------
    scan : str
        Absolute path of the scan.
    status : str
        ``"ok"`` (fitted now), ``"up_to_date"`` (``--resume`` kept an earlier fit) or
        ``"failed"``.
    model : str or None
        The model's file name, relative to the index's directory (None when failed).
    point_labels : str or None
        The point labels' path, relative to the index's directory when inside it.
    primitives : int or None
    unmodeled_share : float or None
        Unmodeled finite points / finite points.
    seconds : float
        Wall time of the scan's task (reading, fitting, writing).
    error : str or None
        One line naming the file and the problem, for a failed scan.
    worker : str or None
        The Dask worker that ran it (None when serial).
    scan_size, scan_mtime_ns : int or None
        The scan file as it was read: ``--resume`` refits when either changed.
    outputs : dict
        Per written output file (relative name), ``[size, mtime_ns]``: ``--resume`` refits
        when an output is missing or was changed since.
    options : dict
        The fit options the model was made with (a change means a refit on ``--resume``).
    """

    scan: str
    status: str
    model: str | None = None
    point_labels: str | None = None
    primitives: int | None = None
    unmodeled_share: float | None = None
    seconds: float = 0.0
    error: str | None = None
    worker: str | None = None
    scan_size: int | None = None
    scan_mtime_ns: int | None = None
    outputs: dict[str, list[int]] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "up_to_date")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FitResult:
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in names})


def _stat(path: str | os.PathLike) -> list[int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [int(st.st_size), int(st.st_mtime_ns)]


def _relative(path: str | None, base: Path) -> str | None:
    if path is None:
        return None
    try:
        return os.path.relpath(path, base) if Path(path).is_relative_to(base) else path
    except ValueError:
        return path


def fit_one(job: FitJob) -> FitResult:
    """Fit one scan and write its outputs; never raises for a bad scan (it is reported).

    This is the task a worker runs. It runs the single-scan fit with the job's options,
    so the model is exactly the one ``worldmodel fit SCAN -o MODEL.json`` writes.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> np.save(d / "bad.npy", np.zeros((4, 2)))
    >>> r = fit_one(FitJob(scan=str(d / "bad.npy"), model=str(d / "bad.json")))
    >>> r.status, "bad.npy" in r.error
    ('failed', True)
    """
    t0 = time.perf_counter()
    base = Path(job.model).parent
    options = dict(job.options)
    stat = _stat(job.scan)
    common = dict(scan=job.scan, seconds=0.0, worker=worker_name(), options=options,
                  scan_size=stat[0] if stat else None, scan_mtime_ns=stat[1] if stat else None)
    try:
        with silenced():
            fit_file(job.scan, job.model, FitOptions(**options), point_labels=job.point_labels)
        model = read_json(job.model)
        finite = int(model["source"].get("finite_points", 0))
        written = [job.model] + ([job.point_labels] if job.point_labels else [])
        return FitResult(
            status="ok", model=_relative(job.model, base), point_labels=_relative(job.point_labels, base),
            primitives=len(model["primitives"]),
            unmodeled_share=(int(model["unmodeled_points"]) / finite) if finite else None,
            outputs={_relative(p, base): _stat(p) for p in written},
            **{**common, "seconds": time.perf_counter() - t0},
        )
    except KeyboardInterrupt:
        raise
    except InputError as e:
        message = str(e) if e.path else f"{job.scan}: {e}"
    except Exception as e:  # any other failure of one scan must not stop the batch
        message = f"{job.scan}: internal error: {e.__class__.__name__}: {e}"
    return FitResult(status="failed", error=message, **{**common, "seconds": time.perf_counter() - t0})


def worker_name() -> str | None:
    if "distributed" not in sys.modules:
        return None
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return None


def make_jobs(scans: Sequence[str | os.PathLike], out_dir: str | os.PathLike,
              point_labels_dir: str | os.PathLike | None = None,
              options: dict[str, Any] | None = None) -> list[FitJob]:
    """One :class:`FitJob` per scan: ``out_dir/<stem>.json`` (and ``point_labels_dir/<stem>.npy``).

    Raises
    ------
    InputError
        Two scans with the same stem (their models would overwrite each other), or a scan
        whose model would be the index itself.

    Examples
    --------
    >>> [j.stem for j in make_jobs(["a/x.pcd", "b/y.npy"], "/tmp/out")]
    ['x', 'y']
    """
    out = Path(out_dir).absolute()
    pl = Path(point_labels_dir).absolute() if point_labels_dir is not None else None
    opts = tuple(sorted((options or {}).items()))
    by_stem: dict[str, str] = {}
    jobs = []
    for scan in scans:
        path = Path(scan).absolute()
        stem = path.stem
        if stem in by_stem:
            raise InputError(f"two scans would write {stem}.json: {by_stem[stem]} and {path} "
                             "(rename one, or fit them into separate folders)", scan)
        if stem + ".json" == INDEX_NAME:
            raise InputError(f"a scan named {path.name} would overwrite the batch's {INDEX_NAME}; rename it", scan)
        by_stem[stem] = str(path)
        jobs.append(FitJob(scan=str(path), model=str(out / f"{stem}.json"),
                           point_labels=str(pl / f"{stem}.npy") if pl is not None else None, options=opts))
    return jobs


# ---- the index --------------------------------------------------------------------------

def read_index(out_dir: str | os.PathLike) -> dict[str, FitResult]:
    """The entries of ``out_dir/index.json`` by scan path ({} when there is none).

    Raises
    ------
    InputError
        An index that is not a batch index of this version.
    """
    path = Path(out_dir) / INDEX_NAME
    if not path.exists():
        return {}
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("format") != INDEX_FORMAT or doc.get("version") != INDEX_VERSION:
        raise InputError(f"not a batch index ({INDEX_FORMAT} version {INDEX_VERSION})", path)
    try:
        return {e["scan"]: FitResult.from_dict(e) for e in doc.get("scans", [])}
    except (TypeError, KeyError) as e:
        raise InputError(f"malformed batch index: {e}", path) from None


def write_index(out_dir: str | os.PathLike, results: Sequence[FitResult], seconds: float,
                engine: str) -> Path:
    """Write ``out_dir/index.json`` atomically: every scan's entry and the counts."""
    path = Path(out_dir) / INDEX_NAME
    counts = {s: sum(r.status == s for r in results) for s in ("ok", "up_to_date", "failed")}
    doc = {
        "format": INDEX_FORMAT, "version": INDEX_VERSION,
        "engine": engine,
        "summary": {"scans": len(results), **counts, "seconds": round(seconds, 3)},
        "scans": [r.to_dict() for r in results],
    }
    write_text(path, json.dumps(doc, indent=1) + "\n")
    return path


def up_to_date(job: FitJob, previous: FitResult | None) -> bool:
    """Whether an earlier batch's result still stands for ``job``: it succeeded with the same
    options, the scan has the size and modification time it had then, and every output is
    there, unchanged since it was written."""
    if previous is None or not previous.ok or previous.options != dict(job.options):
        return False
    if _stat(job.scan) != [previous.scan_size, previous.scan_mtime_ns]:
        return False
    base = Path(job.model).parent
    wanted = {_relative(job.model, base)} | ({_relative(job.point_labels, base)} if job.point_labels else set())
    if not wanted <= set(previous.outputs):
        return False
    return all(_stat(base / name) == list(previous.outputs[name]) for name in wanted)


# ---- engines ----------------------------------------------------------------------------

def warm_up(also: Callable[[], object] | None = None) -> float:
    """Load and exercise the code a worker will run; return the seconds it took.

    Fits a tiny organized scan (a floor and a box), then calls ``also`` (a module-level
    function of the caller's layer, e.g. the benchmark's, that loads its own code).
    """
    import numpy as np

    t0 = time.perf_counter()
    from .build import build_model_with_labels
    from .mesh import raw_triangle_count
    from .scan import Scan

    h, w = 24, 32
    u, v = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
    z = np.where((np.abs(u) < 0.4) & (np.abs(v) < 0.4), 0.3, 0.0)
    pts = np.column_stack([u.ravel(), v.ravel(), 2.0 - z.ravel()])
    scan = Scan(points=pts, grid_shape=(h, w))
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            build_model_with_labels(scan)
            raw_triangle_count(scan)
        except Exception:  # a degenerate warm-up scene must never keep a worker from starting
            pass
        if also is not None:
            also()
    return time.perf_counter() - t0


_ADDRESS = re.compile(r"^((tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}$")


def _require_dask() -> None:
    require("distributed", extra="dask", feature="--workers/--scheduler (a Dask cluster)")


@contextlib.contextmanager
def batch_client(workers: int | None = None, scheduler: str | None = None, *, dashboard: bool = False,
                 warm: bool = True, also_warm: Callable[[], object] | None = None) -> Iterator[Any]:
    """A Dask client for a batch, or None (serial) when neither engine is asked for.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of this many worker processes, one thread each (numpy and
        numba then do not compete for the cores), closed when the block ends.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler. Its workers must reach the scans and the
        output folder under the same paths.
    dashboard : bool
        Serve the LocalCluster's dashboard on a free port (its address goes to stderr).
    warm : bool
        Register :class:`WarmUp` on every worker (:func:`warm_up` when it joins).
    also_warm : callable, optional
        A module-level function each worker calls after :func:`warm_up` (pickled by name).

    Raises
    ------
    InputError
        Dask not installed; a scheduler that does not answer within
        :data:`CONNECT_TIMEOUT` seconds; a worker count below 1.
    """
    if workers is None and scheduler is None:
        yield None
        return
    if workers is not None and scheduler is not None:
        raise InputError("give either --workers or --scheduler, not both")
    _require_dask()
    import logging

    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is not None:
        if not _ADDRESS.match(scheduler):
            raise InputError("not a scheduler address: expected tcp://HOST:PORT (or tls://HOST:PORT)", scheduler)
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            reason = str(e).splitlines()[0] if str(e) else e.__class__.__name__
            raise InputError(f"cannot reach the Dask scheduler within {CONNECT_TIMEOUT:.0f} s ({reason})",
                             scheduler) from None
    else:
        if workers < 1:
            raise InputError(f"--workers must be at least 1, got {workers}")
        # The cluster's own start-up chatter is not the user's business; errors still show.
        logging.getLogger("distributed").setLevel(logging.ERROR)
        import warnings

        import dask

        # Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers, which turns off glibc's
        # dynamic mmap threshold: every large numpy temporary is then mmap'ed, faulted in and
        # unmapped again, and a fit runs about 2x slower than in this process. Unset here.
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "port 8787 is in use" when another cluster runs
            cluster = LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                                   dashboard_address=":0" if dashboard else None)
        client = Client(cluster, set_as_default=False)
        if dashboard:
            print(f"dask dashboard: {client.dashboard_link}", file=sys.stderr)
    try:
        if warm:
            from ._dask_plugins import WarmUp

            plugin = WarmUp(also_warm)
            client.register_plugin(plugin, name=f"{WarmUp.name}-{plugin.key}")
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def engine_name(client: Any) -> str:
    if client is None:
        return "serial"
    try:
        return f"dask {client.scheduler.address} ({len(client.scheduler_info()['workers'])} workers)"
    except Exception:
        return "dask"


def run_tasks(func: Callable[[Any], Any], items: Sequence[Any], client: Any = None, *, desc: str = "",
              keys: Sequence[str] | None = None, on_result: Callable[[int, Any], None] | None = None,
              on_error: Callable[[int, BaseException], Any] | None = None) -> list[Any]:
    """``[func(item) for item in items]`` serially, or as one Dask task each on ``client``.

    Results come back in ``items``' order; ``on_result(i, result)`` is called as each one
    finishes (in completion order on a cluster), with a progress bar over them. A task that
    fails on the cluster (its worker died, say, and Dask gave up after its retries) raises
    here unless ``on_error(i, exception)`` turns it into that item's result.
    """
    from .progress import progress

    results: list[Any] = [None] * len(items)
    if client is None:
        for i, item in enumerate(progress(items, total=len(items), desc=desc)):
            results[i] = func(item)
            if on_result:
                on_result(i, results[i])
        return results
    from distributed import as_completed

    futures = client.map(func, list(items), key=list(keys) if keys else None, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    bar = progress(total=len(futures), desc=desc)
    try:
        for fut in as_completed(futures, loop=client.loop):
            i = index[fut.key]
            try:
                results[i] = fut.result()
            except Exception as e:  # noqa: BLE001 - handed to the caller's on_error
                if on_error is None:
                    raise
                results[i] = on_error(i, e)
            bar.update(1)
            if on_result:
                on_result(i, results[i])
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        bar.close()
    return results


# ---- the batch --------------------------------------------------------------------------

@dataclass(frozen=True)
class BatchFit:
    """The outcome of :func:`fit_many`: per-scan results (in input order) and the index."""

    results: tuple[FitResult, ...]
    index: Path
    seconds: float
    engine: str

    @property
    def failed(self) -> tuple[FitResult, ...]:
        return tuple(r for r in self.results if not r.ok)


def fit_many(paths: Iterable[str | os.PathLike], out_dir: str | os.PathLike, client: Any = None, *,
             options: FitOptions | None = None, point_labels_dir: str | os.PathLike | None = None,
             resume: bool = False) -> BatchFit:
    """Fit many scans into ``out_dir``: ``<stem>.json`` per scan and ``index.json``.

    Parameters
    ----------
    paths : iterable of path-like
        Scan files, directories and glob patterns (:func:`expand_scans`).
    out_dir : path-like
        The models' folder (created when missing).
    client : distributed.Client, optional
        Run one task per scan on this cluster; serially in this process when None.
    point_labels_dir : path-like, optional
        Also write every input point's primitive id to ``<stem>.npy`` here.
    resume : bool
        Keep the models of an earlier batch in ``out_dir`` that are up to date
        (:func:`up_to_date`) instead of fitting their scans again.
    options : FitOptions, optional
        The single-scan fit's options (seed, units, ...); default: ``worldmodel fit``'s defaults.

    Returns
    -------
    BatchFit
        A failed scan is reported in its result (and the index); it never stops the others.

    Raises
    ------
    InputError
        No scans, an empty pattern, two scans with one stem, a malformed index with
        ``resume``.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> u, v = np.meshgrid(np.linspace(0, 1, 30), np.linspace(0, 1, 30))
    >>> np.save(d / "floor.npy", np.dstack([u, v, 0.01 * u]))
    >>> np.save(d / "broken.npy", np.zeros((3, 2)))
    >>> batch = fit_many([d / "floor.npy", d / "broken.npy"], d / "models")
    >>> [(r.status, r.primitives) for r in batch.results]
    [('ok', 1), ('failed', None)]
    >>> sorted(p.name for p in (d / "models").iterdir())
    ['floor.json', 'index.json']
    """
    t0 = time.perf_counter()
    scans = expand_scans(paths)
    if not scans:
        raise InputError("no scans given")
    # every option of the single-scan fit, so a batch started from Python and one from the
    # command line record the same options (--resume compares them)
    jobs = make_jobs(scans, out_dir, point_labels_dir, asdict(options or FitOptions()))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if point_labels_dir is not None:
        Path(point_labels_dir).mkdir(parents=True, exist_ok=True)
    previous = read_index(out) if resume else {}
    engine = engine_name(client)
    results: list[FitResult | None] = [None] * len(jobs)
    todo: list[int] = []
    for i, job in enumerate(jobs):
        prev = previous.get(job.scan)
        if resume and up_to_date(job, prev):
            results[i] = replace(prev, status="up_to_date", seconds=0.0, error=None)
        else:
            todo.append(i)

    def finished(k: int, result: FitResult) -> None:
        results[todo[k]] = result
        # Rewritten as each scan finishes: an interrupted batch keeps what it did.
        write_index(out, [r for r in results if r is not None], time.perf_counter() - t0, engine)

    def lost(k: int, e: BaseException) -> FitResult:
        # the task never reported: its worker died (out of memory, killed) every time Dask tried
        job = jobs[todo[k]]
        return FitResult(scan=job.scan, status="failed", options=dict(job.options),
                         error=f"{job.scan}: the Dask task failed ({e.__class__.__name__}: {e})".splitlines()[0])

    if client is not None:
        # Largest scans first (longest processing time first): the batch then ends on small
        # scans, and the workers finish close together instead of one waiting on a late big scan.
        todo.sort(key=lambda i: -(_stat(jobs[i].scan) or [0])[0])
    run_tasks(fit_one, [jobs[i] for i in todo], client, desc="scans", on_result=finished, on_error=lost,
              keys=[f"fit-{jobs[i].stem}-{os.urandom(4).hex()}" for i in todo])
    seconds = time.perf_counter() - t0
    final = [r for r in results if r is not None]
    index = write_index(out, final, seconds, engine)
    return BatchFit(results=tuple(final), index=index, seconds=seconds, engine=engine)
