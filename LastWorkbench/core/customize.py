"""The Customize stage without FreeCAD: foot scan + shoe type -> custom last control net.

  1. Fit (3.1) and segment (3.2) the foot, measure it (core/measure.py).
  2. The standard last: given, picked from the database (lastdb.select_last), or, with no
     database of the shoe type, built for the foot's graded size and nearest width as the
     database builds its lasts (seconds); mirrored to the foot's side.
  3. Targets: foot + the shoe type's allowances (FIELD.md length rule, girth and ball
     width allowances; the heel width keeps the standard's own heel-width allowance),
     with core/measure.py's names and definitions.  The custom last is measured through
     the foot's own joints (measure.ball_points_at), as a last made for this foot.
     The toe extension is set so that 4.1's z map gives the target last-bottom length
     (_length_setup); the instep height anchor is the foot's as it stands in the last
     (lifted with the heel).
  4. Global scaling (4.1, global_scaling.py) and local modification (4.2) in a loop: the
     custom last is measured on its mesh with core/measure.py and the anchored changes
     are corrected (_Corrector: a secant step per anchor; the heel's three together by
     Broyden) until every targeted measurement is within TARGET_TOL, or PATIENCE rounds
     bring nothing; the best round is kept.  The rounds change control points only; the
     kept round is redone with points AND weights (paper 4.2) and measured again
     (corrected again while a target misses by FINAL_TOL), so the report's 'last'
     values are measured on the delivered sections, not assumed.
  5. 4.2 room: the foot posed in the last (its sections lifted so their bottoms follow
     the last's bottom, i.e. the heel raised by the heel height and the toes by the toe
     spring; moved in x by one rigid shift putting its footprint midline on the last's,
     the median offset between G and E, behind the joints, so a bunion does not push the
     foot sideways) plus the shoe type's clearance must be inside the last where the
     shoe type asks for room (required_clearance: the toe box; the MTP joints where the
     ball girth allowance does not squeeze; regions listed in min_clearance).  There,
     radial point constraints at the local maxima of the violation, spaced by the blend
     length, go to local_modification.modify_section; the bottom (insole, heel height,
     toe spring) is held by zero constraints, and no room is asked within
     BOTTOM_SECTOR_DEG of straight down.  In the ball band the change keeps each
     section's perimeter (girth_kept): a bunion's room is taken back from the rest of
     the section, so the ball girth stays on target.  A designer's own constraints (z,
     angle or point, displacement) replace the computed ones on their sections.
  6. 4.3: shape points of the modified sections -> skin.skin -> SkinNet, closed on the
     heel point and the toe tip (skin.close_ends).

Clearance is foot-to-last distance, positive = room: along each shape point's ray in its
section (radial, as 4.2 displaces), and where no foot section is on the ray (the toe
extension) the 3D distance to the nearest posed foot point; the leg, leaving through the
cone and the throat (above the last's top behind the instep), is left out.
"""
import json
import os
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import convolve1d, maximum_filter1d, minimum_filter1d
from scipy.spatial import cKDTree

from . import polar
from .allowances import ShoeType, load_shoe_type
from .bspline import ClosedNurbs
from .errors import InputError, LastWBError
from .global_scaling import (INSTEP, FootSections, anchor_deltas, default_anchors,
                             global_scaling, prepare_scaling)
from .lastmodel import StandardLast, skin as ring_skin
from .local_modification import Modification, PointConstraint, modify_section
from .skin import shape_point_grid, skin

TARGET_TOL = 0.3          # mm: the loop stops when every target is this close
MAX_ROUNDS = 4
FINAL_ROUNDS = 2          # rounds with weights after the loop, while a target misses by FINAL_TOL
FINAL_TOL = 0.5           # mm
BOTTOM_LENGTH_TOL = 0.3   # mm: a bottom length missing by more moves the toe end in the final rounds
PATIENCE = 2              # rounds without improvement before the best one is taken
DAMPING = 0.7
GAIN_MIN, GAIN_MAX = 0.3, 1.5   # mm of measurement per mm of anchor change (_Corrector)
# the heel group's first guess of its response (rows: long heel girth, short heel girth,
# heel width; columns: their anchors), mm per mm: the mean of what Broyden learnt on both
# samples x three shoe types, whose entries agreed within 0.1 (a diagonal 0.3 had cost
# two rounds to learn the couplings)
GROUP_J0 = ((0.40, 0.18, 0.25),
            (0.16, 0.59, 0.12),
            (0.03, 0.37, 0.34))
MAX_STEP = 6.0            # mm an anchored change may move in one round
BLEND_LENGTH = 12.0       # mm of girth over which a 4.2 change fades (local_modification)
MAX_CONSTRAINTS = 6       # per section and pass
SPACING = 2.0             # constraints at least this many blend lengths apart
# shape-point angles held fixed, with their tangents: the bottom sector (the insole, the
# heel height and the toe spring stay; 4.2 makes room in the upper only)
BOTTOM_HOLD_DEG = (-90.0, -130.0, -50.0)
BOTTOM_SECTOR_DEG = 60.0  # around straight down: no room asked there (required_clearance)
PASSES = 3                # 4.2 passes: the change, then touch-ups between its constraints
WEIGHT_ITERATIONS = 1     # local_modification's weight descent steps (each lowers the energy)
JOINT_TOL = 2.0           # mm a MTP joint may press into a zero-allowance ball (project choice:
                          # the reference sample foot presses <= 1.9 mm into its own standard last there)
VIOLATION_TOL = 0.2       # mm: smaller violations are left alone
MARGIN = 0.1              # mm added to each displacement so the foot clears, not touches
TOP_GAP = 1.0             # mm under the last's top where the foot is taken as cut (the leg)
ROOM_SMOOTH_MM = 6.0      # half-width along z of smooth_room (4.3's V smoothing of 4.2's room)
TOE_TIP_GAP = 3.0         # mm behind the toe tip where sectional room stops being asked
MEASURE_RING = 180        # points per ring of the measuring mesh (the shape points' angles)
MEASURE_DZ = 1.0          # mm between its rings (the rounds and the report alike: the
                          # heel girths and the bottom length move by 0.3-0.8 mm from 2 to 1)
REPORT_KEYS = ("foot_length", "stick_length", "last_bottom_length", "ball_girth", "ball_width",
               "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth", "heel_width",
               "instep_height", "toe_height", "toe_spring", "heel_height")
GIRTHS = ("ball", "waist", "instep", "long_heel", "short_heel")


