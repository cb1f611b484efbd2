"""Radial drop-cutter of a ball on the last's B-spline surface itself.

The mesh drop-cutter (droptool.py) is exact for the mesh, and the mesh is within its
tolerance of the surface: on a convex last every facet chord lies inside the surface, so
a ball resting on the mesh sits up to that tolerance too deep (0.054 mm gouge on a
0.05 mm mesh, against a 0.01 mm bound), and the facet kinks fold the cutter-location
surface, which the planner's chord check then chases with extra points.

Here the mesh drop gives the contact's neighbourhood and the cutter location is
finished on the surface: the ball centre c = R u(a) + z Z, its foot point S(u, v) on
the surface (Newton on the squared distance), and R moved along the ray until
|c - S| = r (dR = (r - |c - S|) / (n . u(a)), n the unit normal from S to c; the
envelope theorem makes that exact to first order).  Both converge quadratically, a few
steps from the mesh's answer.

Each location is sought from two starts: the foot point on the surface of the mesh's
contact point (droptool's `contact`), and of the 32 coarse seeds nearest the ball's
centre the one the ball rests highest on (where the ball spans a hollow it touches both
sides, and the mesh's contact can be on the side that does not hold it); within
`pole_margin` of a collapsed end row, a third: the point of a 13 x 13 grid 2 mm each way
about the contact on which the ball rests highest (a real last's heel there has ridges
1-2 mm apart, and the first two starts settled on the lower one: 0.016 mm into the heel
with two starts, 0.009 with three, against a dense sampling of the surface).  A start
counts where its search settled inside the surface's v range, with the contact normal facing the
ray, and within `window` of the mesh's location along that normal (the mesh is within
its tolerance of the surface, so a single contact cannot be further off).  The location
is the largest of them (each settled start is a contact the ball cannot go below).
Within `pole_margin` of a collapsed end row (the heel point, the toe tip) a location
is also never taken below the mesh's (a plan on a real last cut 0.15 mm into its heel
cap with the surface's lower locations there, before the third start); a raise (the
mesh's chords sag inside) is still taken.  The searches get 100 steps: near the heel
point a foot moves at most 0.15 mm a step, and 40 left some unsettled, which then fell
back to the mesh's location, 0.019 mm deep.  `stats` counts the locations
taken from the surface and those where the mesh's stood.

Why by hand: no library drops a cutter on a B-spline surface.
"""
import numpy as np


def mesh_reach(mesh_tolerance):
    """How far (mm, along the normal) a point of a mesh within `mesh_tolerance` of the
    surface may be from its foot point: twice the tolerance (it may lie off either way
    of a facet's own error) and a margin.  Further is another part of the surface."""
    return 2.0 * float(mesh_tolerance) + 0.01


