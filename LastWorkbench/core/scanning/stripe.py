"""Sub-pixel centre of a laser stripe, one point per image column.

Two estimators, as in the light-section literature: the windowed grey centroid (Horus,
FabScanPi) and Steger's Hessian line detector (Steger 1998, "An unbiased detector of
curvilinear structures"), the sub-pixel reference.  Both run on the laser-on minus
laser-off difference, so ambient light cancels.  Columns are rejected rather than
guessed when the stripe is saturated (a saturated, flat-topped profile biases both
estimators), when a second peak of comparable height competes (a reflection), when the
profile is too wide or too narrow to be the laser (stray light, a hot pixel), or when the
window would leave the image: no index ever falls outside it (Horus crashed on that).

Written by hand because OpenCV has no stripe-centre extractor; vectorised over columns.
"""
from dataclasses import dataclass

import cv2
import numpy as np

REJECT_REASONS = ("no stripe", "border", "saturated", "ambiguous", "width", "steger",
                  "asymmetric", "stripe end")


@dataclass
class StripeParams:
    method: str = "centroid"       # "centroid" or "steger"
    threshold: float = 20.0        # minimum laser-on minus laser-off grey level at the peak
    window_px: int = 5             # half window of the centroid, pixels
    saturation: int = 250          # a laser-on pixel at or above this is saturated
    min_sigma_px: float = 0.4      # plausible stripe widths (second moment), pixels
    max_sigma_px: float = 4.0
    ambiguity_ratio: float = 0.6   # a second peak above this fraction of the first rejects the column
    channel: str = "red"           # colour frames: which channel holds the laser
    steger_sigma_px: float = 1.5   # Gaussian derivative scale of Steger's method
    max_disagreement_px: float = 0.3   # Steger vs centroid: more means a cut, lopsided profile
    end_trim_px: int = 8           # columns dropped at each end of a stripe run (occlusion cuts)
    max_step_px: float = 1.5       # a jump of v between neighbouring columns ends a run
    min_run_px: int = 6            # shorter runs (after trimming) are dropped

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
    """
    p = params or StripeParams()
    d = np.asarray(diff, np.float32)
    h, w = d.shape
    hw = int(p.window_px)
    rejected = dict.fromkeys(REJECT_REASONS, 0)
    ds = cv2.blur(d, (1, 3))                          # 3-row box: robust peak search
    if mask is not None:
        ds = np.where(mask, ds, 0)
    cols = np.arange(w)
    r = np.argmax(ds, axis=0)
    pk = ds[r, cols]
    ok = pk >= p.threshold
    rejected["no stripe"] = int((~ok).sum())
    margin = hw + 1
    if p.method == "steger":
        m, _ = _steger_kernels(p.steger_sigma_px)
        margin = max(margin, m + 1)
    inside = (r >= margin) & (r <= h - 1 - margin)
    if p.method == "steger":
        inside &= (cols >= margin) & (cols <= w - 1 - margin)
    rejected["border"] = int((ok & ~inside).sum())
    ok &= inside
    c = cols[ok]
    rr = r[ok]
    offs = np.arange(-hw, hw + 1)
    rows = rr[:, None] + offs                          # in range: margin checked above
    vals = d[rows, c[:, None]].astype(np.float64)
    base = np.linspace(0, 1, 2 * hw + 1)
    left, right = vals[:, :2].mean(axis=1), vals[:, -2:].mean(axis=1)
    vals = vals - (left[:, None] + (right - left)[:, None] * base)   # linear stray-light floor
    top = vals.max(axis=1)
    wts = np.clip(vals - 0.1 * top[:, None], 0, None)
    sw = wts.sum(axis=1)
    good = sw > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        cen = (wts * offs).sum(axis=1) / sw
        sig = np.sqrt((wts * (offs - cen[:, None]) ** 2).sum(axis=1) / sw)
    keep = good.copy()
    if on is not None:
        o = _grey(on, p.channel)
        sat = (o[rows, c[:, None]] >= p.saturation).sum(axis=1) >= 2
        rejected["saturated"] = int((keep & sat).sum())
        keep &= ~sat
    # a competing peak outside the window: a reflection or a second surface
    ds2 = ds.copy()
    br = np.clip(r[:, None] + np.arange(-hw - 2, hw + 3), 0, h - 1)
    ds2[br, cols[:, None]] = 0
    second = ds2.max(axis=0)[ok]
    amb = second > p.ambiguity_ratio * pk[ok]
    rejected["ambiguous"] = int((keep & amb).sum())
    keep &= ~amb
    # a Gaussian truncated at 10 % of its height has a second moment of about 0.8 sigma
    wid = ~((sig >= 0.8 * p.min_sigma_px) & (sig <= 0.8 * p.max_sigma_px))
    rejected["width"] = int((keep & wid).sum())
    keep &= ~wid
    v = rr + cen
    u = c.astype(np.float64)
    if p.method == "steger":
        vc = v
        u, v, st_ok = _steger(d, c, np.rint(v).astype(np.int64), p.steger_sigma_px)
        rejected["steger"] = int((keep & ~st_ok).sum())
        keep &= st_ok
        lop = np.abs(v - vc) > p.max_disagreement_px
        rejected["asymmetric"] = int((keep & lop).sum())
        keep &= ~lop
    ends = _trim_runs(c[keep], v[keep], p)
    rejected["stripe end"] = int((~ends).sum())
    idx = np.flatnonzero(keep)[ends]
    uv = np.c_[u, v][idx]
    return Stripe(uv, c[idx], top[idx], sig[idx] / 0.8, rejected)


def _trim_runs(cols, v, p):
    """Keep mask that drops the ends of every run of neighbouring columns.

    Where the stripe is cut (an occluding edge, a hole, the edge of the lit surface) the
    last columns hold part of a profile, whose centre is biased by up to a pixel; the
    run ends are cut off instead of trusted.
    """
    n = len(cols)
    keep = np.zeros(n, bool)
    if n == 0:
        return keep
    brk = np.r_[True, (np.diff(cols) != 1) | (np.abs(np.diff(v)) > p.max_step_px)]
    starts = np.flatnonzero(brk)
    stops = np.r_[starts[1:], n]
    t = int(p.end_trim_px)
    for a, b in zip(starts, stops):
        if b - a - 2 * t >= p.min_run_px:
            keep[a + t:b - t] = True
    return keep


def _steger(d, c, r, sigma):
    """Steger's sub-pixel line points at pixels (r, c): Hessian normal, second-order step."""
    if sigma not in _KERNELS:
        _KERNELS[sigma] = _steger_kernels(sigma)
    m, ks = _KERNELS[sigma]
    h, w = d.shape
    if len(c) == 0:
        return c.astype(np.float64), r.astype(np.float64), np.zeros(0, bool)
    r = np.clip(r, m, h - 1 - m)                       # stays inside: margins were checked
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
