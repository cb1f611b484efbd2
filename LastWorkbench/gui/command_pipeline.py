"""Commands from the fitted foot to the mill: Customize, Loft, ExportStep, Toolpath, Clearance.

As in commands.py, the work is in plain functions (run_customize, run_loft, run_export_step,
run_toolpath, run_clearance) that tests and macros call without a dialog; each is one undo
step and leaves the document as it was when it fails.
"""
import os

import FreeCAD
import FreeCADGui
from LastWorkbench.gui.qt import QtGui

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.gui.commands import (PREFS, _check_recomputed, _segment, _view_fit, foot_of, icon,
                                        is_proxy, is_scan, pick_source, report_error,
                                        segmentations_of)

TOOLPATH_MODULE = "LastWorkbench.document.toolpath_feature"


def objects(doc, class_name):
    return [o for o in (doc.Objects if doc is not None else []) if is_proxy(o, class_name)]


def _valid(obj):
    return "Invalid" not in obj.State and "Error" not in obj.State


def _pick(doc, class_name, what, where, selection=()):
    """The selected object of a kind (or the one a selected object was made from), else the
    newest of that kind in the document."""
    for o in selection:
        for cand in (o, getattr(o, "Base", None), getattr(o, "Last", None)):
            if cand is not None and is_proxy(cand, class_name):
                return cand
    found = [o for o in objects(doc, class_name) if _valid(o)]
    if not found:
        raise LastWBError(where, f"the document holds no {what}")
    return found[-1]


def toolpath_api():
    """The toolpath helper's make_toolpath(doc, last_obj, **params), or None if not there."""
    import importlib
    try:
        module = importlib.import_module(TOOLPATH_MODULE)
    except ImportError:
        return None
    return getattr(module, "make_toolpath", None)


# ------------------------------------------------------------------ the work, no dialogs

def run_customize(doc, scan, shoe_type=None, last_name="auto", allowances=None, progress=None):
    """StandardLast + CustomLast for the foot `scan`, as one undo step; returns the CustomLast.

    Finds (or adds) the foot's Segmentation, adds a StandardLast of `shoe_type` (the one of
    the document when it has the same type and last), and a CustomLast linked to them and
    to the foot's Fit when there is one.  progress(done, total, stage) -> True cancels
    (LastWBError 'cancelled by the user'); the document is then as it was.
    """
    from LastWorkbench.document import custom_last_feature as clf
    from LastWorkbench.document.progress import listen
    from LastWorkbench.document.standard_last_feature import make_standard_last, shoe_types
    if scan is None or not is_scan(scan):
        raise LastWBError("Customize", f"{getattr(scan, 'Label', scan)} is not a foot scan")
    shoe_type = shoe_type or FreeCAD.ParamGet(PREFS).GetString("DefaultShoeType", "running")
    if shoe_type not in shoe_types():
        raise LastWBError("Customize", f"unknown shoe type {shoe_type!r} (one of {', '.join(shoe_types())})")
    doc.openTransaction("Customize last")
    stop = listen(progress) if progress is not None else (lambda: None)
    try:
        segs = segmentations_of(doc, scan)
        seg = segs[-1] if segs else _segment(doc, scan)
        std = next((o for o in objects(doc, "StandardLastFeature")
                    if o.Segmentation is seg and o.ShoeType == shoe_type and o.LastName == last_name
                    and _valid(o)), None)
        if std is None:
            std = make_standard_last(doc, seg, ShoeType=shoe_type,
                                     LastDatabase=FreeCAD.ParamGet(PREFS).GetString("LastDatabase", "") or None)
            if last_name in std.getEnumerationsOfProperty("LastName"):
                std.LastName = last_name
            else:
                raise LastWBError("Customize", f"no standard last {last_name!r} of type {shoe_type}")
            std.Label = f"Standard last ({shoe_type})"
            doc.recompute()
            _check_recomputed(std)
        fits = [o for o in objects(doc, "FitFeature") if o.Source is scan and _valid(o)]
        custom = clf.make_custom_last(doc, scan, base=std, fit=fits[-1] if fits else None,
                                      segmentation=seg)
        if allowances:
            custom.Allowances = {k: str(v) for k, v in allowances.items()}
        custom.Label = f"Custom last ({shoe_type})"
        res = clf.run_customize(custom)
        clf.apply_result(custom, res)
        custom.purgeTouched()           # computed above, with the progress bar and cancel
        doc.recompute()
        _check_recomputed(custom)
    except Exception:
        stop()
        doc.abortTransaction()
        doc.recompute()
        raise
    stop()
    doc.commitTransaction()
    return custom


