"""The 17-class classification against canonical forms built here, independently of
worldmodel.quadric, then moved by random rigid motions and scaled by random factors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from seeding import sweep

from worldmodel.errors import InputError
from worldmodel.primitives import QUADRIC_CLASSES
from worldmodel.quadric import classify_quadric, quadric_value, transform_quadric


def canonical(name: str, a: float, b: float, c: float) -> np.ndarray:
    """4x4 matrix E of the textbook canonical form (Beyer's table) with scales a, b, c > 0."""
    ia, ib, ic = 1 / a**2, 1 / b**2, 1 / c**2
    diag = {
        "real_ellipsoid": ([ia, ib, ic], -1), "imaginary_ellipsoid": ([ia, ib, ic], 1),
        "hyperboloid_one_sheet": ([ia, ib, -ic], -1), "hyperboloid_two_sheets": ([ia, -ib, -ic], -1),
        "real_cone": ([ia, ib, -ic], 0), "imaginary_cone": ([ia, ib, ic], 0),
        "real_elliptic_cylinder": ([ia, ib, 0], -1), "imaginary_elliptic_cylinder": ([ia, ib, 0], 1),
        "hyperbolic_cylinder": ([ia, -ib, 0], -1), "real_intersecting_planes": ([ia, -ib, 0], 0),
        "imaginary_intersecting_planes": ([ia, ib, 0], 0), "real_parallel_planes": ([1, 0, 0], -a * a),
        "imaginary_parallel_planes": ([1, 0, 0], a * a), "coincident_planes": ([1, 0, 0], 0),
    }
    e = np.zeros((4, 4))
    if name in diag:
        d, k = diag[name]
        e[np.arange(3), np.arange(3)] = d
        e[3, 3] = k
    elif name == "elliptic_paraboloid":  # x^2/a^2 + y^2/b^2 - 2 c z = 0
        e[0, 0], e[1, 1] = ia, ib
        e[2, 3] = e[3, 2] = -c
    elif name == "hyperbolic_paraboloid":
        e[0, 0], e[1, 1] = ia, -ib
        e[2, 3] = e[3, 2] = -c
    elif name == "parabolic_cylinder":  # x^2 + 2 a y = 0
        e[0, 0] = 1
        e[1, 3] = e[3, 1] = a
    return e


def coefficients(e: np.ndarray) -> np.ndarray:
    return np.array([e[0, 0], e[1, 1], e[2, 2], e[1, 2], e[0, 2], e[0, 1], e[0, 3], e[1, 3], e[2, 3], e[3, 3]])


def moved(e: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """E' = T^-T E T^-1 for a random rigid T, times a random non-zero factor (either sign)."""
    t = np.eye(4)
    t[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    t[:3, 3] = rng.uniform(-2, 2, 3)
    ti = np.linalg.inv(t)
    s = rng.choice([-1, 1]) * 10 ** rng.uniform(-3, 3)
    return s * ti.T @ e @ ti, t


def test_every_class_has_a_canonical_form():
    assert len(QUADRIC_CLASSES) == 17
    for name in QUADRIC_CLASSES:
        assert np.any(canonical(name, 1.0, 2.0, 3.0))


def test_all_17_classes_under_random_rigid_motions_and_scalings():
    rng = np.random.default_rng(sweep(7))
    hits, total = 0, 0
    for name in QUADRIC_CLASSES:
        for _ in range(25):
            a, b, c = rng.uniform(0.3, 3.0, 3)
            e, _ = moved(canonical(name, a, b, c), rng)
            hits += classify_quadric(coefficients(e)) == name
            total += 1
    assert hits == total


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(QUADRIC_CLASSES), st.integers(0, 2**31 - 1))
def test_class_is_invariant(name, seed):
    rng = np.random.default_rng(sweep(seed))
    e, _ = moved(canonical(name, *rng.uniform(0.5, 2.0, 3)), rng)
    q = coefficients(e)
    assert classify_quadric(q) == name
    assert classify_quadric(-3.7 * q) == name


def test_transform_quadric_moves_the_surface():
    rng = np.random.default_rng(sweep(3))
    e = canonical("real_ellipsoid", 1.0, 2.0, 0.5)
    th, ph = rng.uniform(0, np.pi, 50), rng.uniform(0, 2 * np.pi, 50)
    pts = np.column_stack([np.sin(th) * np.cos(ph), 2 * np.sin(th) * np.sin(ph), 0.5 * np.cos(th)])
    t = np.eye(4)
    t[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    t[:3, 3] = [1.0, -2.0, 0.5]
    q2 = transform_quadric(coefficients(e), t)
    assert np.abs(quadric_value(q2, pts @ t[:3, :3].T + t[:3, 3])).max() < 1e-10


def test_real_and_imaginary_cylinders_and_parallel_planes_are_separated():
    # Same ranks, same eigenvalue signs: only the sign of the completed constant differs.
    assert classify_quadric([1, 1, 0, 0, 0, 0, 0, 0, 0, -1]) == "real_elliptic_cylinder"
    assert classify_quadric([1, 1, 0, 0, 0, 0, 0, 0, 0, 1]) == "imaginary_elliptic_cylinder"
    assert classify_quadric([-1, -1, 0, 0, 0, 0, 0, 0, 0, 1]) == "real_elliptic_cylinder"
    # (x - 1)^2 = 4 -> x^2 - 2x - 3: real; (x - 1)^2 = -4 -> x^2 - 2x + 5: imaginary.
    assert classify_quadric([1, 0, 0, 0, 0, 0, -1, 0, 0, -3]) == "real_parallel_planes"
    assert classify_quadric([1, 0, 0, 0, 0, 0, -1, 0, 0, 5]) == "imaginary_parallel_planes"


def test_rank_tolerance_is_relative():
    # A cylinder with a tiny third eigenvalue: a cylinder at a loose tolerance, an
    # ellipsoid at a strict one.
    q = np.array([1, 1, 1e-7, 0, 0, 0, 0, 0, 0, -1.0])
    assert classify_quadric(q, tol=1e-5) == "real_elliptic_cylinder"
    assert classify_quadric(q, tol=1e-10) == "real_ellipsoid"
    assert classify_quadric(q * 1e12, tol=1e-5) == "real_elliptic_cylinder"


def test_first_degree_and_bad_input_are_errors():
    with pytest.raises(InputError, match="no quadratic part"):
        classify_quadric([0, 0, 0, 0, 0, 0, 1, 0, 0, -1])
    with pytest.raises(InputError, match="all zero"):
        classify_quadric(np.zeros(10))
    with pytest.raises(InputError, match="shape"):
        classify_quadric([1, 2, 3])
    with pytest.raises(InputError, match="finite"):
        classify_quadric([np.nan] * 10)
