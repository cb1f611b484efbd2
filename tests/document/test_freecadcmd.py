"""The workbench under freecadcmd, installed the way users install it (user Mod folder)."""
import json
import os
import shutil
import subprocess

import pytest

from ..conftest import ROOT, SAMPLES

HERE = os.path.dirname(os.path.abspath(__file__))


@pytest.mark.skipif(shutil.which("freecadcmd") is None, reason="freecadcmd is not installed")
def test_fit_in_freecadcmd_save_reopen_recompute(tmp_path):
    out = tmp_path / "result.json"
    # a user data folder of its own whose Mod links this checkout (FREECAD_USER_DATA):
    # installed the users' way, whatever the shared user Mod link points at
    mod = tmp_path / "userdata" / "Mod"
    mod.mkdir(parents=True)
    (mod / "LastWorkbench").symlink_to(ROOT)
    env = dict(os.environ, LASTWB_SCAN=os.path.join(SAMPLES, "foot_right.stl"),
               LASTWB_OUT=str(out), LASTWB_TMP=str(tmp_path), FREECAD_USER_DATA=str(mod.parent))
    proc = subprocess.run(["freecadcmd", os.path.join(HERE, "freecadcmd_fit.py")], env=env,
                          capture_output=True, text=True, timeout=300)
    assert out.exists(), f"freecadcmd wrote no result:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    r = json.loads(out.read_text())
    assert not r["errors"], r["errors"][0]
    assert r["package"].startswith(os.path.realpath(ROOT) + os.sep), r["package"]
    assert "blocked import" not in proc.stdout + proc.stderr
    assert r["gui_up"] is False
    assert r["sections"] >= 100                   # a ~265 mm foot at 2 mm spacing
    assert r["max_deviation"] < 0.5               # the sample has 0.05 mm scan noise
    assert "Invalid" not in r["state"]
    assert r["reopened_proxy"] == "FitFeature" and r["reopened_sections"] == r["sections"]
    assert abs(r["respaced_sections"] - r["sections"] / 2) <= 1 and "Invalid" not in r["respaced_state"]
