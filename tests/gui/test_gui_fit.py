"""The workbench in a real FreeCAD window (xvfb): commands, Import + Fit, screenshot, reopen.

Each test runs a macro in a fresh `freecad` process under xvfb-run.  The macro catches
every exception into a JSON file and ends with os._exit(0) (closing the main window
would leave the process running); the tests assert on that JSON, on FreeCAD's output
and on the screenshots, which stay in tests/artifacts/ for a human to look at (with the
saved FCStd and FreeCAD's console output).  LASTWB_GUI_SAMPLE=path runs them on another scan.

The reopen test needs the workbench installed: Debian's FreeCAD refuses to restore
proxies from modules outside installed addons.  Each session gets a user data folder of
its own (FREECAD_USER_DATA) whose Mod links this checkout, so the GUI runs the code
under test whatever ~/.local/share/FreeCAD/Mod/LastWorkbench points at.
"""
import json
import os
import shutil
import signal
import subprocess
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SAMPLE = os.environ.get("LASTWB_GUI_SAMPLE") or os.path.join(ROOT, "resources", "samples", "foot_right.stl")
ARTIFACTS = os.path.join(ROOT, "tests", "artifacts")
TIMEOUT_S = 600        # a hang guard: the pipeline session takes ~70 s, 3-4x that on a loaded machine
FREECAD = shutil.which("freecad") or shutil.which("FreeCAD")
XVFB_RUN = shutil.which("xvfb-run")

pytestmark = pytest.mark.skipif(
    not (FREECAD and XVFB_RUN),
    reason="GUI tests need the `freecad` GUI and `xvfb-run` (apt-get install freecad xvfb xauth)")

# Console output that means something went wrong even if the macro itself succeeded.
BAD_OUTPUT = ("blocked import", "Traceback", "Exception", "failed to restore",
              "Recompute failed", "Cannot find", "not JSON serializable", "<class '")
MARK = "LASTWB-TEST: deliberate errors end here"

COMMON = r'''
import json, os, sys, time, traceback
CONFIG = json.loads(%(config)r)
MARK = "LASTWB-TEST: deliberate errors end here"
result = {"errors": [], "timings_s": {}}
T0 = time.time()

def lap(name, since):
    result["timings_s"][name] = round(time.time() - since, 2)
    return time.time()

def pump(n=5):
    from PySide import QtGui
    for _ in range(n):
        QtGui.QApplication.processEvents()

def report_view_text():
    try:
        import FreeCADGui
        from PySide import QtGui
        pump()
        view = FreeCADGui.getMainWindow().findChild(QtGui.QTextEdit, "Report view")
        return view.toPlainText() if view is not None else None
    except Exception:
        return "report view unreadable: " + traceback.format_exc()

def frame(view, zoom=1.25):
    """Isometric, fitted, then a little closer (fitAll leaves a wide margin)."""
    view.viewIsometric()
    view.fitAll()
    cam = view.getCameraNode()
    if hasattr(cam, "height"):          # orthographic, FreeCAD's default
        cam.height.setValue(cam.height.getValue() / zoom)
    pump(20)

def finish():
    result["report_view"] = report_view_text()
    try:
        import LastWorkbench
        result["package"] = os.path.realpath(LastWorkbench.__file__)
    except Exception:
        result["package"] = None
    result["timings_s"]["macro"] = round(time.time() - T0, 2)
    tmp = CONFIG["json"] + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1, default=str)
    os.replace(tmp, CONFIG["json"])
    sys.stdout.flush(); sys.stderr.flush()
    os._exit(0)
'''

