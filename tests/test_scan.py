import numpy as np
import pytest

from worldmodel import Scan
from worldmodel.errors import InputError


def test_scan_is_read_only_and_scatters_back(rng):
    pts = rng.normal(size=(5, 3))
    s = Scan(points=pts, source_index=[0, 2, 3, 5, 6], input_points=8, grid_shape=(2, 4))
    with pytest.raises(ValueError):
        s.points[0, 0] = 1
    assert s.dropped_points == 3
    np.testing.assert_array_equal(s.per_input_point(np.array([1, 2, 3, 4, 5])), [1, -2, 2, 3, -2, 4, 5, -2])
    sub = s.subset(np.array([True, False, True, False, True]))
    np.testing.assert_array_equal(sub.source_index, [0, 3, 6])
    np.testing.assert_array_equal(sub.grid_index, [0, 3, 6])


@pytest.mark.parametrize("kwargs, match", [
    (dict(points=np.zeros((3, 2))), r"shape \(N, 3\)"),
    (dict(points=np.array([[0, 0, np.nan]])), "must be finite"),
    (dict(points=np.zeros((2, 3)), input_points=1), "smaller than the finite points"),
    (dict(points=np.zeros((2, 3)), grid_shape=(1, 1)), "outside the grid"),
    (dict(points=np.zeros((2, 3)), viewpoint=[0, 0, 0]), "7 numbers"),
    (dict(points=np.zeros((2, 3)), attributes={"intensity": np.zeros(3)}), "3 rows for 2 points"),
])
def test_scan_validation(kwargs, match):
    with pytest.raises(InputError, match=match):
        Scan(**kwargs)
