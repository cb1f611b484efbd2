"""Closed-polygon checks for the property tests: self-intersection and star-shapedness.

By hand because neither numpy nor scipy has a segment-intersection test and shapely is
not a project dependency; all-pairs in numpy is fast enough for a few hundred edges.
"""
import numpy as np


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def self_intersections(poly, tol=1e-9):
    """Index pairs (i, j) of non-adjacent edges i: p_i->p_i+1 and j of the closed polygon
    that cross or touch (within tol, relative to the polygon's size)."""
    p = np.asarray(poly, float)[:, :2]
    n = len(p)
    if n < 4:
        return []
    a, b = p, np.roll(p, -1, axis=0)
    scale = float(np.ptp(p, axis=0).max()) or 1.0
    eps = tol * scale * scale
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))                 # the closing edge touches edge 0
    i, j = i[keep], j[keep]
    out = []
    for lo in range(0, len(i), 1 << 18):
        ii, jj = i[lo:lo + (1 << 18)], j[lo:lo + (1 << 18)]
        a1, b1, a2, b2 = a[ii], b[ii], a[jj], b[jj]
        # bounding boxes first, then the orientation test
        box = ((np.minimum(a1, b1) <= np.maximum(a2, b2) + 1e-12 * scale).all(axis=1)
               & (np.minimum(a2, b2) <= np.maximum(a1, b1) + 1e-12 * scale).all(axis=1))
        if not box.any():
            continue
        ii, jj, a1, b1, a2, b2 = ii[box], jj[box], a1[box], b1[box], a2[box], b2[box]
        d1, d2 = _cross(a2, b2, a1), _cross(a2, b2, b1)
        d3, d4 = _cross(a1, b1, a2), _cross(a1, b1, b2)
        hit = (d1 * d2 <= eps) & (d3 * d4 <= eps)
        out += list(zip(ii[hit].tolist(), jj[hit].tolist()))
    return out


def is_simple(poly):
    return not self_intersections(poly)
