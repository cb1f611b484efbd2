"""A scan session: home, step the stage along the foot, capture every unit (its laser on,
its cameras' frames, its laser off), stripe, triangulate, and collect one cross-section per
step; at the end, drop what the sheets' tails lit past the heel and toe tips and judge each
section closed or open (Section.closed, kept per point in the PLY).

A section takes each unit's curve from the stage step that puts the unit's calibrated
sheet nearest the other units' (ScanSession.unit_shifts): the sheets of a built scanner
are millimetres apart along the foot, and where the foot's outline changes fast along it
(the heel cap) curves cut at one stage step by sheets 3 mm apart do not make one section.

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
from ..core.scanning.config import check_camera_sources, load_config, stage_positions
from ..core.scanning.stripe import StripeParams, extract, laser_difference
from ..core.scanning.triangulation import (Section, clean_section, section_closure, sheet_positions,
                                          sheet_shifts, unit_points)
from .cameras import CameraError, OpenCVCamera, SimulatedCamera, capture_unit
from .driver import GrblStage, ScannerError


class Cancelled(LastWBError):
    pass


@dataclass
class ScanResult:
    points: np.ndarray            # (N, 3) global frame, mm
    section_ids: np.ndarray       # (N,) stage step of each point
    unit_ids: np.ndarray          # (N,) unit (laser sheet) of each point
    complete: bool
    notes: list = field(default_factory=list)
    sections: list = field(default_factory=list)    # Section per step, in order
    spacing: float = 2.0
    error: str = None
    camera_ids: np.ndarray = None  # (N,) camera that saw it
    closed: np.ndarray = None      # (N,) whether its section is closed (Section.closed)

    def write_ply(self, path):
        """Binary PLY with per-point 'section', 'unit', 'camera' and 'closed' (its section's
        flag: 0 where the section has a gap over the config's bounds) so the section
        structure survives; the comments list each open section with its gaps."""
        from ..core.scanio import write_ply
        comments = [f"lastworkbench light-section scan, spacing {self.spacing} mm",
                    f"complete {str(self.complete).lower()}"] + [f"note {n}" for n in self.notes]
        comments += [f"open section {s.index} at {s.stage_mm:.1f} mm: gap {s.gap_deg:.1f} deg, "
                     f"{s.gap_mm:.1f} mm" for s in self.sections if len(s.points) and not s.closed]
        write_ply(path, self.points, comments=comments,
                  extra_vertex_props={"section": self.section_ids.astype(np.int32),
                                      "unit": self.unit_ids.astype(np.uint8),
                                      "camera": self.camera_ids.astype(np.uint8),
                                      "closed": self.closed.astype(np.uint8)})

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
        self.gap_deg = float(pr.get("closed_gap_deg", 10.0))
        self.gap_mm = float(pr.get("closed_gap_mm", 5.0))
        if len(calibration.cameras) != len(cameras):
            raise InputError("calibration", f"{len(calibration.cameras)} calibrated cameras, "
                                            f"{len(cameras)} cameras")
        want = [c["unit"] for c in cfg["cameras"]]
        have = [int(c.unit) for c in calibration.cameras]
        if want != have:
            raise InputError("calibration", f"cameras belong to units {have}; the scanner config "
                                            f"has {want}")
        self.shifts = self.unit_shifts()

    def unit_shifts(self):
        """Per unit, the stage steps (integer) to take its sheet's curve from for a section
        (sheet_shifts): each unit's sheet as the calibration has it (the mean of its
        cameras'), where it crosses the stage axis through the middle of the ring.  All 0
        when processing.align_sheets is false."""
        n = len(self.cfg["units"])
        if not self.cfg.get("processing", {}).get("align_sheets", True):
            return np.zeros(n, int)
        ay, az = np.asarray(self.cfg["layout"]["axis_point_mm"], float)[1:]
        at = sheet_positions(self.cal.cameras, self.cal.axis, [0.0, ay, az])
        units = np.array([int(c.unit) for c in self.cal.cameras])
        pos = np.array([at[units == j].mean() for j in range(n)])
        return sheet_shifts(pos, float(self.cfg["stage"]["spacing_mm"]))[0]

    def camera_points(self, k, on, off, at_mm):
        """Camera k's stripe in one (laser-on, laser-off) pair, triangulated on its unit's
        sheet with the carriage at at_mm: (points, stripe flux of each)."""
        st = extract(laser_difference(on, off, self.sp.channel), on, self.sp)
        p, ok = unit_points(st.uv, self.cal.cameras[k], at_mm, self.cal.reference_mm, self.cal.axis)
        return p, st.flux[ok]

    def section(self, index, at_mm, frames, at_cams=None):
        """One cross-section from each camera's (on, off) frames at stage position at_mm, or
        at at_cams[k] for camera k."""
        pieces = {}
        for k, (on, off) in enumerate(frames):
            pieces[k] = self.camera_points(k, on, off, at_mm if at_cams is None else at_cams[k])
        return self.assemble(index, at_mm, pieces)

    def assemble(self, index, at_mm, pieces, notes=None):
        """A section from its cameras' points, pieces {camera: (points, flux)}: each unit's
        points cleaned against its own sheet's (finish() then judges the end sections and
        how closed each one is)."""
        notes = list(notes or [])
        ks = sorted(pieces)
        pts = [pieces[k][0] for k in ks]
        P = np.vstack(pts) if pts else np.zeros((0, 3))
        K = np.concatenate([np.full(len(pieces[k][0]), k, np.int16) for k in ks]) if ks \
            else np.zeros(0, np.int16)
        FL = np.concatenate([pieces[k][1] for k in ks]) if ks else np.zeros(0)
        U = np.array([self.cal.cameras[k].unit for k in K], np.int16)
        if len(P):
            # each unit's points lie on its own sheet; the sheets are a fraction of a mm
            # apart, which at the heel and toe caps (the surface nearly along the sheets)
            # parts their curves by millimetres: each is cleaned against its own
            centre = np.median(P, axis=0)
            keep = np.ones(len(P), bool)
            for j in np.unique(U):
                m = U == j
                keep[m] = clean_section(P[m], K[m], self.cal.axis, centre, self.radius, self.k,
                                        self.cut, self.mad)
            if (~keep).sum():
                notes.append(f"{int((~keep).sum())} outliers removed")
            P, K, U, FL = P[keep], K[keep], U[keep], FL[keep]
        sec = Section(index, float(at_mm), P, U, K, notes)
        sec.flux = FL
        return sec

    def finish(self, sections):
        """After the pass: drop the points each camera took where its sheet only grazed past
        the heel or toe tip, then judge each section closed or not.  Returns notes.

        A sheet whose centre passes beyond the tip (or within about its own thickness of
        it) still lights the tip with its tail; the camera sees a stripe, but no surface
        point lies on the sheet's centre plane, where triangulation puts every point, so
        those points stand off the surface by up to the sheet's thickness.  Such a stripe
        carries only part of the sheet's light.  So in each end section of the scan (the
        first and the last with points), where the foot shrinks toward a tip (its points
        spread less than the next section's, one spacing inward), a camera whose stripe flux
        (median over its points) is under tip_flux_ratio of its own in that next section is
        that case, and its points there are dropped.  The sheet misses the tip by less than
        the spacing, so it is one section per end at most.
        """
        notes = []
        ratio = float(self.cfg.get("processing", {}).get("tip_flux_ratio", 0.0))
        h = float(self.cfg["stage"]["spacing_mm"])
        idx = [i for i, s in enumerate(sections) if len(s.points)]
        if ratio > 0 and len(idx) >= 2:
            for i, step in ((idx[0], 1), (idx[-1], -1)):
                tip = sections[i]
                inner = sections[i + step] if 0 <= i + step < len(sections) else None
                if inner is None or not len(inner.points) or \
                        abs(abs(inner.stage_mm - tip.stage_mm) - h) > 0.25 * h or \
                        _spread(tip.points, self.cal.axis) >= 0.8 * _spread(inner.points, self.cal.axis):
                    continue
                for k in np.unique(tip.cameras):
                    if not np.any(inner.cameras == k):
                        continue
                    f_tip = np.median(tip.flux[tip.cameras == k])
                    f_in = np.median(inner.flux[inner.cameras == k])
                    if f_tip < ratio * f_in:
                        m = tip.cameras != k
                        notes.append(f"camera {k}: {int((~m).sum())} points at {tip.stage_mm:.1f} mm "
                                     f"dropped (its sheet grazes past the tip: stripe flux "
                                     f"{f_tip / f_in:.2f} of the next section's)")
                        tip.points, tip.units, tip.cameras, tip.flux = \
                            tip.points[m], tip.units[m], tip.cameras[m], tip.flux[m]
        for sec in sections:
            sec.gap_deg, sec.gap_mm = section_closure(sec.points, self.cal.axis)
            sec.closed = bool(len(sec.points) >= 3 and sec.gap_deg <= self.gap_deg
                              and sec.gap_mm <= self.gap_mm)
        return notes

    def run(self):
        """The scan, with BLAS single-threaded: every solve here is tiny, and OpenBLAS's
        worker threads would spin between them (a third more CPU in a simulated scan)."""
        with small_problems():
            return self._run()

    def plan(self):
        """The stage positions to visit, in order, each with the (section, unit) captures
        taken there: section i takes unit j's sheet at positions[i] + shifts[j] spacings
        (unit_shifts), within the machine's travel (beyond it, that unit is left out of
        the section, with a note)."""
        h = float(self.cfg["stage"]["spacing_mm"])
        travel = float(self.cfg["stage"].get("travel_mm", np.inf))
        at, missing = {}, {}
        for i, p in enumerate(self.positions):
            for j in range(len(self.cfg["units"])):
                q = round(float(p) + int(self.shifts[j]) * h, 6)
                if self.shifts[j] and not 0.0 <= q <= travel:
                    missing.setdefault(i, []).append(j)
                    continue
                at.setdefault(q, []).append((i, j))
        order = sorted(at) if np.all(np.diff(self.positions) >= 0) else list(at)
        return [(q, at[q]) for q in order], missing

    def _run(self):
        sections, notes = [], []
        complete, error = True, None
        n = len(self.positions)
        t0 = time.monotonic()
        plan, missing = self.plan()
        units = self.cfg["units"]
        wanted = {i: len(units) - len(missing.get(i, ())) for i in range(n)}
        got = {}                                # section -> {camera: (points, flux)}, units done
        settle = float(self.cfg["laser"].get("settle_s", 0))
        try:
            with self.stage as st:
                if self.cfg["stage"].get("home", True):
                    if self.progress:
                        self.progress(0, n, "homing")
                    st.home()
                for q, caps in plan:
                    if _cancelled(self.cancel):
                        raise Cancelled("scan", f"cancelled after {len(sections)} of {n} sections")
                    at = st.move_to(float(q))
                    for i, j in caps:
                        u = units[j]
                        frames = capture_unit(st, [self.cameras[k] for k in u["cameras"]],
                                              u["index"], settle)
                        pieces, done = got.setdefault(i, ({}, []))
                        for k, (on, off) in zip(u["cameras"], frames):
                            pieces[k] = self.camera_points(k, on, off, at)
                        done.append(j)
                    while len(sections) < n and len(got.get(len(sections), ((), ()))[1]) == \
                            wanted[len(sections)]:
                        i = len(sections)
                        pieces, _ = got.pop(i)
                        gone = [f"unit {j} beyond the stage travel" for j in missing.get(i, ())]
                        sections.append(self.assemble(i, float(self.positions[i]), pieces, gone))
                        if self.progress:
                            self.progress(i + 1, n, f"section {i + 1} at {self.positions[i]:.1f} mm")
        except (ScannerError, CameraError, Cancelled) as exc:
            complete, error = False, str(exc)
            notes.append(f"incomplete: {exc}; {len(sections)} of {n} sections kept")
        finally:
            for cam in self.cameras:
                try:
                    cam.close()
                except Exception:          # noqa: BLE001 - closing must not mask the scan's error
                    pass
        if np.any(self.shifts):
            notes.append("units' sheets taken from stage steps " + ", ".join(
                f"{int(k):+d}" for k in self.shifts) + " (calibrated sheets aligned along the axis)")
        notes += self.finish(sections)
        notes.append(f"{len(sections)} sections in {time.monotonic() - t0:.1f} s")
        return _result(sections, complete, notes, error, float(self.cfg["stage"]["spacing_mm"]))


def _spread(points, axis):
    """RMS distance of points from their centroid, across the stage axis (a section's size)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    rel = points - points.mean(axis=0)
    rel = rel - np.outer(rel @ a, a)
    return float(np.sqrt(np.mean(np.sum(rel ** 2, axis=1))))


def _result(sections, complete, notes, error, spacing):
    pts = [s.points for s in sections]
    P = np.vstack(pts) if pts else np.zeros((0, 3))

    def per_point(get, dtype):
        return np.concatenate([np.broadcast_to(np.asarray(get(s), dtype), len(s.points))
                               for s in sections]) if sections else np.zeros(0, dtype)
    S = per_point(lambda s: s.index, np.int32)
    U = per_point(lambda s: s.units, np.int16)
    K = per_point(lambda s: s.cameras, np.int16)
    closed = per_point(lambda s: s.closed, bool)
    n_open = sum(1 for s in sections if len(s.points) and not s.closed)
    if n_open:
        notes = notes + [f"{n_open} sections not closed (gap over the bounds): "
                         + ", ".join(f"{s.stage_mm:.0f}" for s in sections
                                     if len(s.points) and not s.closed) + " mm"]
    return ScanResult(P, S, U, complete, notes, sections, spacing, error, K, closed)


def section_gaps(result):
    """Largest angular gap (deg) of each section about its centroid (360 when empty)."""
    return [s.gap_deg for s in result.sections]


# ---------------------------------------------------------------------- calibration cache

_CAL_CACHE = {}


def _cfg_key(cfg):
    keep = {k: cfg.get(k) for k in ("layout", "camera", "stripe", "calibration", "simulator")}
    # the scan frames' noise does not touch the calibration images
    keep["simulator"] = {k: v for k, v in (keep["simulator"] or {}).items() if k != "noise_seed"}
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
    cameras: camera sources (indices or URLs) for a real scan, one per camera of the config
        (two per unit by default: ahead of and behind its sheet); default camera.source.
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
    cfg = load_config(config) if not (isinstance(config, dict) and "cameras" in config) else config
    if isinstance(calibration, (str, os.PathLike)):
        thr = {k: cfg["calibration"][k] for k in ("max_reprojection_px", "max_plane_rms_mm",
                                                   "max_axis_rms_mm", "max_axis_scale_error")}
        calibration = calib_mod.load(calibration, thr)
    if source == "simulate":
        return _simulate(cfg, mesh_path, calibration, progress, cancel, noise, faults or {}, positions)
    if calibration is None:
        raise InputError("scan", "a real scan needs a calibration file (lastwb calibrate)")
    srcs = check_camera_sources(cfg, cameras if cameras is not None else
                                [c["source"] for c in cfg["cameras"]])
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
                for k in range(len(cfg["cameras"]))]
        stage = GrblStage(vg.path, cfg["serial"], cfg["stage"], cfg["units"])
        result = ScanSession(cfg, stage, cams, calibration, positions, progress, cancel).run()
        result.controller = vg
        return result
