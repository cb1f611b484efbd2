"""Segment and Measure in a real FreeCAD window (xvfb): planes, labels, sheet, reopen.

The same pattern as test_gui_fit.py (whose macro runner and helpers this uses): a macro
in a fresh `freecad` process under xvfb-run writes JSON; the tests assert on it, on
FreeCAD's output and on the screenshot left in tests/artifacts/gui_segment.png.

The reopen test needs the workbench installed (the checkout linked into FreeCAD's user
Mod folder, `make install-mod`): Debian's FreeCAD refuses to restore proxies from
modules outside installed addons.
"""
import os

import pytest

from .test_gui_fit import (ARTIFACTS, COMMON, FREECAD, ROOT, XVFB_RUN, bad_lines,
                           run_macro)

SAMPLE = os.path.join(ROOT, "resources", "samples", "foot_hallux_valgus_left.ply")

pytestmark = pytest.mark.skipif(
    not (FREECAD and XVFB_RUN),
    reason="GUI tests need the `freecad` GUI and `xvfb-run` (apt-get install freecad xvfb xauth)")

PLANES = ["I", "H", "G", "F", "E", "D", "C", "B", "A"]

# what the macros read off a Segmentation and its view provider
DESCRIBE = r'''
def describe_segmentation(seg):
    from LastWorkbench.gui import view_providers
    d = {"name": seg.Name, "type": seg.TypeId,
         "proxy_class": type(seg.Proxy).__name__ if seg.Proxy is not None else None,
         "valid": bool(seg.isValid()) and "Invalid" not in seg.State,
         "state": list(seg.State), "source": seg.Source.Name if seg.Source else None,
         "planes": list(seg.PlaneNames), "z": list(seg.PlaneZ), "side": seg.Side,
         "foot_length": seg.FootLength.Value, "faces": len(seg.Shape.Faces)}
    vo = seg.ViewObject
    d["vp_class"] = type(vo.Proxy).__name__ if vo is not None and vo.Proxy is not None else None
    if d["vp_class"]:
        d["icon"] = vo.Proxy.getIcon()
        d["claimed"] = [o.Name for o in vo.claimChildren()]
        d["shape_color"] = list(vo.ShapeColor)[:3]
        d["transparency"] = vo.Transparency
        d["labels"] = view_providers.label_strings(vo)
        d["label_positions"] = [list(p) for _, p in view_providers.plane_label_positions(seg)]
        node = view_providers._labels_node(vo.RootNode)
        d["labels_in_root"] = node is not None
        d["labels_switch"] = node.whichChild.getValue() if node is not None else None
        d["visible"] = bool(vo.Visibility)
    return d

def sheet_rows(sheet):
    """{label in column A: value in column B} of a measurement sheet."""
    rows = {}
    for row in range(1, 40):
        label = sheet.getContents("A" + str(row))
        if not label:
            break
        rows[label] = sheet.get("B" + str(row))
    return rows
'''

