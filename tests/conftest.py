import os

import numpy as np
import pytest
from hypothesis import settings
from seeding import OFFSET, sweep

# The suite is deterministic: hypothesis draws the same examples on every machine and run
# (no example database carried between runs). Seed sweeps (benchmarks/seed_sweep.py) explore
# instead: fresh random examples, a different stream per sweep offset.
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False, database=None)
settings.load_profile("explore" if OFFSET else os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(sweep(12345))
