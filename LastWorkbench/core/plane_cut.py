"""Exact plane cuts of a triangle mesh in any orientation, and tape-measure girths.

A plane meets a triangle in a segment whose ends lie on two of its edges; segments that
share a mesh edge are chained, so a cut follows the mesh topology (the same rule as
sections.py, which cuts only perpendicular to Z).  Where the surface has holes (the open
top at the ankle, a scanner's blind spot under the arch) the chains stay open.

A girth is what a tape measures: it lies on the outside of the body in the plane of the
measurement and spans hollows and holes, so it is the perimeter of the convex hull of
the section in its plane.

Also here: many parallel cuts at once without chaining (the plan outline of a foot needs
only the crossing points) and the thin slabs that stand in for cuts of a point cloud.
"""
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

__all__ = ["plane_section", "plane_basis", "to_plane", "hull_perimeter", "Girth", "girth",
           "parallel_crossings", "slab_members", "unique_edges", "boundary_edges"]

_ON_PLANE = 1e-9      # vertices closer than this to a plane are nudged off it (mm)


def _crossing_segments(v, f, d):
    """Segments of the faces that the zero set of d crosses: (edge keys (S, 2), points (S, 2, 3))."""
    d = np.where(np.abs(d) < _ON_PLANE, _ON_PLANE, d)
    pos = d[f] > 0
    n_pos = pos.sum(axis=1)
    hit = np.flatnonzero((n_pos == 1) | (n_pos == 2))
    if len(hit) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0, 2, 3))
    tri, ph = f[hit], pos[hit]
    lone = np.where(n_pos[hit] == 1, np.argmax(ph, axis=1), np.argmin(ph, axis=1))
    r = np.arange(len(hit))
    a = tri[r, lone]
    b = tri[r, (lone + 1) % 3]
    c = tri[r, (lone + 2) % 3]
    nv = len(v)

    def cut(p, q):
        t = d[p] / (d[p] - d[q])
        return v[p] + t[:, None] * (v[q] - v[p])

    keys = np.stack([np.minimum(a, b) * nv + np.maximum(a, b),
                     np.minimum(a, c) * nv + np.maximum(a, c)], axis=1)
    return keys, np.stack([cut(a, b), cut(a, c)], axis=1)


def plane_section(vertices, faces, point, normal):
    """Cut a mesh with a plane: list of (points (m, 3), closed) chains, longest first.

    Same result as synthetic_foot.plane_section (which it can replace), vectorised:
    the segments are found with numpy, only the chaining walks in Python.
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    keys, seg = _crossing_segments(v, f, (v - np.asarray(point, float)) @ n)
    if len(keys) == 0:
        return []
    uniq, inv = np.unique(keys.ravel(), return_inverse=True)
    ends = inv.reshape(-1, 2)                       # edge ids at both ends of each segment
    pts = np.zeros((len(uniq), 3))
    pts[ends[:, 0]] = seg[:, 0]
    pts[ends[:, 1]] = seg[:, 1]
    # the (at most two) segments that meet at each edge
    occ_edge = ends.ravel()
    occ_seg = np.repeat(np.arange(len(ends)), 2)
    order = np.argsort(occ_edge, kind="stable")
    occ_edge, occ_seg = occ_edge[order], occ_seg[order]
    first = np.searchsorted(occ_edge, np.arange(len(uniq)))
    count = np.bincount(occ_edge, minlength=len(uniq))
    partner = np.full((len(uniq), 2), -1, np.int64)
    partner[:, 0] = occ_seg[first]
    two = count >= 2
    partner[two, 1] = occ_seg[first[two] + 1]
    ends_l, partner_l = ends.tolist(), partner.tolist()
    used = np.zeros(len(ends), bool)

    def walk(seg_id, edge):
        """Edges met going from seg_id out through edge, until a dead end or a loop."""
        out = []
        while True:
            p0, p1 = partner_l[edge]
            nxt = p1 if p0 == seg_id else p0
            if nxt < 0 or used[nxt]:
                return out, nxt >= 0
            used[nxt] = True
            e0, e1 = ends_l[nxt]
            edge = e1 if e0 == edge else e0
            out.append(edge)
            seg_id = nxt

    chains = []
    for s0 in range(len(ends)):
        if used[s0]:
            continue
        used[s0] = True
        e0, e1 = ends_l[s0]
        fwd, closed = walk(s0, e1)
        if closed and fwd and fwd[-1] == e0:
            line = [e0, e1] + fwd[:-1]
        else:
            back, _ = walk(s0, e0)
            line = back[::-1] + [e0, e1] + fwd
            closed = False
        chains.append((pts[line], closed))
    chains.sort(key=lambda c: -len(c[0]))
    return chains


def plane_basis(normal, up=(0.0, 1.0, 0.0)):
    """Orthonormal in-plane axes (e1, e2): e2 as close to `up` as the plane allows."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    u = np.asarray(up, float)
    e2 = u - (u @ n) * n
    if np.linalg.norm(e2) < 1e-9:                 # the plane is horizontal: use +Z instead
        e2 = np.array([0.0, 0.0, 1.0]) - n[2] * n
    e2 /= np.linalg.norm(e2)
    return np.cross(e2, n), e2


def to_plane(points, point, normal):
    """In-plane 2D coordinates of 3D points (projected onto the plane)."""
    e1, e2 = plane_basis(normal)
    d = np.asarray(points, float) - np.asarray(point, float)
    return np.c_[d @ e1, d @ e2]