@dataclass
class CustomizeResult:
    standard_last: StandardLast
    scaled_sections: list          # ClosedNurbs after 4.1 (3D poles at the custom z)
    modified_sections: list        # after 4.2 (NURBS: weights changed where room was made)
    net: object                    # skin.SkinNet (4.3): the lead's document layer makes the solid
    foot_fit: object               # scanfit.ScanFit
    segmentation: object           # segment.Segmentation
    report: dict
    custom_last: StandardLast = None   # the modified sections with metadata (for last_mesh)
    clearance: np.ndarray = None       # (n_sections, 180) mm, nan where the foot is cut/absent
    grid: np.ndarray = None            # (n_sections, 180, 3) shape points of the custom last
    foot_grid: np.ndarray = None       # (n_sections, 180, 3) the posed foot at the same z, nan if none
    scaling: object = None             # global_scaling.ScalingResult of the last round
    selection: object = None
    notes: list = field(default_factory=list)


# ----------------------------------------------------------------------- inputs

def _shoe_type(shoe_type, overrides):
    st = shoe_type if isinstance(shoe_type, ShoeType) else load_shoe_type(shoe_type)
    if overrides:
        if isinstance(overrides, (str, os.PathLike)):
            overrides = _read_json(overrides)
        if isinstance(overrides, dict) and ("rules" in overrides or "format" in overrides):
            rules = {k: v for k, v in overrides.get("rules", {}).items()}
            if "style" in overrides:
                rules["style"] = overrides["style"]
            overrides = rules
        st = st.override(overrides, source="allowances file")
    return st


def _read_json(path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise InputError(path, exc.strerror or str(exc))
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg} at line {exc.lineno})")


def _scan(foot_scan):
    from .scan import Scan
    if isinstance(foot_scan, Scan):
        return foot_scan
    from .scanio import read_scan
    return read_scan(foot_scan)


def standard_last_for(foot, st, last=None, last_db=None):
    """(StandardLast, selection or None, notes): the standard last the foot starts from."""
    from . import lastdb
    notes = []
    if isinstance(last, StandardLast):
        return last, None, notes
    if last is not None:
        s = os.fspath(last)
        if os.path.exists(s):
            return lastdb.load_last(s), None, notes
        db = lastdb.load_database(last_db)
        for e in db.of_type(st.name) or db.entries:
            if s in (e.label, os.path.basename(e.path), os.path.splitext(os.path.basename(e.path))[0]):
                return e.load(), None, notes
        raise InputError("--last", f"no last {s!r} in the {st.name} database at {db.root} "
                                   f"(a last file path, or one of: "
                                   f"{', '.join(e.label for e in db.of_type(st.name)) or 'none'})")
    db_dir = last_db or lastdb.default_db_dir()
    if last_db is not None:
        sel = lastdb.select_last(foot, st, db_dir)
        return sel.last, sel, notes
    if os.path.isdir(db_dir):
        db = lastdb.load_database(db_dir)
        if db.of_type(st.name):
            sel = lastdb.select_last(foot, st, db=db)
            return sel.last, sel, notes
    # no database: build the graded last the database would hold (slow: seconds)
    grading = lastdb.load_grading()
    lo, hi, step = lastdb._val(grading["lengths"])
    size = float(np.clip(step * round(foot["foot_length"] / step), lo, hi))
    widths = lastdb._val(grading["widths"])
    width = min(widths, key=lambda w: abs(lastdb.graded_foot(grading, size, w)["ball_girth"]
                                          - foot["ball_girth"]))
    from .lastmodel import construct_last
    last = construct_last(lastdb.graded_foot(grading, size, width), st, grading, size=size,
                          width=width, where=f"{st.name} {size:g}{width}")
    notes.append(f"no last database at {db_dir}: built the graded {st.name} last {size:g}{width} "
                 "(`lastwb lastdb build` makes the database once)")
    return last, None, notes


# ----------------------------------------------------------------------- measuring

def _ring_mesh(sections, heel, toe, n_around=MEASURE_RING, dz=MEASURE_DZ, grid=None):
    """Watertight mesh of a section stack, closed on the heel point and the toe tip.

    The rings are the sections' shape points at fixed angles about the common axis (as
    4.3 skins them), so ring point i of one section runs to ring point i of the next at
    the same angle: rings resampled by arc length from each seam twisted between
    sections wherever 4.2 had lengthened one stretch of a girth, and the mesh rippled."""
    if grid is None:
        grid = shape_point_grid(sections, _axis(sections), n_around)
    z = grid[:, 0, 2]
    v, f, _, _ = ring_skin(z, grid[..., :2], heel, toe, dz)
    return v, f


def grid_after_room(sections, scaled, grid0, axis0):
    """The shape points of the modified sections about the scaled last's axis, reusing
    grid0's rows for the sections 4.2 left alone (most of them)."""
    rows = []
    for s, s0, g in zip(sections, scaled, grid0):
        if s is s0:
            rows.append(g)
        else:
            z = float(s.poles[0, 2])
            pts, _, _ = polar.shape_points(s, polar.axis_point(axis0, z))
            rows.append(np.c_[pts, np.full(len(pts), z)])
    return np.array(rows)


def smooth_room(grid, grid0, axis0, kept=None, half_mm=ROOM_SMOOTH_MM):
    """4.3's smoothing of the shape points in V, applied to what 4.2 changed: the room
    (radial change against the scaled last's shape points grid0, on the same rays about
    axis0) along z.  Each section's change is a minimum-energy bulge at its own
    violation maxima, so neighbouring sections bulge at different angles, and the toe
    box rippled by up to 1.7 mm from one section to the next.  The dips between are
    filled: a morphological closing over +-half_mm (a running maximum, then a running
    minimum), softened by a triangular mean kept under the closing and never taken below
    4.2's own room, so the room only grows, and only between changes 4.2 made (no room
    spreads past where it ends).  kept: the rows whose girth 4.2 kept (girth_kept) stay as 4.2 left them."""
    z = grid0[:, 0, 2]
    a = np.array([polar.axis_point(axis0, zz) for zz in z])
    th = polar.angles(grid0.shape[1])
    dirs = np.stack([np.cos(th), np.sin(th)], 1)
    r0 = np.einsum("sij,ij->si", grid0[..., :2] - a[:, None, :], dirs)
    d = np.einsum("sij,ij->si", grid[..., :2] - a[:, None, :], dirs) - r0
    if len(z) < 3 or not np.any(d > 1e-9):
        return grid
    w = max(int(round(half_mm / float(np.median(np.diff(z))))), 1)
    tri = np.r_[np.arange(1, w + 2), np.arange(w, 0, -1)].astype(float)
    tri /= tri.sum()
    up = np.maximum(d, 0.0)
    closed = minimum_filter1d(maximum_filter1d(up, 2 * w + 1, axis=0, mode="nearest"),
                              2 * w + 1, axis=0, mode="nearest")
    soft = np.maximum(np.minimum(convolve1d(closed, tri, axis=0, mode="nearest"), closed), up)
    new = d + (soft - up)
    if kept is not None:
        new[kept] = d[kept]
    r = r0 + new
    return np.concatenate([a[:, None, :] + r[..., None] * dirs, grid0[..., 2:]], axis=2)


