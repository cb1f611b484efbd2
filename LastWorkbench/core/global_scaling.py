"""Global scaling of a standard last to a foot, segment by segment (paper Algorithm 4.1).

The last is graded to the foot the way a last engineer reads the two side by side:
section against section, each pair compared on measures a last and a foot share.

Correspondence.  Each standard-last section at z_l goes to the foot's z_f by a
piecewise-linear map through the feature planes (I, G, F, E, D, C, B, A, O'): within a
segment the last is stretched to the foot's segment, so the ball of the last lands on
the foot's ball whatever the two's proportions ("segment-based").  The toe extension
A..O' keeps its length (its style), so the last's toe stands as far past the foot's toe
as the standard's did; `toe_extension` changes it.

The foot in the last: each foot section lifted so its bottom meets the last section's
(the heel raised by the heel height), shifted in x by one amount so its footprint
midline meets the last's (foot_dx), and CLIPPED at the last's top (a scan runs up the
leg, a last is cut at its cone).  Measures per section:
  girth        the tape: the convex-hull perimeter of the section;
  half widths  the footprint to each side of the last's bottom point: plan extent of the
               part below 0.12 L over the section's bottom (segment.py's outline height,
               under the malleoli).  Two of them because a foot is not symmetric (a
               bunion widens the medial side only); the feather line follows the widest
               line by the style's bottom_width fraction and is scaled with it;
  height       over the section's own bottom (the heel lift makes absolute heights
               incomparable).
Targets are foot + sectional allowance.  At each anchor the allowance is what the
section must measure (the standard's section plus the change the anchored measurement
asks for: target minus the standard's value, core/measure.py definitions; heel girths at
G and the instep bend, waist at the foot's measured waist, instep girth and height at
52 % L, ball girth and width midway between D and E, heel width at G) minus the foot's
section there; between anchors it is interpolated, so the last follows the foot's own
profile segment by segment.  A width allowance is shared by the two half widths.  The
height is held where the last is cut at the cone (the cone height is a rule) and in the
toe box (style); it is free at the ball, where girth and the joints' room set it.
Toward the toes (D to B) and in the heel cup (behind G) the constraints fade: the toe
box and the heel curve are style, their room is 4.2's job.

Parameters per section, in per cent (so a toe tip and a ball section scaled alike look
alike): k, the paper's radial offset of the shape points about the common axis (of the
section's mean radius: the fullness, girth at fixed width and height), e+x and e-x, the
half-width factors, and ey, the height factor, about the section's bottom point (the
plantar shape point, which stays put: the bottom line carries heel height and toe
spring).  Weighted least squares over all sections at once with a second-difference
smoothness penalty along z (and a first-difference one, strong where the constraints
fade, so such sections hold their neighbour's scaling instead of extrapolating a trend);
Gauss-Newton with numeric 4 x 4 Jacobian blocks (a section's measures depend on its own
parameters only).  The sections beyond the foot's toe tip take the parameters of the
last foot-covered one (the toe style stays).  Each section is then refitted (3.1, one
linear least-squares solve on the standard section's own knots, prepared once).
customize.py moves the anchored changes until the custom last's measurements, taken on
its mesh with core/measure.py, hit their targets.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from . import polar
from .bspline import ClosedNurbs
from .errors import LastWBError

SOLE_HEIGHT = 0.12        # as segment.SOLE_HEIGHT: footprint width is taken below it
INSTEP = 0.52             # measure.INSTEP: instep plane, fraction of foot length
INSTEP_BEND = 0.33        # measure.INSTEP_BEND
SMOOTH = 4.0              # weight of the second difference of the parameters (per cent)
HOLD = 0.3                # weight of the first difference
HOLD_END = 3.0            # ... where the constraints fade (toes, heel end): hold the neighbour's scaling
HEEL_END = 0.03           # fraction of L behind which the heel sections have no constraints
# weights pulling the parameters to zero (per cent): the fullness k is nearly a combination
# of width and height (an offset widens and heightens as it adds girth), so it costs most
RIDGE = (0.3, 0.05, 0.05, 0.05)
MEASURE_WEIGHT = (1.0, 0.7, 0.7, 0.8)   # girth, half widths (+x, -x), height rows (per mm)
NP = 4                                   # parameters per section: k, e+x, e-x, ey
PLANES = ("I", "G", "F", "E", "D", "C", "B", "A", "O'")


# ----------------------------------------------------------------------- geometry

def polygon_perimeter(p):
    """Perimeters of closed polygons (..., m, 2)."""
    return np.linalg.norm(p - np.roll(p, -1, axis=-2), axis=-1).sum(axis=-1)


def hull_perimeter(p):
    """Tape length round a point set (m, 2): the convex hull's perimeter."""
    p = np.asarray(p, float)
    if len(p) < 3:
        return 0.0
    try:
        h = ConvexHull(p)
    except QhullError:
        return float(2 * np.ptp(p, axis=0).max())
    return float(polygon_perimeter(p[h.vertices]))


