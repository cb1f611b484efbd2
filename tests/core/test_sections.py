import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.fit import fit_closed_section
from LastWorkbench.core.sections import cloud_sections, mesh_sections, plane_positions, scan_sections

from .shapes import ellipsoid_cloud, ellipsoid_mesh

A, B, C, Y0 = 50.0, 30.0, 130.0, 30.0


def ellipse_error(points, z):
    """Relative radial error of section points against the ellipsoid's exact section."""
    s = np.sqrt(1 - ((z - C) / C) ** 2)
    return np.hypot(points[:, 0] / (A * s), (points[:, 1] - Y0) / (B * s)) - 1


def test_plane_positions_are_multiples_of_spacing():
    z = plane_positions(0.0, 10.0, 2.0)
    assert np.allclose(z, [2, 4, 6, 8])


def test_mesh_sections_are_exact_plane_cuts():
    v, f = ellipsoid_mesh()
    secs = mesh_sections(v, f, 2.0)
    assert len(secs) == 129
    for s in secs[10:-10]:
        assert s.method == "mesh" and s.gaps == 0
        # vertices of the cut lie on the true ellipse within the facet chord error
        assert np.abs(ellipse_error(s.points, s.z)).max() < 1e-3
        # counter-clockwise, starting at the bottom
        x, y = s.points[:, 0], s.points[:, 1]
        assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
        assert abs(s.points[0, 0]) < 3 and s.points[0, 1] < Y0


def test_mesh_hole_is_an_open_chain_bridged_by_the_fit():
    v, f = ellipsoid_mesh()
    centre = v[f].mean(axis=1)
    hole = (centre[:, 1] < 4) & (np.abs(centre[:, 2] - 130) < 25)
    secs = mesh_sections(v, f[~hole], 2.0)
    s = next(s for s in secs if s.z == 130)
    assert s.gaps == 1
    r = fit_closed_section(s.points, 0.05)
    # the bridge stays close to the missing bottom of the ellipse
    dense = r.curve.sample(4000)
    assert np.abs(ellipse_error(dense, 130)).max() < 0.02


def test_cloud_sections_reject_outliers():
    rng = np.random.default_rng(0)
    pts = ellipsoid_cloud(rng=rng)
    pts[:, :2] += rng.normal(0, 0.03, (len(pts), 2))
    spikes = rng.choice(len(pts), 3000, replace=False)
    pts[spikes, :2] *= 1.15            # reflections: far outside the surface
    secs = cloud_sections(pts, 2.0)
    s = next(s for s in secs if s.z == 130)
    assert "outliers removed" in " ".join(s.notes)
    assert np.abs(ellipse_error(s.points, 130)).max() < 0.01
    assert len(secs) == 129


def test_broken_scan_is_refused():
    pts = ellipsoid_cloud()
    pts = pts[(pts[:, 2] < 100) | (pts[:, 2] > 110)]            # a band missing in the middle
    with pytest.raises(InputError, match="section at z = 10[0-9].0 mm has only 0 points") as info:
        scan_sections(pts, None, 2.0, where="broken.xyz")
    assert str(info.value).startswith("broken.xyz: ")
