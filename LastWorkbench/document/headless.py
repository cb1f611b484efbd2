"""Documents written without the GUI (the CLI's --fcstd, tests, freecadcmd scripts)."""
import os

from LastWorkbench.freecad_env import import_freecad


def write_fit_document(scan_path, result, out_path, **fit_params):
    """A new FreeCAD document with the scan and a Fit object holding `result`."""
    FreeCAD = import_freecad()
    from LastWorkbench.core.atomic import atomic_path
    from LastWorkbench.document.fit_feature import apply_result, make_fit
    from LastWorkbench.document.scan_import import import_scan

    name = "LastFit"
    doc = FreeCAD.newDocument(name)
    try:
        scan_obj = import_scan(doc, scan_path)
        units = fit_params.pop("units", None)
        fit = make_fit(doc, scan_obj, Units=units or "auto", Tolerance=fit_params.get("tolerance"),
                       Spacing=fit_params.get("spacing"))
        apply_result(fit, result)   # fitted already: nothing to recompute
        for obj in doc.Objects:
            obj.purgeTouched()
        with atomic_path(out_path) as tmp:
            doc.saveAs(tmp)
    finally:
        FreeCAD.closeDocument(doc.Name)
    return os.path.abspath(out_path)
