"""The cutter's swept envelope against the design surface, measured along the surface normal.

Gouge and scallop are thicknesses normal to the last's surface.  A ray from the rotary
axis (the old dexel model) runs almost along the surface where the surface turns across
the axis (heel and toe ends) and measures nothing useful there, so here the surface is
sampled and each sample p, with its normal n, is cast along n against the swept volume
of the ball: the union of capsules (the ball swept along straight pieces of its centre
path, at most `step` mm long; the control moves linearly in (A, X, Z), which is within
step^2 / (8 R) of those pieces).  The first entry t > 0 is the material left at p, an
entry t < 0 behind p is a cut of depth -t below the surface (a gouge).  Exact for the
sampled path and the tessellated surface; no ray-model error on end faces.

The samples lie on meridians (the cut of the mesh by a half-plane through the axis), so
they cross every scallop cusp of a helical path; each local maximum of the sampled
profile is refined twice (to h / 25), so a cusp's height is found to within a few
1e-4 mm.

Why by hand: no numpy/scipy routine casts rays against swept spheres; scipy's cKDTree
finds the few path pieces near each ray.
"""
import numpy as np
from scipy.spatial import cKDTree

from .moves import cover_path, xyz

# -- the centre path ----------------------------------------------------------------------


def path_samples(passes, step=0.25, ops=("finish",)):
    """Ball centres along the feed moves of the passes whose op is in `ops`, sampled in
    joint space (a, z, R linear per move, as the control interpolates) at most `step` mm
    apart.  Returns (xyz (n, 3), link (n,) bool: sample i and i + 1 are one move's ends)."""
    pts, link = [], []
    for p in passes:
        if p.op not in ops or len(p.a) < 2:
            continue
        a, z, R, _ = cover_path(p.a, p.z, p.R, 0.0, step)
        pts.append(xyz(a, z, R))
        lk = np.ones(len(a), bool)
        lk[-1] = False
        link.append(lk)
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, bool)
    return np.vstack(pts), np.concatenate(link)


# -- the design surface: normals and meridians --------------------------------------------

def face_normals(v, f):
    """Unit facet normals, oriented outward (by the mesh's signed volume).  The samples
    take their facet's normal: exact for the tessellated surface, and right at creases
    (where averaged vertex normals point between the two sides)."""
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if np.einsum("ij,ij->i", tri[:, 0], fn).sum() < 0:
        fn = -fn
    return fn / np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)


def meridian_segments(v, f, fn, theta_deg):
    """Cut of the mesh by the half-plane at part angle theta (through the axis, toward
    u = (sin, cos, 0)): (p0, p1, n), one straight piece per facet crossed, with that
    facet's normal."""
    th = np.radians(theta_deg)
    wv = np.array([np.cos(th), -np.sin(th), 0.0])
    uv = np.array([np.sin(th), np.cos(th), 0.0])
    s = v @ wv
    s = np.where(s == 0.0, 1e-12, s)               # no vertex exactly on the plane
    sf = s[f]
    cross = (sf.min(1) < 0) & (sf.max(1) > 0)
    fc, sc, nc = f[cross], sf[cross], fn[cross]
    ends = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        cut = (sc[:, i] < 0) != (sc[:, j] < 0)
        lam = sc[:, i] / np.where(cut, sc[:, i] - sc[:, j], 1.0)
        vi, vj = fc[:, i], fc[:, j]
        p = v[vi] + lam[:, None] * (v[vj] - v[vi])
        ends.append(np.where(cut[:, None], p, np.nan))
    P = np.stack(ends, 1)                                   # (m, 3 edges, 3)
    ok = ~np.isnan(P[:, :, 0])
    two = ok.sum(1) == 2
    P = P[two][ok[two]].reshape(-1, 2, 3)
    nc = nc[two]
    front = (P @ uv).min(1) >= 0.0                       # the half toward u only
    return P[front, 0], P[front, 1], nc[front]


# -- rays against the swept ball -----------------------------------------------------------

