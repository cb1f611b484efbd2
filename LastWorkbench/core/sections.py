"""Cross-sections of a scan perpendicular to its long axis (canonical Z).

Meshes are cut exactly: each plane meets a triangle in a segment whose ends lie on the
triangle's edges, and segments are chained through the shared edges, so the loop follows
the mesh topology.  Where the scan has holes (under the arch, the open top at the ankle)
the chains are open; they are joined end to nearest end, and the closed fit bridges the
gaps (the data are never padded).  Several closed loops in one plane (separate toes) are
replaced by their polar envelope.

Point clouds are binned in thin slabs around each plane, ordered by angle about the slab
centre, and cleaned of outliers by a running median of the radius.

Every section is returned counter-clockwise seen from +Z looking back (x right, y up),
starting at the plantar point below its centre, so seams line up along the last.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from .errors import InputError

MIN_SECTION_POINTS = 16


@dataclass
class Section:
    z: float
    points: np.ndarray            # (m, 2) x, y in the plane z, ordered, closed implicitly
    gaps: int = 0                 # openings bridged by the fit (scan holes, open top)
    method: str = "mesh"          # "mesh" | "mesh-cut" (top cut closed straight) | "mesh-envelope" | "cloud"
    notes: list = field(default_factory=list)


def plane_positions(z_min, z_max, spacing):
    """Planes at whole multiples of the spacing strictly inside the scan's length."""
    if not (0.05 <= spacing <= 50):
        raise InputError("spacing", f"{spacing} mm is outside 0.05-50 mm")
    first = np.floor(z_min / spacing) + 1
    last = np.ceil(z_max / spacing) - 1
    return np.arange(first, last + 1) * spacing


def _orient(pts):
    """Counter-clockwise, starting at the lowest point near the centre line."""
    x, y = pts[:, 0], pts[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    if area < 0:
        pts = pts[::-1]
    c = pts.mean(axis=0)
    ang = np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0])
    start = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang + np.pi / 2))))))
    return np.roll(pts, -start, axis=0)


def _chains(seg_edges, seg_pts):
    """Chain segments that share a mesh edge: [(points, closed)]."""
    ends = {}
    for s, (e0, e1) in enumerate(seg_edges):
        ends.setdefault(e0, []).append((s, 0))
        ends.setdefault(e1, []).append((s, 1))
    used = np.zeros(len(seg_edges), bool)

    def walk(edge, stop):
        out = []
        while edge != stop:
            nxt = next(((s, side) for s, side in ends[edge] if not used[s]), None)
            if nxt is None:
                return out, False
            s, side = nxt
            used[s] = True
            out.append(seg_pts[s][1 - side])
            edge = seg_edges[s][1 - side]
        return out, True

    chains = []
    for start in range(len(seg_edges)):
        if used[start]:
            continue
        used[start] = True
        e0, e1 = seg_edges[start]
        fwd, closed = walk(e1, e0)
        line = [seg_pts[start][0], seg_pts[start][1]] + fwd
        if closed:
            line = line[:-1]             # the walk came back to the first point
        else:
            back, _ = walk(e0, None)
            line = back[::-1] + line
        chains.append((np.array(line), closed))
    return chains


def _join_open(chains):
    """Join open chains end to nearest end into one loop; returns points and how many
    of the joins crossed the top cut (see _cut_bridge)."""
    chains = sorted(chains, key=lambda c: -len(c))
    loop = [chains.pop(0)]
    while chains:
        end = loop[-1][-1]
        d_start = [np.linalg.norm(c[0] - end) for c in chains]
        d_end = [np.linalg.norm(c[-1] - end) for c in chains]
        i_s, i_e = int(np.argmin(d_start)), int(np.argmin(d_end))
        if d_start[i_s] <= d_end[i_e]:
            loop.append(chains.pop(i_s))
        else:
            loop.append(chains.pop(i_e)[::-1])
    top = max(c[:, 1].max() for c in loop)
    height = top - min(c[:, 1].min() for c in loop)
    out, cuts = [], 0
    for i, c in enumerate(loop):
        out.append(c)
        bridge = _cut_bridge(c[-1], loop[(i + 1) % len(loop)][0], top, height)
        if bridge is not None:
            out.append(bridge)
            cuts += 1
    return np.vstack(out), cuts


def _cut_bridge(a, b, top, height):
    """Points along the straight chord of a gap that is the scan's top cut (the leg
    opening): both ends at the top of the section.  A smooth closed fit would otherwise
    arch over the opening like a dome; a last is clipped flat there (its cone)."""
    if min(a[1], b[1]) < top - 0.08 * height:
        return None
    length = np.linalg.norm(b - a)
    if length < 2.0:
        return None
    t = np.linspace(0, 1, int(np.ceil(length / 1.0)) + 1)[1:-1]
    return a + t[:, None] * (b - a)


def polar_envelope(points, bins=360):
    """Outermost point per angular bin about the centre: the section a last would wrap."""
    c = 0.5 * (points.min(axis=0) + points.max(axis=0))
    d = points - c
    ang = np.arctan2(d[:, 1], d[:, 0])
    rad = np.hypot(d[:, 0], d[:, 1])
    b = ((ang + np.pi) / (2 * np.pi) * bins).astype(int) % bins
    order = np.lexsort((-rad, b))
    first = order[np.r_[True, b[order][1:] != b[order][:-1]]]
    return points[first[np.argsort(ang[first])]], bins - len(first)


