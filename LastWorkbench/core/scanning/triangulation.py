"""Pixel ray x laser plane -> stage frame; one cross-section per stage step, merged from all units.

Camera model: OpenCV's pinhole with radial/tangential distortion (k1 k2 p1 p2 k3); a pixel's
ray comes from cv2.undistortPointsIter with a tight stopping rule, so the renderer and the
pipeline invert the distortion the same (exact) way.
"""
from dataclasses import dataclass, field

import cv2
import numpy as np

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
_RAY_MAPS = {}                         # (K, dist, size) -> ray map, a few scanners' cameras


@dataclass
class CameraModel:
    K: np.ndarray                      # 3x3 intrinsics
    dist: np.ndarray                   # (5,) k1 k2 p1 p2 k3
    size: tuple                        # (width, height) in pixels

    def __post_init__(self):
        self.K = np.asarray(self.K, float).reshape(3, 3)
        self.dist = np.asarray(self.dist, float).reshape(-1)
        self.size = (int(self.size[0]), int(self.size[1]))
        self._map = None

    def normalized(self, uv):
        """Undistorted normalised image coordinates (x, y) of pixels uv (N, 2)."""
        uv = np.asarray(uv, np.float64).reshape(-1, 1, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        xy = cv2.undistortPointsIter(uv, self.K, self.dist, None, None, _UNDISTORT_CRITERIA)
        return xy.reshape(-1, 2)

    def rays(self, uv):
        """Unnormalised ray directions (x, y, 1) in the camera frame."""
        xy = self.normalized(uv)
        return np.c_[xy, np.ones(len(xy))]

    def ray_map(self):
        """(h, w, 3) rays of every pixel centre, computed once per set of intrinsics (the
        renderer's hot path; each simulated scan builds its cameras afresh)."""
        if self._map is None:
            key = (self.K.tobytes(), self.dist.tobytes(), self.size)
            m = _RAY_MAPS.get(key)
            if m is None:
                w, h = self.size
                u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
                m = self.rays(np.c_[u.ravel(), v.ravel()]).reshape(h, w, 3)
                m.flags.writeable = False
                if len(_RAY_MAPS) >= 16:
                    _RAY_MAPS.pop(next(iter(_RAY_MAPS)))
                _RAY_MAPS[key] = m
            self._map = m
        return self._map

    def project(self, pts_cam):
        """Camera-frame points (N, 3) to distorted pixels (N, 2)."""
        p = np.asarray(pts_cam, np.float64).reshape(-1, 1, 3)
        if len(p) == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def to_dict(self):
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "size": list(self.size)}

    @classmethod
    def from_dict(cls, d):
        return cls(d["K"], d["dist"], d["size"])


def plane_from_points(points):
    """Least-squares plane (unit normal n, offset d with n.p = d) and the RMS residual."""
    p = np.asarray(points, float)
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    rms = s[-1] / np.sqrt(len(p))
    return n, float(n @ c), float(rms)


def intersect_plane(rays, n, d, origin=None):
    """Points where rays from origin (default the camera centre 0) meet the plane n.p = d."""
    rays = np.asarray(rays, float)
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    denom = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (d - o @ n) / denom
    pts = o + t[:, None] * rays
    bad = ~np.isfinite(t) | (t <= 0) | (np.abs(denom) < 1e-9)
    pts[bad] = np.nan
    return pts


def triangulate_pixels(uv, camera, plane_cam):
    """Stripe pixels of one camera to camera-frame 3D points on its laser plane (n, d)."""
    n, d = plane_cam
    return intersect_plane(camera.rays(uv), np.asarray(n, float), float(d))


@dataclass
class UnitGeometry:
    """One calibrated camera and the laser sheet of its unit: what triangulation needs."""
    camera: CameraModel
    R: np.ndarray                      # camera -> global rotation at the reference stage position
    t: np.ndarray                      # camera centre in the global frame at the reference position
    plane_n: np.ndarray                # its unit's laser plane in the camera frame: n.p = d
    plane_d: float
    unit: int = 0                      # the laser+camera unit (laser) the camera belongs to

    def to_global(self, pts_cam, stage_offset, axis):
        """Camera points to the global frame with the carriage moved stage_offset mm along axis."""
        return pts_cam @ np.asarray(self.R).T + np.asarray(self.t) + stage_offset * np.asarray(axis)


def unit_points(uv, unit, stage_mm, ref_mm, axis):
    """Stripe pixels of one camera (a UnitGeometry) at one stage position to global points
    (NaN rows dropped)."""
    pc = triangulate_pixels(uv, unit.camera, (unit.plane_n, unit.plane_d))
    ok = np.isfinite(pc).all(axis=1)
    return unit.to_global(pc[ok], stage_mm - ref_mm, axis), ok


@dataclass
class Section:
    index: int
    stage_mm: float
    points: np.ndarray                 # (N, 3) global frame
    units: np.ndarray                  # (N,) unit (laser sheet) of each point
    cameras: np.ndarray = None         # (N,) camera that saw each point
    notes: list = field(default_factory=list)
    gap_deg: float = 360.0             # largest angular gap about the centroid (section_gaps)
    gap_mm: float = float("inf")       # largest step between angular neighbours, mm
    closed: bool = False               # both within the config's bounds
    flux: np.ndarray = None            # (N,) stripe flux of each point's column (stripe.py)


