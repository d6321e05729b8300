"""Every sub-command's --help describes every argument and states its default; the robot
specs and bench scenes are listed; the bench presets the help states are the ones it uses."""

import argparse
import re

import pytest

from worldmodel.cli import build_parser


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _help_of(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The rendered help of one argument, as --help prints it (whitespace collapsed)."""
    formatter = parser._get_formatter()
    return " ".join(formatter._expand_help(action).split()) if action.help else ""


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_argument_is_described_with_its_default(command):
    parser = _subparsers()[command]
    # without whitespace: argparse wraps lines at spaces and hyphens
    text = "".join(parser.format_help().split())
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = action.option_strings[-1] if action.option_strings else action.dest
        help_text = _help_of(parser, action)
        assert help_text, f"{command} {name}: no description"
        assert "".join(help_text.split()) in text
        flag = isinstance(action, (argparse._StoreTrueAction, argparse._StoreConstAction))
        if action.option_strings and not action.required and not flag:
            # an option with a value says what happens without it
            assert "default" in help_text.lower(), f"{command} {name}: no default in {help_text!r}"


def test_robots_and_bench_scenes_are_listed():
    from planning.bench import FIXTURE_SCENES

    subs = _subparsers()
    for command in ("plan", "bench"):
        text = " ".join(subs[command].format_help().split())
        for spec in ("sphere:R", "box:X,Y,Z", "mesh:PATH", "urdf:PATH", "panda"):
            assert spec in text, (command, spec)
    bench = " ".join(subs["bench"].format_help().split())
    for scene in FIXTURE_SCENES:
        assert scene in bench
    fit = " ".join(subs["fit"].format_help().split())
    assert "-2 non-finite" in fit and "-1 unmodeled" in fit


def test_bench_help_states_the_presets_it_uses():
    from planning import bench

    parser = _subparsers()["bench"]
    for dest, key in (("problems", "problems"), ("runs", "runs"), ("time", "time"), ("queries", "queries"),
                      ("motions", "motions")):
        action = next(a for a in parser._actions if a.dest == dest)
        m = re.search(r"default: ([\d.]+); ([\d.]+) with --quick", _help_of(parser, action))
        assert m, action.help
        assert float(m.group(1)) == bench.DEFAULTS[key] and float(m.group(2)) == bench.QUICK[key]
    args = build_parser().parse_args(["bench", "corner", "-o", "x"])
    c = bench.config_from_args(args)
    assert (c.problems, c.runs, c.time_limit, c.queries, c.motions) == (3, 2, 5.0, 500, 100)
    quick = bench.config_from_args(build_parser().parse_args(["bench", "corner", "-o", "x", "--quick"]))
    assert (quick.problems, quick.runs, quick.time_limit, quick.queries, quick.motions) == (2, 1, 2.0, 200, 30)
    mixed = bench.config_from_args(build_parser().parse_args(["bench", "-o", "x", "--quick", "--runs", "3"]))
    assert (mixed.problems, mixed.runs) == (2, 3)  # an explicit option wins over the preset


def test_parser_states_the_preview_constants_without_importing_it():
    # The parser's copy of the preview's colour modes and point budget is the preview's own,
    # and building the parser (every command does) imports neither planning.preview nor
    # anything heavy a command may not need (numba, OMPL, scipy, the bench's modules).
    import json
    import subprocess
    import sys
    from pathlib import Path

    from planning import commands
    from planning.preview import style

    assert commands.PREVIEW_COLOR_MODES == style.COLOR_MODES
    assert commands.PREVIEW_MAX_POINTS == style.DEFAULT_MAX_POINTS
    code = """
import json, sys
from worldmodel.cli import build_parser
build_parser().parse_args(["plan", "m.json", "--robot", "sphere:0.1", "--start", "0,0,0", "--goal", "1,1,1", "-o", "p"])
print(json.dumps(sorted(m for m in ("planning.preview", "planning.bench.command", "numba", "ompl", "scipy")
                        if m in sys.modules)))
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == []
