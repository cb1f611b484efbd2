"""Roughing and finishing of a last on a rotary machine: helical paths with the A axis.

Everything here is in the part frame (see part_frame): the rotary axis is the Z axis,
z = 0 at the heel end.  A path is a list of Moves (rapid or feed) in cylindrical
coordinates: unwrapped A angle (degrees, the part angle the cutter faces), axial z and
ball-centre radius R; the posts turn them into machine words.

Finishing: one continuous helix from heel to toe.  Its pitch (the stepover) is chosen per
turn from the target scallop on the curved surface: the ball centres of neighbouring
turns lie on the meridian of the centre (offset) surface, whose curvature along the
axis (from a coarse drop-cutter grid: 5 deg meridians, and every 0.5 deg between them
near a bend) sets the exact cusp height
(cutter.stepover_for_scallop); a convex meridian allows a wider pitch, a concave one
needs a narrower one, and steep heel/toe flanks a smaller axial pitch for the same
surface distance.  Along the helix, cutter locations are inserted where the linear move
between two of them would dig in by more than `chord_tol` or leave more than `leave_tol`
(checked at a quarter, the middle and three quarters of each move); where the true
cutter location jumps (the heel and toe ends) the move is lifted over the jump.  Last,
the tool's depth is bounded over the whole of every move (moves.py: samples 0.155 mm
apart and the ball between them), and moves over `gouge_tol` are split or lifted.

Roughing: helical layers from the blank down, each at most `stepdown` deeper than the
last, never below the surface offset by the allowance (the drop-cutter of a ball
r + allowance); turns that cut only air are skipped with a retract and a rapid.
"""
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .cutter import BallCutter, flat_scallop, stepover_for_scallop
from .droptool import DropCutter, check_mesh, stub_centre_radius
from .envelope import MeshDistance, ball_depth
from .moves import cover_moves, spacing_for_margin, xyz
from .parallel import ParallelDrop
from .surface_drop import SurfaceDrop

RAPID, FEED = 0, 1


@dataclass
class Pass:
    """A run of feed moves (the helix of one operation or one layer band), with the kind
    of operation and its feed rate in mm/min (tool tip speed relative to the part)."""
    op: str
    a: np.ndarray          # unwrapped degrees
    z: np.ndarray
    R: np.ndarray          # ball-centre radius
    feed: float


@dataclass
class Toolpath:
    tool: BallCutter
    passes: list
    safe_radius: float     # ball-centre radius for approach and retract
    frame: dict            # part frame: rotation and origin from the canonical frame
    stepover: dict         # finishing pitch stats (mm)
    limits: dict           # z range, stubs, blank
    params: dict = field(default_factory=dict)

    @property
    def n_cutter_locations(self):
        return int(sum(len(p.a) for p in self.passes))

    def moves(self):
        """(kind, a, z, R, feed) per move, including approach and retract at safe_radius:
        rapid to the safe radius over the start, plunge at the plunge feed, the pass,
        retract radially to the safe radius."""
        plunge = self.params.get("plunge_feed", 500.0)
        out = []
        a_now = None
        for p in self.passes:
            # each pass starts at the next A congruent to its start: A never runs back
            shift = 0.0 if a_now is None else 360.0 * np.ceil((a_now - p.a[0]) / 360.0 - 1e-12)
            a = p.a + shift
            out.append((RAPID, a[0], p.z[0], self.safe_radius, 0.0))
            out.append((FEED, a[0], p.z[0], p.R[0], plunge))
            out.extend(zip(np.full(len(a) - 1, FEED), a[1:], p.z[1:], p.R[1:], np.full(len(a) - 1, p.feed)))
            out.append((RAPID, a[-1], p.z[-1], self.safe_radius, 0.0))
            a_now = a[-1]
        return out


# -- the part frame -------------------------------------------------------------------

def _section_centroid(v, f, z):
    """Centroid of the closed cut of the mesh at height z (length-weighted segments)."""
    tri = v[f]
    d = tri[:, :, 2] - z
    cross = (d.min(1) < 0) & (d.max(1) > 0)
    t, dd = tri[cross], d[cross]
    pts = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        m = (dd[:, i] < 0) != (dd[:, j] < 0)
        s = dd[:, i] / np.where(m, dd[:, i] - dd[:, j], 1.0)
        pts.append(np.where(m[:, None], t[:, i] + s[:, None] * (t[:, j] - t[:, i]), np.nan))
    pts = np.stack(pts, 1)
    ok = ~np.isnan(pts[:, :, 0])
    two = ok.sum(1) == 2
    seg = pts[two][ok[two]].reshape(-1, 2, 3)[:, :, :2]
    if not len(seg):
        return None
    mid = seg.mean(1)
    w = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    return np.r_[(mid * w[:, None]).sum(0) / w.sum(), z]


def part_frame(vertices, faces, axis=None, fractions=(0.12, 0.88)):
    """Rotation and origin that put the rotary axis on Z, z = 0 at the heel end.

    Between centres, the axis runs through the heel and the toe: here the line through
    the centroids of the sections at `fractions` of the length (a last's toe spring
    tilts it a few degrees from the canonical Z).  `axis` = (cx, cy) from the machine
    file forces an axis parallel to canonical Z instead.  Returns a dict with `rotation`
    (3x3, part = R (p - origin)) and `origin`.
    """
    v, f = check_mesh(vertices, faces)
    z0, z1 = float(v[:, 2].min()), float(v[:, 2].max())
    if axis is not None:
        d = np.array([0.0, 0.0, 1.0])
        p0 = np.array([axis[0], axis[1], z0])
    else:
        c = [_section_centroid(v, f, z0 + t * (z1 - z0)) for t in fractions]
        if any(x is None for x in c):
            raise InputError("mesh", "no closed cross-section near the ends: not a last")
        d = c[1] - c[0]
        d /= np.linalg.norm(d)
        p0 = c[0]
    # minimal rotation taking d onto +Z (keeps +Y up as far as possible)
    zax = np.array([0.0, 0.0, 1.0])
    vv = np.cross(d, zax)
    s, cth = np.linalg.norm(vv), float(d @ zax)
    if s < 1e-12:
        rot = np.eye(3)
    else:
        k = vv / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot = np.eye(3) + s * K + (1 - cth) * K @ K
    p = (v - p0) @ rot.T
    origin = p0 + rot.T @ np.array([0.0, 0.0, p[:, 2].min()])
    return {"rotation": rot, "origin": origin}


def to_part(vertices, frame):
    return (np.asarray(vertices, float) - frame["origin"]) @ frame["rotation"].T


def axis_crossings(v, f):
    """z where the rotary axis (x = y = 0) enters and leaves the mesh (heel, toe)."""
    tri = v[f]
    x, y = tri[:, :, 0], tri[:, :, 1]
    # barycentric of the origin in each triangle's XY projection
    x0, y0 = x[:, 0], y[:, 0]
    e1x, e1y, e2x, e2y = x[:, 1] - x0, y[:, 1] - y0, x[:, 2] - x0, y[:, 2] - y0
    det = e1x * e2y - e1y * e2x
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    l1 = (-x0 * e2y + y0 * e2x) / det
    l2 = (-y0 * e1x + x0 * e1y) / det
    ok &= (l1 >= 0) & (l2 >= 0) & (l1 + l2 <= 1)
    if not ok.any():
        return float(v[:, 2].min()), float(v[:, 2].max())
    zz = tri[ok, 0, 2] + l1[ok] * (tri[ok, 1, 2] - tri[ok, 0, 2]) + l2[ok] * (tri[ok, 2, 2] - tri[ok, 0, 2])
    return float(zz.min()), float(zz.max())


# -- the protected shape: last + clamp stubs ------------------------------------------

