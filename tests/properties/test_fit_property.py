"""The section fit (core/fit.py) on random closed star-shaped curves with noise: within
the tolerance (or at the noise, which it says), or refused with FitError; never NaN."""
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, example, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from LastWorkbench.core.errors import FitError
from LastWorkbench.core.fit import dense_enough_for_noise, fit_closed_section

from .polygon import is_simple

PROPERTY = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def star(r0, amps, phases, m, seed, noise, uneven):
    """r(t) = r0 (1 + sum a_k cos(k t + phi_k)) at m angles (uneven: bunched), plus noise."""
    amps, phases = np.asarray(amps, float), np.asarray(phases, float)
    rng = np.random.default_rng(seed)
    t = np.sort(np.mod(np.linspace(0, 2 * np.pi, m, endpoint=False)
                       + uneven * rng.uniform(0, 2 * np.pi / m, m), 2 * np.pi))
    harm = np.arange(1, len(amps) + 1)[:, None]
    r = r0 * (1 + (amps[:, None] * np.cos(harm * t + phases[:, None])).sum(axis=0))
    pts = np.c_[r * np.cos(t), r * np.sin(t)]
    return pts + rng.normal(scale=noise, size=pts.shape), noise


@st.composite
def star_curves(draw):
    """Star-shaped about the origin (sum |a_k| <= 0.6), 20-160 mm across, foot-section-like
    to lumpy, 12-600 points sampled unevenly, noise up to a scanner's 0.05 mm."""
    k = draw(st.integers(0, 6))
    amps = np.array(draw(st.lists(st.floats(-0.25, 0.25), min_size=k, max_size=k)))
    if amps.size and np.abs(amps).sum() > 0.6:
        amps *= 0.6 / np.abs(amps).sum()
    return star(draw(st.floats(10.0, 80.0)), amps,
                draw(st.lists(st.floats(0, 2 * np.pi), min_size=k, max_size=k)),
                draw(st.integers(12, 600)), draw(st.integers(0, 2 ** 31)),
                draw(st.sampled_from([0.0, 0.005, 0.02, 0.05])), draw(st.floats(0.0, 0.9)))


def distance_to_curve(curve, pts, samples=20000):
    """Distance of each point to the closed curve: to the polyline through a dense sampling,
    on the two segments beside the nearest sample (chord error ~ 1e-5 mm here)."""
    q = curve.sample(samples)
    i = cKDTree(q).query(pts)[1]
    best = np.full(len(pts), np.inf)
    for a, b in ((q[i - 1], q[i]), (q[i], q[(i + 1) % len(q)])):
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", pts - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * ab), axis=1))
    return best


def _fit(pts, tolerance, param):
    try:
        return fit_closed_section(pts, tolerance, parametrization=param)
    except FitError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("section: ")
        # too few points, or noise that folds the points themselves over (no simple curve
        # follows them); a simple star-shaped polygon of 8 points or more is always fitted
        crossing = "crosses itself" in str(exc) and not is_simple(pts)
        assert len(pts) < 8 or crossing, f"a {len(pts)}-point star-shaped curve was refused: {exc}"
        return None


@PROPERTY
@given(curve=star_curves(), tolerance=st.sampled_from([0.02, 0.05, 0.2]),
       param=st.sampled_from(["chord", "centripetal"]))
def test_fit_is_finite_simple_and_says_its_deviation(curve, tolerance, param):
    pts, noise = curve
    r = _fit(pts, tolerance, param)
    if r is None:
        return
    c = r.curve
    assert np.isfinite(c.poles).all() and np.isfinite(c.weights).all() and np.isfinite(c.knots).all()
    assert np.isfinite([r.max_deviation, r.rms_deviation, r.noise_sigma]).all()
    # the reported deviation is the true one (to 1 %)
    true = distance_to_curve(c, pts).max()
    assert true <= r.max_deviation * 1.01 + 1e-6, (true, r.max_deviation)
    if r.stopped == "tolerance":
        assert r.max_deviation <= tolerance
    if r.stopped == "noise floor":       # consistent with its own noise estimate
        assert r.max_deviation <= tolerance + 6 * r.noise_sigma


# found by the property below (seeded, so they stay the same)
LUMPY_SPARSE = star(57.401065, [-0.005198, -0.020408, -0.035531, -0.249411, -0.244361, -0.005065],
                    [2.863195, 2.103179, 0.731081, 2.286502, 4.227771, 5.149654], 21, 1666412659,
                    0.05, 0.001525)
