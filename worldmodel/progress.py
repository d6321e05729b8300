"""Progress bars on stderr: shown on a terminal, silent otherwise or when asked."""

from __future__ import annotations

import contextlib
import io
import sys
from collections.abc import Iterable, Iterator
from typing import Any

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Silence (or re-enable) every progress bar of this process (the CLI's ``--quiet``)."""
    global _QUIET
    _QUIET = bool(quiet)


def enabled() -> bool:
    return not _QUIET and sys.stderr.isatty()


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "", **kw: Any):
    """A tqdm bar on stderr, disabled when stderr is not a TTY or ``--quiet`` was given."""
    if not enabled() and iterable is not None:
        return iterable  # no bar: not even tqdm's import (a tenth of a quick command)
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, disable=not enabled(), leave=False, **kw)


def status(message: str) -> None:
    """One progress line on stderr, flushed at once, whether or not stderr is a terminal
    (a long command writing to a file or pipe still shows it is alive); silent with
    ``--quiet``. On a terminal it is written above any active bar."""
    if _QUIET:
        return
    if sys.stderr.isatty():
        from tqdm.auto import tqdm

        tqdm.write(message, file=sys.stderr)
        sys.stderr.flush()
        return
    print(message, file=sys.stderr, flush=True)


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """No progress bars or lines and no printing inside the block: a task on a worker (or one
    of a serial batch) whose output would interleave with the caller's own."""
    quiet = _QUIET
    set_quiet(True)
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        set_quiet(quiet)
