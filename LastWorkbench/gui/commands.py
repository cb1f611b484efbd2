"""The workbench's commands: import a foot scan, fit its cross-sections, find its
feature planes, measure it.

COMMANDS lists them in toolbar/menu order; InitGui.py builds the toolbar and the menu
from it, so a new command is added here only.  The work itself is in plain functions
(import_file, run_fit, run_segment, run_measure) that tests and macros call without any
dialog.
"""
import os

import FreeCAD
import FreeCADGui
from LastWorkbench.gui.qt import QtGui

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

def is_proxy(obj, class_name):
    return type(getattr(obj, "Proxy", None)).__name__ == class_name


def foot_of(obj):
    """The foot scan an object of the chain was made from, or None."""
    for _ in range(6):
        if obj is None:
            return None
        if is_scan(obj, quick=True):
            return obj
        nxt = None
        for link in ("Foot", "Source", "Segmentation", "Base", "Last"):
            target = getattr(obj, link, None) if link in getattr(obj, "PropertiesList", ()) else None
            if target is not None:
                nxt = target
                break
        obj = nxt
    return None


def is_pipeline_object(obj):
    from LastWorkbench.document.feature_base import FeatureProxy
    return isinstance(getattr(obj, "Proxy", None), FeatureProxy)


def is_fit(obj):
    proxy = getattr(obj, "Proxy", None)
    return type(proxy).__name__ == "FitFeature"


def is_segmentation(obj):
    proxy = getattr(obj, "Proxy", None)
    return type(proxy).__name__ == "SegmentationFeature"


def is_scan(obj, quick=False):
    """A Mesh, Points or Part object that can be fitted (not a Fit or Segmentation itself).

    quick skips looking into Part shapes (IsActive runs on every GUI refresh).
    """
    if obj is None or not any(obj.isDerivedFrom(t) for t in SCAN_TYPES):
        return False
    if is_pipeline_object(obj):     # a Fit, Segmentation, last, solid or clearance map
        return False
    if obj.isDerivedFrom("Part::Feature") and not quick:
        shape = obj.Shape
        return not shape.isNull() and bool(shape.Faces)
    return True


def scan_objects(doc):
    return [o for o in doc.Objects if is_scan(o)] if doc is not None else []


def pick_source(doc, selection=(), where="Fit", verb="fit"):
    """The scan to work on: the selected one, else the only one in the document."""
    chosen = [o for o in selection if is_scan(o)]
    if len(chosen) == 1:
        return chosen[0]
    if len(chosen) > 1:
        raise LastWBError(where, f"{len(chosen)} scans are selected; select one")
    scans = scan_objects(doc)
    if len(scans) == 1:
        return scans[0]
    if not scans:
        raise LastWBError(where, "the document holds no Mesh, Points or Part scan; import one first")
    raise LastWBError(where, f"the document holds {len(scans)} scans; select the one to {verb}")


def segmentations_of(doc, scan):
    """The Segmentation objects of `scan` in `doc`, oldest first."""
    name = _name_of(scan)
    return [o for o in doc.Objects
            if is_segmentation(o) and _name_of(getattr(o, "Source", None)) == name]


def _name_of(obj):
    try:
        return obj.Name if obj is not None else None
    except Exception:       # deleted meanwhile
        return None


def pick_measure_source(doc, selection=()):
    """The scan to measure: the selected scan, or the scan of a selected Segmentation,
    else the only scan in the document."""
    scans = []
    for o in selection:
        if is_segmentation(o) and getattr(o, "Source", None) is not None:
            o = o.Source
        if is_scan(o) and _name_of(o) not in [_name_of(s) for s in scans]:
            scans.append(o)
    if len(scans) > 1:
        raise LastWBError("Measure", f"{len(scans)} scans are selected; select one")
    if scans:
        return scans[0]
    return pick_source(doc, (), where="Measure", verb="measure")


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


def _segment(doc, source, **params):
    from LastWorkbench.document.segment_feature import make_segmentation
    seg = make_segmentation(doc, source, **params)
    doc.recompute()
    _check_recomputed(seg)
    return seg


def run_segment(doc, source, **params):
    """Add a Segmentation (feature planes O', A..I) of the scan `source` and recompute it,
    as one undo step; returns it.  params are its properties (ToeAllowance).

    `source` may also be a Segmentation: its scan is segmented again.  A segmentation
    that fails leaves the document as it was and raises LastWBError.
    """
    if is_segmentation(source):
        source = source.Source
    doc.openTransaction("Segment foot")
    try:
        seg = _segment(doc, source, **params)
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    return seg


def measure_columns(doc, scan):
    """The table's columns for `scan`: [(title, {measurement: mm})], foot first.

    The foot is measured on the core's own segmentation of the scan (the canonical mesh
    the girths are cut from); further columns (standard or custom last, allowance,
    target) are added here when the document holds those objects.
    """
    from LastWorkbench.core.measure import measure_foot
    from LastWorkbench.core.segment import segment_scan
    from LastWorkbench.document.convert import scan_from_object
    from LastWorkbench.document.custom_last_feature import report
    from LastWorkbench.document.measure_sheet import last_columns
    seg = segment_scan(scan_from_object(scan))
    foot = measure_foot(seg.vertices, seg.faces, features=seg, where=scan.Label)
    for note in list(seg.notes) + list(foot.notes):
        FreeCAD.Console.PrintLog(f"Last: {scan.Label}: {note}\n")
    customs = [o for o in doc.Objects if is_proxy(o, "CustomLastFeature") and o.Report
               and foot_of(o) is not None and foot_of(o).Name == scan.Name]
    standards = [o for o in doc.Objects if is_proxy(o, "StandardLastFeature")
                 and foot_of(o) is not None and foot_of(o).Name == scan.Name]
    rep = report(customs[-1]) if customs else {}
    std = dict(standards[-1].Measures) if standards else None
    return [("Foot", foot)] + last_columns(rep, {k: float(v) for k, v in (std or {}).items()})