class ProtectedShape:
    """The last mesh (part frame) and the clamp stubs the cutter must leave: the stubs
    are cylinders about the axis from `length` beyond each end to where the axis enters
    the last."""

    def __init__(self, v, f, radius, stubs, allowance=0.0, surface=None, mesh_tolerance=None,
                 workers=1):
        self.drop = DropCutter(v, f, radius + allowance, axis=(0.0, 0.0))
        if surface is not None:
            # the cutter locations finished on the B-spline (surface_drop.py)
            self.drop = SurfaceDrop(self.drop, surface, mesh_tolerance)
        if workers > 1:
            self.drop = ParallelDrop(self.drop, workers)
        self.r = radius
        self.allowance = allowance
        self.mesh, self.surface, self._distance = (v, f), surface, None
        zmin, zmax = float(v[:, 2].min()), float(v[:, 2].max())
        z_in, z_out = axis_crossings(v, f)
        heel, toe = stubs.get("heel", {}), stubs.get("toe", {})
        self.stubs = []
        if heel.get("length", 0) > 0 and heel.get("radius", 0) > 0:
            self.stubs.append((zmin - heel["length"], max(z_in, zmin), float(heel["radius"])))
        if toe.get("length", 0) > 0 and toe.get("radius", 0) > 0:
            self.stubs.append((min(z_out, zmax), zmax + toe["length"], float(toe["radius"])))
        self.zmin, self.zmax = zmin, zmax
        self.z_range = (zmin - max(heel.get("length", 0) - radius, 0.0),
                        zmax + max(toe.get("length", 0) - radius, 0.0))

    def centre_radius(self, a, z):
        R = self.drop.centre_radius(a, z, floor=self.r)
        for z0, z1, rs in self.stubs:
            R = np.maximum(R, stub_centre_radius(z, self.r + self.allowance, z0, z1, rs))
        return R

    def depth(self, a, z, R, R_star):
        """How deep balls at (a, z, R) are in the last or a stub (a bound, mm; R_star
        their centre_radius): in the last by its exact distance (envelope.ball_depth,
        R_star - R where that is not found), in a stub in closed form."""
        r = self.r + self.allowance
        if self.surface is None and self._distance is None:
            self._distance = MeshDistance(*self.mesh)
        depth = ball_depth(xyz(a, z, R), r, self.surface,
                           self._distance, lambda m: R_star[m] - R[m])
        for z0, z1, rs in self.stubs:
            out = np.hypot(np.maximum(R - rs, 0.0), np.maximum(np.maximum(z0 - z, z - z1), 0.0))
            depth = np.maximum(depth, r - out)
        return depth


# -- finishing --------------------------------------------------------------------------

def allowed_pitch(radius, scallop, z_grid, R, rounds=8):
    """Axial pitch that keeps the cusp at `scallop` at each (angle, z) of a grid (z may
    be uneven; R the centre radii on it, from pitch_grid): the exact cusp relation on
    the ball-centre meridian R(z), the arc converted to an axial step by its slope.

    The curvature is the meridian's turning between the two neighbouring turns, over
    the arc s they are apart (a fixed point, `rounds` times down from the flat
    stepover: across a 60 deg kink 8 rounds leave the cusp 0.2 % over, 3 rounds 10 %),
    not the curvature at the node: where the ball meets two faces at once the centre
    meridian has a kink, which finite differences make a curvature of 5 /mm (a radius
    of 0.2 mm) and the cusp relation then a pitch of a fraction of a millimetre; the
    real cusp across a kink turning 30 deg is that of an arc turning 30 deg over s."""
    R1 = np.gradient(R, z_grid, axis=1)
    slope2 = 1.0 + R1 ** 2
    dz, dR = np.diff(z_grid), np.diff(R, axis=1)
    seg = np.arctan2(dR, dz)                              # direction of each grid segment
    sigma = np.c_[np.zeros(len(R)), np.cumsum(np.hypot(dR, dz), axis=1)]
    # the turning done by arc length: each node's turn spread between the middles of its
    # two segments, summed (T at those middles)
    mids = 0.5 * (sigma[:, 1:] + sigma[:, :-1])
    T = np.c_[np.zeros(len(R)), np.cumsum(np.diff(seg, axis=1), axis=1)]
    arc = np.full(R.shape, stepover_for_scallop(radius, scallop, 0.0))
    for _ in range(rounds):
        kappa = np.empty(R.shape)
        for i in range(len(R)):
            turn = (np.interp(sigma[i] + 0.5 * arc[i], mids[i], T[i])
                    - np.interp(sigma[i] - 0.5 * arc[i], mids[i], T[i]))
            # > 0 where the meridian bulges out (convex): its direction turns down
            kappa[i] = -turn / np.maximum(arc[i], 1e-9)
        arc = stepover_for_scallop(radius, scallop, kappa)
    return arc / np.sqrt(slope2)


