"""Sub-pixel centre of a laser stripe, one point per image column.

Two estimators, as in the light-section literature: the windowed grey centroid (Horus,
FabScanPi) and Steger's Hessian line detector (Steger 1998, "An unbiased detector of
curvilinear structures"), the sub-pixel reference.  Both run on the laser-on minus
laser-off difference, so ambient light cancels.  Columns are rejected rather than
guessed when the stripe is saturated (a saturated, flat-topped profile biases both
estimators), when a second stripe-shaped peak of comparable height competes (a reflection)
and the column does not continue the stripe of its neighbours, when the profile is too
wide or too narrow to be the laser (stray light, a hot pixel) or lopsided (cut by an edge),
or when the window would leave the image: no index ever falls outside it (Horus crashed
on that).

Where a laser sheet grazes the surface (the heel and toe caps, nearly parallel to the
sheets) the stripe is wide and dim, its light spread over many rows: each column's window
grows with its profile, Steger's scale with its width, and the thresholds are the
config's (resources/scanners/README.md).

Written by hand because OpenCV has no stripe-centre extractor; vectorised over columns.
"""
from dataclasses import dataclass

import cv2
import numpy as np

REJECT_REASONS = ("no stripe", "border", "saturated", "ambiguous", "width", "steger",
                  "asymmetric", "glint", "stripe end")


@dataclass
class StripeParams:
    method: str = "centroid"       # "centroid" or "steger"
    threshold: float = 20.0        # minimum laser-on minus laser-off grey level at the peak
    window_px: int = 5             # smallest half window of the centroid, pixels
    max_window_px: int = 24        # largest: a wide (grazing) stripe's window grows to hold it
    lobe_fraction: float = 0.5     # a profile's extent: the rows above this fraction of its peak
    window_factor: float = 2.5     # the window: this many times the extent (each side)
    weight_floor: float = 0.1      # centroid weights: the profile less this fraction of its top
    detect_blur_px: int = 0        # the peak search averages 2n + 1 columns (and 3 rows)
    background_px: int = 0         # search, centroid: light wider than 2n+1 rows ignored (0: off)
    centroid_blur_px: int = 0      # the centroid averages 2n + 1 columns
    saturation: int = 250          # a laser-on pixel at or above this is saturated
    min_sigma_px: float = 0.4      # plausible stripe widths (second moment), pixels
    max_sigma_px: float = 4.0
    max_skew: float = 0.0          # a profile more lopsided than this (third moment) is cut (0: off)
    ambiguity_ratio: float = 0.6   # a second peak above this fraction of the first rejects the column...
    track_px: int = 0              # ...unless it continues the stripe of accepted columns this near
    channel: str = "red"           # colour frames: which channel holds the laser
    steger_sigma_px: float = 1.5   # Gaussian derivative scale of Steger's method (sharp stripes)
    steger_scale: float = 0.7      # wider profiles: scale >= this x their sigma, in doubling steps
    steger_levels: int = 3         # ... up to steger_sigma_px x 2^(levels - 1)
    max_disagreement_px: float = 0.3   # Steger vs centroid: more means a cut, lopsided profile
    disagreement_sigmas: float = 0.1   # (a wide profile's centroid is allowed this x its sigma)
    end_trim_px: int = 8           # columns dropped at each end of a stripe run (occlusion cuts)
    max_step_px: float = 1.5       # a jump of v between neighbouring columns ends a run...
    step_sigmas: float = 0.0       # ...unless within this many profile widths (sigma, px)
    min_run_px: int = 6            # shorter runs (after trimming) are dropped
    glint_ratio: float = 0.0       # a column holding this many times the light of the stripe's
    glint_window_px: int = 10      # ...columns within this many (median) is a glint (0: off)
    end_flux_ratio: float = 0.0    # a run's end columns holding less than this fraction of its
                                   # median light are dropped (a profile cut at a silhouette)
    hole_px: int = 0               # a hole of at most this many rejected columns (a glint) in a
    hole_trim_px: int = 0          # ...continuing stripe: this many trimmed at its edges

    @classmethod
    def from_config(cls, d):
        keys = cls.__dataclass_fields__
        return cls(**{k: v for k, v in (d or {}).items() if k in keys})


