"""A parametric standard last built from foot measurements, a shoe type and grading.

The paper's method starts from a "standard last" picked from a database (Shi et al.
2009, section 5); this module makes those lasts, so the database is reproducible
from rules instead of being a folder of anonymous scans.

A last is not a foot (FIELD.md): it is built here as a last engineer draws one, in
three views.  Side view: the bottom line runs flat along the heel seat at the heel
height, drops through the shank to the ball tread on the ground (y = 0) and rises to
the toe spring at the tip; the top line runs over the cone (a flat cut at the top
height, graded with the size), down the instep to the toe height, and rounds down to the tip; the heel
curve bulges back to the rearmost point (the origin, above the seat back) and leans
forward up to the cone.  Plan view: the widest outline passes the heel width, the
waist and the ball points (1st metatarsal head medial, 5th lateral, at the foot's
feature fractions), then turns into the toe after the style (superellipse rounding,
tip offset); the feather line (bottom outline) runs inside it.  Section (every z): a
body of four superellipse quadrants (widest points -> dorsal apex, widest points ->
a virtual bottom below the real one), cut by the slightly crowned bottom (the sharp
feather edge, rounded with the style's radius) and by the cone plane; sections are
convex and counter-clockwise seen from +Z (x right, y up), starting at the plantar
point as core/sections.py orders scanned ones.

Frame: the project's canonical one (core/frame.py); heel point (rearmost point of the
heel curve) at x = z = 0, ground y = 0 under the ball tread.  Right last: medial side
at +X (as core/synthetic_foot.py); a left last is the mirror x -> -x (mirrored()).

Measurements (measured on the skinned sections, the same surface last_mesh returns):
  ball girth    vertical plane through the ball points: most medial point of the section
                at the 1st metatarsal head (72.5 % of foot length) and most lateral at the
                5th (63.5 %), FIELD.md fractions; ball width = their x difference;
  instep girth  the cross-section at the instep point (52 % of foot length);
  waist girth   the cross-section midway between the instep and the 5th metatarsal head
                (57.75 %; a fixed plane, measured alike on a foot);
  long / short heel girth  plane containing X through the seat back point (bottom
                centre line at the heel allowance) and the instep point / the instep
                bend point (top line at 33 %: the front of the ankle);
  last-bottom length  along the bottom centre line (in side view) from the seat back
                point to the toe tip (the FIELD.md length rule's length); stick length =
                toe tip z;
  heel height   the seat under the heel centre (18 %) over the ground; toe spring: the
                toe tip's height; cone height: the top over the seat.
The construction meets the six girth and length targets (foot + the shoe type's
allowances) by solving for seven controls: toe tip position (last-bottom length), ball
height (ball girth), waist sag and medial waist curve (waist girth), instep height
(instep girth), heel width scale (long heel girth), instep bend height (short heel
girth) and midfoot fullness; Levenberg-Marquardt on the measured values.  Everything
else (proportions of the outline and the section, after core/synthetic_foot.py's foot)
is fixed; the shoe type's style sets the toe, edges, bottom and heel curve.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

from .bspline import ClosedNurbs, PeriodicBasis
from .errors import InputError
from .fit import _solve as _fit_solve, fit_closed_section

GIRTHS = ("ball", "waist", "instep", "long_heel", "short_heel")
N_QUADRANT = 160          # dense samples per superellipse quadrant
N_BOTTOM = 41             # samples across the bottom between the feather points
FIT_SPACING = 0.4         # mm between the points handed to the section fit
N_AROUND = 256            # points per ring of the skin (measurement and mesh)
SKIN_DZ = 1.0             # mm between rings of the skin
LOWER_EXPONENT = 2.6      # superellipse exponent of the walls below the widest points
WAIST_SAG = 0.3           # mm of top-line sag per unit of the waist control
WAIST_PINCH = 0.008       # fraction of the medial half width pulled in per unit of the waist control
FIT_FAIRNESS = 1e-7       # core/fit.py's default bending-energy weight
SPIKE_MARGIN = 0.05       # mm: a stored curve may stray this much beyond the tolerance
#                           from the data polygon (its chords), no more
MIN_KNOT_GAP = 1e-3       # mm of chord parameter: closer knots are merged before storing
TUNE_TOL = 0.02           # mm: the construction meets every target this closely


# ----------------------------------------------------------------------- small tools

def _round(s, q=2.0):
    """End rounding: 0 at s = 0 with a vertical tangent, 1 (flat) from s = 1 on."""
    s = np.clip(s, 0.0, 1.0)
    return (1.0 - (1.0 - s) ** q) ** (1.0 / q)


def _smoother(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6 * t - 15) + 10)


def _pchip(pairs):
    z, v = np.array(sorted(pairs), dtype=float).T
    return PchipInterpolator(z, v, extrapolate=True)


def _arc(points, closed=False):
    p = np.vstack([points, points[:1]]) if closed else points
    d = np.sqrt(np.einsum("ij,ij->i", np.diff(p, axis=0), np.diff(p, axis=0)))
    return np.concatenate(([0.0], np.cumsum(d)))


def _resample_closed(points, count=None, spacing=None, start=0):
    """Points evenly spaced by arc length around a closed polygon, from points[start]."""
    p = np.roll(points, -start, axis=0)
    s = _arc(p, closed=True)
    n = count or max(16, int(round(s[-1] / spacing)))
    t = np.arange(n) * s[-1] / n
    q = np.vstack([p, p[:1]])
    return np.stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])], axis=1)


def _plantar_points(rings):
    """Where the vertical through each ring's mean point leaves its lower side: the
    plantar point of core/sections.py (angle -90 deg about the mean), interpolated so it
    moves smoothly from section to section.  rings (R, n, 2) -> points (R, 2), index of
    the segment it lies on, and its fraction along it."""
    rings = np.asarray(rings, float)
    c = rings.mean(axis=1)
    s = rings[..., 0] - c[:, :1]
    s1 = np.roll(s, -1, axis=1)
    y, y1 = rings[..., 1], np.roll(rings[..., 1], -1, axis=1)
    cross = (np.sign(s) != np.sign(s1)) & (s != s1)
    w = np.where(cross, s / np.where(cross, s - s1, 1.0), 0.0)
    yc = y + w * (y1 - y)
    yc = np.where(cross & (yc < c[:, 1:]), yc, np.inf)
    i = np.argmin(yc, axis=1)
    k = np.arange(len(rings))
    return np.stack([c[:, 0], yc[k, i]], axis=1), i, w[k, i]


def _start_at_plantar(poly):
    """The closed polygon re-started at its plantar point (inserted)."""
    (p,), (i,), _ = _plantar_points(poly[None])
    return np.vstack([p[None], np.roll(poly, -(i + 1), axis=0)])


def _quadrant_t(n=N_QUADRANT):
    tau = np.linspace(0.0, 1.0, n)
    return 0.25 * np.pi * (1 - np.cos(np.pi * tau))


_T = _quadrant_t()
_COS, _SIN = np.cos(_T), np.sin(_T)


class _Piece:
    """A polyline with its arc length, for point / tangent queries from either end."""

    def __init__(self, pts):
        self.p = pts
        self.s = _arc(pts)
        self.length = self.s[-1]

    def at(self, dist, from_end=False):
        d = min(max(self.length - dist if from_end else dist, 0.0), self.length)
        s, p = self.s, self.p
        i = min(max(int(np.searchsorted(s, d, side="right")), 1), len(p) - 1)
        w = (d - s[i - 1]) / max(s[i] - s[i - 1], 1e-12)
        tan = p[i] - p[i - 1]
        tan = tan / max(np.hypot(tan[0], tan[1]), 1e-12)
        return p[i - 1] + w * (p[i] - p[i - 1]), tan, i

    def trim(self, start, end):
        """The part from arc length `start` to length - `end`."""
        a, _, i = self.at(start)
        b, _, j = self.at(end, from_end=True)
        return np.vstack([a[None], self.p[i:j], b[None]])


def _fillet_pieces(pieces, radii):
    """Round the convex corner at the end of pieces[i] (the start of pieces[i+1]) with
    radius radii[i] (0: leave it); a cubic Bezier arc between the tangent points.  The
    tangent length is clamped to 45 % of either side, so tiny cuts stay valid.  Each
    piece's last point is its successor's first, and is dropped."""
    P = [_Piece(np.asarray(p, float)) for p in pieces]
    n = len(P)
    arcs = [None] * n
    cut_end, cut_start = [0.0] * n, [0.0] * n
    for i in range(n):
        r = radii[i]
        a, b = P[i], P[(i + 1) % n]
        probe = min(0.3, 0.2 * a.length, 0.2 * b.length)
        if r <= 0 or probe <= 1e-9:
            continue
        _, t_in, _ = a.at(probe, from_end=True)
        _, t_out, _ = b.at(probe)
        turn = np.arctan2(t_in[0] * t_out[1] - t_in[1] * t_out[0], t_in @ t_out)
        if turn <= 1e-4:
            continue
        d = min(r * np.tan(0.5 * turn), 0.45 * a.length - cut_start[i], 0.45 * b.length)
        if d <= 1e-6:
            continue
        cut_end[i], cut_start[(i + 1) % n] = d, d
        arcs[i] = (turn, d)
    out = []
    for i in range(n):
        out.append(P[i].trim(cut_start[i], cut_end[i])[:-1])
        if arcs[i] is not None:
            turn, d = arcs[i]
            p1, t1, _ = P[i].at(d, from_end=True)
            p2, t2, _ = P[(i + 1) % n].at(d)
            rad = d / np.tan(0.5 * turn)
            h = 4.0 / 3.0 * np.tan(0.25 * turn) * rad
            c1, c2 = p1 + h * t1, p2 - h * t2
            m = max(4, int(np.ceil(rad * turn / 0.1)))
            u = np.linspace(0, 1, m + 1)[:-1, None]
            out.append((1 - u) ** 3 * p1 + 3 * (1 - u) ** 2 * u * c1 + 3 * (1 - u) * u ** 2 * c2
                       + u ** 3 * p2)
    return np.vstack(out)


# ----------------------------------------------------------------------- the design

@dataclass
class _Design:
    """Every number the shape is made of (right last, mm)."""
    F: float                  # foot length
    fr: dict                  # feature fractions of foot length
    heel_allowance: float
    heel_height: float
    toe_spring: float
    top_height: float
    ball_width: float         # target, extremes at the 1st / 5th metatarsal heads
    heel_width0: float        # heel width before the heel scale
    style: dict

    def z(self, key):
        return self.fr[key] * self.F


def _controls0(d, targets):
    """First guess: toe tip, ball height, waist sag, instep height, heel width scale,
    instep bend rise, midfoot fullness."""
    return np.array([d.F + targets["toe_allowance"] - 1.0, 0.16 * targets["ball_girth"], 2.0,
                     0.24 * targets["ball_girth"], 0.95, 0.7, 1.0])


class _Profiles:
    """Section quantities as functions of z for one design and one control vector."""

    def __init__(self, d, c):
        self.d = d
        st = d.style
        F, fr = d.F, d.fr
        # controls: toe tip z, ball height, waist, instep height, heel width scale,
        # instep bend rise, midfoot fullness (see _controls0)
        self.Zt, HB, HW, HI, ch, cm, cf = (float(v) for v in c)
        Zt = self.Zt
        hh = d.heel_height
        self.cone = hh + d.top_height
        self.hh = hh
        self.z_sb = d.heel_allowance
        self.z_s1 = st["seat_length"] * F
        self.z_tr = fr["ball"] * F
        self.y_rear = hh + st["heel_convexity_height"]
        Wb, Wh = d.ball_width, ch * d.heel_width0
        zG, zF, zI, zE, zD = (d.z(k) for k in ("G", "F", "I", "E", "D"))
        zB, zC = d.z("B"), d.z("C")
        # plan view: the widest outline through the heel width, the midfoot, the ball
        # points (43 % of the ball width medial of the axis, 57 % lateral, as
        # core/synthetic_foot.py) and the toe region; medial +x, lateral -x
        def line(z, z0, v0, z1, v1):
            return v0 + (v1 - v0) * (z - z0) / (z1 - z0)
        m_D, l_E = 0.43 * Wb, 0.57 * Wb
        conc = 0.03 * Wb                                     # medial waist concavity
        Wh0 = d.heel_width0
        zb = d.z("bend")
        z_mid = 0.5 * (zb + zI)
        # the heel scale moves the outline behind the instep bend (the long heel girth's
        # plane runs low there); the short heel girth follows the top line's height at the
        # instep bend (cm: 0 at the instep point's height, 1 at the cone)
        self.Pm = _pchip([(0.0, Wh / 2), (zG, Wh / 2),
                          (zb, line(zb, zG, Wh / 2, zD, m_D) - 0.6 * conc),
                          (z_mid, line(z_mid, zG, Wh0 / 2, zD, m_D) - conc),
                          (zI, line(zI, zG, Wh0 / 2, zD, m_D) - 0.8 * conc),
                          (zD, m_D), (0.5 * (zD + zB), 0.405 * Wb), (zB, 0.38 * Wb), (F, 0.37 * Wb),
                          (max(Zt, F + 1), 0.365 * Wb)])
        self.Pl = _pchip([(0.0, Wh / 2), (zG, Wh / 2),
                          (zb, line(zb, zG, Wh / 2, zE, l_E)),
                          (z_mid, line(z_mid, zG, Wh0 / 2, zE, l_E)),
                          (zI, line(zI, zG, Wh0 / 2, zE, l_E)),
                          (zE, l_E), (zD, 0.556 * Wb), (zC, 0.533 * Wb), (d.z("T"), 0.52 * Wb),
                          (F, 0.5 * Wb), (max(Zt, F + 1), 0.49 * Wb)])
        self.z_hr = 0.15 * F
        self.x_tip = st["toe_tip_offset"] * Wb
        self.turn = (st["toe_turn"][0] * F, st["toe_turn"][1] * F)
        self.q_toe = st["toe_rounding"]
        # the bottom: crown (feather edge over the bottom centre), feather line inside
        # the widest outline (bottom_width fractions)
        self.crown = _pchip([(0, 0.4), (zG, 0.5), (zF, 1.4), (fr["ball"] * F, 1.0), (zB, 0.8), (F, 0.6)])
        bw = st["bottom_width"]
        self.Km = _pchip([(zG, bw["heel"]), (zF, bw["waist_medial"]), (fr["ball"] * F, bw["ball"]),
                          (zB, bw["toe"])])
        self.Kl = _pchip([(zG, bw["heel"]), (zF, bw["waist_lateral"]), (fr["ball"] * F, bw["ball"]),
                          (zB, bw["toe"])])
        self.z_kappa = 0.03 * F
        yb = self.yb
        toe_h = st["toe_height"]
        zcf = st["cone_front"] * F
        dome = st["cone_dome"]
        yI = yb(zI) + HI
        y_bend = yI + cm * (self.cone - 1.0 - yI)
        # the top line descends from the ball to the tip whatever the toe spring
        y_ball = yb(self.z_tr) + HB
        y_B = min(yb(zB) + toe_h + 0.35 * (HB - toe_h), y_ball - 1.0)
        y_F = min(yb(F) + toe_h, y_B - 1.0)
        y_T = min(yb(max(Zt, F + 1)) + 0.85 * toe_h, y_F - 0.5)
        # the instep curve drops steeply off the cone and flattens towards the instep point
        self.PT = _pchip([(0.0, self.cone + dome), (0.5 * zcf, self.cone + dome), (zcf, self.cone),
                          (max(zb, zcf + 5), y_bend), (z_mid, yI + 0.38 * (y_bend - yI)), (zI, yI),
                          (self.z_tr, y_ball), (zB, y_B), (F, y_F), (max(Zt, F + 1), y_T)])
        # the waist girth (HW): the top line sags between the instep and the ball (sin^4:
        # no kink, no curvature jump at the ends), and the medial waist curves in from the
        # midfoot to the 1st metatarsal head (the ball width stays exact)
        self.sag = (zI, self.z_tr, WAIST_SAG * HW)
        self.pinch = (z_mid, 0.5 * (zI + zE), zD, WAIST_PINCH * HW)
        ratio = (self.cone - self.y_rear) / (self.cone + dome - self.y_rear)
        self.z_back = max(st["heel_lean"], 1.0) / ratio ** 2
        self.toe_end = st["toe_end_length"]
        # height of the widest points, fraction of the section height: the medial side is
        # filled to the arch, the lateral midfoot is widest near the ground
        self.Wm = _pchip([(0.0, 0.45), (zG, 0.22), (zF, 0.30), (zI, 0.3), (self.z_tr, 0.26), (zB, 0.3), (F, 0.33)])
        self.Wl = _pchip([(0.0, 0.45), (zG, 0.22), (zF, 0.15), (zI, 0.16), (zE, 0.21), (self.z_tr, 0.25),
                          (zB, 0.3), (F, 0.33)])
        # the instep ridge runs medially (over the 1st/2nd rays); the lateral dorsum slopes
        self.Xa = _pchip([(0.0, 0.5), (zG, 0.5), (zb, 0.56), (zF, 0.62), (zI, 0.62), (self.z_tr, 0.62),
                          (zB, 0.64), (F, 0.64)])
        n_d, n_t = st["dorsum_fullness"], st["toe_box_fullness"]
        n_h = n_d
        z_h = 0.5 * (zG + zb)
        # cf: midfoot fullness between the bend and the instep (the long heel girth's plane
        # runs there, the short one's does not)
        self.Nt = _pchip([(0.0, n_h), (z_h, n_h), (z_mid, cf * n_d), (zI, n_d),
                          (self.z_tr, 0.5 * (n_d + n_t)), (zB, n_t), (F, n_t)])
        self.Ntl = _pchip([(0.0, n_h), (z_h, n_h), (z_mid, cf * (n_d - 0.35)), (zI, n_d - 0.3),
                           (zE, n_d - 0.1), (self.z_tr, 0.5 * (n_d + n_t)), (zB, n_t), (F, n_t)])

    # plan view
    def outline(self, z):
        """Widest outline (x medial > 0, x lateral < 0) at z."""
        z = np.asarray(z, float)
        heel = _round(z / self.z_hr)
        xm, xl = self.Pm(z) * heel, -self.Pl(z) * heel
        z0, zp, z1, pinch = self.pinch
        rise, fall = _smoother((z - z0) / (zp - z0)), 1 - _smoother((z - zp) / (z1 - zp))
        xm = xm * (1 - pinch * np.where(z < zp, rise, fall))
        for k, (x, sgn) in enumerate(((xm, 1), (xl, -1))):
            zt = self.turn[k]
            s = (self.Zt - z) / (self.Zt - zt)
            shaped = self.x_tip + (x - self.x_tip) * _round(s, self.q_toe)
            x[...] = np.where(z > zt, shaped, x)
        return xm, xl

    # side view
    def yb(self, z):
        """Height of the bottom centre line."""
        z = np.asarray(z, float)
        hh, z1, z2 = self.d.heel_height, self.z_s1, self.z_tr
        y = np.where(z <= z1, hh, hh * (1 - _smoother((z - z1) / (z2 - z1))))
        spring = self.d.toe_spring * (np.clip(z - z2, 0, None) / (self.Zt - z2)) ** 2
        return np.where(z > z2, spring, y)

    def y_top(self, z):
        """Apex of the section body (before the cone cut)."""
        z = np.asarray(z, float)
        y = self.PT(z)
        z0, z1, sag = self.sag
        y = y - sag * np.sin(np.pi * np.clip((z - z0) / (z1 - z0), 0, 1)) ** 4
        y = self.y_rear + (y - self.y_rear) * np.sqrt(np.clip(z / self.z_back, 0, 1))
        yb = self.yb(z)
        return yb + (y - yb) * _round((self.Zt - z) / self.toe_end)

    def y_virtual(self, z):
        """The heel curve below the rearmost point (continued below the seat)."""
        return self.y_rear - (self.y_rear - self.hh) * np.sqrt(np.clip(np.asarray(z, float), 0, None) / self.z_sb)

    def params(self, z):
        z = np.asarray(z, float)
        xm, xl = self.outline(z)
        yb, yt = self.yb(z), self.y_top(z)
        yv = self.y_virtual(z)
        low = np.where(z < self.z_sb, yv, yb)
        top = np.minimum(yt, self.cone) - low
        yw = {"m": low + self.Wm(z) * top, "l": low + self.Wl(z) * top}
        xc = 0.5 * (xm + xl)
        xa = xl + self.Xa(z) * (xm - xl)
        ramp = _round((z - self.z_sb) / self.z_kappa)
        km, kl = self.Km(z) * ramp, self.Kl(z) * ramp
        crown = self.crown(z) * np.maximum(km, kl) ** 3
        n = LOWER_EXPONENT
        out = dict(z=z, xm=xm, xl=xl, xc=xc, xa=xa, yb=yb, yt=yt, ywm=yw["m"], ywl=yw["l"],
                   nt=self.Nt(z), ntl=self.Ntl(z), crown=crown, cone=np.full_like(z, self.cone))
        for side, k in (("m", km), ("l", kl)):
            rho = (1 - np.clip(k, 0, 0.999) ** n) ** (1 / n)
            w = yw[side]
            b_k = (w - yb - crown) / rho
            # behind the seat back the heel curve is the bottom; ahead of it the feather
            # line (kappa, ramped up from 0 at the seat back: a U-shaped seat) cuts the walls
            out["b" + side] = np.where(z < self.z_sb, w - yv, b_k)
            out["f" + side] = k
        return out


def _section(q, i, r_feather, r_cone):
    """Closed counter-clockwise polygon of the section i of params q (right last)."""
    g = {k: float(v[i]) for k, v in q.items()}
    xc, xa, yb, yt, cone = g["xc"], g["xa"], g["yb"], g["yt"], g["cone"]
    ywm, ywl = g["ywm"], g["ywl"]
    am, al = g["xm"] - xc, xc - g["xl"]
    Am, Al = g["xm"] - xa, xa - g["xl"]
    nt, nb = g["nt"], LOWER_EXPONENT
    upper = [(_COS ** (2 / n), _SIN ** (2 / n)) for n in (nt, g["ntl"])]
    Cb, Sb = _COS ** (2 / nb), _SIN ** (2 / nb)
    crown = g["crown"]

    def bottom(x, half):
        return yb + crown * ((x - xc) / max(half, 1e-6)) ** 2

    walls, cut = [], []
    for a, b, sgn, yw in ((am, g["bm"], 1.0, ywm), (al, g["bl"], -1.0, ywl)):
        x = xc + sgn * a * Cb           # extreme (t = 0) -> virtual bottom (t = pi/2)
        y = yw - b * Sb
        half = max(g["f" + ("m" if sgn > 0 else "l")] * a, 1e-6)
        walls.append((x, y, half))
        below = y < bottom(x, half)
        cut.append(int(np.argmax(below)) if below.any() else None)
    bottom_cut = cut[0] is not None and cut[1] is not None
    if bottom_cut:
        ends = []
        for k, (x, y, half) in enumerate(walls):
            j = cut[k]
            h0, h1 = y[j - 1] - bottom(x[j - 1], half), y[j] - bottom(x[j], half)
            w = h0 / (h0 - h1)
            px = x[j - 1] + w * (x[j] - x[j - 1])
            ends.append(px)
            walls[k] = np.vstack([np.c_[x[:j], y[:j]], [[px, bottom(px, half)]]])
        xs = np.linspace(ends[1], ends[0], N_BOTTOM)
        halves = np.where(xs >= xc, g["fm"] * am, g["fl"] * al)
        ys = yb + crown * ((xs - xc) / np.maximum(halves, 1e-6)) ** 2
        pieces = [np.c_[xs, ys], walls[0][::-1]]
        radii = [r_feather, 0.0]
    else:                               # behind the seat back: the heel curve is the bottom
        walls = [np.c_[x, np.maximum(y, bottom(x, half))] for x, y, half in walls]
        pieces, radii = [walls[0][::-1]], [0.0]
    tops, clip = [], []
    for A, sgn, (Ct, St), yw in ((Am, 1.0, upper[0], ywm), (Al, -1.0, upper[1], ywl)):
        x = xa + sgn * A * Ct           # extreme (t = 0) -> apex (t = pi/2)
        y = yw + max(yt - yw, 1e-6) * St
        above = y > cone
        if above.any():
            j = int(np.argmax(above))
            w = (cone - y[j - 1]) / (y[j] - y[j - 1])
            px = x[j - 1] + w * (x[j] - x[j - 1])
            tops.append(np.vstack([np.c_[x[:j], y[:j]], [[px, cone]]]))
            clip.append(px)
        else:
            tops.append(np.c_[x, y])
            clip.append(None)
    if clip[0] is not None and clip[1] is not None:
        line = np.c_[np.linspace(clip[0], clip[1], 17), np.full(17, cone)]
        pieces += [tops[0], line, tops[1][::-1]]
        radii += [r_cone, r_cone, 0.0]
    else:
        pieces.append(np.vstack([tops[0], np.minimum(tops[1][::-1][1:], [np.inf, cone])]))
        radii.append(0.0)
    pieces.append(walls[1])
    radii.append(r_feather if bottom_cut else 0.0)
    # consecutive pieces share their end points; the fillet routine drops each last point
    return _fillet_pieces(pieces, radii)


def _sections(prof, zs, spacing=FIT_SPACING, count=None, side="right"):
    """Dense sections at zs: list of (m, 2) arrays, CCW, starting at the plantar point."""
    q = prof.params(np.asarray(zs, float))
    st = prof.d.style
    out = []
    for i in range(len(zs)):
        poly = _section(q, i, st["feather_edge_radius"], st["cone_edge_radius"])
        keep = np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1) > 1e-9
        poly = poly[keep]
        if side == "left":
            poly = poly[::-1] * [-1, 1]
        pts = _resample_closed(poly, count=count, spacing=spacing)
        out.append(_resample_closed(_start_at_plantar(pts), count=count, spacing=spacing))
    return out


def _end_points(prof, side="right"):
    """Heel point (rearmost) and toe tip (foremost) of the design."""
    s = 1.0 if side == "right" else -1.0
    heel = np.array([0.0, prof.y_rear, 0.0])
    toe = np.array([s * prof.x_tip, float(prof.yb(prof.Zt)), prof.Zt])
    return heel, toe


# ----------------------------------------------------------------------- the skin

def _deviation(curve, q):
    """(points -> curve, curve -> data polygon) distances, mm: the second catches a
    spike between the data points, which the first cannot see."""
    from scipy.spatial import cKDTree
    dense = curve.sample(max(4000, 20 * len(q)))
    poly = _resample_closed(q, spacing=0.05)
    return float(cKDTree(dense).query(q)[0].max()), float(cKDTree(poly).query(dense)[0].max())


def _resolve(knots, degree, u, q):
    basis = PeriodicBasis(knots, degree)
    return ClosedNurbs(_fit_solve(basis, u, q, FIT_FAIRNESS), knots, degree)   # the fit's own solve


def _storable(r, q, tolerance, digits):
    """The fit r with knots that survive rounding to `digits` (spread MIN_KNOT_GAP apart
    and the poles solved again on the same spans if needed), its deviation from the
    points, and whether it is clean (no knot too close, no spike off the data)."""
    t = np.round(r.curve.knots, digits)
    curve = r.curve
    if not np.all(np.diff(t) >= MIN_KNOT_GAP):
        for i in range(1, len(t) - 1):
            t[i] = max(t[i], t[i - 1] + MIN_KNOT_GAP)
        for i in range(len(t) - 2, 0, -1):
            t[i] = min(t[i], t[i + 1] - MIN_KNOT_GAP)
        t = np.round(t, digits)
        if not np.all(np.diff(t) >= MIN_KNOT_GAP - 1e-9):
            return curve, np.inf, False
        curve = _resolve(t, r.curve.degree, r.params, q)
    d, back = _deviation(curve, q)
    return curve, d, d <= 1.05 * tolerance and back <= tolerance + SPIKE_MARGIN


def fit_storable_section(points, tolerance, where="section", digits=4):
    """fit_closed_section, checked for what storing needs: knots that survive rounding
    to `digits` (two knots closer than that would round into one and make an invalid
    periodic knot vector) and no spike between the data points (the fit checks its
    deviation at the points only).  If a fit fails either, the same polygon is fitted
    again from other point spacings (a fixed sequence: deterministic).  Returns the
    curve (2D poles) and its max deviation from the points (mm)."""
    q = np.asarray(points, float)
    best = None
    for spacing in (None, 0.35, 0.45, 0.3, 0.5):
        data = q if spacing is None else _resample_closed(q, spacing=spacing)
        r = fit_closed_section(data, tolerance, where=where)
        curve, d, clean = _storable(r, data, tolerance, digits)
        if clean:
            return curve, d
        if best is None or d < best[1]:
            best = (curve, d)
    raise InputError(where, f"no fit within {tolerance:g} mm that survives rounding to 1e-{digits} mm "
                            f"without a spike (best {best[1]:.3f} mm)")


def _section_z(z_end, spacing):
    """Planes at whole multiples of the spacing strictly inside (0, z_end)."""
    return spacing * np.arange(1, int(np.ceil(z_end / spacing - 1e-9)))


def skin(zs, rings, heel, toe, dz=SKIN_DZ, extra_z=()):
    """Rings (S, n, 2) at zs skinned into a closed triangle mesh with outward normals.

    Between sections, each of the n points runs along z on a monotone cubic (PCHIP);
    toward the heel point and the toe tip the rings shrink as sqrt(distance) (a rounded
    end).  Returns vertices, faces, ring z (R,), rings (R, n, 2) (the rings are vertices
    0.. in order, then the heel point and the toe tip)."""
    zs = np.asarray(zs, float)
    rings = np.asarray(rings, float)
    S, n, _ = rings.shape
    steps = np.maximum(1, np.ceil(np.diff(zs) / dz)).astype(int)
    fine = [zs[:1]]
    for a, b, k in zip(zs[:-1], zs[1:], steps):
        fine.append(a + (b - a) * np.arange(1, k + 1) / k)
    fine = np.concatenate(fine + [np.asarray(extra_z, float)])
    fine = np.unique(fine[(fine >= zs[0]) & (fine <= zs[-1])])
    interp = PchipInterpolator(zs, rings.reshape(S, -1), axis=0)
    mid = interp(fine).reshape(len(fine), n, 2)
    caps = []
    for end, ring, z0, sign in ((heel, rings[0], zs[0], -1), (toe, rings[-1], zs[-1], 1)):
        gap = abs(z0 - end[2])
        m = max(2, int(np.ceil(gap / dz)))
        frac = (np.arange(1, m) / m) ** 2            # even steps of sqrt(distance)
        rz = end[2] - sign * gap * frac
        rr = end[None, None, :2] + (ring - end[:2])[None] * np.sqrt(frac)[:, None, None]
        caps.append((rz, rr))
    (hz, hr), (tz, tr) = caps
    ring_z = np.concatenate([hz, fine, tz[::-1]])
    all_rings = np.concatenate([hr, mid, tr[::-1]])
    R = len(ring_z)
    verts = np.vstack([np.c_[all_rings.reshape(-1, 2), np.repeat(ring_z, n)], heel[None], toe[None]])
    i = np.arange(n)
    j = (i + 1) % n
    base = (np.arange(R - 1) * n)[:, None]
    a, b, c, d = base + i, base + j, base + n + j, base + n + i
    faces = [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    ih, it = R * n, R * n + 1
    faces.append(np.c_[np.full(n, ih), j, i])
    last = (R - 1) * n
    faces.append(np.c_[np.full(n, it), last + i, last + j])
    return verts, np.concatenate(faces).astype(np.int64), ring_z, all_rings


# ----------------------------------------------------------------------- measuring
# (candidates for core/measure.py: plane girth of a mesh, the bottom line, extremes)

def _plane_cut_length(vertices, faces, point, normal):
    """Length of the cut of a closed mesh by a plane (the girth, when the plane meets
    the body in one loop, as every girth plane here does)."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    d = (vertices - np.asarray(point, float)) @ n
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    df = d[faces]
    pos = df > 0
    hit = pos.any(axis=1) & ~pos.all(axis=1)
    f, df, pos = faces[hit], df[hit], pos[hit]
    lone = np.where(pos.sum(axis=1) == 1, np.argmax(pos, axis=1), np.argmin(pos, axis=1))
    k = np.arange(len(f))
    a, b, c = f[k, lone], f[k, (lone + 1) % 3], f[k, (lone + 2) % 3]
    da, db, dc = df[k, lone], df[k, (lone + 1) % 3], df[k, (lone + 2) % 3]
    p = vertices[a] + (da / (da - db))[:, None] * (vertices[b] - vertices[a])
    q = vertices[a] + (da / (da - dc))[:, None] * (vertices[c] - vertices[a])
    return float(np.linalg.norm(p - q, axis=1).sum())


