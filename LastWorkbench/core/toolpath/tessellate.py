"""A last's B-spline surface as a triangle mesh whose every facet is within `tol` of it.

The toolpath is computed and checked on a mesh, so the mesh is the design surface as
far as the cutter knows: a facet that sags 0.2 mm inside the surface lets the ball dig
0.2 mm into the real last, and a dent of the mesh is reported as material left.
OCCT's mesher (FreeCAD's MeshPart, LinearDeflection 0.05 mm) left facets up to 0.24 mm
off a custom last's surface: long slivers across the feather edge and the end caps.
Here the surface is split in parameter space where it bends (a cell is halved in u or
in v while the surface at its mid-edges stands more than tol / 2 off the chord), the
cells are triangulated (two triangles, or a fan about the cell's centre where a finer
neighbour puts nodes on its edge, so the mesh has no cracks), and every triangle is
checked at its centroid and mid-edges against the surface; a cell with a triangle
further off than `tol` is split again.  The surface is the one a last has
(core/skin.py): periodic in u around the last, clamped in v along it, non-rational; an
end row of coincident poles (skin.close_ends: the heel point, the toe tip) becomes one
vertex, an open end a planar fan cap.

Why by hand: scipy evaluates the B-spline bases (BSpline.design_matrix) but has no
surface mesher; OCCT's is the one that sags.
"""
import numpy as np

from ..errors import InputError

_L = 20                      # lattice depth: a base cell splits at most 2^(L-1) times


