import numpy as np
import pytest

from LastWorkbench.core.errors import FitError
from LastWorkbench.core.fit import estimate_noise, fit_closed_section

from .shapes import ellipse, superellipse


def true_distance(curve, analytic_dense):
    """Max distance of the fitted curve from a dense polyline of the true curve."""
    from scipy.spatial import cKDTree
    tree = cKDTree(analytic_dense)
    return tree.query(curve.sample(4000)[:, :2])[0].max()


@pytest.mark.parametrize("tol", [0.1, 0.05, 0.01])
def test_clean_section_within_tolerance(tol):
    q = superellipse()
    r = fit_closed_section(q, tolerance=tol)
    assert r.stopped == "tolerance"
    assert r.max_deviation <= tol
    # the reported deviation is the real one: check against an independent distance
    from scipy.spatial import cKDTree
    d = cKDTree(r.curve.sample(20000)).query(q)[0]
    assert d.max() <= tol * 1.01 + 1e-3
    assert np.all(r.curve.weights == 1.0)


def test_pole_budget_on_clean_data():
    r = fit_closed_section(superellipse(), tolerance=0.05)
    assert len(r.curve.poles) <= 33     # OCCT's approximate needs 33 here (see make bench)


def test_noisy_section_stops_at_noise_floor():
    rng = np.random.default_rng(7)
    q = superellipse()
    noisy = q + rng.normal(0, 0.05, q.shape)
    r = fit_closed_section(noisy, tolerance=0.05)
    assert r.stopped == "noise floor"
    assert len(r.curve.poles) < 40
    assert 0.04 < r.noise_sigma < 0.07
    # it follows the shape, not the noise: close to the clean curve
    assert true_distance(r.curve, superellipse(20000)) < 0.1   # the noise itself reaches 0.15


def test_noise_estimate_on_clean_data_is_tiny():
    assert estimate_noise(superellipse()) < 0.005


def test_hole_is_bridged_smoothly():
    q = ellipse(360)
    keep = ~((np.arange(360) > 250) & (np.arange(360) < 300))   # a 50-degree hole
    r = fit_closed_section(q[keep], tolerance=0.05)
    assert r.max_deviation <= 0.05
    assert true_distance(r.curve, ellipse(20000)) < 1.0
    # no wiggle in the gap: curvature stays bounded like the ellipse's
    u = np.linspace(r.curve.knots[0], r.curve.knots[-1], 2000)
    d1, d2 = r.curve.evaluate(u, 1), r.curve.evaluate(u, 2)
    kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    assert kappa.max() < 2 * 50 / 30 ** 2


def test_seam_is_c2():
    r = fit_closed_section(superellipse(start=0.3), tolerance=0.05)
    c, t0, t1 = r.curve, r.curve.knots[0], r.curve.knots[-1]
    for d in (1, 2):
        assert np.allclose(c.evaluate([t0], d), c.evaluate([t1 - 1e-10], d), rtol=1e-6, atol=1e-6)


def test_centripetal_parameters():
    r = fit_closed_section(superellipse(), tolerance=0.05, parametrization="centripetal")
    assert r.max_deviation <= 0.05


@pytest.mark.parametrize("points, message", [
    (np.zeros((5, 2)), "distinct points"),
    (superellipse(7), "at least 8"),
    (np.r_[superellipse(50), [[np.nan, 0]]], "NaN"),
    (np.zeros((50, 4)), "shape"),
])
def test_bad_sections_refused(points, message):
    with pytest.raises(FitError, match=message) as info:
        fit_closed_section(points, where="foot.stl: section z=12.0 mm")
    assert "foot.stl" in str(info.value) and "\n" not in str(info.value)


def test_no_knots_crowd_and_no_swing_between_points():
    """Knots keep MIN_GAP_FRACTION of a data spacing apart (OCCT refuses closer ones), and
    between the data points the curve stays by its chords (no spike where a span holds
    too few points)."""
    from LastWorkbench.core.fit import MIN_GAP_FRACTION
    rng = np.random.default_rng(7)
    pts = superellipse(720) + rng.normal(0, 0.05, (720, 2))
    pts[100:104] += [0.8, 0.0]                 # a burr: refinement crowds here
    r = fit_closed_section(pts, 0.02)
    spacing = np.median(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    assert np.diff(r.curve.knots).min() >= 0.9 * MIN_GAP_FRACTION * spacing
    assert r.max_between <= max(2.0 * r.max_deviation, 0.1) + 0.05


def _circle(m, r):
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return np.c_[r * np.cos(t), r * np.sin(t)]


@pytest.mark.parametrize("m, r, tol", [(12, 10.0, 0.02), (32, 33.0, 0.005), (21, 40.0, 0.01)])
def test_sparse_section_meets_the_tolerance(m, r, tol):
    """Too few points for a noise estimate: the tolerance is met (once 'max poles' with
    poles capped at half the points, or a 'noise floor' that was the circle's curvature)."""
    q = _circle(m, r)
    res = fit_closed_section(q, tol)
    assert res.stopped == "tolerance" and res.max_deviation <= tol
    # the true distance of the points to the curve, and the curve stays on the circle
    from ..properties.test_fit_property import distance_to_curve
    assert distance_to_curve(res.curve, q).max() <= tol * 1.01 + 1e-6
    rad = np.linalg.norm(res.curve.sample(2000), axis=1)
    assert np.abs(rad - r).max() < max(0.02 * r, 0.2)
    assert res.noise_sigma == 0.0


def test_figure_eight_is_refused():
    t = np.linspace(0, 2 * np.pi, 160, endpoint=False)
    eight = np.c_[50 * np.sin(t), 30 * np.sin(t) * np.cos(t)]
    with pytest.raises(FitError, match="crosses itself") as info:
        fit_closed_section(eight, 0.05, where="tube.stl: section z=8.0 mm")
    assert str(info.value).startswith("tube.stl: section z=8.0 mm: ") and "\n" not in str(info.value)


def test_fit_that_would_cross_itself_is_smoothed_instead():
    """Bunched noisy points (pairs almost on each other, noise across them): the adaptive
    fit once folded a span back over them (a small loop); the result now does not cross
    itself and stays within a few noise sigmas."""
    from LastWorkbench.core.polygon import curve_is_simple, is_simple
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False) + 0.9 * rng.uniform(0, 2 * np.pi / 300, 300)
    t = np.sort(np.mod(t, 2 * np.pi))
    r = 24 * (1 + 0.2 * np.cos(5 * t + 1.0) - 0.12 * np.cos(2 * t))
    q = np.c_[r * np.cos(t), r * np.sin(t)] + rng.normal(0, 0.05, (300, 2))
    assert is_simple(q)
    res = fit_closed_section(q, 0.02)
    assert curve_is_simple(res.curve, 4000)
    assert res.stopped == "noise floor" and res.max_deviation <= 6 * 0.05