def _ring_at(ring_z, rings, z):
    i = int(np.argmin(np.abs(ring_z - z)))
    if abs(ring_z[i] - z) > 1e-6:
        raise AssertionError(f"no skin ring at z = {z}")
    return rings[i]


def _perimeters(rings):
    return np.linalg.norm(rings - np.roll(rings, -1, axis=1), axis=2).sum(axis=1)


def _landmark_z(F, fr, heel_allowance):
    """z of the measuring landmarks for a foot length (mm)."""
    return {"seat_back": float(heel_allowance), "heel_centre": fr["G"] * F, "instep_bend": fr["bend"] * F,
            "instep": fr["I"] * F, "waist": 0.5 * (fr["I"] + fr["E"]) * F, "lateral_ball": fr["E"] * F,
            "medial_ball": fr["D"] * F}


def measure_skin(verts, faces, ring_z, rings, lz):
    """The last's measurements and landmarks on its skin (see the module docstring)."""
    heel, toe = verts[-2], verts[-1]
    rD, rE = _ring_at(ring_z, rings, lz["medial_ball"]), _ring_at(ring_z, rings, lz["lateral_ball"])
    sign = 1.0 if rD[:, 0].max() - rE[:, 0].max() > rE[:, 0].min() - rD[:, 0].min() else -1.0
    # the medial side is the side where the ball region reaches out at the 1st metatarsal head
    pD = rD[np.argmax(sign * rD[:, 0])]
    pE = rE[np.argmin(sign * rE[:, 0])]
    P1 = np.r_[pD, lz["medial_ball"]]
    P5 = np.r_[pE, lz["lateral_ball"]]
    ball_n = np.cross(P1 - P5, [0.0, 1.0, 0.0])
    ball = _plane_cut_length(verts, faces, P1, ball_n)
    rI = _ring_at(ring_z, rings, lz["instep"])
    instep = float(_perimeters(rI[None])[0])
    T_I = np.r_[rI[np.argmax(rI[:, 1])], lz["instep"]]
    waist = float(_perimeters(_ring_at(ring_z, rings, lz["waist"])[None])[0])
    rB = _ring_at(ring_z, rings, lz["instep_bend"])
    T_B = np.r_[rB[np.argmax(rB[:, 1])], lz["instep_bend"]]
    # bottom centre line: the rings' plantar points
    plantar = np.c_[_plantar_points(rings)[0], ring_z]
    on = ring_z >= lz["seat_back"] - 1e-9
    line = np.vstack([plantar[on], toe[None]])
    S = line[0]
    # along the bottom centre line in side view: a tape from the seat back to the toe
    # tip, unaffected by where the section centres swing to an oblique toe's tip
    # the polyline over the skin's own smooth rings: within 0.3 mm of measure.py's taut
    # tape (lower_tape_length), which the database's stored lasts were not built with
    bottom_length = float(np.linalg.norm(np.diff(line[:, 1:], axis=0), axis=1).sum())
    x_axis = np.array([1.0, 0.0, 0.0])
    long_heel = _plane_cut_length(verts, faces, S, np.cross(x_axis, T_I - S))
    short_heel = _plane_cut_length(verts, faces, S, np.cross(x_axis, T_B - S))
    rG = _ring_at(ring_z, rings, lz["heel_centre"])
    seat = float(rG[:, 1].min())
    return {
        "measurements": {
            "stick_length": float(toe[2] - heel[2]),
            "last_bottom_length": bottom_length,
            "ball_girth": ball, "waist_girth": waist, "instep_girth": instep,
            "long_heel_girth": long_heel, "short_heel_girth": short_heel,
            "ball_width": float(abs(P1[0] - P5[0])),
            "heel_width": float(np.ptp(rG[:, 0])),
            "heel_height": seat, "toe_spring": float(toe[1]),
            "cone_height": float(verts[:, 1].max() - seat),
        },
        "landmarks": {"heel_point": heel, "toe_tip": toe, "seat_back": S, "medial_ball": P1,
                      "lateral_ball": P5, "instep_point": T_I, "instep_bend": T_B},
    }