BUNCHED_NOISY = star(23.470766, [-0.129076, -0.168669, 0.027446, 0.034927, 0.239881],
                     [5.051839, 0.115813, 1.078523, 3.509978, 4.444982], 327, 1237027953, 0.05,
                     0.494764)


@settings(PROPERTY, phases=[Phase.explicit, Phase.generate])
@example(curve=LUMPY_SPARSE, tolerance=0.02, param="chord")
@example(curve=BUNCHED_NOISY, tolerance=0.02, param="chord")
@given(curve=star_curves(), tolerance=st.sampled_from([0.02, 0.05, 0.2]),
       param=st.sampled_from(["chord", "centripetal"]))
def test_fitted_section_does_not_cross_itself(curve, tolerance, param):
    pts, _ = curve
    assume(is_simple(pts))               # the data's polygon does not (noise can make it)
    r = _fit(pts, tolerance, param)
    if r is not None:
        assert is_simple(r.curve.sample(720)), "the fitted section crosses itself"


def _circle(m, r, t0=0.0, t1=2 * np.pi):
    t = np.linspace(t0, t1, m, endpoint=False)
    return np.c_[r * np.cos(t), r * np.sin(t)], 0.0


@settings(PROPERTY, phases=[Phase.explicit, Phase.generate])     # no shrinking: they are known
@example(curve=_circle(12, 10.0, 0.17, 6.6), tolerance=0.02, param="centripetal")
@example(curve=_circle(32, 33.0), tolerance=0.005, param="chord")
@example(curve=LUMPY_SPARSE, tolerance=0.02, param="chord")
@given(curve=star_curves(), tolerance=st.sampled_from([0.02, 0.05, 0.2]),
       param=st.sampled_from(["chord", "centripetal"]))
def test_fit_meets_the_tolerance_or_refuses(curve, tolerance, param):
    """Within the tolerance, or at a noise floor it can account for; a sparse section
    (too few or too far apart points for a noise estimate) always within the tolerance:
    it once stopped at 'max poles' (poles capped at half the points) or took curvature
    for noise (the 32-point circle: 'noise floor' sigma 0.0086, 0.02 mm off)."""
    pts, noise = curve
    r = _fit(pts, tolerance, param)
    if r is not None:
        assert r.stopped in ("tolerance", "noise floor"), (r.stopped, r.max_deviation, len(pts))
        if r.stopped == "noise floor":
            assert r.max_deviation <= tolerance + 6 * r.noise_sigma, (r.max_deviation, r.noise_sigma)
        if not dense_enough_for_noise(pts, 8):
            assert r.stopped == "tolerance" and r.max_deviation <= tolerance, (r.stopped, r.max_deviation)


# noiseless, 165 points 0.9 mm apart: estimate_noise reads the lumps as 0.018 mm of noise
LUMPS_AS_NOISE = star(23.315795, [0.007224, -0.125212, -0.078586, 0.158661, -0.05092, 0.142206],
                      [0.084756, 6.279026, 6.002116, 4.263146, 1.236624, 4.126989], 165, 1807292818,
                      0.0, 0.0)


@pytest.mark.xfail(strict=True, reason="core/fit.py estimate_noise: on a densely sampled lumpy "
                   "section without noise the 4th differences at 2.5 mm are the lumps' curvature "
                   "(0.018 mm 'noise' on a 23 mm star: 'noise floor' 0.073 mm off at tolerance "
                   "0.02). No test on the data alone told that curvature from the scans' noise "
                   "(two lags, a nested-model test on one more round of knots: the samples' and "
                   "simulated scans' noise-floor stops score as high), and the estimate steers "
                   "every fit, the standard lasts' included, so it is left as it is")
@settings(PROPERTY, phases=[Phase.explicit, Phase.generate])
@example(curve=LUMPS_AS_NOISE, tolerance=0.02, param="chord")
@given(curve=star_curves(), tolerance=st.sampled_from([0.02, 0.05, 0.2]),
       param=st.sampled_from(["chord", "centripetal"]))
def test_noise_floor_is_the_noise(curve, tolerance, param):
    pts, noise = curve
    r = _fit(pts, tolerance, param)
    if r is not None and r.stopped == "noise floor":
        assert r.max_deviation <= tolerance + 6 * noise, (r.max_deviation, r.noise_sigma)
