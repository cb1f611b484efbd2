"""The mesh the toolpath is planned and checked on: a last from our pipeline is meshed
from its own B-spline surface with every facet within the tolerance (the cutter follows
the mesh, so a sagging facet is a gouge of the real last); other shapes go to OCCT."""
import os

import numpy as np
import pytest

from ..conftest import ROOT


@pytest.fixture(scope="module")
def standard_last(freecad):
    """The bundled running last 265M skinned as Customize skins a custom last (rounded
    G1 ends closing on the heel point and the toe tip), as a FreeCAD solid."""
    from LastWorkbench.core.lastdb import load_last
    from LastWorkbench.document.last_solid import solid_from_sections
    last = load_last(os.path.join(ROOT, "resources", "lastdb", "running", "265M.json"))
    return solid_from_sections(last.sections, ends=last.ends())


def surface_samples(shape, n=20000, seed=0):
    face = [f for f in shape.Faces if f.Surface.__class__.__name__ == "BSplineSurface"][0]
    u0, u1, v0, v1 = face.ParameterRange
    rng = np.random.default_rng(seed)
    s = face.Surface
    return np.array([tuple(s.value(u, v)) for u, v in zip(rng.uniform(u0, u1, n), rng.uniform(v0, v1, n))])


@pytest.mark.parametrize("tol", [0.05, 0.02])
def test_last_meshed_from_its_surface_within_tolerance(standard_last, tol):
    from LastWorkbench.core.toolpath.envelope import MeshDistance
    from LastWorkbench.document.toolpath_feature import shape_mesh
    info = {}
    v, f = shape_mesh(standard_last, tol, info)
    assert info["mesher"].startswith("the last's B-spline") and info["max_deviation_mm"] <= tol
    d = MeshDistance(v, f, spacing=0.5)(surface_samples(standard_last), reach=2.0)
    assert d.max() <= 1.1 * tol                 # checked at centroid and mid-edges: 10 % slack
    assert d.max() > 0.2 * tol                  # the tolerance is used, not undercut tenfold
    # closed: every edge in two triangles
    e = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    assert np.all(np.unique(e, axis=0, return_counts=True)[1] == 2)
    # the vertices lie on the solid itself (its frame, not the surface's own)
    import Part
    probe = v[np.random.default_rng(1).choice(len(v), 40, replace=False)]
    assert max(standard_last.distToShape(Part.Vertex(*map(float, p)))[0] for p in probe) < 1e-6


def test_other_shapes_go_to_occt(freecad):
    import Part
    from LastWorkbench.core.errors import InputError
    from LastWorkbench.document.toolpath_feature import shape_mesh
    info = {}
    v, f = shape_mesh(Part.makeCylinder(10, 80), 0.05, info)
    assert info["mesher"].startswith("FreeCAD MeshPart") and len(f) > 20
    assert v[:, 2].max() == pytest.approx(80.0)
    with pytest.raises(InputError):
        shape_mesh(Part.makeCylinder(10, 80), 0.0)


def surface_reference(SP, keep, spacing=0.07):
    """A k-d tree of surface points `spacing` apart where keep(points) holds, checked to
    be that dense (the reference a drop-cutter's ball is measured against)."""
    from scipy.spatial import cKDTree
    X, _ = SP.even_samples(spacing, keep)
    tree = cKDTree(X)
    assert np.median(tree.query(X[::97], k=2)[0][:, 1]) <= spacing + 0.01
    return tree


def test_cutter_locations_on_a_real_last_are_on_its_surface(standard_last):
    """The planner gets the last's B-spline with its mesh; the drop-cutter finished on it
    agrees with one on a mesh five times finer, where the mesh's own does not (its
    chords sag inside the convex last), heel and toe ends included."""
    from LastWorkbench.core.toolpath.droptool import DropCutter
    from LastWorkbench.core.toolpath.strategy import part_frame, to_part
    from LastWorkbench.core.toolpath.surface_drop import SurfaceDrop
    from LastWorkbench.core.toolpath.tessellate import tessellate
    from LastWorkbench.document.toolpath_feature import shape_mesh_surface
    info = {}
    v, f, S = shape_mesh_surface(standard_last, 0.05, info)
    assert S is not None and info["cutter_locations"].startswith("on the B-spline surface")
    frame = part_frame(v, f)
    pv = to_part(v, frame)
    SP = S.transformed(frame["rotation"], frame["origin"])
    mesh = DropCutter(pv, f, 3.0, axis=(0.0, 0.0))
    on_surface = SurfaceDrop(mesh, SP, 0.05)
    fv, ff, _ = tessellate(SP, 0.01)
    fine = DropCutter(fv, ff, 3.0, axis=(0.0, 0.0))
    rng = np.random.default_rng(5)
    z0, z1 = float(pv[:, 2].min()), float(pv[:, 2].max())
    a = rng.uniform(0, 360, 4000)
    z = np.r_[rng.uniform(z0 - 2, z1 + 2, 3000), rng.uniform(z0 - 2, z0 + 8, 500), rng.uniform(z1 - 8, z1 + 2, 500)]
    ref, coarse = fine.centre_radius(a, z), mesh.centre_radius(a, z)
    ok = np.isfinite(ref) & np.isfinite(coarse)        # beyond the tips one may touch, not the other
    assert ok.sum() > 3500
    e_mesh = (coarse - ref)[ok]
    e_surf = (on_surface.centre_radius(a, z) - ref)[ok]
    # below the truth is a gouge: the mesh's by most of its tolerance, the surface's by
    # no more than the fine mesh's own
    assert -e_mesh.min() > 0.03
    assert -e_surf.min() <= 0.012
    # above it: the fine mesh sags too; within 15 mm of the ends, where the ray grazes
    # the heel's back and the toe, it can stand 0.02 mm lower along the ray still,
    # so there the ball is checked against surface points 0.07 mm apart instead
    end = (z[ok] < z0 + 15) | (z[ok] > z1 - 15)
    assert np.quantile(np.abs(e_surf[~end]), 0.99) <= 0.01
    tree = surface_reference(SP, lambda P: (P[:, 2] < z0 + 21) | (P[:, 2] > z1 - 21))
    ae, ze = a[ok][end], z[ok][end]
    R = on_surface.centre_radius(ae, ze)
    gap = tree.query(np.c_[R * np.sin(np.radians(ae)), R * np.cos(np.radians(ae)), ze])[0] - 3.0
    assert gap.min() >= -0.002 and np.quantile(gap, 0.99) <= 0.002, (gap.min(), np.quantile(gap, 0.99))
    assert on_surface.stats["on_surface"] > 0.97 * np.isfinite(coarse).sum()