class SweptBall:
    """The union of capsules of radius r along the sampled centre path."""

    def __init__(self, centres, link, r, k=32):
        self.c = np.asarray(centres, float)
        self.link = np.asarray(link, bool)
        self.r = float(r)
        self.k = int(min(k, max(len(self.c), 1)))
        self.tree = cKDTree(self.c) if len(self.c) else None

    def cast(self, P, N, chunk=40_000):
        """Along the unit normals N from the surface points P: the material left (first
        entry t > 0 into the swept volume) or, if P is inside it, minus the cut depth
        below P; +inf where no piece of the path comes within reach."""
        out = np.full(len(P), np.inf)
        if self.tree is None:
            return out
        for lo in range(0, len(P), chunk):
            sl = slice(lo, lo + chunk)
            out[sl] = self._cast(P[sl], N[sl])
        return out

    def _cast(self, P, N):
        r, c, nc = self.r, self.c, len(self.c)
        q = P + r * N                             # the centre of a ball touching at P
        _, idx = self.tree.query(q, k=self.k, distance_upper_bound=2.5 * r)
        idx = np.atleast_2d(idx).reshape(len(P), -1)
        valid = idx < nc
        i = np.where(valid, idx, 0)
        # spheres at the samples
        tin, tout = _ray_sphere(P[:, None, :], N[:, None, :], c[i], r)
        tin = np.where(valid, tin, np.inf)
        tout = np.where(valid, tout, -np.inf)
        parts_in, parts_out = [tin], [tout]
        # cylinders of the pieces before and after each sample
        for j0 in (i - 1, i):
            ok = valid & (j0 >= 0) & (j0 < nc - 1)
            j0 = np.clip(j0, 0, max(nc - 2, 0))
            ok &= self.link[j0]
            a_in, a_out = _ray_cylinder(P[:, None, :], N[:, None, :], c[j0], c[np.minimum(j0 + 1, nc - 1)], r)
            parts_in.append(np.where(ok, a_in, np.inf))
            parts_out.append(np.where(ok, a_out, -np.inf))
        tin = np.concatenate(parts_in, 1)
        tout = np.concatenate(parts_out, 1)
        inside = (tin <= 0.0) & (tout >= 0.0)
        depth = np.where(inside, -tin, -np.inf).max(1)
        left = np.where(tin > 0.0, tin, np.inf).min(1)
        return np.where(inside.any(1), -depth, left)


def _ray_sphere(o, d, c, r):
    m = o - c
    b = np.einsum("...j,...j->...", m, d)
    cc = np.einsum("...j,...j->...", m, m) - r * r
    disc = b * b - cc
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    return np.where(ok, -b - sq, np.inf), np.where(ok, -b + sq, -np.inf)


def _ray_cylinder(o, d, c0, c1, r):
    """Ray against the side of the cylinder of radius r on the piece c0-c1 (between its
    end planes); the end spheres are cast apart."""
    ax = c1 - c0
    L2 = np.einsum("...j,...j->...", ax, ax)
    m = o - c0
    nd = np.einsum("...j,...j->...", d, ax)
    md = np.einsum("...j,...j->...", m, ax)
    mn = np.einsum("...j,...j->...", m, d)
    mm = np.einsum("...j,...j->...", m, m)
    A = L2 - nd * nd
    B = L2 * mn - md * nd
    C = L2 * (mm - r * r) - md * md
    disc = B * B - A * C
    ok = (A > 1e-12 * np.maximum(L2, 1e-300)) & (disc >= 0.0) & (L2 > 1e-18)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    Aq = np.where(ok, A, 1.0)
    t0, t1 = (-B - sq) / Aq, (-B + sq) / Aq
    L2q = np.where(L2 > 0, L2, 1.0)
    s0, s1 = (md + t0 * nd) / L2q, (md + t1 * nd) / L2q
    t_in = np.where(ok & (s0 >= 0) & (s0 <= 1), t0, np.inf)
    t_out = np.where(ok & (s1 >= 0) & (s1 <= 1), t1, -np.inf)
    return t_in, t_out


# -- the profile along the meridians -------------------------------------------------------

def sample_segments(p0, p1, n, h):
    """Points every <= h mm along each piece, both ends included: (seg, s, P, N)."""
    L = np.linalg.norm(p1 - p0, axis=1)
    m = np.maximum(np.ceil(L / h).astype(np.int64), 1) + 1
    seg = np.repeat(np.arange(len(L)), m)
    s = (np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)) / (m[seg] - 1)
    return seg, s, _at(p0, p1, n, seg, s)