def clip_below(poly, y):
    """The closed polygon cut by the half plane y' <= y (Sutherland-Hodgman, one edge)."""
    p = np.asarray(poly, float)
    q = np.roll(p, -1, axis=0)
    inside, inside_q = p[:, 1] <= y, q[:, 1] <= y
    out = []
    for a, b, ia, ib in zip(p, q, inside, inside_q):
        if ia:
            out.append(a)
        if ia != ib:
            t = (y - a[1]) / (b[1] - a[1])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 2)


def section_measures(poly, sole_height, bx):
    """(girth, footprint half widths to +x and to -x of the bottom point's x `bx`, height
    over the bottom) of one closed polygon."""
    if len(poly) < 3:
        return 0.0, 0.0, 0.0, 0.0
    y0 = poly[:, 1].min()
    low = poly[poly[:, 1] <= y0 + sole_height]
    return (hull_perimeter(poly), float(low[:, 0].max() - bx), float(bx - low[:, 0].min()),
            float(np.ptp(poly[:, 1])))


def _vector_measures(q, sole_height, bx):
    """section_measures of many convex polygons at once (n, m, 2): the last's sections."""
    y = q[..., 1]
    y0 = y.min(axis=1, keepdims=True)
    low = y <= y0 + sole_height
    x = q[..., 0]
    return np.stack([polygon_perimeter(q), np.where(low, x, -np.inf).max(axis=1) - bx,
                     bx - np.where(low, x, np.inf).min(axis=1), np.ptp(y, axis=1)], axis=1)


def transform(points, axis_point, bottom, params, size):
    """The 4.1 change of section points (m, 2): radial offset about the axis point, then
    width factors (one each side of the bottom point: a foot is not symmetric, a bunion
    widens the medial side only) and a height factor about the (moved back) bottom point.
    params (k, e+x, e-x, ey) in per cent: k of the section's mean radius `size`, the others
    of the half widths and the height (a toe tip and a ball section scaled alike look
    alike).  Both sides meet where the section runs across x = bottom x, at the bottom and
    the top, with horizontal tangents, so the section stays smooth."""
    k, ep, em, ey = params
    d = points - axis_point
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    off = 0.01 * k * size
    q = points + off * d
    b = bottom + off * np.array([0.0, -1.0])          # where the offset took the bottom
    sx = np.where(q[:, 0] >= b[0], 1.0 + 0.01 * ep, 1.0 + 0.01 * em)
    return bottom + (q - b) * np.c_[sx, np.full(len(q), 1.0 + 0.01 * ey)]


def _vector_transform(P, D, bottom, X, size):
    """transform() for all sections' shape points at once: P (n, m, 2), D the rays."""
    off = 0.01 * X[:, 0] * size
    q = P + off[:, None, None] * D
    b = bottom.copy()
    b[:, 1] -= off
    rel = q - b[:, None, :]
    sx = np.where(rel[..., 0] >= 0, 1.0 + 0.01 * X[:, None, 1], 1.0 + 0.01 * X[:, None, 2])
    sy = 1.0 + 0.01 * X[:, None, 3]
    return bottom[:, None, :] + np.stack([rel[..., 0] * sx, rel[..., 1] * sy], axis=-1)


