"""Scan to fitted sections: units, canonical frame, cross-sections, NURBS fits, shape points.

This is the Fit stage of the pipeline as one call, shared by the CLI, the FreeCAD Fit
object and the tests, so they cannot drift apart.
"""
import time
from dataclasses import dataclass, field

import numpy as np

from . import polar
from .bspline import ClosedNurbs
from .blas import small_problems
from .errors import InputError
from .fit import fit_closed_section
from .frame import find_frame
from .scan import Scan
from .sections import scan_sections
from .units import detect_units

MAX_SPACING_WARN = 10.0


@dataclass
class SectionFit:
    z: float
    curve: ClosedNurbs            # 3D poles (z constant), canonical frame, mm
    n_points: int
    max_deviation: float
    rms_deviation: float
    noise_sigma: float
    stopped: str
    gaps: int
    method: str
    shape_points: np.ndarray = None   # (180, 2) polar samples about the common axis
    radii: np.ndarray = None


@dataclass
class ScanFit:
    source: str
    sections: list
    frame_matrix: np.ndarray          # 4x4 scan (after units) -> canonical
    unit: str
    axis: dict                        # common axis table: z, x, y (polar.common_axis)
    tolerance: float
    spacing: float
    degree: int
    notes: list = field(default_factory=list)
    timings_s: dict = field(default_factory=dict)

    def to_dict(self):
        """The curves.json document (FreeCAD's buildFromPolesMultsKnots convention)."""
        return {
            "format": "lastworkbench-curves",
            "version": 1,
            "units": "mm",
            "source": self.source,
            "frame": {
                "convention": "origin heel point on plantar plane; +Y up; +Z heel to toe; X = Y x Z",
                "scan_to_canonical": self.frame_matrix.tolist(),
                "input_units": self.unit,
            },
            "tolerance": self.tolerance,
            "spacing": self.spacing,
            "axis": {k: [float(v) for v in self.axis[k]] for k in ("z", "x", "y")},
            "notes": self.notes,
            "sections": [dict(z=s.z, **s.curve.to_dict(), n_points=s.n_points,
                              max_deviation=s.max_deviation, rms_deviation=s.rms_deviation,
                              noise_sigma=s.noise_sigma, stopped=s.stopped, gaps=s.gaps)
                         for s in self.sections],
        }


def prepare_scan(scan, units=None):
    """Units to mm and the canonical frame; returns (points, frame matrix, unit, notes)."""
    pts = np.asarray(scan.points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError(scan.source, "no 3D points")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise InputError(scan.source, f"{int(bad.sum())} points have NaN or Inf coordinates")
    factor, unit, note = detect_units(pts, scan.source, units)
    pts = pts * factor
    frame = find_frame(pts, scan.source)
    m = frame.matrix @ np.diag([factor, factor, factor, 1.0])
    return frame.apply(pts), m, unit, [note]


def _fit_one(s, tolerance, degree, parametrization, source):
    where = f"{source}: section z={s.z:.1f} mm"
    r = fit_closed_section(s.points, tolerance, degree, parametrization, where=where)
    poles = np.c_[r.curve.poles, np.full(len(r.curve.poles), s.z)]
    return SectionFit(s.z, ClosedNurbs(poles, r.curve.knots, degree), r.n_points,
                      r.max_deviation, r.rms_deviation, r.noise_sigma, r.stopped,
                      s.gaps, s.method)


def fit_scan(scan: Scan, spacing=2.0, tolerance=0.05, degree=3, units=None,
             parametrization="chord", progress=None):
    """Fit every cross-section of a foot or last scan."""
    t0 = time.perf_counter()
    pts, matrix, unit, notes = prepare_scan(scan, units)
    t1 = time.perf_counter()
    secs, dropped = scan_sections(pts, scan.faces if scan.is_mesh else None, spacing, scan.source)
    if dropped:
        notes.append(f"{dropped} end sections with too few points dropped")
    t2 = time.perf_counter()
    fits = []
    with small_problems():
        for i, s in enumerate(secs):
            fits.append(_fit_one(s, tolerance, degree, parametrization, scan.source))
            if progress:
                progress(i + 1, len(secs), f"fitted section z={s.z:.1f} mm")
    t3 = time.perf_counter()
    if len(fits) < 4:
        raise InputError(scan.source, f"only {len(fits)} sections at {spacing} mm spacing; need at least 4")
    zs = np.array([f.z for f in fits])
    cents = np.array([polar.section_centroid(f.curve) for f in fits])
    axis = polar.common_axis(zs, cents)
    for f in fits:
        f.shape_points, _, f.radii = polar.shape_points(f.curve, polar.axis_point(axis, f.z))
    t4 = time.perf_counter()
    noisy = sum(f.stopped == "noise floor" for f in fits)
    if noisy:
        notes.append(f"{noisy} of {len(fits)} sections stopped at the scan's noise floor "
                     f"(median {np.median([f.noise_sigma for f in fits]):.3f} mm) above the tolerance")
    return ScanFit(scan.source, fits, matrix, unit, axis, tolerance, spacing, degree, notes,
                   {"frame": t1 - t0, "sections": t2 - t1, "fit": t3 - t2, "shape_points": t4 - t3})
