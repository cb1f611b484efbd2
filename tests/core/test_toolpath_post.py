"""Posts: LinuxCNC's own interpreter (rs274, Debian's linuxcnc-uspace) reads every post's
program without error; G93 on rotary moves; A unwrapped and monotone; move counts."""
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from LastWorkbench.core.toolpath.post import POSTS, count_moves, cycle_time_s, gcode, load_machine, move_table
from LastWorkbench.core.toolpath.strategy import plan
from tests.core.toolpath_meshes import ring_mesh

RS274 = shutil.which("rs274") or "/usr/bin/rs274"
INI = """[EMC]
MACHINE = lastwb_test
[RS274NGC]
PARAMETER_FILE = sim.var
[TRAJ]
COORDINATES = X Y Z A
LINEAR_UNITS = mm
ANGULAR_UNITS = degree
[EMCIO]
TOOL_TABLE = tool.tbl
"""


def run_rs274(text, folder):
    """rs274 standalone: -i INI (axes X Y Z A), -t tool table (T1 for M6/G43), -v var file
    (G28 reads 5161..), -g batch; exit 1 and the message on stderr on any error.

    HOME is the test's folder: rs274 maps its tool table to $HOME/.tool.mmap, truncated
    by every run, so two runs at once on one machine (other checkouts, parallel jobs)
    clobbered each other's T1 and failed at random."""
    folder = str(folder)
    with open(os.path.join(folder, "tool.tbl"), "w") as fh:
        fh.write("T1 P1 D6.0 Z+0.0 ;6 mm ball\n")
    with open(os.path.join(folder, "m.ini"), "w") as fh:
        fh.write(INI)
    open(os.path.join(folder, "sim.var"), "w").close()
    ngc = os.path.join(folder, "prog.ngc")
    with open(ngc, "w") as fh:
        fh.write(text)
    p = subprocess.run([RS274, "-g", "-i", "m.ini", "-t", "tool.tbl", "-v", "sim.var", "prog.ngc"],
                       cwd=folder, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, HOME=folder))
    return p


@pytest.fixture(scope="module")
def small_last():
    z = np.linspace(0, 40, 9)
    prof = 18 + 6 * np.sin(np.pi * z / 40)
    th = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    rings = [np.c_[1.3 * r * np.sin(th), r * np.cos(th) + 2, np.full(48, zz)] for r, zz in zip(prof, z)]
    return ring_mesh(np.array(rings))


@pytest.fixture(scope="module")
def programs(small_last):
    v, f = small_last
    out = {}
    for post in sorted(POSTS):
        m = load_machine(post)
        m["angle_step_deg"] = 6.0
        m["roughing"] = dict(m["roughing"], angle_step_deg=10.0)
        tp = plan(v, f, 6.0, 0.1, m)
        out[post] = (tp, m, gcode(tp, m))
    return out


@pytest.mark.skipif(not os.path.exists(RS274), reason="LinuxCNC's rs274 is not installed")
@pytest.mark.parametrize("post", sorted(POSTS))
def test_rs274_parses(programs, post, tmp_path):
    tp, m, text = programs[post]
    p = run_rs274(text, tmp_path)
    assert p.returncode == 0, p.stderr + p.stdout[-500:]
    canon = p.stdout
    feeds = re.findall(r"STRAIGHT_FEED\(([^)]*)\)", canon)
    rapids = re.findall(r"STRAIGHT_TRAVERSE\(([^)]*)\)", canon)
    homing = 2 * text.count("G28")          # G28: to the intermediate point, then home
    assert len(feeds) + len(rapids) == count_moves(text) + homing
    assert "PROGRAM_END" in canon
    # the interpreter's A (4th value) ends where the program ends
    last_a = float(feeds[-1].split(",")[3])
    assert abs(last_a - move_table(tp, m)["A"][-1]) < 1e-2


def test_linuxcnc_uses_g93_on_rotary_moves(programs):
    tp, m, text = programs["linuxcnc"]
    mode = "G94"
    n_rot = 0
    for ln in text.splitlines():
        words = ln.split("(")[0].split()
        if "G93" in words or "G94" in words:
            mode = "G93" if "G93" in words else "G94"
        if "G1" in words and any(w.startswith("A") for w in words):
            assert mode == "G93" and any(w.startswith("F") for w in words), ln
            n_rot += 1
    assert n_rot > 100


def test_a_unwrapped_and_monotone(programs):
    for post, (tp, m, text) in programs.items():
        A = [float(w[1:]) for ln in text.splitlines() for w in ln.split("(")[0].split() if w.startswith("A")]
        assert np.all(np.diff(A) >= 0), post
        assert A[-1] > 720                                   # many turns, not wrapped to 0..360


def test_inverse_time_matches_cycle_time(programs):
    tp, m, text = programs["linuxcnc"]
    t_feed = 0.0
    for ln in text.splitlines():
        w = ln.split("(")[0].split()
        if "G1" in w and any(x.startswith("A") for x in w):
            t_feed += 1.0 / float([x for x in w if x.startswith("F")][0][1:])
    tab = move_table(tp, m)
    rot = (tab["kind"] == 1) & (tab["dA"] != 0)
    assert abs(t_feed - tab["t"][rot].sum()) < 1e-3 * tab["t"][rot].sum()
    assert cycle_time_s(tp, m) > 60 * t_feed