SEGMENT_MACRO = COMMON + DESCRIBE + r'''
def frame_planes(view, zoom=1.1):
    """Isometric, fitted, a little closer: the planes seen at a slant, their names on top."""
    view.viewIsometric()
    view.fitAll()
    cam = view.getCameraNode()
    if hasattr(cam, "height"):
        cam.height.setValue(cam.height.getValue() / zoom)
    pump(20)

try:
    import FreeCAD, FreeCADGui
    from PySide import QtGui
    t = time.time()
    FreeCADGui.activateWorkbench("LastWorkbench")
    from LastWorkbench.gui import commands
    from LastWorkbench.gui.commands import COMMANDS, import_file, run_measure, run_segment
    result["commands"] = COMMANDS
    registered = FreeCADGui.listCommands()
    result["commands_missing"] = [c for c in COMMANDS if c not in registered]
    result["pixmaps"] = {c: FreeCADGui.Command.get(c).getInfo()["pixmap"] for c in COMMANDS} \
        if hasattr(FreeCADGui, "Command") and hasattr(FreeCADGui.Command, "get") else {}
    toolbar = FreeCADGui.getMainWindow().findChild(QtGui.QToolBar, "Last")
    result["toolbar_actions"] = [a.text() for a in toolbar.actions()] if toolbar else None
    result["active_without_doc"] = [bool(commands.SegmentCommand().IsActive()),
                                    bool(commands.MeasureCommand().IsActive())]
    t = lap("activate", t)

    # Measure on a document with only a scan: it finds the planes first
    first = FreeCAD.newDocument("GuiMeasureOnly")
    scan0 = import_file(CONFIG["sample"], first)
    sheet0 = run_measure(first, scan0)
    result["auto_segmentations"] = len(commands.segmentations_of(first, scan0))
    result["auto_sheet_ball"] = sheet_rows(sheet0).get("Ball (joint) girth")
    first.undo()
    result["after_undo_objects"] = [o.TypeId for o in first.Objects]
    # a point cloud cannot be measured (no faces to cut girths from): one line, nothing left
    import Points
    cloud = first.addObject("Points::Feature", "Cloud")
    cloud.Points = Points.Points([tuple(p) for p in scan0.Mesh.Topology[0]])
    n_objects = len(first.Objects)
    from LastWorkbench.core.errors import LastWBError
    try:
        run_measure(first, cloud)
        result["cloud_error"] = None
    except LastWBError as exc:
        result["cloud_error"] = str(exc)
    result["cloud_objects_added"] = len(first.Objects) - n_objects
    FreeCAD.closeDocument(first.Name)
    t = lap("measure without planes", t)

    doc = FreeCAD.newDocument("GuiSegment")
    scan = import_file(CONFIG["sample"], doc)
    result["scan_name"] = scan.Name
    result["active_with_scan"] = [bool(commands.SegmentCommand().IsActive()),
                                  bool(commands.MeasureCommand().IsActive())]
    t = lap("import", t)

    # the commands as a user runs them: Segment on the selected scan, then Undo
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(scan)
    FreeCADGui.runCommand("Last_Segment")
    pump()
    result["command_segmentations"] = len(commands.segmentations_of(doc, scan))
    doc.undo()
    result["after_undo_segmentations"] = len(commands.segmentations_of(doc, scan))
    t = lap("segment command", t)

    seg = run_segment(doc, scan)
    t = lap("segment", t)
    # the Segmentation is not a scan: Fit/Segment/Measure still pick the foot
    result["picked_source"] = commands.pick_source(doc).Name
    sheet = run_measure(doc, scan)
    t = lap("measure", t)
    result["segmentations"] = len(commands.segmentations_of(doc, scan))
    result["sheet_rows"] = sheet_rows(sheet)
    result["sheet_label"] = sheet.Label
    result["undo_names"] = list(doc.UndoNames)

    # Last_Measure with the Segmentation selected: another sheet, no new planes
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(seg)
    n_sheets = len(doc.findObjects("Spreadsheet::Sheet"))
    FreeCADGui.runCommand("Last_Measure")
    pump()
    result["command_measure_sheets"] = len(doc.findObjects("Spreadsheet::Sheet")) - n_sheets
    result["command_measure_segmentations"] = len(commands.segmentations_of(doc, scan))
    doc.undo()
    result["after_undo_sheets"] = len(doc.findObjects("Spreadsheet::Sheet")) - n_sheets
    FreeCADGui.Selection.clearSelection()
    t = lap("measure command", t)

    result["seg"] = describe_segmentation(seg)
    # the labels follow the object's visibility
    seg.ViewObject.Visibility = False
    pump()
    from LastWorkbench.gui import view_providers
    result["labels_switch_hidden"] = view_providers._labels_node(seg.ViewObject.RootNode).whichChild.getValue()
    seg.ViewObject.Visibility = True
    pump()

    gdoc = FreeCADGui.getDocument(doc.Name)
    view = gdoc.ActiveView
    frame_planes(view)
    view.saveImage(CONFIG["png"], 800, 600, "White")
    t = lap("screenshot", t)

    seg.ViewObject.Transparency = 70   # a user's own setting: the reopen test checks it survives
    doc.saveAs(CONFIG["fcstd"])
    result["saved"] = os.path.isfile(CONFIG["fcstd"])
    result["seg_name"] = seg.Name
    result["sheet_name"] = sheet.Name
    lap("save", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''

REOPEN_MACRO = COMMON + DESCRIBE + r'''
try:
    import FreeCAD, FreeCADGui
    t = time.time()
    doc = FreeCAD.openDocument(CONFIG["fcstd"])
    pump()
    t = lap("open", t)
    seg = doc.getObject(CONFIG["seg_name"])
    result["seg_found"] = seg is not None
    result["seg"] = describe_segmentation(seg)
    result["seg_touched"] = "Touched" in seg.State
    sheet = doc.getObject(CONFIG["sheet_name"])
    result["sheet_ball"] = sheet_rows(sheet).get("Ball (joint) girth") if sheet is not None else None
    doc.recompute()
    result["touched_after_recompute"] = [o.Name for o in doc.Objects if "Touched" in o.State]
    view = FreeCADGui.getDocument(doc.Name).ActiveView
    view.viewIsometric()
    view.fitAll()
    pump(20)
    view.saveImage(CONFIG["png"], 800, 600, "White")
    lap("screenshot", t)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''


