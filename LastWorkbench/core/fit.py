"""Least-squares closed NURBS fit of one cross-section (paper section 3.1).

Written here rather than taken from a library because none does what the paper asks
on closed data: OCCT's approximate() is not periodic (a kink at the seam) and fits the
noise with hundreds of poles; scipy's splprep(per=1) places knots at every data point
or needs a smoothing factor guessed up front.  What we take from scipy is the B-spline
machinery (design matrices, see bspline.py).

The loop: chord-length (or centripetal) parameters over the closed polygon, knots by
averaging the parameters (NURBS Book eq. 9.68-9.69, periodic form) so every span holds
data, a linear least-squares solve with a small bending-energy fairness term, parameter
correction by projecting each point onto the curve, then knots inserted in the spans
whose error exceeds the tolerance, until the max deviation is within tolerance or the
remaining error in every offending span is indistinguishable from scan noise.

Every result is checked before it is returned (_checked): a curve that crosses itself,
or a sparse section left short of the tolerance, is replaced by a smoothing spline on
the data's own parameters (_smoothing_fit), and points in a figure eight are refused
with FitError.  Good data never reach the replacement, so their fits (the standard last
database's included) are what the loop gives.
"""
from dataclasses import dataclass, field

import numpy as np

from .bspline import ClosedNurbs, PeriodicBasis
from .errors import FitError
from .polygon import curve_is_simple, is_simple

# A span is refined while its error is unlikely to be noise alone: its mean squared
# error above the chi-square quantile below (per point), or any point beyond
# NOISE_PEAK noise sigmas (a corner, a bridged hole's edge).
NOISE_QUANTILE_Z = 3.719      # the normal quantile of 0.9999
NOISE_PEAK = 5.0
# 4th differences for the noise floor are taken between points this far apart (mm).
NOISE_LAG_MM = 2.5


def chi2_quantile_per_dof(k):
    """Wilson-Hilferty chi-square quantile / k (scipy.stats costs more than the fit)."""
    k = np.maximum(k, 1).astype(float)
    h = 2.0 / (9.0 * k)
    return (1.0 - h + NOISE_QUANTILE_Z * np.sqrt(h)) ** 3
# Spans whose error is below this fraction of the worst span's wait for the next round.
REFINE_FRACTION = 0.7
# A new knot keeps at least this fraction of the median data spacing from the others.
MIN_GAP_FRACTION = 0.05
# Between data points the curve may leave the chord by its sagitta (on the circle through
# the neighbouring points, or a SAG_RADIUS mm one) plus SPIKE_FACTOR times the larger of
# the tolerance and the deviation at the points, and at least SPIKE_MIN mm (noisy data
# put their chords' midpoints off the curve too); beyond, the knots that allowed it are
# undone (a 0.24 mm swing between points was found on a stored last's section).
SAG_RADIUS = 3.0
SPIKE_FACTOR = 3.0
SPIKE_MIN = 0.2


@dataclass
class FitResult:
    curve: ClosedNurbs
    max_deviation: float           # mm, orthogonal distance data -> curve
    rms_deviation: float
    noise_sigma: float             # mm, noise floor estimated from the data
    n_points: int
    iterations: int
    stopped: str                   # "tolerance" | "noise floor" | "max poles" | "knot gap" |
                                   # "spike guard" | "smoothed" (see _checked)
    params: np.ndarray = field(repr=False, default=None)
    max_between: float = 0.0       # mm, _between_deviation: the curve between the data points


def _parameters(points, method):
    seg = np.linalg.norm(np.diff(np.vstack([points, points[:1]]), axis=0), axis=1)
    if method == "centripetal":
        seg = np.sqrt(seg)
    elif method != "chord":
        raise ValueError(f"unknown parametrisation {method!r}: use 'chord' or 'centripetal'")
    u = np.concatenate([[0.0], np.cumsum(seg)])
    return u[:-1], u[-1]


def averaged_knots(params, period, n_spans):
    """n_spans+1 periodic knots at evenly spaced positions of the data's parameters."""
    m = len(params)
    x = np.arange(n_spans) * (m / n_spans)
    ext = np.concatenate([params, [period]])
    inner = np.interp(x, np.arange(m + 1), ext)
    return np.concatenate([inner, [period]])


