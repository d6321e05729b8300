import atexit
import os
import shutil
import tempfile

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

# The suite's geometry cache (worldmodel.cache) is its own, not the user's ~/.cache/worldmodel;
# set before anything runs, so command subprocesses inherit it too.
_CACHE = tempfile.mkdtemp(prefix="worldmodel-test-cache-")
os.environ["WORLDMODEL_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(sweep(12345))
