"""The Customize stage on the hallux-valgus sample: targets, room for the bunion, style kept."""
import json
import os

import numpy as np
import pytest

from LastWorkbench.core.allowances import load_shoe_type
from LastWorkbench.core.customize import CustomizeResult, customize, required_clearance
from LastWorkbench.core.errors import InputError, LastWBError
from LastWorkbench.core import lastdb, polar

from ..conftest import SAMPLES

HV = os.path.join(SAMPLES, "foot_hallux_valgus_left.ply")
GIRTHS = ("ball_girth", "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth")


@pytest.fixture(scope="module")
def standard():
    """The graded running last the database would pick for the sample (265 mm, M), left."""
    st = load_shoe_type("running")
    grading = lastdb.load_grading()
    from LastWorkbench.core.lastmodel import construct_last
    return construct_last(lastdb.graded_foot(grading, 265.0, "M"), st, grading, size=265.0,
                          width="M", side="left")


@pytest.fixture(scope="module")
def hv(standard):
    return customize(HV, "running", last=standard)


@pytest.fixture(scope="module")
def normal():
    """The normal sample foot on the standard last the database picks for it."""
    return customize(os.path.join(SAMPLES, "foot_right.stl"), "running")


def _sample(c, n=360):
    return c.evaluate(c.knots[0] + c.period * np.arange(n) / n)[:, :2]


def test_result_and_report_shape(hv):
    assert isinstance(hv, CustomizeResult)
    rep = hv.report
    json.dumps(rep)                                        # plain data, JSON as it stands
    for k in ("units", "shoe_type", "standard_last", "features", "foot", "standard_last_measures",
              "last", "targets", "clearance", "timings_s"):
        assert k in rep
    assert rep["units"] == "mm" and rep["side"] == "left"
    assert set(GIRTHS) <= set(rep["targets"]) and "ball_width" in rep["targets"]
    # the foot's planes in order, the last's toe end O' in front of the toe tip A
    f = rep["features"]
    order = ["I", "G", "F", "E", "D", "C", "B", "A", "O'"]
    assert all(f[a] < f[b] for a, b in zip(order, order[1:]))
    assert hv.net.poles.shape[1:] == (180, 3)
    assert len(hv.modified_sections) == len(hv.scaled_sections) == len(hv.standard_last.sections)


TARGET_TOL_MM = 0.5      # issue 4: every targeted measurement within 0.5 mm of its target
TARGETED = GIRTHS + ("ball_width", "heel_width", "last_bottom_length")


def test_targets_met_on_the_hallux_valgus_foot(hv):
    """Measured on the custom last's mesh with core/measure.py, through the foot's joints:
    the bunion's room (4.2) must not spoil the ball girth (it keeps its sections'
    perimeters) and the loop corrects what 4.1's sectional girths miss."""
    rep = hv.report
    for k in TARGETED:
        assert abs(rep["last"][k] - rep["targets"][k]) <= TARGET_TOL_MM, (k, rep["last"][k], rep["targets"][k])


def test_targets_met_on_the_normal_foot(normal):
    rep = normal.report
    for k in TARGETED:
        assert abs(rep["last"][k] - rep["targets"][k]) <= TARGET_TOL_MM, (k, rep["last"][k], rep["targets"][k])


def test_bunion_gets_room(hv):
    """Where the foot's 1st MTP joint (the bunion) stood out of the scaled last, the custom
    last makes room: the joint presses in by no more than the joint tolerance."""
    fz = hv.report["features"]
    z = hv.grid[:, 0, 2]
    th = np.degrees(polar.angles())
    medial = np.abs(np.abs(th) - 180.0) < 30.0       # left foot: medial side at -x
    ball = (z >= fz["E"]) & (z <= fz["D"] + 6.0)
    c = hv.clearance[np.ix_(ball, medial)]
    assert np.nanmin(c) > -2.5
    lm = hv.report["local_modification"]
    assert lm["sections"] > 0 and lm["max_violation_before"] > 3.0 and lm["max_violation_after"] < 0.5
    # control points AND weights changed (paper 4.2)
    w = np.concatenate([s.weights for s in hv.modified_sections])
    assert w.min() < 0.999 or w.max() > 1.001


def test_heel_and_toe_keep_the_standard_style(hv):
    """Behind G (the heel cup, no room asked) and past the foot's toe tip (the toe
    extension) 4.2 changes nothing: the scaled last's shape stays to 0.5 mm."""
    fz = hv.report["features"]
    for s0, s1 in zip(hv.scaled_sections, hv.modified_sections):
        z = float(s0.poles[0, 2])
        if z <= fz["G"] or z >= fz["A"]:
            assert np.abs(_sample(s0) - _sample(s1)).max() < 0.5


def test_toe_box_room(hv):
    """Where the shoe type asks for room (the toe box, the joints) the posed foot has it,
    up to the violation tolerance."""
    fz = hv.report["features"]
    st = load_shoe_type("running")
    z = hv.grid[:, 0, 2]
    req = required_clearance(z, fz, st)
    sel = np.isfinite(req) & np.isfinite(hv.clearance)
    short = (req - hv.clearance)[sel]
    assert short.max() < 0.5


def test_bottom_stays(hv):
    """The bottom (insole, heel height, toe spring) is not moved by the room making."""
    rep = hv.report
    assert rep["last"]["heel_height"] == pytest.approx(10.0, abs=0.3)
    assert rep["last"]["toe_spring"] == pytest.approx(12.0, abs=0.5)


def test_timings(hv):
    t = hv.report["timings_s"]
    assert set(t) >= {"fit", "scale_modify", "skin", "measure"}
    after_fit = sum(v for k, v in t.items() if k != "fit")
    assert after_fit < 60.0                      # the goal is ~3 s; see the report


