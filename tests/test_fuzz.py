"""Fuzzing every reader (bounded here; ``benchmarks/fuzz_readers.py`` runs the long campaign).

Every mutated file ends in a clean read or an ``InputError`` that names the file in one line,
never another exception, never an allocation larger than the file justifies."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings

from fixtures.fuzz import READERS, check_case, mutated

# 120 derandomized cases per reader keep the suite deterministic and take ~1-3 s each.
CASES = 120


@pytest.mark.parametrize("name", list(READERS))
def test_seed_files_are_valid(name, tmp_path):
    reader = READERS[name]
    for data in reader.seeds:
        assert check_case(reader, data, tmp_path).kind == "ok"


@pytest.mark.parametrize("name", list(READERS))
def test_mutated_files_keep_the_contract(name, tmp_path_factory):
    reader = READERS[name]
    directory = tmp_path_factory.mktemp(name)

    @settings(max_examples=CASES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutated(reader))
    def case(data):
        check_case(reader, data, directory)

    case()