def test_custom_last_heel_is_not_cut_into(customize_memo):
    """The sample foot's custom running last has a wavy heel near its heel point: under
    a 10 mm ball ridges 1-2 mm apart, and its back turns across the axis, so the ray
    grazes it.  Searches started from the mesh's contact settled on lower ridges: 0.016-
    0.020 mm into the last at the bottom of the heel (the ball centre 2.5-5 mm beyond
    the heel point), 0.049 mm at its top, and 0.078 mm where the ball's centre is 2 mm
    beyond the heel point at 15-20 deg.  Against surface points 0.07 mm apart, the ball
    there, and at random points round both ends, is at most 0.005 mm in."""
    from LastWorkbench.core.customize import customize
    from LastWorkbench.core.scanio import read_scan
    from LastWorkbench.core.toolpath.droptool import DropCutter
    from LastWorkbench.core.toolpath.strategy import part_frame, to_part
    from LastWorkbench.core.toolpath.surface import Surface
    from LastWorkbench.core.toolpath.surface_drop import SurfaceDrop
    from LastWorkbench.core.toolpath.tessellate import tessellate
    from ..conftest import SAMPLES
    res = customize(read_scan(os.path.join(SAMPLES, "foot_right.stl")), "running")
    S = Surface.from_skin_net(res.net)
    v, f, _ = tessellate(S, 0.05)
    frame = part_frame(v, f)
    pv = to_part(v, frame)
    SP = S.transformed(frame["rotation"], frame["origin"])
    r = 5.0
    drop = SurfaceDrop(DropCutter(pv, f, r, axis=(0.0, 0.0)), SP, 0.05)
    rng = np.random.default_rng(0)
    z_end = float(pv[:, 2].max())
    # the bottom of the heel, where it cut in, on a grid; random points round each end
    A, Z = np.meshgrid(np.arange(160.0, 215.0, 0.5), np.arange(-5.0, -2.4, 0.1), indexing="ij")
    # and the top of the heel, where the ball spans a hollow and rests on its far side
    # (the mesh's contact on the near one; 0.049 mm in with only the seed nearest the centre)
    A2, Z2 = np.meshgrid(np.arange(335.0, 360.0, 0.5), np.arange(0.0, 8.0, 0.25), indexing="ij")
    # and where the ball beyond the heel point rests against the heel's back (grazing)
    A3, Z3 = np.meshgrid(np.r_[np.arange(0.0, 30.0, 1.0), np.arange(330.0, 360.0, 1.0)],
                         np.arange(-3.0, -1.45, 0.1), indexing="ij")
    heel = lambda P: P[:, 2] < 8.0 + r + 1.0
    toe = lambda P: P[:, 2] > z_end - 8.0 - r - 1.0
    ends = [(np.r_[A.ravel(), A2.ravel(), A3.ravel(), rng.uniform(0, 360, 2000)],
             np.r_[Z.ravel(), Z2.ravel(), Z3.ravel(), rng.uniform(-r, 8.0, 2000)], heel),
            (rng.uniform(0, 360, 2000), rng.uniform(z_end - 8.0, z_end + r, 2000), toe)]
    for a, z, keep in ends:
        tree = surface_reference(SP, keep)
        R = drop.centre_radius(a, z, floor=r)
        ar = np.radians(a)
        depth = r - tree.query(np.c_[R * np.sin(ar), R * np.cos(ar), z])[0]
        assert depth.max() <= 0.005, (depth.max(), a[np.argmax(depth)], z[np.argmax(depth)])