def pitch_grid(shape, a_grid, z_lo, z_hi, dz=0.5, fine=0.05, steep=0.5, pad=2):
    """The (angle, z) grid of allowed_pitch and its centre radii: every `dz` mm, and
    every `fine` mm where some meridian is steeper than `steep` (plus `pad` cells each
    side).  Near the heel and toe tips the centre meridian turns across the axis within
    a millimetre; a 0.5 mm grid smooths that bend away and the turns there come too
    far apart (0.11 mm scallop for a 0.05 mm target on a test capsule's tip)."""
    z = np.linspace(z_lo, z_hi, max(int(np.ceil((z_hi - z_lo) / dz)), 2) + 1)
    A, Z = np.meshgrid(a_grid, z, indexing="ij")
    R = shape.centre_radius(A, Z)
    hot = (np.abs(np.diff(R, axis=1)) > steep * np.diff(z)).any(axis=0)
    if pad and hot.any():
        from scipy.ndimage import binary_dilation
        hot = binary_dilation(hot, iterations=pad)
    cells = np.flatnonzero(hot)
    if not len(cells):
        return z, R
    k = max(int(np.ceil((z[1] - z[0]) / fine)), 1)
    extra = (z[cells, None] + (z[cells + 1] - z[cells])[:, None] * (np.arange(1, k) / k)).ravel()
    A2, Z2 = np.meshgrid(a_grid, extra, indexing="ij")
    zz = np.r_[z, extra]
    order = np.argsort(zz, kind="stable")
    return zz[order], np.concatenate([R, shape.centre_radius(A2, Z2)], axis=1)[:, order]


def pitch_between_angles(shape, radius, scallop, a_grid, z_grid, R, P, flat, fine=0.5,
                         bent=0.7, reach=1.5):
    """The least pitch, per z of the grid, of the meridians between the grid's angles
    (every `fine` deg) where a grid meridian beside them bends (its allowed arc under
    `bent` of the flat stepover) within `reach` mm in z; inf elsewhere.

    Where the ball's contact passes from one face to another the centre surface has a
    crease, and it may run across the angles at a slant: on the demo's last the 5 deg
    grid met it at 135 deg, z 20.75 and at 140 deg, z 21.9, so at z 21.1 no grid
    meridian bent (least pitch 0.44 mm) while the one at 136.5 deg needed 0.13 mm; the
    turns came 0.43 mm apart there and left 0.0277 mm for a 0.02 mm target.  Only the
    z rows near a bend are asked for: elsewhere neighbouring grid meridians agree."""
    out = np.full(len(z_grid), np.inf)
    R1 = np.gradient(R, z_grid, axis=1)
    hot_rows = P * np.sqrt(1.0 + R1 ** 2) < bent * flat
    steps = np.arange(1, int(round((a_grid[1] - a_grid[0]) / fine))) * fine
    if not hot_rows.any() or not len(steps):
        return out
    jobs, pa, pz = [], [], []
    for i in range(len(a_grid)):
        near = _within(z_grid, z_grid[hot_rows[i] | hot_rows[(i + 1) % len(a_grid)]], reach)
        # one more millimetre each side: the turning is taken over a stepover around a node
        pad = _within(z_grid, z_grid[near], 1.0)
        for s, e in _runs(pad):
            A, Z = np.meshgrid(np.mod(a_grid[i] + steps, 360.0), z_grid[s:e], indexing="ij")
            jobs.append((s, e, near[s:e], A.shape))
            pa.append(A.ravel())
            pz.append(Z.ravel())
    if not jobs:
        return out
    Rf = shape.centre_radius(np.concatenate(pa), np.concatenate(pz))   # one call: the workers
    k = 0
    for s, e, near, shape_ in jobs:
        n = shape_[0] * shape_[1]
        Pf = allowed_pitch(radius, scallop, z_grid[s:e], Rf[k:k + n].reshape(shape_)).min(axis=0)
        k += n
        out[s:e] = np.where(near, np.minimum(out[s:e], Pf), out[s:e])
    return out


def _within(z, marks, reach):
    """True at the z nodes within `reach` of one of `marks` (sorted)."""
    if not len(marks):
        return np.zeros(len(z), bool)
    i = np.searchsorted(marks, z)
    lo, hi = marks[np.clip(i - 1, 0, len(marks) - 1)], marks[np.clip(i, 0, len(marks) - 1)]
    return np.minimum(np.abs(z - lo), np.abs(hi - z)) <= reach


def _runs(mask):
    """(start, end) of each run of True in mask."""
    m = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(m == 1), np.flatnonzero(m == -1)))


