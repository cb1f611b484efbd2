"""Ball-end cutter geometry and the scallop it leaves on a curved surface."""
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class BallCutter:
    diameter: float
    flute_length: float = 30.0

    def __post_init__(self):
        if not np.isfinite(self.diameter) or self.diameter <= 0:
            raise InputError("tool", f"tool diameter must be > 0 mm (got {self.diameter})")

    @property
    def radius(self):
        return 0.5 * self.diameter


def flat_scallop(radius, stepover):
    """h = R - sqrt(R^2 - (s/2)^2): the flat-surface textbook value (FIELD.md)."""
    s = np.asarray(stepover, float)
    return radius - np.sqrt(np.maximum(radius ** 2 - 0.25 * s ** 2, 0.0))


def scallop_on_centre_curve(radius, chord_arc, kappa_c):
    """Exact cusp height between two ball positions on a centre curve (the curve of ball
    centres) with signed curvature kappa_c (> 0 convex, the centre of curvature inside the
    material), the centres `chord_arc` apart along that curve.

    The balls' boundaries meet on the bisector at distance d from the centre of curvature
    O; the surface under them is at rho_c -/+ r.  Flat limit: s^2/(8r) (1 - r kappa_c).
    """
    r = float(radius)
    s = np.asarray(chord_arc, float)
    k = np.asarray(kappa_c, float)
    flat = np.abs(k) < 1e-9
    kk = np.where(flat, 1.0, k)
    rho = 1.0 / np.abs(kk)
    half = 0.5 * s / rho                                # half angle between the centres
    off = np.sqrt(np.maximum(r * r - (rho * np.sin(half)) ** 2, 0.0))
    sag = 2.0 * rho * np.sin(0.5 * half) ** 2           # rho (1 - cos half), no cancellation
    convex = r - off - sag
    concave = r - off + sag
    h = np.where(kk > 0, convex, concave)
    return np.where(flat, flat_scallop(r, s), h)


def stepover_for_scallop(radius, scallop, kappa_c):
    """Largest centre-curve arc between passes whose cusp stays at `scallop`: the exact
    inverse of scallop_on_centre_curve (closed form: the cusp distance d is known, so the
    half angle follows from the law of cosines)."""
    r, h = float(radius), float(scallop)
    k = np.asarray(kappa_c, float)
    flat_s = 2.0 * np.sqrt(max(r * r - (r - h) ** 2, 0.0))
    flat = np.abs(k) < 1e-9
    kk = np.where(flat, 1.0, k)
    rho = 1.0 / np.abs(kk)
    # convex: cusp at d = rho - r + h from O; concave: d = rho + r - h
    d = np.where(kk > 0, rho - r + h, rho + r - h)
    # law of cosines as 1 - cos(half) = h (2r - h) / (2 d rho): the arccos of the usual
    # form cancels to 0 for a nearly straight meridian (|kappa| ~ 1e-9 gave s = 0 and a
    # 0.17 mm pitch in the middle of a last)
    with np.errstate(divide="ignore", invalid="ignore"):
        sin2 = h * (2.0 * r - h) / (4.0 * d * rho)
    half = 2.0 * np.arcsin(np.sqrt(np.clip(np.where(d > 0, sin2, 1.0), 0.0, 1.0)))
    s = 2.0 * half * rho
    # a convex centre curve tighter than the ball (rho < r - h) has no cusp there at all:
    # the balls overlap everywhere; cap with the flat value scaled by the convex gain
    s = np.where((kk > 0) & (rho <= r - h), flat_s * 4.0, s)
    return np.where(flat, flat_s, s)