# ----------------------------------------------------------------------- targets

def _grading_fractions(grading):
    fr = dict(grading["feature_fractions"])
    fr["ball"] = 0.5 * (fr["D"] + fr["E"])
    return fr


def complete_foot(foot, grading, where="foot"):
    """The foot measurements a last needs; missing girths and widths from the grading's
    base-foot proportions (scaled by ball girth, or ball width for widths)."""
    req = ("foot_length", "ball_girth")
    out = {}
    for k in req:
        if foot.get(k) is None:
            raise InputError(where, f"{k} is required")
    base = {k: v["value"] for k, v in grading["base_foot"].items()}
    L = float(foot["foot_length"])
    if not 150 <= L <= 350:
        raise InputError(where, f"foot length {L:g} mm is not an adult foot (150-350 mm)")
    g = float(foot["ball_girth"])
    if not 0.7 * L <= g <= 1.25 * L:
        raise InputError(where, f"ball girth {g:g} mm is implausible for a {L:g} mm foot")
    out["foot_length"], out["ball_girth"] = L, g
    scale_g = g / base["ball_girth"]
    out["ball_width"] = float(foot.get("ball_width") or base["ball_width"] * scale_g)
    if not 0.25 * g <= out["ball_width"] <= 0.5 * g:
        raise InputError(where, f"ball width {out['ball_width']:g} mm is implausible for a ball girth of {g:g} mm")
    out["heel_width"] = float(foot.get("heel_width") or base["heel_width"] * out["ball_width"] / base["ball_width"])
    for k in ("waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth"):
        v = foot.get(k)
        out[k] = float(v) if v is not None else base[k] * scale_g
        if not 0.8 * g <= out[k] <= 1.7 * g:
            raise InputError(where, f"{k.replace('_', ' ')} {out[k]:g} mm is implausible beside a ball girth of {g:g} mm")
    return out