def plane_pixels(path):
    """(fraction of non-white pixels, orange plane/label pixels) of a screenshot."""
    import cv2
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a readable image"
    b, g, r = (img[..., i].astype(int) for i in range(3))
    non_white = float((img.min(axis=2) < 235).mean())
    # warm: red well above blue, green in between (the grey scan and white have r = g = b)
    orange = int(((r - b > 45) & (r - g > 15) & (g - b > 10)).sum())
    return img.shape, non_white, orange


@pytest.fixture(scope="module")
def gui_segment(tmp_path_factory):
    if not os.path.isfile(SAMPLE):
        pytest.fail(f"sample scan {SAMPLE} is missing (python -m LastWorkbench.core.synthetic_foot "
                    f"--out resources/samples writes it)")
    os.makedirs(ARTIFACTS, exist_ok=True)
    tmp = str(tmp_path_factory.mktemp("gui_segment"))
    config = {"sample": SAMPLE, "png": os.path.join(ARTIFACTS, "gui_segment.png"),
              "fcstd": os.path.join(ARTIFACTS, "gui_segment.FCStd")}
    for stale in (config["png"], config["fcstd"], os.path.join(ARTIFACTS, "gui_segment_reopen.png")):
        if os.path.exists(stale):
            os.remove(stale)
    result, output, seconds = run_macro(SEGMENT_MACRO, "gui_segment", config, tmp)
    print(f"\nGUI segment/measure macro: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    return result, output, config, tmp


def test_gui_segment_measure(gui_segment):
    result, output, config, _ = gui_segment
    assert not result["errors"], "\n".join(result["errors"])
    cmds = result["commands"]
    assert {"Last_Import", "Last_Fit", "Last_Segment", "Last_Measure"} <= set(cmds)
    assert result["commands_missing"] == []
    for name in ("Last_Segment", "Last_Measure"):
        if result["pixmaps"]:
            assert result["pixmaps"][name].endswith(name + ".svg") and os.path.isfile(result["pixmaps"][name])
    assert result["toolbar_actions"] and len(result["toolbar_actions"]) >= len(cmds)
    assert result["active_without_doc"] == [False, False]
    assert result["active_with_scan"] == [True, True]

    assert result["auto_segmentations"] == 1, "Measure on a bare scan did not add its planes"
    assert 200 < float(result["auto_sheet_ball"]) < 320
    assert result["after_undo_objects"] == ["Mesh::Feature"], "Measure is not one undo step"
    assert result["cloud_error"] and "point cloud" in result["cloud_error"]
    assert "\n" not in result["cloud_error"] and result["cloud_objects_added"] == 0
    assert result["command_segmentations"] == 1 and result["after_undo_segmentations"] == 0
    assert result["picked_source"] == result["scan_name"]
    assert result["segmentations"] == 1, "Measure made a second Segmentation"
    assert {"Segment foot", "Measure foot"} <= set(result["undo_names"])
    assert result["command_measure_sheets"] == 1 and result["command_measure_segmentations"] == 1
    assert result["after_undo_sheets"] == 0

    seg = result["seg"]
    assert seg["valid"], seg["state"]
    assert seg["proxy_class"] == "SegmentationFeature" and seg["source"] == result["scan_name"]
    assert seg["planes"] == PLANES and seg["faces"] == 9
    assert all(a < b for a, b in zip(seg["z"], seg["z"][1:])), seg["z"]
    assert seg["side"] == "left" and 255 < seg["foot_length"] < 275
    assert seg["vp_class"] == "ViewProviderSegmentation" and seg["icon"].endswith("Last_Segment.svg")
    assert seg["claimed"] == [] and seg["visible"]
    assert seg["transparency"] == 80
    r, g, b = seg["shape_color"]
    assert r > 0.8 and r > g + 0.2 > b + 0.3, f"the planes are not a warm colour: {seg['shape_color']}"
    # one label per plane, at its z in the local (canonical) frame, above the foot
    assert seg["labels_in_root"] and seg["labels"] == PLANES
    assert [p[2] for p in seg["label_positions"]] == pytest.approx(seg["z"])
    assert all(p[1] > 60 for p in seg["label_positions"])
    assert seg["labels_switch"] == 0 and result["labels_switch_hidden"] == -1

    rows = result["sheet_rows"]
    assert rows.get("Measurement (mm)") == "Foot"
    assert 200 < float(rows["Ball (joint) girth"]) < 320
    assert 255 < float(rows["Foot length"]) < 275
    assert result["sheet_label"].startswith("Measurements")
    assert result["saved"]
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)

    shape, non_white, orange = plane_pixels(config["png"])
    assert shape[:2] == (600, 800)
    assert non_white > 0.08, f"screenshot nearly blank: {non_white:.1%} non-white pixels"
    assert orange > 5000, f"too few orange plane pixels in the screenshot: {orange}"


