"""Shape points: every fitted section sampled in polar coordinates about a common axis.

The paper puts foot and last on one central axis and samples both at fixed angles
(180 of them: every 2 degrees), so that later stages compare and change radii angle by
angle.  The paper does not say where the axis is; we use the curve of the section centroids,
lightly smoothed along z: a centroid is inside every convex-ish section, including the
small ones at the heel and toe ends where any low-order curve would leave the section
(a cubic in z missed the heel end by 5 mm).  Angle 0 points down (plantar), angles grow counter-clockwise seen
from +Z (x right, y up), the same way the sections run.
"""
import numpy as np

N_ANGLES = 180
DENSE = 4          # curve samples per angle when locating ray crossings
NEWTON = 2         # steps from there (quadratic: 1e-13 mm after two)


def section_centroid(curve, count=720):
    """Area centroid of the region a closed curve bounds."""
    p = curve.sample(count)[:, :2]
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = cr.sum() / 2
    span = float(np.ptp(p, axis=0).max()) if len(p) else 0.0
    if not abs(a) > 1e-9 * span ** 2:
        # no area to speak of (a figure eight, a degenerate section): its mean point,
        # and no division warning on stderr; the fit refuses such sections in one line
        return p.mean(axis=0)
    return np.array([((x + xn) * cr).sum(), ((y + yn) * cr).sum()]) / (6 * a)


def common_axis(z, centroids, passes=2):
    """Axis table {z, x, y}: the centroids smoothed by a [1 2 1]/4 filter, ends kept."""
    c = np.asarray(centroids, float)[:, :2].copy()
    for _ in range(passes):
        if len(c) >= 3:
            c[1:-1] = 0.25 * c[:-2] + 0.5 * c[1:-1] + 0.25 * c[2:]
    return {"z": np.asarray(z, float), "x": c[:, 0], "y": c[:, 1]}


def axis_point(axis, z):
    return np.array([np.interp(z, axis["z"], axis["x"]), np.interp(z, axis["z"], axis["y"])])


def angles(n=N_ANGLES):
    return -np.pi / 2 + 2 * np.pi * np.arange(n) / n


def shape_points(curve, centre, n=N_ANGLES):
    """(n, 2) points where rays from `centre` at the fixed angles leave the curve, the
    curve parameters there and the radii.  The farthest crossing wins where a ray
    crosses more than once (a section not star-shaped about the axis)."""
    theta = angles(n)
    m = n * DENSE
    u = curve.knots[0] + curve.period * np.arange(m) / m
    p = curve.evaluate(u)[:, :2] - centre
    a = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    ua = np.empty(n)
    direction = np.stack([np.cos(theta), np.sin(theta)], 1)
    if np.all(np.diff(a) > 0) and a[-1] - a[0] < 2 * np.pi + 1e-9:
        # star-shaped: the angle grows monotonically with the parameter
        target = a[0] + np.mod(theta - a[0], 2 * np.pi)
        ua = np.interp(target, np.r_[a, a[0] + 2 * np.pi], np.r_[u, u[0] + curve.period])
    else:
        cross = p[:, 0, None] * direction[None, :, 1] - p[:, 1, None] * direction[None, :, 0]
        along = p @ direction.T
        for j in range(n):
            c0, c1 = cross[:, j], np.roll(cross[:, j], -1)
            hit = np.flatnonzero((np.sign(c0) != np.sign(c1)) & (along[:, j] > 0))
            if len(hit) == 0:
                i = int(np.argmax(along[:, j]))
                ua[j] = u[i]
                continue
            t = c0[hit] / (c0[hit] - c1[hit])
            r = along[hit, j]
            k = int(np.argmax(r))
            ua[j] = u[hit[k]] + t[k] * curve.period / m
    # Newton on cross(C(u) - c, d) = 0 for the exact crossing
    for _ in range(NEWTON):
        c0, c1 = curve.evaluate_all(ua, 1)
        c0, c1 = c0[:, :2] - centre, c1[:, :2]
        g = c0[:, 0] * direction[:, 1] - c0[:, 1] * direction[:, 0]
        dg = c1[:, 0] * direction[:, 1] - c1[:, 1] * direction[:, 0]
        ua = ua - np.where(np.abs(dg) > 1e-12, g / np.where(np.abs(dg) > 1e-12, dg, 1), 0)
    pts = curve.evaluate(ua)[:, :2]
    radii = np.einsum("ij,ij->i", pts - centre, direction)
    return pts, curve.basis.wrap(ua), radii
