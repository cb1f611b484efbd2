"""A scan session: home, step the stage along the foot, capture every unit, stripe,
triangulate, and collect one cross-section per step.

run_scan() is the one entry point shared by the CLI and the FreeCAD Scan command.  A
failure (no reply, garbled reply, alarm, lost port, a camera without a frame) or a cancel
ends the scan with the lasers off and the stage stopped; the sections scanned so far are
kept and the result is marked incomplete with the reason in its notes.
"""
import hashlib
import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ..core.blas import small_problems
from ..core.errors import InputError, LastWBError
from ..core.scanning import calibration as calib_mod
from ..core.scanning.config import load_config, stage_positions
from ..core.scanning.stripe import StripeParams, extract, laser_difference
from ..core.scanning.triangulation import Section, angular_gap_deg, clean_section, unit_points
from .cameras import CameraError, OpenCVCamera, SimulatedCamera, capture_pair
from .driver import GrblStage, ScannerError


class Cancelled(LastWBError):
    pass


@dataclass
class ScanResult:
    points: np.ndarray            # (N, 3) global frame, mm
    section_ids: np.ndarray       # (N,) stage step of each point
    unit_ids: np.ndarray          # (N,) unit that saw it
    complete: bool
    notes: list = field(default_factory=list)
    sections: list = field(default_factory=list)    # Section per step, in order
    spacing: float = 2.0
    error: str = None

    def write_ply(self, path):
        """Binary PLY with per-point 'section' and 'unit' so the section structure survives."""
        from ..core.scanio import write_ply
        comments = [f"lastworkbench light-section scan, spacing {self.spacing} mm",
                    f"complete {str(self.complete).lower()}"] + [f"note {n}" for n in self.notes]
        write_ply(path, self.points, comments=comments,
                  extra_vertex_props={"section": self.section_ids.astype(np.int32),
                                      "unit": self.unit_ids.astype(np.uint8)})

    def to_scan(self, source="scanner"):
        from ..core.scan import Scan
        return Scan(points=self.points.copy(), faces=None, source=source, notes=list(self.notes))


def _cancelled(cancel):
    if cancel is None:
        return False
    if hasattr(cancel, "is_set"):
        return cancel.is_set()
    return bool(cancel())


class ScanSession:
    """One pass of the stage: stage, cameras and calibration are given, ready to use."""

    def __init__(self, cfg, stage, cameras, calibration, positions=None, progress=None,
                 cancel=None):
        self.cfg = cfg
        self.stage = stage
        self.cameras = cameras
        self.cal = calibration
        self.positions = stage_positions(cfg) if positions is None else np.asarray(positions, float)
        self.progress = progress
        self.cancel = cancel
        self.sp = StripeParams.from_config(cfg["stripe"])
        pr = cfg.get("processing", {})
        self.cut = float(pr.get("outlier_cut_mm", 0.3))
        self.mad = float(pr.get("outlier_mad", 6.0))
        self.k = int(pr.get("outlier_neighbours", 8))
        self.radius = float(cfg["layout"].get("working_radius_mm", 95))
        if len(calibration.units) != len(cameras):
            raise InputError("calibration", f"{len(calibration.units)} calibrated units, "
                                            f"{len(cameras)} cameras")

    def section(self, index, at_mm, frames):
        """One cross-section from each unit's (on, off) frames at stage position at_mm."""
        pts, units, notes = [], [], []
        for k, (on, off) in enumerate(frames):
            st = extract(laser_difference(on, off, self.sp.channel), on, self.sp)
            p, _ = unit_points(st.uv, self.cal.units[k], at_mm, self.cal.reference_mm, self.cal.axis)
            pts.append(p)
            units.append(np.full(len(p), k, np.int16))
        P = np.vstack(pts) if pts else np.zeros((0, 3))
        U = np.concatenate(units) if units else np.zeros(0, np.int16)
        if len(P):
            centre = np.median(P, axis=0)
            keep = clean_section(P, U, self.cal.axis, centre, self.radius, self.k, self.cut, self.mad)
            if (~keep).sum():
                notes.append(f"{int((~keep).sum())} outliers removed")
            P, U = P[keep], U[keep]
        return Section(index, float(at_mm), P, U, notes)

    def run(self):
        """The scan, with BLAS single-threaded: every solve here is tiny, and OpenBLAS's
        worker threads would spin between them (a third more CPU in a simulated scan)."""
        with small_problems():
            return self._run()

    def _run(self):
        sections, notes = [], []
        complete, error = True, None
        n = len(self.positions)
        t0 = time.monotonic()
        try:
            with self.stage as st:
                if self.cfg["stage"].get("home", True):
                    if self.progress:
                        self.progress(0, n, "homing")
                    st.home()
                for i, s in enumerate(self.positions):
                    if _cancelled(self.cancel):
                        raise Cancelled("scan", f"cancelled after {i} of {n} sections")
                    at = st.move_to(float(s))
                    frames = [capture_pair(st, cam, k, float(self.cfg["laser"].get("settle_s", 0)))
                              for k, cam in enumerate(self.cameras)]
                    sections.append(self.section(i, at, frames))
                    if self.progress:
                        self.progress(i + 1, n, f"section {i + 1} at {at:.1f} mm")
        except (ScannerError, CameraError, Cancelled) as exc:
            complete, error = False, str(exc)
            notes.append(f"incomplete: {exc}; {len(sections)} of {n} sections kept")
        finally:
            for cam in self.cameras:
                try:
                    cam.close()
                except Exception:          # noqa: BLE001 - closing must not mask the scan's error
                    pass
        notes.append(f"{len(sections)} sections in {time.monotonic() - t0:.1f} s")
        return _result(sections, complete, notes, error, float(self.cfg["stage"]["spacing_mm"]))


