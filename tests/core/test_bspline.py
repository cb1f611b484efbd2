import numpy as np
import pytest

from LastWorkbench.core.bspline import ClosedNurbs, PeriodicBasis


@pytest.fixture
def curve():
    rng = np.random.default_rng(3)
    n = 11
    knots = np.r_[0, np.sort(rng.uniform(0, 20, n - 1)), 20]
    return ClosedNurbs(rng.normal(size=(n, 2)) * 10, knots, 3, rng.uniform(0.5, 2, n))


def test_partition_of_unity_and_periodicity(curve):
    b = curve.basis
    u = np.linspace(-5, 25, 301)
    assert np.allclose(b.design(u).sum(axis=1), 1.0, atol=1e-14)
    assert np.allclose(curve.evaluate(u), curve.evaluate(u + curve.period), atol=1e-12)


def test_rational_derivatives_match_finite_differences(curve):
    u, h = np.linspace(0.3, 19.7, 40), 1e-5
    fd1 = (curve.evaluate(u + h) - curve.evaluate(u - h)) / (2 * h)
    fd2 = (curve.evaluate(u + h) - 2 * curve.evaluate(u) + curve.evaluate(u - h)) / h ** 2
    assert np.abs(fd1 - curve.evaluate(u, 1)).max() < 1e-6 * np.abs(fd1).max()
    assert np.abs(fd2 - curve.evaluate(u, 2)).max() < 1e-3 * np.abs(fd2).max()


def test_c2_across_the_seam(curve):
    t0, t1 = curve.knots[0], curve.knots[-1]
    for d in (0, 1, 2):
        assert np.allclose(curve.evaluate([t0], d), curve.evaluate([t1 - 1e-12], d), atol=1e-6)


def test_bending_gram_matches_numeric_integral(curve):
    b = curve.basis
    u = np.linspace(b.knots[0], b.knots[-1], 200001)[:-1]
    rows = b.design(u, 2)
    numeric = rows.T @ rows * (b.period / len(u))
    assert np.allclose(b.gram(2), numeric, rtol=2e-3, atol=1e-6 * np.abs(numeric).max())
    # translations cost no bending energy; nothing else is free
    eig = np.linalg.eigvalsh(b.gram(2))
    assert abs(eig[0]) < 1e-10 * eig[-1] and eig[1] > 1e-6 * eig[-1]


def test_dict_round_trip(curve):
    again = ClosedNurbs.from_dict(curve.to_dict())
    u = np.linspace(0, 20, 50)
    assert np.allclose(again.evaluate(u), curve.evaluate(u), atol=1e-12)


def test_bad_knots_refused():
    with pytest.raises(ValueError):
        PeriodicBasis([0, 1, 1, 2, 3], 3)
