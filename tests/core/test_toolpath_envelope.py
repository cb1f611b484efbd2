"""The swept-ball measure against closed forms: cusp height, dip depth, exact distance."""
import numpy as np

from LastWorkbench.core.toolpath.envelope import MeshDistance, SweptBall, closest_on_triangles, profile
from LastWorkbench.core.toolpath.strategy import Pass
from LastWorkbench.core.toolpath.envelope import path_samples
from tests.core.toolpath_meshes import domed


def two_passes(r, s, dip=0.0):
    """Two straight ball-centre lines along x at height r - dip over the plane z = 0, s
    apart in y, as sampled centres with links (a piece per 0.2 mm)."""
    x = np.arange(-5.0, 5.0 + 1e-9, 0.2)
    c = [np.c_[x, np.full_like(x, y), np.full_like(x, r - dip)] for y in (-s / 2, s / 2)]
    link = [np.r_[np.ones(len(x) - 1, bool), False]] * 2
    return SweptBall(np.vstack(c), np.concatenate(link), r)


def test_cusp_between_two_passes_is_exact():
    r, s = 3.0, 0.8
    sw = two_passes(r, s)
    want = r - np.sqrt(r * r - s * s / 4)                     # 0.02679
    # a piece from one pass to the other, off the sample points (x = 0.13): the profile's
    # refined highest point is the cusp on the midline
    p0, p1 = np.array([[0.13, -s / 2, 0.0]]), np.array([[0.13, s / 2 + 0.037, 0.0]])   # midline off the grid
    seg, t, P, N, left = profile(sw, p0, p1, np.array([[0.0, 0.0, 1.0]]), h=0.1)
    k = int(np.argmax(left))
    assert abs(left[k] - want) < 2e-4 and abs(P[k, 1]) < 0.01
    # under a pass: nothing left
    assert abs(sw.cast(np.array([[0.13, s / 2, 0.0]]), np.array([[0.0, 0.0, 1.0]]))[0]) < 1e-12


def test_dip_is_a_gouge_of_its_depth():
    sw = two_passes(3.0, 0.8, dip=0.005)
    got = sw.cast(np.array([[1.07, 0.4, 0.0], [1.07, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]] * 2))
    assert abs(got[0] + 0.005) < 1e-12                        # under the pass: cut 0.005 deep
    assert got[1] > 0                                          # the cusp stays


def test_path_samples_follow_joint_space():
    """A helical move sampled in (a, z, R): every sample on the helix, at most `step`
    apart."""
    p = Pass("finish", np.array([0.0, 90.0]), np.array([0.0, 2.0]), np.array([20.0, 20.0]), 1000.0)
    xyz, link = path_samples([p], step=0.25)
    assert np.allclose(np.hypot(xyz[:, 0], xyz[:, 1]), 20.0)
    assert np.allclose(np.degrees(np.arctan2(xyz[:, 0], xyz[:, 1])) / 45.0, xyz[:, 2])
    assert np.linalg.norm(np.diff(xyz, axis=0), axis=1).max() <= 0.25 and link[:-1].all() and not link[-1]


def test_mesh_distance_is_exact():
    v, f = domed(15.0, 20.0, m=40, cap_rings=6, squash=0.6)
    md = MeshDistance(v, f)
    p = np.random.default_rng(3).uniform([-20, -20, -12], [20, 20, 32], (200, 3))
    tri = v[f]
    brute = np.array([np.linalg.norm(closest_on_triangles(np.repeat(q[None], len(tri), 0), tri[:, 0],
                                                          tri[:, 1], tri[:, 2]) - q, axis=1).min() for q in p])
    got = md(p, reach=6.0, k=2)                               # k grows until certified
    near = brute <= 6.0
    assert near.sum() > 20 and np.abs(got[near] - brute[near]).max() < 1e-12
    assert np.isinf(got[~near]).all()
