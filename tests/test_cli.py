"""bin/lastwb as a user runs it: outputs, exit status, one-line errors, nothing left behind."""
import json
import os
import struct
import subprocess

import numpy as np
import pytest

from LastWorkbench.core.scanio import write_ply, write_xyz

from .conftest import ROOT, SAMPLES
from .core.shapes import ellipsoid_cloud

LASTWB = os.path.join(ROOT, "bin", "lastwb")
SAMPLE = os.path.join(SAMPLES, "foot_right.stl")


def run(*args, cwd=None):
    return subprocess.run([LASTWB, *map(str, args)], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit")
    proc = run("fit", SAMPLE, "--tolerance", 0.05, "--spacing", 2, "--out", out / "curves.json",
               "--fcstd", out / "foot.FCStd")
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_fit_writes_curves_json(fitted):
    out, proc = fitted
    doc = json.loads((out / "curves.json").read_text())
    assert doc["units"] == "mm" and doc["frame"]["input_units"] == "mm"
    secs = doc["sections"]
    assert len(secs) >= 120                              # 265 mm foot at 2 mm
    z = np.array([s["z"] for s in secs])
    assert np.allclose(np.diff(z), 2.0)
    for s in secs:
        assert s["degree"] == 3 and s["periodic"] is True
        assert len(s["knots"]) == len(s["poles"]) + 1 == len(s["mults"]) == len(s["weights"]) + 1
        assert all(w == 1.0 for w in s["weights"])
        assert all(abs(p[2] - s["z"]) < 1e-9 for p in s["poles"])
        assert s["n_points"] >= 16
        # within tolerance, or stopped at the sample's 0.05 mm scan noise
        assert s["max_deviation"] <= 0.05 or (
            s["stopped"] == "noise floor" and s["max_deviation"] < 6 * s["noise_sigma"])
        assert len(s["poles"]) < 60
    assert "wrote" in proc.stdout and "units: assumed mm" in proc.stderr


def test_json_rebuilds_the_same_curves_in_freecad(fitted, freecad):
    import Part
    from LastWorkbench.core.bspline import ClosedNurbs
    out, _ = fitted
    doc = json.loads((out / "curves.json").read_text())
    for s in doc["sections"][::10]:
        bs = Part.BSplineCurve()
        bs.buildFromPolesMultsKnots([freecad.Vector(*p) for p in s["poles"]], s["mults"], s["knots"],
                                    s["periodic"], s["degree"], s["weights"])
        core = ClosedNurbs.from_dict(s)
        u = np.linspace(s["knots"][0], s["knots"][-1], 301)
        assert np.abs(np.array([tuple(bs.value(x)) for x in u]) - core.evaluate(u)).max() < 1e-9


def test_fcstd_reopens_with_the_fit(fitted, freecad):
    out, _ = fitted
    doc = freecad.openDocument(str(out / "foot.FCStd"))
    try:
        fit = doc.getObject("Fit")
        assert fit is not None and fit.Source is not None and fit.Source.TypeId == "Mesh::Feature"
        assert len(fit.Shape.Edges) == len(json.loads((out / "curves.json").read_text())["sections"])
        assert all(e.Curve.isPeriodic() for e in fit.Shape.Edges)
    finally:
        freecad.closeDocument(doc.Name)


def test_point_cloud_and_units_override(tmp_path):
    pts = ellipsoid_cloud(60000) / 10.0                 # centimetres
    pts[:, 1] = np.maximum(pts[:, 1], 0.2)              # a flat sole to stand on
    cloud = tmp_path / "cm.xyz"
    write_xyz(cloud, pts)
    proc = run("fit", cloud, "--spacing", 4, "--tolerance", 0.1, "--out", tmp_path / "c.json")
    assert proc.returncode == 0, proc.stderr
    assert "assumed cm" in proc.stderr
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["frame"]["input_units"] == "cm" and len(doc["sections"]) >= 60


def bad_inputs(tmp):
    """(file, expected fragment of the message) for the bad-input cases of issue 2."""
    cases = []
    empty = tmp / "empty.stl"
    empty.write_bytes(b"")
    cases.append((empty, "empty"))
    trunc = tmp / "truncated.stl"
    trunc.write_bytes(b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 50 * 10)
    cases.append((trunc, "truncated"))
    nan = tmp / "nan.xyz"
    p = ellipsoid_cloud(2000)
    p[5, 1] = np.nan
    nan.write_text("\n".join(" ".join(map(str, r)) for r in p))
    cases.append((nan, "NaN"))
    ten = tmp / "ten.xyz"
    write_xyz(ten, np.random.default_rng(0).uniform(0, 250, (10, 3)))
    cases.append((ten, "10 points"))
    sparse = tmp / "sparse.ply"     # enough points, but sections with too few of them
    write_ply(sparse, ellipsoid_cloud(400))
    cases.append((sparse, "points"))
    return cases


def test_bad_input_one_line_exit_2_no_output(tmp_path):
    for path, fragment in bad_inputs(tmp_path):
        out = tmp_path / f"{path.stem}.json"
        proc = run("fit", path, "--out", out, "--fcstd", tmp_path / f"{path.stem}.FCStd")
        assert proc.returncode == 2, (path.name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("lastwb: error: "), (path.name, proc.stderr)
        assert str(path) in lines[0] and fragment in lines[0], (path.name, lines[0])
        assert "Traceback" not in proc.stderr
        assert not out.exists() and not (tmp_path / f"{path.stem}.FCStd").exists()
    leftovers = [f for f in os.listdir(tmp_path) if f.startswith(".")]
    assert not leftovers


@pytest.mark.parametrize("args, fragment", [
    (["--spacing", "0.1"], "--spacing"),
    (["--tolerance", "0"], "--tolerance"),
])
def test_bad_parameters(args, fragment, tmp_path):
    proc = run("fit", SAMPLE, *args, "--out", tmp_path / "x.json")
    assert proc.returncode == 2 and fragment in proc.stderr and not (tmp_path / "x.json").exists()


def test_missing_file():
    proc = run("fit", "/nonexistent/foot.stl")
    assert proc.returncode == 2 and "/nonexistent/foot.stl" in proc.stderr and "not found" in proc.stderr


def test_finest_spacing(tmp_path):
    proc = run("fit", SAMPLE, "--spacing", 0.5, "--out", tmp_path / "fine.json")
    assert proc.returncode == 0, proc.stderr
    secs = json.loads((tmp_path / "fine.json").read_text())["sections"]
    assert len(secs) >= 500 and np.allclose(np.diff([s["z"] for s in secs]), 0.5)
