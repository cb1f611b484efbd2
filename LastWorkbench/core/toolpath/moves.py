"""The control's moves between cutter locations, sampled so the samples bound the whole move.

The control interpolates A, z and R linearly between two cutter locations (joint
space), so the ball centre runs on a piece of a helix-like curve.  A check at a few
fractions of each move (a quarter, a half...) says nothing between them, and at the
heel and toe the true cutter location jumps by millimetres within hundredths of a
millimetre of z.  Cut each move into pieces at most `h` long instead: every point of
the ball swept along a piece lies within r + sag of the piece's chord (sag: the curve's
distance from it), and that capsule lies in the two balls of radius
rho = sqrt((r + sag)^2 + (chord / 2)^2) at the piece's ends.  A ball of radius rho at c
enters the last by at most (r - d(c)) + (rho - r), and r - d(c) <= R*(c) - R (moving
the ball out radially by R* - R lifts it clear).  So the largest R* - R over the
samples, plus the margin rho - r, bounds the depth of the tool over every move: no
point of any move is left unchecked.  The margin is quadratic in h: h^2 / 8r, 0.001 mm
at h = 0.155 for a 6 mm ball.

Why by hand: a bound for joint-space moves of a rotary machine is in no library.
"""
import numpy as np


def spacing_for_margin(radius, margin=1e-3):
    """The piece length h whose margin rho - r is `margin` on a straight move."""
    return 2.0 * float(np.sqrt(2.0 * radius * margin + margin * margin))


def move_lengths(a0, z0, R0, a1, z1, R1):
    """Length of each move in joint space, the arc taken at the larger radius: a move
    cut into pieces no longer than h by it has chords no longer than h."""
    Rm = np.maximum(np.abs(R0), np.abs(R1))
    return np.sqrt((Rm * np.radians(a1 - a0)) ** 2 + (z1 - z0) ** 2 + (R1 - R0) ** 2)


def xyz(a_deg, z, R):
    ar = np.radians(a_deg)
    return np.c_[R * np.sin(ar), R * np.cos(ar), z]


def cover_moves(a0, z0, R0, a1, z1, R1, radius, h):
    """Samples inside moves (start arrays a0, z0, R0; end arrays a1, z1, R1) that, with
    the moves' ends, bound the whole of them (module docstring): each move cut into
    ceil(L / h) equal pieces in joint space.  Returns (k, t, margin): the move and the
    fraction of every sample strictly inside (0 < t < 1), and per move the margin
    rho - r of its worst piece."""
    a0, z0, R0, a1, z1, R1 = (np.asarray(x, float) for x in (a0, z0, R0, a1, z1, R1))
    m = np.maximum(np.ceil(move_lengths(a0, z0, R0, a1, z1, R1) / h).astype(np.int64), 1)
    # the pieces are equal in joint space: one chord and sag per move bound them all
    Rmax = np.maximum(np.abs(R0), np.abs(R1))
    phi = np.radians(np.abs(a1 - a0)) / m
    dR, dz = np.abs(R1 - R0) / m, np.abs(z1 - z0) / m
    chord = np.sqrt((2.0 * Rmax * np.sin(0.5 * phi)) ** 2 + dR ** 2 + dz ** 2)
    # |c''| dt^2 / 8, |c''| = a' sqrt(4 R'^2 + R^2 a'^2) for R and a linear in t
    sag = phi * np.sqrt(4.0 * dR ** 2 + (Rmax * phi) ** 2) / 8.0
    margin = np.sqrt((radius + sag) ** 2 + 0.25 * chord ** 2) - radius
    inner = m - 1
    k = np.repeat(np.arange(len(m)), inner)
    j = np.arange(int(inner.sum())) - np.repeat(np.cumsum(inner) - inner, inner) + 1
    return k, j / m[k], margin


def cover_path(a, z, R, radius, h):
    """The samples of a whole polyline of moves, its cutter locations included: (a, z,
    R of every sample, its margin)."""
    a, z, R = (np.asarray(x, float) for x in (a, z, R))
    k, t, margin = cover_moves(a[:-1], z[:-1], R[:-1], a[1:], z[1:], R[1:], radius, h)
    kk = np.r_[np.arange(len(a) - 1), k]
    tt = np.r_[np.zeros(len(a) - 1), t]
    order = np.argsort(kk + tt, kind="stable")              # along the path
    kk, tt = kk[order], tt[order]
    # each location takes the larger margin of its two moves
    e_loc = np.maximum(np.r_[margin, 0.0], np.r_[0.0, margin])
    e = np.where(tt == 0.0, e_loc[kk], margin[kk])
    return (np.r_[a[kk] + tt * (a[kk + 1] - a[kk]), a[-1]],
            np.r_[z[kk] + tt * (z[kk + 1] - z[kk]), z[-1]],
            np.r_[R[kk] + tt * (R[kk + 1] - R[kk]), R[-1]],
            np.r_[e, e_loc[-1]])
