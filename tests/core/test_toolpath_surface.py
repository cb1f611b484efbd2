"""The last's B-spline surface: derivatives, closest points, and the drop-cutter finished
on it.  A ball resting on a mesh sits up to the facet sag too deep in a convex last
(0.054 mm on a real last's 0.05 mm mesh); on the surface it must not."""
import numpy as np
import pytest
from scipy.interpolate import BSpline

from LastWorkbench.core.toolpath.droptool import DropCutter
from LastWorkbench.core.toolpath.post import load_machine
from LastWorkbench.core.toolpath.stock import simulate
from LastWorkbench.core.toolpath.strategy import plan, to_part
from LastWorkbench.core.toolpath.surface import basis_derivatives
from LastWorkbench.core.toolpath.surface_drop import SurfaceDrop
from LastWorkbench.core.toolpath.tessellate import tessellate
from tests.core.toolpath_meshes import capsule_surface


def test_basis_derivatives_match_scipy():
    rng = np.random.default_rng(1)
    k = 3
    t = np.r_[[0.0] * 4, np.sort(rng.random(7)) * 10, [10.0] * 4]
    x = rng.random(500) * 10
    span, D = basis_derivatives(t, k, x, 2)
    n = len(t) - k - 1
    for d in range(3):
        for i in range(n):
            c = np.zeros(n)
            c[i] = 1.0
            b = BSpline(t, c, k)
            ref = b.derivative(d)(x) if d else b(x)
            j = i - (span - k)
            mine = np.where((j >= 0) & (j <= k), D[np.arange(len(x)), d, np.clip(j, 0, k)], 0.0)
            assert np.abs(mine - ref).max() < 1e-9 * max(1.0, np.abs(ref).max())


def test_derivatives_match_finite_differences():
    S = capsule_surface()
    rng = np.random.default_rng(2)
    u, v = rng.random(400), rng.uniform(S.v_range[0] + 1, S.v_range[1] - 1, 400)
    X, Xu, Xv, Xuu, Xuv, Xvv = S.derivatives(u, v)
    assert np.abs(X - S(u, v)).max() < 1e-12
    h = 1e-5
    d1 = lambda i, du, dv: S.derivatives(u + du, v + dv)[i]   # noqa: E731
    for got, i, du, dv in ((Xu, 0, h, 0), (Xv, 0, 0, h), (Xuu, 1, h, 0), (Xuv, 1, 0, h), (Xvv, 2, 0, h)):
        fd = (d1(i, du, dv) - d1(i, -du, -dv)) / (2 * h)
        assert np.abs(got - fd).max() < 1e-5 * max(1.0, np.abs(got).max())


def test_closest_point_is_the_foot_of_the_normal():
    S = capsule_surface()
    rng = np.random.default_rng(3)
    u, v = rng.random(2000), rng.uniform(S.v_range[0] + 8, S.v_range[1] - 8, 2000)
    X, Xu, Xv = S.derivatives(u, v)[:3]
    n = np.cross(Xu, Xv)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= np.sign(np.einsum("ij,ij->i", n, np.c_[X[:, :2], np.zeros(len(X))]))[:, None]   # outward
    P = X + 2.0 * n
    uv, F, N, ok = S.closest(P)
    assert ok.mean() > 0.999
    assert np.linalg.norm(F[ok] - X[ok], axis=1).max() < 1e-7
    assert np.abs(np.linalg.norm(P - F, axis=1)[ok] - 2.0).max() < 1e-9
    # moved back onto the surface from points on a mesh of it, normals outward
    v_, f_, _ = tessellate(S, 0.1)
    tri = v_[f_[:500]]
    c = tri.mean(1)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    Q, NQ = S.onto(c, fn)
    uvq = S.closest(Q)[0]
    assert np.linalg.norm(S(uvq[:, 0], uvq[:, 1]) - Q, axis=1).max() < 1e-6
    assert np.linalg.norm(Q - c, axis=1).max() <= 0.1 * 1.01
    assert np.einsum("ij,ij->i", NQ, fn).min() > 0.9


