"""Finishing helix, scallop-based stepover, roughing, stubs, and the stock simulation."""
import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.toolpath.cutter import flat_scallop, scallop_on_centre_curve, stepover_for_scallop
from LastWorkbench.core.toolpath.post import load_machine
from LastWorkbench.core.toolpath.moves import cover_path, spacing_for_margin, xyz
from LastWorkbench.core.toolpath.stock import path_gouge, simulate
from LastWorkbench.core.toolpath.strategy import (Pass, ProtectedShape, allowed_pitch, bound_moves, finishing_helix,
                                                  plan)
from tests.core.toolpath_meshes import domed, ring_mesh, spheroid


def revolution(profile, z, m=240):
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return ring_mesh(np.array([np.c_[rho * np.sin(th), rho * np.cos(th), np.full(m, zz)]
                               for rho, zz in zip(profile, z)]))


def machine(**over):
    m = load_machine("linuxcnc")
    m["clamp_stubs"] = {"heel": {"length": 6.0, "radius": 6.0}, "toe": {"length": 6.0, "radius": 6.0}}
    m["angle_step_deg"] = 2.0
    m.update(over)
    return m


def test_flat_scallop_figure():
    assert abs(flat_scallop(3.0, 0.5) - 0.0104) < 1e-4          # FIELD.md: 6 mm ball, 0.5 mm


@pytest.mark.parametrize("kappa", [-0.02, -0.005, -2e-9, 0.0, 1.2e-9, 3e-8, 0.01, 0.03])
def test_stepover_inverts_scallop(kappa):
    s = stepover_for_scallop(3.0, 0.02, kappa)
    assert abs(scallop_on_centre_curve(3.0, s, kappa) - 0.02) < 1e-9
    flat = stepover_for_scallop(3.0, 0.02, 0.0)
    assert (s > flat) == (kappa > 0) or kappa == 0           # convex allows more, concave less
    assert abs(s - flat) <= 4.0 * abs(kappa) * flat          # and nearly straight, nearly flat


def test_pitch_on_a_round_meridian_is_the_exact_arc():
    """A ball-centre meridian that is a circle arc (radius 40 mm, convex) on an uneven
    grid: the allowed arc along it is the cusp relation's for that curvature."""
    z = np.r_[np.linspace(-20.0, 0.0, 41), np.linspace(0.05, 20.0, 400)]
    R = (np.sqrt(40.0 ** 2 - z ** 2) - 20.0)[None, :]
    P = allowed_pitch(3.0, 0.02, z, R)
    arc = P * np.sqrt(1.0 + (z / np.sqrt(40.0 ** 2 - z ** 2)) ** 2)
    inner = np.abs(z) < 18.0
    exact = stepover_for_scallop(3.0, 0.02, 1.0 / 40.0)
    assert np.abs(arc[0, inner] / exact - 1.0).max() < 0.01


@pytest.mark.parametrize("turn_deg", [10.0, 30.0, 60.0])
def test_kink_in_the_centre_meridian_turns_over_the_stepover(turn_deg):
    """Where the ball meets two faces at once the centre meridian kinks (concave).  The
    cusp across it is that of an arc turning by the kink's angle over the arc s between
    the turns, so the pitch there is a fraction of the flat one, not the 0.1 mm that
    the kink's finite-difference curvature (turn / 0.05 mm) makes of it."""
    z = np.linspace(0.0, 20.0, 401)                                    # 0.05 mm
    R = (30.0 + np.tan(np.radians(turn_deg)) * np.maximum(z - 10.0, 0.0))[None, :]
    P = allowed_pitch(3.0, 0.05, z, R)
    slope = np.gradient(R[0], z)
    arc = P[0] * np.sqrt(1.0 + slope ** 2)
    k = np.argmin(np.abs(z - 10.0))
    s = arc[k]
    # the fixed point: s keeps the cusp of a circle turning by the kink over s at 0.05
    assert scallop_on_centre_curve(3.0, s, -np.radians(turn_deg) / s) == pytest.approx(0.05, rel=0.02)
    flat = stepover_for_scallop(3.0, 0.05, 0.0)
    assert 0.3 * flat < s < flat
    assert np.allclose(arc[np.abs(z - 10.0) > flat], flat)             # straight away from it


