# Run by freecadcmd (see test_freecadcmd.py): the workbench as FreeCAD itself loads it
# from the user Mod folder, without the GUI.  Results go to the JSON named in LASTWB_OUT.
import json
import os
import traceback

import FreeCAD

out = {"errors": []}
try:
    import LastWorkbench
    from LastWorkbench.document.fit_feature import make_fit
    from LastWorkbench.document.scan_import import import_scan

    out["package"] = os.path.realpath(LastWorkbench.__file__)
    out["gui_up"] = bool(FreeCAD.GuiUp)
    scan_path = os.environ["LASTWB_SCAN"]
    doc = FreeCAD.newDocument("CmdFit")
    scan = import_scan(doc, scan_path)
    fit = make_fit(doc, scan, Spacing=float(os.environ.get("LASTWB_SPACING", "2")))
    doc.recompute()
    out["state"] = list(fit.State)
    out["sections"] = len(fit.Shape.Edges)
    out["max_deviation"] = fit.MaxDeviation.Value
    path = os.path.join(os.environ["LASTWB_TMP"], "cmdfit.FCStd")
    doc.saveAs(path)
    FreeCAD.closeDocument(doc.Name)
    again = FreeCAD.openDocument(path)
    o = again.getObject("Fit")
    out["reopened_proxy"] = type(o.Proxy).__name__ if o.Proxy is not None else None
    out["reopened_sections"] = len(o.Shape.Edges)
    o.Spacing = 4.0
    again.recompute()
    out["respaced_sections"] = len(o.Shape.Edges)
    out["respaced_state"] = list(o.State)
except Exception:
    out["errors"].append(traceback.format_exc())
with open(os.environ["LASTWB_OUT"], "w") as fh:
    json.dump(out, fh)
