"""Triangulation is exact: pixel rays through a distorting lens meet the laser plane where
the surface points were."""
import cv2
import numpy as np

from LastWorkbench.core.scanning.triangulation import (CameraModel, UnitGeometry, angular_gap_deg,
                                                       clean_section, plane_from_points,
                                                       section_closure, triangulate_pixels,
                                                       unit_points)

CAM = CameraModel([[1500, 0, 318.2], [0, 1497, 241.7], [0, 0, 1]],
                  [-0.12, 0.10, 0.0005, -0.0003, 0.0], (640, 480))


def _plane_in_camera():
    n = np.array([0.1, -0.6, 0.3])
    n /= np.linalg.norm(n)
    p0 = np.array([5.0, 10.0, 300.0])
    return n, float(n @ p0), p0


def test_plane_points_exact():
    n, d, p0 = _plane_in_camera()
    e1 = np.cross(n, [1, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    g = np.random.default_rng(0).uniform(-40, 40, (500, 2))
    pts = p0 + g[:, :1] * e1 + g[:, 1:] * e2
    uv = CAM.project(pts)
    back = triangulate_pixels(uv, CAM, (n, d))
    assert np.abs(back - pts).max() < 1e-6


def test_cylinder_section_exact_in_global_frame():
    """A cylinder about the stage axis cut by the laser sheet, seen by a moved carriage."""
    n, d, p0 = _plane_in_camera()
    R = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    t = np.array([10.0, -20.0, 5.0])
    axis = np.array([0.9998, 0.01, -0.005])
    unit = UnitGeometry(CAM, R, t, n, d)
    # the laser plane in the global frame at stage offset s: n_g.p = d_g
    s_mm, ref = 37.0, 12.0
    n_g = R @ n
    o = t + (s_mm - ref) * axis
    d_g = d + n_g @ o
    # cylinder of radius 40 about a line through c0 along e, cut by that plane
    e = n_g + 0.2 * np.cross(n_g, [0.0, 0.0, 1.0])   # an axis oblique to the sheet
    e /= np.linalg.norm(e)
    c0 = o + R @ p0
    a = np.cross(e, [1, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(e, a)
    th = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circ = c0 + 20 * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))
    lam = (d_g - circ @ n_g) / (e @ n_g)             # slide along the cylinder onto the plane
    pts = circ + lam[:, None] * e
    pc = (pts - o) @ R                               # global -> camera
    uv_all = CAM.project(pc)
    front = (pc[:, 2] > 50) & (uv_all >= 0).all(axis=1) & (uv_all <= [639, 479]).all(axis=1)
    assert front.sum() > 50                          # the section is in view
    uv = uv_all[front]
    g, ok = unit_points(uv, unit, s_mm, ref, axis)
    assert ok.all()
    assert np.abs(g - pts[front]).max() < 1e-6
    r = np.linalg.norm(np.cross(g - c0, e), axis=1)
    assert np.abs(r - 20).max() < 1e-6


def test_plane_fit_and_gap():
    rng = np.random.default_rng(1)
    p = np.c_[rng.uniform(-50, 50, (200, 2)), np.zeros(200)] + [0, 0, 7]
    n, d, rms = plane_from_points(p)
    assert abs(abs(n[2]) - 1) < 1e-12 and abs(abs(d) - 7) < 1e-9 and rms < 1e-9
    th = np.radians(np.r_[0:100:2, 130:360:2])        # a 30 degree gap
    ring = np.c_[np.zeros(len(th)), 30 * np.cos(th), 30 * np.sin(th)]
    assert abs(angular_gap_deg(ring, np.zeros(3), [1, 0, 0]) - 32) < 1e-6


def test_clean_section_drops_strays():
    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    ring = np.c_[np.zeros(len(th)), 30 * np.cos(th), 30 * np.sin(th)]
    ring += np.random.default_rng(2).normal(0, 0.02, ring.shape)
    bad = ring[[10, 200, 500]] * 1.05                 # 1.5 mm off the curve
    far = np.array([[0.0, 150.0, 0.0]])               # outside the working radius
    P = np.vstack([ring, bad, far])
    keep = clean_section(P, np.zeros(len(P)), [1, 0, 0], np.zeros(3), max_radius=95)
    assert keep[:720].mean() > 0.99
    assert not keep[720:].any()


def test_section_closure_angle_and_arc():
    """The largest angular gap about the centroid and its arc: a ring of radius 30 about an
    axis oblique to x, with two opposite 21 degree gaps (so its centroid stays at its centre),
    has a 21 degree gap 30 * 21 deg = 11 mm long."""
    th = np.radians(np.r_[0:100:1, 120:280:1, 300:360:1])
    axis = np.array([1.0, 0.2, -0.1])
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [0, 0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    ring = 30 * (np.outer(np.cos(th), e1) + np.outer(np.sin(th), e2)) + [5.0, -3.0, 40.0]
    ring += np.outer(np.random.default_rng(3).uniform(-0.5, 0.5, len(th)), axis)   # two sheets
    deg, mm = section_closure(ring, axis)
    assert abs(deg - 21.0) < 0.3 and abs(mm - 30 * np.radians(21.0)) < 0.3
    assert section_closure(ring[:2], axis) == (360.0, float("inf"))
    small = ring / 10                               # the same gap at a tip: a tenth as long
    assert abs(section_closure(small, axis)[1] - mm / 10) < 0.05


def test_sheet_shifts_bring_the_sheets_together():
    """Sheets 3.1 mm apart along the axis (as built) come within one spacing less a
    quarter of it, each moved by whole steps; the most common shift is none."""
    from LastWorkbench.core.scanning.triangulation import sheet_shifts
    pos = np.array([-2.27, -1.08, -0.64, 0.82])
    k, r = sheet_shifts(pos, 2.0)
    assert k.dtype.kind == "i" and np.allclose(pos + 2.0 * k - r, (pos + 2.0 * k - r)[0])
    assert np.ptp(r) < 1.0 and np.ptp(pos) > 3.0
    assert np.median(k) == 0
    rng = np.random.default_rng(3)
    for _ in range(200):                             # any build: at most h (1 - 1/n) apart
        p = rng.normal(0, 2.0, rng.integers(2, 7))
        k, r = sheet_shifts(p, 2.0)
        assert np.ptp(r) <= 2.0 * (1 - 1 / len(p)) + 1e-9
    k, r = sheet_shifts(np.array([0.1, -0.2, 0.3, 0.0]), 2.0)   # already together: unchanged
    assert not k.any()


def test_sheet_positions_from_calibrated_planes():
    """Where each camera's sheet crosses the stage axis line: the plane x = 3 (global),
    seen from a camera rotated and moved, crosses it at 3 whatever the camera."""
    from LastWorkbench.core.scanning.triangulation import sheet_positions
    R = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    t = np.array([10.0, -20.0, 5.0])
    n_g, d_g = np.array([1.0, 0.0, 0.0]), 3.0
    n_c = R.T @ n_g                                  # the same plane in the camera frame
    d_c = d_g - n_g @ t
    unit = UnitGeometry(CAM, R, t, n_c, d_c)
    at = sheet_positions([unit, unit], [1.0, 0.0, 0.0], [0.0, 33.0, 58.0])
    assert np.allclose(at, 3.0)
