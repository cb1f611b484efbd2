"""Gouge-free cutter locations of a ball-end cutter on a rotary (A-axis) last.

Machine model.  The rotary axis is the line parallel to Z through `axis` = (cx, cy) in the
canonical frame.  The cutter points at the axis from the part angle `a` (degrees): its
radial direction is u(a) = (sin a, cos a, 0), so a = 0 is the top of the last (+Y) and
a = 90 is +X.  For an angle a and an axial position z, the cutter location is the
largest centre radius R such that the ball (radius r, centre axis + R u(a) + z Z)
touches the mesh: a drop-cutter along -u(a).  `tip = R - r` is what the posts send.

Why by hand: OpenCAMLib drops only along -Z (rotating the mesh per angle and building a
kd-tree each time) and no numpy/scipy routine does a ball drop-cutter.  This is the same
exact test (every vertex, edge and facet near the ray), vectorised over all
(point, primitive) pairs: the primitives are binned once into (angular sector, z slab)
cells, each query point reads the cells it falls in, and the three contact kernels are
closed-form (vertex: sphere; edge: a quadratic for the ball touching the line;
facet: the plane offset by r, contact point inside the triangle).
"""
import numpy as np

from ..errors import InputError

_CHUNK = 3_000_000       # (point, primitive) pairs evaluated at once


def unit_radial(a_deg):
    a = np.radians(a_deg)
    return np.sin(a), np.cos(a)


