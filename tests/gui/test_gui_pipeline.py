"""The whole pipeline in a real FreeCAD window (xvfb), every command as a user runs it on
the sample foot: Segment, Fit (task panel), Customize (task panel, cancelled once, then
run), Loft, ExportStep, Toolpath, Measure, Clearance; the preferences page; save, then a
second session reopens the file.

One FreeCAD session runs all the commands (a session costs ~10 s to start).  The
screenshots, the task panels and the toolbar are kept in tests/artifacts/ (gui_pipeline_*.png)
for a human to look at; the tests assert on the document, on FreeCAD's output and on the
pixels (the last's colours where the last is).
"""
import os

import pytest

from .test_gui_fit import (ARTIFACTS, COMMON, FREECAD, ROOT, XVFB_RUN, bad_lines, run_macro)

SAMPLE = os.path.join(ROOT, "resources", "samples", "foot_right.stl")

pytestmark = pytest.mark.skipif(
    not (FREECAD and XVFB_RUN),
    reason="GUI tests need the `freecad` GUI and `xvfb-run` (apt-get install freecad xvfb xauth)")

ALL = ["Last_Scan", "Last_Import", "Last_Segment", "Last_Fit", "Last_Customize", "Last_Loft",
       "Last_ExportStep", "Last_Toolpath", "Last_Measure", "Last_Clearance"]

HELPERS = r'''
def art(name):
    return os.path.join(CONFIG["artifacts"], "gui_pipeline_" + name)

def active(names):
    import FreeCADGui
    return {n: bool(FreeCADGui.Command.get(n).isActive()) if hasattr(FreeCADGui, "Command")
            and hasattr(FreeCADGui.Command, "get") else None for n in names}

def ok_button():
    import FreeCADGui
    from PySide import QtGui
    mw = FreeCADGui.getMainWindow()
    for box in mw.findChildren(QtGui.QDialogButtonBox):
        b = box.button(QtGui.QDialogButtonBox.Ok)
        if b is not None and b.isVisible():
            return b
    return None

def cancel_button():
    import FreeCADGui
    from PySide import QtGui
    mw = FreeCADGui.getMainWindow()
    for box in mw.findChildren(QtGui.QDialogButtonBox):
        b = box.button(QtGui.QDialogButtonBox.Cancel)
        if b is not None and b.isVisible():
            return b
    return None

def proxies(doc):
    return {o.Name: type(o.Proxy).__name__ for o in doc.Objects if getattr(o, "Proxy", None) is not None}

def of(doc, cls):
    return [o for o in doc.Objects if type(getattr(o, "Proxy", None)).__name__ == cls]

def shot(view, name, zoom=1.25):
    import FreeCADGui
    FreeCADGui.Selection.clearSelection()      # selected objects are drawn green
    frame(view, zoom)
    view.saveImage(art(name + ".png"), 800, 600, "White")

BOXES = []
PAUSE = []

def close_boxes():
    """Message boxes would wait for a click forever: note their text and close them."""
    from PySide import QtGui, QtCore
    box = QtGui.QApplication.activeModalWidget()
    if box is not None and not PAUSE:
        BOXES.append(box.text() if hasattr(box, "text") else type(box).__name__)
        box.done(0)
    QtCore.QTimer.singleShot(200, close_boxes)

def grab(widget, name):
    pump()
    widget.grab().save(art(name + ".png"))
'''

