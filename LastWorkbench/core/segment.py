"""Feature segmentation of a foot (paper 3.2): the planes O', A, B, C, D, E, F, G, H, I.

Every plane is perpendicular to the long axis (canonical Z) and comes with the point it
was found from.  The foot is in the canonical frame (frame.py): heel point at the origin
on the ground y = 0, +Z heel to toe, +X = Y x Z, which is the wearer's left seen from
above, so a right foot has its medial side at +X (as synthetic_foot.medial_sign).

Footprint outline: the plan view of the foot below the malleoli (y < 0.12 x foot length,
the height synthetic_foot takes the heel width below): for every cut perpendicular to Z
(every 0.5 mm) its most medial and most lateral x, each from a quadratic surface fitted
to the section points around the cut's extreme (a single extreme point carries the scan
noise in full, and the ball's maxima are flat: 0.3 mm over 10 mm), and its lowest point.

How each plane is found (fractions of the foot length L from I; the priors are the
Chinese last-design ratios of docs/FIELD.md, used as search windows and sanity bounds):
  I  heel point: the rearmost point of the foot.
  A  toe tip: the foremost point (foot length = zA - zI).
  E  5th MTP joint, lateral ball point: the lateral maximum of the outline in 55-72 %
     (prior 63.5 %).
  D  1st MTP joint, medial ball point: the medial maximum in 64-82 % in front of E
     (prior 72.5 %).  Which side carries it tells left from right: the 1st metatarsal
     head stands further forward than the 5th (the toe tip, on the hallux side, is the
     second opinion).
  C  little-toe prominence: the lateral maximum of the toes in 72-88 % that stands out of
     the hollow behind it (prior 78 %).
  B  hallux prominence: the medial maximum of the big toe in 82-97 % that stands out of
     the hollow between it and the ball (prior 90 %).
     A hallux valgus turns the big toe out so far that its side never bulges: the outline
     then has no maximum (nor any other mark) there, and B (or C) keeps its prior place
     between the ball point and the toe tip, 0.636 of the way from D to A (method says so).
  H  start of the heel part: where the heel's plantar curve meets the ground, from a conic
     fitted to the side profile of the sole behind the heel print.
  G  heel centre, F waist: the conventional positions 18 % and 41 % of L (method
     "convention").  The outline does not mark them: the plan width of a foot rises
     steadily from heel to ball, the narrowest part of a contact print is set by the arch
     (which a scanner standing below does not see), and the narrowest girth follows the
     scan's top cut (on the synthetic foot it lies 2.5 mm behind F wherever F is put).
  O' toe end of the last: A plus the toe allowance, only when one is given.
The maxima are located by fitting a peak with its own curvature on each side (a ball
widens slowly from the waist and turns in quickly at the toes), so the asymmetry does not
bias the position.  They are taken across the canonical Z: a degree of yaw in the frame
moves a flat maximum along the outline by 1-3 mm, which is the main error left.

A foot whose outline cannot carry this (toe or heel cut off, a large hole, no sole under
the heel, no ball maxima) raises InputError saying what is wrong.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import least_squares
from scipy.signal import find_peaks

from .errors import InputError
from .plane_cut import boundary_edges, parallel_crossings, slab_members

__all__ = ["PLANE_ORDER", "PLANE_NAMES", "PRIOR", "FeaturePlane", "Outline", "Segmentation",
           "plan_outline", "segment_foot", "segment_scan", "segment_last", "last_ball_points",
           "medial_sign"]

PLANE_ORDER = ("I", "H", "G", "F", "E", "D", "C", "B", "A", "O'")
PLANE_NAMES = {
    "O'": "toe end of the last", "A": "toe tip", "B": "hallux prominence",
    "C": "little-toe prominence", "D": "1st MTP joint (medial ball point)",
    "E": "5th MTP joint (lateral ball point)", "F": "waist", "G": "heel centre",
    "H": "start of the heel part", "I": "heel point",
}
STEP = 0.5                  # mm between outline cuts
SOLE_HEIGHT = 0.12          # outline below this fraction of L: under the malleoli
# docs/FIELD.md (Chinese last-design texts): priors, fractions of foot length from I
PRIOR = {"G": 0.18, "F": 0.41, "E": 0.635, "D": 0.725, "C": 0.78, "B": 0.90, "A": 1.0}
WINDOW = {"E": (0.55, 0.72), "D": (0.64, 0.82), "C": (0.72, 0.88), "B": (0.82, 0.97),
          "H": (0.02, 0.18)}
# sanity bounds (fractions of L); wider than the windows only where a fit can move
BOUNDS = {"H": (0.02, 0.18), "E": (0.55, 0.72), "D": (0.64, 0.82), "C": (0.72, 0.88),
          "B": (0.82, 0.97)}
# peak fit half-windows behind / in front of the maximum, fractions of L
PEAK_BEHIND, PEAK_FRONT = 0.04, 0.023
TOE_PROMINENCE = 0.25      # mm a toe's maximum must stand out of the hollow behind it
END_WIDTH = {"toe": 0.5, "heel": 0.4}   # an end wider than this x ball width is cut off
                                         # (a whole one: 0.3 and 0.25 on the synthetic foot)
END_DEPTH = 0.01            # ... measured this fraction of L inside the end
HOLE_AREA = 0.2             # a hole larger than this fraction of the footprint
HOLE_LENGTH = 0.45          # ... or longer than this fraction of L is too much damage


def medial_sign(side):
    """+1 if the medial side of a `side` foot is at +x in the canonical frame, else -1."""
    return 1.0 if side == "right" else -1.0


@dataclass
class FeaturePlane:
    name: str
    z: float                   # mm along the long axis
    point: np.ndarray          # (3,) the point the plane was found from, canonical mm
    method: str                # how: "outline maximum", "convention 41 % of L", ...

    def to_dict(self):
        return {"name": self.name, "meaning": PLANE_NAMES[self.name], "z": float(self.z),
                "point": [float(c) for c in self.point], "method": self.method}


@dataclass
class Outline:
    """Plan-view outline of the sole region, one entry per cut perpendicular to Z."""
    z: np.ndarray
    xmax: np.ndarray           # most +X point's x (nan where the cut found nothing)
    xmax_point: np.ndarray     # (K, 3)
    xmin: np.ndarray
    xmin_point: np.ndarray
    ybottom: np.ndarray        # lowest y of the whole cut (the sole's side profile)
    bottom_point: np.ndarray

    @property
    def width(self):
        return self.xmax - self.xmin

    def medial(self, side):
        """Medial distance from x = 0 along z (and the points) for a `side` foot."""
        return (self.xmax, self.xmax_point) if side == "right" else (-self.xmin, self.xmin_point)

    def lateral(self, side):
        return (-self.xmin, self.xmin_point) if side == "right" else (self.xmax, self.xmax_point)


@dataclass
class Segmentation:
    side: str                          # "right" | "left"
    planes: dict                       # name -> FeaturePlane
    foot_length: float
    outline: Outline = field(repr=False, default=None)
    notes: list = field(default_factory=list)
    frame_matrix: np.ndarray = None    # scan -> canonical, when it came from a scan
    timings_s: dict = field(default_factory=dict)
    vertices: np.ndarray = field(repr=False, default=None)   # the canonical surface it was
    faces: np.ndarray = field(repr=False, default=None)      # found on (faces None: a cloud)

    def z(self, name):
        return self.planes[name].z

    def point(self, name):
        return self.planes[name].point

    def segments(self):
        """The slabs between consecutive planes, heel to toe: [(rear, front, z0, z1)]."""
        names = [n for n in PLANE_ORDER if n in self.planes]
        return [(a, b, self.z(a), self.z(b)) for a, b in zip(names, names[1:])]

    def to_dict(self):
        return {"units": "mm", "side": self.side, "foot_length": float(self.foot_length),
                "planes": {n: self.planes[n].to_dict() for n in PLANE_ORDER if n in self.planes},
                "notes": list(self.notes),
                **({"scan_to_canonical": self.frame_matrix.tolist()}
                   if self.frame_matrix is not None else {})}


# ----------------------------------------------------------------------- outline

def _group_extreme(group, value, n):
    """Index of the largest value in each group 0..n-1 (-1 for an empty group)."""
    out = np.full(n, -1, np.int64)
    if len(group) == 0:
        return out
    order = np.lexsort((-value, group))
    g = group[order]
    first = np.r_[True, g[1:] != g[:-1]]
    out[g[first]] = order[first]
    return out


def _refine_surface(pts, best, sign, zs):
    """Outline x at each cut from a quadratic surface x(y, z) through the section points
    within 5 mm of the cut's extreme point (mesh crossings of neighbouring cuts, or the
    points of a cloud slab): the extreme point alone carries the scan noise in full, and
    the outline's maxima are too flat to locate from it.  Returns (x (n,), points (n, 3)
    at the cuts' z)."""
    from scipy.spatial import cKDTree
    n = len(zs)
    out = np.full(n, np.nan)
    outp = np.full((n, 3), np.nan)
    ok = np.flatnonzero(best >= 0)
    if not len(ok):
        return out, outp
    x = sign * pts[:, 0]
    tree = cKDTree(pts[:, 1:])
    for k, nb in zip(ok, tree.query_ball_point(pts[best[ok], 1:], 5.0)):
        i = best[k]
        nb = np.asarray(nb)
        nb = nb[x[nb] > x[i] - 3.0]
        outp[k] = [pts[i, 0], pts[i, 1], zs[k]]
        out[k] = x[i]
        if len(nb) < 10:
            continue
        dy, dz = pts[nb, 1] - pts[i, 1], pts[nb, 2] - pts[i, 2]
        A = np.c_[np.ones_like(dy), dy, dz, dy * dy, dy * dz, dz * dz]
        c, *_ = np.linalg.lstsq(A, x[nb], rcond=None)
        t = zs[k] - pts[i, 2]
        # the maximum over y of the fitted surface at the slab centre
        if c[3] >= 0:
            continue
        yv = -(c[1] + c[4] * t) / (2 * c[3])
        if abs(yv) > 5.0:
            continue
        out[k] = c[0] + c[1] * yv + c[2] * t + c[3] * yv * yv + c[4] * yv * t + c[5] * t * t
        outp[k] = [sign * out[k], pts[i, 1] + yv, zs[k]]
    return sign * out, outp


