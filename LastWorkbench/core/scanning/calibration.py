"""Scanner calibration from chessboard images: intrinsics, laser planes, global frame, stage axis.

The Horus recipe (findChessboardCorners + cornerSubPix + calibrateCamera; laser plane
from stripe points on boards posed by solvePnP), extended to several units of a laser and
one or two cameras:

- intrinsics: each camera's K and distortion from boards held in front of it;
- laser plane: the unit's sheet in each of its cameras' frames, from stripe points on
  posed boards (only on white squares: a black/white edge under the stripe biases its centre);
- global frame: a rig of boards at machined, known poses, one per unit facing its
  cameras, seen with the stage at a reference position; the rig's frame is the scanner's
  global frame;
- stage axis: the same rig seen at several stage positions; each camera centre moves
  along the axis by the commanded distance, a line fit gives the axis (and its scale).

Each step reports its error, and a calibration whose reprojection error, plane residual
or axis residual exceeds the config's thresholds is refused with the reason.
"""
import datetime
import json
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..atomic import atomic_open
from ..blas import small_problems
from ..errors import LastWBError
from .render import board_object_points, rig_board_pose
from .stripe import StripeParams, extract, laser_difference
from .triangulation import CameraModel, UnitGeometry, intersect_plane, plane_from_points

FORMAT = "lastworkbench-scanner-calibration"


class CalibrationError(LastWBError):
    """Calibration failed or is not good enough to scan with."""


_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def detect_corners(img, inner):
    """Sub-pixel inner corners (N, 2) of a chessboard in OpenCV order, or None.

    The 180-degree ambiguity of the corner order is resolved by colour: the square
    diagonally before corner 0 is dark on our boards (an odd x even corner count makes
    the two orders differ in colour), so the global frame cannot flip.
    """
    g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    found, c = cv2.findChessboardCorners(g, tuple(inner), flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                         | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), _SUBPIX).reshape(-1, 2)
    cols = inner[0]
    p0, p1, pr = c[0], c[1], c[cols]
    probe = p0 - 0.5 * (p1 - p0) - 0.5 * (pr - p0)
    x, y = int(round(probe[0])), int(round(probe[1]))
    q = c[-1] + 0.5 * (c[-1] - c[-2]) + 0.5 * (c[-1] - c[-1 - cols])
    x2, y2 = int(round(q[0])), int(round(q[1]))
    h, w = g.shape
    if 0 <= x < w and 0 <= y < h and 0 <= x2 < w and 0 <= y2 < h and g[y, x] > g[y2, x2]:
        c = c[::-1].copy()
    return c.astype(np.float64)


@dataclass
class Intrinsics:
    camera: CameraModel
    rms_px: float
    views: int
    per_view_px: list = field(default_factory=list)


def calibrate_intrinsics(images, inner, square, size, where="camera", min_views=8):
    """K and distortion of one camera from chessboard views (cv2.calibrateCamera)."""
    obj = board_object_points(inner, square).astype(np.float32)
    objs, imgs = [], []
    for im in images:
        c = detect_corners(im, inner)
        if c is not None:
            objs.append(obj)
            imgs.append(c.astype(np.float32).reshape(-1, 1, 2))
    if len(objs) < min_views:
        raise CalibrationError(where, f"chessboard found in {len(objs)} of {len(images)} views; "
                                      f"at least {min_views} needed")
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(objs, imgs, tuple(size), None, None)
    per = []
    for o, i, rv, tv in zip(objs, imgs, rvecs, tvecs):
        pr, _ = cv2.projectPoints(o, rv, tv, K, dist)
        per.append(float(np.sqrt(np.mean(np.sum((pr - i) ** 2, axis=2)))))
    return Intrinsics(CameraModel(K, dist.ravel()[:5], size), float(rms), len(objs), per)