def _dedupe(pts, tol=1e-6):
    keep = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1) > tol
    return pts[keep]


def mesh_sections(vertices, faces, spacing=2.0, where="scan"):
    """Exact plane cuts of a triangle mesh in canonical coordinates."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    vz = v[:, 2]
    tz = vz[f]
    tmin, tmax = tz.min(axis=1), tz.max(axis=1)
    order = np.argsort(tmin)
    sections = []
    for z0 in plane_positions(vz.min(), vz.max(), spacing):
        z = z0
        if np.any(np.abs(vz - z) < 1e-9):          # no vertex exactly on the plane
            z = z0 + 1e-7
        cand = order[: np.searchsorted(tmin[order], z)]
        cand = cand[tmax[cand] > z]
        if len(cand) == 0:
            continue
        tri = f[cand]
        above = vz[tri] > z
        # the lone vertex on its side of the plane and the two edges it starts
        lone_is_above = above.sum(axis=1) == 1
        lone = np.where(lone_is_above, np.argmax(above, axis=1), np.argmin(above, axis=1))
        a = tri[np.arange(len(tri)), lone]
        b = tri[np.arange(len(tri)), (lone + 1) % 3]
        c = tri[np.arange(len(tri)), (lone + 2) % 3]

        def cut(p, q):
            t = (z - vz[p]) / (vz[q] - vz[p])
            return v[p, :2] + t[:, None] * (v[q, :2] - v[p, :2])

        pa, pb = cut(a, b), cut(a, c)
        eab = np.sort(np.stack([a, b], 1), axis=1)
        eac = np.sort(np.stack([a, c], 1), axis=1)
        seg_edges = [((e1[0], e1[1]), (e2[0], e2[1])) for e1, e2 in zip(eab.tolist(), eac.tolist())]
        seg_pts = list(zip(pa, pb))
        chains = _chains(seg_edges, seg_pts)
        closed = [c for c, is_closed in chains if is_closed and len(c) >= 3]
        opened = [c for c, is_closed in chains if not is_closed]
        if len(closed) == 1 and sum(len(c) for c in opened) < 0.05 * len(closed[0]):
            pts, gaps, method = closed[0], 0, "mesh"
        elif not closed:
            pts, cuts = _join_open(opened)
            gaps, method = len(opened) - cuts, ("mesh-cut" if cuts else "mesh")
        else:
            pts, gaps = polar_envelope(np.vstack(closed + opened))
            gaps, method = int(gaps > 0), "mesh-envelope"
        pts = _dedupe(pts)
        if len(pts) >= 3:
            sections.append(Section(float(z0), _orient(pts), gaps, method))
    return sections


def cloud_sections(points, spacing=2.0, slab=None, where="scan"):
    """Sections of a point cloud: thin slabs, angular order, running-median outlier cut."""
    p = np.asarray(points, dtype=float)
    half = 0.5 * (slab if slab else min(spacing, 1.0))
    order = np.argsort(p[:, 2])
    zs = p[order, 2]
    sections = []
    for z0 in plane_positions(zs[0], zs[-1], spacing):
        lo, hi = np.searchsorted(zs, [z0 - half, z0 + half])
        pts = p[order[lo:hi], :2]
        if len(pts) < MIN_SECTION_POINTS:
            sections.append(Section(float(z0), pts, 0, "cloud", ["too few points"]))
            continue
        c = np.median(pts, axis=0)
        d = pts - c
        ang = np.arctan2(d[:, 1], d[:, 0])
        s = np.argsort(ang)
        pts, ang = pts[s], ang[s]
        rad = np.hypot(*(pts - c).T)
        win = max(5, min(31, len(pts) // 20) | 1)
        res = rad - median_filter(rad, size=win, mode="wrap")
        mad = 1.4826 * np.median(np.abs(res)) + 1e-9
        keep = np.abs(res) <= max(6 * mad, 0.5)
        pts = _dedupe(pts[keep])
        gaps = int(np.sum(np.diff(np.r_[ang[keep], ang[keep][0] + 2 * np.pi]) > np.radians(10)))
        sec = Section(float(z0), _orient(pts), gaps, "cloud")
        if (~keep).sum():
            sec.notes.append(f"{int((~keep).sum())} outliers removed")
        sections.append(sec)
    return sections


def scan_sections(points, faces=None, spacing=2.0, where="scan"):
    """Sections of a canonical-frame scan; too-small end sections are dropped with a note,
    an empty section between good ones is an error (the scan is broken there)."""
    if faces is not None and len(faces):
        secs = mesh_sections(points, faces, spacing, where)
    else:
        secs = cloud_sections(points, spacing, where=where)
    ok = [len(s.points) >= MIN_SECTION_POINTS for s in secs]
    if not any(ok):
        raise InputError(where, f"no cross-section has {MIN_SECTION_POINTS} points at {spacing} mm spacing")
    first, last = ok.index(True), len(ok) - 1 - ok[::-1].index(True)
    for s, good in zip(secs[first:last + 1], ok[first:last + 1]):
        if not good:
            raise InputError(where, f"section at z = {s.z:.1f} mm has only {len(s.points)} points "
                                    f"(at least {MIN_SECTION_POINTS} needed): the scan is broken there")
    return secs[first:last + 1], len(secs) - (last - first + 1)