def graded_top_height(shoe_type, foot_length, grading):
    """The cone height: the shoe type's figure is for the base foot; a longer last stands
    taller in proportion (project choice, resources/shoe_types/grading.json)."""
    base = grading["base_foot"]["foot_length"]
    base = base["value"] if isinstance(base, dict) else base
    return shoe_type.top_height * float(foot_length) / float(base)


def last_targets(foot, shoe_type):
    """What the last must measure: foot + the shoe type's allowances (FIELD.md length rule)."""
    ga = shoe_type.girth_allowance
    t = {"toe_allowance": shoe_type.toe_allowance,
         "last_bottom_length": foot["foot_length"] + shoe_type.toe_allowance - shoe_type.heel_allowance,
         "ball_width": foot["ball_width"] + shoe_type.ball_width_allowance}
    for gname in GIRTHS:
        t[f"{gname}_girth"] = foot[f"{gname}_girth"] + ga[gname]
    return t


TARGET_KEYS = ("last_bottom_length", "ball_girth", "waist_girth", "instep_girth",
               "long_heel_girth", "short_heel_girth")


# ----------------------------------------------------------------------- construction

class _Builder:
    """Design + controls -> sections -> skin -> measurements, counted for the report."""

    def __init__(self, design, lz, spacing):
        self.d, self.lz, self.spacing = design, lz, spacing
        self.evaluations = 0

    def profiles(self, c):
        return _Profiles(self.d, c)

    def rings(self, prof):
        zs = _section_z(prof.Zt, self.spacing)
        secs = _sections(prof, zs, count=N_AROUND)
        return zs, np.array(secs)

    def measure(self, c):
        self.evaluations += 1
        prof = self.profiles(c)
        zs, rings = self.rings(prof)
        heel, toe = _end_points(prof)
        v, f, rz, rr = skin(zs, rings, heel, toe, extra_z=list(self.lz.values()))
        return measure_skin(v, f, rz, rr, self.lz)

    def residual(self, c, targets):
        m = self.measure(c)["measurements"]
        return np.array([m[k] - targets[k] for k in TARGET_KEYS])


