"""Measurements of a foot or a last from its triangle mesh, in the canonical frame.

Frame (frame.py): +Y up, +Z heel to toe, X = Y x Z; a foot stands on y = 0; a last
stands with y = 0 the ground under its ball tread and its heel seat raised by the heel
height.  Lengths in mm.  A girth is what a tape measures: the perimeter of the convex
hull of the section in the plane of the measurement (a tape spans hollows such as the
arch, and the holes of a scan); every girth comes with its plane (a point and a unit
normal, pointing toward the toe) so the GUI can draw it.

Foot and last are measured with the same definitions, so that "foot + allowance" is
comparable with the last; the measuring places follow core/lastmodel.py (the standard
last database) where it fixes them.  L below is the foot length (for a last: the foot
it is made for).  Feature planes are those of segment.py.

  foot_length        foot: zA - zI, heel point to toe tip along the long axis, flat on
                     the ground plane (the size-stick measure).
  stick_length       last: heel point to toe end along the long axis, flat on the ground.
  last_bottom_length last: along the bottom from the seat back to the toe end, following
                     the bottom centre line (in each cross-section, where the vertical
                     through its mean point leaves its lower side: the plantar point of
                     sections.py and lastmodel) in side view (y, z), as a tape laid along
                     the bottom and read on the last's side profile (pulled taut: the
                     lower convex chain, bridging hollows and mesh jitter): the centre line's
                     swing in x toward an oblique toe is not counted (project choice, as
                     lastmodel measures the database's lasts: the length rule of FIELD.md
                     is a length along the foot, not across it).
                     It starts at the seat back, under the heel point, as the length rule
                     "bottom length = foot length + toe allowance - heel allowance"
                     (docs/FIELD.md) counts it.
  ball_girth         the tape through the 1st and 5th MTP points (D, E): the plane through
                     both that contains the vertical (synthetic_foot and lastmodel use it).
  ball_width         |x_D - x_E|: the plan-view width across the long axis between the 1st
                     and 5th MTP points (not the greatest width across the ball line).
                     ball_width_oblique: their plan-view distance along the ball line.
  instep_point       the highest point of the cross-section (perpendicular to Z) at 52 %
                     of L (the instep position of synthetic_foot and of the grading's
                     feature fractions, resources/shoe_types/grading.json).
  instep_height      height of the instep point above the ground.
  instep_girth       the tape round that cross-section.
  waist_girth        the tape round the cross-section midway between the instep point
                     and the 5th MTP plane E (57.75 % of L on a graded foot: lastmodel's
                     place).  This is the last maker's waist over the metatarsals, not the
                     footprint waist F (41 %) of segment.py.
  seat_back          the back-bottom corner of the heel: on the vertical section along Z
                     through the heel point, the point that stands out most down and back
                     (support point along (0, -1, -1)/sqrt 2); on a last the back end of
                     the seat's feather edge.
  long_heel_girth    the tape from the instep point round the seat back: the plane through
                     both that contains the X axis ("taken from the top of the instep ...
                     and round the corner of the seat", chestofbooks.com, The Manufacture
                     of Boots and Shoes).
  short_heel_girth   the tape from the instep bend (the front of the ankle: the highest
                     point of the cross-section at 33 % of L, grading.json "bend") round
                     the seat back, in the plane through both that contains the X axis.
  heel_width         plan-view width of the cross-section at the heel centre G, below the
                     malleoli (below 0.12 L, as segment.py's outline).
  toe_height         at the hallux plane B: top of the cross-section minus its bottom,
                     perpendicular to the ground (so a last's toe spring is not in it).
  toe_spring         last: height above the ground of the toe end's bottom: the front-bottom
                     corner of the vertical section through heel point and toe end
                     (support point along (0, -1, 1)/sqrt 2).
  heel_height        last: height of the seat above the ground at the heel centre G (the
                     lowest point of that cross-section), as lastmodel measures it.
"""
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .errors import InputError
from .plane_cut import (boundary_edges, girth as tape_girth, lower_tape_length, parallel_crossings,
                        plane_section)