def _ends(sections, std_last, scaling):
    """Heel point and toe tip of the custom last: the standard's, moved with the end
    sections' centres (x, y) and to the custom z."""
    heel, toe = std_last.ends()
    out = []
    for p, s_old, s_new, z in ((heel, std_last.sections[0], sections[0], scaling.foot_z["I"]),
                               (toe, std_last.sections[-1], sections[-1], scaling.foot_z["O'"])):
        c_old = polar.section_centroid(s_old)
        c_new = polar.section_centroid(s_new)
        z_new = float(scaling.z[0] + (p[2] - scaling.z_last[0])) if p is heel else \
            float(scaling.z[-1] + (p[2] - scaling.z_last[-1]))
        out.append(np.r_[np.asarray(p[:2]) - c_old + c_new, z_new])
    return out


def measure_custom(sections, heel, toe, side, foot_length, ball_z=None, bottom=True, grid=None):
    """core.measure.measure_last on the custom last's mesh; ball_z: the foot's joint
    planes (zD, zE), through which a last made for this foot is measured
    (measure.ball_points_at)."""
    from .measure import ball_points_at, measure_last
    v, f = _ring_mesh(sections, heel, toe, MEASURE_RING, MEASURE_DZ, grid)
    known = {"side": side, "foot_length": foot_length, "bottom": bottom}
    if ball_z is not None:
        known["ball_points"] = ball_points_at(v, f, ball_z[0], ball_z[1], side)
    return measure_last(v, f, **known), (v, f)


def measure_standard(std, side, foot_length):
    """The standard last's measurements, through its own ball points when it records them
    (the database's lasts do: its maker placed them for the graded foot)."""
    from .lastmodel import last_mesh
    from .measure import measure_last
    v, f = last_mesh(std)
    lm = std.metadata.get("landmarks") or {}
    known = {"side": side, "foot_length": foot_length}
    if "medial_ball" in lm and "lateral_ball" in lm:
        known["ball_points"] = (np.asarray(lm["medial_ball"], float), np.asarray(lm["lateral_ball"], float))
    return measure_last(v, f, **known)


# ----------------------------------------------------------------------- the posed foot