def _fairness_penalty(n):
    """Periodic second differences of the poles (a P-spline penalty, Eilers & Marx):
    a cheap stand-in for bending energy that bridges scan holes and tames noise."""
    d2 = np.zeros((n, n))
    i = np.arange(n)
    d2[i, i] = -2.0
    d2[i, (i + 1) % n] = 1.0
    d2[i, (i - 1) % n] = 1.0
    return d2.T @ d2


def _solve(basis, params, points, fairness):
    a = basis.design(params)
    ata = a.T @ a
    pen = _fairness_penalty(basis.n)
    lam = fairness * np.trace(ata) / np.trace(pen)
    return np.linalg.solve(ata + lam * pen, a.T @ points)


def _project(curve, points, u, steps=1):
    """Newton steps on (C(u) - q) . C'(u) = 0: orthogonal foot points for each datum.

    Returns the new parameters and the distances at them (weights are all 1 here)."""
    b = curve.basis
    for _ in range(steps):
        c0, c1, c2 = (b.evaluate(curve.poles, u, d) for d in (0, 1, 2))
        r = c0 - points
        f = np.einsum("ij,ij->i", r, c1)
        df = np.einsum("ij,ij->i", c1, c1) + np.einsum("ij,ij->i", r, c2)
        step = np.where(df > 1e-12, f / np.where(df > 1e-12, df, 1.0), 0.0)
        # never jump more than a fraction of the local span: keeps data order
        limit = 0.5 * np.diff(curve.knots)[curve.basis.span_index(u)]
        u = curve.basis.wrap(u - np.clip(step, -limit, limit))
    return u, np.linalg.norm(b.evaluate(curve.poles, u) - points, axis=1)