def test_bad_inputs(standard, tmp_path):
    with pytest.raises(InputError):
        customize(str(tmp_path / "missing.stl"), "running", last=standard)
    with pytest.raises(InputError, match="unknown shoe type"):
        customize(HV, "ballet_flat", last=standard)
    bad = tmp_path / "allow.json"
    bad.write_text('{"girth_allowance": {"ball": 99}}')
    with pytest.raises(InputError, match="outside"):
        customize(HV, "running", last=standard, overrides=str(bad))


def test_cli_report_files(hv, tmp_path):
    from LastWorkbench.cli.customize import write_report
    rj, png = write_report(hv, str(tmp_path))
    doc = json.load(open(rj))
    assert doc["targets"] == hv.report["targets"]
    with open(png, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]     # no temporaries left


def _main(argv):
    from LastWorkbench.cli import main as cli_main
    import argparse
    p = argparse.ArgumentParser(prog="lastwb")
    sub = p.add_subparsers(dest="command", required=True)
    from LastWorkbench.cli import customize as cmd
    cmd.register(sub)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except LastWBError as exc:
        print(f"lastwb: error: {exc}", file=__import__("sys").stderr)
        return cli_main.EXIT_BAD_INPUT


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    rc = _main(["customize", "--foot", str(tmp_path / "none.ply"), "--shoe-type", "running",
                "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "none.ply" in err[0]
    f = tmp_path / "file"
    f.write_text("x")
    rc = _main(["customize", "--foot", HV, "--shoe-type", "running", "--out", str(f)])
    assert rc == 2 and "folder" in capsys.readouterr().err


def test_designer_constraints(hv):
    """A designer's own radial change on the heel cup (where the foot asks nothing) lands
    where asked, and only there."""
    from LastWorkbench.core.customize import Pose, load_designer_constraints, make_room
    from LastWorkbench.core.global_scaling import FootSections
    from LastWorkbench.core.skin import shape_point_grid
    secs = hv.scaled_sections
    z = np.array([float(s.poles[0, 2]) for s in secs])
    fz = hv.report["features"]
    i = int(np.argmin(np.abs(z - 30.0)))
    cons = load_designer_constraints([{"z": float(z[i]), "angle": 0.0, "displacement": 2.0}])
    n = len(secs)
    axis = polar.common_axis(z, np.array([polar.section_centroid(s) for s in secs]))
    top = shape_point_grid(secs, axis)[..., 1].max(axis=1)
    out, info = make_room(secs, FootSections(hv.foot_fit), fz, load_shoe_type("running"),
                          Pose(np.zeros(n), np.zeros(n)), top, hv.report["foot"]["foot_length"],
                          designer=cons)
    rec = [r for r in info if r.get("designer")]
    assert len(rec) == 1 and rec[0]["z"] == pytest.approx(z[i])
    a = polar.axis_point(axis, z[i])
    before = polar.shape_points(secs[i], a)[2]
    after = polar.shape_points(out[i], a)[2]
    j = int(np.argmin(np.abs(np.degrees(polar.angles()))))
    assert after[j] - before[j] == pytest.approx(2.0, abs=0.1)
    opposite = (j + 90) % 180
    assert abs(after[opposite] - before[opposite]) < 0.1
    with pytest.raises(InputError, match="outside the last"):
        make_room(secs, FootSections(hv.foot_fit), fz, load_shoe_type("running"),
                  Pose(np.zeros(n), np.zeros(n)), top, 265.0,
                  designer=load_designer_constraints([{"z": 900.0, "angle": 0, "displacement": 1}]))
    with pytest.raises(InputError, match="angle"):
        load_designer_constraints([{"z": 100.0, "displacement": 1}])


def test_smooth_room_fills_dips_and_never_takes_room():
    """4.3's V smoothing of 4.2's room on a synthetic stack: room that jumps between
    neighbouring sections (0, 2, 0.5, 2 ... mm) is filled to a smooth hump, never below
    what 4.2 made, nothing spreads past the last section with room, and kept rows stay."""
    from LastWorkbench.core.customize import smooth_room
    th = polar.angles()
    dirs = np.stack([np.cos(th), np.sin(th)], 1)
    z = np.arange(0.0, 100.0, 2.0)
    axis = polar.common_axis(z, np.zeros((len(z), 2)))
    r0 = np.full((len(z), len(th)), 40.0)
    room = np.zeros_like(r0)
    band = (z >= 30) & (z <= 60)
    jag = np.where(np.arange(len(z)) % 2 == 0, 2.0, 0.5)
    room[band] = jag[band, None] * np.clip(np.cos(th - 0.5), 0, None)[None, :]
    room[z == 20.0] = -0.3                                    # a take-back row, kept
    grid = lambda r: np.concatenate([r[..., None] * dirs, np.broadcast_to(z[:, None, None], r.shape + (1,))], 2)
    out = smooth_room(grid(r0 + room), grid(r0), axis, kept=(z == 20.0))
    d = np.einsum("sij,ij->si", out[..., :2], dirs) - r0
    assert np.all(d >= room - 1e-9)                            # never less room
    inner = band & (z > 34) & (z < 56)
    j = int(np.argmin(np.abs(th - 0.5)))
    assert np.ptp(room[inner, j]) == pytest.approx(1.5, abs=1e-3)
    assert np.ptp(d[inner, j]) < 0.3                          # the dips are filled
    assert np.all(np.abs(d[(z < 30) & (z != 20.0)]) < 1e-9)   # nothing before the room...
    assert np.all(np.abs(d[z > 60]) < 1e-9)                   # ...or after it
    assert np.allclose(d[z == 20.0], -0.3)                    # the kept row as 4.2 left it