def board_pose(camera, img, inner, square, obj=None, corners=None):
    """solvePnP pose of a board (R board->camera, t) and its reprojection RMS, or None.

    corners: the board's corners when already detected (img is then not looked at)."""
    c = detect_corners(img, inner) if corners is None else corners
    if c is None:
        return None
    o = board_object_points(inner, square) if obj is None else obj
    ok, rv, tv = cv2.solvePnP(o, c, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    pr, _ = cv2.projectPoints(o, rv, tv, camera.K, camera.dist)
    err = float(np.sqrt(np.mean(np.sum((pr.reshape(-1, 2) - c) ** 2, axis=1))))
    return cv2.Rodrigues(rv)[0], tv.ravel(), err, c


@dataclass
class LaserPlane:
    n: np.ndarray
    d: float
    rms_mm: float
    points: int
    views: int


def calibrate_laser_plane(camera, pairs, inner, square, stripe=None, where="laser",
                          min_views=2):
    """The laser sheet (n.p = d, camera frame) from (laser-on, laser-off) board images."""
    sp = stripe or StripeParams(threshold=10)
    pts, views = [], 0
    for on, off in pairs:
        pose = board_pose(camera, off, inner, square)
        if pose is None:
            continue
        R, t, _, c = pose
        g_off = off if off.ndim == 2 else cv2.cvtColor(off, cv2.COLOR_BGR2GRAY)
        hull = cv2.convexHull(c.astype(np.float32)).reshape(-1, 2)
        mask = np.zeros(g_off.shape, np.uint8)
        cv2.fillConvexPoly(mask, np.rint(hull).astype(np.int32), 1)
        white = g_off >= 0.6 * np.percentile(g_off[mask > 0], 95)
        white = cv2.erode(white.astype(np.uint8), np.ones((2 * sp.window_px + 3, 3), np.uint8))
        s = extract(laser_difference(on, off), on, sp, mask=(mask > 0) & (white > 0))
        if len(s.uv) < 20:
            continue
        n = R[:, 2]
        p = intersect_plane(camera.rays(s.uv), n, float(n @ t))
        p = p[np.isfinite(p).all(axis=1)]
        if len(p):
            pts.append(p)
            views += 1
    if views < min_views:
        raise CalibrationError(where, f"laser stripe found on {views} posed boards; "
                                      f"at least {min_views} needed")
    allp = np.vstack(pts)
    keep = np.ones(len(allp), bool)
    for _ in range(3):                                  # robust: drop stripe points off the sheet
        n, d, _ = plane_from_points(allp[keep])
        res = allp @ n - d
        s = 1.4826 * np.median(np.abs(res[keep])) + 1e-9
        keep = np.abs(res) <= max(4 * s, 0.01)
    n, d, rms = plane_from_points(allp[keep])
    spread = np.linalg.svd(allp[keep] - allp[keep].mean(0), compute_uv=False)
    if spread[1] / np.sqrt(keep.sum()) < 3.0:          # second spread under 3 mm RMS
        raise CalibrationError(where, "laser points lie on one line: pose the board at "
                                      "different tilts")
    if n[2] > 0:                                        # normal away from the camera
        n, d = -n, -d
    return LaserPlane(n, float(d), float(rms), int(keep.sum()), views)


def rig_object_points(cfg, j):
    """Corners of unit j's rig board in the global frame."""
    rig = cfg["calibration"]["rig"]
    R, o = rig_board_pose(cfg, j)
    return board_object_points(rig["inner_corners"], rig["square_mm"]) @ R.T + o


def camera_in_global(camera, img, cfg, k, where="rig", corners=None):
    """Camera k's pose in the global (rig) frame: (R camera->global, centre, RMS px)."""
    rig = cfg["calibration"]["rig"]
    j = cfg["cameras"][k]["unit"]
    pose = board_pose(camera, img, rig["inner_corners"], rig["square_mm"], rig_object_points(cfg, j),
                      corners)
    if pose is None:
        raise CalibrationError(where, f"camera {k}: rig board not found in the image")
    R, t, err, _ = pose
    return R.T, -R.T @ t, err


def refine_rig(cams, views, objs, axis0):
    """Joint fit of every camera's pose and the stage axis to all rig views (a small bundle
    adjustment): the rig seen from a carriage moved by delta along the axis is the rig
    shifted by -delta * axis, so all views of a camera act as one 3D target.

    cams: CameraModel per camera; views: per camera {delta: corners (N, 2)}; objs: per
    camera the corner points (N, 3) of the rig board it sees, in the global frame.  Returns (R cam->global, centres, axis,
    RMS px, axis residual RMS mm).
    """
    from scipy.optimize import least_squares
    x0 = []
    for k, cam in enumerate(cams):
        d0 = 0.0 if 0.0 in views[k] else sorted(views[k])[0]
        o = objs[k] - d0 * axis0
        ok, rv, tv = cv2.solvePnP(o, views[k][d0], cam.K, cam.dist)
        x0 += list(rv.ravel()) + list(tv.ravel())
    x0 = np.r_[x0, axis0]

    def resid(x):
        a = x[-3:]
        out = []
        for k, cam in enumerate(cams):
            rv, tv = x[6 * k:6 * k + 3], x[6 * k + 3:6 * k + 6]
            for d, c in views[k].items():
                pr, _ = cv2.projectPoints(objs[k] - d * a, rv, tv, cam.K, cam.dist)
                out.append((pr.reshape(-1, 2) - c).ravel())
        return np.concatenate(out)

    sol = least_squares(resid, x0, method="lm", x_scale="jac")
    r = sol.fun.reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))
    Rs, Cs = [], []
    for k in range(len(cams)):
        R = cv2.Rodrigues(sol.x[6 * k:6 * k + 3])[0]
        t = sol.x[6 * k + 3:6 * k + 6]
        Rs.append(R.T)
        Cs.append(-R.T @ t)
    return Rs, Cs, sol.x[-3:], rms