def _slab_half(v, zs, sole):
    """Half-thickness of the slabs that stand in for cuts of a point cloud.

    A light-section scan comes as stacked profiles, tilted a little against the canonical
    Z, so a thin slab can miss a profile's sides and report an inner point as the
    outline.  Thicker slabs only widen the outline, and stop doing so once every slab
    holds the sides: the thinnest slab within 0.3 mm of the widest mean width is used
    (each slab's extreme keeps its own z, so the thickness does not move the features)."""
    z0, z1 = np.percentile(v[:, 2], [10, 90])
    mid = zs[(zs > z0) & (zs < z1)]
    low = v[v[:, 1] < sole]
    widths = {}
    for half in (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0):
        g, i = slab_members(low, mid, half)
        if len(g) == 0:
            widths[half] = 0.0
            continue
        hi = np.full(len(mid), -np.inf)
        lo = np.full(len(mid), np.inf)
        np.maximum.at(hi, g, low[i, 0])
        np.minimum.at(lo, g, low[i, 0])
        w = hi - lo
        widths[half] = float(np.mean(np.where(np.isfinite(w), w, 0.0)))
    top = max(widths.values())
    return min(h for h, w in widths.items() if w >= top - 0.3)


def plan_outline(vertices, faces=None, step=STEP, sole_height=None):
    """Footprint outline of a canonical foot (mesh cuts, or thin slabs of a point cloud)."""
    v = np.asarray(vertices, float)
    z0, z1 = v[:, 2].min(), v[:, 2].max()
    L = z1 - z0
    zs = np.arange(z0 + 0.5 * step, z1, step)
    h = SOLE_HEIGHT * L if sole_height is None else sole_height
    if faces is not None and len(faces):
        group, pts = parallel_crossings(v, faces, zs)
    else:
        group, idx = slab_members(v, zs, _slab_half(v, zs, h))
        pts = v[idx]
    n = len(zs)
    low = pts[:, 1] < h
    gl, pl = group[low], pts[low]
    imax = _group_extreme(gl, pl[:, 0], n)
    imin = _group_extreme(gl, -pl[:, 0], n)
    ibot = _group_extreme(group, -pts[:, 1], n)
    bottom = np.where((ibot >= 0)[:, None], pts[np.maximum(ibot, 0)], np.nan)
    xmax, pmax = _refine_surface(pl, imax, 1.0, zs)
    xmin, pmin = _refine_surface(pl, imin, -1.0, zs)
    return Outline(zs, xmax, pmax, xmin, pmin, bottom[:, 1], bottom)


