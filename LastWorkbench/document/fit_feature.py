"""The Fit document object: closed NURBS cross-sections of a foot or last scan.

A thin Part::FeaturePython over core.scanfit.fit_scan (CurvesWB style).  Its Shape is a
compound of edges whose curves are periodic Part.BSplineCurve sections in the canonical
frame; its Placement puts them back on the scan (scan placement x inverse frame), so
they overlay the scan in the 3D view.  Changing Tolerance, Spacing, Degree, Units or
Parametrization marks it for recompute.  The proxy keeps no state: everything lives in
properties, which FreeCAD saves and restores.
"""
import numpy as np

import FreeCAD

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.scanfit import fit_scan
from LastWorkbench.document.convert import scan_from_object, sections_compound
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result

UNITS = ["auto", "mm", "cm", "m", "in"]
PARAMETRIZATIONS = ["chord", "centripetal"]


def _progress_indicator(total, label):
    """FreeCAD's progress bar when there is one (the GUI status bar), else nothing."""
    try:
        bar = FreeCAD.Base.ProgressIndicator()
        bar.start(label, total)
    except Exception:   # console builds without a progress indicator
        return None, None
    return bar, (lambda done, n, msg="": bar.next())


class FitFeature(FeatureProxy):
    """Proxy of a Fit object (module and class names are stored in saved files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Source", "Fit", "Scan to fit: a Mesh, Points or Part object"),
        prop("App::PropertyLength", "Tolerance", "Fit", "Max deviation of each section from the scan", 0.05),
        prop("App::PropertyLength", "Spacing", "Fit", "Distance between cross-sections along the foot", 2.0),
        prop("App::PropertyIntegerConstraint", "Degree", "Fit", "Degree of the NURBS sections", (3, 2, 5, 1)),
        prop("App::PropertyEnumeration", "Units", "Fit", "Units of the scan file (auto: from the foot length)", UNITS),
        prop("App::PropertyEnumeration", "Parametrization", "Fit", "Parameters of the data points", PARAMETRIZATIONS),
        result("App::PropertyFloatList", "SectionZ", "z of each section in the canonical frame (mm)"),
        result("App::PropertyIntegerList", "PoleCounts", "Poles of each section"),
        result("App::PropertyFloatList", "Deviations", "Max deviation of each section (mm)"),
        result("App::PropertyIntegerList", "PointCounts", "Scan points of each section"),
        result("App::PropertyLength", "MaxDeviation", "Largest deviation over all sections"),
        result("App::PropertyMatrix", "ScanToCanonical", "Scan (mm) to canonical frame"),
        result("App::PropertyFloatList", "AxisX", "Common axis: x at each SectionZ"),
        result("App::PropertyFloatList", "AxisY", "Common axis: y at each SectionZ"),
        result("App::PropertyStringList", "Notes", "What was assumed or dropped"),
    )

    def execute(self, obj):
        if obj.Source is None:
            raise ValueError(f"{obj.Label}: no Source scan is set")
        scan = scan_from_object(obj.Source)
        bar, progress = _progress_indicator(1, f"Fitting sections of {obj.Source.Label}")
        try:
            result = fit_scan(scan, spacing=obj.Spacing.Value, tolerance=obj.Tolerance.Value,
                              degree=obj.Degree, units=None if obj.Units == "auto" else obj.Units,
                              parametrization=obj.Parametrization)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Fit: {exc}\n")
            raise
        finally:
            if bar is not None:
                bar.stop()
        apply_result(obj, result)


def apply_result(obj, result):
    """Fill a Fit object from a ScanFit (also used by the CLI, which fitted already)."""
    obj.Shape = sections_compound([s.curve for s in result.sections])
    obj.SectionZ = [s.z for s in result.sections]
    obj.PoleCounts = [len(s.curve.poles) for s in result.sections]
    obj.Deviations = [s.max_deviation for s in result.sections]
    obj.PointCounts = [s.n_points for s in result.sections]
    obj.MaxDeviation = max(s.max_deviation for s in result.sections)
    obj.ScanToCanonical = FreeCAD.Matrix(*np.asarray(result.frame_matrix).ravel().tolist())
    obj.AxisX = [float(c) for c in result.axis["x"]]
    obj.AxisY = [float(c) for c in result.axis["y"]]
    obj.Notes = list(result.notes)
    source_placement = obj.Source.Placement if obj.Source is not None else FreeCAD.Placement()
    to_scan = FreeCAD.Placement(obj.ScanToCanonical.inverse())
    obj.Placement = source_placement.multiply(to_scan)


def fit_result(obj, source=None):
    """The core ScanFit a Fit object holds, rebuilt from its properties (the proxy keeps
    no state): its sections (the Shape's periodic B-splines, exactly as fitted), the
    scan-to-canonical frame, the common axis and the shape points about it, computed as
    core.scanfit.fit_scan does.  What customize() needs of a fit; `source` names the
    scan in reports.  The per-section noise, rms and stop reason are not kept (None)."""
    from LastWorkbench.core import polar
    from LastWorkbench.core.scanfit import ScanFit, SectionFit
    from LastWorkbench.document.feature_base import periodic_curves
    zs = [float(z) for z in obj.SectionZ]
    curves = periodic_curves(obj)
    if not zs or len(curves) != len(zs):
        raise LastWBError(obj.Label, f"holds {len(curves)} sections for {len(zs)} section z: "
                                     "recompute the Fit")
    if len(obj.AxisX) != len(zs) or len(obj.AxisY) != len(zs):
        raise LastWBError(obj.Label, "has no common axis (a file of an older version): recompute the Fit")
    axis = {"z": np.array(zs), "x": np.array(obj.AxisX, float), "y": np.array(obj.AxisY, float)}
    n_pts, devs = list(obj.PointCounts), list(obj.Deviations)
    sections = []
    for i, (z, curve) in enumerate(zip(zs, curves)):
        f = SectionFit(z, curve, int(n_pts[i]) if i < len(n_pts) else 0,
                       float(devs[i]) if i < len(devs) else float("nan"), None, None, None, 0, "fit")
        f.shape_points, _, f.radii = polar.shape_points(curve, polar.axis_point(axis, z))
        sections.append(f)
    matrix = np.array(obj.ScanToCanonical.A, float).reshape(4, 4)
    label = source or (f"{obj.Document.Name}/{obj.Source.Label}" if obj.Source is not None else obj.Label)
    return ScanFit(label, sections, matrix, obj.Units, axis, float(obj.Tolerance.Value),
                   float(obj.Spacing.Value), int(obj.Degree), list(obj.Notes))


def make_fit(doc, source, name="Fit", **params):
    """Add a Fit object for `source`; params set Tolerance, Spacing, Degree, Units..."""
    return make_feature(doc, FitFeature, name, {"Source": source}, params,
                        "LastWorkbench.gui.view_providers:ViewProviderFit")