class SlantedFillet:
    """A centre surface (radius 20 mm) whose meridians turn up 30 deg over a concave
    arc of radius 1 mm (a fillet of 4 mm on the part, for a 6 mm ball) at z = 10 +
    8 |sin a|: the fillet runs across the angles at a slant, up to 0.7 mm in z between
    two of the planner's 5 deg meridians."""
    r, stubs, z_range = 3.0, [], (0.0, 22.0)

    def centre_radius(self, a, z):
        u = np.asarray(z, float) - (10.0 + 8.0 * np.abs(np.sin(np.radians(a))))
        b, rc = np.radians(30.0), 1.0
        u1 = rc * np.sin(b)
        arc = rc - np.sqrt(rc * rc - np.clip(u, 0.0, u1) ** 2)
        return 20.0 + np.where(u <= u1, arc, rc * (1 - np.cos(b)) + np.tan(b) * (u - u1))

    def depth(self, a, z, R, R_star):
        return np.maximum(R_star - R, 0.0)


def meridian_cusp(shape, a, z_turns, r, h=0.004):
    """Largest material left between the turns at z_turns on the meridian at angle a,
    in its plane (the planner's cusp relation works there): the part's profile is the
    inner envelope of the balls along the dense centre meridian."""
    from scipy.spatial import cKDTree
    zf = np.arange(z_turns[0], z_turns[-1], h)
    c = np.c_[zf, shape.centre_radius(np.full_like(zf, a), zf)]
    t = np.gradient(c, axis=0)
    t /= np.linalg.norm(t, axis=1)[:, None]
    P = c + r * np.c_[t[:, 1], -t[:, 0]]                               # towards the axis
    P = P[cKDTree(c).query(P)[0] >= r - 1e-6]
    turns = np.c_[z_turns, shape.centre_radius(np.full_like(z_turns, a), z_turns)]
    return float((cKDTree(turns).query(P)[0] - r).max())


def test_a_fillet_slanting_across_the_angles_is_planned_between_them_too():
    """The helix's pitch at each z is the least that any meridian needs.  With needs
    known on 5 deg meridians only, a fillet that lies between two of them at some z
    went unseen there: 0.058 mm left for a 0.05 mm target on the meridians between
    (0.053 on the grid's own).  The meridians between are now asked where a grid
    meridian beside them bends; every meridian, 1.25 deg apart, keeps the target."""
    shape = SlantedFillet()
    a, z, _, _ = finishing_helix(shape, 3.0, 0.05, shape.z_range, angle_step=2.0, gouge_tol=np.inf)
    cusps = [meridian_cusp(shape, at, np.interp(np.arange(0.0, a[-1] - 360.0, 360.0) + at, a, z), 3.0)
             for at in np.arange(0.25, 360.0, 1.25)]
    assert 0.5 * 0.05 < max(cusps) <= 0.05 * 1.1


def test_every_angle_meets_both_ends_of_the_range():
    """The helix starts and ends with a whole turn at the ends of its z range, so the
    heel and toe faces get the ball at every angle (not only where the helix starts or
    stops)."""
    v, f = domed(15.0, 20.0, m=60, cap_rings=6, squash=0.6)
    tp = plan(v, f, 6.0, 0.2, machine(angle_step_deg=4.0), roughing=False)
    fin = tp.passes[-1]
    z_lo, z_hi = tp.limits["z_range"]
    for zz in (z_lo, z_hi):
        a = np.mod(fin.a[np.abs(fin.z - zz) < 1e-9], 360.0)
        assert len(np.unique(np.round(a))) >= 90                      # 4 deg steps: all 90


def turn_pitches(fin, a_deg=90.0):
    """z of each turn of the finishing helix at one angle, and the steps between them."""
    zt = np.interp(np.arange(0, fin.a[-1], 360.0) + a_deg, fin.a, fin.z)
    return zt[:-1], np.diff(zt)


def test_domed_cylinder_pitch_gouge_scallop():
    """A cylinder with domed ends: on the body R = rho + r and the flat pitch; measured
    along the surface normal, no gouge and the target scallop (at least half of it
    reached, so the measure can fail), the stub bands reported apart."""
    v, f = domed(15.0, 20.0, m=120, cap_rings=10, squash=0.6)
    m = machine(angle_step_deg=4.0)
    tp = plan(v, f, 6.0, 0.05, m, roughing=False)
    fin = tp.passes[-1]
    flat = 2 * np.sqrt(9 - (3 - 0.05) ** 2)
    assert np.all(np.diff(fin.a) >= 0)                                # A unwrapped, monotone
    body = (fin.z > 9 + 3) & (fin.z < 29 - 3)                          # domes: 9 mm each
    assert np.all(np.abs(fin.R[body] - 18.0) < 6e-3)                   # 120 facets: sagitta 5.1e-3
    z0, pitch = turn_pitches(fin)
    pb = pitch[(z0 > 12) & (z0 < 26)]
    assert np.all(pb <= flat * 1.0001) and pb.mean() > 0.9 * flat
    rep, left, (theta, zg) = simulate(tp, m, n_theta=4, dz=0.1)
    assert rep["max_gouge_mm"] <= 0.01 and rep["sim_grid"]["path_points_checked"] > 0
    assert 0.5 * 0.05 < rep["max_scallop_mm"] <= 0.05 * 1.1
    # the worst scallop is named where the map has it
    j, k = np.unravel_index(np.nanargmax(left), left.shape)
    assert rep["scallop_worst_at"][0] == theta[j] and abs(rep["scallop_worst_at"][1] - zg[k]) <= 0.1 + 1e-9
    assert rep["machined_fraction"] > 0.85
    assert 0 < rep["not_machined"]["stub"]["fraction"] < 0.12          # discs of r_stub + r


