"""Calibration recovers the simulated hardware (known only to the renderer) from images."""
import json

import numpy as np
import pytest

from LastWorkbench.core.scanning import calibration as cal
from LastWorkbench.core.scanning.render import SimHardware, simulated_calibration_images


def _one_camera(cfg):
    """The scanner with unit 0's laser and its first camera only (a quick calibration)."""
    return dict(cfg, units=cfg["units"][:1], cameras=cfg["cameras"][:1])


def test_recovers_intrinsics_planes_frame_and_axis(cfg, sim_calibration):
    hw = SimHardware(cfg)
    c = sim_calibration
    ref = c.reference_mm
    assert len(c.cameras) == len(cfg["cameras"]) == 8
    for k, (u, h) in enumerate(zip(c.cameras, hw.cameras)):
        assert u.unit == h.unit == cfg["cameras"][k]["unit"]
        K, Kt = u.camera.K, h.camera.K
        assert abs(K[0, 0] / Kt[0, 0] - 1) < 0.003 and abs(K[1, 1] / Kt[1, 1] - 1) < 0.003
        assert np.abs(K[:2, 2] - Kt[:2, 2]).max() < 2.5
        R_wc, C = hw.camera_pose(k, ref)
        assert np.linalg.norm(u.t - C) < 0.5                     # camera centre, mm
        ang = np.degrees(np.arccos(np.clip((np.trace(u.R.T @ R_wc.T) - 1) / 2, -1, 1)))
        assert ang < 0.1
        # laser plane: compare in the global frame where the foot is (near the axis)
        n_w, d_w, _ = hw.laser(h.unit, ref)
        n_g = u.R @ u.plane_n
        d_g = u.plane_d + n_g @ u.t
        assert np.degrees(np.arccos(abs(n_g @ n_w))) < 0.15
        probe = np.array([0.0, 33.0, 58.0])
        probe = probe + (d_w - n_w @ probe) * n_w                # a point on the true sheet
        assert abs(n_g @ probe - d_g) < 0.1                       # mm off the fitted plane
        rep = c.report["cameras"][k]
        assert rep["reprojection_px"] < 0.2 and rep["plane_rms_mm"] < 0.05
    ax = c.axis / np.linalg.norm(c.axis)
    assert np.degrees(np.arccos(ax @ hw.axis)) < 0.05
    assert abs(np.linalg.norm(c.axis) - 1) < 0.002


def test_save_load_round_trip_and_refusal(tmp_path, cfg, sim_calibration):
    p = tmp_path / "cal.json"
    cal.save(sim_calibration, p)
    back = cal.load(p, sim_calibration.report["thresholds"])
    for a, b in zip(back.cameras, sim_calibration.cameras):
        assert np.allclose(a.camera.K, b.camera.K) and np.allclose(a.R, b.R) and a.unit == b.unit
    strict = dict(sim_calibration.report["thresholds"], max_plane_rms_mm=1e-4)
    with pytest.raises(cal.CalibrationError, match=r"calibration refused: camera 0 laser plane residual"):
        cal.load(p, strict)
    doc = json.loads(p.read_text())
    doc["report"]["axis"]["scale"] = 1.05
    p.write_text(json.dumps(doc))
    with pytest.raises(cal.CalibrationError, match=r"stage moves 1\.0500 mm per commanded mm"):
        cal.load(p, sim_calibration.report["thresholds"])
    p.write_text('{"format": "something else"}')
    with pytest.raises(cal.CalibrationError, match="not a scanner calibration"):
        cal.load(p)


def test_bad_images_are_refused_with_the_reason(cfg):
    one = _one_camera(cfg)
    one["calibration"] = dict(cfg["calibration"], intrinsic_views=0)  # replaced below
    imgs = simulated_calibration_images(one, SimHardware(one), seed=3)
    imgs[0]["intrinsic"] = [np.zeros((480, 640), np.uint8)] * 10     # lens cap on
    with pytest.raises(cal.CalibrationError, match=r"chessboard found in 0 of 10 views"):
        cal.calibrate(one, imgs)


def test_noisy_images_fail_the_reprojection_threshold(cfg):
    one = _one_camera(cfg)
    one["calibration"] = dict(cfg["calibration"], max_reprojection_px=0.05, intrinsic_views=8,
                              laser_views=2)
    imgs = simulated_calibration_images(one, SimHardware(one), noise_sigma=6.0, seed=4)
    with pytest.raises(cal.CalibrationError, match=r"reprojection error .* px > 0\.05 px"):
        cal.calibrate(one, imgs)


def test_rig_views_out_of_view_are_skipped_not_searched(cfg, sim_calibration):
    """A rig view the reference pose predicts to leave the image is skipped (a failed
    chessboard search costs a second): it could not have been detected anyway.  The scanner's
    own offsets (+-20 mm) keep every camera's board in view; at +-60 mm camera 0's board
    leaves the image on both sides (predicted from the reference view with its calibrated
    camera, as calibrate() does)."""
    for rep in sim_calibration.report["cameras"]:
        assert rep["rig_views"] == len(cfg["calibration"]["stage_axis_offsets_mm"])
        assert rep["rig_out_of_view_mm"] == []
    one = _one_camera(cfg)
    offsets = [-60.0, -20.0, 0.0, 20.0, 60.0]
    one["calibration"] = dict(cfg["calibration"], stage_axis_offsets_mm=offsets, intrinsic_views=0,
                              laser_views=0)
    rig = simulated_calibration_images(one, SimHardware(one))[0]["rig"]
    inner = one["calibration"]["rig"]["inner_corners"]
    ref = cal.detect_corners(rig[0.0], inner)
    camera = sim_calibration.cameras[0].camera
    in_view = cal._rig_in_view(camera, cal.rig_object_points(one, 0), ref, offsets, camera.size)
    assert [o for o in offsets if not in_view[o]] == [-60.0, 60.0]
    # the truth (the simulated hardware): the skipped boards do leave the image, so no
    # search could find them (and a failed search is the slow one, not run here); the
    # others are found
    hw = SimHardware(one)
    ref_mm = one["calibration"]["rig"]["reference_stage_mm"]
    obj = cal.rig_object_points(one, 0)
    for o in offsets:
        R_wc, C = hw.camera_pose(0, ref_mm + o)
        uv = hw.cameras[0].camera.project((obj - C) @ R_wc.T)
        inside = ((uv >= 0) & (uv <= np.array(camera.size) - 1)).all()
        assert inside == in_view[o], o
        if inside:
            assert cal.detect_corners(rig[o], inner) is not None