class _Lattice:
    """Integer coordinates of the cells: base intervals (the knot spans) split 2^L."""

    def __init__(self, u_base, v_base):
        self.ub, self.vb = np.asarray(u_base, float), np.asarray(v_base, float)
        self.M = 1 << _L
        self.NU = (len(self.ub) - 1) * self.M
        self.NV = (len(self.vb) - 1) * self.M

    def param(self, i, j):
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        bi = np.minimum(i // self.M, len(self.ub) - 2)
        bj = np.minimum(j // self.M, len(self.vb) - 2)
        u = self.ub[bi] + (i - bi * self.M) / self.M * (self.ub[bi + 1] - self.ub[bi])
        v = self.vb[bj] + (j - bj * self.M) / self.M * (self.vb[bj + 1] - self.vb[bj])
        return u, v


def _split(cells, su, sv):
    """Children of the cells (I0, I1, J0, J1) halved in u where su, in v where sv."""
    I0, I1, J0, J1 = cells.T
    out = [cells[~(su | sv)]]
    for mu in (False, True):
        for mv in (False, True):
            if not (mu or mv):
                continue
            k = (su == mu) & (sv == mv)
            if not k.any():
                continue
            i0, i1, j0, j1 = I0[k], I1[k], J0[k], J1[k]
            iu = [(i0, i1)] if not mu else [(i0, (i0 + i1) // 2), ((i0 + i1) // 2, i1)]
            jv = [(j0, j1)] if not mv else [(j0, (j0 + j1) // 2), ((j0 + j1) // 2, j1)]
            for a, b in iu:
                for c, d in jv:
                    out.append(np.c_[a, b, c, d])
    return np.vstack(out)


def _off_chord(m, a, b):
    """Distance of m from the line through a and b (the sag; motion along the chord, a
    parametrisation's uneven speed, is no deviation)."""
    d = b - a
    w = m - a
    L2 = np.maximum(np.einsum("...k,...k->...", d, d), 1e-300)
    t = np.einsum("...k,...k->...", w, d) / L2
    return np.linalg.norm(w - t[..., None] * d, axis=-1)


def _chord_errors(S, lat, cells):
    """Sag of the surface from the cells' edges: along u (bottom and top edges and the
    middle line), along v (left, right, middle), and of the centre from the plane of the
    corners (normal: the cross product of the diagonals)."""
    I0, I1, J0, J1 = cells.T
    Im, Jm = (I0 + I1) // 2, (J0 + J1) // 2
    ii = np.stack([I0, Im, I1], 1)
    jj = np.stack([J0, Jm, J1], 1)
    u, v = lat.param(ii[:, :, None].repeat(3, 2), jj[:, None, :].repeat(3, 1))
    X = S(u, v).reshape(len(cells), 3, 3, 3)                   # [i, j] 3x3 grid
    eu = _off_chord(X[:, 1], X[:, 0], X[:, 2]).max(1)
    ev = _off_chord(X[:, :, 1], X[:, :, 0], X[:, :, 2]).max(1)
    n = np.cross(X[:, 2, 2] - X[:, 0, 0], X[:, 0, 2] - X[:, 2, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    corners = 0.25 * (X[:, 0, 0] + X[:, 0, 2] + X[:, 2, 0] + X[:, 2, 2])
    ec = np.abs(np.einsum("ik,ik->i", X[:, 1, 1] - corners, n))
    return eu, ev, ec


def _ranges(keys, lo, hi):
    a = np.searchsorted(keys, lo, side="left")
    b = np.searchsorted(keys, hi, side="right")
    return a, np.maximum(b, a)


def _triangulate(lat, cells, S):
    """Crack-free triangles over the leaf cells: (vertex lattice coords (n, 2), faces)."""
    I0, I1, J0, J1 = cells.T
    NU = lat.NU
    corners = np.vstack([np.c_[I0, J0], np.c_[I1, J0], np.c_[I1, J1], np.c_[I0, J1]])
    corners[:, 0] %= NU
    verts = np.unique(corners, axis=0)
    W = np.int64(lat.NV + 2)
    # horizontal lookup: key = j * (NU + 1) + i, with the seam (i = 0) also at i = NU
    seam = verts[verts[:, 0] == 0]
    vh = np.vstack([verts, np.c_[np.full(len(seam), NU), seam[:, 1]]])
    hkey = np.sort(vh[:, 1] * (NU + 1) + vh[:, 0])
    vkey = np.sort(vh[:, 0] * W + vh[:, 1])
    # hanging nodes strictly inside each edge
    bot = _ranges(hkey, J0 * (NU + 1) + I0 + 1, J0 * (NU + 1) + I1 - 1)
    top = _ranges(hkey, J1 * (NU + 1) + I0 + 1, J1 * (NU + 1) + I1 - 1)
    rgt = _ranges(vkey, I1 * W + J0 + 1, I1 * W + J1 - 1)
    lft = _ranges(vkey, I0 * W + J0 + 1, I0 * W + J1 - 1)
    nh = sum(b - a for a, b in (bot, top, rgt, lft))
    plain = nh == 0
    tris, owner = [], []
    # plain cells: two triangles, cut along the shorter diagonal in 3D
    p = np.flatnonzero(plain)
    if len(p):
        c = [np.c_[I0[p], J0[p]], np.c_[I1[p], J0[p]], np.c_[I1[p], J1[p]], np.c_[I0[p], J1[p]]]
        X = [S(*lat.param(q[:, 0], q[:, 1])) for q in c]
        d02 = np.linalg.norm(X[0] - X[2], axis=1)
        d13 = np.linalg.norm(X[1] - X[3], axis=1)
        alt = d13 < d02
        t1 = np.where(alt[:, None, None], np.stack([c[0], c[1], c[3]], 1), np.stack([c[0], c[1], c[2]], 1))
        t2 = np.where(alt[:, None, None], np.stack([c[1], c[2], c[3]], 1), np.stack([c[0], c[2], c[3]], 1))
        tris += [t1, t2]
        owner += [p, p]
    # cells with nodes on their edges: a fan about the centre over the boundary, counter-
    # clockwise in (u, v): bottom (i up), right (j up), top (i down), left (j down)
    h = np.flatnonzero(~plain)
    for k in h:
        i0, i1, j0, j1 = I0[k], I1[k], J0[k], J1[k]
        b = hkey[bot[0][k]:bot[1][k]] - j0 * (NU + 1)
        r = vkey[rgt[0][k]:rgt[1][k]] - i1 * W
        t = hkey[top[0][k]:top[1][k]] - j1 * (NU + 1)
        lf = vkey[lft[0][k]:lft[1][k]] - i0 * W
        ring = np.vstack([[[i0, j0]], np.c_[b, np.full(len(b), j0)], [[i1, j0]],
                          np.c_[np.full(len(r), i1), r], [[i1, j1]],
                          np.c_[t[::-1], np.full(len(t), j1)], [[i0, j1]],
                          np.c_[np.full(len(lf), i0), lf[::-1]]])
        centre = np.array([(i0 + i1) // 2, (j0 + j1) // 2])
        m = len(ring)
        tris.append(np.stack([np.repeat(centre[None], m, 0), ring, np.roll(ring, -1, 0)], 1))
        owner.append(np.full(m, k))
    T = np.concatenate(tris).reshape(-1, 2)                     # lattice coords, 3 per tri
    T[:, 0] %= NU
    V, inv = np.unique(T, axis=0, return_inverse=True)
    return V, inv.reshape(-1, 3), np.concatenate(owner)


def _triangle_errors(S, lat, V, X, F):
    """Largest distance of the surface from each facet's plane, at the surface points of
    the facet's parametric centroid and mid-edges."""
    uv = np.c_[lat.param(V[:, 0], V[:, 1])]
    u, v = uv[:, 0][F], uv[:, 1][F]
    # unwrap u across the seam within each triangle
    per = lat.ub[-1] - lat.ub[0]
    u = np.where(u - u.min(1, keepdims=True) > 0.5 * per, u - per, u)
    T = X[F]
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    err = np.zeros(len(F))
    for w in ((1 / 3, 1 / 3, 1 / 3), (0.5, 0.5, 0), (0, 0.5, 0.5), (0.5, 0, 0.5)):
        pt = S(u @ np.asarray(w), v @ np.asarray(w))
        err = np.maximum(err, np.abs(np.einsum("ik,ik->i", pt - T[:, 0], n)))
    return err


def tessellate(S, tol=0.01, max_rounds=40, cap_open_ends=True, end_merge=12):
    """(vertices, faces, max facet deviation) of the surface S within `tol` mm.

    Base cells are the knot spans; cells are halved along u or v while their mid-edge
    deviation exceeds tol / 2, then every triangle is checked and the cells of those
    further off than tol are halved again."""
    if not (tol > 0):
        raise InputError("mesh tolerance", f"must be > 0 mm (got {tol})")
    u_base = np.unique(S.u_knots)
    v_base = np.unique(S.v_knots)
    lat = _Lattice(u_base, v_base)
    nb_u, nb_v = len(u_base) - 1, len(v_base) - 1
    cells = []
    for j in range(nb_v):
        # next to an end closed on a point every u column converges on it: wider base
        # cells there (split again where the surface needs it), else thousands of slivers
        # crowd the axis, where every one of them is in every angle's list of the
        # drop-cutter
        w = end_merge if ((j == 0 and S.closed_ends[0]) or (j == nb_v - 1 and S.closed_ends[1])) else 1
        w = w if nb_u % w == 0 else 1
        i = np.arange(0, nb_u, w)
        cells.append(np.c_[i * lat.M, (i + w) * lat.M, np.full(len(i), j * lat.M), np.full(len(i), (j + 1) * lat.M)])
    cells = np.vstack(cells).astype(np.int64)
    active = np.ones(len(cells), bool)
    for _ in range(max_rounds):
        idx = np.flatnonzero(active)
        if not len(idx):
            break
        eu, ev, ec = _chord_errors(S, lat, cells[idx])
        wide_u = cells[idx, 1] - cells[idx, 0] >= 4
        wide_v = cells[idx, 3] - cells[idx, 2] >= 4
        su = ((eu > 0.5 * tol) | (ec > 0.5 * tol)) & wide_u
        sv = ((ev > 0.5 * tol) | (ec > 0.5 * tol)) & wide_v
        go = su | sv
        if not go.any():
            break
        done = cells[~active]
        kids = _split(cells[idx[go]], su[go], sv[go])
        cells = np.vstack([done, cells[idx[~go]], kids])
        active = np.r_[np.zeros(len(done) + (~go).sum(), bool), np.ones(len(kids), bool)]
    for _ in range(max_rounds):
        V, F, owner = _triangulate(lat, cells, S)
        X = S(*lat.param(V[:, 0], V[:, 1]))
        err = _triangle_errors(S, lat, V, X, F)
        bad = err > tol
        if not bad.any():
            break
        hit = np.zeros(len(cells), bool)
        hit[owner[bad]] = True
        wide_u = cells[:, 1] - cells[:, 0] >= 4
        wide_v = cells[:, 3] - cells[:, 2] >= 4
        su, sv = hit & wide_u, hit & wide_v
        if not (su | sv).any():
            break
        cells = _split(cells, su, sv)
    return _weld(S, lat, V, X, F, cap_open_ends) + (float(err.max()) if len(err) else 0.0,)


def _weld(S, lat, V, X, F, cap_open_ends):
    """One vertex for a closed end's coincident row; degenerate triangles out; planar fan
    caps on open ends."""
    idx = np.arange(len(V))
    extra = []
    for end, j_end in ((0, 0), (1, lat.NV)):
        row = np.flatnonzero(V[:, 1] == j_end)
        if not len(row):
            continue
        if S.closed_ends[end]:
            idx[row] = row[0]
        elif cap_open_ends:
            ring = row[np.argsort(V[row, 0])]
            c = len(X) + len(extra)
            extra.append(X[ring].mean(0))
            fan = np.c_[np.full(len(ring), c), np.roll(ring, -1), ring]
            F = np.vstack([F, fan if end == 0 else fan[:, [0, 2, 1]]])
    if extra:
        X = np.vstack([X, extra])
        idx = np.r_[idx, len(V) + np.arange(len(extra))]
    F = idx[F]
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    F = F[keep]
    used, F = np.unique(F, return_inverse=True)
    return X[used], F.reshape(-1, 3)