def test_convex_meridian_wider_stepover_same_scallop():
    """A spheroid (convex along the axis, meridian radius b^2/a = 27 mm at the equator):
    the curved-surface stepover beats the flat one by most of the exact gain, and the
    simulated scallop still meets the target."""
    v, f = spheroid(12.0, 18.0, m=120, n_rings=50)
    m = machine(angle_step_deg=4.0)
    tp = plan(v, f, 6.0, 0.03, m, roughing=False)
    # the pitch is planned for 85 % of the scallop (the rest: the along-path budget and
    # a margin)
    flat = stepover_for_scallop(3.0, 0.85 * 0.03, 0.0)
    gain = stepover_for_scallop(3.0, 0.85 * 0.03, 1.0 / (18.0 ** 2 / 12.0 + 3.0)) / flat   # 1.05
    z0, pitch = turn_pitches(tp.passes[-1])
    z0 -= 18.0                                                          # part frame: from the pole
    assert pitch[np.abs(z0) < 4].mean() > flat * (1 + 0.5 * (gain - 1))
    rep, _, _ = simulate(tp, m, n_theta=3, dz=0.1, path_check=False)
    assert rep["max_gouge_mm"] <= 0.01
    assert 0.5 * 0.03 < rep["max_scallop_mm"] <= 0.03 * 1.1


def test_no_dig_where_the_contact_jumps():
    """Flat end faces, one of them tilted: near them the ball's contact runs off a rim at
    its equator and the true cutter location jumps by millimetres between neighbouring
    cutter locations.  The helix is lifted over each jump (two points at one angle), and
    no point inside any move comes into the last by more than the issue's 0.01 mm
    (exact drop-cutter at four points per move; before the lift it was millimetres)."""
    th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    rings = [np.c_[20 * np.sin(th), 20 * np.cos(th), np.full(72, z)] for z in (0.0, 10.0, 20.0)]
    rings.append(np.c_[20 * np.sin(th), 20 * np.cos(th), 30 + 6 * np.sin(th)])
    v, f = ring_mesh(np.array(rings))
    m = machine(angle_step_deg=4.0)
    tp = plan(v, f, 6.0, 0.2, m, roughing=False)
    fin = tp.passes[-1]
    lifts = np.flatnonzero((np.diff(fin.a) == 0) & (np.abs(np.diff(fin.R)) > 0.5))
    assert len(lifts) > 10
    depth, _, n, h = path_gouge(tp)
    assert n > 3 * len(fin.a) and depth <= 0.01


def test_every_move_is_bounded_not_only_where_refine_looks():
    """The same part: refine checks a quarter, a half and three quarters of each move;
    between them its helix digs in deeper than the planner's 0.006 mm.  After
    bound_moves, the bound over the whole of every move (samples 0.155 mm apart plus the
    ball between them) is within it."""
    th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    rings = [np.c_[20 * np.sin(th), 20 * np.cos(th), np.full(72, z)] for z in (0.0, 10.0, 20.0)]
    rings.append(np.c_[20 * np.sin(th), 20 * np.cos(th), 30 + 6 * np.sin(th)])
    v, f = ring_mesh(np.array(rings))
    tp = plan(v, f, 6.0, 0.2, machine(angle_step_deg=4.0), roughing=False)
    bound, _, n, h = path_gouge(tp)
    assert bound <= 0.006 + 1e-9 and h < 0.16
    shape = tp.params["shape"]
    a, z, R, _ = finishing_helix(shape, 3.0, 0.2, shape.z_range, angle_step=4.0, gouge_tol=np.inf)
    tp.passes[-1] = Pass("finish", a, z, R, 3000.0)
    assert path_gouge(tp)[0] > 0.007