# ----------------------------------------------------------------------- features

def _peak_fit(z, y, z_guess, behind, front, span):
    """Position of a maximum with its own curvature on each side (least squares over a
    grid of positions): (z0, height, curvature behind, curvature in front, rms)."""
    best = None
    ok = np.isfinite(y)
    z, y = z[ok], y[ok]
    for z0 in np.arange(z_guess - span, z_guess + span + 1e-9, 0.05):
        d = z - z0
        s = (d > -behind) & (d < front)
        if s.sum() < 6:
            continue
        d, yy = d[s], y[s]
        A = np.c_[np.ones_like(d), np.where(d < 0, d * d, 0.0), np.where(d >= 0, d * d, 0.0)]
        c, *_ = np.linalg.lstsq(A, yy, rcond=None)
        r = float(np.sqrt(np.mean((A @ c - yy) ** 2)))
        if best is None or r < best[4]:
            best = (float(z0), float(c[0]), float(c[1]), float(c[2]), r)
    return best


def _own_z(ol, pts):
    """z of each outline point: its cut's, or (a cloud slab where the surface fit failed)
    the extreme point's own."""
    z = pts[:, 2].copy()
    bad = ~np.isfinite(z)
    z[bad] = ol.z[bad]
    return z


def _window(z, lo, hi):
    return (z >= lo) & (z <= hi)


