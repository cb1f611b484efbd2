"""4.3: V smoothing of the shape points and the surface control net."""
import numpy as np
import pytest
from scipy.interpolate import BSpline

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.fit import fit_closed_section
from LastWorkbench.core.polar import common_axis, section_centroid
from LastWorkbench.core.skin import shape_point_grid, skin
from LastWorkbench.core.bspline import ClosedNurbs

from .shapes import ellipse


def ellipsoid_sections(spacing=2.0, a=50.0, b=30.0, c=130.0):
    curves = []
    for z in np.arange(4.0, 2 * c - 3, spacing):
        s = np.sqrt(1 - ((z - c) / c) ** 2)
        r = fit_closed_section(ellipse(360, a * s, b * s), 0.005)
        curves.append(ClosedNurbs(np.c_[r.curve.poles, np.full(len(r.curve.poles), z)], r.curve.knots))
    return curves


def test_net_reproduces_an_ellipsoid():
    curves = ellipsoid_sections()
    z = np.array([c.poles[0, 2] for c in curves])
    axis = common_axis(z, np.array([section_centroid(c)[:2] for c in curves]))
    grid = shape_point_grid(curves, axis)
    net = skin(grid, v_tolerance=0.05)
    assert net.max_v_deviation <= 0.05
    assert net.poles.shape[1] == 180 and net.poles.shape[2] == 3
    # the surface's V rows at the section heights lie on the ellipsoid
    t = np.repeat(net.v_knots, net.v_mults)
    rows = BSpline(t, net.poles.reshape(len(net.poles), -1), 3)(z).reshape(grid.shape)
    s = np.sqrt(1 - ((z - 130) / 130) ** 2)[:, None]
    err = np.hypot(rows[..., 0] / (50 * s), rows[..., 1] / (30 * s)) - 1
    assert np.abs(err[5:-5]).max() < 2e-3
    # ends are planar (one z per end row): the document layer caps them flat
    assert np.ptp(net.poles[0, :, 2]) < 1e-9 and np.ptp(net.poles[-1, :, 2]) < 1e-9


def test_smoothing_removes_section_to_section_noise():
    curves = ellipsoid_sections(spacing=2.0)
    rng = np.random.default_rng(4)
    z = np.array([c.poles[0, 2] for c in curves])
    axis = common_axis(z, np.zeros((len(z), 2)))
    grid = shape_point_grid(curves, axis)
    noisy = grid.copy()
    noisy[:, :, :2] += rng.normal(0, 0.05, noisy[:, :, :2].shape)
    net = skin(noisy, v_tolerance=0.3)
    t = np.repeat(net.v_knots, net.v_mults)
    rows = BSpline(t, net.poles.reshape(len(net.poles), -1), 3)(z).reshape(grid.shape)
    mid = slice(10, -10)
    assert np.sqrt(np.mean((rows[mid] - grid[mid]) ** 2)) < 0.6 * np.sqrt(np.mean((noisy[mid] - grid[mid]) ** 2))


def test_skin_refuses_bad_grids():
    with pytest.raises(LastWBError, match="at least"):
        skin(np.zeros((3, 180, 3)))
    g = np.zeros((10, 180, 3))
    g[:, :, 2] = np.arange(10)[::-1, None]
    with pytest.raises(LastWBError, match="increasing z"):
        skin(g)


def test_worst_row_at_the_toe_end_gets_knots():
    # the toe tip: the radius collapses in the last millimetres (regression: IndexError)
    curves = ellipsoid_sections(spacing=2.0)
    z = np.array([c.poles[0, 2] for c in curves])
    grid = shape_point_grid(curves, common_axis(z, np.zeros((len(z), 2))))
    grid[-1, :, :2] *= 0.3
    net = skin(grid, v_tolerance=0.1)
    assert net.max_v_deviation < 1.0


def test_ends_close_on_the_end_points():
    """skin(ends=...) closes the net on the heel and toe points: the end rows are the
    points themselves (degenerate), the rows before them lie in the plane across the
    axis through the point (a rounded end), and the cap joins the net with G1."""
    curves = ellipsoid_sections()
    z = np.array([c.poles[0, 2] for c in curves])
    axis = common_axis(z, np.array([section_centroid(c)[:2] for c in curves]))
    grid = shape_point_grid(curves, axis)
    heel, toe = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 260.0])
    open_net = skin(grid, v_tolerance=0.05)
    net = skin(grid, v_tolerance=0.05, ends=(heel, toe))
    assert net.capped == (True, True)
    assert len(net.poles) == len(open_net.poles) + 6
    assert np.allclose(net.poles[0], heel) and np.allclose(net.poles[-1], toe)
    assert np.allclose(net.poles[1, :, 2], heel[2]) and np.allclose(net.poles[-2, :, 2], toe[2])
    # G1: the cap's first inner row continues the net's end tangent
    for a, b, c in ((net.poles[-5], net.poles[-4], net.poles[-3]), (net.poles[4], net.poles[3], net.poles[2])):
        t0, t1 = b - a, c - b
        cos = np.sum(t0 * t1, axis=1) / np.linalg.norm(t0, axis=1) / np.linalg.norm(t1, axis=1)
        assert cos.min() > 1 - 1e-9
    t = np.repeat(net.v_knots, net.v_mults)
    assert t[0] == pytest.approx(0.0) and t[-1] == pytest.approx(260.0)
    # the knot at each join has multiplicity degree (C0 in parameter, G1 by the poles)
    assert net.v_mults[1] == 3 and net.v_mults[-2] == 3
