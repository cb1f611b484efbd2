"""The parametric last: it meets its targets when measured, and has a last's geometry."""
import numpy as np
import pytest

from LastWorkbench.core import lastmodel as lm
from LastWorkbench.core.allowances import load_shoe_type
from LastWorkbench.core.errors import InputError
from LastWorkbench.core.lastdb import graded_foot, load_grading

TYPES = ("running", "dress_oxford", "work_boot")


@pytest.fixture(scope="module")
def grading():
    return load_grading()


@pytest.fixture(scope="module")
def lasts(grading):
    """One medium last per shoe type for a 265 mm foot, as the database builds them."""
    out = {}
    for name in TYPES:
        st = load_shoe_type(name)
        out[name] = (st, lm.construct_last(graded_foot(grading, 265, "M"), st, grading, size=265,
                                           width="M", spacing=3.0, tolerance=0.05))
    return out


@pytest.mark.parametrize("name", TYPES)
def test_measured_girths_and_lengths_meet_their_targets(lasts, name):
    st, last = lasts[name]
    md = last.metadata
    t = md["targets"]
    assert t["last_bottom_length"] == pytest.approx(265 + st.toe_allowance - st.heel_allowance)
    for key in lm.TARGET_KEYS + ("ball_width",):
        assert abs(md[key] - t[key]) < 0.5, (key, md[key], t[key])
    # measured again from the stored geometry alone (what a loaded last gives)
    again = lm.measure_last(lm.StandardLast.from_dict(last.to_dict()))["measurements"]
    for key in lm.TARGET_KEYS:
        assert again[key] == pytest.approx(md[key], abs=0.01)


@pytest.mark.parametrize("name", TYPES)
def test_heel_height_toe_spring_and_cone_as_the_shoe_type_says(lasts, name):
    st, last = lasts[name]
    md = last.metadata
    assert md["heel_height"] == pytest.approx(st.heel_height, abs=0.05)
    assert md["toe_spring"] == pytest.approx(st.toe_spring, abs=0.05)
    assert md["cone_height"] == pytest.approx(st.top_height, abs=0.1)
    v, _ = lm.last_mesh(last)
    assert v[:, 1].min() == pytest.approx(0.0, abs=0.1)           # stands on the ground at the tread
    tread = v[v[:, 1] < 0.3, 2]
    assert 0.55 * 265 < tread.min() and tread.max() < 0.8 * 265      # ... under the ball
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)             # heel point at the origin
    heel = md["landmarks"]["heel_point"]
    assert heel[0] == pytest.approx(0.0) and heel[2] == pytest.approx(0.0)
    assert md["stick_length"] == pytest.approx(v[:, 2].max())


def test_the_types_look_like_their_kind(lasts):
    run, dress, boot = (lasts[n][1].metadata for n in TYPES)
    assert dress["stick_length"] > boot["stick_length"] > run["stick_length"]     # longer toe
    assert dress["heel_height"] > boot["heel_height"] > run["heel_height"]
    assert boot["cone_height"] > run["cone_height"]                              # higher top
    # the dress toe is pointed: narrow 15 mm behind the tip; the boot's is round and roomy
    def toe_width(last, back=15.0):
        z = last.z
        i = int(np.argmin(np.abs(z - (last.metadata["stick_length"] - back))))
        return np.ptp(last.rings(64)[i][:, 0])
    widths = {n: toe_width(lasts[n][1]) for n in TYPES}
    assert widths["dress_oxford"] < widths["running"] < widths["work_boot"]


@pytest.mark.parametrize("name", TYPES)
def test_sections_are_simple_closed_ccw_loops_from_the_plantar_point(lasts, name):
    _, last = lasts[name]
    z = last.z
    assert np.allclose(np.diff(z), 3.0) and z[0] == 3.0
    for s in last.sections:
        assert np.allclose(s.poles[:, 2], s.poles[0, 2])
        u0 = s.knots[0]
        assert np.allclose(s.evaluate(u0), s.evaluate(u0 + s.period), atol=1e-9)     # closed
        p = s.sample(240)[:, :2]
        x, y = p[:, 0], p[:, 1]
        assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0               # counter-clockwise
        a, b = p, np.roll(p, -1, axis=0)

        def orient(o, q, r):
            return np.sign((q[..., 0] - o[..., 0]) * (r[..., 1] - o[..., 1])
                           - (q[..., 1] - o[..., 1]) * (r[..., 0] - o[..., 0]))
        A, B, C, D = a[:, None], b[:, None], a[None], b[None]
        crossing = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
        assert not crossing.any(), f"section z={s.poles[0, 2]} intersects itself"
        c = p.mean(axis=0)                          # seam: the plantar point below the centre
        start = s.evaluate(u0)[0, :2]
        assert start[1] < c[1] and abs(start[0] - c[0]) < 1.0


def test_mesh_is_watertight_with_outward_normals(lasts):
    _, last = lasts["running"]
    v, f = lm.last_mesh(last)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key, rev = e[:, 0] * len(v) + e[:, 1], e[:, 1] * len(v) + e[:, 0]
    assert len(np.unique(key)) == len(key) and np.isin(key, rev).all()
    tri = v[f]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert 600e3 < volume < 1400e3                  # mm^3: about a litre, and positive (outward)


def test_a_left_last_is_the_mirror(lasts):
    _, last = lasts["running"]
    left = last.mirrored()
    assert left.metadata["side"] == "left"
    assert left.metadata["landmarks"]["medial_ball"][0] < 0 < last.metadata["landmarks"]["medial_ball"][0]
    m = lm.measure_last(left)["measurements"]
    for key in ("ball_girth", "long_heel_girth", "ball_width", "last_bottom_length"):
        assert m[key] == pytest.approx(last.metadata[key], abs=0.1)
    p = left.sections[30].sample(100)[:, :2]
    assert 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]) > 0


def test_missing_foot_girths_come_from_the_base_proportions(grading):
    foot = lm.complete_foot({"foot_length": 250, "ball_girth": 240}, grading)
    assert foot["instep_girth"] == pytest.approx(251.3 * 240 / 250)
    assert foot["ball_width"] == pytest.approx(100 * 240 / 250)


@pytest.mark.parametrize("foot, match", [
    ({"foot_length": 400, "ball_girth": 250}, "not an adult foot"),
    ({"foot_length": 265}, "ball_girth is required"),
    ({"foot_length": 265, "ball_girth": 400}, "implausible"),
    ({"foot_length": 265, "ball_girth": 250, "ball_width": 30}, "implausible"),
])
def test_impossible_feet_are_refused(grading, foot, match):
    with pytest.raises(InputError, match=match):
        lm.construct_last(foot, load_shoe_type("running"), grading)


def test_bad_side_and_spacing(grading):
    st = load_shoe_type("running")
    with pytest.raises(InputError, match="side"):
        lm.construct_last({"foot_length": 265, "ball_girth": 250}, st, grading, side="middle")
    with pytest.raises(InputError, match="spacing"):
        lm.construct_last({"foot_length": 265, "ball_girth": 250}, st, grading, spacing=0.1)
