"""`lastwb toolpath` as a user runs it: files written, report, one-line errors."""
import json
import os
import subprocess
import sys

import pytest

from .conftest import ROOT

LAUNCH = ("import sys\n"
          "from LastWorkbench.cli.main import SUBCOMMANDS, main\n"
          "if 'LastWorkbench.cli.toolpath' not in SUBCOMMANDS:\n"
          "    SUBCOMMANDS.append('LastWorkbench.cli.toolpath')\n"
          "sys.exit(main(sys.argv[1:]))\n")


def run(*args):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-c", LAUNCH, "toolpath", *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)


@pytest.fixture(scope="module")
def step(tmp_path_factory, freecad):
    """A slim rounded 'last' of a last's length (a capsule: cylinder with spherical
    ends, 110 mm) as STEP."""
    import Part
    out = tmp_path_factory.mktemp("tp")
    cyl = Part.makeCylinder(10, 90, freecad.Vector(0, 20, 0), freecad.Vector(0, 0, 1))
    s0 = Part.makeSphere(10, freecad.Vector(0, 20, 0))
    s1 = Part.makeSphere(10, freecad.Vector(0, 20, 90))
    solid = cyl.fuse([s0, s1]).removeSplitter()
    path = out / "last.step"
    solid.exportStep(str(path))
    return path


def test_writes_program_and_report(step, tmp_path):
    """A machine file of one's own (--machine): the LinuxCNC lathe with cutter locations
    every 4 degrees, to keep the test short."""
    from LastWorkbench.core.toolpath.post import load_machine
    m = load_machine("linuxcnc")
    m.pop("_path")
    m["angle_step_deg"] = 4.0
    machine = tmp_path / "lathe.json"
    machine.write_text(json.dumps(m))
    out = tmp_path / "last.ngc"
    p = run("--last", step, "--tool-diameter", 6, "--scallop", 0.1, "--machine", machine,
            "--out", out, "--mesh-tolerance", 0.02, "--sim-angles", 4, "--no-roughing")
    assert p.returncode == 0, p.stderr
    rep = json.loads((tmp_path / "last.json").read_text())
    for key in ("tool", "stepover_mm", "n_cutter_locations", "max_gouge_mm", "max_scallop_mm", "cycle_time_s"):
        assert key in rep
    assert rep["tool"]["diameter_mm"] == 6.0
    assert rep["max_gouge_mm"] <= 0.01
    assert 0.05 < rep["max_scallop_mm"] <= 0.1 * 1.1
    assert len(rep["scallop_worst_at_theta_z"]) == 2
    assert rep["not_machined"]["stub"]["fraction"] > 0 and "stub" in rep["left_by_design"]
    text = out.read_text()
    assert "G93" in text and text.rstrip().endswith("M2")
    assert (tmp_path / "last_map.png").stat().st_size > 1000
    assert sorted(x.name for x in tmp_path.iterdir()) == ["last.json", "last.ngc", "last_map.png", "lathe.json"]


@pytest.mark.parametrize("args,what", [
    (["--last", "/nonexistent/last.step", "--tool-diameter", 6, "--scallop", 0.02], "no such file"),
    (["--tool-diameter", 0, "--scallop", 0.02], "--tool-diameter"),
    (["--tool-diameter", -3, "--scallop", 0.02], "--tool-diameter"),
    (["--tool-diameter", 6, "--scallop", 0], "--scallop"),
    (["--tool-diameter", 6, "--scallop", 0.02, "--post", "heidenhain"], "unknown post"),
])
def test_bad_input_one_line_exit_2_no_output(step, tmp_path, args, what):
    if "--last" not in args:
        args = ["--last", step] + args
    out = tmp_path / "x.ngc"
    p = run(*args, "--out", out)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lastwb: error:") and what in lines[0]
    assert list(tmp_path.iterdir()) == []
