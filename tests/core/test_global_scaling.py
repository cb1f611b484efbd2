"""4.1: segment-based global scaling of a standard last to a foot."""
import numpy as np
import pytest

from LastWorkbench.core.bspline import ClosedNurbs
from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.fit import fit_closed_section
from LastWorkbench.core.global_scaling import (FootSections, clip_below, global_scaling,
                                               hull_perimeter, plane_map, polygon_perimeter,
                                               section_measures, transform)
from LastWorkbench.core.lastmodel import StandardLast
from LastWorkbench.core import polar

from .shapes import ellipse

L = 260.0
FR = {"G": 0.18, "F": 0.41, "E": 0.635, "D": 0.725, "C": 0.78, "B": 0.9}


def _egg(z, a, b, lift=0.0):
    """A last-like closed section: an ellipse standing on y = lift, counter-clockwise from
    its plantar point."""
    p = ellipse(240, a, b)
    p = np.roll(p, -int(np.argmin(p[:, 1])), axis=0)
    return p + [0.0, b + lift]


def _stack(zs, a_of, b_of, lift=lambda z: 0.0):
    out = []
    for z in zs:
        r = fit_closed_section(_egg(z, a_of(z), b_of(z), lift(z)), 0.01)
        out.append(ClosedNurbs(np.c_[r.curve.poles, np.full(len(r.curve.poles), z)], r.curve.knots))
    return out


def _profile(z, length):
    """Half widths and heights of an egg-shaped body of a given length (the 'last')."""
    s = np.clip(z / length, 0.0, 1.0)
    shape = np.sqrt(np.clip(np.sin(np.pi * np.clip(s * 0.98 + 0.01, 0, 1)), 0, 1))
    return 20 + 25 * shape, 15 + 20 * shape


class _FootFit:
    """The bits of a ScanFit that FootSections reads."""
    def __init__(self, curves):
        zs = np.array([float(c.poles[0, 2]) for c in curves])
        axis = polar.common_axis(zs, np.array([polar.section_centroid(c) for c in curves]))

        class S:
            pass
        self.sections = []
        for c, z in zip(curves, zs):
            s = S()
            s.z = z
            s.shape_points = polar.shape_points(c, polar.axis_point(axis, z))[0]
            self.sections.append(s)


def _last(length=L, widen=1.0):
    zs = np.arange(3.0, length + 2.0, 3.0)
    secs = _stack(zs, lambda z: widen * _profile(z, length + 4)[0], lambda z: _profile(z, length + 4)[1])
    md = {"foot": {"foot_length": length}, "feature_fractions": FR, "side": "right",
          "landmarks": {"heel_point": [0.0, 30.0, 0.0], "toe_tip": [0.0, 20.0, length + 4.0]}}
    return StandardLast(secs, md, "egg last")


def _foot(length, widen=1.0):
    zs = np.arange(2.0, length - 1.0, 2.0)
    curves = _stack(zs, lambda z: widen * _profile(z, length)[0], lambda z: _profile(z, length)[1])
    return _FootFit(curves), {"I": 0.0, "A": length, **{k: v * length for k, v in FR.items()}}


def test_plane_map_is_piecewise_linear_and_keeps_the_toe_extension():
    lz = {"I": 0.0, "G": 45.0, "E": 160.0, "A": 250.0, "O'": 265.0}
    fz = {"I": 0.0, "G": 50.0, "E": 170.0, "A": 262.0, "O'": 277.0}
    f, names = plane_map(lz, fz)
    assert names == ["I", "G", "E", "A", "O'"]
    assert np.allclose(f([0.0, 45.0, 160.0, 250.0, 265.0]), [0, 50, 170, 262, 277])
    assert f(100.0) == pytest.approx(50 + 55 * 120 / 115)      # inside the G-E segment
    assert f(260.0) == pytest.approx(272.0)                    # toe extension: same length
    with pytest.raises(LastWBError, match="out of order"):
        plane_map({"I": 0.0, "G": 50.0, "E": 40.0}, fz)


def test_measures_and_clip():
    sq = np.array([[0, 0], [10, 0], [10, 20], [0, 20]], float)
    assert polygon_perimeter(sq) == pytest.approx(60.0)
    assert hull_perimeter(np.vstack([sq, [[5, 10]]])) == pytest.approx(60.0)
    c = clip_below(sq, 8.0)
    assert c[:, 1].max() == pytest.approx(8.0) and hull_perimeter(c) == pytest.approx(36.0)
    g, wp, wm, h = section_measures(sq, sole_height=5.0, bx=4.0)
    assert (g, wp, wm, h) == pytest.approx((60.0, 6.0, 4.0, 20.0))


