"""Every command on every bad input: one line `lastwb: error: ...` on stderr (notes may
precede it), exit status 2, no traceback, nothing written, within a bounded time."""
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass

import pytest

from LastWorkbench.batch import toolpath_available

from ..conftest import ROOT
from .corpus import ABSURD_ALLOWANCES, SAMPLE, make_corpus, units_cases, write_allowances

LASTWB = os.path.join(ROOT, "bin", "lastwb")
TIMEOUT = 60          # s: the process is killed (and the test fails) past this
BOUND = 30            # s: no bad input may take longer than this to be refused

COMMANDS = {
    "fit": lambda path, out: ["fit", path, "--out", out / "curves.json"],
    "segment": lambda path, out: ["segment", path, "--json"],
    "measure": lambda path, out: ["measure", path, "--json"],
    "customize": lambda path, out: ["customize", "--foot", path, "--shoe-type", "running",
                                    "--out", out / "last"],
}

# Known gaps, as strict xfails {(case, command): reason}: the test then says when they are
# fixed.  None left: core/scanfit.py refuses a box and a scan without its sole before
# fitting (check_foot_like), core/fit.py a section that crosses itself.
KNOWN = {}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_corpus(tmp_path_factory.mktemp("corpus"))


def _case_names():
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        return sorted(make_corpus(d))


CASE_NAMES = _case_names()


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str


def drive(argvs, timeout):
    """Several command lines in one interpreter (tests/badinput/drive.py): [(Run, seconds)]."""
    proc = subprocess.run([sys.executable, "-m", "tests.badinput.drive",
                           json.dumps([[str(a) for a in argv] for argv in argvs])],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=ROOT))
    assert proc.returncode == 0, proc.stderr[-3000:]          # the driver itself survived
    return [(Run(r["rc"], r["stdout"], r["stderr"]), r["took"]) for r in json.loads(proc.stdout)]


@pytest.fixture(scope="module")
def results(corpus, tmp_path_factory):
    """Every (case, command): one interpreter per case, two cases at a time."""
    from concurrent.futures import ThreadPoolExecutor
    base = tmp_path_factory.mktemp("runs")

    def one(case):
        outs = {m: base / f"{case}-{m}" for m in COMMANDS}
        for o in outs.values():
            o.mkdir()
        got = drive([COMMANDS[m](corpus[case].path, outs[m]) for m in COMMANDS],
                    timeout=TIMEOUT * len(COMMANDS))
        return {(case, m): (r, took, outs[m]) for m, (r, took) in zip(COMMANDS, got)}

    out = {}
    with ThreadPoolExecutor(max_workers=2) as pool:
        for d in pool.map(one, CASE_NAMES):
            out.update(d)
    return out