__all__ = ["Measurements", "DEFINITIONS", "INSTEP", "INSTEP_BEND", "ball_points_at",
           "measure_foot", "measure_last", "section_at_z"]

DEFINITIONS = {
    "foot_length": "heel point to toe tip along the long axis (zA - zI)",
    "stick_length": "heel point to toe end along the long axis, flat on the ground",
    "last_bottom_length": "seat back to toe end along the bottom centre line, in side view",
    "ball_girth": "tape through the 1st and 5th MTP points, plane containing the vertical",
    "ball_width": "|x_D - x_E| across the long axis (1st and 5th MTP points)",
    "ball_width_oblique": "plan-view distance between the 1st and 5th MTP points",
    "waist_girth": "cross-section girth midway between the instep and the 5th MTP",
    "instep_girth": "tape round the cross-section at the instep point (52 % of L)",
    "instep_height": "height of the instep point (top of the section at 52 % of L)",
    "long_heel_girth": "tape from the instep point round the seat back",
    "short_heel_girth": "tape from the instep bend (33 % of L) round the seat back",
    "heel_width": "plan width at the heel centre G below the malleoli (0.12 L)",
    "toe_height": "top minus bottom of the cross-section at the hallux plane B",
    "toe_spring": "height of the toe end's bottom corner above the ground",
    "heel_height": "height of the seat above the ground at the heel centre G",
}
SOLE_HEIGHT = 0.12          # as segment.SOLE_HEIGHT: the heel width is taken below it
INSTEP = 0.52               # grading.json feature_fractions "I" (synthetic_foot instep_fraction)
INSTEP_BEND = 0.33          # grading.json feature_fractions "bend" (project choice)
_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_DOWN_BACK = np.array([0.0, -1.0, -1.0]) / np.sqrt(2)
_DOWN_FRONT = np.array([0.0, -1.0, 1.0]) / np.sqrt(2)


class Measurements(dict):
    """name -> value in mm; .planes: girth name -> plane_cut.Girth (value, point, normal,
    hull, closed); .points: the landmarks the measurements were taken through; .notes."""

    def __init__(self, kind):
        super().__init__()
        self.kind = kind            # "foot" | "last"
        self.planes = {}
        self.points = {}
        self.notes = []

    def to_dict(self):
        return {
            "kind": self.kind, "units": "mm",
            "values": {k: float(v) for k, v in self.items()},
            "planes": {k: {**g.plane(), "closed": g.closed} for k, g in self.planes.items()},
            "points": {k: [float(c) for c in p] for k, p in self.points.items()},
            "definitions": {k: DEFINITIONS[k] for k in self if k in DEFINITIONS},
            "notes": list(self.notes),
        }


def _mesh(vertices, faces, where):
    if faces is None or len(faces) == 0:
        raise InputError(where, "measurements need a triangle mesh (girths are cut from its "
                                "faces); this is a point cloud")
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 100:
        raise InputError(where, "need a mesh of at least 100 vertices")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(where, "a face refers to a vertex the mesh does not have")
    used = np.zeros(len(v), bool)       # vertices no face uses are not on the surface
    used[f.ravel()] = True
    if used.all():
        return v, f
    new = np.cumsum(used) - 1
    return v[used], new[f]


def section_at_z(vertices, faces, z):
    """All points of the cross-section z = const (chains joined), (m, 3)."""
    chains = plane_section(vertices, faces, [0.0, 0.0, z], _Z)
    return np.vstack([c for c, _ in chains]) if chains else np.zeros((0, 3))


def _section(v, f, z, what, where):
    pts = section_at_z(v, f, z)
    if len(pts) < 5:
        raise InputError(where, f"no cross-section at the {what} (z = {z:.1f} mm)")
    return pts


def _girth(m, name, v, f, point, normal, where):
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    if n[2] < 0 or (n[2] == 0 and n[1] < 0):
        n = -n
    g = tape_girth(v, f, point, n)
    if g is None or g.value <= 0:
        raise InputError(where, f"the {name.replace('_', ' ')} plane misses the mesh")
    m[name] = g.value
    m.planes[name] = g
    return g


