"""Atomic file output: write to a temporary file beside the target, then rename.

Interrupted work (Ctrl-C, SIGTERM: the CLI turns both into exceptions) removes its
temporary files and leaves every target as it was. Outputs that belong together (a model and
its point labels, a benchmark's files) are committed together by :func:`atomic_paths` and
:func:`staged_directory`, with SIGINT and SIGTERM held off for the few renames. Two
processes writing the same output never interleave: each writes its own temporary file and
the last complete rename wins.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

_HELD = {signal.SIGINT, signal.SIGTERM}


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Delay SIGINT and SIGTERM (delivered when the block ends) in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _temp_beside(target: Path, suffix: str | None) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix if suffix is not None else target.suffix,
        dir=target.parent,
    )
    os.close(fd)
    # mkstemp creates 0600; give the output the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    Use this for writers that want a file name (numpy, trimesh, matplotlib). On an
    exception the temporary file is removed and ``path`` is left untouched.

    Parameters
    ----------
    path : str or os.PathLike
        The final destination.
    suffix : str, optional
        Suffix of the temporary file (defaults to the destination's, so writers that
        choose the format by extension keep working).
    """
    with atomic_paths(path, suffixes=[suffix]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_paths(*paths: str | os.PathLike, suffixes: list[str | None] | None = None) -> Iterator[list[Path]]:
    """Temporary paths for several outputs that are committed together, or not at all.

    Parameters
    ----------
    *paths : str or os.PathLike
        The final destinations (any folders).
    suffixes : list of str or None, optional
        Per path, the temporary file's suffix (default: the destination's).

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with atomic_paths(d / "model.json", d / "labels.npy") as (m, l):
    ...     _ = m.write_text("{}")
    ...     np.save(l, np.zeros(3))
    >>> sorted(p.name for p in d.iterdir())
    ['labels.npy', 'model.json']
    """
    targets = [Path(p) for p in paths]
    tmps: list[Path] = []
    try:
        for target, suffix in zip(targets, suffixes or [None] * len(targets)):
            tmps.append(_temp_beside(target, suffix))
        yield tmps
        with _signals_held():
            for tmp, target in zip(tmps, targets):
                os.replace(tmp, target)
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        raise


@contextlib.contextmanager
def staged_directory(directory: str | os.PathLike) -> Iterator[Path]:
    """A staging folder beside ``directory``; on success its files move into ``directory``.

    For outputs whose file names are known only as they are written (a benchmark's plots and
    logs). Files of ``directory`` that the new output does not replace are kept. On failure
    or interruption the staging folder is removed and ``directory`` is unchanged.
    """
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        yield stage
        with _signals_held():
            target.mkdir(exist_ok=True)
            for item in sorted(stage.iterdir()):
                os.replace(item, target / item.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file for writing; it replaces ``path`` only if the block succeeds."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
