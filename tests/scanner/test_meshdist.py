"""The yardstick of the scanner tests, point_mesh_distance, against brute force: every
point against every triangle, on a soup of small and large (subdivided) triangles."""
import numpy as np

from .meshdist import closest_on_triangles, point_mesh_distance


def _soup(rng):
    n = 200
    centre = rng.uniform(-30, 30, (n, 1, 3))
    size = np.where(rng.random(n) < 0.1, 12.0, 1.5)[:, None, None]       # a tenth are large
    tri = centre + size * rng.normal(size=(n, 3, 3))
    return tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3)


def test_exact_against_brute_force():
    rng = np.random.default_rng(11)
    V, F = _soup(rng)
    tri = V[F]
    on = tri[rng.integers(len(F), size=600)]
    w = rng.dirichlet([1, 1, 1], 600)
    pts = np.vstack([np.einsum("ni,nij->nj", w, on) + rng.normal(0, 0.3, (600, 3)),  # near
                     rng.uniform(-40, 40, (600, 3))])                                 # anywhere
    d = point_mesh_distance(pts, V, F)
    P = np.repeat(pts, len(F), axis=0)
    T = np.tile(tri, (len(pts), 1, 1))
    brute = np.linalg.norm(P - closest_on_triangles(P, T[:, 0], T[:, 1], T[:, 2]), axis=1)
    brute = brute.reshape(len(pts), len(F)).min(axis=1)
    assert np.abs(d - brute).max() < 1e-9


def test_closest_point_is_no_farther_than_any_point_of_the_triangle():
    rng = np.random.default_rng(12)
    a, b, c = rng.normal(size=(3, 200, 3)) * 5
    p = rng.normal(size=(200, 3)) * 8
    q = closest_on_triangles(p, a, b, c)
    d = np.linalg.norm(p - q, axis=1)
    s, t = np.meshgrid(np.linspace(0, 1, 61), np.linspace(0, 1, 61))
    keep = s + t <= 1
    s, t = s[keep], t[keep]
    grid = a[:, None] + s[None, :, None] * (b - a)[:, None] + t[None, :, None] * (c - a)[:, None]
    sampled = np.linalg.norm(grid - p[:, None], axis=2).min(axis=1)
    assert (d <= sampled + 1e-9).all()               # exact is the minimum ...
    edge = np.maximum.reduce([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - a, axis=1),
                              np.linalg.norm(c - b, axis=1)])
    assert (sampled - d <= edge / 60 + 1e-9).all()   # ... and the grid comes close to it
