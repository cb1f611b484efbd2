"""Calibration recovers the simulated hardware (known only to the renderer) from images."""
import json

import numpy as np
import pytest

from LastWorkbench.core.scanning import calibration as cal
from LastWorkbench.core.scanning.render import SimHardware, simulated_calibration_images


def test_recovers_intrinsics_planes_frame_and_axis(cfg, sim_calibration):
    hw = SimHardware(cfg)
    c = sim_calibration
    ref = c.reference_mm
    for k, (u, h) in enumerate(zip(c.units, hw.units)):
        K, Kt = u.camera.K, h.camera.K
        assert abs(K[0, 0] / Kt[0, 0] - 1) < 0.003 and abs(K[1, 1] / Kt[1, 1] - 1) < 0.003
        assert np.abs(K[:2, 2] - Kt[:2, 2]).max() < 2.5
        R_wc, C = hw.camera_pose(k, ref)
        assert np.linalg.norm(u.t - C) < 0.5                     # camera centre, mm
        ang = np.degrees(np.arccos(np.clip((np.trace(u.R.T @ R_wc.T) - 1) / 2, -1, 1)))
        assert ang < 0.1
        # laser plane: compare in the global frame where the foot is (near the axis)
        n_w, d_w, _ = hw.laser(k, ref)
        n_g = u.R @ u.plane_n
        d_g = u.plane_d + n_g @ u.t
        assert np.degrees(np.arccos(abs(n_g @ n_w))) < 0.15
        probe = np.array([0.0, 33.0, 58.0])
        probe = probe + (d_w - n_w @ probe) * n_w                # a point on the true sheet
        assert abs(n_g @ probe - d_g) < 0.1                       # mm off the fitted plane
        rep = c.report["units"][k]
        assert rep["reprojection_px"] < 0.2 and rep["plane_rms_mm"] < 0.05
    ax = c.axis / np.linalg.norm(c.axis)
    assert np.degrees(np.arccos(ax @ hw.axis)) < 0.05
    assert abs(np.linalg.norm(c.axis) - 1) < 0.002


def test_save_load_round_trip_and_refusal(tmp_path, cfg, sim_calibration):
    p = tmp_path / "cal.json"
    cal.save(sim_calibration, p)
    back = cal.load(p, sim_calibration.report["thresholds"])
    for a, b in zip(back.units, sim_calibration.units):
        assert np.allclose(a.camera.K, b.camera.K) and np.allclose(a.R, b.R)
    strict = dict(sim_calibration.report["thresholds"], max_plane_rms_mm=1e-4)
    with pytest.raises(cal.CalibrationError, match=r"calibration refused: unit 0 laser plane residual"):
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
    one = dict(cfg, units=cfg["units"][:1])
    one["calibration"] = dict(cfg["calibration"], intrinsic_views=0)  # replaced below
    imgs = simulated_calibration_images(one, SimHardware(one), seed=3)
    imgs[0]["intrinsic"] = [np.zeros((480, 640), np.uint8)] * 10     # lens cap on
    with pytest.raises(cal.CalibrationError, match=r"chessboard found in 0 of 10 views"):
        cal.calibrate(one, imgs)


def test_noisy_images_fail_the_reprojection_threshold(cfg):
    one = dict(cfg, units=cfg["units"][:1])
    one["calibration"] = dict(cfg["calibration"], max_reprojection_px=0.05)
    imgs = simulated_calibration_images(one, SimHardware(one), noise_sigma=6.0, seed=4)
    with pytest.raises(cal.CalibrationError, match=r"reprojection error .* px > 0\.05 px"):
        cal.calibrate(one, imgs)


def test_rig_views_out_of_view_are_skipped_not_searched(cfg, sim_calibration):
    """A rig view the reference pose predicts to leave the image is skipped (a failed
    chessboard search costs a second): it could not have been detected anyway."""
    rep = sim_calibration.report["units"][0]
    skipped = rep["rig_out_of_view_mm"]
    assert skipped                  # this layout: unit 0's rig board leaves the image at +20 mm
    assert rep["rig_views"] + len(skipped) == len(cfg["calibration"]["stage_axis_offsets_mm"])
    one = dict(cfg, units=cfg["units"][:1])
    one["calibration"] = dict(cfg["calibration"], intrinsic_views=0, laser_views=0)
    rig_imgs = simulated_calibration_images(one, SimHardware(one))[0]["rig"]
    for o in skipped:
        assert cal.detect_corners(rig_imgs[o], one["calibration"]["rig"]["inner_corners"]) is None