def run(args, timeout=TIMEOUT):
    t0 = time.monotonic()
    proc = subprocess.run([LASTWB, *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return proc, time.monotonic() - t0


def error_lines(stderr):
    return [ln for ln in stderr.splitlines() if not ln.startswith("note: ")]


def assert_refused(proc, took, fragments, out, bound=BOUND):
    lines = error_lines(proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith("lastwb: error: "), proc.stderr
    assert any(f in lines[0].lower() for f in fragments), (fragments, lines[0])
    assert proc.stdout.strip() == ""
    left = [os.path.join(a, f) for a, _, fs in os.walk(out) for f in fs]
    assert not left, left                                  # no partial output
    assert took < bound


def _params():
    for case in CASE_NAMES:
        for cmd in COMMANDS:
            reason = KNOWN.get((case, cmd))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(case, cmd, marks=marks, id=f"{case}-{cmd}")


@pytest.mark.parametrize("case, command", list(_params()))
def test_bad_input_is_refused_in_one_line(corpus, results, case, command):
    c = corpus[case]
    proc, took, out = results[case, command]
    expect = c.expect
    if command == "measure" and c.path.endswith(".xyz"):
        expect += ("measurements need a triangle mesh",)   # true of every point cloud
    assert_refused(proc, took, expect, out)


@pytest.mark.parametrize("case", ["truncated_binary_stl", "corrupted_FCStd"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_bin_lastwb_itself(corpus, case, command, tmp_path):
    """The same refusals through bin/lastwb (its own process, exit status, C-level output)."""
    out = tmp_path / "out"
    out.mkdir()
    proc, took = run(COMMANDS[command](corpus[case].path, out))
    assert_refused(proc, took, corpus[case].expect, out)


# `lastwb toolpath` (a last: STEP or a mesh) and `lastwb scan --simulate MESH` read files too.
# Foot-like meshes are valid input for both (a scan of a scan, a mesh last) and take minutes,
# so they get the files the readers must refuse, plus the wrong-size ones.
def _registered(name):
    from LastWorkbench.cli.main import SUBCOMMANDS
    return f"LastWorkbench.cli.{name}" in SUBCOMMANDS


MILL_COMMANDS = {
    "toolpath": lambda path, out: ["toolpath", "--last", path, "--tool-diameter", 6, "--scallop",
                                   0.05, "--out", out / "last.ngc"],
    "scan": lambda path, out: ["scan", "--simulate", path, "--out", out / "scan.ply"],
}
MILL_CASES = [c for c in CASE_NAMES if c.startswith(("empty", "truncated", "header_only", "huge_count",
                                                     "random", "text", "unknown", "nan", "inf",
                                                     "ten_points", "one_point", "box", "corrupted",
                                                     "not_a_zip"))]
MILL_EXTRA = ("unsupported last file", "unknown extension", "cannot read the last",
              "renders a triangle mesh")   # each command's own words for a file it cannot use
# wrong sizes: refused by their extent before any work (they once planned for minutes or
# ended in a traceback)
MILL_WRONG_SIZE = [("kilometres_stl", "toolpath"), ("huge_coordinates_stl", "toolpath"),
                   ("huge_coordinates_stl", "scan")]
MILL_TIMEOUT = 8      # s: these files are refused in about a second


@pytest.fixture(scope="module")
def mill_results(corpus, tmp_path_factory):
    base = tmp_path_factory.mktemp("mill")
    keys = [(c, m) for c in MILL_CASES for m in MILL_COMMANDS if _registered(m)]
    argvs, outs = [], []
    for c, m in keys:
        outs.append(base / f"{c}-{m}")
        outs[-1].mkdir()
        argvs.append(MILL_COMMANDS[m](corpus[c].path, outs[-1]))
    got = drive(argvs, timeout=TIMEOUT * 3) if argvs else []
    return {k: (r, took, o) for k, (r, took), o in zip(keys, got, outs)}


def _mill_params():
    for m in MILL_COMMANDS:
        reg = pytest.mark.skipif(not _registered(m), reason=f"lastwb {m} is not registered")
        for c in MILL_CASES:
            yield pytest.param(c, m, marks=[reg], id=f"{c}-{m}")


@pytest.mark.parametrize("case, command", list(_mill_params()))
def test_toolpath_and_scan_refuse_bad_files(corpus, mill_results, case, command):
    proc, took, out = mill_results[case, command]
    assert_refused(proc, took, corpus[case].expect + MILL_EXTRA, out)


@pytest.fixture(scope="module")
def mill_known(corpus, tmp_path_factory):
    """The wrong-size files, each in its own process with a short timeout, together."""
    from concurrent.futures import ThreadPoolExecutor
    base = tmp_path_factory.mktemp("millknown")

    def one(key):
        case, command = key
        out = base / f"{case}-{command}"
        out.mkdir()
        try:
            proc, took = run(MILL_COMMANDS[command](corpus[case].path, out), timeout=MILL_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc, took = None, MILL_TIMEOUT
        return key, (proc, took, out)

    keys = [k for k in MILL_WRONG_SIZE if _registered(k[1])]
    with ThreadPoolExecutor(max_workers=len(keys) or 1) as pool:
        return dict(pool.map(one, keys))


@pytest.mark.parametrize("case, command", [
    pytest.param(c, m, marks=[pytest.mark.skipif(not _registered(m), reason=f"no lastwb {m}")],
                 id=f"{c}-{m}")
    for c, m in MILL_WRONG_SIZE])
def test_toolpath_and_scan_wrong_sizes(corpus, mill_known, case, command):
    proc, took, out = mill_known[case, command]
    assert proc is not None, f"still running after {MILL_TIMEOUT} s"
    assert_refused(proc, took, ("not a", "size", "units", "length", "extent"), out)


@pytest.fixture(scope="module")
def sample_values():
    proc, _ = run(["measure", SAMPLE, "--json"])
    assert proc.returncode == 0, proc.stderr
    import json
    return json.loads(proc.stdout)["values"]


@pytest.mark.parametrize("unit", ["m", "in", "cm"])
def test_metres_inches_centimetres_are_converted(tmp_path, unit, sample_values):
    """Not bad input: the units are detected, said, and the foot measures the same."""
    import json
    path = units_cases(tmp_path)[unit]
    proc, _ = run(["measure", path, "--json"])
    assert proc.returncode == 0, proc.stderr
    assert f"note: units: assumed {unit} " in proc.stderr
    got = json.loads(proc.stdout)["values"]
    for k in ("foot_length", "ball_girth", "heel_width"):
        assert got[k] == pytest.approx(sample_values[k], abs=0.05), k


def test_units_override_that_makes_no_foot_is_refused(tmp_path):
    path = units_cases(tmp_path)["in"]
    proc, took = run(["measure", path, "--units", "mm"])
    out = tmp_path / "none"
    out.mkdir()
    assert_refused(proc, took, ("not a foot", "too short", "length", "units"), out)


ALLOWANCE_CASES = sorted(ABSURD_ALLOWANCES) + ["not_json", "empty", "missing"]


@pytest.fixture(scope="module")
def allowance_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("allowances")
    files = write_allowances(base)
    argvs = [["customize", "--foot", SAMPLE, "--shoe-type", "running", "--allowances",
              files[n][0], "--out", base / f"out_{n}"] for n in ALLOWANCE_CASES]
    got = drive(argvs, timeout=TIMEOUT * 3)
    return {n: (r, took, base / f"out_{n}", files[n][1]) for n, (r, took) in zip(ALLOWANCE_CASES, got)}


@pytest.mark.parametrize("name", ALLOWANCE_CASES)
def test_absurd_allowances_are_refused(allowance_runs, name):
    proc, took, out, frag = allowance_runs[name]
    assert_refused(proc, took, (frag.lower(),), out)
    assert not out.exists()                            # not even the empty folder


def test_fcstd_holding_a_mesh_is_read(tmp_path, freecad, sample_values):
    """`measure foot.FCStd`: the document's mesh, with its placement, is the foot."""
    import json

    import Mesh  # noqa: F401  (after FreeCAD)

    from LastWorkbench.document.convert import mesh_from_arrays
    from .corpus import sample
    right, _ = sample()
    doc = freecad.newDocument("BadInputFoot")
    try:
        obj = doc.addObject("Mesh::Feature", "Scan")
        obj.Mesh = mesh_from_arrays(right.points, right.faces)
        obj.Placement = freecad.Placement(freecad.Vector(100, -40, 7), freecad.Rotation(30, 10, 5))
        doc.addObject("Part::Box", "Box")          # other objects are ignored
        doc.saveAs(str(tmp_path / "foot.FCStd"))
    finally:
        freecad.closeDocument(doc.Name)
    proc, _ = run(["measure", tmp_path / "foot.FCStd", "--json"])
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)["values"]
    for k in ("foot_length", "ball_girth"):
        assert got[k] == pytest.approx(sample_values[k], abs=0.1), k
    empty = freecad.newDocument("BadInputEmpty")
    try:
        empty.addObject("Part::Box", "Box")
        empty.saveAs(str(tmp_path / "nofoot.FCStd"))
    finally:
        freecad.closeDocument(empty.Name)
    out = tmp_path / "out"
    out.mkdir()
    proc, took = run(["fit", tmp_path / "nofoot.FCStd", "--out", out / "c.json"])
    assert_refused(proc, took, ("no mesh or point cloud",), out)


# `lastwb toolpath` (issue 7) reads a last's STEP: its bad inputs, once it is registered
STEP_CASES = {
    "empty.step": (b"", ("empty", "no solid", "cannot read", "not a step")),
    "junk.step": (os.urandom(3000), ("no solid", "cannot read", "not a step", "step")),
    "text.step": (b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\nENDSEC;\nEND-ISO-10303-21;\n",
                  ("no solid", "empty", "cannot read", "step")),
}


@pytest.mark.skipif(not toolpath_available(), reason="lastwb toolpath is not registered yet")
@pytest.mark.parametrize("name", sorted(STEP_CASES))
def test_toolpath_bad_step(tmp_path, name):
    data, frags = STEP_CASES[name]
    path = tmp_path / name
    path.write_bytes(data)
    out = tmp_path / "out"
    out.mkdir()
    proc, took = run(["toolpath", "--last", path, "--tool-diameter", 6, "--scallop", 0.02,
                      "--post", "linuxcnc", "--out", out / "last.ngc"])
    assert_refused(proc, took, frags, out)


EXTREME = {"toe_allowance": 80, "heel_allowance": 20, "heel_height": 120, "toe_spring": 40,
           "girth_allowance": {"ball": -30, "waist": 30, "instep": 30, "long_heel": -30, "short_heel": 30},
           "ball_width_allowance": -15, "min_clearance": {"toe_box": 15, "ball": 15, "heel": 15}}


def test_extreme_allowances_within_bounds_are_met_or_refused(tmp_path):
    """Every rule at the end of its range at once: refused in one line, or a last that meets
    its targets (an earlier build delivered a 94-litre last with exit status 0)."""
    allow = tmp_path / "extreme.json"
    allow.write_text(json.dumps(EXTREME))
    out = tmp_path / "out"
    proc, took = run(["customize", "--foot", SAMPLE, "--shoe-type", "running", "--allowances",
                      allow, "--out", out], timeout=300)
    assert "Traceback" not in proc.stderr
    if proc.returncode == 2:             # refused after the whole computation: no time bound
        assert_refused(proc, took, ("",), out, bound=300)
        return
    assert proc.returncode == 0, proc.stderr
    rep = json.loads((out / "report.json").read_text())
    assert all(abs(v) <= 15.0 for v in rep["deviation"].values() if v is not None), rep["deviation"]
    assert rep["solid"]["volume_mm3"] < 3e6                      # under 3 litres


@pytest.mark.parametrize("kind", ["fit_out", "fit_fcstd", "customize_file", "batch_file"])
def test_unwritable_outputs_are_refused_before_any_work(tmp_path, kind):
    missing = tmp_path / "no" / "such" / "folder"
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    scans = tmp_path / "scans"
    scans.mkdir()
    (scans / "empty.stl").write_bytes(b"")
    argv, frag = {
        "fit_out": (["fit", SAMPLE, "--out", missing / "c.json"], "does not exist"),
        "fit_fcstd": (["fit", SAMPLE, "--out", tmp_path / "c.json", "--fcstd", missing / "f.FCStd"],
                      "does not exist"),
        "customize_file": (["customize", "--foot", SAMPLE, "--shoe-type", "running", "--out", a_file],
                           "must be a folder"),
        "batch_file": (["batch", scans, "--shoe-type", "running", "--out", a_file], "must be a folder"),
    }[kind]
    proc, took = run(argv)
    out = tmp_path / "none"
    assert_refused(proc, took, (frag,), out)
    assert took < 10 and not (tmp_path / "c.json").exists() and a_file.read_text() == "x"