def estimate_noise(points, lag_mm=NOISE_LAG_MM):
    """Noise floor (mm) from the data alone: robust spread of 4th differences across the
    contour, taken between points about lag_mm apart.  A smooth contour's 4th differences
    vanish as h^4; white noise's have variance 70 sigma^2.  The lag matters for meshes:
    a plane cut interpolates noisy vertices, so neighbouring points share their noise."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    lag_mm = min(lag_mm, seg.sum() / 100)      # small sections are all curvature
    lag = int(np.clip(round(lag_mm / max(np.median(seg), 1e-9)), 1, max(1, len(points) // 24)))
    d4 = (np.roll(points, 2 * lag, 0) - 4 * np.roll(points, lag, 0) + 6 * points
          - 4 * np.roll(points, -lag, 0) + np.roll(points, -2 * lag, 0))
    tangent = np.roll(points, -lag, 0) - np.roll(points, lag, 0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    across = d4 - np.einsum("ij,ij->i", d4, tangent)[:, None] * tangent
    # |normal component| is half-normal: median = 0.6745 * sqrt(70) * sigma
    return float(np.median(np.linalg.norm(across, axis=1)) / (0.6745 * np.sqrt(70.0)))


def dense_enough_for_noise(points, need):
    """Whether estimate_noise can tell noise from shape here: enough points, and
    neighbours closer than NOISE_LAG_MM.  Further apart, its 4th differences span 10 mm
    and more of the contour and read the shape's curvature as noise (32 points on a
    33 mm circle: 'noise' 0.009 mm; 49 on a lumpy 600 mm one: 0.45 mm, and the fit
    stopped 1.8 mm off); such a section is fitted to the tolerance alone."""
    if len(points) < 4 * need:
        return False
    return float(np.median(np.linalg.norm(np.diff(points, axis=0), axis=1))) <= NOISE_LAG_MM


def fit_closed_section(points, tolerance=0.05, degree=3, parametrization="chord",
                       fairness=1e-5, max_poles=None, initial_poles=8, where="section"):
    """Fit a periodic NURBS (weights 1) to an ordered closed polygon of points (m, 2|3)."""
    q = np.asarray(points, dtype=float)
    if q.ndim != 2 or q.shape[1] not in (2, 3):
        raise FitError(where, f"points must be an (m, 2) or (m, 3) array, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise FitError(where, f"{int((~np.isfinite(q)).any(axis=1).sum())} points have NaN or Inf coordinates")
    keep = np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1) > 1e-9
    q = q[keep]
    need = 2 * degree + 2
    if len(q) < need:
        raise FitError(where, f"{len(q)} distinct points; a closed degree-{degree} fit needs at least {need}")
    if tolerance <= 0:
        raise FitError(where, f"tolerance must be positive, got {tolerance}")
    m = len(q)
    u, period = _parameters(q, parametrization)
    if period <= 0:
        raise FitError(where, "all points coincide")
    capped = not max_poles and m // 2 < 500        # the default cap: half the points
    max_poles = int(max_poles or max(need, min(m // 2, 500)))
    sigma = estimate_noise(q) if dense_enough_for_noise(q, need) else 0.0
    min_gap = MIN_GAP_FRACTION * float(np.median(np.diff(np.r_[u, period])))

    knots = averaged_knots(u, period, max(need, min(initial_poles, max_poles)))
    stopped, it = "max poles", 0
    prev = None
    while True:
        it += 1
        basis = PeriodicBasis(knots, degree)
        curve = ClosedNurbs(_solve(basis, u, q, fairness), knots, degree)
        u, dist = _project(curve, q, u)
        between = _between_deviation(curve, q, u)
        if prev is not None and between > max(SPIKE_FACTOR * float(dist.max()),
                                              SPIKE_FACTOR * tolerance, SPIKE_MIN) \
                and between > prev[3] + tolerance:
            # the last knots let the curve swing out between the data points (a span with
            # too few points to hold it): keep the fit before them
            curve, u, dist, between = prev
            stopped = "spike guard"
            break
        prev = (curve, u, dist, between)
        if dist.max() <= tolerance:
            stopped = "tolerance"
            break
        span = basis.span_index(u)
        n = basis.n
        count = np.bincount(span, minlength=n)
        worst = np.zeros(n)
        np.maximum.at(worst, span, dist)
        rms = np.sqrt(np.bincount(span, weights=dist ** 2, minlength=n) / np.maximum(count, 1))
        beyond_noise = (rms ** 2 > sigma ** 2 * chi2_quantile_per_dof(count)) | (worst > NOISE_PEAK * sigma)
        bad = np.flatnonzero((worst > tolerance) & beyond_noise & (count >= 1))
        if len(bad) == 0:
            stopped = "noise floor"
            break
        room = max_poles - n
        if room <= 0:
            break
        # the worst spans first; spans far below the worst wait (they often heal when
        # their neighbours are refined), which saves poles
        bad = bad[worst[bad] >= REFINE_FRACTION * worst[bad].max()]
        bad = bad[np.argsort(-worst[bad])][:room]
        # new knot at the median parameter of the span's data keeps data on both sides
        order = np.argsort(u, kind="stable")
        first = np.concatenate([[0], np.cumsum(count)])
        new = u[order[(first[bad] + first[bad + 1]) // 2]]
        # a knot almost on another is one OCCT refuses ("knots interval values too
        # close"); the span's midpoint is taken instead, or the span is left
        lo, hi = knots[bad], knots[bad + 1]
        new = np.where(np.minimum(new - lo, hi - new) >= min_gap, new, 0.5 * (lo + hi))
        new = new[hi - lo >= 2 * min_gap]
        if len(new) == 0:
            stopped = "knot gap"
            break
        knots = np.unique(np.concatenate([knots, new]))
        if len(knots) - 1 == n:           # medians fell on existing knots: nothing to gain
            break
    r = FitResult(curve, float(dist.max()), float(np.sqrt(np.mean(dist ** 2))), sigma,
                  m, it, stopped, u, float(between))
    return _checked(r, q, tolerance, parametrization, fairness, capped, min_gap, where)


# Every fit is checked before it is returned.  Good data pass untouched (the loop above
# built the standard lasts and must keep building the same ones); a fit that fails a
# check is replaced by the smoothing fit below, or refused.
SIMPLE_SAMPLES = 720        # the fitted curve, sampled this evenly, must not cross itself
FALLBACK_SPANS = 400        # the smoothing fit: knots at the data, at most this many spans
FALLBACK_POLES = 4          # ... or this many times the adaptive fit's poles,
FALLBACK_NOISE = 4.0        # leaving the points by at most the tolerance or this many sigmas
FALLBACK_STEPS = 24         # bisection steps on the smoothing weight (log scale)
SMOOTHED_MM = 2.0           # a fit that crossed itself may be smoothed this far off its points
                            # (a simulated scan's two walls at the heel: 1.6 mm)


def _checked(r, q, tolerance, parametrization, fairness, capped, min_gap, where):
    """The adaptive fit r if it can be trusted, else the smoothing fit, else FitError.

    It cannot be trusted when
    - it crosses itself: the parameter correction can fold a span back over bunched noisy
      points, and the new knots then follow the fold; a few poles cut across the lumps of
      a sparse section;
    - on a sparse section (no noise estimate, see dense_enough_for_noise), it ran out of
      poles at the default cap of half the points, or the spike guard stopped it short
      of the tolerance: such a section meets a small tolerance only near interpolation.
    Points in a figure eight admit no simple curve near them: they are refused, a
    cross-section of a foot or a last being one loop."""
    if curve_is_simple(r.curve, SIMPLE_SAMPLES):
        short = r.stopped == "max poles" and capped or r.stopped == "spike guard" and r.noise_sigma == 0
        if not short:
            return r
        why = f"stopped ({r.stopped}) {r.max_deviation:.3g} mm off"
    else:
        why = "crossed itself"
    sigma = r.noise_sigma
    spans = min(r.n_points, FALLBACK_SPANS, FALLBACK_POLES * len(r.curve.poles))
    bounds = [tolerance] if sigma <= 0 else [max(tolerance, FALLBACK_NOISE * sigma), tolerance]
    for bound in dict.fromkeys(bounds):
        fb = _smoothing_fit(q, tolerance, bound, sigma, r.curve.degree, parametrization, fairness,
                            min_gap, spans)
        if fb is not None:
            fb.iterations += r.iterations
            return fb
    if why == "crossed itself":
        # points that no curve within the noise follows unfolded (two walls of a cloud a
        # millimetre apart where two cameras disagree): the least smoothing that gives a
        # simple curve, if that stays within the adaptive fit's own deviation or SMOOTHED_MM
        fb = _smoothing_fit(q, tolerance, max(r.max_deviation, SMOOTHED_MM), sigma, r.curve.degree,
                            parametrization, fairness, min_gap, spans, least=True)
        if fb is not None:
            fb.stopped = "smoothed"
            fb.iterations += r.iterations
            return fb
    if not is_simple(q):
        raise FitError(where, "the section crosses itself (its points form a figure eight or "
                              "fold over); a cross-section of a foot or a last is one simple loop")
    raise FitError(where, f"{r.n_points} points and no closed curve within {bounds[0]:.3g} mm of them "
                          f"that does not cross itself (the adaptive fit {why}): the section is "
                          f"too sparse or too ragged to fit")


def _gap_knots(knots, min_gap):
    """Knots at least min_gap apart (the first and the period end kept)."""
    kept = [knots[0]]
    for k in knots[1:-1]:
        if k - kept[-1] >= min_gap and knots[-1] - k >= min_gap:
            kept.append(k)
    return np.array(kept + [knots[-1]])


def _smoothing_fit(q, tolerance, bound, sigma, degree, parametrization, fairness, min_gap, spans,
                   least=False):
    """A P-spline with `spans` knots on the points' parameters (one at every point of a
    sparse section), as smooth as the deviation bound allows (the largest fairness weight
    within it, by bisection): a smoothing spline in the sense of Reinsch (1967) with the
    max norm.  The parameters are the chord lengths of the points' running mean, fixed
    during the search: they keep the data's order, so no span can fold back over its
    points, and near interpolation the curve meets any tolerance.  least: the least
    smoothing whose curve does not cross itself instead.  Returns None if no weight gives
    a curve within the bound that does not cross itself."""
    m = len(q)
    u, period = _parameters(_running_mean(q), parametrization)
    min_gap = min(min_gap, MIN_GAP_FRACTION * period / m)
    # knots on data parameters only: a knot inside a bridged gap would leave spans with
    # no point to hold them, and the curve would swing there (16 mm on a scan's heel)
    at = np.unique(np.floor(np.arange(spans) * (m / spans)).astype(int))
    knots = _gap_knots(np.r_[u[at], period], min_gap)
    if len(knots) - 1 < 2 * degree + 2:
        return None
    basis = PeriodicBasis(knots, degree)
    a = basis.design(u)
    ata, atq = a.T @ a, a.T @ q
    pen = _fairness_penalty(basis.n)
    scale = np.trace(ata) / np.trace(pen)

    def fit(log_w):
        poles = np.linalg.solve(ata + (10.0 ** log_w) * scale * pen, atq)
        curve = ClosedNurbs(poles, knots, degree)
        uu, dist = _project(curve, q, u, steps=3)
        return curve, uu, dist

    lo, hi = np.log10(fairness) - 8.0, np.log10(fairness) + 8.0
    if least:
        for log_w in np.arange(lo, hi + 0.5):
            best = fit(log_w)
            if curve_is_simple(best[0], SIMPLE_SAMPLES):
                break
        else:
            return None
        if best[2].max() > bound:
            return None
        return _result(best, q, tolerance, sigma)
    best = fit(lo)
    if best[2].max() > bound:
        return None
    top = fit(hi)
    if top[2].max() <= bound:
        lo, best = hi, top
    else:
        for _ in range(FALLBACK_STEPS):                 # dist.max() <= bound at lo, not at hi
            mid = 0.5 * (lo + hi)
            cand = fit(mid)
            if cand[2].max() <= bound:
                lo, best = mid, cand
            else:
                hi = mid
    # the smoothest within the bound; if that crosses itself, less smoothing (a fold of
    # noise) down to near interpolation
    log_w = lo
    while not curve_is_simple(best[0], SIMPLE_SAMPLES):
        log_w -= 1.0
        if log_w < np.log10(fairness) - 8.0:
            return None
        best = fit(log_w)
        if best[2].max() > bound:
            return None
    return _result(best, q, tolerance, sigma)


def _running_mean(q):
    """The polygon averaged over about NOISE_LAG_MM of its points, circularly: chord
    lengths of points that zigzag across a band of noise (two walls of a cloud a
    millimetre apart, taken in turn) add up to several times the arc they cover, and
    parameters from them crowd that stretch; the averaged polygon's do not.  Sparse
    sections (points NOISE_LAG_MM apart or more) are left as they are."""
    m = len(q)
    h = float(np.median(np.linalg.norm(np.diff(q, axis=0), axis=1)))
    half = int(min(m // 40, round(0.5 * NOISE_LAG_MM / max(h, 1e-9))))
    if half < 1:
        return q
    c = np.cumsum(np.vstack([q[-half:], q, q[:half]]), axis=0)
    c = np.vstack([np.zeros((1, q.shape[1])), c])
    return (c[2 * half + 1:] - c[:-2 * half - 1]) / (2 * half + 1)


def _result(fit, q, tolerance, sigma):
    curve, uu, dist = fit
    dmax = float(dist.max())
    stopped = "tolerance" if dmax <= tolerance else "noise floor"
    return FitResult(curve, dmax, float(np.sqrt(np.mean(dist ** 2))), sigma, len(q), 0, stopped, uu,
                     float(_between_deviation(curve, q, uu)))


def _between_deviation(curve, points, u):
    """Largest distance, halfway between consecutive data points, from the curve to the
    chord between them, less the chord's sagitta on a circle through the three
    neighbouring points: what the curve does where no datum watches it."""
    order = np.argsort(u)
    uu, qq = u[order], points[order]
    du = np.diff(np.r_[uu, uu[0] + curve.period])
    um = curve.basis.wrap(uu + 0.5 * du)
    mid = 0.5 * (qq + np.roll(qq, -1, axis=0))
    d = np.linalg.norm(curve.evaluate(um)[:, :qq.shape[1]] - mid, axis=1)
    nxt = np.roll(qq, -1, axis=0)
    h = np.linalg.norm(nxt - qq, axis=1)
    # sagitta allowance: the chord on the circle through each point and its neighbours
    # (a feather edge's corner is sharp), but no flatter than a SAG_RADIUS mm circle
    a, b = np.roll(qq, 1, axis=0) - qq, nxt - qq
    cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    la, lb, lc = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1), np.linalg.norm(b - a, axis=1)
    radius = np.where(cross > 1e-12, la * lb * lc / (2.0 * np.maximum(cross, 1e-12)), np.inf)
    r = np.minimum(np.minimum(radius, np.roll(radius, -1)), SAG_RADIUS)
    return float(np.max(d - h ** 2 / (8.0 * r)))