STEPS = np.array([1.0, 1.0, 1.0, 1.0, 0.02, 0.03, 0.05])
LIMITS = ((150.0, 420.0), (20.0, 120.0), (-15.0, 40.0), (25.0, 160.0), (0.6, 1.5), (0.0, 1.0), (0.6, 1.4))


def _jacobian(builder, c, r, targets):
    J = np.empty((len(r), len(c)))
    for k in range(len(c)):
        e = np.zeros(len(c))
        e[k] = STEPS[k]
        J[:, k] = (builder.residual(c + e, targets) - r) / STEPS[k]
    return J


def _solve(builder, targets, c0, where, max_evals=70):
    """Levenberg-Marquardt on the six targets, in units of the finite-difference steps:
    a forward-difference Jacobian, Broyden updates after good steps, more damping after
    bad ones (some controls act non-linearly).  Seven controls, six targets: the damping
    also keeps every control near its start."""
    lo, hi = np.array(LIMITS).T
    c = c0.copy()
    r = builder.residual(c, targets)
    J = _jacobian(builder, c, r, targets) * STEPS
    mu, fresh, it = 1e-3, True, 0
    while builder.evaluations < max_evals:
        if np.max(np.abs(r)) < TUNE_TOL:
            return c, r, it
        it += 1
        A = J.T @ J
        step = STEPS * np.linalg.solve(A + mu * (np.trace(A) / len(c) + 1e-9) * np.eye(len(c)), -J.T @ r)
        cn = np.clip(c + step, lo, hi)
        rn = builder.residual(cn, targets)
        if rn @ rn < r @ r:
            dc = (cn - c) / STEPS
            J = J + np.outer(rn - r - J @ dc, dc) / (dc @ dc)      # Broyden
            c, r, fresh = cn, rn, False
            mu = max(mu / 4, 1e-6)
        elif not fresh:                 # a stale Jacobian first, then more damping
            J = _jacobian(builder, c, r, targets) * STEPS
            fresh = True
        else:
            mu *= 8
            if mu > 1e4:
                break
    if np.max(np.abs(r)) > 0.5:
        worst = int(np.argmax(np.abs(r)))
        raise InputError(where, f"cannot meet the {TARGET_KEYS[worst].replace('_', ' ')} target "
                                f"{targets[TARGET_KEYS[worst]]:.1f} mm with this shoe type's shape "
                                f"(off by {r[worst]:+.1f} mm)")
    return c, r, it