FIT_MACRO = COMMON + r'''
try:
    import FreeCAD, FreeCADGui
    from PySide import QtGui
    t = time.time()
    FreeCADGui.activateWorkbench("LastWorkbench")
    wb = FreeCADGui.activeWorkbench()
    result["workbench"] = wb.MenuText
    result["workbench_icon"] = wb.Icon
    from LastWorkbench.gui import commands
    from LastWorkbench.gui.commands import COMMANDS, import_file, run_fit
    registered = FreeCADGui.listCommands()
    result["commands"] = COMMANDS
    result["commands_missing"] = [c for c in COMMANDS if c not in registered]
    result["pixmaps_missing"] = [
        c for c in COMMANDS
        if not os.path.isfile(FreeCADGui.Command.get(c).getInfo()["pixmap"])] \
        if hasattr(FreeCADGui, "Command") and hasattr(FreeCADGui.Command, "get") else []
    mw = FreeCADGui.getMainWindow()
    toolbar = mw.findChild(QtGui.QToolBar, "Last")
    result["toolbar_actions"] = [a.text() for a in toolbar.actions()] if toolbar else None
    result["fit_active_without_doc"] = bool(commands.FitCommand().IsActive())
    t = lap("activate", t)

    # Last_Import as a user runs it, with the file dialog answered by the test: without a
    # document it makes one; a bad file gives a one-line message box (closed by a timer)
    from PySide import QtCore
    answers, boxes = [CONFIG["sample"], CONFIG["sample"] + ".missing.stl"], []
    real_dialog = QtGui.QFileDialog.getOpenFileName
    QtGui.QFileDialog.getOpenFileName = staticmethod(lambda *a, **k: (answers.pop(0), ""))
    def close_box():
        box = QtGui.QApplication.activeModalWidget()
        if box is not None:
            boxes.append(box.text() if hasattr(box, "text") else type(box).__name__)
            box.done(0)
        else:
            QtCore.QTimer.singleShot(100, close_box)
    try:
        FreeCADGui.runCommand("Last_Import")
        pump()
        imported = FreeCAD.ActiveDocument
        result["command_import_objects"] = [o.TypeId for o in imported.Objects] if imported else None
        QtCore.QTimer.singleShot(100, close_box)
        FreeCADGui.runCommand("Last_Import")
        pump()
        result["command_import_after_error"] = len(imported.Objects) if imported else None
        result["command_import_boxes"] = boxes
        if imported is not None:
            FreeCAD.closeDocument(imported.Name)
    finally:
        QtGui.QFileDialog.getOpenFileName = real_dialog
    pump()
    FreeCAD.Console.PrintWarning(MARK + "\n")   # the one deliberate error so far
    t = lap("import command", t)

    doc = FreeCAD.newDocument("GuiFit")
    scan = import_file(CONFIG["sample"], doc)
    result["scan_type"] = scan.TypeId
    result["fit_active_with_scan"] = bool(commands.FitCommand().IsActive())
    result["picked_source"] = commands.pick_source(doc).Name
    t = lap("import", t)

    # the task panel opens for a new fit and for editing, and closes again (no fitting)
    from LastWorkbench.gui.task_fit import TaskFit
    panel = TaskFit(doc, scan)
    result["panel_buttons_int"] = isinstance(panel.getStandardButtons(), int)
    result["panel_values"] = panel.values()
    FreeCADGui.Control.showDialog(panel)
    pump()
    result["panel_shown"] = bool(FreeCADGui.Control.activeDialog())
    panel.reject()
    pump()
    result["panel_closed"] = not FreeCADGui.Control.activeDialog()

    # the interactive path: Last_Fit opens the task panel, OK fits, Undo removes the Fit
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.runCommand("Last_Fit")
    pump()
    dialog = FreeCADGui.Control.activeDialog()
    result["command_panel_shown"] = bool(dialog)
    ok_buttons = [b.button(QtGui.QDialogButtonBox.Ok) for b in mw.findChildren(QtGui.QDialogButtonBox)]
    ok_buttons = [b for b in ok_buttons if b is not None and b.isVisible()]
    spins = [w for w in mw.findChildren(QtGui.QDoubleSpinBox) if w.isVisible() and w.suffix() == " mm"]
    result["command_panel_spins"] = len(spins)
    if dialog and ok_buttons and len(spins) >= 2:
        spins[1].setValue(10.0)                  # Spacing: a quick coarse fit
        ok_buttons[0].click()
        pump()
    fits = [o for o in doc.Objects if o.TypeId == "Part::FeaturePython"]
    result["command_fit_sections"] = len(fits[0].SectionZ) if fits else 0
    result["command_panel_closed"] = not FreeCADGui.Control.activeDialog()
    doc.undo()
    result["fits_after_undo"] = len([o for o in doc.Objects if o.TypeId == "Part::FeaturePython"])
    t = lap("task panel fit", t)

    # user errors come back as one-line LastWBError and leave the document as it was
    from LastWorkbench.core.errors import LastWBError
    n_objects = len(doc.Objects)
    try:
        import_file(os.path.join(os.path.dirname(CONFIG["json"]), "no_such_scan.stl"), doc)
        result["bad_import_error"] = None
    except LastWBError as exc:
        result["bad_import_error"] = str(exc)
    try:
        run_fit(doc, scan, Spacing=400.0)
        result["bad_fit_error"] = None
    except LastWBError as exc:
        result["bad_fit_error"] = str(exc)
    result["objects_after_errors"] = len(doc.Objects) - n_objects
    pump()
    FreeCAD.Console.PrintWarning(MARK + "\n")   # the test checks the output after this
    t = lap("error paths", t)

    fit = run_fit(doc, scan, **CONFIG["fit_params"])
    doc.recompute()
    t = lap("fit", t)
    result["fit_name"] = fit.Name
    result["fit_valid"] = bool(fit.isValid()) and "Invalid" not in fit.State
    result["fit_state"] = list(fit.State)
    result["sections"] = len(fit.SectionZ)
    result["edges"] = len(fit.Shape.Edges)
    result["periodic_edges"] = sum(1 for e in fit.Shape.Edges
                                   if e.Curve.TypeId == "Part::GeomBSplineCurve" and e.Curve.isPeriodic())
    result["max_deviation"] = fit.MaxDeviation.Value
    # how far the rings reach outside the scan's bounding box (the curves, not their poles)
    box = scan.Mesh.BoundBox
    lo, hi = (box.XMin, box.YMin, box.ZMin), (box.XMax, box.YMax, box.ZMax)
    worst = (0.0, None)
    for i, e in enumerate(fit.Shape.Edges):
        for p in e.discretize(200):
            out = max(max(lo[k] - p[k], p[k] - hi[k]) for k in range(3))
            if out > worst[0]:
                worst = (out, i)
    result["ring_overshoot_mm"] = round(worst[0], 2)
    result["ring_overshoot_z"] = fit.SectionZ[worst[1]] if worst[1] is not None else None
    result["undo_names"] = list(doc.UndoNames)
    vo = fit.ViewObject
    result["vp_class"] = type(vo.Proxy).__name__
    result["line_color"] = list(vo.LineColor)[:3]
    result["line_width"] = vo.LineWidth
    result["fit_visible"] = bool(vo.Visibility)
    result["scan_visible"] = bool(scan.ViewObject.Visibility)
    result["claimed"] = [o.Name for o in vo.claimChildren()]
    result["icon"] = vo.Proxy.getIcon()
    from LastWorkbench.gui import view_providers
    result["scan_offset"] = view_providers._offset_node(scan.ViewObject.RootNode) is not None

    gdoc = FreeCADGui.getDocument(doc.Name)
    gdoc.setEdit(fit.Name, 0)
    pump()
    result["edit_panel_shown"] = bool(FreeCADGui.Control.activeDialog())
    gdoc.resetEdit()
    pump()
    result["edit_panel_closed"] = not FreeCADGui.Control.activeDialog()

    view = gdoc.ActiveView
    frame(view)
    view.saveImage(CONFIG["png"], 800, 600, "White")
    t = lap("screenshot", t)

    vo.LineWidth = 3.0            # a user's own setting: the reopen test checks it survives
    doc.saveAs(CONFIG["fcstd"])
    result["saved"] = os.path.isfile(CONFIG["fcstd"])
    lap("save", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''

REOPEN_MACRO = COMMON + r'''
try:
    import FreeCAD, FreeCADGui
    t = time.time()
    doc = FreeCAD.openDocument(CONFIG["fcstd"])
    pump()
    t = lap("open", t)
    fit = doc.getObject(CONFIG["fit_name"])
    result["fit_found"] = fit is not None
    result["proxy_class"] = type(fit.Proxy).__name__ if fit is not None else None
    result["fit_valid"] = bool(fit.isValid()) and "Invalid" not in fit.State
    result["fit_touched"] = "Touched" in fit.State
    result["source"] = fit.Source.Name if fit.Source is not None else None
    result["edges"] = len(fit.Shape.Edges)
    result["sections"] = len(fit.SectionZ)
    vo = fit.ViewObject
    result["vp_class"] = type(vo.Proxy).__name__ if vo is not None and vo.Proxy is not None else None
    result["line_color"] = list(vo.LineColor)[:3]
    result["line_width"] = vo.LineWidth
    result["icon"] = vo.Proxy.getIcon() if result["vp_class"] else None
    result["scan_visible"] = bool(fit.Source.ViewObject.Visibility)
    from LastWorkbench.gui import view_providers
    result["scan_offset"] = view_providers._offset_node(fit.Source.ViewObject.RootNode) is not None
    doc.recompute()
    result["touched_after_recompute"] = [o.Name for o in doc.Objects if "Touched" in o.State]
    view = FreeCADGui.getDocument(doc.Name).ActiveView
    frame(view)
    view.saveImage(CONFIG["png"], 800, 600, "White")
    lap("screenshot", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''


def run_macro(template, name, config, tmp_dir):
    """Run a macro in `freecad` under xvfb; returns (result dict, console output, seconds)."""
    config = dict(config, json=os.path.join(tmp_dir, name + ".json"))
    macro = os.path.join(tmp_dir, name + ".FCMacro")
    with open(macro, "w") as f:
        f.write(template % {"config": json.dumps(config)})
    env = dict(os.environ, QTWEBENGINE_CHROMIUM_FLAGS="--no-sandbox",
               FREECAD_USER_DATA=user_data(tmp_dir))
    cmd = [XVFB_RUN, "-a", "-s", "-screen 0 1280x1024x24", FREECAD, macro]
    t0 = time.time()
    for attempt in (1, 2):
        rc, output = _run_killing_group(cmd, env, tmp_dir, name)
        # xvfb-run -a can race another xvfb-run for a display number: try once more
        if os.path.isfile(config["json"]) or "Xvfb failed to start" not in output:
            break
    seconds = time.time() - t0
    if not os.path.isfile(config["json"]):
        pytest.fail(f"{name}: the macro wrote no result (rc {rc})\n{output[-3000:]}")
    with open(config["json"]) as f:
        result = json.load(f)
    with open(os.path.join(ARTIFACTS, name + ".log"), "w") as f:
        f.write(output + "\n--- report view ---\n" + str(result.get("report_view")))
    package = result.get("package") or ""
    assert package.startswith(os.path.realpath(ROOT) + os.sep), \
        f"{name}: FreeCAD ran the workbench from {package}, not from this checkout"
    return result, output, seconds


def user_data(tmp_dir):
    """A user data folder of the session's own (FREECAD_USER_DATA, 0.20 and 1.x; never
    versioned) whose Mod/LastWorkbench links this checkout: the GUI loads the code under
    test, whatever the shared ~/.local/share/FreeCAD/Mod link points at, and reopened
    files may restore its proxies (an installed addon)."""
    data = os.path.join(tmp_dir, "userdata")
    mod = os.path.join(data, "Mod")
    os.makedirs(mod, exist_ok=True)
    link = os.path.join(mod, "LastWorkbench")
    if not os.path.islink(link):
        os.symlink(os.path.realpath(ROOT), link)
    return data


def _run_killing_group(cmd, env, cwd, name):
    """Run cmd in its own process group; on timeout kill all of it (Xvfb and FreeCAD too)."""
    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{name}: FreeCAD did not finish within {TIMEOUT_S} s\n"
                    f"{err.decode(errors='replace')[-3000:]}")
    # stderr last: FreeCAD's errors and warnings (and the test's marker) go there, in order
    return proc.returncode, out.decode(errors="replace") + err.decode(errors="replace")