def test_a_move_that_cuts_the_corner_of_a_jump_is_judged_by_its_depth():
    """Where the ball's side meets an end face, R* jumps (here from the stub's 9 mm to
    the rim's 20 mm within microns of z), and R* - R along a move across it is the
    jump's 11 mm, while the ball is in the face by the move's z past the jump.  A move
    2 microns past stays as it is (it was split six times and lifted); one 40 microns
    past is still bounded, to the exact depth."""
    from LastWorkbench.core.toolpath.envelope import MeshDistance
    v, f = revolution(np.full(4, 20.0), np.linspace(0, 30, 4), m=120)
    m = machine()
    shape = ProtectedShape(v, f, 3.0, m["clamp_stubs"])
    dist = MeshDistance(v, f)
    for past, kept in ((0.002, True), (0.04, False)):
        a = np.array([10.0, 10.0 + 2 * past])
        z = np.array([-3.0 - past, -3.0 + past])
        R = shape.centre_radius(a, z)
        assert R[1] - R[0] > 10.0
        a2, z2, R2 = bound_moves(shape, a, z, R, 3.0, 0.006)
        assert (len(a2) == 2) == kept, (past, len(a2))
        aq, zq, Rq, e = cover_path(a2, z2, R2, 3.0, spacing_for_margin(3.0))
        depth = 3.0 - dist(xyz(aq, zq, Rq), reach=3.0)
        assert depth.max() + e.max() <= 0.006 + 1e-9
        if kept:
            assert 0.001 < depth.max() < 0.003          # it does cut the corner, by microns


def test_path_gouge_deepest_first_finds_the_exhaustive_maximum():
    """The path check takes exact distances deepest first and stops once R* - R (a bound
    on the depth) is below the deepest cut found: it must report what the exact distance
    at every flagged point gives.  A plan with dents pushed into it at random moves."""
    from LastWorkbench.core.toolpath.envelope import MeshDistance
    v, f = spheroid()
    m = machine(angle_step_deg=6.0)
    tp = plan(v, f, 6.0, 0.2, m, roughing=False)
    fin = tp.passes[-1]
    rng = np.random.default_rng(3)
    dent = rng.choice(np.flatnonzero((fin.z > -15) & (fin.z < 15)), 40, replace=False)
    fin.R[dent] -= rng.uniform(0.005, 0.08, len(dent))
    depth, where, n, h = path_gouge(tp, chunk=7)
    # exhaustive: the exact ball-to-mesh distance at every sample of every move
    pv, ff = tp.params["mesh_part"]
    a, z, R, e = cover_path(fin.a, fin.z, fin.R, 3.0, h)
    gap = MeshDistance(pv, ff)(xyz(a, z, R), reach=3.0)
    exhaustive = float((3.0 - gap + e).max())
    assert exhaustive > 0.02                      # the dents do cut in
    assert abs(depth - exhaustive) < 1e-9
    assert n == len(a) and h < 0.16


def test_roughing_stepdown_allowance_and_stubs():
    z = np.linspace(0, 30, 4)
    v, f = revolution(np.full(4, 20.0), z, m=120)
    m = machine(blank={"radius": 32.0, "margin": 0, "offset": None}, angle_step_deg=6.0)
    m["roughing"] = dict(m["roughing"], stepdown=3.0, allowance=0.8)
    tp = plan(v, f, 6.0, 0.3, m)     # the finish is not under test here
    rough = [p for p in tp.passes if p.op == "rough"]
    assert len(rough) >= 3
    # the layers step down by at most the stepdown, and stop at the allowance
    Rs = np.array([p.R for p in rough if len(p.R) == len(rough[0].R)])
    assert np.all(np.diff(Rs, axis=0) >= -3.0 - 1e-9)
    body = (rough[0].z > 3) & (rough[0].z < 27)
    assert abs(Rs[-1][body].min() - (20.0 + 3.0 + 0.8)) < 0.01    # 120 facets: sagitta 0.007
    # stubs kept: near the ends the ball centre stays at stub radius + r or above
    for p in tp.passes:
        assert np.all(p.R[(p.z < -3) | (p.z > 33)] >= 6.0 + 3.0 - 1e-9)


def test_bad_parameters():
    v, f = revolution(np.full(3, 20.0), np.array([0.0, 10, 20]), m=60)
    with pytest.raises(InputError):
        plan(v, f, 0.0, 0.02, machine())
    with pytest.raises(InputError):
        plan(v, f, 6.0, 0.0, machine())
    with pytest.raises(InputError):
        load_machine("no_such_post")