def _support(pts, direction):
    return pts[int(np.argmax(pts @ direction))]


def _vertical_section(v, f, point, direction):
    """Points of the vertical section through `point` along the plan `direction`."""
    n = np.cross(direction, _Y)
    chains = plane_section(v, f, point, n)
    return np.vstack([c for c, _ in chains]) if chains else np.zeros((0, 3)), n


def _top_boundary(v, f):
    """Vertices of the open top (boundary vertices near the highest one), or None."""
    bnd = boundary_edges(f, len(v))
    if len(bnd) == 0:
        return None
    bv = np.unique(bnd.ravel())
    sel = bv[v[bv, 1] > v[bv, 1].max() - 0.1 * np.ptp(v[:, 1])]
    return v[sel] if len(sel) >= 3 else None


def _plane_through(p, q, axis=_X):
    """Plane through points p and q that contains the direction `axis`: (point, normal)."""
    n = np.cross(np.asarray(q, float) - np.asarray(p, float), axis)
    return np.asarray(p, float), n / np.linalg.norm(n)


def _features_dict(features):
    """Points by plane name from a Segmentation or a mapping name -> point (3,)."""
    if hasattr(features, "planes"):
        return {k: np.asarray(p.point, float) for k, p in features.planes.items()}
    return {k: np.asarray(p, float) for k, p in dict(features).items()}


def measure_foot(vertices, faces, features=None, where="foot"):
    """Measurements of a foot mesh in the canonical frame (Measurements: name -> mm).

    features: the segment.Segmentation of this foot, or a mapping plane name -> point
    (3,) with at least I, A, D, E (G and B, when missing, at their conventional 18 % and
    90 % of the foot length); None segments the foot first.
    """
    from .segment import PRIOR, segment_foot
    v, f = _mesh(vertices, faces, where)
    if features is None:
        features = segment_foot(v, f, where=where)
    pts = _features_dict(features)
    missing = [k for k in ("I", "A", "D", "E") if k not in pts]
    if missing:
        raise InputError(where, f"feature point(s) {', '.join(missing)} missing")
    zI = pts["I"][2]
    L = pts["A"][2] - zI
    if not 100 <= L <= 400:
        raise InputError(where, f"foot length {L:.0f} mm is not a foot (100-400 mm)")
    zp = {k: (pts[k][2] if k in pts else zI + PRIOR[k] * L) for k in ("G", "B")}
    m = Measurements("foot")
    m["foot_length"] = L
    m.points.update(pts)
    _common(m, v, f, pts["I"], pts["D"], pts["E"], zp, L, where)
    return m


def _common(m, v, f, heel_point, pD, pE, zp, L, where):
    """What foot and last share, from the heel point, the ball points and planes G, B."""
    pD, pE = np.asarray(pD, float), np.asarray(pE, float)
    zI = heel_point[2]
    # ball
    _girth(m, "ball_girth", v, f, pD, np.cross(pE - pD, _Y), where)
    m["ball_width"] = abs(pD[0] - pE[0])
    m["ball_width_oblique"] = float(np.hypot(pD[0] - pE[0], pD[2] - pE[2]))
    # instep and waist
    z_in = zI + INSTEP * L
    sec = _section(v, f, z_in, "instep", where)
    instep = sec[int(np.argmax(sec[:, 1]))]
    m.points["instep_point"] = instep
    m["instep_height"] = instep[1]
    _girth(m, "instep_girth", v, f, instep, _Z, where)
    _waist(m, v, f, z_in, pE[2], where)
    # heel
    prof, _ = _vertical_section(v, f, heel_point, _Z)
    rear = prof[prof[:, 2] < zI + 0.25 * L]
    if len(rear) < 5:
        raise InputError(where, "no heel in the vertical section through the heel point")
    seat = _support(rear, _DOWN_BACK)
    m.points["seat_back"] = seat
    _girth(m, "long_heel_girth", v, f, *_plane_through(seat, instep), where)
    z_bend = zI + INSTEP_BEND * L
    sec = _section(v, f, z_bend, "instep bend", where)
    bend = sec[int(np.argmax(sec[:, 1]))]
    m.points["instep_bend"] = bend
    top = _top_boundary(v, f) if m.kind == "foot" else None     # a last is closed
    if top is not None and np.min(np.linalg.norm(top - bend, axis=1)) < 3.0:
        m.notes.append(f"short heel girth: the scan stops at the instep bend (z = {z_bend:.0f} mm, "
                       f"y = {bend[1]:.0f} mm); the tape is taken over the top of the scan")
    _girth(m, "short_heel_girth", v, f, *_plane_through(seat, bend), where)
    sec = _section(v, f, zp["G"], "heel centre", where)
    low = sec[sec[:, 1] < sec[:, 1].min() + SOLE_HEIGHT * L]
    m["heel_width"] = float(np.ptp(low[:, 0]))
    m.points["heel_seat"] = sec[int(np.argmin(sec[:, 1]))]
    toe = _section(v, f, zp["B"], "hallux plane", where)
    m["toe_height"] = float(np.ptp(toe[:, 1]))
    return m