def bad_lines(text):
    """Lines of FreeCAD's output that report a problem (after the macro's deliberate ones)."""
    text = (text or "").rpartition(MARK)[2] if MARK in (text or "") else (text or "")
    return [line for line in text.splitlines()
            if any(bad.lower() in line.lower() for bad in BAD_OUTPUT)]


def screenshot_stats(path):
    import cv2
    import numpy as np
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a readable image"
    b, g, r = (img[..., i].astype(int) for i in range(3))
    non_white = (img.min(axis=2) < 235).mean()
    blue = ((b > 150) & (b - r > 80) & (b - g > 40)).sum()
    return img.shape, float(non_white), int(blue)


@pytest.fixture(scope="module")
def gui_fit(tmp_path_factory):
    if not os.path.isfile(SAMPLE):      # a broken checkout, not a missing tool: fail
        pytest.fail(f"sample scan {SAMPLE} is missing (python -m LastWorkbench.core.synthetic_foot "
                    f"--out resources/samples writes it)")
    os.makedirs(ARTIFACTS, exist_ok=True)
    tmp = str(tmp_path_factory.mktemp("gui"))
    config = {"sample": SAMPLE, "png": os.path.join(ARTIFACTS, "gui_fit.png"),
              "fcstd": os.path.join(ARTIFACTS, "gui_fit.FCStd"),
              "fit_params": {"Spacing": 4.0, "Tolerance": 0.05}}
    for stale in (config["png"], config["fcstd"], os.path.join(ARTIFACTS, "gui_reopen.png")):
        if os.path.exists(stale):
            os.remove(stale)
    result, output, seconds = run_macro(FIT_MACRO, "gui_fit", config, tmp)
    print(f"\nGUI fit macro: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    return result, output, config, tmp


def test_gui_import_fit_screenshot(gui_fit):
    result, output, config, _ = gui_fit
    assert not result["errors"], "\n".join(result["errors"])
    assert result["workbench"] == "Last"
    assert result["workbench_icon"].endswith("LastWorkbench.svg") and os.path.isfile(result["workbench_icon"])
    assert result["commands_missing"] == [] and {"Last_Import", "Last_Fit"} <= set(result["commands"])
    assert result["pixmaps_missing"] == []
    assert result["toolbar_actions"] and len(result["toolbar_actions"]) >= len(result["commands"])
    assert result["fit_active_without_doc"] is False and result["fit_active_with_scan"] is True
    assert result["command_import_objects"] == ["Mesh::Feature"]
    assert result["command_import_after_error"] == 1
    assert len(result["command_import_boxes"]) == 1 and "file not found" in result["command_import_boxes"][0]
    assert result["scan_type"] == "Mesh::Feature" and result["picked_source"]
    assert result["panel_buttons_int"] and result["panel_shown"] and result["panel_closed"]
    assert result["edit_panel_shown"] and result["edit_panel_closed"]

    assert result["command_panel_shown"] and result["command_panel_spins"] >= 2
    assert 10 <= result["command_fit_sections"] < 50 and result["command_panel_closed"]
    assert result["fits_after_undo"] == 0
    assert "file not found" in result["bad_import_error"] and "\n" not in result["bad_import_error"]
    assert result["bad_fit_error"] and "\n" not in result["bad_fit_error"].strip()
    assert result["objects_after_errors"] == 0

    assert result["fit_valid"], result["fit_state"]
    assert result["sections"] >= 50 and result["edges"] == result["sections"]
    assert result["periodic_edges"] == result["edges"]
    assert 0 < result["max_deviation"] < 0.5     # sanity only: tests/core checks the tolerance
    assert "Fit sections" in result["undo_names"]
    assert result["vp_class"] == "ViewProviderFit" and result["icon"].endswith("Last_Fit.svg")
    assert result["line_width"] == 2.0 and result["line_color"][2] > 0.8 > result["line_color"][0] + 0.5
    assert result["claimed"] == [] and result["fit_visible"] and result["scan_visible"]
    assert result["scan_offset"], "the scan's faces are not pushed behind the rings"
    assert result["saved"]
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)

    shape, non_white, blue = screenshot_stats(config["png"])
    assert shape[:2] == (600, 800)
    assert non_white > 0.08, f"screenshot nearly blank: {non_white:.1%} non-white pixels"
    assert blue > 2000, f"too few blue section pixels in the screenshot: {blue}"