@dataclass
class Stripe:
    uv: np.ndarray                 # (N, 2) sub-pixel (u, v) of accepted columns
    columns: np.ndarray            # (N,) the column each point came from
    peak: np.ndarray               # (N,) peak height above ambient
    sigma: np.ndarray              # (N,) stripe width (second moment), pixels
    rejected: dict                 # reason -> count of columns
    flux: np.ndarray = None        # (N,) the profile's sum above its floor (grey levels x px)
    skew: np.ndarray = None        # (N,) the profile's third moment / sigma^3 (0: symmetric)


_CHANNEL = {"blue": 0, "green": 1, "red": 2}


def _grey(img, channel):
    img = np.asarray(img)
    if img.ndim == 3:
        return img[:, :, _CHANNEL.get(channel, 2)] if img.shape[2] >= 3 else img[:, :, 0]
    return img


def laser_difference(on, off, channel="red"):
    """Laser-on minus laser-off frame (float32, negative parts clipped): ambient light cancels."""
    a = _grey(on, channel)
    b = _grey(off, channel)
    if a.shape != b.shape:
        raise ValueError(f"laser-on frame {a.shape} and laser-off frame {b.shape} differ in size")
    d = cv2.subtract(a, b) if a.dtype == np.uint8 and b.dtype == np.uint8 else \
        np.clip(a.astype(np.float32) - b, 0, None)
    return d.astype(np.float32)