def axis_from_mesh(vertices, faces):
    """The rotary axis (cx, cy): the area-weighted centroid of the surface in XY, over the
    middle 80 % of the length (the ends are where the centres or clamps hold the last)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    c = tri.mean(axis=1)
    z0, z1 = v[:, 2].min(), v[:, 2].max()
    mid = (c[:, 2] > z0 + 0.1 * (z1 - z0)) & (c[:, 2] < z1 - 0.1 * (z1 - z0))
    w = area * mid
    if w.sum() <= 0:
        w = area
    return (float(np.sum(c[:, 0] * w) / w.sum()), float(np.sum(c[:, 1] * w) / w.sum()))


def check_mesh(vertices, faces, where="mesh"):
    v = np.asarray(vertices, float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3:
        raise InputError(where, f"expected an (n, 3) vertex array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1:
        raise InputError(where, f"expected an (m, 3) triangle array, got shape {f.shape}")
    if not np.isfinite(v).all():
        raise InputError(where, "vertices contain NaN or infinity")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(where, "a triangle refers to a vertex that does not exist")
    return v, f.astype(np.int64)


def _angdiff(a, b):
    return (a - b + np.pi) % (2 * np.pi) - np.pi


def _polar_extent(pts, r):
    """Per primitive (k points each, axis-relative): middle angle, angular half-width of
    influence for a ball of radius r, z range.  A primitive whose convex hull comes within
    r of the axis influences every angle."""
    x, y = pts[..., 0], pts[..., 1]
    rho = np.hypot(x, y)
    th = np.arctan2(x, y)                 # angle of u(a) convention: atan2(x, y)
    mid = np.arctan2(np.sin(th).sum(-1), np.cos(th).sum(-1))
    span = np.abs(_angdiff(th, mid[..., None])).max(-1)
    rho_lb = rho.min(-1) * np.cos(np.minimum(span, np.pi / 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        reach = np.arcsin(np.clip(r / np.maximum(rho_lb, 1e-300), 0, 1))
    half = np.where((span < np.pi / 2 - 1e-6) & (rho_lb > r * 1.000001), span + reach, np.pi)
    zmin, zmax = pts[..., 2].min(-1), pts[..., 2].max(-1)
    return mid, half, zmin, zmax


def _bounds(pts):
    """Per primitive: the centre of its points and the radii of a circle (in XY) and of a
    sphere about it holding them (the pre-tests of _Cells.pairs)."""
    c = pts.mean(-2)
    rb = np.linalg.norm(pts[..., :2] - c[..., None, :2], axis=-1).max(-1)
    rb3 = np.linalg.norm(pts - c[..., None, :], axis=-1).max(-1)
    return c, rb, rb3


class _Cells:
    """CSR lists of primitive indices per (sector, z slab) cell."""

    def __init__(self, mid, half, zmin, zmax, r, n_sectors, z0, slab, n_slabs, cen, rb, rb3):
        sw = 2 * np.pi / n_sectors
        full = half >= np.pi - 1e-9
        # sectors whose span [s*sw - pi, (s+1)*sw - pi) meets [mid - half, mid + half]
        lo = np.floor((mid - half + np.pi) / sw).astype(np.int64)
        hi = np.floor((mid + half + np.pi) / sw).astype(np.int64)
        lo = np.where(full, 0, lo)
        hi = np.where(full, n_sectors - 1, hi)
        ns = np.minimum(hi - lo + 1, n_sectors)
        blo = np.clip(np.floor((zmin - r - z0) / slab).astype(np.int64), 0, n_slabs - 1)
        bhi = np.clip(np.floor((zmax + r - z0) / slab).astype(np.int64), 0, n_slabs - 1)
        nb = bhi - blo + 1
        count = ns * nb
        total = int(count.sum())
        prim = np.repeat(np.arange(len(mid)), count)
        k = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
        nbp = nb[prim]
        sector = (lo[prim] + k // nbp) % n_sectors
        zb = blo[prim] + k % nbp
        cell = (sector * n_slabs + zb).astype(np.int32)
        order = np.argsort(cell)
        self.items = prim[order].astype(np.int32)
        # per-entry copies for the cheap pre-test, contiguous with the lists
        it = self.items
        self.zlo, self.zhi = zmin[it] - r, zmax[it] + r
        self.cx, self.cy, self.cz = cen[it, 0], cen[it, 1], cen[it, 2]
        self.reach = rb[it] + r
        self.rb3 = rb3[it]
        self.r = r
        self.start = np.r_[0, np.cumsum(np.bincount(cell, minlength=n_sectors * n_slabs))]
        self.n_sectors, self.z0, self.slab, self.n_slabs = n_sectors, z0, slab, n_slabs

    def cell_of(self, a_rad, z):
        sw = 2 * np.pi / self.n_sectors
        s = np.floor((_angdiff(a_rad, 0.0) + np.pi) / sw).astype(np.int64) % self.n_sectors
        b = np.clip(np.floor((z - self.z0) / self.slab).astype(np.int64), 0, self.n_slabs - 1)
        return s * self.n_slabs + b

    def pairs(self, cells, sa, ca, z, best=None):
        """(point index, primitive index) for the primitives listed in each point's cell
        that pass the cheap test: z within r of the primitive's z range, and its XY
        bounding circle within r of the plane through the ray and the axis (a ball
        centred on the ray's line reaches no further sideways).  With `best` (a centre
        radius already reached at each point, e.g. from the vertices), also those whose
        bounding sphere (centre m, radius b) could push the ball further out: no point
        of it gives more than m.u + b + sqrt(r^2 - (lateral distance of m - b)^2)."""
        st, en = self.start[cells], self.start[cells + 1]
        cnt = en - st
        tot = int(cnt.sum())
        pt = np.repeat(np.arange(len(cells), dtype=np.int32), cnt)
        off = np.arange(tot) + np.repeat(st - (np.cumsum(cnt) - cnt), cnt)
        zp = z[pt]
        keep = zp >= self.zlo[off]
        keep &= zp <= self.zhi[off]
        pt, off = pt[keep], off[keep]
        cx, cy, reach = self.cx[off], self.cy[off], self.reach[off]
        s, c = sa[pt], ca[pt]
        side = cx * c - cy * s
        keep = np.abs(side) <= reach
        if best is not None:
            pt, off, side, s, c = pt[keep], off[keep], side[keep], s[keep], c[keep]
            b = self.rb3[off]
            lat = np.maximum(np.sqrt(side * side + (self.cz[off] - z[pt]) ** 2) - b, 0.0)
            room = self.r * self.r - lat * lat
            bound = self.cx[off] * s + self.cy[off] * c + b + np.sqrt(np.maximum(room, 0.0))
            keep = (room >= 0.0) & (bound >= best[pt] - 1e-9)
        return pt[keep], self.items[off[keep]]


class DropCutter:
    """Exact radial drop-cutter of a ball of `radius` on a triangle mesh.

    Build once per mesh and radius (binning costs about as much as a few thousand
    cutter locations), then call `centre_radius(a_deg, z)` on any points.
    """

    def __init__(self, vertices, faces, radius, axis=None, sector_deg=4.0, slab=None):
        v, f = check_mesh(vertices, faces)
        if not np.isfinite(radius) or radius <= 0:
            raise InputError("tool", f"ball radius must be > 0 mm (got {radius})")
        self.r = r = float(radius)
        self.axis = tuple(axis) if axis is not None else axis_from_mesh(v, f)
        v = v - np.array([self.axis[0], self.axis[1], 0.0])
        # duplicate triangles and unused vertices out; edges once each (integer keys:
        # np.unique on rows is several times slower)
        nv = len(v)
        fs = np.sort(f, axis=1)
        f = f[np.unique((fs[:, 0] * nv + fs[:, 1]) * nv + fs[:, 2], return_index=True)[1]]
        used = np.unique(f)
        remap = np.full(len(v), -1, np.int64)
        remap[used] = np.arange(len(used))
        self.v = v = v[used]
        self.f = f = remap[f]
        nv = len(v)
        e = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        key = np.unique(e[:, 0] * nv + e[:, 1])
        self.e = e = np.c_[key // nv, key % nv]
        self.zlim = (float(v[:, 2].min()), float(v[:, 2].max()))
        # per-primitive constants of the kernels
        self.rho2 = np.einsum("ij,ij->i", v[:, :2], v[:, :2])
        P, Q = v[e[:, 0]], v[e[:, 1]]
        self.eP, self.ed = P, Q - P
        self.eL2 = np.einsum("ij,ij->i", self.ed, self.ed)
        self.ePd = np.einsum("ij,ij->i", P, self.ed)
        self.eP2 = np.einsum("ij,ij->i", P, P)
        A, B, C = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        n = np.cross(B - A, C - A)
        nn = np.linalg.norm(n, axis=1)
        good = nn > 1e-12
        self.f = f = f[good]
        A, B, C, n, nn = A[good], B[good], C[good], n[good], nn[good]
        self.fn = n / nn[:, None]
        self.fA = A
        self.fd = np.einsum("ij,ij->i", self.fn, A)
        # dual basis in the triangle's plane: lambda_1 = (p - A).g1, lambda_2 = (p - A).g2
        e1, e2 = B - A, C - A
        g11, g12, g22 = (np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2),
                         np.einsum("ij,ij->i", e2, e2))
        det = g11 * g22 - g12 * g12
        self.g1 = (g22[:, None] * e1 - g12[:, None] * e2) / det[:, None]
        self.g2 = (g11[:, None] * e2 - g12[:, None] * e1) / det[:, None]
        # cells
        n_sectors = max(int(round(360.0 / sector_deg)), 1)
        slab = float(slab) if slab else r
        z0 = self.zlim[0] - r
        n_slabs = int(np.ceil((self.zlim[1] + r - z0) / slab)) + 1
        self._grid = (r, n_sectors, z0, slab, n_slabs)
        self._prims = {"v": v[:, None, :], "e": v[e], "f": v[f]}
        self.cells = {k: _Cells(*_polar_extent(p, r), *self._grid, *_bounds(p))
                      for k, p in self._prims.items()}

    # -- kernels: centre radius H of the ball touching a primitive, -inf where it does not
    def _vertex(self, si, ci, z0, k):
        p = self.v[k]
        h = p[:, 0] * si + p[:, 1] * ci
        d2 = self.rho2[k] - h * h + (p[:, 2] - z0) ** 2
        out = h + np.sqrt(np.maximum(self.r ** 2 - d2, 0.0))
        return np.where(d2 <= self.r ** 2, out, -np.inf)

    def _edge(self, si, ci, z0, k):
        P, d, L2 = self.eP[k], self.ed[k], self.eL2[k]
        hP = P[:, 0] * si + P[:, 1] * ci
        ue = d[:, 0] * si + d[:, 1] * ci
        D0e = z0 * d[:, 2] - self.ePd[k]
        D02 = self.eP2[k] - 2 * z0 * P[:, 2] + z0 * z0
        a = 1.0 - ue * ue / L2
        b = -hP - ue * D0e / L2
        c = D02 - D0e * D0e / L2 - self.r ** 2
        disc = b * b - a * c
        ok = (a > 1e-12) & (disc >= 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            H = (-b + np.sqrt(np.maximum(disc, 0.0))) / np.where(ok, a, 1.0)
            t = (H * ue + D0e) / L2
        ok &= (t >= 0.0) & (t <= 1.0)
        return np.where(ok, H, -np.inf)

    def _facet(self, si, ci, z0, k):
        n = self.fn[k]
        nh = n[:, 0] * si + n[:, 1] * ci
        sgn = np.where(nh >= 0, 1.0, -1.0)
        nh = nh * sgn
        ok = nh > 1e-9
        with np.errstate(invalid="ignore", divide="ignore"):
            H = (self.r + sgn * (self.fd[k] - n[:, 2] * z0)) / np.where(ok, nh, 1.0)
        rs = self.r * sgn
        A = self.fA[k]
        px = H * si - rs * n[:, 0] - A[:, 0]
        py = H * ci - rs * n[:, 1] - A[:, 1]
        pz = z0 - rs * n[:, 2] - A[:, 2]
        g1, g2 = self.g1[k], self.g2[k]
        l1 = px * g1[:, 0] + py * g1[:, 1] + pz * g1[:, 2]
        l2 = px * g2[:, 0] + py * g2[:, 1] + pz * g2[:, 2]
        eps = -1e-12
        ok &= (l1 >= eps) & (l2 >= eps) & (l1 + l2 <= 1 - eps)
        return np.where(ok, H, -np.inf)

    def centre_radius(self, a_deg, z, floor=-np.inf, contact=False):
        """Ball-centre radius at each (a_deg, z) pair (broadcast); `floor` where nothing
        is touched (e.g. beyond the ends).  With `contact`, also the point of the mesh
        the ball touches there ((..., 3), nan where it touches nothing)."""
        a_deg, z = np.broadcast_arrays(np.asarray(a_deg, float), np.asarray(z, float))
        shape = a_deg.shape
        a = np.radians(a_deg.ravel())
        z = z.ravel()
        # points in cell order: the lists they read are then contiguous in memory
        order = np.argsort(self.cells["f"].cell_of(a, z), kind="stable")
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        a, z = a[order], z[order]
        best, kind, prim = self._drop(a, z, track=contact)
        near_axis = np.flatnonzero(best < self.r)
        if len(near_axis):
            b2, k2, p2 = self._drop(a[near_axis], z[near_axis], behind=True, track=contact)
            up = b2 > best[near_axis]
            best[near_axis[up]] = b2[up]
            if contact:
                kind[near_axis[up]], prim[near_axis[up]] = k2[up], p2[up]
        R = np.maximum(best[inv], floor).reshape(shape)
        if not contact:
            return R
        b = np.where(np.isfinite(best), best, 0.0)
        c = np.c_[b * np.sin(a), b * np.cos(a), z]
        return R, self._contact(c, kind, prim)[inv].reshape(shape + (3,))

    def _contact(self, c, kind, prim):
        """The point of the winning primitive nearest to each ball centre c."""
        out = np.full((len(c), 3), np.nan)
        k = kind == 0
        out[k] = self.v[prim[k]]
        k = np.flatnonzero(kind == 1)
        if len(k):
            P, d = self.eP[prim[k]], self.ed[prim[k]]
            t = np.clip(np.einsum("ij,ij->i", c[k] - P, d) / self.eL2[prim[k]], 0.0, 1.0)
            out[k] = P + t[:, None] * d
        k = np.flatnonzero(kind == 2)
        if len(k):
            n = self.fn[prim[k]]
            out[k] = c[k] - np.einsum("ij,ij->i", c[k] - self.fA[prim[k]], n)[:, None] * n
        return out

    def _drop(self, a, z, behind=False, track=False):
        """Best centre radius over the primitives listed for angle a, or with `behind`
        for a + 180 deg: those behind the axis, which a ball centred within r of the axis
        can touch (the lists are the same, read half a turn on).  Returns (best, kind,
        primitive): with `track`, which primitive gave it (kind 0 vertex, 1 edge, 2
        facet, -1 none), else None, None."""
        best = np.full(len(a), -np.inf)
        win_kind = np.full(len(a), -1, np.int8) if track else None
        win_prim = np.zeros(len(a), np.int64) if track else None
        sa, ca = np.sin(a), np.cos(a)
        for code, (kind, kernel) in enumerate((("v", self._vertex), ("e", self._edge), ("f", self._facet))):
            cells = self.cells[kind]
            cid = cells.cell_of(a + np.pi if behind else a, z)
            cnt = cells.start[cid + 1] - cells.start[cid]
            csum = np.cumsum(cnt)
            cuts = np.searchsorted(csum, np.arange(_CHUNK, int(csum[-1]) if len(csum) else 0, _CHUNK))
            edges = np.unique(np.r_[0, cuts, len(a)])
            for lo, hi in zip(edges[:-1], edges[1:]):
                sl = slice(lo, hi)
                # vertices first: their contacts are real, so edges and facets that
                # cannot beat them are culled before their kernels run
                pt, prim = cells.pairs(cid[sl], sa[sl], ca[sl], z[sl], None if kind == "v" else best[sl])
                if not len(pt):
                    continue
                H = kernel(sa[sl][pt], ca[sl][pt], z[sl][pt], prim)
                c = np.bincount(pt, minlength=hi - lo)
                m = np.full(hi - lo, -np.inf)
                nz = c > 0
                m[nz] = np.maximum.reduceat(H, (np.cumsum(c) - c)[nz])
                if track:
                    won = (H == m[pt]) & (H > best[sl][pt])
                    win_kind[lo + pt[won]] = code
                    win_prim[lo + pt[won]] = prim[won]
                best[sl] = np.maximum(best[sl], m)
        return best, win_kind, win_prim

    def tip_radius(self, a_deg, z, floor=-np.inf):
        """Cutter-tip radius (centre - r): what OpenCAMLib calls the CL point."""
        return self.centre_radius(a_deg, z, floor) - self.r


def stub_centre_radius(z, radius, z_from, z_to, stub_radius):
    """Ball-centre radius over a clamp stub (a cylinder of `stub_radius` about the axis
    from z_from to z_to), closed form: on the cylinder r + stub_radius, past its rim the
    ball touches the rim circle."""
    z = np.asarray(z, float)
    dz = np.maximum(np.maximum(z_from - z, z - z_to), 0.0)
    out = stub_radius + np.sqrt(np.maximum(radius ** 2 - dz ** 2, 0.0))
    return np.where(dz <= radius, out, -np.inf)