@dataclass
class Calibration:
    cameras: list                     # UnitGeometry per camera (its unit's laser plane)
    axis: np.ndarray                  # stage motion per commanded mm, global frame
    reference_mm: float               # stage position at which R, t hold
    report: dict = field(default_factory=dict)

    def to_dict(self):
        return {
            "format": FORMAT, "version": 1,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "frame": "global = calibration rig frame; p = R p_cam + t + (stage - reference_mm) * axis",
            "reference_mm": self.reference_mm,
            "axis": np.asarray(self.axis).tolist(),
            "cameras": [{"unit": int(u.unit), "camera": u.camera.to_dict(),
                         "R": np.asarray(u.R).tolist(), "t": np.asarray(u.t).tolist(),
                         "plane": {"n": np.asarray(u.plane_n).tolist(), "d": float(u.plane_d)}}
                        for u in self.cameras],
            "report": self.report,
        }

    @classmethod
    def from_dict(cls, doc, where="calibration"):
        if doc.get("format") != FORMAT:
            raise CalibrationError(where, f"not a scanner calibration (format {doc.get('format')!r})")
        try:
            cams = [UnitGeometry(CameraModel.from_dict(u["camera"]), np.asarray(u["R"], float),
                                 np.asarray(u["t"], float), np.asarray(u["plane"]["n"], float),
                                 float(u["plane"]["d"]), int(u["unit"])) for u in doc["cameras"]]
            return cls(cams, np.asarray(doc["axis"], float), float(doc["reference_mm"]),
                       doc.get("report", {}))
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(where, f"calibration file is incomplete ({exc})") from None


def check(report, thresholds, where="calibration"):
    """Refuse a calibration whose errors exceed the thresholds: the reason, one line."""
    t = thresholds
    bad = []
    for u in report.get("cameras", []):
        i = u["camera"]
        if u["reprojection_px"] > t["max_reprojection_px"]:
            bad.append(f"camera {i} reprojection error {u['reprojection_px']:.3f} px > "
                       f"{t['max_reprojection_px']} px")
        if u["plane_rms_mm"] > t["max_plane_rms_mm"]:
            bad.append(f"camera {i} laser plane residual {u['plane_rms_mm']:.3f} mm > "
                       f"{t['max_plane_rms_mm']} mm")
        if u.get("rig_px", 0) > t["max_reprojection_px"]:
            bad.append(f"camera {i} rig reprojection {u['rig_px']:.3f} px > {t['max_reprojection_px']} px")
    ax = report.get("axis")
    if ax:
        if ax["rms_mm"] > t["max_axis_rms_mm"]:
            bad.append(f"stage axis residual {ax['rms_mm']:.3f} mm > {t['max_axis_rms_mm']} mm")
        if abs(ax["scale"] - 1) > t["max_axis_scale_error"]:
            bad.append(f"stage moves {ax['scale']:.4f} mm per commanded mm (steps/mm wrong?)")
    if bad:
        raise CalibrationError(where, "calibration refused: " + "; ".join(bad))


def save(calib, path):
    with atomic_open(path, "w") as fh:
        json.dump(calib.to_dict(), fh, indent=1)


def load(path, thresholds=None):
    """Read a calibration; with thresholds, refuse one whose recorded errors exceed them."""
    where = str(path)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        raise CalibrationError(where, "calibration file not found") from None
    except (OSError, ValueError) as exc:
        raise CalibrationError(where, f"cannot read calibration: {exc}") from None
    cal = Calibration.from_dict(doc, where)
    if thresholds:
        check(cal.report, thresholds, where)
    return cal


def calibrate(cfg, images, progress=None, where="calibration"):
    """Whole calibration from image sets, one dict per camera (cfg['cameras']):

    {"intrinsic": [img...], "laser": [(on, off)...], "rig": {stage_offset_mm: img}}
    (rig offsets relative to calibration.rig.reference_stage_mm, 0 included).
    """
    with small_problems():                  # small solves: OpenBLAS threads only spin
        return _calibrate(cfg, images, progress, where)