def _ray_radii(poly, centre, n=polar.N_ANGLES):
    """Distance from `centre` along each fixed-angle ray to the farthest crossing of the
    closed polygon (nan where a ray misses it)."""
    th = polar.angles(n)
    d = np.stack([np.cos(th), np.sin(th)], 1)                  # (n, 2)
    a = poly - centre
    b = np.roll(a, -1, axis=0)
    e = b - a                                                  # (m, 2)
    # solve a + s e = r d for each (ray, edge): cross products
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    num_r = a[None, :, 0] * e[None, :, 1] - a[None, :, 1] * e[None, :, 0]
    num_s = a[None, :, 0] * d[:, None, 1] - a[None, :, 1] * d[:, None, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = num_r / den
        s = num_s / den
    ok = (np.abs(den) > 1e-12) & (s >= 0) & (s < 1) & (r > 0)
    r = np.where(ok, r, -np.inf).max(axis=1)
    return np.where(np.isfinite(r), r, np.nan)


@dataclass
class Pose:
    dy: np.ndarray        # per custom section: foot lift
    dx: np.ndarray        # per custom section: foot shift in x (rigid: offset + yaw)


def pose_foot(grid, foot_sections, foot_z, L, dx=None):
    """The foot placed in the last (see the module docstring); dx: the x shift 4.1 used."""
    z = grid[:, 0, 2]
    n = len(z)
    dy = np.full(n, np.nan)
    mid_f = np.full(n, np.nan)
    mid_l = np.full(n, np.nan)
    sole = 0.12 * L
    for i in range(n):
        f = foot_sections.at(z[i])
        if f is None:
            continue
        g = grid[i, :, :2]
        dy[i] = g[:, 1].min() - f[:, 1].min()
        low_f = f[f[:, 1] <= f[:, 1].min() + sole]
        low_l = g[g[:, 1] <= g[:, 1].min() + sole]
        mid_f[i] = 0.5 * (low_f[:, 0].min() + low_f[:, 0].max())
        mid_l[i] = 0.5 * (low_l[:, 0].min() + low_l[:, 0].max())
    if dx is None:
        sel = np.isfinite(mid_f) & (z >= foot_z["G"]) & (z <= foot_z["E"])
        dx = float(np.median((mid_l - mid_f)[sel])) if sel.any() else 0.0
    dx = np.full(n, float(dx))
    ok = np.isfinite(dy)
    dy = np.where(ok, dy, np.interp(z, z[ok], dy[ok]) if ok.any() else 0.0)
    return Pose(dy, dx)


def foot_in_last(grid, axis_pts, foot_sections, pose, top_y, z_throat):
    """Per custom section: the posed foot's radii along the last's rays and its polygon
    (nan where the foot is absent, or above the last's top behind z_throat: the leg
    leaving through the cone and the throat)."""
    n, m = grid.shape[:2]
    rf = np.full((n, m), np.nan)
    fgrid = np.full((n, m, 3), np.nan)
    for i in range(n):
        z = grid[i, 0, 2]
        f = foot_sections.at(z)
        if f is None:
            continue
        fp = f + [pose.dx[i], pose.dy[i]]
        r = _ray_radii(fp, axis_pts[i], m)
        th = polar.angles(m)
        pts = axis_pts[i] + r[:, None] * np.stack([np.cos(th), np.sin(th)], 1)
        if z < z_throat:
            r[pts[:, 1] > top_y[i] - TOP_GAP] = np.nan
        rf[i] = r
        fgrid[i, :, :2] = np.where(np.isfinite(r)[:, None], pts, np.nan)
        fgrid[i, :, 2] = z
    return rf, fgrid


def required_clearance(z, foot_z, st):
    """Per section and shape-point angle, the mm of room the shoe type asks for (nan: none
    asked: the last may squeeze the foot there, as its negative girth allowances do).

    toe box  (in front of D, up to TOE_TIP_GAP behind the toe tip, whose room is the toe
             allowance along the length): min_clearance.toe_box, over the upper (not
             under the toes, which stand on the bottom: BOTTOM_SECTOR_DEG around straight
             down);
    ball     (E to D, widened by half a blend length in front): min_clearance.ball if
             given; else, where the ball girth allowance does not squeeze (>= 0), the MTP
             joints (within 30 deg of the horizontal, each side) may press in by at most
             JOINT_TOL: a last and a foot of one girth differ in shape, but a bony joint
             (a bunion) must not be pressed in;
    heel     (behind G): min_clearance.heel if given."""
    mc, ga = st.min_clearance, st.girth_allowance
    th = np.degrees(polar.angles())
    # the bottom and its lower corners (within BOTTOM_SECTOR_DEG of straight down): the toes
    # stand on the insole there, and room made radially at the corners sank the feather
    # edge 3 mm below the bottom
    down = np.abs(((th + 90.0) + 180.0) % 360.0 - 180.0) < BOTTOM_SECTOR_DEG
    side = (np.abs(th) < 30.0) | (np.abs(np.abs(th) - 180.0) < 30.0)
    req = np.full((len(z), len(th)), np.nan)
    toe = (z > foot_z["D"]) & (z <= foot_z["A"] - TOE_TIP_GAP)
    ball = (z >= foot_z["E"]) & (z <= foot_z["D"] + 0.5 * BLEND_LENGTH)
    heel = z <= foot_z["G"]
    if "toe_box" in mc:
        # full room over the toes; it grows from nothing at the ball line D (where the
        # ball girth is the foot's) to the toe box value midway between C and B
        full = 0.5 * (foot_z.get("C", foot_z["D"]) + foot_z.get("B", foot_z["A"]))
        ramp = np.clip((z - foot_z["D"]) / max(full - foot_z["D"], 1.0), 0.0, 1.0)
        req[np.ix_(toe, ~down)] = (mc["toe_box"] * ramp[toe])[:, None]
    if "ball" in mc:
        req[np.ix_(ball, ~down)] = np.fmax(req[np.ix_(ball, ~down)], mc["ball"])
    elif ga["ball"] >= 0:
        req[np.ix_(ball, side)] = np.fmax(req[np.ix_(ball, side)], -JOINT_TOL)
    if "heel" in mc:
        req[np.ix_(heel, ~down)] = np.fmax(req[np.ix_(heel, ~down)], mc["heel"])
    return req


def girth_kept(z, foot_z, st):
    """Sections whose 4.2 change keeps their perimeter: the ball band (half a blend length
    behind E to D) when the ball girth is a target the joints' room must not spoil (no
    min_clearance.ball asked).  There a bunion's room is taken back from the rest of the
    section, so the tape keeps the target 4.1 gave it; elsewhere room adds girth, as the
    shoe type asks (the toe box, which starts at D)."""
    if "ball" in st.min_clearance:
        return np.zeros(len(z), bool)
    return (z >= foot_z["E"] - 0.5 * BLEND_LENGTH) & (z <= foot_z["D"])


# ----------------------------------------------------------------------- 4.2

def _violation(c2, a, rf, req, top_y, dirs):
    pts, us, rl = polar.shape_points(c2, a)
    v = rf + req - rl
    v[~np.isfinite(v)] = -np.inf
    return v, pts, us


def load_designer_constraints(path_or_list):
    """A last designer's own changes: a JSON list (or {"constraints": [...]}) of
    {"z": mm, "angle": deg, "displacement": mm} (radial about the section's axis point,
    + outward; angle -90 = the bottom, counter-clockwise seen from the toe) or
    {"z": mm, "point": [x, y], "displacement": [dx, dy]} (the section point nearest to
    `point` moves by the vector)."""
    where = "designer constraints"
    doc = path_or_list
    if isinstance(doc, (str, os.PathLike)):
        where = os.fspath(doc)
        doc = _read_json(doc)
    if isinstance(doc, dict):
        doc = doc.get("constraints")
    if not isinstance(doc, list):
        raise InputError(where, "expected a list of constraints (or {\"constraints\": [...]})")
    out = []
    for k, c in enumerate(doc):
        tag = f"constraint {k + 1}"
        if not isinstance(c, dict) or not isinstance(c.get("z"), (int, float)):
            raise InputError(where, f"{tag}: needs a number 'z' (mm)")
        if "angle" in c:
            d = c.get("displacement")
            if not isinstance(d, (int, float)) or not abs(d) <= 20:
                raise InputError(where, f"{tag}: 'displacement' must be a radial mm value within +-20")
            out.append({"z": float(c["z"]), "angle": float(c["angle"]), "displacement": float(d)})
        elif "point" in c:
            p, d = np.asarray(c["point"], float), np.asarray(c.get("displacement"), float)
            if p.shape != (2,) or d.shape != (2,) or not np.all(np.isfinite(np.r_[p, d])) \
                    or np.linalg.norm(d) > 20:
                raise InputError(where, f"{tag}: 'point' and 'displacement' must be [x, y] mm "
                                        "(displacement within 20 mm)")
            out.append({"z": float(c["z"]), "point": p, "displacement": d})
        else:
            raise InputError(where, f"{tag}: needs 'angle' or 'point'")
    return out


def _designer_for(designer, z, where="designer constraints"):
    """Designer constraints by section index (the nearest section, within half a spacing)."""
    by = {}
    if not designer:
        return by
    half = 0.5 * float(np.median(np.diff(z))) + 1e-6
    for c in designer:
        i = int(np.argmin(np.abs(z - c["z"])))
        if abs(z[i] - c["z"]) > half:
            raise InputError(where, f"z = {c['z']:g} mm is outside the last ({z[0]:.0f}-{z[-1]:.0f} mm)")
        by.setdefault(i, []).append(c)
    return by


def _designer_constraints(cs, pts, us, dirs):
    th = np.degrees(polar.angles())
    out, idx = [], []
    for c in cs:
        if "angle" in c:
            j = int(np.argmin(np.abs(((th - c["angle"]) + 180) % 360 - 180)))
            out.append(PointConstraint(float(us[j]), c["displacement"] * dirs[j], hold_tangent=True))
        else:
            j = int(np.argmin(np.linalg.norm(pts - c["point"], axis=1)))
            out.append(PointConstraint(float(us[j]), np.asarray(c["displacement"], float), hold_tangent=True))
        idx.append(j)
    return out, idx


def make_room(sections, foot_sections, foot_z, st, pose, top_y, L, blend_length=BLEND_LENGTH,
              use_weights=True, designer=None, shapes=None):
    """4.2 on every section where the posed foot + required clearance is outside it: one
    minimum-energy change (points and weights) with constraints at the violation's maxima,
    then a control-points-only touch-up where the beam sagged between them (a second
    weight change would compound the first).  designer: load_designer_constraints()
    output, applied in the same change; shapes: (axis, shape points, their parameters)
    of these sections when the caller has them (shape_point_grid(..., with_params=True)
    about the sections' centroid axis).  Returns (sections, per-section summaries)."""
    out = list(sections)
    z = np.array([float(s.poles[0, 2]) for s in sections])
    req = required_clearance(z, foot_z, st)
    keep = girth_kept(z, foot_z, st)
    info = []
    if shapes is None:
        axis = _axis(sections)
        grid = params = None
    else:
        axis, grid, params = shapes
    th = polar.angles()
    dirs = np.stack([np.cos(th), np.sin(th)], 1)
    own = _designer_for(designer, z)
    for i, curve in enumerate(sections):
        if i in own:
            out[i], rec = _designer_section(curve, own[i], polar.axis_point(axis, z[i]), dirs,
                                            use_weights, blend_length, z[i])
            info.append(rec)
            continue
        if not np.isfinite(req[i]).any():
            continue
        f = foot_sections.at(z[i])
        if f is None:
            continue
        a = polar.axis_point(axis, z[i])
        rf = _ray_radii(f + [pose.dx[i], pose.dy[i]], a)
        if z[i] < foot_z["I"] + INSTEP * L:
            rf[(a[1] + rf * dirs[:, 1]) > top_y[i] - TOP_GAP] = np.nan   # the leg, through the throat
        c2 = ClosedNurbs(curve.poles[:, :2], curve.knots, curve.degree, curve.weights)
        if grid is None:
            v, pts, us = _violation(c2, a, rf, req[i], top_y[i], dirs)
        else:
            pts, us = grid[i, :, :2], params[i]
            v = rf + req[i] - np.einsum("ij,ij->i", pts - a, dirs)
            v[~np.isfinite(v)] = -np.inf
        worst0 = float(v.max())
        if worst0 <= VIOLATION_TOL:
            continue
        total, residual = 0, 0.0
        for k in range(PASSES):
            cons = _pick(v, pts, us, dirs, blend_length)
            if not cons:
                break
            mod = _modify(c2, cons, use_weights and k == 0, blend_length, z[i], keep[i])
            c2, residual = mod.curve, max(residual, mod.residual)
            total += len(cons)
            v, pts, us = _violation(c2, a, rf, req[i], top_y[i], dirs)
            if v.max() <= VIOLATION_TOL:
                break
        out[i] = ClosedNurbs(np.c_[c2.poles, np.full(len(c2.poles), z[i])], c2.knots,
                             c2.degree, c2.weights)
        info.append({"z": float(z[i]), "constraints": total, "violation_before": worst0,
                     "violation_after": float(max(v.max(), 0.0)), "residual": residual,
                     "min_weight": float(c2.weights.min()), "max_weight": float(c2.weights.max())})
    return out, info


def _designer_section(curve, cs, a, dirs, use_weights, blend_length, z):
    """A section the designer changes: their constraints alone (their intent wins over the
    computed room there)."""
    c2 = ClosedNurbs(curve.poles[:, :2], curve.knots, curve.degree, curve.weights)
    pts, us, _ = polar.shape_points(c2, a)
    cons, _ = _designer_constraints(cs, pts, us, dirs)
    mod = _modify(c2, cons, use_weights, blend_length, z)
    c2 = mod.curve
    new = ClosedNurbs(np.c_[c2.poles, np.full(len(c2.poles), z)], c2.knots, c2.degree, c2.weights)
    return new, {"z": float(z), "constraints": len(cons), "designer": True, "violation_before": 0.0,
                 "violation_after": 0.0, "residual": mod.residual,
                 "min_weight": float(c2.weights.min()), "max_weight": float(c2.weights.max())}


def _modify(c2, cons, use_weights, blend_length, z, keep_length=False):
    """modify_section, guarded: constraints too many or too close for the section's poles
    give a wild minimum-energy change; then the tangent rows go, then the smallest ones."""
    where = f"section z={z:.1f} mm"
    asked = max(np.linalg.norm(c.displacement) for c in cons)
    u = c2.knots[0] + c2.period * np.arange(400) / 400
    before = c2.evaluate(u)
    tangents = True
    while True:
        try:
            mod = modify_section(c2, cons, use_weights=use_weights, blend_length=blend_length,
                                 iterations=WEIGHT_ITERATIONS, where=where, keep_length=keep_length,
                                 energy=False)
            moved = np.linalg.norm(mod.curve.evaluate(u) - before, axis=1).max()
            if moved <= 1.5 * asked + 1.0:
                return mod
        except LastWBError:
            pass
        if tangents:
            cons = [PointConstraint(c.u, c.displacement, hold_tangent=False) for c in cons]
            tangents = False
        elif len(cons) > 1:
            cons = cons[:-1]
        else:
            return Modification(c2, float(asked), 0.0, float(c2.weights.min()), float(c2.weights.max()),
                                ["no stable change"])


def _pick(v, pts, us, dirs, blend_length):
    """Constraints at the local maxima of the violation, at least blend_length of girth
    apart, largest first, until the whole violating stretch is covered."""
    seg = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    s = np.r_[0.0, np.cumsum(seg)[:-1]]
    per = seg.sum()
    vv = v.copy()
    cons = []
    picked = []
    while len(cons) < MAX_CONSTRAINTS and vv.max() > VIOLATION_TOL:
        j = int(np.argmax(vv))
        cons.append(PointConstraint(float(us[j]), (vv[j] + MARGIN) * dirs[j], hold_tangent=True))
        picked.append(j)
        d = np.abs(s - s[j])
        d = np.minimum(d, per - d)
        vv[d < SPACING * blend_length] = -np.inf
    if not cons:
        return cons
    # the bottom stays where it is (the insole, the heel height and the toe spring): zero
    # changes at the plantar point (its tangent too: the bottom stays flat) and toward the
    # feather line, unless a change is within a blend length.  (Within two blend lengths,
    # as once, dropped the holds under every toe box: the section then sank 2 mm whole.)
    th = np.degrees(polar.angles())
    for a in BOTTOM_HOLD_DEG:
        j = int(np.argmin(np.abs(((th - a) + 180) % 360 - 180)))
        d = np.abs(s[picked] - s[j])
        if np.all(np.minimum(d, per - d) >= blend_length):
            cons.append(PointConstraint(float(us[j]), np.zeros(2), hold_tangent=(a == -90.0)))
    return cons


# ----------------------------------------------------------------------- the stage

def foot_targets(foot, st, standard_measures, standard_foot):
    """What the custom last must measure: foot + allowance (names as core/measure.py)."""
    ga = st.girth_allowance
    t = {f"{g}_girth": float(foot[f"{g}_girth"] + ga[g]) for g in GIRTHS}
    t["ball_width"] = float(foot["ball_width"] + st.ball_width_allowance)
    t["last_bottom_length"] = float(foot["foot_length"] + st.toe_allowance - st.heel_allowance)
    # the standard's own heel-width allowance (a last is narrower than the heel it grips)
    if standard_foot.get("heel_width") is not None:
        t["heel_width"] = float(foot["heel_width"] + standard_measures["heel_width"]
                                - standard_foot["heel_width"])
    return t


LOOP_KEYS = ("ball_girth", "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth",
             "ball_width", "heel_width")
# measured but not corrected by moving their anchor (none since the half widths follow the
# foot's asymmetry)
OPEN_LOOP = ()


HEEL_GROUP = ("long_heel_girth", "short_heel_girth", "heel_width")
GROUP_MU = 0.01           # Levenberg damping of the heel group's step (gains are 0.1-0.4)
GROUP_STEP = 6.0          # mm: the heel group's step is at most this long


class _Corrector:
    """The anchored changes' update between rounds.

    Each anchor corrects its own measurement by a secant step on its own response (how
    far its measurement moved per mm its anchor moved over the last two rounds, clipped
    to [GAIN_MIN, GAIN_MAX]); damped while no response is known.  4.2's room answers a
    smaller ball girth by pushing back over the joints, so the ball girth moves about
    half as far as its anchor: a fixed damping crawled there.

    The heel's three (HEEL_GROUP) share one region, which 4.2 leaves alone: both heel
    tapes run round the seat and the heel width is taken at G, where the short heel
    girth is anchored.  They are corrected together by Broyden's method (their 3x3
    response learnt from the rounds).  Broyden over all anchors was tried: 4.2's room
    answers the changes in steps, as constraints come and go, and the couplings it
    learned from them sent the heel girths astray."""

    def __init__(self, keys):
        self.keys = [k for k in keys if k not in HEEL_GROUP]
        self.group = [k for k in HEEL_GROUP if k in keys]
        self.last = {}
        self.gain = {}
        if self.group:
            pick = [HEEL_GROUP.index(k) for k in self.group]
            self.J = np.array(GROUP_J0)[np.ix_(pick, pick)]
        else:
            self.J = None
        self.J0 = None if self.J is None else self.J.copy()
        self.group_last = None

    def restart(self):
        """A new function of the same anchors: its pairs are not comparable with the old
        ones, but the responses learnt stay the first guess."""
        self.last = {}
        self.group_last = None

    def step(self, deltas, err):
        for k in self.keys:
            if k in self.last:
                d0, e0 = self.last[k]
                if abs(deltas[k] - d0) > 0.05:
                    self.gain[k] = float(np.clip((err[k] - e0) / (deltas[k] - d0), GAIN_MIN, GAIN_MAX))
            gain = self.gain.get(k, 1.0 / DAMPING)
            self.last[k] = (deltas[k], err[k])
            deltas[k] = float(deltas[k] - np.clip(err[k] / gain, -MAX_STEP, MAX_STEP))
        if not self.group:
            return
        d = np.array([deltas[k] for k in self.group])
        e = np.array([err[k] for k in self.group])
        if self.group_last is not None:
            dd, de = d - self.group_last[0], e - self.group_last[1]
            if dd @ dd > 0.05 ** 2:
                self.J = self.J + np.outer(de - self.J @ dd, dd) / (dd @ dd)
        self.group_last = (d, e)
        # Levenberg: the short heel girth and the heel width act alike at G, so J is
        # nearly singular along their difference and a plain J^-1 e step blows up there
        J = self.J
        step = np.linalg.solve(J.T @ J + GROUP_MU * np.eye(len(e)), J.T @ e)
        if not np.all(np.isfinite(step)):
            self.J = self.J0.copy()
            step = e / np.diag(self.J)
        norm = float(np.linalg.norm(step))
        if norm > GROUP_STEP:
            step *= GROUP_STEP / norm
        for k, v in zip(self.group, d - step):
            deltas[k] = float(v)


def customize(foot_scan, shoe_type, last=None, last_db=None, overrides=None, progress=None,
              designer=None, fit=None, segmentation=None):
    """Foot scan + shoe type -> CustomizeResult (see the module docstring).

    foot_scan: a Scan or a mesh file; shoe_type: a name, a JSON path or a ShoeType;
    last: a StandardLast, a last file or a name in the database; last_db: the database
    folder; overrides: rule changes (dict or JSON file, ShoeType.override); designer:
    extra 4.2 constraints (list or JSON file, load_designer_constraints); fit,
    segmentation: the foot's scanfit.ScanFit and segment.Segmentation when the caller
    has them (a document's Fit and Segmentation objects: their parameters then shape the
    last); progress(done, total, message) is called between stages and every round, and
    may raise to cancel."""
    from .blas import small_problems
    with small_problems():
        return _customize(foot_scan, shoe_type, last, last_db, overrides, progress, designer,
                          fit, segmentation)


def _customize(foot_scan, shoe_type, last, last_db, overrides, progress, designer, fit=None,
               seg=None):
    from .measure import measure_foot
    from .scanfit import fit_scan
    from .segment import segment_scan
    tm = {}
    t = time.perf_counter()

    def lap(name):
        nonlocal t
        now = time.perf_counter()
        tm[name] = round(now - t, 4)
        t = now
        if progress:
            progress(len(tm), 8, name)

    st = _shoe_type(shoe_type, overrides)
    designer = load_designer_constraints(designer) if designer is not None else None
    scan = _scan(foot_scan)
    fit = fit if fit is not None else fit_scan(scan)
    lap("fit")
    seg = seg if seg is not None else segment_scan(scan)
    foot = measure_foot(seg.vertices, seg.faces, seg, where=scan.source)
    lap("segment_measure")
    std, selection, notes = standard_last_for(dict(foot), st, last, last_db)
    if std.metadata.get("side", "right") != seg.side:
        std = std.mirrored()
        notes.append(f"standard last mirrored to the {seg.side} foot")
    std_foot = std.metadata.get("foot", {})
    std_L = std_foot.get("foot_length") or std.metadata.get("size")
    std_m = measure_standard(std, seg.side, std_L)
    lap("standard_last")

    L = float(foot["foot_length"])
    fz = {k: float(p.z) for k, p in seg.planes.items()}
    ball_z = (float(foot.points["D"][2]), float(foot.points["E"][2]))
    targets = foot_targets(foot, st, std_m, std_foot)
    fs = FootSections(fit)
    setup = _length_setup(std, fs, fz, L, std_m, targets)
    targets_anchor = {}
    if "instep_point" in foot.points:
        # the foot's instep as it stands in the last: lifted with its heel (the heel
        # height raises the whole rearfoot); the flat foot's height left the last's
        # instep low on a raised heel, and its long heel tape 3-4 mm short
        z_in = float(foot.points["instep_point"][2])
        lift = float(np.interp(z_in, setup.zc, setup.dy))
        targets_anchor = {"instep_height": float(foot["instep_height"]) + lift}
    anchors = default_anchors(fz, L)
    if "waist_girth" in foot.planes:
        anchors["waist_girth"] = float(foot.planes["waist_girth"].point[2])
    deltas = anchor_deltas({**targets, **targets_anchor}, std_m)
    history = []
    stale = 0
    spent = {"global_scaling_4_1": 0.0, "local_modification_4_2": 0.0, "measure_rounds": 0.0}

    def timed(key, fn, *a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        spent[key] += time.perf_counter() - t0
        return out
    best = None
    corrector = _Corrector([k for k in LOOP_KEYS if k in targets and k in deltas and k not in OPEN_LOOP])
    converged = False
    for rnd in range(MAX_ROUNDS):
        if progress:
            progress(len(tm), 8, f"4.1 scaling and 4.2 room, round {rnd + 1}")
        res = timed("global_scaling_4_1", global_scaling, std, fs, fz, L, deltas, anchors, setup=setup)
        scaled = res.sections
        axis0 = _axis(scaled)
        grid0, us0 = shape_point_grid(scaled, axis0, with_params=True)
        pose = pose_foot(grid0, fs, fz, L, res.foot_dx)
        top0 = grid0[..., 1].max(axis=1)
        # the rounds change control points only (3x faster); the weights come in at the end
        sections, info = timed("local_modification_4_2", make_room, scaled, fs, fz, st, pose, top0,
                               L, use_weights=False, designer=designer, shapes=(axis0, grid0, us0))
        heel, toe = _ends(sections, std, res)
        # the bottom length (a third of the measuring) in the first round: its miss moves
        # the toe end, which the other anchors hardly change
        m, _ = timed("measure_rounds", measure_custom, sections, heel, toe, seg.side, L, ball_z,
                     bottom=rnd == 0,
                     grid=smooth_room(grid_after_room(sections, scaled, grid0, axis0), grid0, axis0,
                                      kept=girth_kept(grid0[:, 0, 2], fz, st)))
        err = {k: float(m[k] - targets[k]) for k in LOOP_KEYS + ("last_bottom_length",)
               if k in targets and k in m}
        history.append({k: round(v, 3) for k, v in err.items()})
        if os.environ.get("LWB_DEBUG"):
            print(rnd, history[-1], round(time.perf_counter() - t, 2))
        worst = max(abs(e) for e in err.values())
        if best is None or worst < best["worst"] - 0.05:
            best, stale = dict(worst=worst, res=res, scaled=scaled, pose=pose, top=top0,
                               deltas=dict(deltas), grid=grid0, us=us0, axis=axis0, round=rnd), 0
        else:
            stale += 1
        if worst <= TARGET_TOL or stale >= PATIENCE:
            converged = True
            break
        corrector.step(deltas, err)
        setup = _toe_end_corrected(setup, std, fs, fz, L, err)
    # with points AND weights: the kept round measured again when the loop stopped on
    # it; when it ran out of rounds while still improving, its last correction is taken
    # straight away (measuring the best round again with weights had moved no target by
    # more than 0.1 mm, a whole round for nothing)
    fresh = not converged and best["round"] == MAX_ROUNDS - 1
    if not fresh:
        deltas = dict(best["deltas"])
    corrector.restart()                 # another function now (weights), similar responses
    final = None
    for rnd in range(FINAL_ROUNDS + 1):
        if progress:
            progress(len(tm), 8, f"4.2 with weights, round {rnd + 1}")
        if rnd or fresh:
            res = timed("global_scaling_4_1", global_scaling, std, fs, fz, L, deltas, anchors,
                        setup=setup)
            axis0 = _axis(res.sections)
            grid0, us0 = shape_point_grid(res.sections, axis0, with_params=True)
            pose, top0 = pose_foot(grid0, fs, fz, L, res.foot_dx), grid0[..., 1].max(axis=1)
        else:
            res, pose, top0 = best["res"], best["pose"], best["top"]
            grid0, us0, axis0 = best["grid"], best["us"], best["axis"]
        secs, inf = timed("local_modification_4_2", make_room, res.sections, fs, fz, st, pose,
                          top0, L, use_weights=True, designer=designer, shapes=(axis0, grid0, us0))
        hl, tt = _ends(secs, std, res)
        grid = smooth_room(grid_after_room(secs, res.sections, grid0, axis0), grid0, axis0,
                           kept=girth_kept(grid0[:, 0, 2], fz, st))
        m, _ = timed("measure_rounds", measure_custom, secs, hl, tt, seg.side, L, ball_z, grid=grid)
        err = {k: float(m[k] - targets[k]) for k in LOOP_KEYS + ("last_bottom_length",)
               if k in targets and k in m}
        history.append({"final": True, **{k: round(v, 3) for k, v in err.items()}})
        if os.environ.get("LWB_DEBUG"):
            print("final", rnd, history[-1], round(time.perf_counter() - t, 2))
        worst = max(abs(e) for e in err.values())
        if final is None or worst < final["worst"]:
            final = dict(worst=worst, res=res, pose=pose, sections=secs, info=inf, m=m,
                         heel=hl, toe=tt, top=top0, grid=grid, axis=axis0)
        if worst <= FINAL_TOL:
            break
        corrector.step(deltas, err)
        setup = _toe_end_corrected(setup, std, fs, fz, L, err)
    res, pose, sections, info = final["res"], final["pose"], final["sections"], final["info"]
    scaled = res.sections
    heel, toe, mc = final["heel"], final["toe"], final["m"]
    lap("scale_modify")
    detail = {**{k: round(v, 3) for k, v in spent.items()}, "rounds": len(history)}

    # 4.3 on the shape points 4.2 left, about the scaled last's axis and smoothed in V
    # (smooth_room): the same points the last was measured by
    grid, axis_s = final["grid"], final["axis"]
    net = _skin(grid, (heel, toe))
    lap("skin")
    md = dict(std.metadata)
    md.update({"landmarks": {"heel_point": heel, "toe_tip": toe}, "foot": dict(foot),
               "source": "customized"})
    custom = StandardLast(sections, md, "custom last")
    # clearance along the rays 4.2 worked on (the scaled last's axis), with its pose
    rays = grid
    axis_pts = np.array([polar.axis_point(axis_s, z) for z in rays[:, 0, 2]])
    rf, fgrid = foot_in_last(rays, axis_pts, fs, pose, final["top"], fz["I"] + INSTEP * L)
    rl = np.linalg.norm(rays[..., :2] - axis_pts[:, None, :], axis=2)
    clearance = _fill_3d(rl - rf, rays, fit, pose, res)
    lap("measure")

    report = _report(st, std, selection, fz, res, foot, std_m, mc, targets, clearance, tm,
                     history, info, notes, seg, fit)
    report["timings_detail_s"] = detail
    return CustomizeResult(std, scaled, sections, net, fit, seg, report, custom, clearance, rays,
                           fgrid, res, selection, notes)


def _toe_end_corrected(setup, std, fs, fz, L, err):
    """_length_setup's prediction missed the last-bottom length by more than
    BOTTOM_LENGTH_TOL: the measured miss moves the toe end (the corrector leaves the
    bottom length to this; it has no anchor)."""
    miss = err.get("last_bottom_length", 0.0)
    if abs(miss) <= BOTTOM_LENGTH_TOL:
        return setup
    ext = setup.fz["O'"] - setup.fz["A"] - miss
    return prepare_scaling(std, fs, fz, L, toe_extension=ext, like=setup)


def _bottom_tape(setup, z, ext):
    """Side-view tape under the sections' bottom points from the seat back to the toe
    end (the bottom stays through 4.1), for the standard (z = setup.zl) or the custom
    last (setup.zc): the same sections, so their difference is the length 4.1's z map
    adds."""
    from .plane_cut import lower_tape_length
    sb = float(setup.last.metadata.get("landmarks", {}).get("seat_back", [0, 0, setup.zl[0]])[2])
    on = setup.zl >= sb
    toe = setup.last.ends()[1]
    pts = np.c_[z[on], setup.bottom[on, 1]]
    return lower_tape_length(np.vstack([pts, [ext, toe[1]]]))


def _length_setup(std, fs, fz, L, std_m, targets):
    """prepare_scaling with the toe extension (toe tip A to the last's toe end O') that
    gives the target last-bottom length: 4.1's z map stretches the standard's bottom
    along z, and a tape over a raised heel grows less than z does (a dress last missed by
    1.7 mm), so the extension is corrected by the predicted miss, twice."""
    setup = prepare_scaling(std, fs, fz, L)
    if "last_bottom_length" not in targets or "last_bottom_length" not in std_m:
        return setup
    lz0 = setup.lz
    ext = lz0["O'"] - lz0["A"]
    base = _bottom_tape(setup, setup.zl, lz0["O'"])
    for _ in range(2):
        pred = std_m["last_bottom_length"] + _bottom_tape(setup, setup.zc, setup.fz["O'"]) - base
        miss = pred - targets["last_bottom_length"]
        if abs(miss) < 0.05:
            break
        ext -= miss
        setup = prepare_scaling(std, fs, fz, L, toe_extension=ext, like=setup)
    return setup


def skin_sections(sections, ends=None):
    """4.3 for a stack of closed sections (ClosedNurbs at their z, heel to toe): shape
    points about the common centroid axis, V smoothing, the control net, closed on
    ends = (heel point, toe tip) when given (skin.close_ends)."""
    return _skin(shape_point_grid(sections, _axis(sections)), ends)


def skin_grid(grid, ends=None):
    """4.3 for a grid of shape points (n_sections, 180, 3) as Customize skins it (its
    CustomizeResult.grid: smoothed in V, about the scaled last's axis), closed on ends."""
    return _skin(np.asarray(grid, float), ends)


def _skin(grid, ends=None):
    """skin.skin, closed on the heel point and the toe tip (skin.close_ends); its knot
    insertion indexes past the end when the toe-end row is the worst (an IndexError in
    skin.py, reported): then a looser V tolerance."""
    for tol in (0.1, 0.2, 0.4, 0.8):
        try:
            return skin(grid, v_tolerance=tol, ends=ends)
        except IndexError:
            continue
    return skin(grid, v_tolerance=10.0, ends=ends)


def _axis(sections):
    z = np.array([float(s.poles[0, 2]) for s in sections])
    return polar.common_axis(z, np.array([polar.section_centroid(s) for s in sections]))


def _fill_3d(clearance, grid, fit, pose, res):
    """Where no foot section is on a ray (past the toe tip, behind the heel), the room is
    the 3D distance to the nearest posed foot point."""
    zc = grid[:, 0, 2]
    pts = []
    for s in fit.sections:
        dx = np.interp(s.z, zc, pose.dx)
        dy = np.interp(s.z, zc, pose.dy)
        p = s.shape_points + [dx, dy]
        top = np.interp(s.z, zc, grid[..., 1].max(axis=1))
        p = p[p[:, 1] <= top - TOP_GAP]
        pts.append(np.c_[p, np.full(len(p), s.z)])
    tree = cKDTree(np.vstack(pts))
    zf0, zf1 = fit.sections[0].z, fit.sections[-1].z
    out = clearance.copy()
    miss = ~np.isfinite(out)
    beyond = (zc < zf0) | (zc > zf1)
    fill = miss & beyond[:, None]
    if fill.any():
        d, _ = tree.query(grid[fill])
        out[fill] = d
    return out


def _r(x, nd=2):
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


def _report(st, std, selection, fz, res, foot, std_m, mc, targets, clearance, tm, history,
            info, notes, seg, fit):
    keys = [k for k in REPORT_KEYS]
    c = clearance[np.isfinite(clearance)]
    features = {k: _r(v) for k, v in sorted(res.foot_z.items(), key=lambda kv: kv[1])}
    last_vals = {k: _r(mc[k]) for k in keys if k in mc}
    return {
        "format": "lastworkbench-customize-report", "version": 1, "units": "mm",
        "source": fit.source, "side": seg.side,
        "shoe_type": {"name": st.name, "summary": st.summary(),
                      "toe_allowance": st.toe_allowance, "heel_allowance": st.heel_allowance,
                      "heel_height": st.heel_height, "toe_spring": st.toe_spring,
                      "girth_allowance": dict(st.girth_allowance),
                      "ball_width_allowance": st.ball_width_allowance,
                      "min_clearance": dict(st.min_clearance)},
        "standard_last": {"source": std.source, "size": std.metadata.get("size"),
                          "width": std.metadata.get("width"), "side": std.metadata.get("side"),
                          "reasons": list(selection.reasons) if selection else []},
        "features": features,
        "foot": {k: _r(foot[k]) for k in keys if k in foot},
        "standard_last_measures": {k: _r(std_m[k]) for k in keys if k in std_m},
        "last": last_vals,
        "targets": {k: _r(v) for k, v in targets.items()},
        "deviation": {k: _r(mc[k] - v) for k, v in targets.items() if k in mc},
        "clearance": {"min": _r(c.min()) if len(c) else None, "max": _r(c.max()) if len(c) else None,
                      "mean": _r(c.mean()) if len(c) else None,
                      "definition": "foot-to-last distance, positive = room: radial in each "
                                    "section, 3D past the foot's ends; the leg above the cone "
                                    "is left out"},
        "local_modification": {
            "sections": len(info),
            "designer_sections": sum(1 for i in info if i.get("designer")),
            "constraints": int(sum(i["constraints"] for i in info)),
            "max_violation_before": _r(max([i["violation_before"] for i in info], default=0.0)),
            "max_violation_after": _r(max([i["violation_after"] for i in info], default=0.0)),
            "weights": [_r(min([i["min_weight"] for i in info], default=1.0), 4),
                        _r(max([i["max_weight"] for i in info], default=1.0), 4)]},
        "loop": history,
        "timings_s": tm,
        "notes": list(notes) + list(fit.notes) + list(seg.notes) + list(mc.notes),
    }