@pytest.mark.parametrize("mirrored", [False, True])
def test_onto_turns_normals_out_of_a_closed_surface_whatever_the_facets_say(mirrored):
    """A mesher can fold a few facets over (the demo's last: at its heel end face), and
    their normals point in.  The foot points' normals are the surface's outward ones
    anyway, for either winding of the surface (a mirror image reverses Xu x Xv)."""
    S = capsule_surface()
    if mirrored:
        S = S.transformed(np.diag([-1.0, 1.0, 1.0]), np.zeros(3))
    assert all(S.closed_ends)
    v_, f_, _ = tessellate(S, 0.1)
    tri = v_[f_[::40]]
    c = tri.mean(1)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    # outward by construction: the capsule's body and domes face away from its centre
    out = np.sign(np.einsum("ij,ij->i", fn, c - np.array([0.0, 0.0, 30.0])))
    fn *= out[:, None]
    folded = np.arange(len(c)) % 3 == 0
    fn[folded] *= -1.0
    Q, NQ = S.onto(c, fn)
    away = Q - np.array([0.0, 0.0, 30.0])
    assert np.einsum("ij,ij->i", NQ, away).min() > 0
    assert np.einsum("ij,ij->i", NQ, fn)[folded].max() < 0         # against the folded facets


def _grid_distance(S, c, end, n_u=720, n_v=150):
    """The least distance from each c to a fine grid near the closed end (reference)."""
    vb = S.v_range[end]
    span = np.diff(S.v_knots[:2] if end == 0 else S.v_knots[-2:])[0]
    v = vb + (1 - 2 * end) * span * np.r_[0.0, np.geomspace(1e-6, 1.0, n_v)]
    U, V = np.meshgrid(np.linspace(0, 1, n_u, endpoint=False), v)
    X = S(U.ravel(), V.ravel())
    return np.array([np.linalg.norm(X - p, axis=1).min() for p in c])


def test_closest_point_at_a_pole_is_found_and_trusted_only_where_it_holds():
    """A last's toe tip is a pole (the end row collapsed): a ball passing just clear of
    it had its distance unchecked (0.019 mm of gouge reported at the demo's toe, where
    the ball cleared it), and where the search ended on the pole with the wrong u it
    was not nearest.  Here the tip is a cone: the pole is the foot of a point beyond it
    within 31 deg of the axis (|x| / z <= 0.6), and of no point further out."""
    S = capsule_surface(zs=[-8.0, -8.0, -2.0, 10.0, 30.0, 50.0, 62.0, 66.0, 72.0],
                        scale=[0.0, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.0])
    tip = np.array([0.0, 0.0, 72.0])
    th = np.radians(np.arange(0, 360, 15))
    cone = lambda ratio: np.c_[ratio * np.cos(th), ratio * np.sin(th), np.ones_like(th)]  # noqa: E731
    for ratio, held in ((0.0, True), (0.3, True), (0.55, True), (0.7, False), (1.0, False)):
        w = cone(ratio)
        c = tip + 5.0 * w / np.linalg.norm(w, axis=1, keepdims=True)
        # from the seeds, and from the pole with every u (the search's worst start)
        for start in (None, np.c_[np.linspace(0, 1, len(c), endpoint=False), np.full(len(c), S.v_range[1])]):
            uv, F, _, ok = S.closest(c, uv=start)
            assert ok.all(), (ratio, start is None)
            d = np.linalg.norm(c - F, axis=1)
            ref = _grid_distance(S, c, 1)
            assert (d <= ref + 1e-9).all(), (ratio, (d - ref).max())
            if held:
                assert np.abs(d - 5.0).max() < 1e-9 and np.linalg.norm(F - tip, axis=1).max() < 1e-9
            else:
                assert (d < 5.0 - 1e-3).all()
    # the flat heel end: its pole holds only points on the axis
    heel = np.array([0.0, 0.0, -8.0])
    c = heel + np.c_[0.5 * np.cos(th), 0.5 * np.sin(th), np.full(len(th), -5.0)]
    uv, F, _, ok = S.closest(c, uv=np.c_[np.zeros(len(c)), np.full(len(c), S.v_range[0])])
    assert ok.all()
    d = np.linalg.norm(c - F, axis=1)
    assert (d <= _grid_distance(S, c, 0) + 1e-9).all() and (d < np.linalg.norm(c - heel, axis=1) - 1e-3).all()
    assert S.closest(heel + [0.0, 0.0, -5.0])[3].all()