@dataclass
class StandardLast:
    """Sections (ClosedNurbs with 3D poles at constant z) and metadata (mm)."""
    sections: list
    metadata: dict
    source: str = ""
    timings_s: dict = field(default_factory=dict)

    @property
    def z(self):
        return np.array([float(s.poles[0, 2]) for s in self.sections])

    def to_dict(self, digits=4):
        def rnd(x):
            return np.round(np.asarray(x, float), digits).tolist()
        secs = []
        for s in self.sections:
            d = s.to_dict()
            secs.append({"z": round(float(s.poles[0, 2]), digits), "degree": d["degree"],
                         "periodic": True, "knots": rnd(d["knots"]), "mults": d["mults"],
                         "poles": rnd(d["poles"]), "weights": rnd(d["weights"])})
        return {"format": "lastworkbench-last", "version": 1, "units": "mm",
                "metadata": _round_tree(self.metadata, digits), "sections": secs}

    @classmethod
    def from_dict(cls, doc, source=""):
        secs = []
        for s in doc["sections"]:
            poles = np.asarray(s["poles"], float)
            if poles.shape[1] == 2:
                poles = np.c_[poles, np.full(len(poles), float(s["z"]))]
            secs.append(ClosedNurbs.from_dict({**s, "poles": poles}))
        return cls(secs, doc.get("metadata", {}), source)

    def ends(self):
        lm = self.metadata.get("landmarks", {})
        if "heel_point" in lm and "toe_tip" in lm:
            return np.asarray(lm["heel_point"], float), np.asarray(lm["toe_tip"], float)
        return _estimate_ends(self)

    def rings(self, n_around=N_AROUND):
        """Each section sampled at n points evenly spaced by arc length, from its seam."""
        out = []
        for s in self.sections:
            p = s.sample(4 * n_around)[:, :2]
            out.append(_resample_closed(p, count=n_around))
        return np.array(out)

    def mirrored(self):
        """The other foot's last: x -> -x, sections still counter-clockwise from the plantar point."""
        secs = [_mirror_section(s) for s in self.sections]
        md = _mirror_tree(self.metadata)
        md["side"] = "left" if self.metadata.get("side", "right") == "right" else "right"
        return StandardLast(secs, md, self.source)