def finishing_helix(shape, radius, scallop, z_range, angle_step=1.0, chord_tol=0.004,
                    leave_tol=None, a_start=0.0, min_pitch_fraction=0.02, max_refine=8,
                    cusp_share=0.85, grid_dz=0.5, gouge_tol=0.006):
    """The finishing helix: (a, z, R) arrays and the pitch between turns.

    The scallop budget is shared: the moves along the helix may stand off the true
    cutter locations by `leave_tol` (8 % of the scallop unless given), which can add to
    a cusp, and the pitch is chosen for `cusp_share` of the scallop (85 %): the cusp
    relation uses the curvature of a 5 deg x 0.5 mm grid, and on a real last about one
    sample in a thousand sat more than 10 % over a cusp planned at 92 %.

    `gouge_tol` bounds the tool's depth over every move (bound_moves): 0.006 mm, under
    the issue's 0.01 with room for the surface drop's own error.

    Every angle needs its own pitch at each z; the helix takes at each z the smallest
    over the angles (its turn density is the largest, u(z) = integral dz / min_a P), so
    z rises with A alone: one smooth axial feed, no back-and-forth within a turn.  (A
    helix spreading its turns per angle makes fewer turns, but its z swings by
    millimetres per degree where the angles' needs differ, and such steep moves cross
    facet-sized bumps that no check inside a move sees.)

    The turn density is the integral alone, with no margin taken over a window in z:
    the curvature in the cusp relation is already the meridian's turning over a stepover
    (allowed_pitch).  A window of the whole flat stepover, as before, spread the least
    pitch of the heel and toe 8 mm each side: 224k cutter locations and a 29 min cycle
    for a 12 mm ball at 2 mm on the demo's last, against 23k and 3 min now, the scallop
    within 10 % of the target on both.  (On a test dome, 0.0498 mm for 0.05.)"""
    if leave_tol is None:
        leave_tol = 0.08 * scallop
    full, scallop = scallop, min(cusp_share * scallop, max(scallop - leave_tol, 0.5 * scallop))
    flat = 2.0 * np.sqrt(max(radius ** 2 - (radius - scallop) ** 2, 0.0))
    z_lo, z_hi = z_range
    da = 5.0
    a_grid = np.arange(0.0, 360.0, da)
    z_grid, Rg = pitch_grid(shape, a_grid, z_lo, z_hi, dz=grid_dz)
    P = allowed_pitch(radius, scallop, z_grid, Rg)
    between = pitch_between_angles(shape, radius, scallop, a_grid, z_grid, Rg, P, flat)
    P = np.clip(P, min_pitch_fraction * flat, 3.0 * flat)
    from scipy.ndimage import minimum_filter1d
    P = minimum_filter1d(P, size=3, axis=0, mode="wrap")
    inv = np.maximum((1.0 / P).max(axis=0),
                     1.0 / np.clip(between, min_pitch_fraction * flat, np.inf))
    u = np.r_[0.0, np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(z_grid))]
    N = max(int(np.ceil(u[-1])), 1)
    n = max(int(round(360.0 / angle_step)), 8)
    t = np.arange(N * n + 1) / n                         # turns done
    zz = np.interp(t / N * u[-1], u, z_grid)
    zz[-1] = z_hi
    pitches = (zz[n:] - zz[:-n])
    # a whole turn at each end of the z range: otherwise an angle meets the range's end
    # only where the helix starts or stops, and the heel and toe faces beyond its last
    # crossing there go uncut (up to 3.3 mm left on the toe tip for a 12 mm ball)
    ring = np.arange(1, n + 1) / n
    a = a_start + 360.0 * np.r_[0.0, ring, 1.0 + t[1:], 1.0 + N + ring]
    zz = np.r_[z_lo, np.full(n, z_lo), zz[1:], np.full(n, z_hi)]
    am = np.mod(a, 360.0)
    R = shape.centre_radius(am, zz)
    a, zz, R = refine(shape, a, zz, R, chord_tol, min(leave_tol, full - scallop),
                      max_refine)
    # the moves' depth bounded over their whole length, not only where refine looked
    a, zz, R = bound_moves(shape, a, zz, R, radius, gouge_tol)
    return a, zz, R, pitches