def test_transformed_surface_is_the_moved_surface():
    S = capsule_surface()
    th = np.radians(7.0)
    rot = np.array([[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]])
    origin = np.array([1.0, -2.0, 3.0])
    T = S.transformed(rot, origin)
    u, v = np.linspace(0, 1, 50), np.linspace(*S.v_range, 50)
    assert np.abs(T(u, v) - (S(u, v) - origin) @ rot.T).max() < 1e-12


@pytest.fixture(scope="module")
def capsule_drops():
    S = capsule_surface()
    coarse = tessellate(S, 0.1)[:2]
    fine = tessellate(S, 0.003)[:2]
    r = 3.0
    md = DropCutter(*coarse, r, axis=(0.0, 0.0))
    return S, md, DropCutter(*fine, r, axis=(0.0, 0.0)), SurfaceDrop(md, S, 0.1)


def test_surface_drop_agrees_with_a_fine_mesh_where_the_coarse_mesh_does_not(capsule_drops):
    S, coarse, fine, on_surface = capsule_drops
    a, z = np.meshgrid(np.arange(0.0, 360.0, 2.5), np.linspace(-10.0, 70.0, 161), indexing="ij")
    ref = fine.centre_radius(a, z)
    err_mesh = coarse.centre_radius(a, z) - ref
    err_surf = on_surface.centre_radius(a, z) - ref
    ok = np.isfinite(ref)
    # the coarse mesh is off by most of its tolerance (the drop sits in the chords' sag),
    # the surface drop by no more than the fine mesh's own tolerance
    assert np.abs(err_mesh[ok]).max() > 0.03
    assert np.abs(err_surf[ok]).max() <= 0.004
    assert on_surface.stats["on_surface"] > 0.95 * ok.sum()


def _true_gouge(tp, S):
    """Deepest cut into the surface S (part frame) at the ends and middle of every
    finishing move, by the exact distance from the ball centre to the surface."""
    r = tp.tool.radius
    p = [p for p in tp.passes if p.op == "finish"][0]
    w = np.array([0.0, 0.5])
    a = np.radians((p.a[:-1, None] + w * np.diff(p.a)[:, None]).ravel())
    z = (p.z[:-1, None] + w * np.diff(p.z)[:, None]).ravel()
    R = (p.R[:-1, None] + w * np.diff(p.R)[:, None]).ravel()
    c = np.c_[R * np.sin(a), R * np.cos(a), z]
    _, X, _, ok = S.closest(c)
    return float((r - np.linalg.norm(c - X, axis=1))[ok].max())


def test_finishing_on_the_surface_does_not_gouge_it():
    S = capsule_surface()
    v, f, _ = tessellate(S, 0.1)
    machine = load_machine("linuxcnc")
    on_mesh = plan(v, f, 6.0, 0.05, machine, roughing=False)
    on_surf = plan(v, f, 6.0, 0.05, machine, roughing=False, surface=S, mesh_tolerance=0.1)
    frame = {k: np.asarray(on_surf.frame[k]) for k in ("rotation", "origin")}
    SP = S.transformed(frame["rotation"], frame["origin"])
    assert np.abs(to_part(S(np.r_[0.3], np.r_[20.0]), frame) - SP(np.r_[0.3], np.r_[20.0])).max() < 1e-9
    assert _true_gouge(on_mesh, SP) > 0.03          # resting on the chords
    assert _true_gouge(on_surf, SP) <= 0.01
    sim, _, _ = simulate(on_surf, machine, n_theta=12, dz=0.2)
    assert sim["max_gouge_mm"] <= 0.01
    # the scallop as planned, measured on the surface, the end tips included (where the
    # centre meridian turns across the axis within a millimetre: 0.106 mm before the
    # pitch grid was refined there)
    assert sim["max_scallop_mm"] <= 0.05 * 1.1
    # and with fewer cutter locations: the facet kinks are gone from what the planner sees
    assert on_surf.n_cutter_locations < on_mesh.n_cutter_locations