def _result(sections, complete, notes, error, spacing):
    pts = [s.points for s in sections]
    P = np.vstack(pts) if pts else np.zeros((0, 3))
    S = np.concatenate([np.full(len(s.points), s.index, np.int32) for s in sections]) if sections \
        else np.zeros(0, np.int32)
    U = np.concatenate([s.units for s in sections]) if sections else np.zeros(0, np.int16)
    return ScanResult(P, S, U, complete, notes, sections, spacing, error)


def section_gaps(result, axis=None):
    """Largest angular gap (deg) of each section about its own centre (median point)."""
    axis = np.array([1.0, 0, 0]) if axis is None else axis
    return [angular_gap_deg(s.points, np.median(s.points, axis=0), axis) if len(s.points) else 360.0
            for s in result.sections]


# ---------------------------------------------------------------------- calibration cache

_CAL_CACHE = {}


def _cfg_key(cfg):
    keep = {k: cfg.get(k) for k in ("layout", "camera", "stripe", "calibration", "simulator")}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()


def simulated_calibration(cfg, noise=None, progress=None):
    """Calibrate the simulated scanner from its rendered chessboard images (cached per config)."""
    from ..core.scanning.render import SimHardware, simulated_calibration_images
    key = (_cfg_key(cfg), noise)
    if key not in _CAL_CACHE:
        hw = SimHardware(cfg)
        imgs = simulated_calibration_images(cfg, hw, noise_sigma=noise, progress=progress)
        _CAL_CACHE[key] = calib_mod.calibrate(cfg, imgs)
    return _CAL_CACHE[key]


def run_scan(config=None, source="simulate", mesh_path=None, cameras=None, calibration=None,
             progress=None, cancel=None, noise=None, faults=None, positions=None):
    """Scan a foot; returns ScanResult(points, section_ids, unit_ids, complete, notes, ...).

    config: a scanner config path, a dict, or None for resources/scanners/default.json.
    source: "simulate", or the stage's serial device (e.g. /dev/ttyUSB0) for the real scanner.
    mesh_path: the mesh the simulator renders (simulate only; nothing else reads it).
    cameras: camera sources (indices or URLs) for a real scan; default config camera.source.
    calibration: a calibration file or Calibration; a real scan needs one; the simulator
        calibrates itself from rendered chessboard images when none is given.
    progress: callable(done, total, message); cancel: threading.Event or callable -> bool,
        checked before each section.
    noise: simulator image noise sigma (grey levels); faults: simulator fault injection, a
        dict for VirtualGrbl plus "camera_no_frame_after": n frames.
    positions: stage positions (mm) to scan instead of the config's start/end/spacing.
    Hardware faults and cancel do not raise: the result has complete=False and the reason
    in notes/error, with the sections scanned so far.  Bad inputs raise LastWBError.
    """
    cfg = load_config(config) if not (isinstance(config, dict) and "units" in config) else config
    if isinstance(calibration, (str, os.PathLike)):
        thr = {k: cfg["calibration"][k] for k in ("max_reprojection_px", "max_plane_rms_mm",
                                                   "max_axis_rms_mm", "max_axis_scale_error")}
        calibration = calib_mod.load(calibration, thr)
    if source == "simulate":
        return _simulate(cfg, mesh_path, calibration, progress, cancel, noise, faults or {}, positions)
    if calibration is None:
        raise InputError("scan", "a real scan needs a calibration file (lastwb calibrate)")
    srcs = list(cameras) if cameras is not None else [u["source"] for u in cfg["units"]]
    if len(srcs) != len(cfg["units"]):
        raise InputError("--cameras", f"{len(srcs)} cameras given, the config has "
                                      f"{len(cfg['units'])} units")
    cams = []
    try:
        for s in srcs:
            cams.append(OpenCVCamera(s, cfg["camera"].get("exposure"), cfg["camera"]["image_size"],
                                     cfg["camera"].get("discard_frames", 1)))
    except CameraError:
        for c in cams:
            c.close()
        raise
    stage = GrblStage(source, cfg["serial"], cfg["stage"], cfg["units"])
    return ScanSession(cfg, stage, cams, calibration, positions, progress, cancel).run()


def _simulate(cfg, mesh_path, calibration, progress, cancel, noise, faults, positions):
    from ..core.scanio import read_scan
    from ..core.scanning.render import MeshScene, SimHardware, VirtualScene
    from .virtual_grbl import VirtualGrbl
    if mesh_path is None:
        raise InputError("scan --simulate", "the simulator needs a mesh to render")
    mesh = read_scan(mesh_path)
    if not mesh.is_mesh:
        raise InputError(str(mesh_path), "the simulator renders a triangle mesh; this file has "
                                         "no faces")
    if calibration is None:
        calibration = simulated_calibration(cfg, noise)
    hw = SimHardware(cfg)
    scene = VirtualScene(cfg, MeshScene(mesh.points, mesh.faces), noise_sigma=noise, hardware=hw)
    vg_faults = {k: v for k, v in faults.items() if k != "camera_no_frame_after"}
    with VirtualGrbl(move_time_s=cfg["simulator"].get("move_time_s", 0.005), faults=vg_faults,
                     travel_mm=cfg["stage"]["travel_mm"]) as vg:
        cams = [SimulatedCamera(scene, vg, k, cfg["units"],
                                fail_after=faults.get("camera_no_frame_after") if k == 0 else None)
                for k in range(len(cfg["units"]))]
        stage = GrblStage(vg.path, cfg["serial"], cfg["stage"], cfg["units"])
        result = ScanSession(cfg, stage, cams, calibration, positions, progress, cancel).run()
        result.controller = vg
        return result
