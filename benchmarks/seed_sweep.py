"""Run the statistical tests over many seeds and report which thresholds fail where.

Every random choice of the tests takes its seed through ``tests/seeding.py``; this script runs
the chosen test files once per seed offset (``WORLDMODEL_TEST_SEED_OFFSET=1..N``; 0 is the
normal run) and writes, per test, the offsets at which it failed. A threshold is set with a
margin over the worst case seen here, stated in the test's comment.

    python benchmarks/seed_sweep.py --offsets 10 -o out/benchmarks/seed_sweep.json [tests/test_x.py ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def statistical_test_files() -> list[str]:
    """Test files whose randomness goes through the sweepable seeds."""
    out = []
    for p in sorted((ROOT / "tests").glob("test_*.py")):
        text = p.read_text()
        if "sweep(" in text or "(rng" in text or ", rng" in text:
            out.append(str(p.relative_to(ROOT)))
    return out


def run_offset(offset: int, files: list[str]) -> dict[str, str]:
    """Failures (test id -> first message line) of one run at ``offset``."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "junit.xml"
        env = dict(os.environ, WORLDMODEL_TEST_SEED_OFFSET=str(offset))
        subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
                        *files], cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        failures = {}
        for case in ET.parse(report).getroot().iter("testcase"):
            bad = case.find("failure") if case.find("failure") is not None else case.find("error")
            if bad is not None:
                failures[f"{case.get('classname')}::{case.get('name')}"] = (bad.get("message") or "")[:300]
        return failures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="test files (default: every statistical test file)")
    ap.add_argument("--offsets", type=int, default=10, help="seed offsets 1..N to run")
    ap.add_argument("--first", type=int, default=1, help="the first offset")
    ap.add_argument("-o", "--output", default="out/benchmarks/seed_sweep.json")
    args = ap.parse_args(argv)
    files = args.files or statistical_test_files()
    result = {"files": files, "offsets": args.offsets, "failures": {}}
    for offset in range(args.first, args.first + args.offsets):
        t0 = time.perf_counter()
        fails = run_offset(offset, files)
        for test, msg in fails.items():
            result["failures"].setdefault(test, []).append({"offset": offset, "message": msg})
            print(f"offset {offset}: FAILED {test}: {msg[:200]}", file=sys.stderr, flush=True)
        print(f"offset {offset}: {len(fails)} failures ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    for test, runs in sorted(result["failures"].items()):
        print(f"{test}: failed at offsets {[r['offset'] for r in runs]}: {runs[0]['message'][:120]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