def _smooth(y, sigma_mm, step):
    ok = np.isfinite(y)
    f = np.interp(np.arange(len(y)), np.flatnonzero(ok), y[ok]) if ok.any() else y
    return gaussian_filter1d(f, sigma_mm / step, mode="nearest")


def _outline_max(ol, y, pts, lo, hi, L, after=None):
    """An interior maximum of an outline side inside [lo, hi] (mm), refined by the peak
    fit; None if the side has no maximum there (it rises or falls throughout)."""
    ys = _smooth(y, 1.5, ol.z[1] - ol.z[0])
    w = _window(ol.z, lo, hi)
    if after is not None:
        w &= ol.z > after
    idx = np.flatnonzero(w)
    if len(idx) < 5:
        return None
    i = idx[np.argmax(ys[idx])]
    if i <= idx[0] + 2 or i >= idx[-1] - 2:
        return None
    fit = _peak_fit(_own_z(ol, pts), y, ol.z[i], PEAK_BEHIND * L, PEAK_FRONT * L, span=0.015 * L)
    z0 = fit[0] if fit is not None else ol.z[i]
    if not (lo <= z0 <= hi):
        z0 = ol.z[i]
    return z0


def _point_at(ol, pts, z0):
    k = int(np.clip(np.round((z0 - ol.z[0]) / (ol.z[1] - ol.z[0])), 0, len(ol.z) - 1))
    return np.array([pts[k, 0], pts[k, 1], z0])


def _side(ol, zI, L, toe_tip, where):
    """'right' or 'left' from the ball: the 1st metatarsal head stands in front of the
    5th.  The toe tip (on the hallux side) is the second opinion."""
    lo, hi = zI + 0.55 * L, zI + 0.82 * L
    w = _window(ol.z, lo, hi)
    step = ol.z[1] - ol.z[0]
    zp = ol.z[w][np.nanargmax(_smooth(ol.xmax, 3.0, step)[w])]
    zm = ol.z[w][np.nanargmax(_smooth(-ol.xmin, 3.0, step)[w])]
    ball = 0.5 * (zp + zm)
    k = int(np.argmin(np.abs(ol.z - ball)))
    mid = 0.5 * (ol.xmax[k] + ol.xmin[k])
    toe_vote = np.sign(toe_tip[0] - mid) if abs(toe_tip[0] - mid) > 0.03 * L else 0.0
    ball_vote = np.sign(zp - zm) if abs(zp - zm) > 0.02 * L else 0.0
    vote = ball_vote or toe_vote
    notes = []
    if ball_vote and toe_vote and ball_vote != toe_vote:
        notes.append("left/right: the ball and the toe tip disagree; the ball decides")
    if not vote:
        raise InputError(where, "cannot tell a left from a right foot: the medial and lateral "
                                 f"ball points are level (z = {zp:.0f} and {zm:.0f} mm) and the toe "
                                 "tip is central")
    return ("right" if vote > 0 else "left"), notes