# ----------------------------------------------------------------------- correspondence

def last_feature_z(last):
    """The standard last's feature planes (z, mm): the foot it was made for, from its
    heel point, at the grading's fractions; O' its toe end."""
    md = last.metadata
    L = md.get("foot", {}).get("foot_length") or md.get("size")
    fr = md.get("feature_fractions")
    if not L or not fr:
        raise LastWBError(last.source or "standard last", "metadata lacks the foot length and "
                                                          "feature fractions its planes come from")
    heel, toe = last.ends()
    z = {"I": float(heel[2]), "A": float(heel[2] + L), "O'": float(toe[2])}
    for n in ("G", "F", "E", "D", "C", "B"):
        if n in fr:
            z[n] = float(heel[2] + fr[n] * L)
    return z


def plane_map(last_z, foot_z):
    """Piecewise-linear z_l -> z_f through the planes both have (linear past the ends)."""
    names = [n for n in PLANES if n in last_z and n in foot_z]
    zl = np.array([last_z[n] for n in names])
    zf = np.array([foot_z[n] for n in names])
    if np.any(np.diff(zl) <= 0) or np.any(np.diff(zf) <= 0):
        raise LastWBError("feature planes", "planes of the last or of the foot are out of order")

    def f(z):
        z = np.asarray(z, float)
        out = np.interp(z, zl, zf)
        lo, hi = z < zl[0], z > zl[-1]
        out = np.where(lo, zf[0] + (z - zl[0]) * (zf[1] - zf[0]) / (zl[1] - zl[0]), out)
        return np.where(hi, zf[-1] + (z - zl[-1]) * (zf[-1] - zf[-2]) / (zl[-1] - zl[-2]), out)
    return f, names


class FootSections:
    """The foot's fitted sections as polygons at any z: shape points interpolated between
    the two neighbouring fitted sections (2 mm apart), angle by angle."""

    def __init__(self, scanfit):
        self.z = np.array([s.z for s in scanfit.sections])
        self.pts = np.array([s.shape_points for s in scanfit.sections])

    def at(self, z):
        if z < self.z[0] or z > self.z[-1]:
            return None
        i = int(np.clip(np.searchsorted(self.z, z) - 1, 0, len(self.z) - 2))
        t = (z - self.z[i]) / (self.z[i + 1] - self.z[i])
        return (1 - t) * self.pts[i] + t * self.pts[i + 1]


def _ramp(z, pts):
    """Piecewise-linear weight through (z, w) pairs, held past the ends."""
    zz, ww = np.array(sorted(pts)).T
    return np.interp(z, zz, ww)


# ----------------------------------------------------------------------- 4.1

@dataclass
class ScalingResult:
    sections: list                 # ClosedNurbs (3D poles at the custom z), refitted (3.1)
    z_last: np.ndarray             # standard-last z of each section
    z: np.ndarray                  # custom z (foot frame)
    params: np.ndarray             # (n, 4): k, e+x, e-x, ey in per cent (transform)
    measures: np.ndarray           # (n, 4) girth, half widths +x/-x, height after scaling
    standard_measures: np.ndarray  # (n, 4) the standard last's
    foot_measures: np.ndarray      # (n, 4) the foot's (posed, clipped), nan where no foot
    targets: np.ndarray            # (n, 4)
    weights: np.ndarray            # (n, 4)
    last_z: dict                   # the standard last's feature planes
    foot_z: dict                   # the foot's, O' included
    top_y: np.ndarray              # the standard last's top (posed frame) per section
    bottom_y: np.ndarray           # the standard last's bottom per section
    foot_dy: np.ndarray            # foot lift per section so its bottom meets the last's
    iterations: int = 0
    max_fit_deviation: float = 0.0
    allowance: np.ndarray = None   # (n, 4) sectional allowances (target - foot)
    foot_dx: float = 0.0           # the foot's x shift in the last (posed footprint midline)
    notes: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)


LONG_HEEL_ANCHOR = 0.45    # fraction of L: where the long heel tape runs over the top and
                           # the short one (topped at the bend, 33 %) does not


