"""Shape points: 180 polar samples about the common axis (paper 3.1, last paragraph)."""
import numpy as np

from LastWorkbench.core import polar
from LastWorkbench.core.bspline import ClosedNurbs
from LastWorkbench.core.fit import fit_closed_section

from .shapes import ellipse, superellipse


def test_shape_points_of_an_ellipse_are_exact():
    r = fit_closed_section(ellipse(720, 50, 30) + [3.0, 40.0], tolerance=0.001)
    centre = np.array([3.0, 40.0])
    pts, u, radii = polar.shape_points(r.curve, centre)
    th = polar.angles()
    assert len(pts) == 180 and np.allclose(np.diff(th), np.radians(2))
    assert np.allclose(np.arctan2(*(pts - centre).T[::-1]), np.angle(np.exp(1j * th)), atol=1e-9)
    exact = 1 / np.sqrt((np.cos(th) / 50) ** 2 + (np.sin(th) / 30) ** 2)
    assert np.abs(radii - exact).max() < 0.002
    assert np.abs(pts - r.curve.evaluate(u)[:, :2]).max() < 1e-9   # on the curve itself
    assert radii[0] == np.abs(pts[0, 1] - 40.0)                     # angle 0 points down


def test_farthest_crossing_for_a_section_not_star_shaped():
    # a kidney: rays from the centre cross it three times on one side
    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    rr = 40 + 25 * np.cos(2 * th)
    q = np.c_[rr * np.cos(th), 0.6 * rr * np.sin(th) - 18 * np.cos(th) ** 2]
    r = fit_closed_section(q, 0.01)
    pts, u, radii = polar.shape_points(r.curve, np.array([0.0, 0.0]))
    dense = r.curve.sample(20000)[:, :2]
    nxt = np.roll(dense, -1, axis=0)
    for j in range(180):
        d = np.array([np.cos(polar.angles()[j]), np.sin(polar.angles()[j])])
        c0 = dense[:, 0] * d[1] - dense[:, 1] * d[0]
        c1 = nxt[:, 0] * d[1] - nxt[:, 1] * d[0]
        hit = (np.sign(c0) != np.sign(c1)) & (dense @ d > 0)
        t = c0[hit] / (c0[hit] - c1[hit])
        far = ((dense[hit] + t[:, None] * (nxt[hit] - dense[hit])) @ d).max()
        assert abs(radii[j] - far) < 1e-3


def test_common_axis_follows_the_centroids():
    z = np.arange(10, 250, 10.0)
    cents = np.c_[0.02 * z, 30 - 0.05 * z + 1e-4 * z ** 2]      # smooth: the filter keeps it
    ax = polar.common_axis(z, cents)
    assert np.allclose([polar.axis_point(ax, zz) for zz in z], cents, atol=0.02)   # a curved axis moves by 1e-2 mm
    noisy = cents + np.random.default_rng(0).normal(0, 0.5, cents.shape)
    smooth = np.array([polar.axis_point(polar.common_axis(z, noisy), zz) for zz in z])
    assert np.abs(np.diff(smooth, 2, axis=0)).max() < np.abs(np.diff(noisy, 2, axis=0)).max() / 2
    c = ClosedNurbs(np.c_[superellipse(8), np.zeros(8)], np.linspace(0, 8, 9))
    assert np.allclose(polar.section_centroid(c)[:2], 0.0, atol=1e-9)
