"""`lastwb segment` and `lastwb measure` as a user runs them: output, exit status, errors."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from LastWorkbench.core.scanio import write_stl, write_xyz
from LastWorkbench.core.synthetic_foot import (FootParameters, make_foot, simulate_scan_defects,
                                               to_scanner_pose)

from .conftest import ROOT

# the subcommands are registered in cli/main.py's SUBCOMMANDS; until they are, add them here
LAUNCH = ("import sys\n"
          "from LastWorkbench.cli.main import SUBCOMMANDS, main\n"
          "for m in ('LastWorkbench.cli.measure', 'LastWorkbench.cli.segment'):\n"
          "    if m not in SUBCOMMANDS:\n"
          "        SUBCOMMANDS.append(m)\n"
          "sys.exit(main(sys.argv[1:]))\n")


def run(*args):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-c", LAUNCH, *map(str, args)], capture_output=True,
                          text=True, timeout=120, cwd=ROOT, env=env)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("seg")
    model = make_foot(FootParameters(side="left", hallux_valgus_deg=20.0, bunion_mm=6.0), resolution=2.0)
    v, f = simulate_scan_defects(model, noise_sigma=0.05, hole=("arch", 1.0), rng=5)
    posed, T = to_scanner_pose(v)
    foot = out / "foot.stl"
    write_stl(foot, posed, f)
    keep = ~(v[f][:, :, 2] > 0.88 * model.params.foot_length).any(axis=1)
    used = np.unique(f[keep])
    cut = out / "toe_cut.stl"
    write_stl(cut, posed[used], np.searchsorted(used, f[keep]))
    cloud = out / "foot.xyz"
    write_xyz(cloud, posed)
    # a last-like body in the canonical frame: the foot with its heel seat raised 20 mm
    z = v[:, 2] / model.params.foot_length
    lift = 20.0 * np.clip((0.6 - z) / 0.3, 0, 1)
    last = out / "last.stl"
    write_stl(last, v + np.c_[np.zeros(len(v)), lift, np.zeros(len(v))], f)
    return dict(foot=foot, cut=cut, cloud=cloud, last=last, model=model, T=T)


def test_segment_json(files):
    proc = run("segment", files["foot"], "--json", "--toe-allowance", 15)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    model = files["model"]
    assert doc["units"] == "mm" and doc["side"] == "left"
    assert list(doc["planes"]) == ["I", "H", "G", "F", "E", "D", "C", "B", "A", "O'"]
    assert doc["planes"]["O'"]["z"] == pytest.approx(doc["planes"]["A"]["z"] + 15)
    MT = np.array(doc["scan_to_canonical"]) @ files["T"]
    p = np.r_[model.landmarks["mtp1_medial_ball_point"], 1.0]
    assert doc["planes"]["D"]["z"] == pytest.approx((MT @ p)[2], abs=2.5)
    assert all(len(pl["point"]) == 3 and pl["method"] for pl in doc["planes"].values())
    assert "units: assumed mm" in proc.stderr


def test_segment_table(files):
    proc = run("segment", files["foot"])
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "left foot" in lines[0]
    names = [ln.split()[0] for ln in lines[2:]]
    assert names == list("ABCDEFGHI")
    assert "hallux prominence" in proc.stdout and "convention 41 % of L" in proc.stdout


def test_measure_foot_json_and_table(files):
    proc = run("measure", files["foot"], "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["units"] == "mm" and doc["kind"] == "foot" and doc["side"] == "left"
    assert doc["values"]["ball_girth"] == pytest.approx(files["model"].measurements["ball_girth"], abs=3.0)
    for k in ("ball_girth", "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth"):
        pl = doc["planes"][k]
        assert len(pl["point"]) == 3 and np.linalg.norm(pl["normal"]) == pytest.approx(1.0)
    proc = run("measure", files["foot"])
    assert proc.returncode == 0 and "ball girth" in proc.stdout and "toe spring" not in proc.stdout


def test_measure_last(files):
    proc = run("measure", files["last"], "--last", "--json", "--foot-length", 265, "--side", "left")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["kind"] == "last"
    assert doc["values"]["heel_height"] == pytest.approx(20.0, abs=0.5)
    assert doc["values"]["last_bottom_length"] > doc["values"]["stick_length"] - 10


@pytest.mark.parametrize("which, args, fragment", [
    ("cut", ["segment"], "toe end is cut off"),
    ("cut", ["measure"], "toe end is cut off"),
    ("cloud", ["measure"], "point cloud"),
    ("foot", ["segment", "--toe-allowance", "-5"], "--toe-allowance"),
    ("foot", ["measure", "--side", "left"], "only for a last"),
])
def test_errors_are_one_line_exit_2(files, which, args, fragment):
    proc = run(args[0], files[which], *args[1:])
    assert proc.returncode == 2, proc.stderr
    err = [ln for ln in proc.stderr.splitlines() if not ln.startswith("note:")]
    assert len(err) == 1 and err[0].startswith("lastwb: error: ") and fragment in err[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