def default_anchors(foot_z, L):
    """z of the anchors on the foot: heel girth and heel width at G, the long heel girth at
    45 % L (between the instep bend and the instep point), waist at F, instep girth and
    height at 52 % L, ball girth and width midway between D and E.  customize.py moves
    the waist to where the foot's measured waist is.

    The long heel anchor sat at the instep bend once: there it moved the short heel tape
    (whose top is the bend) 13 times as far as the long one, and the loop could not
    separate the two (a work boot's long heel stayed 3.6 mm short).  At 45 % it moves
    the long tape alone."""
    zI = foot_z["I"]
    ball = 0.5 * (foot_z["D"] + foot_z["E"])
    return {"short_heel_girth": foot_z["G"], "long_heel_girth": zI + LONG_HEEL_ANCHOR * L,
            "waist_girth": foot_z["F"], "instep_girth": zI + INSTEP * L, "ball_girth": ball,
            "heel_width": foot_z["G"], "ball_width": ball, "instep_height": zI + INSTEP * L}


# which sectional measure (girth, width, height) each anchored measurement drives
ANCHOR_KIND = {"short_heel_girth": 0, "long_heel_girth": 0, "waist_girth": 0, "instep_girth": 0,
               "ball_girth": 0, "heel_width": 1, "ball_width": 1, "instep_height": 2}


def anchor_deltas(targets, standard):
    """What each anchored measurement must change by: target minus the standard last's
    value, both taken with core/measure.py's definitions (name -> mm)."""
    return {k: float(targets[k] - standard[k]) for k in ANCHOR_KIND if k in targets and k in standard}


def _anchor_curve(z, zs, values):
    zz, vv = np.array(sorted(zip(zs, values))).T
    return np.interp(z, zz, vv)


@dataclass
class ScalingSetup:
    """What 4.1 needs that does not depend on the targets: the standard's shape points and
    measures, the foot's sections at the mapped z, the refit matrices (computed once, so
    that customize.py's target loop costs little per round)."""
    last: object
    zl: np.ndarray
    zc: np.ndarray
    lz: dict
    fz: dict
    L: float
    P: np.ndarray
    D: np.ndarray
    A: np.ndarray
    bottom: np.ndarray
    top_y: np.ndarray
    bot_y: np.ndarray
    m0: np.ndarray
    size: np.ndarray
    fm: np.ndarray
    dy: np.ndarray
    refit: list                    # per section: (dense points, pinv, check points, check rows)
    dx: float = 0.0
    seconds: float = 0.0


