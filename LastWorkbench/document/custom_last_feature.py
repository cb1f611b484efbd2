"""The CustomLast document object: a parametric custom last (paper sections 4.1-4.3).

Linked to the foot scan and, optionally, to a standard last file or database; changing
ShoeType, an allowance override or the last marks it for recompute, which runs the core
Customize stage again and replaces the solid.  The report (measurements, targets,
clearance, timings) is kept as JSON text, plain data that FreeCAD saves.
"""
import json

import FreeCAD

from LastWorkbench.core.allowances import list_shoe_types
from LastWorkbench.core.errors import LastWBError
from LastWorkbench.document.convert import scan_from_object
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result


def _shoe_types():
    try:
        return list(list_shoe_types()) or ["running"]
    except LastWBError:
        return ["running"]


class CustomLastFeature(FeatureProxy):
    """Proxy of a CustomLast object (module/class names are stored in files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Foot", "Customize", "Foot scan: a Mesh or Points object"),
        prop("App::PropertyEnumeration", "ShoeType", "Customize", "Shoe type: its allowances and style"),
        prop("App::PropertyString", "StandardLast", "Customize",
             "Standard last: a last file, or a last's name in the database; empty picks by foot size"),
        prop("App::PropertyPath", "LastDatabase", "Customize", "Standard last database folder (empty: bundled)"),
        prop("App::PropertyMap", "Allowances", "Customize",
             "Allowance overrides, rule = value in mm (e.g. toe_allowance = 16, girth_allowance.ball = 2)"),
        result("App::PropertyString", "ChosenLast", "The standard last used, and why"),
        result("App::PropertyString", "Report", "report.json of the last recompute"),
        result("App::PropertyFloat", "MinClearance", "Smallest foot-to-last distance (mm, negative: squeeze)"),
    )

    def setup_properties(self, obj):
        fresh = "ShoeType" not in obj.PropertiesList
        super().setup_properties(obj)
        if fresh:
            obj.ShoeType = _shoe_types()

    def execute(self, obj):
        from LastWorkbench.core.customize import customize
        from LastWorkbench.document.customize_doc import last_solid
        if obj.Foot is None:
            raise ValueError(f"{obj.Label}: no Foot scan is set")
        overrides = {}
        for key, value in dict(obj.Allowances).items():
            try:
                overrides[key] = float(value)
            except ValueError:
                raise LastWBError(f"{obj.Label}.Allowances", f"{key} = {value!r} is not a number in mm")
        try:
            res = customize(scan_from_object(obj.Foot), obj.ShoeType, last=obj.StandardLast or None,
                            last_db=obj.LastDatabase or None, overrides=overrides or None)
            solid = last_solid(res)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Customize: {exc}\n")
            raise
        obj.Shape = solid
        # the last is built in the canonical frame; place it onto the scan like the Fit
        m = FreeCAD.Matrix(*[float(x) for x in res.foot_fit.frame_matrix.ravel()])
        obj.Placement = obj.Foot.Placement.multiply(FreeCAD.Placement(m.inverse()))
        obj.ChosenLast = str(res.report.get("standard_last", ""))
        obj.Report = json.dumps(res.report, default=float)
        obj.MinClearance = float(res.report.get("clearance", {}).get("min", float("nan")))


def make_custom_last(doc, foot, name="CustomLast", **params):
    return make_feature(doc, CustomLastFeature, name, {"Foot": foot}, params)
