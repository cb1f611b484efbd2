"""The workbench's commands: import a foot scan, fit its cross-sections.

COMMANDS lists them in toolbar/menu order; InitGui.py builds the toolbar and the menu
from it, so a new command is added here only.  The work itself is in plain functions
(import_file, run_fit) that tests and macros call without any dialog.
"""
import os

import FreeCAD
import FreeCADGui
from PySide import QtGui

from LastWorkbench import ICONS
from LastWorkbench.core.errors import LastWBError

TITLE = "Last"
PREFS = "User parameter:BaseApp/Preferences/Mod/LastWorkbench"
SCAN_EXTENSIONS = (".stl", ".ply", ".obj", ".xyz", ".asc", ".csv", ".txt", ".pcd")
SCAN_TYPES = ("Mesh::Feature", "Points::Feature", "Part::Feature")


def icon(name):
    return os.path.join(ICONS, name + ".svg")


def scan_file_filter():
    # Linux file dialogs match case-sensitively: scanners write .STL as often as .stl
    pats = " ".join(f"*{e} *{e.upper()}" for e in SCAN_EXTENSIONS)
    return f"Foot or last scans ({pats});;All files (*)"


def report_error(exc, where="Last"):
    """A user-fixable error: one line in the report view and, with a GUI, in a message box."""
    msg = " ".join(str(exc).split())
    FreeCAD.Console.PrintError(f"{where}: {msg}\n")
    if FreeCAD.GuiUp:
        QtGui.QMessageBox.warning(FreeCADGui.getMainWindow(), TITLE, msg)


# ------------------------------------------------------------------ scans in a document

def is_fit(obj):
    proxy = getattr(obj, "Proxy", None)
    return type(proxy).__name__ == "FitFeature"


def is_scan(obj, quick=False):
    """A Mesh, Points or Part object that can be fitted (not a Fit itself).

    quick skips looking into Part shapes (IsActive runs on every GUI refresh).
    """
    if obj is None or not any(obj.isDerivedFrom(t) for t in SCAN_TYPES):
        return False
    if is_fit(obj):
        return False
    if obj.isDerivedFrom("Part::Feature") and not quick:
        shape = obj.Shape
        return not shape.isNull() and bool(shape.Faces)
    return True


def scan_objects(doc):
    return [o for o in doc.Objects if is_scan(o)] if doc is not None else []


def pick_source(doc, selection=()):
    """The scan to fit: the selected one, else the only one in the document."""
    chosen = [o for o in selection if is_scan(o)]
    if len(chosen) == 1:
        return chosen[0]
    if len(chosen) > 1:
        raise LastWBError("Fit", f"{len(chosen)} scans are selected; select one")
    scans = scan_objects(doc)
    if len(scans) == 1:
        return scans[0]
    if not scans:
        raise LastWBError("Fit", "the document holds no Mesh, Points or Part scan; import one first")
    raise LastWBError("Fit", f"the document holds {len(scans)} scans; select the one to fit")


# ------------------------------------------------------------------ the work, no dialogs

def import_file(path, doc=None):
    """Read a scan file into `doc` (the active document, else a new one); returns the object."""
    from LastWorkbench.document.scan_import import import_scan
    created = doc is None and FreeCAD.ActiveDocument is None
    if doc is None:
        doc = FreeCAD.ActiveDocument or FreeCAD.newDocument("Last")
    doc.openTransaction("Import scan")
    try:
        obj = import_scan(doc, path)
        doc.recompute()
    except Exception:
        doc.abortTransaction()
        if created:
            FreeCAD.closeDocument(doc.Name)
        raise
    doc.commitTransaction()
    return obj


def _check_recomputed(fit):
    if fit.isValid() and "Invalid" not in fit.State:
        return
    status = fit.getStatusString() or "recompute failed"
    raise LastWBError(fit.Label, status)


def run_fit(doc, source, **params):
    """Add a Fit of `source` and recompute it, as one undo step; returns the Fit.

    params are Fit properties (Tolerance, Spacing, Degree, Units, Parametrization).
    A fit that fails leaves the document as it was and raises LastWBError.
    """
    from LastWorkbench.document.fit_feature import make_fit
    doc.openTransaction("Fit sections")
    try:
        fit = make_fit(doc, source, **params)
        doc.recompute()
        _check_recomputed(fit)
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    return fit


def refit(fit, **params):
    """Change the parameters of an existing Fit and recompute it, as one undo step."""
    doc = fit.Document
    doc.openTransaction("Edit fit")
    try:
        for key, value in params.items():
            if value is not None:
                setattr(fit, key, value)
        doc.recompute()
        _check_recomputed(fit)
    except Exception:
        doc.abortTransaction()
        doc.recompute()
        raise
    doc.commitTransaction()
    return fit


def _view_fit():
    gdoc = FreeCADGui.ActiveDocument
    if gdoc is not None and hasattr(gdoc.ActiveView, "fitAll"):
        gdoc.ActiveView.fitAll()


# ------------------------------------------------------------------ commands

class ImportCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Import"),
            "MenuText": "Import foot scan...",
            "ToolTip": "Bring a foot or last scan into the document (STL, PLY, OBJ meshes or "
                       "XYZ/ASC/CSV/PCD point clouds). The file's units are worked out from the "
                       "foot length when they are not millimetres.",
        }

    def IsActive(self):
        return True

    def Activated(self):
        params = FreeCAD.ParamGet(PREFS)
        start = params.GetString("LastScanDir", os.path.expanduser("~"))
        path, _ = QtGui.QFileDialog.getOpenFileName(
            FreeCADGui.getMainWindow(), "Import foot scan", start, scan_file_filter())
        if not path:
            return
        params.SetString("LastScanDir", os.path.dirname(path))
        try:
            obj = import_file(path)
        except LastWBError as exc:
            report_error(exc, "Import")
            return
        FreeCAD.Console.PrintMessage(f"Last: imported {obj.Label} from {path}\n")
        _view_fit()


class FitCommand:
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Fit"),
            "MenuText": "Fit sections",
            "ToolTip": "Slice the selected scan (or the only one) from heel to toe and fit each "
                       "girth with a closed NURBS curve within the tolerance: the section rings "
                       "a last is built from. Double-click the Fit later to change spacing or "
                       "tolerance.",
        }

    def IsActive(self):
        doc = FreeCAD.ActiveDocument
        return doc is not None and any(is_scan(o, quick=True) for o in doc.Objects)

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            source = pick_source(doc, FreeCADGui.Selection.getSelection(doc.Name))
        except LastWBError as exc:
            report_error(exc, "Fit")
            return
        if FreeCADGui.Control.activeDialog():
            report_error("a task panel is open; finish or cancel it first", "Fit")
            return
        from LastWorkbench.gui.task_fit import TaskFit
        FreeCADGui.Control.showDialog(TaskFit(doc, source))


COMMANDS = ["Last_Import", "Last_Fit"]

FreeCADGui.addCommand("Last_Import", ImportCommand())
FreeCADGui.addCommand("Last_Fit", FitCommand())