def test_gui_reopen_restores_segmentation(gui_segment):
    first, _, config, tmp = gui_segment
    assert first.get("saved"), "the segment test did not save a document"
    again = {"fcstd": config["fcstd"], "seg_name": first["seg_name"],
             "sheet_name": first["sheet_name"],
             "png": os.path.join(ARTIFACTS, "gui_segment_reopen.png")}
    result, output, seconds = run_macro(REOPEN_MACRO, "gui_segment_reopen", again, tmp)
    print(f"\nGUI segment reopen macro: {seconds:.1f} s wall, timings {result.get('timings_s')}")
    problems = bad_lines(output) + bad_lines(result["report_view"])
    assert not problems, "\n".join(problems)
    assert not result["errors"], "\n".join(result["errors"])
    seg, before = result["seg"], first["seg"]
    assert result["seg_found"] and seg["proxy_class"] == "SegmentationFeature"
    assert seg["vp_class"] == "ViewProviderSegmentation" and seg["icon"].endswith("Last_Segment.svg")
    assert seg["valid"] and not result["seg_touched"]
    assert result["touched_after_recompute"] == []
    assert seg["planes"] == PLANES and seg["side"] == "left" and seg["faces"] == 9
    assert seg["z"] == pytest.approx(before["z"])
    assert seg["labels"] == PLANES, "the plane labels are not rebuilt on reopen"
    flat = [c for p in seg["label_positions"] for c in p]
    assert flat == pytest.approx([c for p in before["label_positions"] for c in p])
    assert seg["transparency"] == 70, "the saved Transparency was overwritten on reopen"
    assert seg["shape_color"] == pytest.approx(before["shape_color"], abs=0.005)  # saved as 8 bit
    assert 200 < float(result["sheet_ball"]) < 320
    _, non_white, orange = plane_pixels(again["png"])
    assert non_white > 0.08 and orange > 5000