def _at(p0, p1, n, seg, s):
    return p0[seg] + s[:, None] * (p1[seg] - p0[seg]), n[seg]


def profile(swept, p0, p1, n, h=0.1, rounds=2, m=6, project=None):
    """Material left along the normal at points every h mm on the pieces; each local
    maximum (a cusp) re-sampled `rounds` times on a grid m times finer around it, its
    best value kept at the sample.  `project` (P, N) -> (P, N) moves the samples from
    the mesh onto the design surface it stands for.  Returns (seg, s, P, N, left)."""
    at = _at if project is None else (lambda *q: project(*_at(*q)))
    seg, s, (P, N) = sample_segments(p0, p1, n, h)
    if project is not None:
        P, N = project(P, N)
    t = swept.cast(P, N)
    L = np.linalg.norm(p1 - p0, axis=1)
    tt = np.where(np.isfinite(t), t, -np.inf)
    same_prev = np.r_[False, seg[1:] == seg[:-1]]
    same_next = np.r_[seg[:-1] == seg[1:], False]
    up = ~same_prev | (tt >= np.r_[-np.inf, tt[:-1]])
    down = ~same_next | (tt >= np.r_[tt[1:], -np.inf])
    peak = np.flatnonzero(up & down & np.isfinite(t) & (t > 0))
    if len(peak):
        ds = h / np.maximum(L[seg[peak]], 1e-12)          # one sample step in s
        best_s, best_t = s[peak].copy(), t[peak].copy()
        grid = np.arange(-m, m + 1) / m
        for _ in range(rounds):
            ss = np.clip(best_s[:, None] + ds[:, None] * grid[None, :], 0.0, 1.0)
            sg = np.repeat(seg[peak], len(grid))
            Pq, Nq = at(p0, p1, n, sg, ss.ravel())
            tq = swept.cast(Pq, Nq).reshape(len(peak), -1)
            tq = np.where(np.isfinite(tq), tq, -np.inf)
            j = tq.argmax(1)
            better = tq[np.arange(len(peak)), j] > best_t
            best_t = np.where(better, tq[np.arange(len(peak)), j], best_t)
            best_s = np.where(better, ss[np.arange(len(peak)), j], best_s)
            ds = ds / m
        t[peak] = best_t
        s[peak] = best_s
        P[peak], N[peak] = at(p0, p1, n, seg[peak], best_s)
    return seg, s, P, N, t


# -- exact distance to the mesh (for cutter locations flagged by the radial bound) ---------

def closest_on_triangles(p, A, B, C):
    """Closest points of triangles ABC to points p (Ericson, Real-Time Collision
    Detection 5.1.5), vectorised over rows."""
    ab, ac, ap = B - A, C - A, p - A
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - B
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - C
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    den = np.where(va + vb + vc != 0, va + vb + vc, 1.0)
    v_ = vb / den
    w_ = vc / den
    out = A + ab * v_[:, None] + ac * w_[:, None]            # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        # edges
        t_ab = d1 / (d1 - d3)
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t_ac = d2 / (d2 - d6)
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    out = np.where(e_bc[:, None], B + (C - B) * np.nan_to_num(t_bc)[:, None], out)
    out = np.where(e_ac[:, None], A + ac * np.nan_to_num(t_ac)[:, None], out)
    out = np.where(e_ab[:, None], A + ab * np.nan_to_num(t_ab)[:, None], out)
    # vertices
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], C, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], B, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], A, out)
    return out


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


