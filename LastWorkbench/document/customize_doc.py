"""Customize's FreeCAD outputs: the last solid, last.step and last.FCStd.

The FCStd holds, as native objects in the canonical frame: the foot scan (a Mesh placed
by its frame), the standard last's and the custom last's sections (periodic
Part.BSplineCurve edges), the custom last solid, and the measurement Spreadsheet (foot,
standard last, custom last, target).  Every file is written atomically.
"""
import os

from LastWorkbench.freecad_env import import_freecad


def last_solid(result):
    from LastWorkbench.document.last_solid import solid_from_net
    return solid_from_net(result.net, where="custom last")


def write_outputs(result, out_dir, solid=None):
    """Write DIR/last.step and DIR/last.FCStd; returns {name: path} and the solid's facts."""
    FreeCAD = import_freecad()
    import Part
    from LastWorkbench.core.atomic import atomic_path
    from LastWorkbench.document.convert import mesh_from_arrays, sections_compound
    from LastWorkbench.document.last_solid import export_step
    from LastWorkbench.document.measure_sheet import make_measure_sheet

    os.makedirs(out_dir, exist_ok=True)
    solid = solid or last_solid(result)
    step = export_step(solid, os.path.join(out_dir, "last.step"))
    again = Part.read(step)
    facts = {"valid": bool(solid.isValid()), "volume_mm3": float(solid.Volume),
             "step_volume_mm3": float(again.Volume),
             "step_volume_error": float(abs(again.Volume - solid.Volume) / solid.Volume)}

    doc = FreeCAD.newDocument("CustomLast")
    try:
        seg = result.segmentation
        if getattr(seg, "vertices", None) is not None and getattr(seg, "faces", None) is not None:
            foot = doc.addObject("Mesh::Feature", "Foot")
            foot.Mesh = mesh_from_arrays(seg.vertices, seg.faces)    # canonical frame already
            foot.Label = "Foot scan"
        std = doc.addObject("Part::Feature", "StandardLastSections")
        std.Shape = sections_compound(result.standard_last.sections)
        std.Label = f"Standard last {result.report.get('standard_last', '')}".strip()
        custom_secs = doc.addObject("Part::Feature", "CustomLastSections")
        custom_secs.Shape = sections_compound(result.modified_sections)
        custom_secs.Label = "Custom last sections"
        last = doc.addObject("Part::Feature", "CustomLast")
        last.Shape = solid
        last.Label = "Custom last"
        rep = result.report
        make_measure_sheet(doc, [("Foot", rep.get("foot")), ("Standard last", rep.get("standard_last_measures")),
                                 ("Custom last", rep.get("last")), ("Target", rep.get("targets"))])
        if FreeCAD.GuiUp:
            std.ViewObject.LineColor = (0.55, 0.55, 0.55)
            custom_secs.ViewObject.LineColor = (0.1, 0.35, 0.9)
            last.ViewObject.Transparency = 50
        doc.recompute()
        fcstd = os.path.join(out_dir, "last.FCStd")
        with atomic_path(fcstd) as tmp:
            doc.saveAs(tmp)
    finally:
        FreeCAD.closeDocument(doc.Name)
    return {"step": step, "fcstd": fcstd}, facts
