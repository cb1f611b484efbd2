"""V-direction smoothing and skinning (paper section 4.3).

After the sections (U curves) are modified, each of the 180 angular positions gives a
sequence of shape points along the length (V).  The paper smooths them in V, fits 180 V
curves and uses their control vertices as the control net of the surface.  Here the V
fit is one least-squares spline per angle on a COMMON knot vector (scipy's
make_lsq_spline, all 180 columns at once), so the control vertices line up into a net
without any reparametrisation; the least squares with knots every `v_knot_spacing` mm
is the smoothing.  Around U the net is periodic and uniform (one column per angle), so
the surface is C2 everywhere and closes on itself.

The ends of the net are planar (the first and last V control rows are the end shape
points, at one z each), so the document layer closes toe and heel with planar caps.
"""
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_lsq_spline

from . import polar
from .errors import LastWBError


@dataclass
class SkinNet:
    poles: np.ndarray        # (nv, nu, 3): V rows (heel to toe) x U columns (angles)
    u_knots: np.ndarray      # periodic, nu + 1 values, multiplicity 1
    v_knots: np.ndarray      # clamped knot vector, distinct values
    v_mults: np.ndarray
    degree_u: int
    degree_v: int
    max_v_deviation: float   # largest distance of a shape point from its V curve, mm
    z_range: tuple
    capped: tuple = (False, False)   # (heel, toe): the net closes on the end point itself


def shape_point_grid(sections, axis, n_angles=polar.N_ANGLES, with_params=False):
    """(n_sections, n_angles, 3) shape points of closed sections (ClosedNurbs at their z);
    with_params: also their curve parameters (n_sections, n_angles), for 4.2."""
    grid, params = [], []
    for curve in sections:
        z = float(curve.poles[0, 2]) if curve.poles.shape[1] == 3 else 0.0
        pts, us, _ = polar.shape_points(curve, polar.axis_point(axis, z), n_angles)
        grid.append(np.c_[pts, np.full(len(pts), z)])
        params.append(us)
    return (np.array(grid), np.array(params)) if with_params else np.array(grid)


def v_knots_for(z, spacing, end_refine=3):
    """Clamped cubic knots along z: every `spacing` mm, finer near the heel and toe ends
    where the radius changes fastest along the length."""
    z0, z1 = float(z[0]), float(z[-1])
    length = z1 - z0
    count = max(int(round(length / spacing)), 1)
    inner = list(z0 + length * np.arange(1, count) / count)
    step = length / count
    for k in range(1, end_refine + 1):        # halve the end spans a few times
        inner += [z0 + step / 2 ** k, z1 - step / 2 ** k]
    return np.unique(np.array(inner))


def skin(grid, v_knot_spacing=8.0, v_tolerance=0.1, degree_v=3, degree_u=3, max_rounds=8,
         ends=None):
    """Smooth the shape points along V and build the surface control net.

    The V fit starts with knots every v_knot_spacing mm and inserts knots in the spans
    where some angle's V curve is further than v_tolerance from its shape points (the
    heel back and the toe tip, where the surface runs almost across the sections), as
    the U fit does; elsewhere the least squares smooths."""
    g = np.asarray(grid, dtype=float)
    if g.ndim != 3 or g.shape[0] < degree_v + 2:
        raise LastWBError("skin", f"need at least {degree_v + 2} sections, got {g.shape[0] if g.ndim == 3 else 0}")
    z = g[:, 0, 2]
    if np.any(np.diff(z) <= 0):
        raise LastWBError("skin", "sections must be ordered heel to toe with increasing z")
    nu = g.shape[1]
    data = g.reshape(len(z), nu * 3)
    inner = v_knots_for(z, v_knot_spacing, end_refine=0)
    for _ in range(max_rounds):
        # keep Schoenberg-Whitney: a section strictly inside every span
        inner = _feasible_knots(inner, z, degree_v)
        t = np.r_[[z[0]] * (degree_v + 1), inner, [z[-1]] * (degree_v + 1)]
        spl = make_lsq_spline(z, data, t, k=degree_v)
        fitted = spl(z).reshape(g.shape)
        dev = np.linalg.norm(fitted - g, axis=2).max(axis=1)
        if dev.max() <= v_tolerance:
            break
        spans = np.clip(np.searchsorted(t, z[dev > v_tolerance], side="right") - 1,
                        degree_v, len(t) - degree_v - 2)
        new = [0.5 * (t[sp] + t[sp + 1]) for sp in np.unique(spans) if t[sp + 1] - t[sp] > 1e-9]
        grown = _feasible_knots(np.unique(np.r_[inner, new]), z, degree_v)
        if len(grown) == len(inner):
            break
        inner = grown
    poles = spl.c.reshape(-1, nu, 3)
    u_knots = np.arange(nu + 1, dtype=float) / nu
    v_unique, v_mults = np.unique(t, return_counts=True)
    net = SkinNet(poles, u_knots, v_unique, v_mults, degree_u, degree_v, float(dev.max()), (z[0], z[-1]))
    if ends is not None:
        net = close_ends(net, *ends)
    return net