def run_measure(doc, source):
    """Measure the foot scan `source` (or the scan of the Segmentation `source`) into a
    Spreadsheet, as one undo step; returns the sheet.

    A scan without a Segmentation gets one first, so the planes the measures are taken
    at show in the 3D view.  Errors leave the document as it was and raise LastWBError.
    """
    from LastWorkbench.document.measure_sheet import make_measure_sheet
    scan = source.Source if is_segmentation(source) else source
    if scan is None or not is_scan(scan):
        raise LastWBError("Measure", f"{getattr(source, 'Label', source)} is not a foot scan "
                                     f"or its Segmentation")
    doc.openTransaction("Measure foot")
    try:
        columns = measure_columns(doc, scan)
        if not segmentations_of(doc, scan):
            _segment(doc, scan)
        sheet = make_measure_sheet(doc, columns)
        sheet.Label = f"Measurements {scan.Label}"
        doc.recompute()
    except Exception:
        doc.abortTransaction()
        raise
    doc.commitTransaction()
    return sheet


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


class NeedsScan:
    """Commands that work on a scan are active only when the document holds one."""

    def IsActive(self):
        doc = FreeCAD.ActiveDocument
        return doc is not None and any(is_scan(o, quick=True) for o in doc.Objects)


class FitCommand(NeedsScan):
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Fit"),
            "MenuText": "Fit sections",
            "ToolTip": "Slice the selected scan (or the only one) from heel to toe and fit each "
                       "girth with a closed NURBS curve within the tolerance: the section rings "
                       "a last is built from. Double-click the Fit later to change spacing or "
                       "tolerance.",
        }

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


class SegmentCommand(NeedsScan):
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Segment"),
            "MenuText": "Find feature planes",
            "ToolTip": "Mark the feature planes across the selected foot scan (or the only one), "
                       "heel to toe: I heel point, H start of the heel, G heel centre, F waist, "
                       "E 5th and D 1st metatarsal joints (the ball), C little toe, B big toe, "
                       "A toe tip. Tells a left foot from a right one, and gives the foot length.",
        }

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            source = pick_source(doc, FreeCADGui.Selection.getSelection(doc.Name),
                                 where="Segment", verb="segment")
            seg = run_segment(doc, source)
        except LastWBError as exc:
            report_error(exc, "Segment")
            return
        FreeCAD.Console.PrintMessage(
            f"Last: {source.Label}: {seg.Side} foot, length {seg.FootLength.Value:.1f} mm, "
            f"planes {' '.join(seg.PlaneNames)}\n")
        _view_fit()


class MeasureCommand(NeedsScan):
    def GetResources(self):
        return {
            "Pixmap": icon("Last_Measure"),
            "MenuText": "Measure foot",
            "ToolTip": "Take the foot's measures as with a size stick and a tape: foot length, "
                       "ball (joint) girth through the 1st and 5th metatarsal joints, waist and "
                       "instep girths, long and short heel girths, ball and heel widths, instep "
                       "and toe heights (ISO 19409 terms), into a spreadsheet. Select the scan or "
                       "its feature planes; the planes are found first when they are missing.",
        }

    def Activated(self):
        doc = FreeCAD.ActiveDocument
        try:
            source = pick_measure_source(doc, FreeCADGui.Selection.getSelection(doc.Name))
            sheet = run_measure(doc, source)
        except LastWBError as exc:
            report_error(exc, "Measure")
            return
        summary = []
        for row in range(2, 40):
            label = sheet.getContents(f"A{row}")
            if not label:
                break
            if label in ("Foot length", "Ball (joint) girth", "Instep girth"):
                summary.append(f"{label.lower()} {sheet.getContents(f'B{row}')}")
        FreeCAD.Console.PrintMessage(
            f"Last: {source.Label}: {', '.join(summary)} mm; the whole table is in "
            f"{sheet.Label}\n")
        FreeCADGui.Selection.clearSelection()
        FreeCADGui.Selection.addSelection(sheet)


# toolbar and menu order: the pipeline from the scanner to the mill, then the checks
COMMANDS = ["Last_Scan", "Last_Import", "Last_Segment", "Last_Fit", "Last_Customize", "Last_Loft",
            "Last_ExportStep", "Last_Toolpath", "Last_Measure", "Last_Clearance"]

FreeCADGui.addCommand("Last_Import", ImportCommand())
FreeCADGui.addCommand("Last_Fit", FitCommand())
FreeCADGui.addCommand("Last_Segment", SegmentCommand())
FreeCADGui.addCommand("Last_Measure", MeasureCommand())

# the other commands live in their own modules (Draft style); they register themselves
from LastWorkbench.gui import command_pipeline, command_scan  # noqa: E402,F401
