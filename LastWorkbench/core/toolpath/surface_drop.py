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
sides, and the mesh's contact can be on the side that does not hold it).  A start
counts where its search settled inside the surface's v range, with the contact normal
facing the ray, and within `window` of the mesh's location along that normal (the mesh
is within its tolerance of the surface, so a single contact cannot be further off).
The location is the largest of them (each settled start is a contact the ball cannot go
below).  The searches get 100 steps: near the heel point a foot moves at most 0.15 mm a
step, and 40 left some unsettled.

Within `end_depth` (z) of the last's ends local searches are not enough: a real last's
heel is wavy under the ball (ridges 1-2 mm apart), its back turns across the axis so the
ray grazes it, and starts from the mesh settled on lower ridges, up to 0.078 mm into the
custom last's heel against a sampling of the surface 0.05 mm apart.  There the ball
first rests on the `end cloud`, surface points `cloud_spacing` apart on the surface
(not in the parameters: near the heel point a unit of v is 14 mm), which is global
among them and sits at most ~spacing^2 / 8r too deep between them (0.001 mm at 0.2 mm
for a 10 mm ball); then the search from the point it rests on settles it on the
surface.  The location is the largest of all (0.0001 mm into that heel at most, on
5000 locations of a plan's helix).

Two checks follow, each on what the local searches cannot see.  In the end zones,
where the ball's side meets an end face, the mesh's jump of the location can sit on
the other side of the surface's: where the drop of a ball larger by the window on the
mesh (an upper bound) is a millimetre or more above the location, the ball comes down
the ray from there by sphere tracing (_over_jumps).  Everywhere, the ball must be clear
of the surface: where the surface point closest to its centre is nearer than r, the
search restarts from it (_clear_elsewhere).  And where the ball misses the mesh
altogether (past a tip) but the larger ball does not, it may still graze the surface:
it comes down the ray the same way (_grazing).  `stats` counts the locations taken from
the surface, those where the mesh's stood, those in the end zones, and those the
checks moved or found.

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

    def __init__(self, mesh_drop, surface, mesh_tolerance, iterations=100, facing=0.01, end_depth=15.0,
                 cloud_spacing=0.2):
        if tuple(mesh_drop.axis) != (0.0, 0.0):
            raise ValueError("the surface drop works in the part frame (axis at the origin)")
        self.mesh = mesh_drop
        self.surface = surface
        self.r = mesh_drop.r
        self.axis = mesh_drop.axis
        self.window = mesh_reach(mesh_tolerance)
        self.iterations = int(iterations)
        self.facing = float(facing)       # least cosine of the contact normal to the ray
        self.stats = {"on_surface": 0, "from_mesh": 0, "at_the_ends": 0, "over_jumps": 0,
                      "cleared_elsewhere": 0, "grazing": 0}
        # the end zones: ball centres within end_depth (in z) of the last's ends
        self.zmin, self.zmax = float(mesh_drop.v[:, 2].min()), float(mesh_drop.v[:, 2].max())
        self.end_depth = float(end_depth)
        self.cloud_spacing = float(cloud_spacing)
        self._cloud = None
        self._big = None

    def prepare(self):
        """Build the seed trees and the end cloud now (parallel.py forks workers that
        should share them)."""
        self.surface.seeds()
        self.surface.seeds(4)
        self.end_cloud()
        self.big_ball()

    def end_cloud(self):
        """(k-d tree, uv) of surface points `cloud_spacing` apart (Surface.even_samples)
        as far into the last from each end as a ball in the end zones reaches."""
        if self._cloud is None:
            from scipy.spatial import cKDTree
            reach = self.end_depth + self.r + 1.0
            lo, hi = self.zmin + reach, self.zmax - reach
            P, uv = self.surface.even_samples(self.cloud_spacing,
                                              lambda X: (X[:, 2] < lo) | (X[:, 2] > hi))
            self._cloud = (cKDTree(P), uv)
        return self._cloud

    def centre_radius(self, a_deg, z, floor=-np.inf):
        a_deg, z = np.broadcast_arrays(np.asarray(a_deg, float), np.asarray(z, float))
        shape = a_deg.shape
        R, touch = self.mesh.centre_radius(a_deg.ravel(), z.ravel(), contact=True)
        hit = np.flatnonzero(np.isfinite(R))
        if len(hit):
            R[hit] = self.finish(a_deg.ravel()[hit], z.ravel()[hit], R[hit], touch[hit])
        miss = np.flatnonzero(~np.isfinite(R))
        if len(miss):
            R[miss] = self._grazing(a_deg.ravel()[miss], z.ravel()[miss], max(floor, 0.0))
        return np.maximum(R, floor).reshape(shape)

    def _grazing(self, a_deg, z, lowest):
        """Rays on which the ball misses the mesh can still graze the surface: the mesh
        is within its tolerance of it, and past the toe's tip a ball passing within
        that of the mesh went unchecked (0.0107 mm into the demo's toe, at A 99.2 deg,
        z 283.64, R 11.75 for a 10 mm ball).  Where the larger ball (big_ball) hits the
        mesh, the ball comes down the ray as in _over_jumps, to `lowest` at most."""
        a = np.radians(a_deg)
        best = np.full(len(z), -np.inf)
        ex, ey = np.sin(a), np.cos(a)
        # more steps than over a jump: a ray beside a flat end face keeps its gap, a few
        # hundredths, for millimetres (at the iteration limit the ball stays held there,
        # on the safe side)
        out = self._clear_elsewhere(ex, ey, z, self._over_jumps(a_deg, ex, ey, z, best, jump=-np.inf,
                                                                iterations=2000, lowest=lowest))
        self.stats["grazing"] += int(np.isfinite(out).sum())
        return out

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
        """Each location is sought from two starts, and at the ends from the end cloud
        (see the module docstring); each start that settles is a contact the ball
        cannot go below, so the largest wins."""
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
        uv_centre = cuv[self._rest_on_nearest(ctree, ex, ey, z, R0, 32)[0]]
        m = len(R0)
        R, good = self._settle(np.r_[ex, ex], np.r_[ey, ey], np.r_[z, z], np.r_[R0, R0],
                               np.r_[uv_touch, uv_centre])
        R = np.where(good, R, -np.inf)
        best = np.maximum(R[:m], R[m:])
        # in the end zones the ball rests on the end cloud, and from there on the surface
        ends = np.flatnonzero((z < self.zmin + self.end_depth) | (z > self.zmax - self.end_depth))
        if len(ends):
            # raised from a contact the ball cannot go below (the best settled start;
            # where none settled, from below the mesh's location: the mesh can lie
            # outside the surface, and a start above the true location would stay
            # there).  Raising starts from 2 mm lower on a 1 mm mesh gave the same
            # locations on 3000 of them, 1.6 times slower.
            start = np.where(np.isfinite(best), best, R0 - self.window)[ends]
            Rc, uv_c = self._cloud_drop(ex[ends], ey[ends], z[ends], start)
            Rs, good_c = self._settle(ex[ends], ey[ends], z[ends], Rc, uv_c)
            best[ends] = np.maximum(np.maximum(best[ends], Rc), np.where(good_c, Rs, -np.inf))
            self.stats["at_the_ends"] += len(ends)
            best[ends] = self._over_jumps(np.degrees(a[ends]), ex[ends], ey[ends], z[ends], best[ends])
        best = self._clear_elsewhere(ex, ey, z, best)
        ok = np.isfinite(best)
        self.stats["on_surface"] += int(ok.sum())
        self.stats["from_mesh"] += int((~ok).sum())
        return np.where(ok, best, R0)

    def big_ball(self):
        """The mesh drop-cutter of a ball `window` larger: the surface is within the
        window of the mesh, so where the ball touches the surface the larger one
        touches the mesh, and its location is at or above the surface's."""
        if self._big is None:
            from .droptool import DropCutter
            self._big = DropCutter(self.mesh.v, self.mesh.f, self.r + self.window, axis=self.axis)
        return self._big

    def _over_jumps(self, a_deg, ex, ey, z, best, jump=1.0, iterations=150, tol=1e-4,
                    lowest=-np.inf):
        """Where the location jumps (the ball's side meets an end face: the heel's back,
        the toe's tip), the surface's jump can sit up to the mesh's tolerance off the
        mesh's, and the ball then rests on the face's rim, millimetres above any start
        (the custom last's heel back: 0.0155 mm into it at z -1.545 for a 6 mm ball, the
        drop at 16.19 mm where the ball clears only at 19.30).  The larger ball's
        location bounds the surface's from above (big_ball); where it is over `jump`
        and a window more above the search's, the ball comes down the ray from there by
        sphere tracing (steps of the distance to the surface less r, over-relaxed and
        checked, so no contact is stepped over),
        and the search settles it where it first touches.  Where it is still stepping
        down a face it grazes after `iterations`, it stays there: within the last step
        of touching, on the safe side."""
        S, r = self.surface, self.r
        top = self.big_ball().centre_radius(a_deg, z)
        # the larger ball sits a window or more above anyway: a jump is beyond that
        jump = jump + 2.0 * self.window
        idx = np.flatnonzero(np.isfinite(top) & (top > np.where(np.isfinite(best), best, -np.inf) + jump))
        if not len(idx):
            return best
        ex, ey, z = ex[idx], ey[idx], z[idx]
        R = top[idx] + 1e-6
        centre = lambda k: np.c_[R[k] * ex[k], R[k] * ey[k], z[k]]
        floor = np.where(np.isfinite(best[idx]), best[idx], lowest)
        act = np.arange(len(R))
        hit = np.zeros(len(R), bool)
        foot = np.zeros((len(R), 2))
        # over-relaxed: a step of 1.6 gaps, kept where the sphere clear at its end
        # overlaps the last one (so nothing lies between), else back to one gap
        last = np.zeros(len(R))               # the gap at the previous point
        for _ in range(iterations):
            if not len(act):
                break
            c = centre(act)
            uv, X, _, _ = S.closest(c)
            gap = np.linalg.norm(c - X, axis=1) - r
            prev = last[act]
            back = (prev > 0) & (gap + prev < 1.6 * prev)   # stepped past what was clear
            near = (gap < tol) & ~back
            hit[act[near]] = True
            foot[act[near]] = uv[near]
            go = ~near & ~back
            R[act[back]] += 0.6 * prev[back]                # to the safe step of one gap
            last[act[back]] = 0.0
            R[act[go]] -= 1.6 * gap[go]
            last[act[go]] = gap[go]
            act = act[~near & (R[act] > floor[act])]
        R[act] += 0.6 * last[act]            # the last step unchecked: back to a safe one
        hit[act] = True
        foot[act] = S.closest(centre(act))[0]
        h = np.flatnonzero(hit & (R > floor))
        if len(h):
            Rs, good = self._settle(ex[h], ey[h], z[h], R[h], foot[h])
            # the search may slide to a lower contact: the first touch is what holds
            Rh = np.where(good & (Rs > R[h] - 0.01), Rs, R[h])
            best[idx[h]] = np.maximum(best[idx[h]], Rh)
            self.stats["over_jumps"] += len(h)
        return best

    def _clear_elsewhere(self, ex, ey, z, best, rounds=3, tol=1e-6):
        """The ball where its search settled must not be inside the surface anywhere:
        where the surface point closest to its centre (Surface.closest, from the seeds:
        global among them) is nearer than r, it rests on a ridge neither start found,
        and the search from that point settles it there.  On the custom last's toe, 18
        of 32,100 locations of a 6 mm ball sat up to 0.020 mm into a ridge 3.6 units of
        v from the one both starts took.  Costs about a tenth of the search."""
        S, r = self.surface, self.r
        for _ in range(rounds):
            idx = np.flatnonzero(np.isfinite(best))
            if not len(idx):
                break
            c = np.c_[best[idx] * ex[idx], best[idx] * ey[idx], z[idx]]
            uv, X, _, found = S.closest(c)
            inside = found & (np.linalg.norm(c - X, axis=1) < r - tol)
            if not inside.any():
                break
            i = idx[inside]
            Rn, good = self._settle(ex[i], ey[i], z[i], best[i], uv[inside])
            up = good & (Rn > best[i])
            if not up.any():
                break
            best[i[up]] = Rn[up]
            self.stats["cleared_elsewhere"] += int(up.sum())
        return best

    def _cloud_drop(self, ex, ey, z, R0, k=64):
        """The ball along each ray resting on the end cloud, from R0: raised
        onto the highest of the k cloud points nearest its centre until none of them is
        inside it (then no cloud point is: they were the nearest).  (R, uv of the point
        it rests on, or of the nearest where R0 was already clear.)"""
        tree, cuv = self.end_cloud()
        R = R0.copy()
        on = np.full(len(R), -1)
        act = np.arange(len(R))
        k = min(k, tree.n)
        for _ in range(200):
            if not len(act):
                break
            i, Ri = self._rest_on_nearest(tree, ex[act], ey[act], z[act], R[act], k)
            up = Ri > R[act] + 1e-9
            R[act[up]] = Ri[up]
            on[act[up]] = i[up]
            act = act[up]
        clear = on < 0
        if clear.any():
            on[clear] = tree.query(np.c_[R * ex, R * ey, z][clear])[1]
        return R, cuv[on]

    def _rest_on_nearest(self, tree, ex, ey, z, R, k):
        """Of the k points of `tree` nearest the ball centre at R, the one the ball
        along each ray rests highest on (the ball-on-a-point formula): (its index, the
        radius it holds the ball at)."""
        _, ii = tree.query(np.c_[R * ex, R * ey, z], k=k)
        Rv = self._rest_on_points(tree.data[ii], ex, ey, z)
        j = np.argmax(Rv, axis=1)
        rows = np.arange(len(j))
        return ii[rows, j], Rv[rows, j]

    def _rest_on_points(self, X, ex, ey, z):
        """Centre radius of the ball along each ray resting on each point of X (m, k, 3);
        -inf where the ray passes further than the ball radius from it."""
        h = X[..., 0] * ex[:, None] + X[..., 1] * ey[:, None]
        d2 = X[..., 0] ** 2 + X[..., 1] ** 2 - h * h + (X[..., 2] - z[:, None]) ** 2
        r2 = self.r * self.r
        return np.where(d2 <= r2, h + np.sqrt(np.maximum(r2 - d2, 0.0)), -np.inf)

    def _settle(self, ex, ey, z, R0, uv):
        """Joint Newton on the foot point (u, v) and the radius R; (R, settled)."""
        S = self.surface
        r = self.r
        R = R0.copy()
        u, v = uv[:, 0].copy(), uv[:, 1].copy()
        done = np.zeros(len(R), bool)
        facing = np.zeros(len(R), bool)
        gap = np.zeros(len(R))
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
            act = act[~conv]
        inside = (v > S.v_range[0]) & (v < S.v_range[1])
        good = done & inside & facing & (gap <= self.window) & np.isfinite(R)
        return R, good
