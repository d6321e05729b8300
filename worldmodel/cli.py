"""The ``worldmodel`` command line.

Exit codes: 0 success, 2 bad usage or bad input (one line on stderr naming the file and
the problem), 1 internal error. Each package registers its own sub-commands
(:mod:`worldmodel.commands`, :mod:`planning.commands`); this is the only module of
``worldmodel`` that imports ``planning``, in one line of :func:`build_parser`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence

from . import commands
from .cliargs import Parser
from .errors import WorldModelError
from .progress import set_quiet


def build_parser() -> argparse.ArgumentParser:
    """The ``worldmodel`` parser: this package's sub-commands, then the planning layer's."""
    p = Parser(prog="worldmodel", description=(
        "Range scans to compact world models of fitted primitives; FCL collision scenes, "
        "OMPL planning, benchmarks against the raw triangulated scan, meshcat previews."),
        epilog="Exit codes: 0 success, 2 bad usage or bad input, 3 no path found (plan), 1 internal error. "
               "'worldmodel COMMAND --help' describes each command.")
    p.add_argument("--quiet", action="store_true", help="no progress bars (shown on a terminal only anyway)")
    p.add_argument("--version", action="version", version="worldmodel 0.1.0")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    commands.register(sub)
    from planning.commands import register as register_planning  # the one way into planning

    register_planning(sub)
    return p


def _about_file(error: WorldModelError, args: argparse.Namespace) -> str:
    """The error's message, prefixed with the command's input file when the error does not
    name a file of its own (a fit that fails on the points of ``POINTS``, say)."""
    if getattr(error, "path", None) is None:
        for name in ("scan", "points", "model"):
            source = vars(args).get(name)
            if isinstance(source, list) and len(source) == 1:  # fit's SCAN... of one scan
                source = source[0]
            if isinstance(source, str):
                return f"{source}: {error}"
    return str(error)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is, so outputs unwind as on Ctrl-C."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (tests call ``main([...])``).

    SIGINT (Ctrl-C) and SIGTERM interrupt the command where it is: temporary files are
    removed, no output is left half-written, and the exit code is 130 or 143.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    set_quiet(args.quiet)
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    try:
        return int(args.func(args) or 0)
    except WorldModelError as e:
        print(f"worldmodel {args.command}: error: {_about_file(e, args)}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"worldmodel {args.command}: terminated (SIGTERM); outputs left as they were", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"worldmodel {args.command}: interrupted; outputs left as they were", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as e:  # an internal error: one line unless debugging
        if os.environ.get("WORLDMODEL_DEBUG"):
            traceback.print_exc()
        print(f"worldmodel {args.command}: internal error: {e.__class__.__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def run() -> None:
    """The console script: :func:`main`, then exit. A command that asked for it
    (:mod:`worldmodel.quickexit`: ``plan``) leaves without tearing the interpreter down,
    about 0.3 s of CPU after a warm plan."""
    from . import quickexit

    code = main()
    if quickexit.requested():
        quickexit.exit_now(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