def _mirror_section(curve):
    """The section mirrored x -> -x exactly: poles mirrored, parameter reversed (so it stays
    counter-clockwise); the seam stays at the plantar point, whose rule is mirror-symmetric."""
    t = curve.knots
    knots = t[0] + t[-1] - t[::-1]
    poles = curve.poles[::-1] * [-1.0, 1.0, 1.0]
    w = curve.weights[::-1]
    u = t[0] + curve.period * (np.arange(48) + 0.5) / 48
    want = curve.evaluate(t[0] + t[-1] - u) * [-1.0, 1.0, 1.0]
    best = None
    for k in range(len(poles)):          # the periodic pole order's offset after reversal
        c = ClosedNurbs(np.roll(poles, k, axis=0), knots, curve.degree, np.roll(w, k))
        err = np.abs(c.evaluate(u) - want).max()
        if best is None or err < best[0]:
            best = (err, c)
        if err < 1e-9:
            break
    return best[1]


def _round_tree(x, digits):
    if isinstance(x, dict):
        return {k: _round_tree(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_round_tree(v, digits) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (float, np.floating)):
        v = round(float(x), digits)
        return 0.0 if v == 0 else v
    if isinstance(x, np.integer):
        return int(x)
    return x


def _mirror_tree(md):
    out = dict(md)
    if "landmarks" in md:
        out["landmarks"] = {k: [-v[0], v[1], v[2]] for k, v in md["landmarks"].items()}
    return out


def _estimate_ends(last):
    """Heel point and toe tip of a last without landmarks (a scanned one): the heel at
    z = 0 (the frame's origin) behind the first section's centre; the toe where the
    section area extrapolates to zero (a rounded end: area ~ distance to the tip), on
    the bottom centre line extrapolated (a last's tip lies on its feather edge)."""
    z = last.z
    rings = last.rings(64)
    x, y = rings[..., 0], rings[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, 1) - np.roll(x, -1, 1) * y, axis=1))
    cen = rings.mean(axis=1)
    heel_z = min(0.0, z[0] - 0.5 * (z[1] - z[0]))
    k = min(3, len(z) - 1)
    slope = (area[-1] - area[-1 - k]) / (z[-1] - z[-1 - k])
    toe_z = z[-1] + (area[-1] / -slope if slope < 0 else 0.5 * (z[1] - z[0]))
    toe_z = min(toe_z, z[-1] + 3 * (z[1] - z[0]))
    p = _plantar_points(rings[-2:])[0]
    toe_xy = p[1] + (p[1] - p[0]) * (toe_z - z[-1]) / (z[-1] - z[-2])
    return np.r_[cen[0], heel_z], np.r_[toe_xy, toe_z]