class SurfaceDrop:
    """The DropCutter interface (centre_radius, tip_radius, r, axis) on the surface."""

    def __init__(self, mesh_drop, surface, mesh_tolerance, iterations=100, facing=0.01, pole_margin=10.0):
        if tuple(mesh_drop.axis) != (0.0, 0.0):
            raise ValueError("the surface drop works in the part frame (axis at the origin)")
        self.mesh = mesh_drop
        self.surface = surface
        self.r = mesh_drop.r
        self.axis = mesh_drop.axis
        self.window = mesh_reach(mesh_tolerance)
        self.iterations = int(iterations)
        self.facing = float(facing)       # least cosine of the contact normal to the ray
        self.stats = {"on_surface": 0, "from_mesh": 0}
        # the collapsed end rows (heel point, toe tip): the mesh's locations stand there
        self.poles = [surface(np.r_[0.0], np.r_[surface.v_range[k]])[0]
                      for k in (0, 1) if surface.closed_ends[k]]
        self.pole_margin = float(pole_margin)

    def prepare(self):
        """Build the seed trees now (parallel.py forks workers that should share them)."""
        self.surface.seeds()
        self.surface.seeds(4)

    def centre_radius(self, a_deg, z, floor=-np.inf):
        a_deg, z = np.broadcast_arrays(np.asarray(a_deg, float), np.asarray(z, float))
        shape = a_deg.shape
        R, touch = self.mesh.centre_radius(a_deg.ravel(), z.ravel(), contact=True)
        hit = np.flatnonzero(np.isfinite(R))
        if len(hit):
            R[hit] = self.finish(a_deg.ravel()[hit], z.ravel()[hit], R[hit], touch[hit])
        return np.maximum(R, floor).reshape(shape)

    def tip_radius(self, a_deg, z, floor=-np.inf):
        return self.centre_radius(a_deg, z, floor) - self.r

    def finish(self, a_deg, z, R0, touch, chunk=100_000):
        """Cutter locations on the surface from the mesh's R0 and the points `touch` where
        the mesh ball touches (see the module docstring)."""
        out = np.empty(len(R0))
        for lo in range(0, len(R0), chunk):
            sl = slice(lo, lo + chunk)
            out[sl] = self._finish(np.radians(a_deg[sl]), z[sl], R0[sl], touch[sl])
        return out

    def _finish(self, a, z, R0, touch):
        """Each location is sought from two or three starts (see the module docstring);
        each start that settles is a contact the ball cannot go below, so the largest
        wins."""
        S = self.surface
        # the mesh's contact is within the mesh tolerance of the surface: start from its
        # foot point, not from the seed nearest to it (on a wavy heel the seed can lie
        # over the next ridge, 0.2 mm of v away, and the search stays on that ridge)
        uv_touch = S.closest(np.where(np.isfinite(touch), touch, 0.0), iterations=8)[0]
        # of the coarse seeds nearest the ball's centre, the one the ball rests highest on:
        # where the ball spans a hollow it touches both sides, and the mesh's contact can
        # be on the side that does not hold it (the custom last's heel top: 4.5 mm apart,
        # 0.057 mm lower, the nearest seed on the same side as the mesh's contact)
        ctree, cuv = S.seeds(4)
        ex, ey = np.sin(a), np.cos(a)
        uv_centre = cuv[self._highest_seed(ctree, ex, ey, z, R0)]
        # near a collapsed end, a third start: the best point of a local grid
        three = np.flatnonzero(self._near_pole(np.nan_to_num(touch, nan=np.inf)))
        uv_grid = self._grid_start(ex[three], ey[three], z[three], uv_touch[three])
        m = len(R0)
        idx = np.r_[np.arange(m), np.arange(m), three]
        R, good = self._settle(ex[idx], ey[idx], z[idx], R0[idx], np.r_[uv_touch, uv_centre, uv_grid])
        R = np.where(good, R, -np.inf)
        best = np.maximum(R[:m], R[m:2 * m])
        np.maximum.at(best, three, R[2 * m:])
        ok = np.isfinite(best)
        self.stats["on_surface"] += int(ok.sum())
        self.stats["from_mesh"] += int((~ok).sum())
        return np.where(ok, best, R0)

    def _near_pole(self, points):
        """Which points lie within pole_margin of a collapsed end row."""
        near = np.zeros(len(points), bool)
        for pole in self.poles:
            near |= np.linalg.norm(points - pole, axis=1) <= self.pole_margin
        return near

    def _highest_seed(self, tree, ex, ey, z, R0, k=32):
        """Index of the seed, of the k nearest to the ball centre at R0, on which the
        ball along the ray rests highest (the ball-on-a-point formula)."""
        _, ii = tree.query(np.c_[R0 * ex, R0 * ey, z], k=k)
        X = tree.data[ii]
        Rv = self._rest_on_points(X, ex, ey, z)
        return ii[np.arange(len(ii)), np.argmax(Rv, axis=1)]

    def _rest_on_points(self, X, ex, ey, z):
        """Centre radius of the ball along each ray resting on each point of X (m, k, 3);
        -inf where the ray passes further than the ball radius from it."""
        h = X[..., 0] * ex[:, None] + X[..., 1] * ey[:, None]
        d2 = X[..., 0] ** 2 + X[..., 1] ** 2 - h * h + (X[..., 2] - z[:, None]) ** 2
        r2 = self.r * self.r
        return np.where(d2 <= r2, h + np.sqrt(np.maximum(r2 - d2, 0.0)), -np.inf)

    def _grid_start(self, ex, ey, z, uv, half=2.0, n=13):
        """(u, v) of the point, among an n x n grid `half` mm each way about uv, on which
        the ball along the ray rests highest (the ball-on-a-point formula): the search
        from there starts on the ridge that holds the ball, where a last's wavy heel has
        another one within 1-2 mm."""
        S = self.surface
        if not len(uv):
            return np.zeros((0, 2))
        _, Su, Sv = S.derivatives(uv[:, 0], uv[:, 1])[:3]
        span_u = np.ptp(S.u_range) / 8.0
        du = np.minimum(half / np.maximum(np.linalg.norm(Su, axis=1), 1e-9), span_u)
        dv = np.minimum(half / np.maximum(np.linalg.norm(Sv, axis=1), 1e-9), np.ptp(S.v_range))
        gu, gv = (g.ravel() for g in np.meshgrid(np.linspace(-1.0, 1.0, n), np.linspace(-1.0, 1.0, n),
                                                  indexing="ij"))
        U = uv[:, 0, None] + du[:, None] * gu                       # (m, n * n)
        V = np.clip(uv[:, 1, None] + dv[:, None] * gv, *S.v_range)
        X = S(U.ravel(), V.ravel()).reshape(len(uv), n * n, 3)
        k = np.argmax(self._rest_on_points(X, ex, ey, z), axis=1)
        rows = np.arange(len(uv))
        return np.c_[U[rows, k], V[rows, k]]

    def _settle(self, ex, ey, z, R0, uv):
        """Joint Newton on the foot point (u, v) and the radius R; (R, settled)."""
        S = self.surface
        r = self.r
        R = R0.copy()
        u, v = uv[:, 0].copy(), uv[:, 1].copy()
        done = np.zeros(len(R), bool)
        facing = np.zeros(len(R), bool)
        gap = np.zeros(len(R))
        foot = np.zeros((len(R), 3))
        act = np.arange(len(R))
        for _ in range(self.iterations):
            if not len(act):
                break
            c = np.c_[R[act] * ex[act], R[act] * ey[act], z[act]]
            u[act], v[act], X, tan = S.foot_step(u[act], v[act], c)
            d = c - X
            dist = np.linalg.norm(d, axis=1)
            ne = (d[:, 0] * ex[act] + d[:, 1] * ey[act]) / np.maximum(dist, 1e-300)
            # R follows only once the foot point has settled: a foot still on its way
            # while the ball moves can slide into the next hollow of a wavy surface
            move = (tan < 1e-6) & (ne > self.facing)
            dR = np.where(move, (r - dist) / np.where(move, ne, 1.0), 0.0)
            # the window is along the normal: where the ray grazes the surface (ne small)
            # a normal offset of the mesh is a long way along the ray
            lim = self.window / np.maximum(ne, 0.05)
            R[act] += np.clip(dR, -lim, lim)
            conv = (tan < 1e-7) & (np.abs(r - dist) < 1e-7) & (ne > self.facing)
            done[act[conv]] = True
            facing[act] = ne > self.facing
            gap[act] = np.abs(R[act] - R0[act]) * np.maximum(ne, 0.05)
            foot[act] = X
            act = act[~conv]
        inside = (v > S.v_range[0]) & (v < S.v_range[1])
        good = done & inside & facing & (gap <= self.window) & np.isfinite(R)
        near = self._near_pole(foot)
        return np.where(near, np.maximum(R, R0), R), good