def _heel_contact(ol, zI, L, where):
    """Plane H: z where the heel's plantar curve meets the ground, and the ground level.

    The side profile of the sole behind the heel print is fitted by a conic with a
    horizontal tangent at the ground, z = zH - sqrt(p h + q h^2) (h = height above the
    print): exact for an elliptic heel, and insensitive to where the noisy contact starts."""
    zb, yb = _own_z(ol, ol.bottom_point), ol.ybottom
    print_zone = _window(zb, zI + 0.06 * L, zI + 0.22 * L) & np.isfinite(yb)
    if print_zone.sum() < 10:
        raise InputError(where, "the sole under the heel is missing: no plantar profile")
    ground = float(np.percentile(yb[print_zone], 10))
    if ground > 2.0:
        raise InputError(where, f"the heel does not reach the ground plane (its sole is "
                                f"{ground:.1f} mm above it): the plantar surface under the heel "
                                "is missing")
    hh = yb - ground
    rear = zb < zI + 0.25 * L
    touch = np.flatnonzero(rear & (hh < 0.4))
    if len(touch) == 0:
        raise InputError(where, "the heel never touches the ground plane")
    z_touch = zb[touch[0]]
    sel = (zb < z_touch) & (hh > 0.4) & (hh < 0.06 * L) & np.isfinite(hh)
    if sel.sum() < 6:
        return z_touch, ground, "first ground contact"
    z, h = zb[sel], hh[sel]
    s0 = np.polyfit(np.sqrt(h), z, 1)             # z ~ zH - sqrt(p) sqrt(h)

    def res(q):
        return z - (q[0] - np.sqrt(np.maximum(q[1] * h + q[2] * h * h, 1e-12)))

    r = least_squares(res, [s0[1], max(s0[0] ** 2, 1.0), 0.0])
    zH = float(r.x[0])
    if not (zI < zH < z_touch + 0.05 * L):
        return z_touch, ground, "first ground contact"
    return zH, ground, "heel curve meets the ground (conic fit)"


# ----------------------------------------------------------------------- damage

def _boundary_loops(faces, n_vertices):
    """Boundary edge loops (vertex index arrays), tolerant of non-manifold spots."""
    bnd = boundary_edges(faces, n_vertices)
    if len(bnd) == 0:
        return []
    nxt = {}
    for a, b in bnd.tolist():
        nxt.setdefault(a, b)
    loops, seen = [], set()
    for s in list(nxt):
        if s in seen:
            continue
        loop, v = [], s
        while v is not None and v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt.get(v)
        if len(loop) >= 3:
            loops.append(np.array(loop))
    return loops


