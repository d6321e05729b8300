"""Every shell command of the README runs as written, in order, from the repository's
files (the fresh-checkout state: the bundled fixtures, nothing generated), in a scratch
directory.

Shell blocks are picked up generically: every fenced block tagged sh/bash/shell/console, or
untagged whose first command is one of :data:`PROGRAMS`; ``\\`` continuations are joined,
``#`` comments and ``$`` prompts stripped. A command runs as written unless it matches a
rule of :data:`REDUCED`, which either runs a reduced-size form of it (long benchmarks) or
says why it is not run here. A command that fails, or a new long one that exceeds
:data:`TIMEOUT`, fails the test: add a rule for it rather than let it slip by.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SHELL_TAGS = {"sh", "bash", "shell", "console"}
PROGRAMS = {"worldmodel", "make", "python", "python3", "pip", "bash", "ls", "cat"}
TIMEOUT = 600  # seconds per command (a loaded shared machine runs them several times slower)

_BENCH_REDUCED = "--quick --problems 1 --runs 1 --time 1 --queries 30 --motions 5"
# (pattern over the whole command, replacement or None, why). The first match decides.
REDUCED: list[tuple[str, str | None, str]] = [
    (r"make test", None, "the test suite itself"),
    (r"make (install|clean)", None, "changes the environment this suite runs in"),
    (r"make demo", "worldmodel demo -o out", "what its recipe runs, in the installed environment"),
    (r"make bench", None, "the full benchmark set (minutes); `worldmodel bench` commands run with --quick"),
    (r"(worldmodel (?:--quiet )?bench (?:corner|bowl|pipe_rack|quadric_zoo)\b.*)",
     r"\1 " + _BENCH_REDUCED + " --rays 6000", "a single-problem --quick benchmark on a coarse simulated scan"),
    (r"(worldmodel (?:--quiet )?bench .*)", r"\1 " + _BENCH_REDUCED, "a single-problem --quick benchmark"),
]


def shell_blocks(text: str) -> list[list[str]]:
    """The shell commands of each shell block of a Markdown text, in order."""
    blocks = []
    for m in re.finditer(r"^```([^\n`]*)\n(.*?)^```", text, flags=re.M | re.S):
        tag = m.group(1).strip().lower()
        commands = []
        for line in m.group(2).replace("\\\n", " ").splitlines():
            line = line.strip()
            if line.startswith("$ "):
                line = line[2:]
            if "#" in line:  # a comment (no README command quotes a '#')
                line = line[: line.index("#")].strip()
            if line:
                commands.append(" ".join(line.split()))
        if not commands:
            continue
        first = shlex.split(commands[0])[0]
        if tag in SHELL_TAGS or (tag == "" and os.path.basename(first) in PROGRAMS):
            blocks.append(commands)
    return blocks


def planned(command: str) -> tuple[str | None, str]:
    """What this test runs for a README command (None: not run) and why."""
    for pattern, replacement, why in REDUCED:
        if re.fullmatch(pattern, command):
            return (None if replacement is None else re.sub(pattern, replacement, command)), why
    return command, "as written"


def test_blocks_are_found():
    blocks = shell_blocks(README.read_text(encoding="utf-8"))
    commands = [c for b in blocks for c in b]
    # the README's two-commands block and its session at least
    assert "make demo" in commands and any(c.startswith("worldmodel plan ") for c in commands)
    assert sum(c.startswith("worldmodel ") for c in commands) >= 6
    assert planned("worldmodel bench corner -o x")[0] == f"worldmodel bench corner -o x {_BENCH_REDUCED} --rays 6000"
    assert planned("worldmodel bench mug -o x")[0] == f"worldmodel bench mug -o x {_BENCH_REDUCED}"
    assert planned("make test")[0] is None


@pytest.mark.slow
def test_readme_commands_run_as_written(tmp_path):
    # the fresh-checkout state: the repository's bundled files, outputs in a scratch dir
    for name in ("fixtures", "benchmarks"):
        (tmp_path / name).symlink_to(ROOT / name, target_is_directory=True)
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    ran = 0
    for block in shell_blocks(README.read_text(encoding="utf-8")):
        for command in block:
            run, why = planned(command)
            if run is None:
                continue
            proc = subprocess.run(["bash", "-c", run], cwd=tmp_path, env=env, capture_output=True, text=True,
                                  timeout=TIMEOUT)
            assert proc.returncode == 0, (f"README command failed ({why}): {run}\n"
                                          f"stdout: {proc.stdout[-2000:]}\nstderr: {proc.stderr[-2000:]}")
            ran += 1
    assert ran >= 6
    # the session's outputs exist where the README says
    for out in ("out/mug_raw.ply", "out/mug.json", "out/mug_labels.npy", "out/mug_path.json", "out/mug.html"):
        assert (tmp_path / out).stat().st_size > 0, out