def clean_section(points, units, axis, centre, max_radius=None, k=8, cut_mm=0.3, mad_k=6.0):
    """Drop stray points of one section: outside the working radius, or off the local curve.

    Each point is compared with the line through its k nearest neighbours (in the section
    plane); a point further than max(cut_mm, mad_k * robust sigma) is an outlier.  Done by
    hand because it needs the section's own 2D neighbourhood, which no library cleans for us.
    Returns the keep mask.
    """
    from scipy.spatial import cKDTree
    p = np.asarray(points, float)
    keep = np.ones(len(p), bool)
    if len(p) == 0:
        return keep
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    rel = p - centre
    radial = rel - np.outer(rel @ axis, axis)
    if max_radius is not None:
        keep &= np.linalg.norm(radial, axis=1) <= max_radius
    idx = np.flatnonzero(keep)
    if len(idx) < k + 2:
        return keep
    q = p[idx]
    tree = cKDTree(q)
    _, nb = tree.query(q, k=k + 1)
    nbp = q[nb[:, 1:]]                                  # (N, k, 3) neighbours without self
    c = nbp.mean(axis=1)
    dvec = nbp - c[:, None, :]
    cov = np.einsum("nki,nkj->nij", dvec, dvec)
    _, vecs = np.linalg.eigh(cov)
    tangent = vecs[:, :, 2]                             # largest spread: the curve's direction
    r = q - c
    off = r - (np.einsum("ni,ni->n", r, tangent))[:, None] * tangent
    off -= np.outer(off @ axis, axis)                   # along the stage axis is not an error
    dist = np.linalg.norm(off, axis=1)
    sigma = 1.4826 * np.median(dist) + 1e-9
    bad = dist > max(cut_mm, mad_k * sigma)
    keep[idx[bad]] = False
    return keep


def _across(axis):
    """Two unit vectors spanning the plane across the stage axis."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def angular_gap_deg(points, centre, axis):
    """Largest angular gap (degrees) of a section's points seen from the stage axis at centre."""
    p = np.asarray(points, float)
    if len(p) < 2:
        return 360.0
    e1, e2 = _across(axis)
    rel = p - centre
    ang = np.sort(np.arctan2(rel @ e2, rel @ e1))
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    return float(np.degrees(gaps.max()))


def section_closure(points, axis):
    """How closed a section is: (largest angular gap in degrees about its centroid, that
    gap's length in mm), in the plane across the stage axis.

    The angle is what the Fit stage counts a gap by; the length (the angle times the mean
    radius of the two points either side) says how much surface it leaves out: at a
    small section a large angle is a short gap.  (360, inf) for fewer than 3 points."""
    p = np.asarray(points, float)
    if len(p) < 3:
        return 360.0, float("inf")
    e1, e2 = _across(axis)
    rel = p - p.mean(axis=0)
    q = np.c_[rel @ e1, rel @ e2]
    ang = np.arctan2(q[:, 1], q[:, 0])
    o = np.argsort(ang)
    ang, rad = ang[o], np.hypot(q[o, 0], q[o, 1])
    gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
    i = int(np.argmax(gaps))
    length = gaps[i] * 0.5 * (rad[i] + rad[(i + 1) % len(rad)])
    return float(np.degrees(gaps[i])), float(length)


def sheet_positions(cameras, axis, point):
    """Where each camera's laser sheet (its calibrated plane, UnitGeometry) crosses the line
    along the stage axis through point (global frame), in mm along the axis with the stage
    at the calibration's reference position."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    q = np.asarray(point, float)
    out = []
    for u in cameras:
        n = np.asarray(u.R) @ np.asarray(u.plane_n, float)        # the plane in the global frame
        d = float(u.plane_d) + n @ np.asarray(u.t, float)
        out.append((d - n @ q) / (n @ a))
    return np.array(out)


def sheet_shifts(positions, spacing):
    """Stage steps (integers) to take each sheet's curve from so that the sheets of one
    section lie together along the axis.

    positions: each sheet's position along the axis (sheet_positions, one per sheet).  The
    sheets of a built scanner are not coplanar (a laser tilted 0.4 degree about its fan
    origin 260 mm out moves its sheet 1.8 mm along the axis): taken at one stage step they
    cut the foot up to a few mm apart, which where the foot's outline changes fast along
    it (the heel and toe caps) makes one section of curves of different sizes.  Taking a
    sheet's curve from a neighbouring step moves it by a whole spacing; the shifts chosen
    leave the sheets the least spread (at most one spacing, usually much less).
    Returns (shifts, residual positions relative to the section's position)."""
    p = np.asarray(positions, float)
    h = float(spacing)
    best = None
    for c in np.r_[p, p + 0.5 * h]:                   # the section's position, candidates
        k = np.rint((c - p) / h)
        r = p + k * h - c
        key = (np.ptp(r), np.abs(k).sum(), np.abs(r).max())
        if best is None or key < best[0]:
            best = (key, k.astype(int), r)
    k, r = best[1], best[2]
    return k - int(np.rint(np.median(k))), r