def _z_sections(v, f, zs):
    """Points of many cross-sections at once (unchained), one (m, 3) array per z."""
    g, p = parallel_crossings(v, f, zs)
    order = np.argsort(g, kind="stable")
    g, p = g[order], p[order]
    cuts = np.searchsorted(g, np.arange(1, len(zs)))
    return np.split(p, cuts)


def _waist(m, v, f, z0, z1, where):
    """The tape round the cross-section midway between the instep (z0) and the 5th MTP
    plane (z1): a fixed place, as lastmodel measures the database's lasts (the narrowest
    girth there is ill-defined on a last, whose girth hardly changes over the waist)."""
    if z1 <= z0 + 2.0:
        raise InputError(where, f"the 5th MTP plane (z = {z1:.1f} mm) is not in front of the "
                                f"instep (z = {z0:.1f} mm)")
    zw = 0.5 * (z0 + z1)
    sec = _section(v, f, zw, "waist", where)
    _girth(m, "waist_girth", v, f, sec[int(np.argmax(sec[:, 1]))], _Z, where)


def ball_points_at(vertices, faces, z_medial, z_lateral, side):
    """The 1st and 5th MTP points of a last made for a known foot: the medial and the
    lateral extremes of its cross-sections at the foot's joint planes D and E.  A custom
    last is measured through its foot's joints: the outline maxima (last_ball_points,
    for a last of unknown foot) wander onto the room made over a bunion."""
    if side not in ("right", "left"):
        raise InputError("last", f"side must be 'right' or 'left', not {side!r}")
    medial = 1.0 if side == "right" else -1.0       # frame.py: a right foot's medial side is +X
    v, f = _mesh(vertices, faces, "last")
    out = []
    for z, sign, what in ((z_medial, medial, "1st MTP plane D"), (z_lateral, -medial, "5th MTP plane E")):
        sec = _section(v, f, float(z), what, "last")
        out.append(sec[int(np.argmax(sign * sec[:, 0]))])
    return out[0], out[1]


_LAST_KEYS = {"side", "foot_length", "ball_points", "planes", "bottom"}


