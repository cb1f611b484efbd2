"""Last_Scan: scan a foot with the project's scanner (LastWorkbench/scanner/session.py), or
simulate a scan from a mesh, into a Points::Feature that Fit and Customize take.

run_scan_into(doc, ...) does the work without a dialog; the task panel (task_scan.py) adds
the port, the cameras, the progress bar and Cancel.
"""
import importlib
import os

import numpy as np

import FreeCAD
import FreeCADGui

from LastWorkbench import RESOURCES
from LastWorkbench.core.errors import LastWBError
from LastWorkbench.gui.commands import _view_fit, icon, report_error

SESSION_MODULE = "LastWorkbench.scanner.session"
DEFAULT_CONFIG = os.path.join(RESOURCES, "scanners", "default.json")


def scanner_session():
    """The scanner helper's session module, or None while it is not installed."""
    try:
        module = importlib.import_module(SESSION_MODULE)
    except ImportError:
        return None
    return module if hasattr(module, "run_scan") else None


def _points_of(result):
    """The (n, 3) points of whatever run_scan returns: an array, a core Scan, an object
    with .points, or a dict with 'points'."""
    for get in (lambda r: r.points, lambda r: r["points"], lambda r: r):
        try:
            pts = np.asarray(get(result), float)
        except (AttributeError, KeyError, TypeError, ValueError, IndexError):
            continue
        if pts.ndim == 2 and pts.shape[1] >= 3 and len(pts):
            return pts[:, :3]
    raise LastWBError("Scan", f"the scanner returned no points ({type(result).__name__})")


def scanner_config(path=DEFAULT_CONFIG, spacing=None):
    """The scanner config, with the stage's section spacing changed when given."""
    from LastWorkbench.core.scanning.config import load_config
    overrides = {"stage": {"spacing_mm": float(spacing)}} if spacing else None
    return load_config(path or DEFAULT_CONFIG, overrides)


def run_scan_into(doc, config=DEFAULT_CONFIG, source="simulate", mesh_path=None, progress=None,
                  cancel=None, name="FootScan", spacing=None, cameras=None, calibration=None):
    """Scan (or simulate) and add the cloud to `doc` as a Points::Feature, one undo step.

    A scan that stops early (cancel, or a hardware fault: the scanner leaves its lasers off
    and reports why) adds nothing and raises LastWBError with the reason."""
    from LastWorkbench.document.convert import points_from_array
    session = scanner_session()
    if session is None:
        raise LastWBError("Scan", f"the scanner ({SESSION_MODULE}) is not installed yet")
    cfg = scanner_config(config, spacing)
    result = session.run_scan(cfg, source=source, mesh_path=mesh_path, progress=progress,
                              cancel=cancel, cameras=cameras, calibration=calibration or None)
    if not getattr(result, "complete", True):
        why = "; ".join(getattr(result, "notes", []) or [getattr(result, "error", "") or "stopped"])
        raise LastWBError("Scan", f"the scan did not finish ({why}); nothing was added")
    pts = _points_of(result)
    doc.openTransaction("Scan foot")
    try:
        obj = doc.addObject("Points::Feature", name)
        obj.Points = points_from_array(pts)
        obj.Label = "Foot scan" if source != "simulate" else \
            f"Simulated scan of {os.path.splitext(os.path.basename(mesh_path or 'mesh'))[0]}"
        doc.recompute()
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    return obj


class ScanCommand:
    def GetResources(self):
        tip = ("Scan the foot standing on the scanner plate: the laser line sweeps it while "
               "the cameras record, giving a point cloud ready to fit. Without the hardware, "
               "simulate a scan from a mesh.")
        if scanner_session() is None:
            tip += " Not available yet: the scanner module (LastWorkbench/scanner) is not installed."
        return {"Pixmap": icon("Last_Scan"), "MenuText": "Scan foot...", "ToolTip": tip}

    def IsActive(self):
        return scanner_session() is not None

    def Activated(self):
        if FreeCADGui.Control.activeDialog():
            report_error("a task panel is open; finish or cancel it first", "Scan")
            return
        doc = FreeCAD.ActiveDocument or FreeCAD.newDocument("Last")
        from LastWorkbench.gui.task_scan import TaskScan
        FreeCADGui.Control.showDialog(TaskScan(doc))


def after_scan(obj):
    FreeCAD.Console.PrintMessage(f"Last: {obj.Label}: {obj.Points.CountPoints} points\n")
    _view_fit()


FreeCADGui.addCommand("Last_Scan", ScanCommand())
