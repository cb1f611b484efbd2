"""The FreeCAD layer in-process: conversions and the Fit document object."""
import numpy as np
import pytest

from LastWorkbench.core.bspline import ClosedNurbs
from LastWorkbench.core.fit import fit_closed_section

from ..core.shapes import ellipsoid_mesh, superellipse


def test_part_curve_equals_core_curve(freecad):
    from LastWorkbench.document.convert import curve_to_part, part_to_curve
    rng = np.random.default_rng(5)
    r = fit_closed_section(superellipse(), 0.05)
    poles = np.c_[r.curve.poles, np.full(len(r.curve.poles), 42.0)]
    core = ClosedNurbs(poles, r.curve.knots, 3, rng.uniform(0.7, 1.4, len(poles)))
    bs = curve_to_part(core)
    assert bs.isPeriodic() and bs.NbPoles == len(poles) and bs.Degree == 3
    u = np.linspace(core.knots[0], core.knots[-1], 997)
    fc = np.array([tuple(bs.value(x)) for x in u])
    assert np.abs(fc - core.evaluate(u)).max() < 1e-9
    back = part_to_curve(bs)
    assert np.allclose(back.poles, core.poles, atol=1e-12) and np.allclose(back.weights, core.weights)


def test_fit_object_recomputes_and_survives_save(doc, freecad, tmp_path):
    from LastWorkbench.document.convert import mesh_from_arrays
    from LastWorkbench.document.fit_feature import make_fit
    v, f = ellipsoid_mesh(nu=360, nv=160)     # facets 0.002 mm off the ellipse: 0.02 is reachable
    scan = doc.addObject("Mesh::Feature", "Scan")
    scan.Mesh = mesh_from_arrays(v, f)
    fit = make_fit(doc, scan, Tolerance=0.05, Spacing=4.0)
    doc.recompute()
    assert "Invalid" not in fit.State
    edges = fit.Shape.Edges
    assert len(edges) == len(fit.SectionZ) == 64
    assert all(e.Curve.isPeriodic() and e.isClosed() for e in edges)
    assert max(fit.Deviations) <= 0.05 and fit.MaxDeviation.Value <= 0.05
    coarse = list(fit.PoleCounts)
    fit.Tolerance = 0.02
    assert "Touched" in fit.State
    doc.recompute()
    assert sum(fit.PoleCounts) > sum(coarse) and max(fit.Deviations) <= 0.02
    edges_poles = fit.Shape.Edges[10].Curve.getPoles()
    path = str(tmp_path / "fit.FCStd")
    doc.saveAs(path)
    name = doc.Name
    freecad.closeDocument(name)
    again = freecad.openDocument(path)
    try:
        o = again.getObject("Fit")
        assert o.Proxy is not None and o.Source.Name == "Scan"
        assert o.Tolerance.Value == pytest.approx(0.02) and len(o.Shape.Edges) == 64
        assert sum(o.PoleCounts) > sum(coarse)
        restored = np.array([tuple(p) for p in o.Shape.Edges[10].Curve.getPoles()])
        assert np.abs(restored - np.array([tuple(p) for p in edges_poles])).max() < 1e-9
    finally:
        freecad.closeDocument(again.Name)


def test_fit_of_a_points_object(doc):
    from LastWorkbench.document.convert import points_from_array
    from LastWorkbench.document.fit_feature import make_fit
    from ..core.shapes import ellipsoid_cloud
    pts = ellipsoid_cloud(80000)
    pts[:, 1] = np.maximum(pts[:, 1], 2.0)      # a flat sole for the plantar plane
    cloud = doc.addObject("Points::Feature", "Cloud")
    cloud.Points = points_from_array(pts)
    fit = make_fit(doc, cloud, Spacing=5.0, Tolerance=0.1)
    doc.recompute()
    assert "Invalid" not in fit.State and len(fit.Shape.Edges) >= 45
    assert all(e.Curve.isPeriodic() for e in fit.Shape.Edges)
