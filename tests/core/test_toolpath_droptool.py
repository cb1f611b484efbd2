"""Cutter locations: closed forms on exact polyhedra, and OpenCAMLib on a real last."""
import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.toolpath.droptool import DropCutter, stub_centre_radius
from tests.core.toolpath_meshes import prism, prism_centre_radius, ring_mesh, standard_last_mesh


@pytest.mark.parametrize("n_sides,apothem,r", [(12, 30.0, 3.0), (7, 20.0, 5.0)])
def test_prism_closed_form(n_sides, apothem, r):
    v, f = prism(n_sides, apothem, 0.0, 100.0, n_rings=5)
    dc = DropCutter(v, f, r, axis=(0.0, 0.0))
    a = np.linspace(0, 360, 541)[:-1] + 0.013
    z = np.full_like(a, 37.3)
    got = dc.centre_radius(a, z)
    want = prism_centre_radius(a, r, n_sides, apothem)
    assert np.abs(got - want).max() < 1e-6


def test_contact_points_are_on_the_mesh_at_the_ball_radius():
    """contact=True: the touched point lies on the mesh, r from the ball centre, and on
    the flat sides of a prism it is the foot of the centre on the face."""
    from LastWorkbench.core.toolpath.envelope import MeshDistance
    v, f = prism(12, 30.0, 0.0, 100.0, n_rings=5)
    r = 3.0
    dc = DropCutter(v, f, r, axis=(0.0, 0.0))
    rng = np.random.default_rng(4)
    a, z = rng.uniform(0, 360, 3000), rng.uniform(-2.0, 102.0, 3000)
    R, touch = dc.centre_radius(a, z, contact=True)
    assert np.array_equal(R, dc.centre_radius(a, z))
    hit = np.isfinite(R)
    assert hit.mean() > 0.9 and np.isnan(touch[~hit]).all()
    ar = np.radians(a[hit])
    c = np.c_[R[hit] * np.sin(ar), R[hit] * np.cos(ar), z[hit]]
    assert np.abs(np.linalg.norm(c - touch[hit], axis=1) - r).max() < 1e-9
    assert MeshDistance(v, f)(touch[hit], reach=1.0).max() < 1e-9
    # within 10 deg of a face's normal (faces at 0, 30, ... deg) the contact is inside
    # that face: the foot of the centre, r along the face normal
    phi = (a + 15.0) % 30.0 - 15.0
    side = hit & (z > 5) & (z < 95) & (np.abs(phi) < 10.0)
    face = np.radians(a[side] - phi[side])
    n = np.c_[np.sin(face), np.cos(face), np.zeros(side.sum())]
    ar = np.radians(a[side])
    c = np.c_[R[side] * np.sin(ar), R[side] * np.cos(ar), z[side]]
    assert side.sum() > 1000
    assert np.abs(touch[side] - (c - r * n)).max() < 1e-9


def test_prism_off_axis_and_tip():
    """The axis through any point: the mesh moved by (cx, cy) gives the same CLs."""
    v, f = prism(10, 25.0, 0.0, 80.0, centre=(4.0, -7.0))
    dc = DropCutter(v, f, 3.0, axis=(4.0, -7.0))
    a = np.arange(0, 360, 7.5) + 0.2
    assert np.abs(dc.tip_radius(a, 40.0) - (prism_centre_radius(a, 3.0, 10, 25.0) - 3.0)).max() < 1e-6


def test_cylinder_and_end_rim():
    """A fine polygonal cylinder: on the side R = rho + r within the sagitta; past the
    end face the ball touches the rim: R = rho + sqrt(r^2 - dz^2)."""
    rho, r, m = 30.0, 3.0, 720
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    rings = np.array([np.c_[rho * np.sin(th), rho * np.cos(th), np.full(m, z)] for z in (0.0, 50.0)])
    v, f = ring_mesh(rings)
    dc = DropCutter(v, f, r, axis=(0.0, 0.0))
    sag = rho * (1 - np.cos(np.pi / m))
    a = np.random.default_rng(1).uniform(0, 360, 200)
    side = dc.centre_radius(a, 25.0)
    assert np.all(side <= rho + r + 1e-9) and np.all(side >= rho + r - sag - 1e-9)
    dz = np.array([0.5, 1.5, 2.5, 2.9])
    past = dc.centre_radius(np.full(4, 0.5), 50.0 + dz)    # a vertex angle: exact rim point
    assert np.abs(past - (rho + np.sqrt(r * r - dz * dz))).max() < 1e-6
    assert np.isneginf(dc.centre_radius(10.0, 53.5))       # beyond reach: nothing touched


def test_stub_closed_form():
    z = np.array([-20.0, 0.0, 10.0, 11.0, 12.0, 13.0, 14.0])
    got = stub_centre_radius(z, 3.0, 0.0, 10.0, 8.0)
    assert got[1] == got[2] == 11.0
    assert abs(got[3] - (8 + np.sqrt(8.0))) < 1e-12 and np.isneginf(got[0]) and np.isneginf(got[-1])


def test_bad_input():
    v, f = prism()
    with pytest.raises(InputError):
        DropCutter(v, f, 0.0)
    with pytest.raises(InputError):
        DropCutter(v[:, :2], f, 3.0)
    with pytest.raises(InputError):
        DropCutter(v, f + len(v), 3.0)


def ocl_tips(v, f, axis, r, angles, zs):
    """OpenCAMLib's BatchDropCutter on the mesh rotated to each angle (drop along -Z)."""
    ocl = pytest.importorskip("opencamlib")
    vv = np.asarray(v, float) - [axis[0], axis[1], 0.0]
    out = np.zeros((len(angles), len(zs)))
    for i, a in enumerate(np.radians(angles)):
        s, c = np.sin(a), np.cos(a)
        P = np.c_[vv[:, 0] * c - vv[:, 1] * s, vv[:, 2], vv[:, 0] * s + vv[:, 1] * c]
        surf = ocl.STLSurf()
        for tri in f:
            surf.addTriangle(ocl.Triangle(*[ocl.Point(*P[k]) for k in tri]))
        bdc = ocl.BatchDropCutter()
        bdc.setSTL(surf)
        bdc.setCutter(ocl.BallCutter(2 * r, 20.0))
        for z in zs:
            bdc.appendPoint(ocl.CLPoint(0.0, float(z), -1e3))
        bdc.run()
        out[i] = [p.z for p in bdc.getCLPoints()]
    return out


def test_agrees_with_opencamlib_on_a_real_last():
    v, f = standard_last_mesh(n_angles=60, every=2)
    r = 3.0
    dc = DropCutter(v, f, r)
    angles = np.arange(0.0, 360.0, 20.0) + 0.37
    zs = np.arange(-1.3, 281.0, 3.1)         # beyond both ends too, off the cap planes
    ref = ocl_tips(v, f, dc.axis, r, angles, zs)
    ours = dc.tip_radius(angles[:, None], zs[None, :], floor=-1e3)
    touched = ref > -999
    assert touched.sum() > 0.9 * touched.size
    assert np.array_equal(touched, ours > -999)
    assert np.abs(ours - ref)[touched].max() <= 0.005