def refine(shape, a, z, R, chord_tol, leave_tol, max_rounds=8):
    """Insert cutter locations where the straight (joint-space) move between two of them
    passes more than chord_tol inside, or leave_tol outside, the true cutter location at
    its quarter, middle or three-quarter point.  Each round checks only the segments the
    previous round split.

    Where the true cutter location jumps (the ball's contact runs off a wall that is
    parallel to the radial direction, at its equator: a last's heel and toe ends), no
    split converges; such a segment, still too deep after the last round, is lifted over
    the jump instead: up to the higher radius at its start, across, down at its end.
    Both radial moves end at a true cutter location, so neither digs in.

    A split segment's halves have their middles at its quarter points, already known:
    each later round asks the drop-cutter for two points per segment, not three."""
    w = np.array([0.25, 0.5, 0.75])
    todo = np.arange(len(a) - 1)             # segment k runs from point k to k + 1
    mid = None                               # the true location at each todo's middle
    for rnd in range(max_rounds + 1):
        if not len(todo):
            break
        a0, z0, R0 = a[todo, None], z[todo, None], R[todo, None]
        a1, z1, R1 = a[todo + 1, None], z[todo + 1, None], R[todo + 1, None]
        aq, zq = a0 + w * (a1 - a0), z0 + w * (z1 - z0)
        if mid is None:
            Rq = shape.centre_radius(np.mod(aq, 360.0), zq)
        else:
            Rq = np.empty(aq.shape)
            Rq[:, 1] = mid
            Rq[:, ::2] = shape.centre_radius(np.mod(aq[:, ::2], 360.0), zq[:, ::2])
        lin = R0 + w * (R1 - R0)
        deep = (Rq - lin).max(axis=1) > chord_tol
        bad = deep | ((lin - Rq).max(axis=1) > leave_tol)
        if rnd == max_rounds:
            k = todo[deep]
            if len(k):
                top = np.maximum(np.maximum(R[k], R[k + 1]), Rq[deep].max(axis=1))
                a, z, R = _insert_level(a, z, R, k, top)
            break
        k = todo[bad]
        if not len(k):
            break
        am, zm, Rm = aq[bad, 1], zq[bad, 1], Rq[bad, 1]
        a = np.insert(a, k + 1, am)
        z = np.insert(z, k + 1, zm)
        R = np.insert(R, k + 1, Rm)
        # the split segments are now at k + j and k + j + 1 (j inserted before them)
        shift = k + np.arange(len(k))
        todo = np.sort(np.r_[shift, shift + 1])     # shift[i] + 1 < shift[i + 1]
        mid = Rq[bad][:, ::2].ravel()
    return a, z, R


def bound_moves(shape, a, z, R, radius, tol, margin=1e-3, rounds=6):
    """Make the bound of moves.py, over the whole of every move, at most `tol`: moves
    whose samples (at most spacing_for_margin apart) reach deeper are split at their
    deepest sample, and those still too deep after `rounds` splits are lifted over it
    (as in refine: up, across at the highest true location on the move's samples, down).

    refine's checks at a quarter, a half and three quarters of a move miss what lies
    between them: at the custom last's heel end, where the true location jumps 2.1 mm
    within 0.014 mm of z, 0.0139 mm between them for a 6 mm ball at 0.02 mm."""
    h = spacing_for_margin(radius, margin)
    todo = np.arange(len(a) - 1)
    for rnd in range(rounds + 1):
        if not len(todo):
            break
        k, t, e = cover_moves(a[todo], z[todo], R[todo], a[todo + 1], z[todo + 1], R[todo + 1],
                              radius, h)
        if not len(k):
            break
        g = todo[k]
        aq, zq = a[g] + t * (a[g + 1] - a[g]), z[g] + t * (z[g + 1] - z[g])
        Rq = shape.centre_radius(np.mod(aq, 360.0), zq)
        Rl = R[g] + t * (R[g + 1] - R[g])
        over = Rq - Rl + e[k]
        hi = np.flatnonzero(over > tol)
        if len(hi):         # R* - R is loose where R* jumps: the exact depth there
            over[hi] = np.minimum(over[hi], shape.depth(aq[hi], zq[hi], Rl[hi], Rq[hi]) + e[k][hi])
        # per move: its deepest sample
        order = np.lexsort((-over, k))
        first = order[np.r_[True, k[order][1:] != k[order][:-1]]]
        bad = first[over[first] > tol]
        if not len(bad):
            break
        moves = g[bad]
        if rnd == rounds:
            a, z, R = _lift(shape, a, z, R, moves, radius, h, g, Rq)
            break
        a = np.insert(a, moves + 1, aq[bad])
        z = np.insert(z, moves + 1, zq[bad])
        R = np.insert(R, moves + 1, Rq[bad])
        shift = moves + np.arange(len(moves))
        todo = np.sort(np.r_[shift, shift + 1])
    return a, z, R