def prepare_scaling(last, foot_sections, foot_z, foot_length, toe_extension=None,
                    where="global scaling", like=None):
    """The target-independent part of 4.1 (see ScalingSetup).  like: an earlier setup of
    the same last and foot length whose last-only part (shape points, refit matrices,
    two thirds of the work) is reused, when only the toe extension changes."""
    t0 = time.perf_counter()
    lz = last_feature_z(last)
    fz = {k: float(v) for k, v in foot_z.items() if k in PLANES + ("H",) and k != "O'"}
    ext = lz["O'"] - lz["A"] if toe_extension is None else float(toe_extension)
    fz["O'"] = fz["A"] + ext
    zmap, _ = plane_map(lz, fz)
    L = float(foot_length)
    sole = SOLE_HEIGHT * L
    secs = last.sections
    zl = last.z
    zc = zmap(zl)
    n = len(secs)
    if like is not None and like.last is last and like.L == L:
        P, D, A, bottom = like.P, like.D, like.A, like.bottom
        top_y, bot_y, m0, size, refit = like.top_y, like.bot_y, like.m0, like.size, like.refit
    else:
        cents = np.array([polar.section_centroid(s) for s in secs])
        axis_l = polar.common_axis(zl, cents)
        P = np.empty((n, polar.N_ANGLES, 2))
        A = np.empty((n, 2))
        for i, s in enumerate(secs):
            A[i] = polar.axis_point(axis_l, zl[i])
            P[i] = polar.shape_points(s, A[i])[0]
        th = polar.angles()
        D = np.broadcast_to(np.stack([np.cos(th), np.sin(th)], 1), P.shape)
        bottom = P[:, 0, :].copy()
        top_y, bot_y = P[..., 1].max(axis=1), P[..., 1].min(axis=1)
        m0 = _vector_measures(P, sole, bx=bottom[:, 0])
        size = m0[:, 0] / (2 * np.pi)
        refit = None
    bx = bottom[:, 0]
    # the foot, section by section, lifted onto the last's bottom, moved in x so that its
    # footprint midline follows the last's (one rigid shift, the median between G and E,
    # behind the joints: a bunion does not push the foot sideways), clipped at the top
    fs = [foot_sections.at(z) if fz["I"] + 1.0 <= z <= fz["A"] - 1.0 else None for z in zc]
    dx = foot_dx(P, fs, zc, fz, sole)
    fm = np.full((n, NP), np.nan)
    dy = np.zeros(n)
    for i, f in enumerate(fs):
        if f is None:
            continue
        dy[i] = bot_y[i] - f[:, 1].min()
        g = clip_below(f + [dx, dy[i]], top_y[i])
        if len(g) >= 3:
            fm[i] = section_measures(g, sole, bx[i])
    if np.isfinite(fm[:, 0]).sum() < 4:
        raise LastWBError(where, "the foot covers fewer than 4 of the last's sections")
    if refit is None:
        refit = [_refit_matrices(s) for s in secs]
    return ScalingSetup(last, zl, zc, lz, fz, L, P, D, A, bottom, top_y, bot_y, m0, size, fm, dy,
                        refit, dx, time.perf_counter() - t0)


def foot_dx(last_pts, foot_pts, z, foot_z, sole):
    """x shift putting the foot's footprint midline on the last's: the median of the
    midline differences of the sections between G and E (0 if none)."""
    d = []
    for p, f, zz in zip(last_pts, foot_pts, z):
        if f is None or not foot_z["G"] <= zz <= foot_z["E"]:
            continue
        lo_l = p[p[:, 1] <= p[:, 1].min() + sole, 0]
        lo_f = f[f[:, 1] <= f[:, 1].min() + sole, 0]
        d.append(0.5 * (lo_l.min() + lo_l.max()) - 0.5 * (lo_f.min() + lo_f.max()))
    return float(np.median(d)) if d else 0.0


def _span_samples(b, per_span, offset):
    """per_span parameters inside every knot span (offset 0.5: centred, 0: from its
    start): each span holds samples however short it is.  Samples evenly spaced over the
    whole period left a 0.01 mm span of a standard section empty, and its pole, held by
    nothing, shot 200 mm out of the refitted section."""
    k = b.knots
    t = (np.arange(per_span) + offset) / per_span
    return (k[:-1, None] + np.diff(k)[:, None] * t[None, :]).ravel()


def _refit_matrices(curve, per_span=6):
    """3.1's least squares on the standard section's own knots and parameters: the
    samples, the pseudo-inverse (N^T N)^-1 N^T, and check samples between them."""
    b = curve.basis
    u = _span_samples(b, per_span, 0.5)
    N = b.design(u)
    pinv = np.linalg.solve(N.T @ N + 1e-10 * np.eye(b.n), N.T)
    uc = _span_samples(b, per_span, 0.0)
    return curve.evaluate(u)[:, :2], pinv, curve.evaluate(uc)[:, :2], b.design(uc)


