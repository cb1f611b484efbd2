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
