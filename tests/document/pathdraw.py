"""Where FreeCAD draws a Path with rotary words, for tests that check it lies on the last.

FreeCAD's PathSegmentWalker draws the position of a G0/G1 turned back by -A about the X
axis through Path.Center, interpolating the A travel of a move.  This module does the
same in numpy (absolute moves only: our posts write G90), and tests first check it
against FreeCAD's own Path.BoundBox, which the walker computes, before trusting it.
"""
import numpy as np

AXES = "XYZA"


def moves(path):
    """(kind, X, Y, Z, A) after each G0/G1 (kind 0 rapid, 1 feed), modal words carried,
    starting from FreeCAD's start position (the origin, A = 0)."""
    state = dict.fromkeys(AXES, 0.0)
    rows = [(0,) + tuple(state[k] for k in AXES)]
    for c in path.Commands:
        if c.Name not in ("G0", "G00", "G1", "G01"):
            continue
        p = c.Parameters
        for k in AXES:
            if k in p:
                state[k] = float(p[k])
        rows.append((0 if c.Name in ("G0", "G00") else 1,) + tuple(state[k] for k in AXES))
    return np.array(rows, float)


def turned(xyz, a_deg, centre=(0.0, 0.0, 0.0)):
    """Points (n, 3) turned by -A about X through centre (FreeCAD's yawPitchRoll(0, 0, -A))."""
    c = np.asarray(centre, float)
    q = np.asarray(xyz, float) - c
    a = np.radians(a_deg)
    ca, sa = np.cos(a), np.sin(a)
    return np.c_[q[:, 0], q[:, 1] * ca + q[:, 2] * sa, -q[:, 1] * sa + q[:, 2] * ca] + c


def drawn(path, step_deg=1.0):
    """(points, kind): the drawn polyline in the Path's own frame (before its Placement),
    moves with A travel split every step_deg degrees; kind per point (of its move)."""
    mv = moves(path)
    centre = tuple(path.Center)
    pts, kind = [turned(mv[:1, 1:4], mv[:1, 4], centre)], [mv[:1, 0]]
    d_a = np.abs(np.diff(mv[:, 4]))
    n = np.maximum(np.ceil(d_a / step_deg).astype(int), 1)
    for k in np.unique(n):
        i = np.flatnonzero(n == k)
        t = np.arange(1, k + 1) / k                          # the end point included
        a0, a1 = mv[i, 1:], mv[i + 1, 1:]
        seg = a0[:, None, :] + t[None, :, None] * (a1 - a0)[:, None, :]
        seg = seg.reshape(-1, 4)
        pts.append(turned(seg[:, :3], seg[:, 3], centre))
        kind.append(np.repeat(mv[i + 1, 0], k))
    return np.vstack(pts), np.concatenate(kind)


def placed(points, placement):
    """Points (n, 3) through a FreeCAD Placement (the Path object's)."""
    m = np.array(placement.toMatrix().A, float).reshape(4, 4)
    return np.asarray(points, float) @ m[:3, :3].T + m[:3, 3]


def box(points):
    p = np.asarray(points, float)
    return np.r_[p.min(axis=0), p.max(axis=0)]


def excess(outer, inner):
    """How far each face of box `outer` stands out of box `inner` (mm; negative: inside),
    as (xmin, ymin, zmin, xmax, ymax, zmax)."""
    return np.r_[inner[:3] - outer[:3], outer[3:] - inner[3:]]


def freecad_box(bb):
    return np.array([bb.XMin, bb.YMin, bb.ZMin, bb.XMax, bb.YMax, bb.ZMax], float)
