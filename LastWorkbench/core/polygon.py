"""Is a closed polygon simple?  The check the fit and the local modification make on a
section (sampled densely) before they hand it on: a section that crosses itself is no
foot and no last.

By hand because neither numpy nor scipy tests segments for intersection and shapely is
not a project dependency.  Two segments can only meet if their midpoints are closer than
half their lengths summed, so a k-d tree of the midpoints (scipy) gives the candidate
pairs and the orientation test runs on those alone: about a millisecond for a 720-point
section, where all pairs would take twenty.
"""
import numpy as np
from scipy.spatial import cKDTree

# Touching counts as crossing, within this fraction of the polygon's size squared (the
# same test as tests/properties/polygon.py, which checks all pairs).
TOUCH = 1e-9
LONG = 4.0          # segments longer than this many median lengths are checked against all


def _cross(o, a, b):
    return ((a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1])
            - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0]))


def _hits(a, b, i, j, scale):
    """Of the segment pairs (i, j), those that cross or touch."""
    a1, b1, a2, b2 = a[i], b[i], a[j], b[j]
    pad = 1e-12 * scale
    box = ((np.minimum(a1, b1) <= np.maximum(a2, b2) + pad).all(axis=1)
           & (np.minimum(a2, b2) <= np.maximum(a1, b1) + pad).all(axis=1))
    a1, b1, a2, b2 = a1[box], b1[box], a2[box], b2[box]
    eps = TOUCH * scale * scale
    hit = ((_cross(a2, b2, a1) * _cross(a2, b2, b1) <= eps)
           & (_cross(a1, b1, a2) * _cross(a1, b1, b2) <= eps))
    return np.c_[i[box][hit], j[box][hit]]


def self_intersections(poly, limit=None):
    """(k, 2) index pairs (i < j) of non-adjacent edges p_i -> p_i+1 of the closed polygon
    that cross or touch.  limit: stop once that many are found (None: all)."""
    p = np.asarray(poly, float)[:, :2]
    n = len(p)
    if n < 4:
        return np.zeros((0, 2), int)
    a, b = p, np.roll(p, -1, axis=0)
    length = np.linalg.norm(b - a, axis=1)
    scale = float(np.ptp(p, axis=0).max()) or 1.0
    long = length > LONG * max(float(np.median(length)), 1e-12)
    short = np.flatnonzero(~long)
    pairs = []
    if len(short):
        r = float(length[short].max()) * (1 + 1e-9) + 2e-12 * scale
        pr = cKDTree(0.5 * (a[short] + b[short])).query_pairs(r, output_type="ndarray")
        if len(pr):
            pairs.append(np.sort(short[pr], axis=1))
    for k in np.flatnonzero(long):          # a bridged gap, a straight run: against all
        others = np.arange(n)
        pairs.append(np.sort(np.c_[np.full(n, k), others], axis=1))
    if not pairs:
        return np.zeros((0, 2), int)
    pr = np.vstack(pairs) if len(pairs) > 1 else pairs[0]
    if len(pairs) > 1:
        pr = np.unique(pr, axis=0)
    i, j = pr[:, 0], pr[:, 1]
    keep = (j - i >= 2) & ~((i == 0) & (j == n - 1))     # neighbours share an end
    i, j = i[keep], j[keep]
    out = []
    step = 1 << 18
    for lo in range(0, len(i), step):
        h = _hits(a, b, i[lo:lo + step], j[lo:lo + step], scale)
        out.append(h)
        if limit is not None and sum(len(x) for x in out) >= limit:
            break
    return np.vstack(out) if out else np.zeros((0, 2), int)


def star_shaped(poly, centre=None):
    """The polygon's vertices turn monotonically, by less than half a turn per edge and
    once in all, about `centre` (default their mean): then it is simple (every edge keeps
    to its own sector).  Most sections are, and this costs a fraction of the pair test."""
    p = np.asarray(poly, float)[:, :2]
    c = p.mean(axis=0) if centre is None else np.asarray(centre, float)
    d = p - c
    x, y = d[:, 0], d[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    turn = np.arctan2(x * yn - xn * y, x * xn + y * yn)        # signed angle per edge
    total = turn.sum()
    if not abs(abs(total) - 2 * np.pi) < 1e-6:
        return False
    s = np.sign(total)
    return bool(np.all(s * turn > 1e-12) and np.all(s * turn < np.pi - 1e-12))


def is_simple(poly):
    p = np.asarray(poly, float)
    if len(p) >= 3 and star_shaped(p):
        return True
    return len(self_intersections(p, limit=1)) == 0


def curve_is_simple(curve, samples=720):
    """A closed curve, sampled evenly in its parameter, does not cross itself."""
    return is_simple(curve.sample(samples))