def run_loft(doc, last):
    """The LastSolid of `last` (a CustomLast), as one undo step."""
    from LastWorkbench.document.last_solid import make_last_solid
    doc.openTransaction("Loft last")
    try:
        solid = make_last_solid(doc, last)
        solid.Label = f"Last solid ({last.Label})"
        doc.recompute()
        _check_recomputed(solid)
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    if FreeCAD.GuiUp and last.ViewObject is not None:
        last.ViewObject.Visibility = False      # the rings lie on the solid's surface
    return solid


def run_export_step(solid, path):
    """Write the LastSolid as STEP in the last's own frame (heel to toe along +Z, as
    `lastwb customize` writes last.step); re-read it and compare volumes.
    Returns (path, volume, volume read back)."""
    from LastWorkbench.document.last_solid import canonical_solid, check_solid, export_step
    import Part
    shape = canonical_solid(solid)
    check_solid(shape, solid.Label)
    export_step(shape, path)
    again = Part.read(path)
    if abs(again.Volume - shape.Volume) > 1e-3 * shape.Volume:
        raise LastWBError(path, f"re-reads to {again.Volume:.0f} mm3, not {shape.Volume:.0f} mm3")
    return path, float(shape.Volume), float(again.Volume)


def run_clearance(doc, last):
    """The ClearanceMap of `last` (a CustomLast), as one undo step."""
    from LastWorkbench.document.clearance_map import make_clearance_map
    doc.openTransaction("Clearance map")
    try:
        params = FreeCAD.ParamGet(PREFS)
        cmap = make_clearance_map(doc, last, Low=params.GetFloat("ClearanceLow", 3.0),
                                  High=params.GetFloat("ClearanceHigh", 10.0))
        cmap.Label = f"Clearance ({last.Label})"
        doc.recompute()
        _check_recomputed(cmap)
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    if FreeCAD.GuiUp:
        # the map lies on the last's surface: hide what would show through it
        for o in doc.Objects:
            if (is_proxy(o, "LastSolidFeature") and o.Base is last) or o is last:
                o.ViewObject.Visibility = False
    return cmap


def toolpath_params():
    """The toolpath's parameters from the preferences (the object's defaults otherwise)."""
    params = FreeCAD.ParamGet(PREFS)
    out = {}
    for key, pref in (("ToolDiameter", "ToolDiameter"), ("Scallop", "ToolpathScallop"),
                      ("MeshTolerance", "ToolpathMeshTolerance")):
        value = params.GetFloat(pref, 0.0)
        if value > 0:
            out[key] = value
    if params.GetString("ToolpathRoughing", "") in ("yes", "no"):
        out["Roughing"] = params.GetString("ToolpathRoughing") == "yes"
    machine = params.GetString("Machine", "")
    if machine:
        try:
            from LastWorkbench.core.toolpath.post import load_machine
            load_machine(machine)
            out["Post"] = machine
        except (ImportError, LastWBError):
            FreeCAD.Console.PrintLog(f"Last: machine {machine!r} is not a post; using the default\n")
    return out


def run_toolpath(doc, solid, **params):
    make = toolpath_api()
    if make is None:
        raise LastWBError("Toolpath", f"{TOOLPATH_MODULE} is not installed yet")
    doc.openTransaction("Toolpath")
    try:
        path = make(doc, solid, **params)
        doc.recompute()
        _check_recomputed(path)
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    return path


# ------------------------------------------------------------------ commands

def _has(class_name, test=None):
    doc = FreeCAD.ActiveDocument
    if doc is None:
        return False
    return any(is_proxy(o, class_name) and _valid(o) and (test is None or test(o)) for o in doc.Objects)


def _selection(doc):
    return FreeCADGui.Selection.getSelection(doc.Name)


class CustomizeCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Customize"),
            "MenuText": "Customize last...",
            "ToolTip": "Make the custom last for the selected foot scan: pick the standard last "
                       "of the shoe type by foot length (with the toe allowance) and ball girth, "
                       "scale it segment by segment to the foot's girths, widths and instep "
                       "height plus the allowances, and make room where the foot would press "
                       "(bunion, high instep, 5th metatarsal head). About 20 s; it can be "
                       "cancelled.",
        }

    def IsActive(self):
        doc = FreeCAD.ActiveDocument
        return doc is not None and any(is_scan(o, quick=True) and o.isDerivedFrom("Mesh::Feature")
                                       for o in doc.Objects)

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            scan = pick_source(doc, [foot_of(o) for o in _selection(doc)], where="Customize",
                               verb="customize")
        except LastWBError as exc:
            report_error(exc, "Customize")
            return
        if FreeCADGui.Control.activeDialog():
            report_error("a task panel is open; finish or cancel it first", "Customize")
            return
        from LastWorkbench.gui.task_customize import TaskCustomize
        FreeCADGui.Control.showDialog(TaskCustomize(doc, scan))


class LoftCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Loft"),
            "MenuText": "Loft last solid",
            "ToolTip": "Skin the custom last's sections into one smooth surface (V-curves "
                       "through the shape points) that closes on the heel point and the toe tip: "
                       "the solid a last-milling shop turns, checked valid and watertight.",
        }

    def IsActive(self):
        return _has("CustomLastFeature", lambda o: not o.Shape.isNull())

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            last = _pick(doc, "CustomLastFeature", "custom last; run Customize first", "Loft",
                         _selection(doc))
            solid = run_loft(doc, last)
        except LastWBError as exc:
            report_error(exc, "Loft")
            return
        FreeCAD.Console.PrintMessage(f"Last: {solid.Label}: {solid.Volume / 1000.0:.1f} cm3, "
                                     f"{solid.SectionCount} sections\n")
        _view_fit()


class ExportStepCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_ExportStep"),
            "MenuText": "Export last as STEP...",
            "ToolTip": "Write the last solid as a STEP file for the last-milling CAM, in the "
                       "last's own frame (heel to toe along +Z, bottom down), read back to check "
                       "the volume.",
        }

    def IsActive(self):
        return _has("LastSolidFeature", lambda o: not o.Shape.isNull())

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            solid = _pick(doc, "LastSolidFeature", "last solid; run Loft first", "ExportStep",
                          _selection(doc))
        except LastWBError as exc:
            report_error(exc, "ExportStep")
            return
        params = FreeCAD.ParamGet(PREFS)
        start = params.GetString("OutputDir", os.path.dirname(doc.FileName or "") or os.path.expanduser("~"))
        path, _ = QtGui.QFileDialog.getSaveFileName(
            FreeCADGui.getMainWindow(), "Export last as STEP", os.path.join(start, "last.step"),
            "STEP (*.step *.stp)")
        if not path:
            return
        params.SetString("OutputDir", os.path.dirname(path))
        try:
            path, volume, _ = run_export_step(solid, path)
        except LastWBError as exc:
            report_error(exc, "ExportStep")
            return
        FreeCAD.Console.PrintMessage(f"Last: wrote {path} ({volume / 1000.0:.1f} cm3)\n")


class ToolpathCommand:
    def GetResources(self):
        tip = ("Rough and finish the last on a rotary (4-axis) last mill: the ball-end cutter "
               "follows the last around its axis at the stepover that keeps the scallop "
               "height within tolerance.  The Path object lies on the last in the 3D view "
               "(the Path/CAM workbench shows and edits it); its G-code is the machine's.")
        if toolpath_api() is None:
            tip += " Not available yet: the toolpath module (document/toolpath_feature.py) " \
                   "is not installed."
        return {"Pixmap": icon("Last_Toolpath"), "MenuText": "Toolpath for the last mill",
                "ToolTip": tip}

    def IsActive(self):
        return toolpath_api() is not None and _has("LastSolidFeature", lambda o: not o.Shape.isNull())

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            solid = _pick(doc, "LastSolidFeature", "last solid; run Loft first", "Toolpath",
                          _selection(doc))
            path = run_toolpath(doc, solid, **toolpath_params())
        except LastWBError as exc:
            report_error(exc, "Toolpath")
            return
        from LastWorkbench.document.toolpath_feature import cam_workbench
        bench = "CAM" if cam_workbench() == "CAMWorkbench" else "Path"
        FreeCAD.Console.PrintMessage(f"Last: {path.Label}: toolpath made, drawn on {solid.Label} "
                                     f"(edit it in the {bench} workbench)\n")


class ClearanceCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Clearance"),
            "MenuText": "Clearance map",
            "ToolTip": "Colour the custom last by the room the foot has inside it: red where "
                       "the foot presses (negative clearance), yellow snug, green comfortable "
                       "room, blue loose; grey at the leg opening. A colour bar in the view "
                       "gives the millimetres.",
        }

    def IsActive(self):
        return _has("CustomLastFeature", lambda o: o.ClearanceAngles > 0)

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            last = _pick(doc, "CustomLastFeature", "custom last; run Customize first", "Clearance",
                         _selection(doc))
            cmap = run_clearance(doc, last)
        except LastWBError as exc:
            report_error(exc, "Clearance")
            return
        FreeCAD.Console.PrintMessage(
            f"Last: {cmap.Label}: room {cmap.MinClearance:.1f} to {cmap.MaxClearance:.1f} mm, "
            f"mean {cmap.MeanClearance:.1f} mm\n")


FreeCADGui.addCommand("Last_Customize", CustomizeCommand())
FreeCADGui.addCommand("Last_Loft", LoftCommand())
FreeCADGui.addCommand("Last_ExportStep", ExportStepCommand())
FreeCADGui.addCommand("Last_Toolpath", ToolpathCommand())
FreeCADGui.addCommand("Last_Clearance", ClearanceCommand())