def _check_damage(v, faces, ol, zI, zA, L, where):
    """Refuse feet whose outline is too damaged to segment; return notes on the rest."""
    notes = []
    k_ball = _window(ol.z, zI + 0.55 * L, zI + 0.82 * L)
    ball_w = float(np.nanmax(ol.width[k_ball])) if k_ball.any() else np.nan
    if not np.isfinite(ball_w) or ball_w < 0.2 * L:
        raise InputError(where, "no forefoot outline between 55 % and 82 % of the length")
    for end, zc, label in (("toe", zA - END_DEPTH * L, "toe end"), ("heel", zI + END_DEPTH * L, "heel end")):
        fin = np.flatnonzero(np.isfinite(ol.width))
        k = fin[int(np.argmin(np.abs(ol.z[fin] - zc)))]
        w = ol.width[k]
        if w > END_WIDTH[end] * ball_w:
            raise InputError(where, f"the {label} is cut off: the outline is {w:.0f} mm wide "
                                    f"{END_DEPTH * L:.1f} mm from the end ({w / ball_w:.0%} of the "
                                    f"ball width); a whole {end} tapers")
    ratio = ball_w / L
    if not 0.25 <= ratio <= 0.55:
        raise InputError(where, f"ball width {ball_w:.0f} mm is {ratio:.0%} of the length "
                                f"{L:.0f} mm (a foot's is about 30-48 %): truncated, or not a foot")
    if faces is None or not len(faces):
        return notes
    loops = _boundary_loops(faces, len(v))
    if not loops:
        return notes
    # an open end: boundary at the toe end, or low down at the heel end (the open top at
    # the ankle may reach back over the heel point, high up)
    bv = np.unique(np.concatenate(loops))
    if np.any(v[bv, 2] > zA - 0.02 * L):
        raise InputError(where, "the scan is open at the toe end: the toe is cut off")
    if np.any((v[bv, 2] < zI + 0.02 * L) & (v[bv, 1] < 0.25 * L)):
        raise InputError(where, "the scan is open at the heel end: the heel is cut off")
    top = int(np.argmax([v[lp, 1].mean() for lp in loops]))
    # footprint area from the outline
    ok = np.isfinite(ol.width)
    area = float(np.sum(ol.width[ok]) * (ol.z[1] - ol.z[0]))
    for i, lp in enumerate(loops):
        p = v[lp]
        if i == top and p[:, 1].mean() > 0.3 * L:
            continue                                     # the open top at the ankle
        zc, xc = p[:, 2], p[:, 0]
        a = 0.5 * abs(np.sum(zc * np.roll(xc, -1) - np.roll(zc, -1) * xc))
        length = float(np.ptp(zc))
        if a > HOLE_AREA * area or length > HOLE_LENGTH * L:
            raise InputError(where, f"a hole of {length:.0f} x {np.ptp(xc):.0f} mm ({a / area:.0%} of "
                                    f"the footprint, z = {zc.min():.0f}-{zc.max():.0f} mm): too much "
                                    "of the foot is missing to find its feature points")
        if length > 0.05 * L:
            notes.append(f"hole of {length:.0f} x {np.ptp(xc):.0f} mm at z = {zc.min():.0f}-"
                         f"{zc.max():.0f} mm bridged")
    return notes


# ----------------------------------------------------------------------- main

