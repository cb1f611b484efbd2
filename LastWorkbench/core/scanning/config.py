"""The scanner description (resources/scanners/*.json) as plain data the other modules share.

The file describes the hardware as designed: unit layout, camera settings, stage, serial
link, laser commands, stripe and calibration thresholds, and the simulator's deviations
from the design.  load_config() fills the per-unit and per-camera lists from the layout so
the number of units is one number in the file.  Every field is documented in resources/scanners/README.md.
"""
import copy
import json
import os

import numpy as np

from ..errors import InputError

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(HERE))),
                              "resources", "scanners", "default.json")


def load_config(path=None, overrides=None):
    """Read a scanner config; overrides is a dict merged on top (one level deep per section)."""
    if isinstance(path, dict):
        cfg, where = copy.deepcopy(path), "scanner config"
    else:
        where = os.fspath(path or DEFAULT_CONFIG)
        try:
            with open(where, encoding="utf-8") as fh:
                cfg = json.load(fh)
        except FileNotFoundError:
            raise InputError(where, "scanner config not found") from None
        except (OSError, ValueError) as exc:
            raise InputError(where, f"cannot read scanner config: {exc}") from None
    for key, val in (overrides or {}).items():
        if isinstance(val, dict) and isinstance(cfg.get(key), dict):
            cfg[key] = {**cfg[key], **val}
        else:
            cfg[key] = val
    return expand(cfg, where)


def expand(cfg, where="scanner config"):
    """Check the config and build cfg['units'] (one dict per laser+camera unit) and
    cfg['cameras'] (one per camera, cameras_per_unit of them per unit) from the layout."""
    cfg = copy.deepcopy(cfg)
    for key in ("layout", "camera", "stage", "serial", "laser", "stripe", "calibration"):
        if key not in cfg:
            raise InputError(where, f"scanner config lacks the '{key}' section")
    lay = cfg["layout"]
    n = int(lay["unit_count"])
    if not 1 <= n <= 16:
        raise InputError(where, f"layout.unit_count {n} is outside 1-16")
    st = cfg["stage"]
    if not 0.1 <= float(st["spacing_mm"]) <= 20:
        raise InputError(where, f"stage.spacing_mm {st['spacing_mm']} is outside 0.1-20 mm")
    if float(st["end_mm"]) <= float(st["start_mm"]):
        raise InputError(where, "stage.end_mm must be greater than stage.start_mm")
    per = int(lay.get("cameras_per_unit", 1))
    if per not in (1, 2):
        raise InputError(where, f"layout.cameras_per_unit {per} is not 1 or 2")
    sources = cfg["camera"].get("source", list(range(n * per)))
    units, cameras = [], []
    for i in range(n):
        ang = float(lay["first_angle_deg"]) + 360.0 * i / n
        if per == 2:                        # one camera ahead of the sheet, one behind it
            signs = (1.0, -1.0)
        else:
            signs = (-1.0 if (lay.get("alternate_offset", False) and i % 2) else 1.0,)
        ids = []
        for sign in signs:
            k = len(cameras)
            cameras.append({
                "index": k,
                "unit": i,
                "angle_deg": ang,
                "camera_offset_mm": sign * float(lay["camera_offset_mm"]),
                "source": sources[k] if k < len(sources) else k,
            })
            ids.append(k)
        units.append({
            "index": i,
            "angle_deg": ang,
            "cameras": ids,
            # where the unit's rig board faces: the middle of its cameras
            "rig_offset_mm": float(np.mean([cameras[k]["camera_offset_mm"] for k in ids])),
            "laser_on": cfg["laser"]["on"].format(unit=i),
            "laser_off": cfg["laser"]["off"].format(unit=i),
        })
    cfg["units"] = units            # laser + camera units: the lasers, switched one at a time
    cfg["cameras"] = cameras        # every camera, with the unit whose sheet it triangulates
    return cfg


def stage_positions(cfg):
    """Stage positions (mm) of the sections: start to end at the set spacing."""
    st = cfg["stage"]
    a, b, h = float(st["start_mm"]), float(st["end_mm"]), float(st["spacing_mm"])
    n = int(np.floor((b - a) / h + 1e-9)) + 1
    return a + h * np.arange(n)


def _ring(cfg, angle_deg, stage_mm):
    lay = cfg["layout"]
    axis_pt = np.asarray(lay["axis_point_mm"], float) + [stage_mm, 0, 0]
    th = np.radians(angle_deg)
    return axis_pt, np.array([0.0, np.cos(th), np.sin(th)]), np.array([0.0, -np.sin(th), np.cos(th)])


def nominal_camera_pose(cfg, camera, stage_mm=0.0):
    """Designed pose of a camera in the stage frame: (R cam->frame, centre).

    The frame is the carriage's at stage_mm: x along the stage, the unit ring about the
    axis point.  The camera's image columns run tangentially, so each column crosses its
    unit's stripe once; rows run across it (stripe.py scans columns).
    """
    lay = cfg["layout"]
    axis_pt, radial, tangent = _ring(cfg, camera["angle_deg"], stage_mm)
    centre = axis_pt + float(lay["camera_radius_mm"]) * radial + [camera["camera_offset_mm"], 0, 0]
    look = axis_pt + float(lay["look_radius_mm"]) * radial
    z = look - centre
    z /= np.linalg.norm(z)
    x = tangent - (tangent @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.c_[x, y, z], centre           # columns: camera axes in the frame


def nominal_laser_origin(cfg, unit, stage_mm=0.0):
    """Designed laser fan origin of a unit in the stage frame (its sheet contains the axis)."""
    axis_pt, radial, _ = _ring(cfg, unit["angle_deg"], stage_mm)
    return axis_pt + float(cfg["layout"]["laser_radius_mm"]) * radial


def nominal_intrinsics(cfg):
    c = cfg["camera"]["intrinsics"]
    K = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])
    return K, np.asarray(c["dist"], float), tuple(cfg["camera"]["image_size"])


def camera_summary(cfg):
    """One line on the config's cameras, for the Scan panel and the CLI's errors: how many,
    how they sit on the units, and their sources in order."""
    cams, units = cfg["cameras"], cfg["units"]
    per = len(cams) // max(len(units), 1)
    where = "one ahead of its unit's sheet, one behind" if per == 2 else "one per unit"
    return (f"{len(cams)} cameras ({where}, {len(units)} units): "
            + ",".join(str(c["source"]) for c in cams))


def check_camera_sources(cfg, sources, where="--cameras"):
    """The camera sources given for a scan, one per camera of the config in its order
    (unit 0 ahead, unit 0 behind, unit 1 ahead, ...); InputError when they do not match."""
    srcs = list(sources)
    if len(srcs) != len(cfg["cameras"]):
        raise InputError(where, f"{len(srcs)} cameras given; the scanner config has "
                                f"{camera_summary(cfg)}")
    return srcs