def _cap_rows(ring, before, tip):
    """Three pole rows of a Bezier span from the end ring to the end point, per column:
    Q1 on the ring's V tangent (G1 with the net), Q2 in the plane through the tip across
    the axis, Q3 = the tip.  Q2 and Q3 in one plane make the tangent plane at the tip
    that plane: the end is rounded, not pointed.  None when the tip is not inside the
    ring seen along the axis (the cap would fold)."""
    gap = tip[2] - ring[0, 2]
    sign = np.sign(gap)
    gap = abs(gap)
    if gap < 1e-6:
        return None
    t = ring - before
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    along = sign * t[:, 2]
    reach = np.linalg.norm(ring[:, :2] - ring[:, :2].mean(axis=0), axis=1)
    a = np.where(along > 0.25, 0.5 * gap / np.maximum(along, 0.25), 0.5 * gap)
    a = np.minimum(a, 0.5 * np.maximum(reach, gap))
    q1 = ring + a[:, None] * t
    if np.any(sign * (q1[:, 2] - ring[:, 2]) < 0) or np.any(sign * (tip[2] - q1[:, 2]) < 0):
        return None
    # a last's toe tip sits low, at the toe spring, often at or under the end ring's edge
    # as seen along the axis: the apex then moves toward the ring's centre until it is
    # inside both rings
    c = ring[:, :2].mean(axis=0)
    for lam in (1.0, 0.8, 0.6, 0.4, 0.2, 0.0):
        apex = c + lam * (tip[:2] - c)
        if _inside(apex, ring[:, :2]) and _inside(apex, q1[:, :2]):
            break
    else:
        return None
    tip = np.r_[apex, tip[2]]
    q2 = np.c_[tip[:2] + 0.5 * (q1[:, :2] - tip[:2]), np.full(len(ring), tip[2])]
    return q1, q2, np.repeat(tip[None], len(ring), axis=0)


def _inside(p, poly):
    """Point in polygon (even-odd)."""
    x, y = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    cross = (y > p[1]) != (y2 > p[1])
    xs = x + (p[1] - y) * (x2 - x) / np.where(y2 != y, y2 - y, 1.0)
    return bool(np.count_nonzero(cross & (xs > p[0])) % 2)


def close_ends(net, heel, toe):
    """The net closed on the heel point and the toe tip by a Bezier span at each end
    (_cap_rows), joined with G1 (a knot of multiplicity degree_v): the surface itself
    reaches the last's ends, and the solid needs no flat caps (which stood 1-3 mm inside
    the heel point and the toe tip).  An end whose point is not inside its ring stays
    open for planar capping, as before."""
    if net.degree_v != 3:
        return net
    poles = net.poles
    knots = np.repeat(net.v_knots, net.v_mults)
    capped = [False, False]
    head = _cap_rows(poles[0], poles[1], np.asarray(heel, float))
    tail = _cap_rows(poles[-1], poles[-2], np.asarray(toe, float))
    if head is not None:
        q1, q2, q3 = head
        poles = np.concatenate([q3[None], q2[None], q1[None], poles])
        gap = abs(float(heel[2]) - knots[0])
        knots = np.r_[[knots[0] - gap] * 4, knots[1:]]        # start mult 4 -> 3 + a new 4
        capped[0] = True
    if tail is not None:
        q1, q2, q3 = tail
        poles = np.concatenate([poles, q1[None], q2[None], q3[None]])
        gap = abs(float(toe[2]) - knots[-1])
        knots = np.r_[knots[:-1], [knots[-1] + gap] * 4]
        capped[1] = True
    v_unique, v_mults = np.unique(knots, return_counts=True)
    z_range = (float(poles[0, :, 2].min()), float(poles[-1, :, 2].max()))
    return SkinNet(poles, net.u_knots, v_unique, v_mults, net.degree_u, net.degree_v,
                   net.max_v_deviation, z_range, tuple(capped))


def _feasible_knots(inner, z, degree):
    """Drop knots until every span of the clamped vector holds at least one section
    (Schoenberg-Whitney for the least-squares V fit)."""
    kept = []
    for k in np.sort(inner):
        if k <= z[1] or k >= z[-2]:
            continue
        left = kept[-1] if kept else z[0]
        if np.any((z > left) & (z < k)):
            kept.append(k)
    if kept and not np.any((z > kept[-1]) & (z < z[-1])):
        kept.pop()
    return np.array(kept)