def measure_last(vertices, faces, **known):
    """Measurements of a last mesh in the canonical frame (Measurements: name -> mm).

    The last stands with y = 0 the ground under its ball tread, +Z heel to toe, heel
    point (rearmost point) at the back.  known (all optional; what the last's maker knows,
    used to find where to measure, never to replace a measured value):
      side         "right" | "left" (default: from the ball, as for a foot)
      ball_points  (D, E): the 1st and 5th MTP points (3,); default: the medial and lateral
                   maxima of the last's plan outline
      foot_length  the foot length the last is made for: places the instep (52 %), the
                   instep bend (33 %), the heel centre G (18 %) and the hallux plane B
                   (90 %) from the heel point; default: from the 1st MTP point,
                   (zD - zI) / 0.725 (docs/FIELD.md), with a note
      planes       mapping "G" / "B" -> z (mm) overriding those two planes
      bottom       False: leave out the bottom line's measures (last_bottom_length,
                   toe_spring), a third of the time, for loops that do not target them
    """
    unknown = set(known) - _LAST_KEYS
    if unknown:
        raise TypeError(f"measure_last: unknown keyword(s) {', '.join(sorted(unknown))}")
    from .segment import PRIOR, last_ball_points
    where = "last"
    v, f = _mesh(vertices, faces, where)
    heel, toe = v[int(np.argmin(v[:, 2]))], v[int(np.argmax(v[:, 2]))]
    S = toe[2] - heel[2]
    if not 100 <= S <= 450:
        raise InputError(where, f"stick length {S:.0f} mm along Z is not a last; is it in the "
                                "canonical frame (+Z heel to toe)?")
    if v[:, 1].min() < -0.05 * S:
        raise InputError(where, f"the last reaches {-v[:, 1].min():.0f} mm below the ground plane "
                                "y = 0; is it in the canonical frame (+Y up)?")
    m = Measurements("last")
    m["stick_length"] = S
    m.points.update({"heel_point": heel, "toe_end": toe})
    if known.get("ball_points") is not None:
        pD, pE = (np.asarray(p, float) for p in known["ball_points"])
    else:
        pD, pE, _, notes = last_ball_points(v, f, known.get("side"))
        m.notes += notes
    m.points.update({"D": pD, "E": pE})
    L = known.get("foot_length")
    if L is None:
        L = (pD[2] - heel[2]) / PRIOR["D"]
        m.notes.append(f"foot length not given: {L:.0f} mm from the 1st MTP point places the "
                       "instep, heel centre and hallux planes")
    zp = {k: heel[2] + PRIOR[k] * L for k in ("G", "B")}
    zp.update({k: float(z) for k, z in (known.get("planes") or {}).items() if k in zp})
    _common(m, v, f, heel, pD, pE, zp, L, where)
    m["heel_height"] = float(m.points["heel_seat"][1])
    if known.get("bottom") is False:
        return m
    # the bottom: the vertical section through the heel point and the toe end
    prof, _ = _vertical_section(v, f, heel, toe - heel)
    tip = _support(prof[prof[:, 2] > toe[2] - 0.25 * S], _DOWN_FRONT)
    m.points["toe_bottom"] = tip
    m["toe_spring"] = float(tip[1])
    seat = m.points["seat_back"]
    path = np.vstack([seat, _bottom_centre_line(v, f, seat[2], toe[2]), toe])
    # in side view (z, y): the tape along the bottom, not the bottom centre's swing in x
    # toward an oblique toe's tip (lastmodel measures the database's lasts so)
    m["last_bottom_length"] = lower_tape_length(path[:, [2, 1]])
    return m


def _bottom_centre_line(v, f, z0, z1, step=2.0):
    """The bottom centre line between z0 and z1: in each cross-section, where the
    vertical through the section's mean point (by arc length) leaves its lower side (the
    plantar point of sections.py and lastmodel).  A last's sections are convex, so each
    is taken as the convex hull of its cut (no chaining)."""
    zs = np.arange(z0 + step, z1, step)
    out = []
    for z, pts in zip(zs, _z_sections(v, f, zs)):
        if len(pts) < 3:
            continue
        try:
            loop = pts[ConvexHull(pts[:, :2]).vertices]
        except QhullError:
            continue
        nxt = np.roll(loop, -1, axis=0)
        seg = np.linalg.norm(nxt - loop, axis=1)
        c = (0.5 * (loop + nxt) * seg[:, None]).sum(axis=0) / seg.sum()
        s0, s1 = loop[:, 0] - c[0], nxt[:, 0] - c[0]
        cross = (np.sign(s0) != np.sign(s1)) & (s0 != s1)
        if not cross.any():
            continue
        t = s0[cross] / (s0[cross] - s1[cross])
        y = loop[cross, 1] + t * (nxt[cross, 1] - loop[cross, 1])
        y = y[y < c[1]]
        if len(y):
            out.append([c[0], y.min(), z])
    return np.array(out).reshape(-1, 3)