def _lift(shape, a, z, R, moves, radius, h, g, Rq):
    """Lift each of `moves` over its jump: the move across at `top`, the highest true
    location on the samples of the sloped move and of the level one (not the same
    samples: a level move is shorter in joint space), and its ends."""
    top = np.maximum(R[moves], R[moves + 1])
    on = np.isin(g, moves)
    np.maximum.at(top, np.searchsorted(moves, g[on]), Rq[on])
    for _ in range(4):          # the level move's samples move a little as top rises
        k2, t2, _ = cover_moves(a[moves], z[moves], top, a[moves + 1], z[moves + 1], top, radius, h)
        if not len(k2):
            break
        m = moves[k2]
        R2 = shape.centre_radius(np.mod(a[m] + t2 * (a[m + 1] - a[m]), 360.0),
                                 z[m] + t2 * (z[m + 1] - z[m]))
        if not (R2 > top[k2]).any():
            break
        np.maximum.at(top, k2, R2)
    return _insert_level(a, z, R, moves, top)


def _insert_level(a, z, R, k, top):
    """Moves k lifted to `top`: the points (a_k, z_k, top) and (a_k+1, z_k+1, top)
    inserted between k and k + 1 (up, across, down)."""
    ins = np.repeat(k + 1, 2)
    return (np.insert(a, ins, np.ravel(np.c_[a[k], a[k + 1]])),
            np.insert(z, ins, np.ravel(np.c_[z[k], z[k + 1]])),
            np.insert(R, ins, np.ravel(np.c_[top, top])))


# -- roughing ---------------------------------------------------------------------------

def roughing_passes(rough_shape, radius, z_range, blank_radius, stepdown, scallop, angle_step,
                    feed, blank_shape=None, max_layers=60):
    """Helical layers down to the allowance offset, each at most `stepdown` deeper than
    the material left by the layer before (the blank: a cylinder of blank_radius, or a
    pre-formed blank, `blank_shape` = the last offset by the blank's offset)."""
    if stepdown <= 0:
        raise InputError("roughing", f"stepdown must be > 0 mm (got {stepdown})")
    pitch = 2.0 * np.sqrt(max(radius ** 2 - (radius - min(scallop, radius)) ** 2, 0.0))
    pitch = float(np.clip(pitch, 0.2 * radius, 1.6 * radius))
    z_lo, z_hi = z_range
    n_turns = max(int(np.ceil((z_hi - z_lo) / pitch)), 1)
    pitch = (z_hi - z_lo) / n_turns
    n = max(int(round(360.0 / angle_step)), 8)
    a = np.arange(n_turns * n + 1) * (360.0 / n)
    z = z_lo + pitch * a / 360.0
    floor_R = rough_shape.centre_radius(np.mod(a, 360.0), z)
    # the floor between two samples may rise above their chord (the heel and toe ends):
    # refined like the finishing helix, so no layer digs into the allowance by more than
    # a quarter of it
    a, z, floor_R = refine(rough_shape, a, z, floor_R, 0.25 * max(rough_shape.allowance, 0.04), np.inf)
    top = blank_radius + radius                 # the ball just touching the blank
    prev = np.full_like(floor_R, top)
    if blank_shape is not None:
        prev = np.minimum(prev, blank_shape.centre_radius(np.mod(a, 360.0), z))
    turn = np.minimum(np.floor(a / 360.0 + 1e-9).astype(int), n_turns - 1)
    starts = np.searchsorted(a, 360.0 * np.arange(n_turns + 1) - 1e-9)
    passes = []
    for k in range(1, max_layers + 1):
        # never more than stepdown below what the previous layer left
        R = np.maximum(prev - stepdown, floor_R)
        cuts = R < prev - 1e-6
        if not cuts.any():
            break
        cut_turn = np.zeros(n_turns, bool)
        cut_turn[np.unique(turn[cuts])] = True
        # contiguous runs of cutting turns, each a pass
        edges = np.flatnonzero(np.diff(np.r_[0, cut_turn.astype(int), 0]))
        for t0, t1 in zip(edges[::2], edges[1::2]):
            i0, i1 = starts[t0], min(starts[t1], len(a) - 1)
            sl = slice(i0, i1 + 1)
            passes.append(Pass("rough", a[sl].copy() + 360.0 * 0, z[sl].copy(), R[sl].copy(), feed))
        prev = np.minimum(prev, R)
    return passes, pitch


# -- everything -------------------------------------------------------------------------