MACRO = COMMON + HELPERS + r'''
try:
    import FreeCAD, FreeCADGui, Part
    from PySide import QtGui, QtCore
    t = time.time()
    close_boxes()
    FreeCADGui.activateWorkbench("LastWorkbench")
    from LastWorkbench.gui import commands, command_pipeline, command_scan
    mw = FreeCADGui.getMainWindow()
    result["commands"] = list(commands.COMMANDS)
    registered = FreeCADGui.listCommands()
    result["missing"] = [c for c in commands.COMMANDS if c not in registered]
    infos = {c: FreeCADGui.Command.get(c).getInfo() for c in commands.COMMANDS} \
        if hasattr(FreeCADGui, "Command") and hasattr(FreeCADGui.Command, "get") else {}
    result["pixmaps"] = {c: i.get("pixmap") for c, i in infos.items()}
    result["tooltips"] = {c: i.get("toolTip") for c, i in infos.items()}
    toolbar = mw.findChild(QtGui.QToolBar, "Last")
    result["toolbar"] = [a.text() for a in toolbar.actions()] if toolbar else None
    if toolbar is not None:
        grab(toolbar, "toolbar")
    # every command's icon at 64 px on one sheet, to look at
    sheet = QtGui.QPixmap(80 * len(commands.COMMANDS), 80)
    sheet.fill(QtGui.QColor("white"))
    painter = QtGui.QPainter(sheet)
    for i, c in enumerate(commands.COMMANDS):
        if infos:
            painter.drawPixmap(8 + 80 * i, 8, QtGui.QIcon(infos[c]["pixmap"]).pixmap(64, 64))
    painter.end()
    sheet.save(art("icons.png"))
    menus = [m for m in mw.findChildren(QtGui.QMenu) if m.title().replace("&", "") == "Last"]
    result["menu"] = [a.text() for a in menus[0].actions()] if menus else None
    result["active_no_doc"] = active(commands.COMMANDS)
    result["scanner_installed"] = command_scan.scanner_session() is not None
    result["toolpath_installed"] = command_pipeline.toolpath_api() is not None

    # the preferences page: registered, builds, round-trips a value
    from LastWorkbench.gui import preferences
    page = preferences.PreferencesPage()
    page.loadSettings()
    kind, default, w = page.widgets["DefaultShoeType"]
    before = w.currentText()
    w.setCurrentIndex(w.findText("dress_oxford"))
    page.saveSettings()
    result["pref_saved"] = FreeCAD.ParamGet(commands.PREFS).GetString("DefaultShoeType")
    page2 = preferences.PreferencesPage()
    page2.loadSettings()
    result["pref_loaded"] = page2.widgets["DefaultShoeType"][2].currentText()
    page.widgets["DefaultShoeType"][2].setCurrentIndex(page.widgets["DefaultShoeType"][2].findText("running"))
    page.saveSettings()
    page.form.resize(460, 330)
    grab(page.form, "preferences")
    # the page in FreeCAD's own Preferences dialog (registered by the workbench)
    def look_at_preferences():
        dlg = QtGui.QApplication.activeModalWidget()
        if dlg is None:
            QtCore.QTimer.singleShot(100, look_at_preferences)
            return
        lists = dlg.findChildren(QtGui.QListWidget)
        items = [it for lw in lists for it in lw.findItems("Last", QtCore.Qt.MatchExactly)]
        result["pref_group_listed"] = bool(items)
        if items:
            items[0].listWidget().setCurrentItem(items[0])
        pump()
        result["pref_dialog_combos"] = [w.currentText() for w in dlg.findChildren(QtGui.QComboBox)
                                        if w.isVisible()]
        dlg.resize(900, 560)
        pump()
        dlg.grab().save(art("preferences_dialog.png"))
        dlg.reject()
    PAUSE.append(1)
    QtCore.QTimer.singleShot(100, look_at_preferences)
    FreeCADGui.runCommand("Std_DlgPreferences")
    pump()
    PAUSE.clear()
    t = lap("activate", t)

    doc = FreeCAD.newDocument("GuiPipeline")
    scan = commands.import_file(CONFIG["sample"], doc)
    pump()
    result["active_scan"] = active(commands.COMMANDS)

    # Scan (simulated), when the scanner module is installed: a coarse scan, then a cancel
    if result["scanner_installed"]:
        FreeCADGui.runCommand("Last_Scan")
        pump()
        result["scan_panel"] = bool(FreeCADGui.Control.activeDialog())
        panels = [w for w in mw.findChildren(QtGui.QWidget) if w.windowTitle() == "Scan foot"]
        spins = [w for w in mw.findChildren(QtGui.QDoubleSpinBox) if w.isVisible() and w.suffix() == " mm"]
        if spins:
            spins[0].setValue(20.0)          # the coarsest the config allows: 14 sections
        if panels:
            grab(panels[0], "scan_panel")
        seen = []
        bars = [w for w in mw.findChildren(QtGui.QProgressBar) if w.isVisible()]
        if bars:
            bars[0].valueChanged.connect(lambda v: seen.append(v))
        b = ok_button()
        if b is not None:
            b.click()
        pump()
        clouds = [o for o in doc.Objects if o.TypeId == "Points::Feature"]
        result["scan_progress"] = seen
        result["scan_points"] = clouds[-1].Points.CountPoints if clouds else 0
        result["scan_bbox"] = [clouds[-1].Points.BoundBox.XLength, clouds[-1].Points.BoundBox.YLength,
                               clouds[-1].Points.BoundBox.ZLength] if clouds else None
        result["scan_panel_closed"] = not FreeCADGui.Control.activeDialog()
        result["active_cloud"] = active(["Last_Fit", "Last_Customize"])
        for c in clouds:
            doc.removeObject(c.Name)
        n_before = len(doc.Objects)
        FreeCADGui.runCommand("Last_Scan")
        pump()
        QtCore.QTimer.singleShot(0, lambda: cancel_button().click())
        b = ok_button()
        if b is not None:
            b.click()
        pump()
        result["scan_cancel_added"] = len(doc.Objects) - n_before
        result["scan_cancel_closed"] = not FreeCADGui.Control.activeDialog()
        FreeCAD.Console.PrintWarning(MARK + "\n")
    t = lap("scan", t)

    # Segment and Fit, as a user runs them
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(scan)
    FreeCADGui.runCommand("Last_Segment")
    pump()
    FreeCADGui.runCommand("Last_Fit")
    pump()
    spins = [w for w in mw.findChildren(QtGui.QDoubleSpinBox) if w.isVisible() and w.suffix() == " mm"]
    if len(spins) >= 2:
        spins[1].setValue(4.0)
    b = ok_button()
    if b is not None:
        b.click()
    pump()
    result["after_fit"] = sorted(proxies(doc).values())
    t = lap("segment+fit", t)

    # Customize: the panel, a cancel (between stages), then a run
    FreeCADGui.runCommand("Last_Customize")
    pump()
    from LastWorkbench.gui.task_customize import TaskCustomize
    dialog = FreeCADGui.Control.activeDialog()
    result["customize_panel"] = bool(dialog)
    combos = [w for w in mw.findChildren(QtGui.QComboBox) if w.isVisible()]
    result["customize_combos"] = [[w.itemText(i) for i in range(min(w.count(), 4))] for w in combos]
    panels = [w for w in mw.findChildren(QtGui.QWidget) if w.windowTitle() == "Customize last"]
    if panels:
        grab(panels[0], "customize_panel")
    n_before = len(doc.Objects)
    QtCore.QTimer.singleShot(0, lambda: cancel_button().click())
    b = ok_button()
    t0 = time.time()
    if b is not None:
        b.click()
    pump()
    result["cancel_s"] = round(time.time() - t0, 2)
    result["cancel_objects_added"] = len(doc.Objects) - n_before
    result["cancel_panel_closed"] = not FreeCADGui.Control.activeDialog()
    FreeCAD.Console.PrintWarning(MARK + "\n")
    t = lap("customize cancelled", t)

    FreeCADGui.runCommand("Last_Customize")
    pump()
    progress_seen = []
    bars = [w for w in mw.findChildren(QtGui.QProgressBar) if w.isVisible()]
    if bars:
        bars[0].valueChanged.connect(lambda v: progress_seen.append(v))
    b = ok_button()
    if b is not None:
        b.click()
    pump()
    result["customize_progress"] = progress_seen
    result["customize_panel_closed"] = not FreeCADGui.Control.activeDialog()
    customs, stds = of(doc, "CustomLastFeature"), of(doc, "StandardLastFeature")
    result["customs"] = len(customs)
    result["stds"] = len(stds)
    if customs:
        c = customs[-1]
        result["custom_valid"] = "Invalid" not in c.State
        result["custom_links"] = [getattr(c, k).Name if getattr(c, k) is not None else None
                                  for k in ("Foot", "Base", "Fit", "Segmentation")]
        result["custom_edges"] = len(c.Shape.Edges)
        result["chosen"] = stds[-1].ChosenLast if stds else None
        result["min_clearance"] = c.MinClearance
        result["vp"] = {o.Name: type(o.ViewObject.Proxy).__name__ for o in doc.Objects
                        if o.ViewObject is not None and getattr(o.ViewObject, "Proxy", None) is not None}
        result["icons"] = {o.Name: o.ViewObject.Proxy.getIcon() for o in doc.Objects
                           if o.ViewObject is not None and hasattr(getattr(o.ViewObject, "Proxy", None), "getIcon")}
    result["active_custom"] = active(commands.COMMANDS)
    view = FreeCADGui.getDocument(doc.Name).ActiveView
    for o in doc.Objects:
        if type(getattr(o, "Proxy", None)).__name__ in ("SegmentationFeature", "FitFeature"):
            o.ViewObject.Visibility = False
    scan.ViewObject.Transparency = 75        # the lasts are inside the scan: let them show
    shot(view, "customize")
    scan.ViewObject.Transparency = 0
    t = lap("customize", t)

    # Loft, ExportStep, Toolpath
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.runCommand("Last_Loft")
    pump()
    solids = of(doc, "LastSolidFeature")
    result["solids"] = len(solids)
    if solids:
        s = solids[-1]
        result["solid"] = {"valid": s.Shape.isValid(), "type": s.Shape.ShapeType,
                           "volume": s.Shape.Volume, "base": s.Base.Name}
    scan.ViewObject.Visibility = False
    for o in stds:
        o.ViewObject.Visibility = False
    shot(view, "loft")
    scan.ViewObject.Visibility = True
    result["active_solid"] = active(commands.COMMANDS)
    step = art("last.step")
    if os.path.exists(step):
        os.remove(step)
    real_save = QtGui.QFileDialog.getSaveFileName
    QtGui.QFileDialog.getSaveFileName = staticmethod(lambda *a, **k: (step, ""))
    try:
        FreeCADGui.runCommand("Last_ExportStep")
        pump()
    finally:
        QtGui.QFileDialog.getSaveFileName = real_save
    if os.path.exists(step):
        again = Part.read(step)
        result["step"] = {"valid": again.isValid(), "volume": again.Volume, "solids": len(again.Solids),
                          "zlength": again.BoundBox.ZLength}
    if result["toolpath_installed"]:
        # a coarse toolpath (seconds, not a minute): 12 mm cutter, 2 mm scallop, no roughing
        p = FreeCAD.ParamGet(commands.PREFS)
        p.SetFloat("ToolDiameter", 12.0); p.SetFloat("ToolpathScallop", 2.0)
        p.SetFloat("ToolpathMeshTolerance", 1.0); p.SetString("ToolpathRoughing", "no")
        try:
            FreeCADGui.runCommand("Last_Toolpath")
            pump()
        finally:
            for k in ("ToolDiameter", "ToolpathScallop", "ToolpathMeshTolerance"):
                p.RemFloat(k)
            p.RemString("ToolpathRoughing")
        paths = [o for o in doc.Objects if o.isDerivedFrom("Path::Feature")]
        result["toolpaths"] = [o.Name for o in paths]
        if paths:
            tp = paths[-1]
            result["toolpath_lines"] = len(tp.Path.Commands)
            result["toolpath_last"] = tp.Last.Name if tp.Last is not None else None
            result["toolpath_frame"] = tp.PathFrame
            # the Path on the last: the solid and the path alone in the picture
            shown = [o for o in doc.Objects if o.ViewObject is not None and o.ViewObject.Visibility]
            for o in shown:
                o.ViewObject.Visibility = o is tp or o is tp.Last
            tp.ViewObject.Visibility = tp.Last.ViewObject.Visibility = True
            pump()
            for name, o in (("toolpath_vbox", tp), ("last_vbox", tp.Last)):
                vo = o.ViewObject
                if hasattr(vo, "getBoundingBox"):      # the 3D view's box, Placement applied
                    bb = vo.getBoundingBox()
                    result[name] = [bb.XMin, bb.YMin, bb.ZMin, bb.XMax, bb.YMax, bb.ZMax]
            result["toolpath_bbox_local"] = [tp.Path.BoundBox.XMin, tp.Path.BoundBox.YMin,
                                             tp.Path.BoundBox.ZMin, tp.Path.BoundBox.XMax,
                                             tp.Path.BoundBox.YMax, tp.Path.BoundBox.ZMax]
            result["toolpath_placement"] = list(tp.Placement.toMatrix().A)
            result["last_bbox"] = [tp.Last.Shape.BoundBox.XMin, tp.Last.Shape.BoundBox.YMin,
                                   tp.Last.Shape.BoundBox.ZMin, tp.Last.Shape.BoundBox.XMax,
                                   tp.Last.Shape.BoundBox.YMax, tp.Last.Shape.BoundBox.ZMax]
            shot(view, "toolpath")
            tp.ViewObject.Visibility = False
            pump()
            # the same camera without the path: what differs is the path
            view.saveImage(art("toolpath_last_alone.png"), 800, 600, "White")
            for o in shown:
                o.ViewObject.Visibility = True
            tp.ViewObject.Visibility = False           # the next pictures are of the last
    t = lap("loft+step+toolpath", t)

    # Measure: foot, allowance, target, standard and custom last side by side
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(scan)
    FreeCADGui.runCommand("Last_Measure")
    pump()
    sheets = doc.findObjects("Spreadsheet::Sheet")
    if sheets:
        sh = sheets[-1]
        result["sheet_header"] = [sh.getContents(c + "1") for c in "ABCDEFG"]
        rows = {}
        for r in range(2, 40):
            label = sh.getContents("A" + str(r))
            if not label:
                break
            rows[label] = [sh.getContents(c + str(r)) for c in "BCDEFG"]
        result["sheet_rows"] = rows
    t = lap("measure", t)

    # Clearance: the map with its legend
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.runCommand("Last_Clearance")
    pump()
    maps = [o for o in doc.Objects if type(getattr(o, "Proxy", None)).__name__ == "ClearanceMapFeature"]
    result["maps"] = len(maps)
    if maps:
        m = maps[-1]
        from LastWorkbench.gui import view_providers
        result["map"] = {"points": m.Mesh.CountPoints, "colors": len(m.VertexColors),
                         "min": m.MinClearance, "max": m.MaxClearance, "mean": m.MeanClearance,
                         "mode": m.ViewObject.DisplayMode,
                         "legend": view_providers.legend_texts(m.ViewObject)}
        scan.ViewObject.Visibility = False
        shot(view, "clearance")
        # a property change recolours: High 10 -> 20 mm makes more of the last green
        m.High = 20.0
        doc.recompute()
        pump()
        result["map_high_legend"] = view_providers.legend_texts(m.ViewObject)
        result["touched_after"] = [o.Name for o in doc.Objects if "Touched" in o.State]
        scan.ViewObject.Visibility = True
    t = lap("clearance", t)

    doc.saveAs(CONFIG["fcstd"])
    result["saved"] = os.path.isfile(CONFIG["fcstd"])
    result["names"] = proxies(doc)
    result["boxes"] = BOXES
    lap("save", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''

REOPEN = COMMON + HELPERS + r'''
try:
    import FreeCAD, FreeCADGui
    t = time.time()
    doc = FreeCAD.openDocument(CONFIG["fcstd"])
    pump()
    t = lap("open", t)
    result["names"] = proxies(doc)
    result["vp"] = {o.Name: type(o.ViewObject.Proxy).__name__ for o in doc.Objects
                    if o.ViewObject is not None and getattr(o.ViewObject, "Proxy", None) is not None}
    result["invalid"] = [o.Name for o in doc.Objects if "Invalid" in o.State]
    result["touched"] = [o.Name for o in doc.Objects if "Touched" in o.State]
    maps = of(doc, "ClearanceMapFeature")
    from LastWorkbench.gui import view_providers
    if maps:
        result["legend"] = view_providers.legend_texts(maps[-1].ViewObject)
        result["map_mode"] = maps[-1].ViewObject.DisplayMode
        result["map_visible"] = bool(maps[-1].ViewObject.Visibility)
    doc.recompute()
    result["touched_after_recompute"] = [o.Name for o in doc.Objects if "Touched" in o.State]
    view = FreeCADGui.getDocument(doc.Name).ActiveView
    # the picture is of the reopened map alone (the Path lies on the last: it would
    # cover the colours)
    for o in doc.Objects:
        if o.ViewObject is not None and maps and o is not maps[-1]:
            o.ViewObject.Visibility = False
    pump()
    shot(view, "reopen")
    lap("screenshot", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''


def colours(path):
    """Pixel counts of the colour families of the pipeline's screenshots."""
    import cv2
    import numpy as np
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a readable image"
    b, g, r = (img[..., i].astype(int) for i in range(3))
    h, w = img.shape[:2]
    mid = (slice(h // 4, 3 * h // 4), slice(w // 6, 5 * w // 6))      # where the last is
    fam = {
        "non_white": (img.min(axis=2) < 235),
        "blue": (b > 150) & (b - r > 80) & (b - g > 40),
        "beech": (r > 120) & (r - b > 50) & (r - g > 15) & (g - b > 20),
        "red": (r > 150) & (r - g > 90) & (r - b > 90),
        "yellow": (r > 180) & (g > 150) & (b < 110) & (abs(r - g) < 70),
        "green": (g > 110) & (g - r > 50) & (g - b > 30),
    }
    return {k: int(v.sum()) for k, v in fam.items()}, {k: int(v[mid].sum()) for k, v in fam.items()}, img


@pytest.fixture(scope="module")
def gui_pipeline(tmp_path_factory):
    if not os.path.isfile(SAMPLE):
        pytest.fail(f"sample scan {SAMPLE} is missing")
    os.makedirs(ARTIFACTS, exist_ok=True)
    for f in os.listdir(ARTIFACTS):
        if f.startswith("gui_pipeline"):
            os.remove(os.path.join(ARTIFACTS, f))
    tmp = str(tmp_path_factory.mktemp("gui_pipeline"))
    config = {"sample": SAMPLE, "artifacts": ARTIFACTS,
              "fcstd": os.path.join(ARTIFACTS, "gui_pipeline.FCStd")}
    result, output, seconds = run_macro(MACRO, "gui_pipeline", config, tmp)
    print(f"\nGUI pipeline macro: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    return result, output, config, tmp


def test_gui_commands_menu_toolbar_tooltips(gui_pipeline):
    result, output, _, _ = gui_pipeline
    assert not result["errors"], "\n".join(result["errors"])
    assert result["commands"] == ALL and result["missing"] == []
    assert result["toolbar"] is not None and len(result["toolbar"]) == len(ALL)
    assert result["menu"] is not None and len(result["menu"]) >= len(ALL)
    for name in ALL:
        if result["pixmaps"]:
            assert result["pixmaps"][name].endswith(name + ".svg") and os.path.isfile(result["pixmaps"][name])
            assert len(result["tooltips"][name]) > 60, f"{name}: the tooltip says too little"
    # IsActive only when the input exists
    no_doc, scan, custom, solid = (result[k] for k in ("active_no_doc", "active_scan",
                                                        "active_custom", "active_solid"))
    assert no_doc["Last_Import"] and not any(no_doc[c] for c in ALL[2:])
    assert no_doc["Last_Scan"] == result["scanner_installed"]
    assert all(scan[c] for c in ("Last_Segment", "Last_Fit", "Last_Customize", "Last_Measure"))
    assert not any(scan[c] for c in ("Last_Loft", "Last_ExportStep", "Last_Toolpath", "Last_Clearance"))
    assert custom["Last_Loft"] and custom["Last_Clearance"] and not custom["Last_ExportStep"]
    assert solid["Last_ExportStep"]
    assert solid["Last_Toolpath"] == result["toolpath_installed"]
    if not result["toolpath_installed"]:
        assert "not available yet" in result["tooltips"]["Last_Toolpath"].lower()
    if not result["scanner_installed"]:
        assert "not available yet" in result["tooltips"]["Last_Scan"].lower()
    if result["scanner_installed"]:
        assert result["scan_panel"] and result["scan_panel_closed"]
        assert result["scan_points"] > 1000, "the simulated scan gave no cloud"
        assert 200 < max(result["scan_bbox"]) < 320, result["scan_bbox"]
        assert result["scan_progress"] and max(result["scan_progress"]) == 100
        assert result["active_cloud"]["Last_Fit"]
        assert result["scan_cancel_added"] == 0 and result["scan_cancel_closed"]
    assert result["boxes"] == [], f"message boxes came up: {result['boxes']}"
    # the preferences page round-trips
    assert result["pref_saved"] == "dress_oxford" and result["pref_loaded"] == "dress_oxford"
    assert result["pref_group_listed"], "the Last page is not in Edit > Preferences"
    assert "running" in result["pref_dialog_combos"]
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)


def test_gui_customize_cancel_then_run(gui_pipeline):
    result = gui_pipeline[0]
    assert not result["errors"], "\n".join(result["errors"])
    assert result["after_fit"] == ["FitFeature", "SegmentationFeature"]
    assert result["customize_panel"]
    assert any("running" in c for c in result["customize_combos"])
    assert any("auto" in c for c in result["customize_combos"])
    # cancelled at its first progress step: nothing added, panel closed, quickly
    assert result["cancel_objects_added"] == 0 and result["cancel_panel_closed"]
    assert result["cancel_s"] < 5.0
    # the run: one StandardLast and one CustomLast linked to the foot, its Fit and planes
    assert result["customs"] == 1 and result["stds"] == 1 and result["custom_valid"]
    foot, base, fit, seg = result["custom_links"]
    assert foot == "FootScan" and base.startswith("StandardLast") and fit.startswith("Fit")
    assert seg.startswith("Segmentation")
    assert result["chosen"] == "running 265M" and result["custom_edges"] > 50
    assert result["customize_progress"] and max(result["customize_progress"]) >= 6
    assert result["customize_panel_closed"]
    assert {"ViewProviderStandardLast", "ViewProviderCustomLast", "ViewProviderFit",
            "ViewProviderSegmentation"} <= set(result["vp"].values())
    assert all(os.path.isfile(p) for p in result["icons"].values())
    counts, middle, _ = colours(os.path.join(ARTIFACTS, "gui_pipeline_customize.png"))
    assert counts["non_white"] > 0.08 * 800 * 600
    assert middle["blue"] > 3000, f"the custom last's blue rings are not in the middle: {middle}"


def test_gui_loft_step_measure(gui_pipeline):
    result = gui_pipeline[0]
    assert not result["errors"], "\n".join(result["errors"])
    assert result["solids"] == 1
    s = result["solid"]
    assert s["valid"] and s["type"] == "Solid" and 5e5 < s["volume"] < 2e6
    st = result["step"]
    assert st["valid"] and st["solids"] == 1
    assert st["volume"] == pytest.approx(s["volume"], rel=1e-3)
    assert 250 < st["zlength"] < 320          # in the last's own frame: heel to toe along Z
    if result["toolpath_installed"]:
        assert result["toolpaths"] and result["toolpath_lines"] > 100
        assert result["toolpath_last"] == "LastSolid"
        assert result["toolpath_frame"] == "part"
        path_on_the_last(result)
    counts, middle, _ = colours(os.path.join(ARTIFACTS, "gui_pipeline_loft.png"))
    assert middle["beech"] > 20000, f"the beech-coloured last is not in the middle: {middle}"
    header = result["sheet_header"]
    assert header[:7] == ["Measurement (mm)", "Foot", "Allowance", "Target", "Standard last",
                          "Custom last", "Custom - target"]
    ball = [float(v) for v in result["sheet_rows"]["Ball (joint) girth"]]
    foot, allowance, target, std, custom, dev = ball
    assert target == pytest.approx(foot + allowance, abs=0.15)
    assert dev == pytest.approx(custom - target, abs=0.15)
    assert abs(dev) < 1.5 and 200 < std < 320


def path_on_the_last(result):
    """The Path is drawn on the last in the 3D view: in the screenshot the path's pixels
    (what differs from the same view without it) lie on the last's pixels, and cover much
    of it; the view providers' boxes (Placement applied) agree."""
    import cv2
    import numpy as np
    with_path = cv2.imread(os.path.join(ARTIFACTS, "gui_pipeline_toolpath.png")).astype(int)
    alone = cv2.imread(os.path.join(ARTIFACTS, "gui_pipeline_toolpath_last_alone.png")).astype(int)
    last = alone.min(axis=2) < 235                              # the solid on white
    path = np.abs(with_path - alone).max(axis=2) > 60
    assert last.sum() > 20000 and path.sum() > 5000, (int(last.sum()), int(path.sum()))
    near = cv2.dilate(last.astype(np.uint8), np.ones((31, 31), np.uint8)) > 0   # 15 px around
    off = float((path & ~near).sum()) / path.sum()
    covered = float((path & last).sum()) / last.sum()
    ys, xs = np.nonzero(last)
    py, px = np.nonzero(path)
    print(f"\nscreenshot: {path.sum()} path pixels, {100 * off:.1f} % of them off the last (beyond "
          f"15 px), {100 * covered:.0f} % of the last's pixels covered; last x {xs.min()}-{xs.max()} "
          f"y {ys.min()}-{ys.max()}, path x {px.min()}-{px.max()} y {py.min()}-{py.max()}")
    assert off < 0.05, f"{100 * off:.1f} % of the path is drawn off the last"
    assert covered > 0.06, f"the path's lines cover {100 * covered:.0f} % of the last"
    # from heel to toe and from top to bottom of the last, not one part of it
    span = max(xs.max() - xs.min(), ys.max() - ys.min())
    assert px.min() <= xs.min() + 0.05 * span and px.max() >= xs.max() - 0.05 * span
    assert py.min() <= ys.min() + 0.05 * span and py.max() >= ys.max() - 0.05 * span
    if "toolpath_vbox" in result and "last_vbox" in result:
        # (0.20's box of a placed Path is its local box's corners placed: loose where the
        # placement turns it, so this only says "around the last, not elsewhere"; the
        # exact boxes are checked in tests/document)
        tb, lb = np.array(result["toolpath_vbox"]), np.array(result["last_vbox"])
        out = np.r_[lb[:3] - tb[:3], tb[3:] - lb[3:]]
        print(f"3D view boxes: the path's out of the last's by {np.round(out, 2).tolist()} mm")
        assert np.all(out > -1.0) and np.all(out < 0.25 * np.linalg.norm(lb[3:] - lb[:3])), out


def test_gui_clearance_map_and_legend(gui_pipeline):
    result = gui_pipeline[0]
    assert not result["errors"], "\n".join(result["errors"])
    assert result["maps"] == 1
    m = result["map"]
    assert m["points"] == m["colors"] > 10000 and m["mode"] == "Clearance"
    assert m["min"] < m["mean"] < m["max"]
    assert m["legend"][0].startswith("-3.0 mm") and m["legend"][-2].startswith("+10.0 mm")
    assert "Foot-to-last room" in m["legend"]
    assert any(x.startswith("+20.0 mm") for x in result["map_high_legend"]), "High did not rescale the legend"
    assert result["touched_after"] == []
    counts, middle, img = colours(os.path.join(ARTIFACTS, "gui_pipeline_clearance.png"))
    # the map: several colours on the last, not one flat colour
    assert sum(1 for k in ("red", "yellow", "green", "blue") if middle[k] > 500) >= 3, middle
    # the legend's bar at the right edge: blue on top, red at the bottom
    import numpy as np
    col = img[:, int(800 * (1 + 0.89) / 2)].astype(int)
    b, g, r = col[:, 0], col[:, 1], col[:, 2]
    top, bottom = int(600 * (1 - 0.55) / 2) + 8, int(600 * (1 + 0.55) / 2) - 8
    assert b[top] > 150 and b[top] - r[top] > 60, f"legend top is not blue: {col[top]}"
    assert r[bottom] > 150 and r[bottom] - b[bottom] > 80, f"legend bottom is not red: {col[bottom]}"
    assert result["saved"]


def test_gui_reopen_pipeline(gui_pipeline):
    first, _, config, tmp = gui_pipeline
    assert first.get("saved"), "the pipeline test did not save a document"
    again = {"fcstd": config["fcstd"], "artifacts": ARTIFACTS}
    result, output, seconds = run_macro(REOPEN, "gui_pipeline_reopen", again, tmp)
    print(f"\nGUI pipeline reopen: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)
    assert not result["errors"], "\n".join(result["errors"])
    assert result["names"] == first["names"]
    assert set(result["vp"].values()) >= {"ViewProviderStandardLast", "ViewProviderCustomLast",
                                          "ViewProviderLastSolid", "ViewProviderClearanceMap"}
    assert result["invalid"] == [] and result["touched"] == [] and result["touched_after_recompute"] == []
    assert result["map_mode"] == "Clearance" and "Foot-to-last room" in result["legend"]
    counts, middle, _ = colours(os.path.join(ARTIFACTS, "gui_pipeline_reopen.png"))
    assert sum(1 for k in ("red", "yellow", "green", "blue") if middle[k] > 500) >= 3, middle