def _steger_kernels(sigma):
    m = int(np.ceil(3 * sigma))
    x = np.arange(-m, m + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    g1 = x / sigma ** 2 * g          # correlation kernel: sign flipped against G'(x)
    g2 = (x ** 2 / sigma ** 4 - 1 / sigma ** 2) * g
    # patch axes (row = v, col = u): r_u, r_v, r_uu, r_uv, r_vv
    ks = np.stack([np.outer(g, g1), np.outer(g1, g), np.outer(g, g2), np.outer(g1, g1),
                   np.outer(g2, g)])
    return m, ks.reshape(5, -1)


_KERNELS = {}


def extract(diff, on=None, params=None, mask=None):
    """Stripe centres of a laser difference image, one per column at most.

    on: the raw laser-on frame for the saturation test (None skips it).  mask: optional
    bool image; columns whose peak falls outside it are ignored (used for the board
    during calibration).

    Each column's window is sized to its profile: 2.5 times the rows around the peak still
    above lobe_fraction of it (half height: 3 sigma of a Gaussian), at least window_px and
    at most max_window_px each side.  A sharp stripe keeps a small window; a wide, dim one (the sheet grazing
    the surface at the heel and toe caps, or a stripe running steeply across the columns)
    gets a window that holds all of it, so its centroid is not cut off and its own
    shoulders do not count as a second peak.
    """
    p = params or StripeParams()
    d = np.asarray(diff, np.float32)
    h, w = d.shape
    hw = int(p.window_px)
    W = max(int(p.max_window_px), hw)
    rejected = dict.fromkeys(REJECT_REASONS, 0)
    dc = cv2.blur(d, (1 + 2 * int(p.centroid_blur_px), 1)) if p.centroid_blur_px else d
    ds = cv2.blur(d, (1 + 2 * int(p.detect_blur_px), 3))   # robust peak search
    if p.background_px:
        # stray light broader than any stripe (a blob tens of rows across, brighter than a
        # dim stripe on top of it) would win the column's argmax and tilt the centroid's
        # floor, and the floor the averaged noise leaves would widen a dim profile's
        # extent: the search and the centroid work on the white top-hat along the columns
        # (the image less its opening by a vertical line of 2n + 1 rows), which keeps
        # whole every profile narrower than that, on a flat or sloping floor, and leaves
        # of a blob only its cap
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (1, 1 + 2 * int(p.background_px)))
        ds = cv2.morphologyEx(ds, cv2.MORPH_TOPHAT, k)
        dc = cv2.morphologyEx(dc, cv2.MORPH_TOPHAT, k)
    if mask is not None:
        ds = np.where(mask, ds, 0)
    cols = np.arange(w)
    r = np.argmax(ds, axis=0)
    pk = ds[r, cols]
    ok = pk >= p.threshold
    rejected["no stripe"] = int((~ok).sum())
    c, rr, pko = cols[ok], r[ok], pk[ok]
    offs = np.arange(-W, W + 1)
    rows = rr[:, None] + offs
    inimg = (rows >= 0) & (rows <= h - 1)
    rows_c = np.clip(rows, 0, h - 1)
    above = (ds[rows_c, c[:, None]] > p.lobe_fraction * pko[:, None]) & inimg
    ext = np.maximum(np.cumprod(above[:, W + 1:], axis=1).sum(axis=1),
                     np.cumprod(above[:, W - 1::-1], axis=1).sum(axis=1))
    hwc = np.clip(np.ceil(p.window_factor * ext).astype(np.int64) + 1, hw, W)
    margin = hwc + 1
    inside = (rr >= margin) & (rr <= h - 1 - margin)
    rejected["border"] = int((~inside).sum())
    c, rr, pko, hwc, rows_c = c[inside], rr[inside], pko[inside], hwc[inside], rows_c[inside]
    win = np.abs(offs)[None, :] <= hwc[:, None]
    strip = dc[rows_c, c[:, None]].astype(np.float64)
    i0, i1 = W - hwc, W + hwc                         # the window's first and last rows
    take = lambda j: strip[np.arange(len(c)), j]      # noqa: E731
    left = 0.5 * (take(i0) + take(i0 + 1))
    right = 0.5 * (take(i1 - 1) + take(i1))
    frac = (offs[None, :] + hwc[:, None]) / (2.0 * hwc[:, None])
    vals = np.where(win, strip - (left[:, None] + (right - left)[:, None] * frac), 0.0)
    top = vals.max(axis=1)                            # linear stray-light floor removed
    flux = vals.sum(axis=1)
    wts = np.clip(vals - p.weight_floor * top[:, None], 0, None)
    sw = wts.sum(axis=1)
    good = sw > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        cen = (wts * offs).sum(axis=1) / sw
        sig = np.sqrt((wts * (offs - cen[:, None]) ** 2).sum(axis=1) / sw)
        skew = (wts * (offs - cen[:, None]) ** 3).sum(axis=1) / sw / sig ** 3
    keep = good.copy()
    if on is not None:
        o = _grey(on, p.channel)
        sat = ((o[rows_c, c[:, None]] >= p.saturation) & win).sum(axis=1) >= 2
        rejected["saturated"] = int((keep & sat).sum())
        keep &= ~sat
    # a competing peak outside the window: a reflection or a second surface
    ds2 = ds[:, c]                                    # (a copy) with each window blanked
    bo = np.arange(-W - 2, W + 3)
    brow = rr[:, None] + bo
    blank = (np.abs(bo)[None, :] <= (hwc + 2)[:, None]) & (brow >= 0) & (brow <= h - 1)
    ds2[brow[blank], np.nonzero(blank)[0]] = 0
    r2 = np.argmax(ds2, axis=0)
    second = ds2[r2, np.arange(len(c))]
    amb = second > p.ambiguity_ratio * pko
    if amb.any():
        # ... if it is shaped like a stripe: broad stray light (wider at half height than
        # the widest stripe accepted) competes with nothing
        j = np.flatnonzero(amb)
        rows2 = r2[j, None] + offs
        in2 = (rows2 >= 0) & (rows2 <= h - 1)
        up = (ds2[np.clip(rows2, 0, h - 1), j[:, None]] > 0.5 * second[j, None]) & in2
        ext2 = np.maximum(np.cumprod(up[:, W + 1:], axis=1).sum(axis=1),
                          np.cumprod(up[:, W - 1::-1], axis=1).sum(axis=1))
        amb[j[ext2 > 1.18 * p.max_sigma_px + 1]] = False
    # a Gaussian truncated at 10 % of its height has a second moment of about 0.8 sigma
    wid = ~((sig >= 0.8 * p.min_sigma_px) & (sig <= 0.8 * p.max_sigma_px))
    v = rr + cen
    rejected["width"] = int((keep & wid).sum())
    keep &= ~wid
    # a profile cut by an edge (a hole's or the scan's rim, an occluding contour running
    # along the stripe) is lopsided, its centroid biased by up to half its width
    lop = ~(np.abs(skew) <= p.max_skew) if p.max_skew > 0 else np.zeros(len(c), bool)
    rejected["asymmetric"] = int((keep & lop).sum())
    keep &= ~lop
    if p.glint_ratio > 0 and len(c):
        # a specular glint on the stripe: a spot brighter than the diffuse stripe around it
        # but not saturated (it would be caught above); it pulls the centroid toward itself,
        # by up to a pixel, while the profile stays nearly symmetric.  The diffuse stripe's
        # light changes smoothly along it; a column holding glint_ratio times the median of
        # its neighbours' does not
        from scipy.ndimage import median_filter
        ref = median_filter(flux, size=2 * int(p.glint_window_px) + 1, mode="nearest")
        gl = flux > p.glint_ratio * np.maximum(ref, 1e-9)
        rejected["glint"] = int((keep & gl).sum())
        keep &= ~gl
    amb &= keep
    keep &= ~amb
    if p.track_px and amb.any():
        rescued = _continues(c, v, keep, amb, sig / 0.8, p)
        keep |= rescued
        amb &= ~rescued
    rejected["ambiguous"] = int(amb.sum())
    u = c.astype(np.float64)
    if p.method == "steger":
        # scale selection: the derivative scale grows with the profile (doubling steps),
        # so a wide grazing stripe is a clear ridge at its own scale, not flat noise
        s0 = float(p.steger_sigma_px)
        lvl = np.clip(np.ceil(np.log2(np.maximum(p.steger_scale * sig / 0.8 / s0, 1.0))), 0,
                      p.steger_levels - 1).astype(int)
        vc, v, u = v, v.copy(), u.copy()
        st_ok = np.zeros(len(c), bool)
        for L in np.unique(lvl[keep]):
            sel = np.flatnonzero(keep & (lvl == L))
            sc = s0 * 2.0 ** L
            m = int(np.ceil(3 * sc))
            vi = np.rint(vc[sel]).astype(np.int64)
            edge = (vi < m + 1) | (vi > h - 2 - m) | (c[sel] < m + 1) | (c[sel] > w - 2 - m)
            rejected["border"] += int(edge.sum())
            keep[sel[edge]] = False
            sel, vi = sel[~edge], vi[~edge]
            u[sel], v[sel], st_ok[sel] = _steger(d, c[sel], vi, sc)
        rejected["steger"] = int((keep & ~st_ok).sum())
        keep &= st_ok
        lop = np.abs(v - vc) > np.maximum(p.max_disagreement_px, p.disagreement_sigmas * sig / 0.8)
        rejected["asymmetric"] += int((keep & lop).sum())
        keep &= ~lop
    ends = _trim_runs(c[keep], v[keep], p, sig[keep] / 0.8, flux[keep])
    rejected["stripe end"] = int((~ends).sum())
    idx = np.flatnonzero(keep)[ends]
    uv = np.c_[u, v][idx]
    return Stripe(uv, c[idx], top[idx], sig[idx] / 0.8, rejected, flux[idx], skew[idx])