def segment_foot(vertices, faces=None, toe_allowance=None, where="foot"):
    """Feature planes of a foot in the canonical frame (a mesh, or a point cloud)."""
    t0 = time.perf_counter()
    if toe_allowance is not None and not 0 <= toe_allowance <= 80:
        raise InputError("toe allowance", f"{toe_allowance} mm is outside 0-80 mm")
    v = np.asarray(vertices, float)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 100:
        raise InputError(where, "need at least 100 3D points")
    f = None if faces is None or not len(faces) else np.asarray(faces, np.int64)
    if f is not None:                   # vertices no face uses are not part of the surface
        used = np.unique(f)
        v, f = v[used], np.searchsorted(used, f)
    iI, iA = int(np.argmin(v[:, 2])), int(np.argmax(v[:, 2]))
    zI, zA = float(v[iI, 2]), float(v[iA, 2])
    L = zA - zI
    if not 100 <= L <= 400:
        raise InputError(where, f"foot length {L:.0f} mm along Z is not a foot (100-400 mm); "
                                "is it in the canonical frame?")
    ol = plan_outline(v, f)
    t1 = time.perf_counter()
    notes = _check_damage(v, f, ol, zI, zA, L, where)
    side, side_notes = _side(ol, zI, L, v[iA], where)
    notes += side_notes
    med, med_pts = ol.medial(side)
    lat, lat_pts = ol.lateral(side)
    planes = {"I": FeaturePlane("I", zI, v[iI].copy(), "rearmost point"),
              "A": FeaturePlane("A", zA, v[iA].copy(), "foremost point")}

    def frac(name):
        a, b = WINDOW[name]
        return zI + a * L, zI + b * L

    zE = _outline_max(ol, lat, lat_pts, *frac("E"), L)
    if zE is None:
        raise InputError(where, "no lateral maximum of the outline between 55 % and 72 % of the "
                                "length (the 5th metatarsal head): is the outline damaged there?")
    planes["E"] = FeaturePlane("E", zE, _point_at(ol, lat_pts, zE), "lateral outline maximum")
    zD = _outline_max(ol, med, med_pts, *frac("D"), L, after=zE)
    if zD is None:
        raise InputError(where, "no medial maximum of the outline between 64 % and 82 % of the "
                                "length (the 1st metatarsal head): is the outline damaged there?")
    planes["D"] = FeaturePlane("D", zD, _point_at(ol, med_pts, zD), "medial outline maximum")

    # toes: a maximum in front of the hollow behind them
    for name, ball, y, pts in (("C", "E", lat, lat_pts), ("B", "D", med, med_pts)):
        z_ball = planes[ball].z
        z0 = _toe_prominence(ol, y, pts, z_ball + 0.02 * L, *frac(name), L)
        how = "outline maximum in front of the hollow"
        if z0 is None:
            # no bulge (a hallux valgus turns the big toe out so its side never stands
            # out): keep the prior's place between the ball point and the toe tip
            r = (PRIOR[name] - PRIOR[ball]) / (1.0 - PRIOR[ball])
            z0 = z_ball + r * (zA - z_ball)
            how = f"no outline maximum: prior place {r:.3f} of the way from {ball} to A"
        planes[name] = FeaturePlane(name, z0, _point_at(ol, pts, z0), how)

    zH, ground, how = _heel_contact(ol, zI, L, where)
    planes["H"] = FeaturePlane("H", zH, _bottom_at(ol, zH, ground), how)
    zG = zI + PRIOR["G"] * L
    planes["G"] = FeaturePlane("G", zG, _bottom_at(ol, zG, ground), "convention 18 % of L")
    zF = zI + PRIOR["F"] * L
    planes["F"] = FeaturePlane("F", zF, _point_at(ol, med_pts, zF), "convention 41 % of L")
    if toe_allowance is not None:
        pa = v[iA].copy()
        pa[2] += toe_allowance
        planes["O'"] = FeaturePlane("O'", zA + toe_allowance, pa, f"toe tip + {toe_allowance:g} mm allowance")
    _check_order(planes, zI, L, where)
    t2 = time.perf_counter()
    return Segmentation(side, planes, L, ol, notes, None, {"outline": t1 - t0, "features": t2 - t1},
                        v, f)


def _bottom_at(ol, z0, ground):
    k = int(np.argmin(np.abs(ol.z - z0)))
    x = 0.5 * (ol.xmax[k] + ol.xmin[k])
    return np.array([x, ground, z0])


def _toe_prominence(ol, y, pts, z_ball, lo, hi, L):
    """Prominence of a toe on one side: a maximum of the outline in [lo, hi] that stands
    out of the hollow between it and the ball, or None if there is none."""
    step = ol.z[1] - ol.z[0]
    ys = _smooth(y, 1.5, step)
    w = np.flatnonzero(_window(ol.z, z_ball, hi + 0.01 * L))
    if len(w) > 10:
        peaks, props = find_peaks(ys[w], prominence=TOE_PROMINENCE)
        zp = ol.z[w][peaks]
        keep = (zp >= lo) & (zp <= hi)
        if keep.any():
            k = int(np.argmax(props["prominences"][keep]))
            i = w[peaks[keep][k]]
            fit = _peak_fit(_own_z(ol, pts), y, ol.z[i], PEAK_BEHIND * L, PEAK_FRONT * L,
                            span=0.015 * L)
            z0 = fit[0] if fit is not None and lo <= fit[0] <= hi else float(ol.z[i])
            return z0
    return None


def _check_order(planes, zI, L, where):
    for name, (a, b) in BOUNDS.items():
        f = (planes[name].z - zI) / L
        if not a - 1e-9 <= f <= b + 1e-9:
            raise InputError(where, f"plane {name} ({PLANE_NAMES[name]}) found at {f:.1%} of the "
                                    f"length, outside the plausible {a:.0%}-{b:.0%}: the outline "
                                    "does not look like a foot there")
    names = [n for n in PLANE_ORDER if n in planes]
    for a, b in zip(names, names[1:]):
        if planes[a].z >= planes[b].z:
            raise InputError(where, f"planes out of order: {a} ({PLANE_NAMES[a]}) at "
                                    f"z = {planes[a].z:.1f} mm is not behind {b} ({PLANE_NAMES[b]}) "
                                    f"at {planes[b].z:.1f} mm")


