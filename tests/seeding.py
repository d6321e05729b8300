"""Seeds of the statistical tests, shifted for seed sweeps.

Every random choice in a statistical test takes its seed through :func:`sweep`. A normal run
uses the seeds as written (offset 0); ``benchmarks/seed_sweep.py`` runs the suite with
``WORLDMODEL_TEST_SEED_OFFSET=1, 2, ...`` to find the worst case of each threshold across seeds,
which the threshold's comment then states with its margin.
"""

from __future__ import annotations

import os

OFFSET = int(os.environ.get("WORLDMODEL_TEST_SEED_OFFSET", "0"))


def sweep(seed: int) -> int:
    """``seed`` shifted by the sweep's offset (unchanged in a normal run)."""
    return int(seed) + 1_000_003 * OFFSET