def plan(vertices, faces, tool_diameter, scallop, machine, frame_axis=None, roughing=True,
         progress=None, surface=None, mesh_tolerance=0.05, workers=1):
    """Roughing + finishing for a last mesh (canonical frame, mm) on `machine` (a dict
    from post.load_machine).  With `surface` (surface.Surface, canonical frame: the
    last's B-spline, of which the mesh is a tessellation within `mesh_tolerance`) the
    finishing cutter locations are on the surface itself, not on the mesh.  `workers`:
    processes for the drop-cutter queries (parallel.py; 1 inside the FreeCAD GUI)."""
    if not np.isfinite(scallop) or scallop <= 0:
        raise InputError("scallop", f"target scallop height must be > 0 mm (got {scallop})")
    tool = BallCutter(float(tool_diameter))
    r = tool.radius
    if scallop >= r:
        raise InputError("scallop", f"target scallop {scallop} mm is not below the ball radius {r} mm")
    v, f = check_mesh(vertices, faces)
    frame = part_frame(v, f, axis=frame_axis or machine.get("axis"))
    pv = to_part(v, frame)
    stubs = machine.get("clamp_stubs", {})
    part_surface = None
    if surface is not None:
        part_surface = surface.transformed(frame["rotation"], frame["origin"])
    shape = ProtectedShape(pv, f, r, stubs, surface=part_surface, mesh_tolerance=mesh_tolerance,
                           workers=workers)
    rho_max = float(np.hypot(pv[:, 0], pv[:, 1]).max())
    blank = machine.get("blank", {}) or {}
    blank_radius = float(blank.get("radius") or (rho_max + blank.get("margin", 3.0)))
    if blank_radius < rho_max:
        raise InputError("machine", f"blank radius {blank_radius:.1f} mm is smaller than the last "
                                    f"({rho_max:.1f} mm from the axis)")
    safe = machine.get("safe_radius") or (blank_radius + r + machine.get("clearance", 5.0))
    feeds = machine.get("feeds", {})
    passes = []
    rough_pitch = None
    if roughing:
        ro = machine.get("roughing", {})
        rshape = ProtectedShape(pv, f, r, stubs, allowance=float(ro.get("allowance", 0.8)),
                                workers=workers)
        bshape = None
        if blank.get("offset"):
            bshape = ProtectedShape(pv, f, r, {}, allowance=float(blank["offset"]))
        rough, rough_pitch = roughing_passes(rshape, r, shape.z_range, blank_radius,
                                             float(ro.get("stepdown", 4.0)), float(ro.get("scallop", 0.3)),
                                             float(ro.get("angle_step_deg", 2.0)), float(feeds.get("rough", 4000.0)),
                                             blank_shape=bshape)
        close = getattr(rshape.drop, "close", None)
        if close:
            close()                  # the roughing drop's worker processes (parallel.py)
        passes += rough
    if progress:
        progress(1, 3, "finishing helix")
    a, z, R, pitches = finishing_helix(shape, r, scallop, shape.z_range,
                                       angle_step=float(machine.get("angle_step_deg", 1.0)))
    passes.append(Pass("finish", a, z, R, float(feeds.get("finish", 3000.0))))
    for p in passes:
        if p.R.min() < r - 1e-9:
            raise InputError("toolpath", "the cutter would cross the rotary axis: check the axis/stubs")
    travel = machine.get("travel", {}).get("radial")
    if travel and safe - r > travel[1]:
        raise InputError("machine", f"safe radius {safe - r:.1f} mm (tool tip) is beyond the radial "
                                    f"travel {travel[1]} mm")
    return Toolpath(tool=tool, passes=passes, safe_radius=float(safe),
                    frame={"rotation": frame["rotation"].tolist(), "origin": frame["origin"].tolist()},
                    stepover={"min": float(pitches.min()), "max": float(pitches.max()),
                              "mean": float(pitches.mean()),
                              "flat_formula": float(2 * np.sqrt(r * r - (r - scallop) ** 2)),
                              "roughing": rough_pitch},
                    limits={"z_range": list(shape.z_range), "last_z": [shape.zmin, shape.zmax],
                            "stubs": [list(s) for s in shape.stubs], "blank_radius": blank_radius},
                    params={"scallop": scallop, "plunge_feed": float(feeds.get("plunge", 500.0)),
                            "mesh_part": (pv, f), "shape": shape, "drop": shape.drop,
                            "surface_part": part_surface, "mesh_tolerance": mesh_tolerance})
