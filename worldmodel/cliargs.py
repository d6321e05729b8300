"""What every package's sub-commands share: the parser class, option types and texts.

:mod:`worldmodel.commands` and :mod:`planning.commands` build their sub-commands with
these, so every command reports usage errors alike and states its defaults in ``--help``.
"""

from __future__ import annotations

import argparse
from typing import NoReturn

SCAN_FORMATS = ("PCD (ascii, binary, binary_compressed), PLY (ascii, binary), XYZ/CSV/TXT (3+ numeric "
                "columns, optional header line) or NPY (N x 3); metres")


class HelpFormatter(argparse.HelpFormatter):
    """Help that states every option's default: ``(default: X)`` is appended to an
    option's help unless the option is required, a flag, has no default (None: its help
    says what happens instead) or its help already says ``default``."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (action.default is None or action.default is False or action.default is argparse.SUPPRESS
                or action.required
                or "default" in text.lower() or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


class Parser(argparse.ArgumentParser):
    """argparse that reports usage errors in one line with exit code 2, and states
    defaults in ``--help`` (:class:`HelpFormatter`, also for every sub-command)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def floats(text: str) -> list[float]:
    """Comma-separated numbers, as an argparse ``type``.

    Examples
    --------
    >>> floats("0.1, -2,3")
    [0.1, -2.0, 3.0]
    """
    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def vec3(text: str) -> list[float]:
    """Three comma-separated numbers, as an argparse ``type``."""
    v = floats(text)
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return v


def add_units(s: argparse.ArgumentParser, what: str = "the scan") -> None:
    """The ``--units`` option of a command that reads a scan."""
    from .units import UNIT_CHOICES

    s.add_argument("--units", default="auto", choices=UNIT_CHOICES,
                   help=f"length unit of {what} (auto: metres, with a warning when its spacing and "
                        "extent say otherwise; models are always in metres)")