class MeshDistance:
    """Exact distance from points to a triangle mesh.  Each triangle is represented by
    points on a barycentric grid at most `spacing` apart (every point of it within
    spacing / sqrt(3) of one); the k nearest grid points name the candidate triangles,
    and the distance is certified when the k-th of them lies beyond the result plus
    that margin (otherwise k grows for that point)."""

    def __init__(self, v, f, spacing=0.75):
        self.tri = np.asarray(v, float)[np.asarray(f)]
        edges = np.linalg.norm(self.tri - np.roll(self.tri, 1, axis=1), axis=2).max(1)
        n = np.maximum(np.ceil(edges / spacing).astype(np.int64), 1)
        ids, pts = [], []
        for k in np.unique(n):
            sel = np.flatnonzero(n == k)
            i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
            keep = (i + j) <= k
            bi, bj = i[keep] / k, j[keep] / k
            t = self.tri[sel]
            p = (t[:, None, 0] * (1 - bi - bj)[None, :, None] + t[:, None, 1] * bi[None, :, None]
                 + t[:, None, 2] * bj[None, :, None])
            pts.append(p.reshape(-1, 3))
            ids.append(np.repeat(sel, len(bi)))
        self.ids = np.concatenate(ids)
        self.tree = cKDTree(np.vstack(pts))
        self.margin = spacing / np.sqrt(3.0) + 1e-9

    def __call__(self, points, reach, k=12, chunk=5_000):
        """Distances below `reach`, inf beyond."""
        points = np.atleast_2d(np.asarray(points, float))
        out = np.full(len(points), np.inf)
        for lo in range(0, len(points), chunk):
            out[lo:lo + chunk] = self._near(points[lo:lo + chunk], reach, k)
        return out

    def _near(self, pts, reach, k):
        out = np.full(len(pts), np.inf)
        out_bound = np.full(len(pts), np.inf)      # a distance reached: the answer is at most it
        todo = np.arange(len(pts))
        n_samples = len(self.ids)
        while len(todo):
            if k > 200:
                # a crowd of grid points about as near as the answer (a fold, a corner):
                # every triangle with a grid point within the bound, point by point
                for i in todo:
                    bound = min(out_bound[i], reach) + self.margin
                    tri_i = np.unique(self.ids[self.tree.query_ball_point(pts[i], bound)])
                    if len(tri_i):
                        t = self.tri[tri_i]
                        q = np.repeat(pts[i][None], len(tri_i), axis=0)
                        d = np.linalg.norm(closest_on_triangles(q, t[:, 0], t[:, 1], t[:, 2]) - q, axis=1).min()
                        out[i] = d if d <= reach else np.inf
                break
            kk = int(min(k, n_samples))
            dk, ik = self.tree.query(pts[todo], k=kk, distance_upper_bound=reach + self.margin)
            dk, ik = dk.reshape(len(todo), -1), ik.reshape(len(todo), -1)
            ok = ik < n_samples
            tri_i = self.ids[np.where(ok, ik, 0)]
            q = np.repeat(pts[todo], kk, axis=0)
            t = self.tri[tri_i.ravel()]
            d = np.linalg.norm(closest_on_triangles(q, t[:, 0], t[:, 1], t[:, 2]) - q, axis=1)
            d = np.where(ok.ravel(), d, np.inf).reshape(len(todo), kk).min(1)
            # certified: every triangle not looked at has all its grid points beyond the
            # k-th, so it is further than that minus the margin
            sure = (dk[:, -1] >= d + self.margin) | ~ok[:, -1] | (kk >= n_samples)
            out[todo[sure]] = np.where(d[sure] <= reach, d[sure], np.inf)
            out_bound[todo[~sure]] = d[~sure]
            todo = todo[~sure]
            k *= 4
        return out


def ball_depth(centres, r, surface=None, mesh_distance=None, fallback=None):
    """How deep balls of radius r at `centres` are in the last (< 0: clear by that much,
    -inf: further than r).  On the B-spline, r less the distance to it where its closest
    point settles and `fallback(mask)` elsewhere (a bound such as the drop-cutter's
    R* - R); with no surface, r less the distance to the mesh.

    Not R* - R alone: that bounds the depth but at a jump (the ball's side meeting an end
    face) it is the jump's height, millimetres, for a ball that is in the last by a few
    microns where a move cuts the corner."""
    centres = np.atleast_2d(np.asarray(centres, float))
    if surface is None:
        return r - mesh_distance(centres, reach=r)
    depth = np.full(len(centres), np.nan)
    _, X, _, ok = surface.closest(centres)
    depth[ok] = r - np.linalg.norm(centres[ok] - X[ok], axis=1)
    if not ok.all():
        depth[~ok] = fallback(~ok)
    return depth