def hull_perimeter(points2d):
    """Perimeter of the convex hull of 2D points and the hull's vertex indices in order."""
    p = np.asarray(points2d, float)
    if len(p) < 3:
        return 0.0, np.arange(len(p))
    try:
        h = ConvexHull(p)
    except QhullError:          # collinear: the tape doubles back along a segment
        s = p @ (p[np.argmax(np.linalg.norm(p - p[0], axis=1))] - p[0])
        i, j = int(np.argmin(s)), int(np.argmax(s))
        return 2.0 * float(np.linalg.norm(p[j] - p[i])), np.array([i, j])
    ring = p[h.vertices]
    return float(np.linalg.norm(ring - np.roll(ring, -1, axis=0), axis=1).sum()), h.vertices


def lower_tape_length(points2d):
    """Length of a tape pulled taut under a profile: the lower convex chain of 2D points
    (x along, y up) from the first to the last in x.  A tape bridges hollows and mesh
    jitter alike, where a polyline through the points would count every wiggle."""
    p = np.asarray(points2d, float)
    p = p[np.lexsort((p[:, 1], p[:, 0]))]
    chain = []
    for q in p:                 # Andrew's monotone chain, lower half
        while len(chain) >= 2:
            a, b = chain[-2], chain[-1]
            if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) <= 0:
                chain.pop()
            else:
                break
        chain.append(q)
    c = np.array(chain)
    return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()) if len(c) > 1 else 0.0


@dataclass
class Girth:
    """A tape measurement: its length, the plane it lies in, and the loop it follows."""
    value: float                # mm
    point: np.ndarray           # a point of the plane (the landmark it was taken through)
    normal: np.ndarray          # unit normal of the plane
    hull: np.ndarray            # (k, 3) the tape's corners, in order around the loop
    closed: bool                # the cut is a closed loop (no hole or open top bridged)
    n_points: int               # section points the tape wraps

    def plane(self):
        return {"point": [float(c) for c in self.point], "normal": [float(c) for c in self.normal]}


def girth(vertices, faces, point, normal, keep=None):
    """Tape girth of a mesh in the plane through `point` with `normal`.

    keep: optional predicate on the (m, 3) section points (a boolean mask) to leave out
    parts of the plane that the tape does not go round (another part of the body).
    Returns None when the plane misses the mesh.
    """
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    chains = plane_section(vertices, faces, point, n)
    if not chains:
        return None
    pts = np.vstack([c for c, _ in chains])
    if keep is not None:
        pts = pts[keep(pts)]
        if len(pts) < 3:
            return None
    value, idx = hull_perimeter(to_plane(pts, point, n))
    closed = len(chains) == 1 and chains[0][1]
    return Girth(value, np.asarray(point, float), n, pts[idx], bool(closed), int(len(pts)))


def unique_edges(faces, n_vertices):
    """The mesh's edges once each, (E, 2) with the smaller vertex index first."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.unique(np.minimum(e[:, 0], e[:, 1]) * n_vertices + np.maximum(e[:, 0], e[:, 1]))
    return np.c_[key // n_vertices, key % n_vertices]


def boundary_edges(faces, n_vertices):
    """Edges used by one face only, (B, 2) directed as their face runs."""
    f = np.asarray(faces, np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.minimum(e[:, 0], e[:, 1]) * n_vertices + np.maximum(e[:, 0], e[:, 1])
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return e[cnt[inv] == 1]


def parallel_crossings(vertices, faces, positions, axis=2):
    """Where many parallel planes (coordinate `axis` = each of `positions`) cross the mesh.

    Returns (plane index (K,), points (K, 3)): every crossing of a mesh edge, unchained,
    which is all an outline (extremes per plane) needs.  Vectorised over edges, so a few
    hundred planes cost about as much as one chained cut.
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    pos = np.sort(np.asarray(positions, float))
    c = v[:, axis]
    e = unique_edges(f, len(v))
    ca, cb = c[e[:, 0]], c[e[:, 1]]
    flip = ca > cb
    e[flip] = e[flip][:, ::-1]
    ca, cb = c[e[:, 0]], c[e[:, 1]]
    # a vertex on a plane would be missed by both of its edges' strict tests: nudge the plane
    k = np.clip(np.searchsorted(pos, c), 1, len(pos) - 1) if len(pos) > 1 else np.zeros(len(c), int)
    if len(pos) and np.min(np.minimum(np.abs(c - pos[k]), np.abs(c - pos[k - 1]))) < _ON_PLANE:
        pos = pos + 10 * _ON_PLANE
    lo = np.searchsorted(pos, ca, side="right")
    hi = np.searchsorted(pos, cb, side="left")
    cnt = np.maximum(hi - lo, 0)
    ei = np.repeat(np.arange(len(e)), cnt)
    offset = np.r_[0, np.cumsum(cnt)[:-1]]
    plane = lo[ei] + np.arange(len(ei)) - offset[ei]
    a, b = e[ei, 0], e[ei, 1]
    t = (pos[plane] - c[a]) / (c[b] - c[a])
    return plane, v[a] + t[:, None] * (v[b] - v[a])


def slab_members(points, positions, half, axis=2):
    """Point-cloud stand-in for parallel cuts: (plane index, point index) of the points
    within `half` of each plane."""
    p = np.asarray(points, float)
    c = p[:, axis]
    order = np.argsort(c)
    cs = c[order]
    pos = np.asarray(positions, float)
    lo = np.searchsorted(cs, pos - half)
    hi = np.searchsorted(cs, pos + half)
    cnt = hi - lo
    plane = np.repeat(np.arange(len(pos)), cnt)
    idx = order[np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)])] if cnt.sum() else \
        np.zeros(0, np.int64)
    return plane, idx
