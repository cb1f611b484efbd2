"""The CustomLast document object: a parametric custom last (paper sections 4.1-4.3).

Linked to the foot scan, to the StandardLast object it is customized from (Base), and to
the foot's Fit and Segmentation, whose results it customizes with (the Fit's sections,
so its Tolerance or Spacing shape the last; the Segmentation's planes); changing an
allowance override, the StandardLast (its ShoeType or LastName), the Fit, the
Segmentation or the foot marks it for recompute, which runs the core Customize stage
again.  Its Shape is the custom sections after 4.1 scaling and 4.2 local
modification (periodic Part.BSplineCurve rings, canonical frame, placed onto the scan);
the LastSolid lofts them.  The report (measurements, targets, clearance, timings) is JSON
text and the clearance grid is lists: plain data that FreeCAD saves.

Without Base (files of the first version, the CLI), ShoeType and StandardLast (a file or
a name in the database) are this object's own.
"""
import json

import numpy as np

import FreeCAD

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.document.convert import scan_from_object, sections_compound
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result
from LastWorkbench.document.progress import Progress
from LastWorkbench.document.standard_last_feature import shoe_types as _shoe_types

CUSTOMIZE_STAGES = 8        # core.customize calls progress(done, 8, stage)


class CustomLastFeature(FeatureProxy):
    """Proxy of a CustomLast object (module/class names are stored in files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Foot", "Customize", "Foot scan: a Mesh or Points object"),
        prop("App::PropertyLink", "Base", "Customize",
             "The StandardLast object this last is customized from (its shoe type and last)"),
        prop("App::PropertyLink", "Fit", "Customize", "The foot's fitted sections (a Fit object)"),
        prop("App::PropertyLink", "Segmentation", "Customize", "The foot's feature planes"),
        prop("App::PropertyEnumeration", "ShoeType", "Customize",
             "Shoe type: its allowances and style (follows Base when Base is set)"),
        prop("App::PropertyString", "StandardLast", "Customize",
             "Without Base: a last file, or a last's name in the database; empty picks by foot size"),
        prop("App::PropertyPath", "LastDatabase", "Customize", "Standard last database folder (empty: bundled)"),
        prop("App::PropertyMap", "Allowances", "Customize",
             "Allowance overrides, rule = value in mm (e.g. toe_allowance = 16, girth_allowance.ball = 2)"),
        result("App::PropertyString", "ChosenLast", "The standard last used, and why"),
        result("App::PropertyString", "Report", "report.json of the last recompute"),
        result("App::PropertyFloat", "MinClearance", "Smallest foot-to-last distance (mm, negative: squeeze)"),
        result("App::PropertyVectorList", "ClearancePoints",
               "Shape points of the custom last, canonical frame (sections x angles)"),
        result("App::PropertyFloatList", "Clearance",
               "Foot-to-last distance at each shape point (mm, positive: room; nan: no foot)"),
        result("App::PropertyInteger", "ClearanceAngles", "Shape points per section"),
        result("App::PropertyVector", "HeelPoint", "The custom last's heel point (canonical frame, mm): its loft closes there"),
        result("App::PropertyVector", "ToeTip", "The custom last's toe tip (canonical frame, mm): its loft closes there"),
    )

    def setup_properties(self, obj):
        fresh = "ShoeType" not in obj.PropertiesList
        super().setup_properties(obj)
        if fresh:
            obj.ShoeType = _shoe_types()
        self._follow_base(obj)

    def _follow_base(self, obj):
        """With a Base, the shoe type and the last are the StandardLast's: read-only here."""
        if "Base" in obj.PropertiesList:
            mode = 1 if obj.Base is not None else 0
            obj.setEditorMode("ShoeType", mode)
            obj.setEditorMode("StandardLast", mode)
            obj.setEditorMode("LastDatabase", mode)

    def onChanged(self, obj, prop):
        if prop == "Base" and "Restore" not in obj.State:
            self._follow_base(obj)

    def inputs(self, obj):
        """(foot scan object, shoe type name, last file or name or None, database or None)."""
        base = obj.Base
        foot = obj.Foot
        if foot is None and obj.Segmentation is not None:
            foot = obj.Segmentation.Source
        if foot is None and base is not None and base.Segmentation is not None:
            foot = base.Segmentation.Source
        if foot is None:
            raise ValueError(f"{obj.Label}: no Foot scan is set")
        if base is not None:
            if not base.LastFile:
                raise LastWBError(obj.Label, f"{base.Label} holds no last yet; recompute it")
            return foot, base.ShoeType, base.LastFile, None
        return foot, obj.ShoeType, obj.StandardLast or None, obj.LastDatabase or None

    def overrides(self, obj):
        out = {}
        for key, value in dict(obj.Allowances).items():
            try:
                out[key] = float(value)
            except ValueError:
                raise LastWBError(f"{obj.Label}.Allowances", f"{key} = {value!r} is not a number in mm")
        return out

    def execute(self, obj):
        try:
            res = run_customize(obj)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Customize: {exc}\n")
            raise
        apply_result(obj, res)


