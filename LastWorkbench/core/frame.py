"""The canonical frame every stage works in, found from the scan itself.

Convention (documented in the README):
  origin  the heel point (rearmost point of the heel) projected onto the plantar plane;
  +Y      up, normal to the plantar (ground) plane; the foot stands on y = 0;
  +Z      from heel to toe along the long axis of the footprint;
  +X      Y x Z (right-handed), i.e. across the foot.
The same rules apply to a left or a right foot and to a last (whose bottom is the plane).

How: the plantar plane is the supporting plane of the convex hull that carries the most
facet area (the foot or last stands on it: heel, ball and toes touch it, so its hull
facets are large and coplanar); the long axis is the principal axis of the low part of
the scan projected onto that plane (the leg above the ankle would tilt it); the heel end
is the end under the ankle, where the scan is tallest.
"""
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .errors import InputError

# facets within this angle of each other count as one supporting plane
PLANE_ANGLE_DEG = 4.0
MAX_HULL_POINTS = 30000


@dataclass
class Frame:
    rotation: np.ndarray      # 3x3, rows are the canonical X, Y, Z axes in scan coordinates
    origin: np.ndarray        # the canonical origin in scan coordinates (mm)

    def apply(self, points):
        return (np.asarray(points, dtype=float) - self.origin) @ self.rotation.T

    @property
    def matrix(self):
        """4x4 homogeneous transform from scan to canonical coordinates."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = -self.rotation @ self.origin
        return m


def _plantar_normal(points, where):
    pts = points
    if len(pts) > MAX_HULL_POINTS:
        pts = pts[np.random.default_rng(0).choice(len(pts), MAX_HULL_POINTS, replace=False)]
    try:
        hull = ConvexHull(pts)
    except QhullError as exc:
        raise InputError(where, f"the points are flat or degenerate, not a 3D foot ({str(exc).splitlines()[0]})")
    normals = hull.equations[:, :3]
    tri = pts[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cos_lim = np.cos(np.radians(PLANE_ANGLE_DEG))
    # area carried by the directions of the largest facets: the plantar plane carries most
    cand = np.argsort(-area)[:200]
    support = (normals[cand] @ normals.T > cos_lim) @ area
    best = int(cand[np.argmax(support)])
    # the largest facet of that group is an exact supporting plane (3 contact points)
    group = np.flatnonzero(normals @ normals[best] > cos_lim)
    n = normals[group[np.argmax(area[group])]]
    return n / np.linalg.norm(n), float(support.max())


def find_frame(points, where="scan"):
    """Frame of a foot or last scan (points in mm)."""
    pts = np.asarray(points, dtype=float)
    down, _ = _plantar_normal(pts, where)
    up = -down
    height = pts @ up
    height = height - height.min()
    top = height.max()
    if top < 20.0:
        raise InputError(where, f"the scan is only {top:.1f} mm tall over its base plane; not a foot")
    # long axis: principal axis of the lower part, in the plantar plane
    low = pts[height <= 0.35 * top]
    flat = low - np.outer(low @ up, up)
    flat = flat - flat.mean(axis=0)
    _, _, vt = np.linalg.svd(flat, full_matrices=False)
    axis = vt[0] - (vt[0] @ up) * up
    axis /= np.linalg.norm(axis)
    z = pts @ axis
    tall = height >= 0.6 * top
    if np.mean(z[tall]) > 0.5 * (z.min() + z.max()):   # the ankle stands over the heel
        axis = -axis
        z = -z
    x_axis = np.cross(up, axis)
    # heel point: rearmost point of the heel, below the ankle
    heel_zone = height <= 0.2 * np.ptp(z)
    i_heel = np.flatnonzero(heel_zone)[np.argmin(z[heel_zone])]
    origin = pts[i_heel] - height[i_heel] * up
    return Frame(np.vstack([x_axis, up, axis]), origin)