def _continues(cols, v, keep, cand, sigma, p):
    """Which candidate columns (cand: rejected as ambiguous) carry on a stripe accepted in
    the columns next to them: their main peak lies where the neighbours within track_px
    columns put the stripe.  Grown outward from the accepted runs a column at a time, so
    a stretch of columns under a reflection or stray light keeps the stripe it continues;
    a column on its own, with no accepted neighbour, stays rejected."""
    n = len(cols)
    ok = keep.copy()
    cidx = np.full(int(cols.max()) + 1 if n else 0, -1)
    cidx[cols] = np.arange(n)
    todo = np.flatnonzero(cand)
    for _ in range(64):
        if not len(todo):
            break
        near = []
        for side in (-1, 1):                 # the nearest accepted column on each side
            best = np.full(len(todo), np.nan)
            for dcol in range(int(p.track_px), 0, -1):
                q = cols[todo] + side * dcol
                j = np.where((q >= 0) & (q < len(cidx)), cidx[np.clip(q, 0, len(cidx) - 1)], -1)
                hit = (j >= 0) & ok[np.maximum(j, 0)]
                best = np.where(hit, v[np.maximum(j, 0)], best)
            near.append(best)
        a, b = near
        pred = np.where(np.isnan(a), b, np.where(np.isnan(b), a, 0.5 * (a + b)))
        tol = np.maximum(p.max_step_px, sigma[todo])
        good = np.isfinite(pred) & (np.abs(v[todo] - pred) <= tol)
        if not good.any():
            break
        ok[todo[good]] = True
        todo = todo[~good]
    return ok & cand


