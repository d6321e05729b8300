"""Leaving a short command's process without tearing the interpreter down.

A warm ``worldmodel plan`` does about a second of work, and Python's finalisation after it
costs another quarter of that in CPU: a full garbage collection over the million objects
numba, llvmlite and OMPL's bindings create, then deallocating every module. None of it is
needed once the command's outputs are written and closed. A command that knows this (it
writes its outputs atomically and starts no threads) calls :func:`request`; the console
script (:func:`worldmodel.cli.run`) then runs the exit handlers (:mod:`atexit`), flushes
the standard streams and ends the process with :func:`os._exit`. In-process callers of
:func:`worldmodel.cli.main` (tests, notebooks) are not affected: only ``run`` acts on the
request, and only when no other Python thread is alive.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading

__all__ = ["exit_now", "request", "requested"]

_requested = False


def request() -> None:
    """Ask the console script to skip interpreter teardown when the command returns."""
    global _requested
    _requested = True


def requested() -> bool:
    """Whether :func:`request` was called (and no other Python thread is alive).

    Examples
    --------
    >>> requested()
    False
    """
    return _requested and threading.active_count() == 1


def exit_now(code: int) -> None:
    """Run the exit handlers, flush stdout and stderr, and end the process with ``code``
    without finalising the interpreter."""
    try:
        atexit._run_exitfuncs()  # what a normal exit runs first (logging, weakref finalizers)
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing more can be said
                pass
        os._exit(code)