def segment_scan(scan, toe_allowance=None, units=None):
    """Segment a Scan (any pose, any units): prepare_scan, then segment_foot."""
    from .scanfit import prepare_scan
    t0 = time.perf_counter()
    pts, matrix, _, notes = prepare_scan(scan, units)
    t1 = time.perf_counter()
    seg = segment_foot(pts, scan.faces if scan.is_mesh else None, toe_allowance, scan.source)
    seg.frame_matrix = matrix
    seg.notes = notes + seg.notes
    seg.timings_s = {"frame": t1 - t0, **seg.timings_s}
    return seg


# windows for a last's ball points, fractions of its stick length: a last is longer
# than its foot by the toe allowance (docs/FIELD.md: 6.5-8 % of the foot length and more)
LAST_WINDOW = {"E": (0.48, 0.70), "D": (0.56, 0.78)}


def last_ball_points(vertices, faces=None, side=None, where="last"):
    """The 1st and 5th MTP points of a last: medial and lateral maxima of its plan
    outline (the whole last: it has no malleoli).  Returns (D, E, side, notes)."""
    v = np.asarray(vertices, float)
    zI, zT = v[:, 2].min(), v[:, 2].max()
    S = zT - zI
    ol = plan_outline(v, faces, sole_height=np.inf)
    notes = []
    if side is None:
        side, notes = _side(ol, zI, S, v[int(np.argmax(v[:, 2]))], where)
    elif side not in ("right", "left"):
        raise InputError(where, f"side must be 'right' or 'left', not {side!r}")
    med, med_pts = ol.medial(side)
    lat, lat_pts = ol.lateral(side)
    (e0, e1), (d0, d1) = LAST_WINDOW["E"], LAST_WINDOW["D"]
    zE = _outline_max(ol, lat, lat_pts, zI + e0 * S, zI + e1 * S, S)
    if zE is None:
        raise InputError(where, f"no lateral maximum of the outline between {e0:.0%} and "
                                f"{e1:.0%} of the stick length (the 5th MTP point)")
    zD = _outline_max(ol, med, med_pts, zI + d0 * S, zI + d1 * S, S, after=zE)
    if zD is None:
        raise InputError(where, f"no medial maximum of the outline between {d0:.0%} and "
                                f"{d1:.0%} of the stick length (the 1st MTP point)")
    return _point_at(ol, med_pts, zD), _point_at(ol, lat_pts, zE), side, notes


def segment_last(vertices, faces=None, side=None, foot_length=None, where="last"):
    """The planes a last carries: I (heel point), E and D (its ball points), O' (its toe
    end) and, given the foot length it is made for, G and F at their conventional places
    (a last has no toes, so A, B, C are the foot's)."""
    v = np.asarray(vertices, float)
    if faces is not None and len(faces):
        v = v[np.unique(faces)]
    pD, pE, side, notes = last_ball_points(vertices, faces, side, where)
    iI, iT = int(np.argmin(v[:, 2])), int(np.argmax(v[:, 2]))
    planes = {"I": FeaturePlane("I", v[iI, 2], v[iI].copy(), "rearmost point"),
              "E": FeaturePlane("E", pE[2], pE, "lateral outline maximum"),
              "D": FeaturePlane("D", pD[2], pD, "medial outline maximum"),
              "O'": FeaturePlane("O'", v[iT, 2], v[iT].copy(), "foremost point (toe end)")}
    if foot_length is not None:
        for name in ("G", "F"):
            z = v[iI, 2] + PRIOR[name] * foot_length
            planes[name] = FeaturePlane(name, z, np.array([np.nan, np.nan, z]),
                                        f"convention {PRIOR[name]:.0%} of the foot length")
    return Segmentation(side, planes, float(foot_length or np.nan), None, notes, None, {},
                        np.asarray(vertices, float), faces)
