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
from .errors import FitError, InputError
from .fit import fit_closed_section
from .frame import find_frame
from .scan import Scan
from .sections import scan_sections
from .units import detect_units

MAX_SPACING_WARN = 10.0

# What a foot (or a last) scan must look like before its sections are fitted; a box or a
# scan without its sole would otherwise be fitted and written without a word.
# Section area over its smallest bounding rectangle: an ellipse fills 0.785 of it, the
# samples' and the standard lasts' sections 0.83-0.86 (median), at most 0.913; the
# sections of a box (flat faces at right angles) are rectangles, 0.95 and more.
BOX_FILL = 0.93
BOX_SHARE = 0.5             # ... refused if at least this share of the sections is one
# The plantar side: a section is open on the bottom if its widest gap between
# consecutive points spans more than OPEN_WIDTH of its width and lies in its lowest
# OPEN_LOW of its height (the samples' arch holes: at most 0.45 of the width, an arch
# hole 1.6 times the synthetic one); a scan with that many such sections has no sole.
OPEN_WIDTH = 0.5
OPEN_LOW = 0.25
OPEN_SHARE = 1.0 / 3.0
END_FITS_DROPPED = 3        # end sections no closed curve fits that may be dropped, per end,
INSIDE_DROPPED = 0.05       # ... and this share of the others (beyond, the scan is refused)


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


def _rectangle_fill(points):
    """Area of a closed polygon over that of its smallest bounding rectangle (the
    rectangle has a side on the convex hull: rotating calipers, Freeman & Shapira 1975)."""
    from scipy.spatial import ConvexHull
    p = np.asarray(points, float)[:, :2]
    try:
        h = p[ConvexHull(p).vertices]
    except Exception:                   # collinear or too few points: no area
        return 0.0
    e = np.roll(h, -1, axis=0) - h
    ang = np.arctan2(e[:, 1], e[:, 0])
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    along = h[:, 0] * c + h[:, 1] * s
    across = -h[:, 0] * s + h[:, 1] * c
    rect = float((np.ptp(along, axis=1) * np.ptp(across, axis=1)).min())
    x, y = p[:, 0], p[:, 1]
    area = 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))
    return area / rect if rect > 0 else 0.0


def _open_on_the_bottom(points):
    """The widest gap between consecutive points of a section spans more than OPEN_WIDTH
    of its width, low in the section (its plantar side is missing)."""
    p = np.asarray(points, float)[:, :2]
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    k = int(np.argmax(seg))
    width, height = np.ptp(p[:, 0]), np.ptp(p[:, 1])
    mid = 0.5 * (p[k, 1] + p[(k + 1) % len(p), 1]) - p[:, 1].min()
    return bool(width > 0 and seg[k] > OPEN_WIDTH * width and mid < OPEN_LOW * max(height, 1e-9))


def check_foot_like(sections, where):
    """Refuse, before any fitting, a scan whose sections are not a foot's or a last's: a
    box (rectangular sections), a scan without its sole (sections open on the bottom)."""
    n = len(sections)
    if n == 0:
        return
    box = sum(_rectangle_fill(s.points) >= BOX_FILL for s in sections)
    if box >= BOX_SHARE * n:
        raise InputError(where, f"not a foot: {box} of {n} cross-sections are rectangles (they fill "
                                f"{BOX_FILL:.0%} and more of their bounding rectangle; a foot's or a "
                                f"last's fill at most 91%): flat faces at right angles, a box?")
    open_ = sum(_open_on_the_bottom(s.points) for s in sections)
    if open_ > OPEN_SHARE * n:
        raise InputError(where, f"not a foot: {open_} of {n} cross-sections are open along the bottom "
                                f"(more than half their width missing): the scan has no sole; scan "
                                f"the plantar side too")


def fit_scan(scan: Scan, spacing=2.0, tolerance=0.05, degree=3, units=None,
             parametrization="chord", progress=None):
    """Fit every cross-section of a foot or last scan."""
    t0 = time.perf_counter()
    pts, matrix, unit, notes = prepare_scan(scan, units)
    t1 = time.perf_counter()
    secs, dropped = scan_sections(pts, scan.faces if scan.is_mesh else None, spacing, scan.source)
    if dropped:
        notes.append(f"{dropped} end sections with too few points dropped")
    check_foot_like(secs, scan.source)
    t2 = time.perf_counter()
    fits, failed = [], []
    budget = INSIDE_DROPPED * len(secs)
    with small_problems():
        for i, s in enumerate(secs):
            try:
                fits.append(_fit_one(s, tolerance, degree, parametrization, scan.source))
            except FitError as exc:
                # a few ragged sections (the last slabs of a cloud, two walls of a scan)
                # may go; more, or a run of them from the start, is the scan's fault
                failed.append((i, s.z, exc))
                if (not fits and i >= END_FITS_DROPPED) or len(failed) > budget + 2 * END_FITS_DROPPED:
                    raise failed[0][2] from None
            if progress:
                progress(i + 1, len(secs), f"fitted section z={s.z:.1f} mm")
    if failed:
        if not fits:
            raise failed[0][2]
        at = {i for i, _, _ in failed}
        head = next(i for i in range(len(secs)) if i not in at)
        tail = next(i for i in reversed(range(len(secs))) if i not in at)
        ends = [f for f in failed if f[0] < head or f[0] > tail]
        inside = [f for f in failed if head < f[0] < tail]
        if head > END_FITS_DROPPED or len(secs) - 1 - tail > END_FITS_DROPPED:
            raise ends[0][2]
        if len(inside) > budget:
            raise inside[0][2]
        for kind, group in (("end", ends), ("inner", inside)):
            if group:
                notes.append(f"{len(group)} {kind} section(s) dropped that no closed curve fits without "
                             f"crossing itself, at z = {', '.join(f'{z:.1f}' for _, z, _ in group)} mm "
                             f"({group[0][2].problem})")
    t3 = time.perf_counter()
    if len(fits) < 4:
        raise InputError(scan.source, f"only {len(fits)} sections at {spacing} mm spacing; need at least 4")
    zs = np.array([f.z for f in fits])
    cents = np.array([polar.section_centroid(f.curve) for f in fits])
    axis = polar.common_axis(zs, cents)
    for f in fits:
        f.shape_points, _, f.radii = polar.shape_points(f.curve, polar.axis_point(axis, f.z))
    t4 = time.perf_counter()
    smoothed = [f for f in fits if f.stopped == "smoothed"]
    if smoothed:
        worst = max(f.max_deviation for f in smoothed)
        notes.append(f"{len(smoothed)} section(s) smoothed so as not to cross themselves (their points "
                     f"fold over: two walls of the scan?), up to {worst:.2f} mm off, at z = "
                     f"{', '.join(f'{f.z:.1f}' for f in smoothed)} mm")
    noisy = sum(f.stopped == "noise floor" for f in fits)
    if noisy:
        notes.append(f"{noisy} of {len(fits)} sections stopped at the scan's noise floor "
                     f"(median {np.median([f.noise_sigma for f in fits]):.3f} mm) above the tolerance")
    return ScanFit(scan.source, fits, matrix, unit, axis, tolerance, spacing, degree, notes,
                   {"frame": t1 - t0, "sections": t2 - t1, "fit": t3 - t2, "shape_points": t4 - t3})