def _calibrate(cfg, images, progress, where):
    cc = cfg["calibration"]
    inner, sq = cc["chessboard"]["inner_corners"], cc["chessboard"]["square_mm"]
    size = tuple(cfg["camera"]["image_size"])
    sp = StripeParams.from_config({**cfg["stripe"], "threshold": 10, "method": "centroid"})
    units, rep_units, axes, cams, views, objs = [], [], [], [], [], []
    n = len(images)
    if len(images) != len(cfg["cameras"]):
        raise CalibrationError(where, f"image sets of {len(images)} cameras; the config has "
                                      f"{len(cfg['cameras'])}")
    for k, im in enumerate(images):
        j = cfg["cameras"][k]["unit"]
        w = f"{where}: camera {k} (unit {j})"
        intr = calibrate_intrinsics(im["intrinsic"], inner, sq, size, w, cc.get("min_views", 8))
        cam = intr.camera
        plane = calibrate_laser_plane(cam, im["laser"], inner, sq, sp, w)
        offs = sorted(im["rig"])
        if 0.0 not in offs:
            raise CalibrationError(w, "no rig image at the reference stage position")
        rig = cc["rig"]
        obj = rig_object_points(cfg, j)
        ref = detect_corners(im["rig"][0.0], rig["inner_corners"])
        if ref is None:
            raise CalibrationError(w, "rig board not found at the reference stage position")
        seen, out_of_view = {}, []
        in_view = _rig_in_view(cam, obj, ref, offs, size)
        for o in offs:
            if o == 0.0:
                seen[o] = ref
            elif not in_view[o]:
                out_of_view.append(o)
            else:
                c = detect_corners(im["rig"][o], rig["inner_corners"])
                if c is not None:
                    seen[o] = c
        poses = {o: camera_in_global(cam, None, cfg, k, w, corners=seen[o]) for o in seen}
        if len(seen) >= 3:
            dl = np.array(sorted(seen), float)
            cs = np.array([poses[o][1] for o in sorted(seen)])
            A = np.c_[np.ones(len(dl)), dl]
            coef, *_ = np.linalg.lstsq(A, cs, rcond=None)
            axes.append(coef[1])
        cams.append(cam)
        views.append(seen)
        objs.append(obj)
        units.append([cam, plane])
        rep_units.append({"camera": k, "unit": j, "reprojection_px": intr.rms_px, "views": intr.views,
                          "plane_rms_mm": plane.rms_mm, "plane_points": plane.points,
                          "plane_views": plane.views, "rig_views": len(seen),
                          "rig_out_of_view_mm": out_of_view})
        if progress:
            progress(k + 1, n, f"camera {k} calibrated")
    a0 = np.mean(axes, axis=0) if axes else np.array([1.0, 0, 0])
    Rs, Cs, a, rig_rms = refine_rig(cams, views, objs, a0)
    geo = [UnitGeometry(cam, R, C, pl.n, pl.d, cfg["cameras"][k]["unit"])
           for k, ((cam, pl), R, C) in enumerate(zip(units, Rs, Cs))]
    for r in rep_units:
        r["rig_px"] = rig_rms
    ax_rep = None
    if axes:
        spread = max(np.degrees(np.arccos(np.clip(x @ a / np.linalg.norm(x) / np.linalg.norm(a),
                                                  -1, 1))) for x in axes)
        ax_rep = {"scale": float(np.linalg.norm(a)), "per_camera_spread_deg": float(spread),
                  "rms_mm": _axis_rms(geo, views, objs, a)}
    report = {"cameras": rep_units, "axis": ax_rep}
    thr = {k: cc[k] for k in ("max_reprojection_px", "max_plane_rms_mm", "max_axis_rms_mm",
                              "max_axis_scale_error")}
    report["thresholds"] = thr
    check(report, thr, where)
    return Calibration(geo, a, float(cc["rig"]["reference_stage_mm"]), report)


def _rig_in_view(camera, obj, ref_corners, offsets, size, slack_px=3.0):
    """{offset: whether the rig board can be wholly in view with the stage moved offset mm}:
    its corners, posed from the reference view and moved along the stage's nominal axis
    (the rig frame's x), all land inside the image.  A view that cannot be detected is
    skipped instead of searched: a failed findChessboardCorners costs a second per image."""
    ok, rv, tv = cv2.solvePnP(obj, ref_corners, camera.K, camera.dist)
    if not ok:
        return dict.fromkeys(offsets, True)
    R = cv2.Rodrigues(rv)[0]
    w, h = size
    out = {}
    for o in offsets:
        uv = camera.project(obj @ R.T - o * R[:, 0] + tv.ravel())
        out[o] = bool(((uv >= -slack_px) & (uv <= [w - 1 + slack_px, h - 1 + slack_px])).all())
    return out


def _axis_rms(geo, views, objs, a):
    """How far (mm) the rig corners seen at each stage offset land from where the fitted
    axis puts them: rays of the corners against the rig board plane, in the global frame."""
    res = []
    for g, v, obj in zip(geo, views, objs):
        n, _, _ = plane_from_points(obj)
        for d, c in v.items():
            rays = g.camera.rays(c) @ np.asarray(g.R).T
            o = np.asarray(g.t) + d * a
            p = intersect_plane(rays, n, float(n @ obj[0]), origin=o)
            res.append(np.linalg.norm(p - obj, axis=1))
    r = np.concatenate(res)
    return float(np.sqrt(np.mean(r ** 2)))
