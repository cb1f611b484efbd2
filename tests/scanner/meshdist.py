"""Exact point-to-triangle distances (the yardstick of the scanner tests).

Candidate triangles come from a cKDTree of anchors: each triangle is split into n x n
congruent sub-triangles (n = ceil(its radius / rho)) whose centroids are its anchors, so
every point of a triangle lies within RHO (the largest sub-triangle radius, <= rho) of one
of its anchors.  The closed-form closest
point on each candidate (Ericson, Real-Time Collision Detection, 5.1.5, vectorised) gives
the distance; a triangle is skipped when its anchor is already too far to beat the best so
far.  The result is exact, not sampled: a triangle nearer than the best found has an anchor
within best + RHO, and every point whose k nearest anchors do not reach that far is
checked again against all anchors within it.
"""
import numpy as np
from scipy.spatial import cKDTree


def closest_on_triangles(p, a, b, c):
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v = vb * denom
        w = vc * denom
        out = a + ab * v[:, None] + ac * w[:, None]                  # inside the face
        # edges
        t_ab = d1 / (d1 - d3)
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out = np.where(e_ab[:, None], a + t_ab[:, None] * ab, out)
        t_ac = d2 / (d2 - d6)
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out = np.where(e_ac[:, None], a + t_ac[:, None] * ac, out)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out = np.where(e_bc[:, None], b + t_bc[:, None] * (c - b), out)
    # vertices
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    return out


def _anchors(tri, rho):
    """Anchor points of the triangles (M, 3, 3): (anchors, owner triangle, anchor radius)."""
    cen = tri.mean(axis=1)
    r = np.linalg.norm(tri - cen[:, None], axis=2).max(axis=1)
    n = np.maximum(np.ceil(r / rho).astype(int), 1)
    pts, own, rad = [cen[n == 1]], [np.flatnonzero(n == 1)], [r[n == 1]]
    for m in np.unique(n[n > 1]):
        ids = np.flatnonzero(n == m)
        a, b, c = tri[ids, 0], tri[ids, 1], tri[ids, 2]
        for i in range(m):
            for j in range(m - i):           # "up" sub-triangle (i, j), (i+1, j), (i, j+1)
                for u, v in (((3 * i + 1) / 3, (3 * j + 1) / 3),
                             ((3 * i + 2) / 3, (3 * j + 2) / 3)):
                    if u + v > m:            # the "down" one exists only inside
                        continue
                    pts.append(a + (b - a) * (u / m) + (c - a) * (v / m))
                    own.append(ids)
                    rad.append(r[ids] / m)
    return np.vstack(pts), np.concatenate(own), np.concatenate(rad)


def point_mesh_distance(points, vertices, faces, k=12, rho=0.5):
    """Distance of each point to the nearest triangle of the mesh (exact)."""
    V, F = np.asarray(vertices, float), np.asarray(faces)
    tri = V[F]
    anc, own, arad = _anchors(tri, rho)
    rmax = arad.max()
    tree = cKDTree(anc)
    p = np.asarray(points, float)
    best = np.full(len(p), np.inf)
    todo = np.arange(len(p))
    while len(todo):
        kk = min(k, len(anc))
        da, idx = tree.query(p[todo], k=kk)
        da, idx = da.reshape(len(todo), -1), idx.reshape(len(todo), -1)
        b = best[todo]
        for j in range(kk):                  # nearest anchors first
            rows = np.flatnonzero(da[:, j] - arad[idx[:, j]] < b)
            if len(rows) == 0:
                continue
            f = own[idx[rows, j]]
            q = closest_on_triangles(p[todo[rows]], tri[f, 0], tri[f, 1], tri[f, 2])
            b[rows] = np.minimum(b[rows], np.linalg.norm(p[todo[rows]] - q, axis=1))
        best[todo] = b
        if kk == len(anc):
            break
        # an anchor beyond the k-th matters only if the k-th is within best + rmax
        todo = todo[da[:, -1] <= b + rmax]
        k *= 4
    return best


def slice_points(vertices, faces, x, step=0.1):
    """Points every ~step mm along the exact section of the mesh by the plane X = x (each
    face crossing the plane gives a segment between its two crossed edges)."""
    V, F = np.asarray(vertices, float), np.asarray(faces)
    s = V[:, 0] - x
    sf = s[F]
    cross = (sf.min(axis=1) < 0) & (sf.max(axis=1) > 0)
    P, q = V[F[cross]], sf[cross]
    ends = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        m = (q[:, i] < 0) != (q[:, j] < 0)
        t = q[:, i] / np.where(m, q[:, i] - q[:, j], 1.0)
        ends.append(np.where(m[:, None], P[:, i] + t[:, None] * (P[:, j] - P[:, i]), np.nan))
    ends = np.stack(ends, axis=1)                       # (M, 3 edges, 3)
    ok = np.isfinite(ends[:, :, 0])
    two = ok.sum(axis=1) == 2
    seg = ends[two][ok[two]].reshape(-1, 2, 3)
    if len(seg) == 0:
        return np.zeros((0, 3))
    a, b = seg[:, 0], seg[:, 1]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(int), 1)
    rep = np.repeat(np.arange(len(a)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 0.5) / n[rep]
    return a[rep] + t[:, None] * (b - a)[rep]


def missing_arc_deg(scan_points, true_points, centre, bin_deg=1.0):
    """Longest run of angle (degrees, about centre, across X) where the true section has
    surface and the scan has no point: the scan's own gaps, openings of the mesh excluded
    (a run is broken by bins where the scan has points, not by bins where neither has)."""
    nb = int(round(360 / bin_deg))

    def bins(p):
        a = np.degrees(np.arctan2(p[:, 2] - centre[2], p[:, 1] - centre[1])) % 360
        m = np.zeros(nb, bool)
        m[(a / bin_deg).astype(int) % nb] = True
        return m
    truth, scan = bins(true_points), bins(scan_points)
    best = run = 0
    for t, s in zip(np.r_[truth, truth], np.r_[scan, scan]):
        if s:
            run = 0
        elif t:
            run += 1
            best = max(best, run)
    return min(best, nb) * bin_deg