def last_skin(last, n_around=N_AROUND, dz=SKIN_DZ, extra_z=()):
    heel, toe = last.ends()
    return skin(last.z, last.rings(n_around), heel, toe, dz, extra_z)


def last_mesh(last, n_around=180, dz=SKIN_DZ):
    """Watertight triangulation (vertices, faces) of a last, outward normals: the
    sections sampled evenly, skinned along z, the ends closed on the heel point and the
    toe tip."""
    v, f, _, _ = last_skin(last, n_around, dz)
    return v, f


def measure_last(last, foot_length=None, fractions=None, heel_allowance=None):
    """Measurements and landmarks of a last on its own geometry; the landmark planes come
    from the foot length it is made for (metadata size) and the feature fractions."""
    md = last.metadata
    F = foot_length or md.get("foot", {}).get("foot_length")
    fr = fractions or md.get("feature_fractions")
    ha = heel_allowance if heel_allowance is not None else md.get("heel_allowance")
    if F is None or fr is None or ha is None:
        raise InputError(last.source or "last", "needs the foot length, feature fractions and heel "
                                                "allowance to place its measuring planes")
    lz = _landmark_z(F, fr, ha)
    v, f, rz, rr = last_skin(last, extra_z=list(lz.values()))
    return measure_skin(v, f, rz, rr, lz)


def construct_last(foot, shoe_type, grading, size=None, width=None, side="right",
                   spacing=3.0, tolerance=0.02, where=None):
    """Build a StandardLast for a foot.

    foot: measurements in mm (foot_length and ball_girth required; ball_width, heel_width
    and the other girths from the grading's base-foot proportions when missing);
    shoe_type: a ShoeType (allowances and style); grading: load_grading()'s rules (base
    foot, feature fractions, cone grading); size / width: labels for the metadata.
    Sections every `spacing` mm, fitted to `tolerance` mm.  Every metadata measurement
    is measured on the fitted sections (measure_last)."""
    t0 = time.perf_counter()
    where = where or f"{shoe_type.name} last"
    if side not in ("right", "left"):
        raise InputError(where, f"side must be 'right' or 'left', not {side!r}")
    if not 1.0 <= spacing <= 10.0:
        raise InputError(where, f"section spacing {spacing:g} mm is outside 1-10 mm")
    foot = complete_foot(foot, grading, where)
    targets = last_targets(foot, shoe_type)
    fr = _grading_fractions(grading)
    F = foot["foot_length"]
    design = _Design(F=F, fr=fr, heel_allowance=shoe_type.heel_allowance,
                     heel_height=shoe_type.heel_height, toe_spring=shoe_type.toe_spring,
                     top_height=graded_top_height(shoe_type, F, grading), ball_width=targets["ball_width"],
                     heel_width0=foot["heel_width"] - 2.0, style=shoe_type.style)
    lz = _landmark_z(F, fr, shoe_type.heel_allowance)
    b = _Builder(design, lz, spacing)
    c, r, iters = _solve(b, targets, _controls0(design, targets), where)
    t1 = time.perf_counter()
    prof = _Profiles(design, c)
    zs = _section_z(prof.Zt, spacing)
    dense = _sections(prof, zs, spacing=FIT_SPACING, side=side)
    secs, dev = [], 0.0
    for z, pts in zip(zs, dense):
        curve, d = fit_storable_section(pts, tolerance, where=f"{where}: section z={z:.1f} mm")
        dev = max(dev, d)
        secs.append(ClosedNurbs(np.c_[curve.poles, np.full(len(curve.poles), z)], curve.knots, curve.degree))
    t2 = time.perf_counter()
    heel, toe = _end_points(prof, side)
    md = {
        "shoe_type": shoe_type.name, "side": side,
        "size_system": grading.get("size_system", "mondopoint"),
        "size": size if size is not None else F, "width": width,
        "section_spacing": spacing, "tolerance": tolerance, "max_deviation": dev,
        "foot": foot, "feature_fractions": {k: v for k, v in fr.items()},
        "toe_allowance": shoe_type.toe_allowance, "heel_allowance": shoe_type.heel_allowance,
        "girth_allowance": dict(shoe_type.girth_allowance),
        "ball_width_allowance": shoe_type.ball_width_allowance,
        "targets": {**{k: v for k, v in targets.items() if k != "toe_allowance"},
                    "heel_height": shoe_type.heel_height, "toe_spring": shoe_type.toe_spring,
                    "cone_height": design.top_height},
        "landmarks": {"heel_point": heel, "toe_tip": toe},
    }
    last = StandardLast(secs, md, where)
    m = measure_last(last)
    md.update(m["measurements"])
    md["landmarks"] = m["landmarks"]
    md["style"] = {"toe_shape": shoe_type.style["toe_shape"]}
    md["construction"] = {"toe_tip_z": c[0], "ball_height": c[1], "waist_sag": WAIST_SAG * c[2],
                          "waist_pinch": WAIST_PINCH * c[2], "instep_height": c[3],
                          "heel_width_scale": c[4], "instep_bend_rise": c[5], "midfoot_fullness": c[6],
                          "iterations": iters, "evaluations": b.evaluations}
    last.timings_s = {"tune": t1 - t0, "fit": t2 - t1, "measure": time.perf_counter() - t2}
    return last