def test_parallel_drop_gives_the_same_cutter_locations_and_counts(capsule_drops):
    """Worker processes (forked, parallel.py) return exactly what one process does, in
    the same order, and the surface drop's counters add up over the workers."""
    from LastWorkbench.core.toolpath.parallel import ParallelDrop
    S, md, _, _ = capsule_drops
    a, z = np.meshgrid(np.arange(0.0, 360.0, 3.0), np.linspace(-8.0, 68.0, 120), indexing="ij")
    serial = SurfaceDrop(md, S, 0.1)
    ref = serial.centre_radius(a, z, floor=3.0)
    par = ParallelDrop(SurfaceDrop(md, S, 0.1), workers=2, min_batch=100)
    try:
        assert par._pool is not None
        got = par.centre_radius(a, z, floor=3.0)
        assert got.shape == a.shape
        assert np.array_equal(got, ref)
        assert par.stats == serial.stats
        small = par.centre_radius(a[:2, :3], z[:2, :3], floor=3.0)      # below min_batch: in-process
        assert np.array_equal(small, ref[:2, :3])
    finally:
        par.close()
    assert par._pool is None


def _inside_at_or_above(S, a_deg, z, R, r, reach=5.0, step=0.02):
    """Deepest the ball comes into S along each ray at R and above (up to `reach`): > 0
    where the drop is not the first touch from outside."""
    a = np.radians(a_deg)
    worst = np.zeros(len(R))
    for dR in np.arange(0.0, reach, step):
        c = np.c_[(R + dR) * np.sin(a), (R + dR) * np.cos(a), z]
        _, X, _, ok = S.closest(c)
        worst = np.maximum(worst, np.where(ok, r - np.linalg.norm(c - X, axis=1), 0.0))
    return worst


def test_the_ball_rests_on_a_flat_end_face_where_the_mesh_says_it_misses():
    """A capsule with a flat end face across the axis, meshed within 0.1 mm: where the
    ball's side meets the face, the mesh's location jumps up to the mesh's tolerance off
    the surface's in z.  On the surface side of that, the drop from the mesh's
    neighbourhood rests the ball too low, inside the face (0.0011 mm here before the
    trace from above, 0.0155 mm on the custom last's heel); the drop must be the first
    touch of the ball coming down the ray, on every ray near the face."""
    S = capsule_surface(zs=[-2.0, -2.0, -2.0, 10.0, 30.0, 50.0, 62.0, 68.0, 68.0],
                        scale=[0.0, 0.55, 1.0, 1.0, 1.0, 1.0, 1.0, 0.9, 0.0])
    md = DropCutter(*tessellate(S, 0.1)[:2], 3.0, axis=(0.0, 0.0))
    drop = SurfaceDrop(md, S, 0.1)
    a, z = np.meshgrid(np.arange(0.0, 360.0, 15.0), np.arange(-5.0, -1.8, 0.01), indexing="ij")
    a, z = a.ravel(), z.ravel()
    R = drop.centre_radius(a, z)
    hit = np.isfinite(R)
    assert hit.sum() > 0.5 * len(R) and drop.stats["over_jumps"] > 0
    assert _inside_at_or_above(S, a[hit], z[hit], R[hit], 3.0).max() < 1e-4