def global_scaling(last, foot_sections, foot_z, foot_length, deltas, anchors=None,
                   toe_extension=None, where="global scaling", setup=None):
    """Scale the standard last's sections to the foot (Algorithm 4.1), see the module doc.

    last: lastmodel.StandardLast (the foot's side); foot_sections: FootSections; foot_z:
    the foot's planes (name -> z); deltas: measurement name -> mm the standard's value
    must change by (anchor_deltas); anchors: measurement name -> foot z where it acts
    (default_anchors); toe_extension: mm from the foot's toe tip to the last's toe end
    (default: the standard's); setup: a prepare_scaling() result to reuse."""
    t0 = time.perf_counter()
    S = setup or prepare_scaling(last, foot_sections, foot_z, foot_length, toe_extension, where)
    zl, zc, lz, fz, L = S.zl, S.zc, S.lz, S.fz, S.L
    P, D, A, bottom, top_y, bot_y, m0, size, fm = (S.P, S.D, S.A, S.bottom, S.top_y, S.bot_y,
                                                    S.m0, S.size, S.fm)
    az = dict(default_anchors(fz, L), **(anchors or {}))
    sole = SOLE_HEIGHT * L
    n = len(zl)
    covered = np.isfinite(fm[:, 0])

    # sectional allowances: at each anchor, what the section must measure (the standard's
    # section plus the anchored change) minus the foot's section; interpolated between,
    # held beyond.  A width allowance is shared by the two half widths, so the last follows
    # the foot's asymmetry (a bunion widens the medial side only)
    t = m0.copy()
    allowance = np.zeros((n, NP))
    cz = zc[covered]

    def at(col, k, arr):
        return np.interp(az[k], cz, arr[covered, col]) if arr is fm else np.interp(az[k], zc, arr[:, col])
    for cols, kind in (((0,), 0), ((1, 2), 1), ((3,), 2)):
        names = [k for k, v in ANCHOR_KIND.items() if v == kind and k in deltas]
        for col in cols:
            if not names:
                allowance[:, col] = m0[:, col] - np.where(covered, fm[:, col], m0[:, col])
                continue
            sec_allow = [(sum(at(c, k, m0) - at(c, k, fm) for c in cols) + deltas[k]) / len(cols)
                         for k in names]
            allowance[:, col] = _anchor_curve(zc, [az[k] for k in names], sec_allow)
    t[covered] = fm[covered] + allowance[covered]
    # the heel cup (behind G: its curve is style, the heel girths and width grade it)
    # and the toes (in front of D: toe-box style, room is 4.2's) fade out
    zH = fz.get("H", fz["I"] + 0.09 * L)
    fade = _ramp(zc, [(fz["I"] + HEEL_END * L, 0.0), (zH, 0.2), (fz["G"], 1.0), (fz["D"], 1.0),
                      (fz["B"], 0.0)])
    w = np.zeros((n, NP))
    w[:, 0] = w[:, 1] = w[:, 2] = fade
    # heights where the foot's instep is (a last follows it there); free at the ball, where
    # the girth and the joints' room set the shape, and at the heel, which the cone holds
    w[:, 3] = _ramp(zc, [(fz["G"], 0.0), (fz["F"], 1.0), (fz["I"] + INSTEP * L, 1.0), (fz["E"], 0.0)])
    cone = top_y >= top_y.max() - 0.5       # cut at the cone: the cone height is a rule
    w[cone, 3] = 1.0
    t[cone, 3] = m0[cone, 3]
    toe = zc > fz["D"]                      # the toe box keeps the style's height
    w[toe, 3] = _ramp(zc[toe], [(fz["D"], 0.0), (fz["B"], 1.0)])
    t[toe, 3] = m0[toe, 3]
    w = w * np.array(MEASURE_WEIGHT)
    w[~covered & ~toe] = 0.0
    t[~covered & ~toe] = m0[~covered & ~toe]
    hold = np.where((zc[:-1] > fz["D"]) | (zc[:-1] < fz["G"]), HOLD_END, HOLD)
    solve = np.flatnonzero(zc <= fz["A"] - 1.0)
    X, it = _solve(P[solve], D[solve], bottom[solve], size[solve], t[solve], w[solve], sole,
                   hold[solve[:-1]])
    params = np.zeros((n, NP))
    params[solve] = X
    params[solve[-1] + 1:] = X[-1]          # the toe extension keeps the toe style
    t1 = time.perf_counter()
    Q = _vector_transform(P, D, bottom, params, size)
    m1 = _vector_measures(Q, sole, bottom[:, 0])

    # apply to every section and refit (3.1) on the standard's knots
    out, dev = [], 0.0
    for i, s in enumerate(S.last.sections):
        q, pinv, qc, Nc = S.refit[i]
        poles = pinv @ transform(q, A[i], bottom[i], params[i], size[i])
        dev = max(dev, float(np.linalg.norm(Nc @ poles - transform(qc, A[i], bottom[i], params[i], size[i]),
                                            axis=1).max()))
        out.append(ClosedNurbs(np.c_[poles, np.full(len(poles), zc[i])], s.knots, s.degree))
    t2 = time.perf_counter()
    return ScalingResult(out, zl, zc, params, m1, m0, fm, t, w, lz, fz, top_y, bot_y, S.dy, it, dev,
                         allowance=allowance, foot_dx=S.dx,
                         timings_s={"prepare": S.seconds if setup is None else 0.0,
                                    "solve": t1 - t0, "refit": t2 - t1})


