"""`lastwb calibrate` and `lastwb scan` from the command line (in-process main()).

`calibrate --simulate` is the scanner session's simulated_calibration(), cached per
process and config: after the conftest fixture it is not rendered a second time."""
import numpy as np

from LastWorkbench.cli.main import main
from LastWorkbench.core.scanio import read_ply_vertex_props

from .conftest import FOOT


def test_calibrate_then_scan_simulated(tmp_path, capsys):
    cal = tmp_path / "cal.json"
    assert main(["calibrate", "--simulate", "--out", str(cal)]) == 0
    out = capsys.readouterr().out
    assert "camera 7 (unit 3): reprojection" in out and "stage axis: scale" in out
    ply = tmp_path / "scan.ply"
    assert main(["scan", "--simulate", FOOT, "--calibration", str(cal), "--spacing", "20",
                 "--out", str(ply)]) == 0
    out = capsys.readouterr().out
    assert "14 sections" in out and "(complete)" in out and "scanned sections closed" in out
    props = read_ply_vertex_props(ply)            # 20 mm apart, the sections are no foot
    sec = props["section"]                       # for read_scan's plausibility checks
    assert len(props["x"]) > 5000                # section 0 lies behind the heel: empty
    assert set(np.unique(sec)) == set(range(1, 14))


def test_one_line_errors(tmp_path, capsys):
    assert main(["scan", "--out", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lastwb: error: scan: give either --simulate MESH or --port DEVICE"]
    assert main(["scan", "--port", "/dev/null", "--out", str(tmp_path / "x.ply")]) == 2
    assert "needs --calibration" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["scan", "--port", "/dev/null", "--calibration", str(bad),
                 "--out", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a scanner calibration" in err[0]
    assert not (tmp_path / "x.ply").exists()
    assert main(["scan", "--simulate", str(tmp_path / "none.stl"), "--out",
                 str(tmp_path / "x.ply")]) == 2
    assert "file not found" in capsys.readouterr().err