def _off_axis_tip():
    """A capsule whose toe end is a rounded cone with its tip 12 mm off the axis, at
    a = 0 (as a last's toe)."""
    from LastWorkbench.core.toolpath.surface import Surface
    S0 = capsule_surface(zs=[-8.0, -8.0, -2.0, 10.0, 30.0, 50.0, 62.0, 68.0, 72.0],
                         scale=[0.0, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.6, 0.0])
    P = S0.poles.copy()
    P[:, -1, 1] += 12.0
    P[:, -2, 1] += 6.0
    return Surface(P, S0.u_knots, S0.u_mults, S0.v_knots, S0.v_mults)


def test_closest_point_near_an_off_axis_tip_settles_on_the_nearest():
    """Near a pole Newton's full steps can go round in a cycle (on the demo's toe, 5.08
    to 5.13 mm and back for 40 steps, then the check fell back to a bound 3.4 mm off);
    a step that lands further is taken back half way, so the search never ends further
    than it started.  Points 3 to 6 mm beyond the tip, every way: from the seeds all
    settle, none further than a fine grid of the tip's cap."""
    S = _off_axis_tip()
    tip = S(np.zeros(1), np.array([S.v_range[1]]))[0]
    rng = np.random.default_rng(7)
    w = rng.normal(size=(300, 3))
    w[:, 2] = np.abs(w[:, 2]) + 0.3
    c = tip + w / np.linalg.norm(w, axis=1, keepdims=True) * rng.uniform(3.0, 6.0, (300, 1))
    _, F, _, ok = S.closest(c)
    assert ok.all()
    assert (np.linalg.norm(c - F, axis=1) <= _grid_distance(S, c, 1) + 1e-9).all()
    for it in (3, 8, 30):
        start = np.c_[rng.random(len(c)), S.v_range[1] - rng.uniform(0, 0.3, len(c))]
        F = S.closest(c, uv=start, iterations=it)[1]
        d0 = np.linalg.norm(c - S(start[:, 0], start[:, 1]), axis=1)
        assert (np.linalg.norm(c - F, axis=1) <= d0 + 1e-12).all(), it


def test_a_ball_that_misses_the_mesh_but_grazes_the_surface_is_held_on_it():
    """Past an off-axis tip (a last's toe), a ball passing within the mesh's tolerance of
    the surface misses the mesh (its facets lie inside the convex tip) and was left
    with no location at all: 0.0107 mm into the demo's toe at z 283.64, 4.3 mm past the
    tip.  On every ray the drop must be the first touch from outside, and where it says
    the ball misses, no R along the ray may put it inside."""
    S = _off_axis_tip()
    md = DropCutter(*tessellate(S, 0.1)[:2], 3.0, axis=(0.0, 0.0))
    drop = SurfaceDrop(md, S, 0.1)
    a, z = np.meshgrid(np.arange(-45.0, 45.0, 1.5), np.arange(73.0, 74.6, 0.05), indexing="ij")
    a, z = a.ravel(), z.ravel()
    mesh_miss = ~np.isfinite(md.centre_radius(a, z))
    R = drop.centre_radius(a, z)
    hit = np.isfinite(R)
    grazed = mesh_miss & hit
    assert grazed.sum() >= 3 and drop.stats["grazing"] == grazed.sum()
    assert _inside_at_or_above(S, a[hit], z[hit], R[hit], 3.0).max() < 1e-4
    ar = np.radians(a[grazed])             # touching where held: r from the surface
    c = np.c_[R[grazed] * np.sin(ar), R[grazed] * np.cos(ar), z[grazed]]
    assert np.abs(np.linalg.norm(c - S.closest(c)[1], axis=1) - 3.0).max() < 2e-4
    miss = ~hit
    assert miss.sum() > 500
    inside = _inside_at_or_above(S, a[miss], z[miss], np.zeros(miss.sum()), 3.0, reach=16.0, step=0.025)
    assert inside.max() < 1e-4
