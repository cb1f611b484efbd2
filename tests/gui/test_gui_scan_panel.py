"""The Scan task panel in a real FreeCAD window (xvfb): its Cameras field follows the
scanner config's cameras (8 in the default: two per unit, ahead of and behind its sheet),
not a fixed four, and a camera list of the wrong length is refused before the scan starts
with the reason.  Runs one macro in a fresh `freecad` process (the harness of test_gui_fit).
"""
import json
import os

import pytest

from .test_gui_fit import ARTIFACTS, COMMON, FREECAD, XVFB_RUN, bad_lines, run_macro

pytestmark = pytest.mark.skipif(
    not (FREECAD and XVFB_RUN),
    reason="GUI tests need the `freecad` GUI and `xvfb-run` (apt-get install freecad xvfb xauth)")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

PANEL_MACRO = COMMON + r'''
try:
    import FreeCAD, FreeCADGui
    FreeCADGui.activateWorkbench("LastWorkbench")
    from LastWorkbench.gui.task_scan import TaskScan
    doc = FreeCAD.newDocument("ScanPanel")
    p = TaskScan(doc)
    result["default_hint"] = p.cameras.placeholderText()
    result["default_tip"] = p.cameras.toolTip()
    p.simulate.setChecked(False)
    p.cameras.setText("0,1,2,3")
    result["four_problem"] = p.camera_problem()
    p.cameras.setText(",".join(str(k) for k in range(8)))
    result["eight_problem"] = p.camera_problem()
    p.form.resize(420, p.form.sizeHint().height())
    p.form.show()
    pump()
    result["png_saved"] = bool(p.form.grab().save(CONFIG["png"]))
    p.form.hide()
    p.config.setText(CONFIG["small_config"])           # a 3-unit scanner, one camera each
    p.config.editingFinished.emit()
    pump()
    result["small_hint"] = p.cameras.placeholderText()
    result["small_problem"] = p.camera_problem()
    p.cameras.setText("5,6,7")
    result["small_ok"] = p.camera_problem()
    FreeCAD.closeDocument(doc.Name)
except Exception:
    result["errors"].append(traceback.format_exc())
finish()
'''


def test_scan_panel_follows_the_config_cameras(tmp_path):
    os.makedirs(ARTIFACTS, exist_ok=True)
    with open(os.path.join(ROOT, "resources", "scanners", "default.json")) as f:
        small = json.load(f)
    small["layout"].update(unit_count=3, cameras_per_unit=1)
    small["camera"]["source"] = [5, 6, 7]
    path = tmp_path / "three_units.json"
    path.write_text(json.dumps(small))
    png = os.path.join(ARTIFACTS, "gui_scan_panel.png")
    if os.path.exists(png):
        os.remove(png)
    result, output, seconds = run_macro(PANEL_MACRO, "gui_scan_panel",
                                        {"small_config": str(path), "png": png}, str(tmp_path))
    print(f"\nscan panel macro: {seconds:.1f} s; hints {result.get('default_hint')!r}, "
          f"{result.get('small_hint')!r}; refusal {result.get('four_problem')!r}")
    assert not result["errors"], "\n".join(result["errors"])
    assert not bad_lines(output), bad_lines(output)
    assert result["default_hint"].endswith("0,1,2,3,4,5,6,7")
    assert "8 cameras" in result["default_tip"] and "4 units" in result["default_tip"]
    assert "4 cameras given" in result["four_problem"] and "has 8 cameras" in result["four_problem"]
    assert result["eight_problem"] is None
    assert result["small_hint"].endswith("5,6,7") and "8 cameras given" in result["small_problem"]
    assert result["small_ok"] is None
    # the panel as the user sees it, eight cameras asked for (tests/artifacts)
    assert result["png_saved"] and os.path.getsize(png) > 2000
