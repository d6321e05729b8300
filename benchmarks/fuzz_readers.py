"""The long fuzzing campaign: many mutated files per reader, every unexpected outcome recorded.

Runs :mod:`fixtures.fuzz`'s strategies (the ones ``tests/test_fuzz.py`` runs a few of) with
``--cases`` examples per reader, never stopping at a failure, and writes per reader: cases
tried, clean reads, clean ``InputError`` rejections, unexpected exceptions (with the first few
messages), the largest allocation, and the seconds taken.

    python benchmarks/fuzz_readers.py --cases 10000 -o out/benchmarks/fuzz.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from hypothesis import HealthCheck, given, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fixtures.fuzz import READERS, check_case, mutated  # noqa: E402


def campaign(name: str, cases: int) -> dict:
    reader = READERS[name]
    counts = {"cases": 0, "ok": 0, "input_error": 0, "unexpected": 0}
    examples: list[str] = []
    peak = 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        @settings(max_examples=cases, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(mutated(reader))
        def case(data):
            nonlocal peak
            counts["cases"] += 1
            try:
                outcome = check_case(reader, data, tmp)
            except BaseException as e:  # noqa: BLE001 - every unexpected outcome is the finding
                if isinstance(e, KeyboardInterrupt):
                    raise
                counts["unexpected"] += 1
                if len(examples) < 5:
                    examples.append(f"{e.__class__.__name__}: {str(e)[:200]} (input {data[:80]!r})")
                return
            counts[outcome.kind] += 1
            peak = max(peak, outcome.peak_bytes)

        case()
    return {**counts, "unexpected_examples": examples, "peak_allocation_bytes": peak,
            "seconds": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=10_000, help="mutated files per reader")
    ap.add_argument("--readers", default=",".join(READERS), help="comma-separated reader names")
    ap.add_argument("-o", "--output", default="out/benchmarks/fuzz.json")
    args = ap.parse_args(argv)
    results = {}
    for name in args.readers.split(","):
        results[name] = r = campaign(name, args.cases)
        print(f"{name:12s} {r['cases']:6d} cases: {r['ok']:6d} read, {r['input_error']:6d} rejected, "
              f"{r['unexpected']} unexpected; peak {r['peak_allocation_bytes'] / 2**20:.1f} MB; {r['seconds']} s",
              file=sys.stderr, flush=True)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cases_per_reader": args.cases, "readers": results}, indent=1))
    return 1 if any(r["unexpected"] for r in results.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
