"""The last's B-spline surface: evaluation, derivatives and closest points.

The cutter must touch the last's surface, not a mesh of it: a facet chord lies inside a
convex surface by its sag, and a ball resting on the mesh digs that deep into the real
last (0.054 mm on a 0.05 mm mesh).  The drop-cutter therefore finds its contact on the
mesh and finishes it here, on the surface (surface_drop.py); the stock simulation
measures against the surface the same way.

The surface is the one a last has (core/skin.py): periodic in u around the last, clamped
in v along it, non-rational.

Why by hand: scipy evaluates B-spline bases (BSpline.design_matrix) but in the version
Debian 12 ships (1.10) not their derivatives, and has no closest-point search on a
tensor surface; the basis derivatives are the NURBS Book's algorithm A2.3, vectorised
over points.
"""
import numpy as np
from scipy.interpolate import BSpline
from scipy.spatial import cKDTree

from ..errors import InputError


def basis_derivatives(t, k, x, n_der):
    """(span, ders): the knot span of each x (the basis functions N_{span-k..span} are
    the non-zero ones) and their derivatives 0..n_der, shape (m, n_der + 1, k + 1)."""
    x = np.asarray(x, float)
    m = len(x)
    n_poles = len(t) - k - 1
    span = np.clip(np.searchsorted(t, x, side="right") - 1, k, n_poles - 1)
    ndu = np.zeros((m, k + 1, k + 1))
    ndu[:, 0, 0] = 1.0
    left = np.zeros((m, k + 1))
    right = np.zeros((m, k + 1))
    for j in range(1, k + 1):
        left[:, j] = x - t[span + 1 - j]
        right[:, j] = t[span + j] - x
        saved = np.zeros(m)
        for r in range(j):
            ndu[:, j, r] = right[:, r + 1] + left[:, j - r]
            temp = ndu[:, r, j - 1] / ndu[:, j, r]
            ndu[:, r, j] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        ndu[:, j, j] = saved
    ders = np.zeros((m, n_der + 1, k + 1))
    ders[:, 0, :] = ndu[:, :, k]
    a = np.zeros((m, 2, k + 1))
    for r in range(k + 1):
        s1, s2 = 0, 1
        a[:, 0, 0] = 1.0
        for kk in range(1, n_der + 1):
            d = np.zeros(m)
            rk, pk = r - kk, k - kk
            if r >= kk:
                a[:, s2, 0] = a[:, s1, 0] / ndu[:, pk + 1, rk]
                d = a[:, s2, 0] * ndu[:, rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = kk - 1 if r - 1 <= pk else k - r
            for j in range(j1, j2 + 1):
                a[:, s2, j] = (a[:, s1, j] - a[:, s1, j - 1]) / ndu[:, pk + 1, rk + j]
                d = d + a[:, s2, j] * ndu[:, rk + j, pk]
            if r <= pk:
                a[:, s2, kk] = -a[:, s1, kk - 1] / ndu[:, pk + 1, r]
                d = d + a[:, s2, kk] * ndu[:, r, pk]
            ders[:, kk, r] = d
            s1, s2 = s2, s1
    f = float(k)
    for kk in range(1, n_der + 1):
        ders[:, kk, :] *= f
        f *= k - kk
    return span, ders


class Surface:
    """A non-rational tensor B-spline surface, periodic in u (around), clamped in v."""

    def __init__(self, poles, u_knots, u_mults, v_knots, v_mults, u_degree=3, v_degree=3):
        P = np.asarray(poles, float)
        if P.ndim != 3 or P.shape[2] != 3:
            raise InputError("surface", f"poles must be (nu, nv, 3), got {P.shape}")
        uk, um = np.asarray(u_knots, float), np.asarray(u_mults, int)
        vk, vm = np.asarray(v_knots, float), np.asarray(v_mults, int)
        self.du, self.dv = int(u_degree), int(v_degree)
        nu, nv = P.shape[:2]
        if np.any(um != 1) or len(uk) != nu + 1:
            raise InputError("surface", "u must be periodic with simple knots (one per pole, plus the period's end)")
        tv = np.repeat(vk, vm)
        if len(tv) != nv + self.dv + 1:
            raise InputError("surface", "v knots and poles do not match (clamped: poles + degree + 1 knots)")
        per = uk[-1] - uk[0]
        self.tu = np.r_[uk[-1 - self.du:-1] - per, uk, uk[1:1 + self.du] + per]
        self.tv = tv
        self.poles = P
        self.u_mults, self.v_mults = um, vm
        self.P = np.concatenate([P, P[:self.du]], axis=0)     # wrapped in u
        self.nu = nu
        self.u_knots, self.v_knots = uk, vk
        self.u_range = (float(uk[0]), float(uk[-1]))
        self.v_range = (float(vk[0]), float(vk[-1]))
        ends = P[:, [0, -1], :]
        spread = np.linalg.norm(ends - ends.mean(axis=0, keepdims=True), axis=2).max(axis=0)
        self.closed_ends = tuple(bool(x < 1e-7) for x in spread)    # (v start, v end)
        self._seeds = {}
        self._poles = {}
        self._outward = None

    @classmethod
    def from_skin_net(cls, net):
        """core.skin.SkinNet: poles (nv, nu, 3), periodic uniform u, clamped v."""
        return cls(np.transpose(net.poles, (1, 0, 2)), net.u_knots, np.ones(len(net.u_knots), int),
                   net.v_knots, net.v_mults, net.degree_u, net.degree_v)

    def transformed(self, rotation, origin):
        """The same surface in a frame where p' = rotation (p - origin) (an affine map of
        a B-spline is the B-spline of the mapped poles)."""
        P = (self.poles - np.asarray(origin, float)) @ np.asarray(rotation, float).T
        return Surface(P, self.u_knots, self.u_mults, self.v_knots, self.v_mults, self.du, self.dv)

    def _wrap(self, u, v):
        u0, u1 = self.u_range
        return u0 + np.mod(u - u0, u1 - u0), np.clip(v, *self.v_range)

    def __call__(self, u, v, chunk=200_000):
        u = np.asarray(u, float).ravel()
        v = np.asarray(v, float).ravel()
        out = np.empty((len(u), 3))
        for lo in range(0, len(u), chunk):
            uu, vv = self._wrap(u[lo:lo + chunk], v[lo:lo + chunk])
            bu = BSpline.design_matrix(uu, self.tu, self.du)
            bv = BSpline.design_matrix(vv, self.tv, self.dv)
            m = len(uu)
            wu, iu = bu.data.reshape(m, -1), bu.indices.reshape(m, -1)
            wv, iv = bv.data.reshape(m, -1), bv.indices.reshape(m, -1)
            G = self.P[iu[:, :, None], iv[:, None, :]]              # (m, du+1, dv+1, 3)
            out[lo:lo + chunk] = np.einsum("ma,mb,mabk->mk", wu, wv, G)
        return out

    def derivatives(self, u, v):
        """S, Su, Sv, Suu, Suv, Svv at the points (each (m, 3)); u wraps, v is clipped."""
        uu, vv = self._wrap(np.asarray(u, float).ravel(), np.asarray(v, float).ravel())
        su, Bu = basis_derivatives(self.tu, self.du, uu, 2)
        sv, Bv = basis_derivatives(self.tv, self.dv, vv, 2)
        iu = su[:, None] - self.du + np.arange(self.du + 1)
        iv = sv[:, None] - self.dv + np.arange(self.dv + 1)
        G = self.P[iu[:, :, None], iv[:, None, :]]                  # (m, du+1, dv+1, 3)
        T = [np.einsum("ma,mabk->mbk", Bu[:, a], G) for a in range(3)]  # u contracted
        return [np.einsum("mb,mbk->mk", Bv[:, b], T[a])
                for a, b in ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))]

    def onto(self, P, N, reach=0.2):
        """Points near the surface (a mesh's, with its outward normals N) moved to their
        foot points, with the surface's unit normal outward; where the search does not
        settle (a closed end's pole, an open end's rim) or lands further than `reach` mm
        away (another part of the surface), P and N stay.

        Outward is the surface's own side on a closed surface (outward_sign), not each
        facet's: on the demo's last the mesher folded a few facets at the heel end face
        (normals along +z on a face whose outside is -z), and the check, turned by them,
        measured along the wrong side: a 6.0 mm "gouge" where the ball is 0.005 mm
        clear.  An open surface has no inside; there N decides."""
        uv, X, _, ok = self.closest(P)
        ok &= np.linalg.norm(X - P, axis=1) <= reach
        Xu, Xv = self.derivatives(uv[:, 0], uv[:, 1])[1:3]
        n = np.cross(Xu, Xv)
        nn = np.linalg.norm(n, axis=1)
        ok &= nn > 1e-12
        n = n / np.where(ok, nn, 1.0)[:, None]
        if all(self.closed_ends):
            n *= self.outward_sign()
        else:
            n *= np.where(_dot(n, N) < 0, -1.0, 1.0)[:, None]
        return np.where(ok[:, None], X, P), np.where(ok[:, None], n, N)

    def outward_sign(self, per_span=8):
        """+1 where Xu x Xv points out of the closed surface, -1 where in: the sign of
        the volume it encloses (divergence theorem, V = 1/3 of the integral of X . n dA,
        midpoint rule on `per_span` points a knot span each way)."""
        if self._outward is None:
            def mids(knots, n):
                k = np.unique(knots)
                t = (np.arange(n) + 0.5) / n
                return (k[:-1, None] + np.diff(k)[:, None] * t).ravel(), \
                    np.repeat(np.diff(k) / n, n)
            u, wu = mids(self.u_knots, per_span)
            v, wv = mids(self.v_knots, per_span)
            U, V = np.meshgrid(u, v, indexing="ij")
            X, Xu, Xv = self.derivatives(U.ravel(), V.ravel())[:3]
            vol = (_dot(X, np.cross(Xu, Xv)) * np.outer(wu, wv).ravel()).sum() / 3.0
            self._outward = 1.0 if vol >= 0 else -1.0
        return self._outward

    # -- closest points -------------------------------------------------------------------

    def seeds(self, per_span=12):
        """A k-d tree over surface points `per_span` to a knot span each way, and their
        (u, v): where a closest-point search starts.  Built once per density.

        Use a coarse one (4) for points well off the surface (a ball centre): a k-d
        tree's nearest-neighbour search explores more nodes the further the point is
        from the cloud, 94 us per query on a last's 2M seeds at 5 mm against 6 us on
        its 222k seeds at per_span 4 (3 us and 1 us for points on the surface)."""
        if per_span not in self._seeds:
            ub, vb = np.unique(self.u_knots), np.unique(self.v_knots)
            fu = np.arange(per_span) / per_span
            us = (ub[:-1, None] + fu * np.diff(ub)[:, None]).ravel()
            fv = np.arange(per_span + 1) / per_span
            vs = np.unique((vb[:-1, None] + fv * np.diff(vb)[:, None]).ravel())
            U, V = np.meshgrid(us, vs, indexing="ij")
            uv = np.c_[U.ravel(), V.ravel()]
            self._seeds[per_span] = (cKDTree(self(uv[:, 0], uv[:, 1])), uv)
        return self._seeds[per_span]

    def even_samples(self, spacing, keep, rows=4001, cols=64):
        """Surface points about `spacing` mm apart over the surface itself, where
        `keep(points)` (a mask) holds: (points (m, 3), uv (m, 2)).

        Seeds per knot span are even in the parameters, not on the surface: near a
        last's heel point a unit of v is 14 mm against 1 mm along the leg, so 12 seeds
        a span lie 0.3 mm apart there and 0.015 mm apart round u.  Here a coarse
        `cols` x `rows` grid measures the longest |dS| per step each way, and the v
        step follows it band by band, and each row gets as many points round u as its
        longest step needs."""
        u0, u1 = self.u_range
        vv = np.linspace(*self.v_range, rows)
        U, V = np.meshgrid(np.linspace(u0, u1, cols, endpoint=False), vv, indexing="ij")
        X = self(U.ravel(), V.ravel()).reshape(cols, rows, 3)
        band = keep(X.reshape(-1, 3)).reshape(cols, rows).any(axis=0)
        band = band[:-1] | band[1:]                       # the row intervals touching it
        if not band.any():
            return np.zeros((0, 3)), np.zeros((0, 2))
        step_v = np.linalg.norm(np.diff(X, axis=1), axis=2).max(axis=0)      # mm per row step
        n = np.maximum(np.ceil(step_v[band] / spacing).astype(int), 1)
        vs = np.r_[_split(vv[:-1][band], np.diff(vv)[band], n), vv[1:][band][-1]]
        # round u: as many points per fine row as its band's longest u step needs
        step_u = np.linalg.norm(np.roll(X, -1, axis=0) - X, axis=2).max(axis=0)   # per coarse row
        row = np.minimum(np.searchsorted(vv, vs, side="right") - 1, rows - 2)
        nu = np.maximum(np.ceil(np.maximum(step_u[row], step_u[row + 1]) * cols / spacing).astype(int), 8)
        uv = np.c_[_split(np.full(len(nu), u0), np.full(len(nu), u1 - u0), nu), np.repeat(vs, nu)]
        P = self(uv[:, 0], uv[:, 1])
        k = keep(P)
        return P[k], uv[k]

    def closest(self, points, uv=None, iterations=30, chunk=100_000, per_span=12):
        """Foot points of `points` on the surface by Newton's method on the squared
        distance, from `uv` or from the nearest seed: (uv (m, 2), foot (m, 3), normal
        (m, 3) unit, from the foot towards the point, converged (m,) bool).

        A point whose foot lands on an open end's rim, on a closed end's pole that does
        not hold it (_pole_holds), or whose Newton steps did not settle is not
        `converged`; its foot is still the best found."""
        pts = np.atleast_2d(np.asarray(points, float))
        m = len(pts)
        out_uv = np.empty((m, 2))
        out_S = np.empty((m, 3))
        out_n = np.empty((m, 3))
        ok = np.zeros(m, bool)
        for lo in range(0, m, chunk):
            sl = slice(lo, lo + chunk)
            start = None if uv is None else np.asarray(uv, float)[sl]
            out_uv[sl], out_S[sl], out_n[sl], ok[sl] = self._closest(pts[sl], start, iterations, per_span)
        return out_uv, out_S, out_n, ok

    def foot_step(self, u, v, c, max_step=0.15):
        """One Newton step of (u, v) towards the foot point of c on the surface (the
        squared distance's Hessian where it is positive definite, else Gauss-Newton,
        always a descent direction; at most `max_step` mm over the surface).  Returns (u', v', S(u, v), tan): tan is how far S(u, v) is
        from being the foot point, the distance's tangential component in mm."""
        X, Xu, Xv, Xuu, Xuv, Xvv = self.derivatives(u, v)
        d = X - c
        g1, g2 = _dot(Xu, d), _dot(Xv, d)
        a11, a12, a22 = _dot(Xu, Xu), _dot(Xu, Xv), _dot(Xv, Xv)
        h11, h12, h22 = a11 + _dot(Xuu, d), a12 + _dot(Xuv, d), a22 + _dot(Xvv, d)
        det = h11 * h22 - h12 * h12
        pd = (h11 > 0) & (det > 1e-12 * (a11 + a22) ** 2)
        h11, h12, h22 = np.where(pd, h11, a11), np.where(pd, h12, a12), np.where(pd, h22, a22)
        lam = 1e-9 * (a11 + a22) + 1e-300        # keeps a collapsed end row solvable
        h11, h22 = h11 + lam, h22 + lam
        det = h11 * h22 - h12 * h12
        du = -(h22 * g1 - h12 * g2) / det
        dv = -(h11 * g2 - h12 * g1) / det
        # a step moves the point at most `max_step` mm over the surface (to first order):
        # near a collapsed end row a small du is a long way round, and a long jump lands
        # on another local minimum (a last's heel is wavy at the scale of the ball)
        move = np.sqrt(np.maximum(a11 * du * du + 2 * a12 * du * dv + a22 * dv * dv, 0.0))
        shrink = np.minimum(1.0, max_step / np.maximum(move, 1e-300))
        du, dv = du * shrink, dv * shrink
        with np.errstate(invalid="ignore", divide="ignore"):
            tan = np.maximum(np.abs(g1) / np.sqrt(a11), np.abs(g2) / np.sqrt(a22))
        return u + du, np.clip(v + dv, *self.v_range), X, np.where(np.isfinite(tan), tan, np.inf)

    def _pole_holds(self, end, w, tol=1e-4, n=720, chunk=5_000):
        """Whether a closed end's pole is the foot of points in the unit directions w
        from it, and the u whose way into the surface points most towards each: at a
        pole Su = 0 and Newton's tangential test cannot hold, but the pole is a
        (constrained) minimum where no way into the surface (+-Sv there, one per u)
        points towards the point, cos(into, w) <= tol for all.  A last's toe tip is
        one: balls that pass just clear of it went unchecked.  `n` ways round u: missing
        the worst by 0.25 deg is a slope of 1e-4, nearer by about 1e-8 mm over a ball's
        radius."""
        if end not in self._poles:
            u = np.linspace(*self.u_range, n, endpoint=False)
            Sv = self.derivatives(u, np.full(n, self.v_range[end]))[2]
            norm = np.linalg.norm(Sv, axis=1)
            keep = norm > 0
            # into the surface: +Sv from the v start, -Sv from the v end
            into = (1.0 if end == 0 else -1.0) * Sv[keep] / norm[keep, None]
            self._poles[end] = (into, u[keep])
        into, u = self._poles[end]
        best = np.concatenate([np.argmax(w[lo:lo + chunk] @ into.T, axis=1)
                               for lo in range(0, len(w), chunk)]).astype(int) if len(w) else np.zeros(0, int)
        return np.einsum("ij,ij->i", w, into[best]) <= tol, u[best]

    def _nearest_inward(self, end, u, c, levels=40):
        """The v nearest each c along the row of constant u from a closed end's pole
        (levels from 1e-7 to one knot span, geometric): near a pole a Newton step in u is
        a long way round for a short way over the surface, so the search restarts where
        it is already close."""
        vb = self.v_range[end]
        span = np.diff(self.v_knots[:2] if end == 0 else self.v_knots[-2:])[0]
        dv = (1 - 2 * end) * span * np.geomspace(1e-7, 1.0, levels)
        V = vb + dv[None, :] + np.zeros((len(u), 1))
        X = self(np.repeat(u, levels), V.ravel()).reshape(len(u), levels, 3)
        k = np.argmin(np.linalg.norm(X - c[:, None, :], axis=2), axis=1)
        return V[np.arange(len(u)), k]

    def _newton(self, u, v, c, iterations):
        """foot_step until the point is the foot (tan < 1e-9), in place on u, v; a step
        that lands further from c is taken back half way (near a pole full steps went
        round in a cycle, 5.08 to 5.13 mm and back, 40 steps without settling).  Where
        it did not settle, u, v are the nearest point it met.  Returns tan."""
        tan = np.full(len(c), np.inf)
        near = np.full(len(c), np.inf)          # squared distance at the last point kept
        ku, kv = u.copy(), v.copy()             # the last point kept
        act = np.arange(len(c))
        for _ in range(iterations):
            if not len(act):
                break
            nu, nv, X, t = self.foot_step(u[act], v[act], c[act])
            d2 = np.einsum("ij,ij->i", X - c[act], X - c[act])
            worse = d2 > near[act] * (1.0 + 1e-12)
            keep, back = act[~worse], act[worse]
            near[keep], ku[keep], kv[keep], tan[keep] = d2[~worse], u[keep], v[keep], t[~worse]
            u[keep], v[keep] = nu[~worse], nv[~worse]
            u[back], v[back] = 0.5 * (ku[back] + u[back]), 0.5 * (kv[back] + v[back])
            act = np.r_[keep[t[~worse] >= 1e-9], back]
        left = tan >= 1e-9
        u[left], v[left] = ku[left], kv[left]
        return tan

    def _closest(self, c, uv, iterations, per_span, restarts=2):
        if uv is None:
            tree, suv = self.seeds(per_span)
            uv = suv[tree.query(c)[1]]
        u, v = uv[:, 0].copy(), uv[:, 1].copy()
        tan = self._newton(u, v, c, iterations)
        held = np.zeros(len(c), bool)
        # a search that ends on a pole which does not hold the point had the wrong u
        # there (every u is the pole): it goes on from just inside, along the way that
        # comes nearest
        for round_ in range(restarts + 1):
            go = []
            for end, vb in enumerate(self.v_range):
                at = np.flatnonzero((v == vb) & ~held)
                if not (self.closed_ends[end] and len(at)):
                    continue
                d = c[at] - self(u[at], v[at])
                dist = np.linalg.norm(d, axis=1)
                holds, u_in = self._pole_holds(end, d / np.maximum(dist, 1e-300)[:, None])
                holds |= dist <= 1e-12
                held[at[holds]] = True
                if round_ < restarts and not holds.all():
                    g = at[~holds]
                    u[g], v[g] = u_in[~holds], self._nearest_inward(end, u_in[~holds], c[g])
                    go.append(g)
            go = np.concatenate(go) if go else np.zeros(0, int)
            if not len(go):
                break
            uu, vv = u[go], v[go]
            tan[go] = self._newton(uu, vv, c[go], iterations)
            u[go], v[go] = uu, vv
        X, Xu, Xv = self.derivatives(u, v)[:3]
        d = c - X
        dist = np.linalg.norm(d, axis=1)
        n = np.cross(Xu, Xv)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.where((dist > 1e-12)[:, None], d / dist[:, None],
                         n / np.linalg.norm(n, axis=1)[:, None])
        inside = (v > self.v_range[0]) & (v < self.v_range[1])
        conv = ((tan < 1e-7) & inside) | held
        u0, u1 = self.u_range
        return np.c_[u0 + np.mod(u - u0, u1 - u0), v], X, n, conv


def _split(lo, width, n):
    """lo[i] + width[i] * k / n[i] for k < n[i], for every i, one array."""
    first = np.repeat(np.cumsum(n) - n, n)
    return np.repeat(lo, n) + np.repeat(width / n, n) * (np.arange(n.sum()) - first)


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)
