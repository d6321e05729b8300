import numpy as np
import pytest
from seeding import sweep


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(sweep(12345))
