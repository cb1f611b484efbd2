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


def _box_mesh(size=(100.0, 80.0, 260.0), n=(20, 16, 52)):
    """A closed triangulated box (each face a grid), z its long axis."""
    from scipy.spatial import ConvexHull
    L = np.array(size)
    g = [np.linspace(0, L[k], n[k] + 1) for k in range(3)]
    pts = np.array([[x, y, z] for x in g[0] for y in g[1] for z in g[2]
                    if x in (0, L[0]) or y in (0, L[1]) or z in (0, L[2])])
    hull = ConvexHull(pts + np.random.default_rng(0).normal(0, 1e-6, pts.shape))
    return pts, hull.simplices


def test_foot_like_sections_pass():
    from LastWorkbench.core.scanfit import check_foot_like
    v, f = ellipsoid_mesh()
    check_foot_like(mesh_sections(v, f, 4.0), "ellipsoid.stl")       # no error
    check_foot_like(cloud_sections(ellipsoid_cloud(60000), 4.0), "ellipsoid.xyz")


def test_a_box_is_not_a_foot():
    """Foot-sized, but its sections are rectangles (a foot's or a last's fill at most
    91 % of their bounding rectangle): refused before any fitting."""
    from LastWorkbench.core.scanfit import check_foot_like
    v, f = _box_mesh()
    secs = mesh_sections(v, f, 4.0)
    with pytest.raises(InputError, match="not a foot: .* rectangles") as info:
        check_foot_like(secs, "box.stl")
    assert str(info.value).startswith("box.stl: ") and "\n" not in str(info.value)


def test_a_scan_without_its_sole_is_not_a_foot():
    """The ellipsoid with its bottom cut away: every section an arc open at the bottom.
    A hole under the arch (a few sections open over a third of their width) is fine."""
    from LastWorkbench.core.scanfit import check_foot_like
    v, f = ellipsoid_mesh()
    centre = v[f].mean(axis=1)
    arch = (centre[:, 1] < 8) & (np.abs(centre[:, 0]) < 15) & (np.abs(centre[:, 2] - 130) < 40)
    check_foot_like(mesh_sections(v, f[~arch], 4.0), "arch_hole.stl")
    sole = centre[:, 1] < Y0 - 0.5 * B
    with pytest.raises(InputError, match="open along the bottom.*no sole"):
        check_foot_like(mesh_sections(v, f[~sole], 4.0), "no_sole.stl")


def test_sections_that_cannot_be_fitted_are_dropped_within_limits(monkeypatch):
    """A ragged end slab of a cloud, or a section inside where two walls of the scan
    fold its points over (no simple curve near them), is dropped with a note; a run of
    them at an end, or more than INSIDE_DROPPED of the sections, refuses the scan."""
    from LastWorkbench.core import scanfit
    from LastWorkbench.core.errors import FitError
    from LastWorkbench.core.scan import Scan
    real = scanfit._fit_one
    v, f = ellipsoid_mesh(nu=60, nv=40)
    scan = Scan(v, f, "ellipsoid.stl")

    def failing(at):
        def fit_one(s, *a):
            if s.z in at:
                raise FitError(f"ellipsoid.stl: section z={s.z:.1f} mm", "too ragged to fit")
            return real(s, *a)
        return fit_one

    monkeypatch.setattr(scanfit, "_fit_one", failing({4.0, 8.0, 128.0, 256.0}))   # planes 4 ... 256
    r = scanfit.fit_scan(scan, spacing=4.0)
    zs = [s.z for s in r.sections]
    assert zs[0] == 12.0 and zs[-1] == 252.0 and len(zs) == 60 and 128.0 not in zs
    assert any(n.startswith("3 end section(s) dropped") and "at z = 4.0, 8.0, 256.0 mm" in n for n in r.notes)
    assert any(n.startswith("1 inner section(s) dropped") and "at z = 128.0 mm" in n for n in r.notes)
    for bad, z in (({4.0, 8.0, 12.0, 16.0}, 4.0),                      # a run of four at the heel
                   (set(np.arange(100.0, 140.0, 4.0)), 100.0)):          # ten inside: over 5 %
        monkeypatch.setattr(scanfit, "_fit_one", failing(bad))
        with pytest.raises(FitError, match=f"z={z:.1f} mm: too ragged"):
            scanfit.fit_scan(scan, spacing=4.0)