def _trim_runs(cols, v, p, sigma=None, flux=None):
    """Keep mask that drops the ends of every run of neighbouring columns.

    Where the stripe is cut (an occluding edge, a hole, the edge of the lit surface) the
    last columns hold part of a profile, whose centre is biased by up to a pixel; the
    run ends are cut off instead of trusted.  Neighbouring columns belong to one run
    while their centres differ by at most max_step_px or step_sigmas profile widths (a
    stripe crossing the columns steeply has a correspondingly wide column profile).

    Where a run fades out (the surface turning out of the camera's sight cuts off part of
    each profile) its last columns hold a fraction of the run's light and are biased
    toward the part left: with flux given, end columns under end_flux_ratio of the run's
    median flux are dropped too.  A grazing sheet spreads its light over more rows
    without losing it, so this does not cut the dim, wide stripes of the caps.
    """
    n = len(cols)
    keep = np.zeros(n, bool)
    if n == 0:
        return keep
    step = np.full(n - 1, float(p.max_step_px))
    if sigma is not None and n > 1:
        step = np.maximum(step, p.step_sigmas * 0.5 * (sigma[1:] + sigma[:-1]))
    dc, dv = np.diff(cols), np.abs(np.diff(v))
    brk = np.r_[True, (dc != 1) | (dv > step)]
    # a hole of a few rejected columns (a glint's saturated spot and the lopsided profiles
    # around it) in a stripe that carries on at the same height is no occlusion cut: the
    # columns beside it are whole profiles, only the nearest (the column blur reaches into
    # the hole) are dropped
    hole = np.r_[False, (dc > 1) & (dc <= 1 + int(p.hole_px)) & (dv <= step * dc)]
    starts = np.flatnonzero(brk)
    stops = np.r_[starts[1:], n]
    t, th = int(p.end_trim_px), min(int(p.hole_trim_px), int(p.end_trim_px))
    fr = float(getattr(p, "end_flux_ratio", 0.0)) if flux is not None else 0.0
    for a, b in zip(starts, stops):
        ta = th if hole[a] else t
        tb = th if b < n and hole[b] else t
        if fr > 0 and b - a - ta - tb >= p.min_run_px:
            low = flux[a:b] < fr * np.median(flux[a + ta:b - tb])
            if not hole[a]:
                while ta < b - a and low[ta]:
                    ta += 1
            if not (b < n and hole[b]):
                while tb < b - a - ta and low[b - a - 1 - tb]:
                    tb += 1
        if b - a - ta - tb >= p.min_run_px:
            keep[a + ta:b - tb] = True
    return keep


def _steger(d, c, r, sigma):
    """Steger's sub-pixel line points at pixels (r, c): Hessian normal, second-order step.
    The patches must lie inside the image (the caller checks 3 sigma margins)."""
    if sigma not in _KERNELS:
        _KERNELS[sigma] = _steger_kernels(sigma)
    m, ks = _KERNELS[sigma]
    h, w = d.shape
    if len(c) == 0:
        return c.astype(np.float64), r.astype(np.float64), np.zeros(0, bool)
    r = np.clip(r, m, h - 1 - m)                       # stays inside: margins were checked
    c = np.clip(c, m, w - 1 - m)
    off = np.arange(-m, m + 1)
    patches = d[(r[:, None] + off)[:, :, None], (c[:, None] + off)[:, None, :]]
    ru, rv, ruu, ruv, rvv = (patches.reshape(len(c), -1).astype(np.float64) @ ks.T).T
    # eigenvector of the Hessian with the largest |eigenvalue|: the stripe's normal
    tr, det = ruu + rvv, ruu * rvv - ruv ** 2
    disc = np.sqrt(np.maximum(0.25 * tr ** 2 - det, 0))
    l1, l2 = 0.5 * tr + disc, 0.5 * tr - disc
    lam = np.where(np.abs(l1) > np.abs(l2), l1, l2)
    nu, nv = ruv, lam - ruu
    alt = np.abs(nu) + np.abs(nv) < 1e-12
    nu, nv = np.where(alt, lam - rvv, nu), np.where(alt, ruv, nv)
    nn = np.hypot(nu, nv) + 1e-300
    nu, nv = nu / nn, nv / nn
    with np.errstate(invalid="ignore", divide="ignore"):
        t = -(nu * ru + nv * rv) / (nu * nu * ruu + 2 * nu * nv * ruv + nv * nv * rvv)
    du, dv = t * nu, t * nv
    ok = (lam < 0) & np.isfinite(t) & (np.abs(du) <= 1.0) & (np.abs(dv) <= 1.0)
    return c + du, r + dv, ok
