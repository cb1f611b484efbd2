"""The B-spline last surface as a mesh: closed, and every point of the surface within the
tolerance of it (FreeCAD's mesher left a custom last's facets 0.24 mm off at 0.05)."""
import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.toolpath.envelope import MeshDistance
from LastWorkbench.core.toolpath.surface import Surface
from LastWorkbench.core.toolpath.tessellate import tessellate

from tests.core.toolpath_meshes import capsule_surface


def test_surface_is_periodic_and_closed():
    S = capsule_surface()
    v = np.linspace(*S.v_range, 7)
    assert np.allclose(S(np.zeros(7), v), S(np.ones(7), v), atol=1e-12)
    assert S.closed_ends == (True, True)
    ends = S(np.linspace(0, 1, 9), np.full(9, S.v_range[0]))
    assert np.ptp(ends, axis=0).max() < 1e-9


@pytest.mark.parametrize("tol", [0.05, 0.01])
def test_mesh_closed_and_within_tolerance(tol):
    S = capsule_surface()
    v, f, dev = tessellate(S, tol)
    assert dev <= tol
    # closed 2-manifold: every edge in exactly two triangles, no degenerate triangle
    e = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    assert np.all(count == 2)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.min() > 0
    # consistently oriented: each edge once in each direction
    d = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = d[:, 0] * len(v) + d[:, 1]
    assert len(np.unique(key)) == len(key)
    assert np.array_equal(np.sort(key), np.sort(d[:, 1] * len(v) + d[:, 0]))
    # random points of the surface lie within tol of the mesh (one-sided Hausdorff),
    # and some come close to it: the tolerance is used, not undercut tenfold
    rng = np.random.default_rng(3)
    uu, vv = rng.uniform(0, 1, 3000), rng.uniform(*S.v_range, 3000)
    d = MeshDistance(v, f, spacing=0.5)(S(uu, vv), reach=1.0)
    assert d.max() <= tol * 1.0001
    assert d.max() > 0.2 * tol


def test_bad_surfaces_refused():
    S = capsule_surface()
    with pytest.raises(InputError):
        tessellate(S, 0.0)
    with pytest.raises(InputError):
        Surface(np.zeros((5, 4, 3)), np.arange(5) / 5, np.ones(5, int), [0, 1], [4, 4])