def linked_results(obj, foot, scan):
    """(ScanFit or None, Segmentation or None) of the linked Fit and Segmentation objects:
    customize() then works on their sections and planes (their Tolerance, Spacing,
    Degree... shape the last) instead of fitting the foot again.  Unlinked (files of the
    first version, the CLI's documents): None, and customize() fits the foot itself with
    the CLI's defaults."""
    from LastWorkbench.document.fit_feature import fit_result
    from LastWorkbench.document.segment_feature import segmentation_result
    fit = seg = None
    for link, what in ((obj.Fit, "Fit"), (obj.Segmentation, "Segmentation")):
        if link is not None and link.Source is not None and link.Source is not foot:
            raise LastWBError(obj.Label, f"its {what} {link.Label} is of {link.Source.Label}, "
                                         f"not of the foot {foot.Label}")
    if obj.Fit is not None:
        fit = fit_result(obj.Fit, scan.source)
    if obj.Segmentation is not None:
        seg = segmentation_result(obj.Segmentation, scan)
    if fit is not None and seg is not None and seg.frame_matrix is not None and \
            not np.allclose(fit.frame_matrix, seg.frame_matrix, atol=1e-6):
        raise LastWBError(obj.Label, f"{obj.Fit.Label} and {obj.Segmentation.Label} put the foot in "
                                     f"different frames (the Fit's Units is {obj.Fit.Units})")
    return fit, seg


def run_customize(obj, progress=None):
    """core.customize for the object's inputs (the linked Fit's sections and the
    Segmentation's planes), with FreeCAD's progress bar (and cancel)."""
    from LastWorkbench.core.customize import customize
    proxy = obj.Proxy
    foot, shoe, last, db = proxy.inputs(obj)
    overrides = proxy.overrides(obj)
    scan = scan_from_object(foot)
    fit, seg = linked_results(obj, foot, scan)
    with Progress("Customize", f"Customizing the last for {foot.Label}", CUSTOMIZE_STAGES) as bar:
        def step(done, total, name):
            bar.step(done, total, name)
            if progress is not None:
                progress(done, total, name)
        return customize(scan, shoe, last=last, last_db=db, overrides=overrides or None,
                         progress=step, fit=fit, segmentation=seg)


def apply_result(obj, res):
    """Fill a CustomLast from a CustomizeResult (the task panel computes it first)."""
    foot, shoe, _, _ = obj.Proxy.inputs(obj)
    if obj.ShoeType != shoe and shoe in obj.getEnumerationsOfProperty("ShoeType"):
        obj.ShoeType = shoe
    obj.Shape = sections_compound(res.modified_sections)
    # the last is built in the canonical frame; place it onto the scan like the Fit
    m = FreeCAD.Matrix(*[float(x) for x in np.asarray(res.foot_fit.frame_matrix).ravel()])
    obj.Placement = foot.Placement.multiply(FreeCAD.Placement(m.inverse()))
    rep = res.report
    std = rep.get("standard_last", {})
    obj.ChosenLast = f"{std.get('source', '')}: " + "; ".join(std.get("reasons", []))
    obj.Report = json.dumps(rep, default=float)
    obj.MinClearance = float(rep.get("clearance", {}).get("min") or float("nan"))
    lm = (res.custom_last.metadata.get("landmarks", {}) if res.custom_last is not None else {})
    if "heel_point" in lm and "toe_tip" in lm:
        obj.HeelPoint = FreeCAD.Vector(*[float(c) for c in lm["heel_point"]])
        obj.ToeTip = FreeCAD.Vector(*[float(c) for c in lm["toe_tip"]])
    if res.grid is not None and res.clearance is not None:
        grid = np.asarray(res.grid, float)
        obj.ClearanceAngles = int(grid.shape[1])
        obj.ClearancePoints = [FreeCAD.Vector(*p) for p in grid.reshape(-1, 3).tolist()]
        obj.Clearance = [float(c) for c in np.asarray(res.clearance, float).ravel()]


def report(obj):
    """The CustomLast's report.json as a dict ({} before the first recompute)."""
    try:
        return json.loads(obj.Report or "{}")
    except ValueError:
        return {}


def make_custom_last(doc, foot, name="CustomLast", base=None, fit=None, segmentation=None, **params):
    links = {"Foot": foot, "Base": base, "Fit": fit, "Segmentation": segmentation}
    return make_feature(doc, CustomLastFeature, name, links, params,
                        "LastWorkbench.gui.view_providers:ViewProviderCustomLast")