def test_gui_reopen_restores_fit(gui_fit):
    first, _, config, tmp = gui_fit
    assert first.get("saved"), "the fit test did not save a document"
    again = {"fcstd": config["fcstd"], "fit_name": first["fit_name"],
             "png": os.path.join(ARTIFACTS, "gui_reopen.png")}
    result, output, seconds = run_macro(REOPEN_MACRO, "gui_reopen", again, tmp)
    print(f"\nGUI reopen macro: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)
    assert not result["errors"], "\n".join(result["errors"])
    assert result["fit_found"] and result["proxy_class"] == "FitFeature"
    assert result["vp_class"] == "ViewProviderFit" and result["icon"].endswith("Last_Fit.svg")
    assert result["fit_valid"] and not result["fit_touched"]
    assert result["touched_after_recompute"] == []
    assert result["edges"] == first["edges"] and result["sections"] == first["sections"]
    assert result["source"] == first["picked_source"] and result["scan_visible"]
    assert result["scan_offset"], "after reopening, the scan's faces hide the rings again"
    assert result["line_width"] == 3.0, "the saved LineWidth was overwritten on reopen"
    assert result["line_color"] == pytest.approx(first["line_color"], abs=1e-3)
    _, non_white, blue = screenshot_stats(again["png"])
    assert non_white > 0.08 and blue > 2000


def test_gui_rings_stay_within_scan(gui_fit):
    """The rings hug the scan: none loops out of its bounding box (seen in the screenshot)."""
    result = gui_fit[0]
    assert not result["errors"], "\n".join(result["errors"])
    assert result["ring_overshoot_mm"] < 3.0, (
        f"a section ring reaches {result['ring_overshoot_mm']} mm outside the scan's bounding "
        f"box (section z={result['ring_overshoot_z']} mm in the canonical frame); see "
        f"tests/artifacts/gui_fit.png")