def refit_transformed(curve, fn, per_span=6):
    """Least-squares refit (3.1, eq. 3: (N^T N) D = N^T Q) of a transformed section on the
    standard section's own knots and parameters: one linear solve, and the knots the 3.1
    fit refined at the feather edge stay where they are.  Returns (2D curve, max dev)."""
    b = curve.basis
    u = _span_samples(b, per_span, 0.5)
    q = fn(curve.evaluate(u)[:, :2])
    N = b.design(u)
    poles = np.linalg.solve(N.T @ N + 1e-10 * np.eye(b.n), N.T @ q)
    new = ClosedNurbs(poles, b.knots, b.degree)
    check = _span_samples(b, per_span, 0.0)
    dev = float(np.linalg.norm(new.evaluate(check) - fn(curve.evaluate(check)[:, :2]), axis=1).max())
    return new, dev


def _solve(P, D, bottom, size, t, w, sole, hold, iterations=6, h=0.05):
    """Gauss-Newton on the weighted measure residuals plus the smoothness rows."""
    n = len(P)
    X = np.zeros((n, NP))
    R = _penalty(n, hold)
    bx = bottom[:, 0]
    for it in range(iterations):
        m = _vector_measures(_vector_transform(P, D, bottom, X, size), sole, bx)
        J = np.empty((n, NP, NP))             # d measure_a / d param_b, per section
        for b in range(NP):
            Xb = X.copy()
            Xb[:, b] += h
            J[:, :, b] = (_vector_measures(_vector_transform(P, D, bottom, Xb, size), sole, bx) - m) / h
        r = w * (m - t)
        Jw = w[:, :, None] * J
        # normal equations of sum |W (m + J dx - t)|^2 + |R (x + dx)|^2, x ordered (param, section)
        H = R.copy()
        g = R @ X.T.ravel()
        for a in range(NP):
            for b in range(NP):
                blk = np.einsum("ij,ij->i", Jw[:, :, a], Jw[:, :, b])
                H[a * n:(a + 1) * n, b * n:(b + 1) * n] += np.diag(blk)
            g[a * n:(a + 1) * n] += np.einsum("ij,ij->i", Jw[:, :, a], r)
        dx = -np.linalg.solve(H, g)
        X = X + dx.reshape(NP, n).T
        if np.abs(dx).max() < 1e-3:
            return X, it + 1
    return X, iterations


def _penalty(n, hold):
    """R^T R of the smoothness rows for the three parameter columns (block diagonal)."""
    d2 = np.zeros((max(n - 2, 0), n))
    i = np.arange(n - 2)
    d2[i, i], d2[i, i + 1], d2[i, i + 2] = 1.0, -2.0, 1.0
    d1 = np.zeros((max(n - 1, 0), n))
    i = np.arange(n - 1)
    d1[i, i], d1[i, i + 1] = -1.0, 1.0
    d1 = d1 * np.asarray(hold, float)[:, None]
    blk = SMOOTH ** 2 * d2.T @ d2 + d1.T @ d1
    out = np.zeros((NP * n, NP * n))
    for a in range(NP):
        out[a * n:(a + 1) * n, a * n:(a + 1) * n] = blk + RIDGE[a] ** 2 * np.eye(n)
    return out