def test_transform_keeps_the_bottom_point_and_scales_about_it():
    p = _egg(0, 30, 20)
    a = p.mean(axis=0)
    b = p[0]
    q = transform(p, a, b, (0.0, 10.0, 10.0, -5.0), 25.0)
    assert np.allclose(q[0], b)
    assert np.ptp(q[:, 0]) == pytest.approx(1.10 * np.ptp(p[:, 0]), rel=1e-6)
    assert np.ptp(q[:, 1]) == pytest.approx(0.95 * np.ptp(p[:, 1]), rel=1e-6)
    q = transform(p, a, b, (0.0, 10.0, 0.0, 0.0), 25.0)     # one side only (a bunion's)
    assert q[:, 0].max() - b[0] == pytest.approx(1.1 * (p[:, 0].max() - b[0]), rel=1e-6)
    assert q[:, 0].min() == pytest.approx(p[:, 0].min())
    q = transform(p, a, b, (4.0, 0.0, 0.0, 0.0), 25.0)    # the fullness: 1 mm radial, bottom kept
    assert np.allclose(q[0], b)
    assert polygon_perimeter(q) > polygon_perimeter(p) + 5.0


def test_same_foot_leaves_the_last_alone():
    last = _last()
    fit, fz = _foot(L)
    r = global_scaling(last, FootSections(fit), fz, L, deltas={})
    assert np.abs(r.params).max() < 1.0                        # per cent
    for old, new in zip(last.sections, r.sections):
        d = np.linalg.norm(old.sample(200)[:, :2] - new.sample(200)[:, :2], axis=1)
        assert d.max() < 0.5
    assert np.allclose(r.z, last.z)


def test_longer_wider_foot_moves_planes_and_meets_the_anchored_change():
    last = _last()
    fit, fz = _foot(L * 1.04, widen=1.06)
    r = global_scaling(last, FootSections(fit), fz, L * 1.04,
                       deltas={"ball_girth": 8.0, "ball_width": 5.0, "waist_girth": 6.0,
                               "instep_girth": 6.0, "short_heel_girth": 4.0, "long_heel_girth": 5.0})
    # sections go to the foot's planes: the last's ball section to the foot's ball
    inside = r.z_last <= L
    assert np.allclose(r.z[inside], 1.04 * r.z_last[inside])
    assert r.z[-1] - fz["A"] == pytest.approx(r.z_last[-1] - L, abs=1e-6)   # toe extension kept
    # the weighted sections meet their girth targets closely; the result is smooth along z
    w = r.weights[:, 0] > 0.9
    assert np.abs(r.measures[w, 0] - r.targets[w, 0]).max() < 1.5
    assert np.abs(np.diff(r.params, 2, axis=0)).max() < 1.0
    # the toe extension keeps the last foot-covered section's parameters (toe style)
    beyond = r.z > fz["A"]
    assert beyond.any() and np.allclose(r.params[beyond], r.params[~beyond][-1])
    assert r.max_fit_deviation < 0.5
    # the stage times are reported; their targets are in make bench (customize_bench.py):
    # a timed assert here failed CI at 2.7 s on a loaded 2-core machine
    assert {"solve", "refit"} <= set(r.timings_s) and r.timings_s["solve"] > 0


def test_foot_too_short_for_the_last():
    last = _last()
    fit, fz = _foot(L)
    fz2 = {k: v * 0.01 for k, v in fz.items()}
    with pytest.raises(LastWBError):
        global_scaling(last, FootSections(fit), fz2, L * 0.01, deltas={})


def test_refit_holds_a_tiny_knot_span():
    """A standard section with knots 0.01 mm apart refits without a spike: every span gets
    its own samples (evenly spaced samples over the period left such spans empty once,
    and a pole held by nothing shot 200 mm out)."""
    from LastWorkbench.core.global_scaling import refit_transformed
    base = fit_closed_section(ellipse(), 0.02).curve
    k = base.knots.copy()
    tiny = np.sort(np.r_[k, k[3] + 0.01, k[3] + 0.02, k[3] + 0.03])
    c = ClosedNurbs(fit_closed_section(ellipse(), 0.02).curve.evaluate(
        tiny[:-1] + 0.5 * np.diff(tiny))[:, :2], tiny, 3)
    new, dev = refit_transformed(c, lambda p: 1.02 * p)
    assert dev < 0.01
    dense = new.sample(4000)
    assert np.abs(dense).max() < 1.02 * 55.0
