"""Meshes for the toolpath tests: exact polyhedra (closed-form cutter locations) and a
coarse tessellation of a real standard last from resources/lastdb (no FreeCAD needed)."""
import os

import numpy as np

from LastWorkbench.core.toolpath.surface import Surface

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def ring_mesh(rings, cap=True):
    """Triangulate stacked closed rings (n_rings, m, 3) with planar fan caps at both ends."""
    rings = np.asarray(rings, float)
    n, m = rings.shape[:2]
    v = rings.reshape(-1, 3)
    faces = []
    i = np.arange(m)
    j = (i + 1) % m
    for k in range(n - 1):
        a, b = k * m + i, k * m + j
        c, d = (k + 1) * m + i, (k + 1) * m + j
        faces += [np.c_[a, b, d], np.c_[a, d, c]]
    if cap:
        c0 = len(v)
        c1 = c0 + 1
        v = np.vstack([v, rings[0].mean(0), rings[-1].mean(0)])
        faces += [np.c_[np.full(m, c0), j, i], np.c_[np.full(m, c1), (n - 1) * m + i, (n - 1) * m + j]]
    return v, np.vstack(faces)


def prism(n_sides=12, apothem=30.0, z0=0.0, z1=100.0, n_rings=6, centre=(0.0, 0.0), phase=0.0):
    """A regular prism about an axis parallel to Z; flat facets, so its cutter locations
    are known exactly (facet or edge contact)."""
    circ = apothem / np.cos(np.pi / n_sides)
    th = phase + np.pi / n_sides + 2 * np.pi * np.arange(n_sides) / n_sides   # vertex angles
    zs = np.linspace(z0, z1, n_rings)
    rings = np.array([np.c_[centre[0] + circ * np.sin(th), centre[1] + circ * np.cos(th),
                            np.full(n_sides, z)] for z in zs])
    return ring_mesh(rings)


def prism_centre_radius(a_deg, r, n_sides=12, apothem=30.0, phase=0.0):
    """Closed form for prism(): max over facets (plane at the apothem) and vertical edges."""
    a = np.radians(np.asarray(a_deg, float))[..., None]
    k = np.arange(n_sides)
    facet_dir = phase + 2 * np.pi * k / n_sides                 # facet normals
    edge_dir = phase + np.pi / n_sides + 2 * np.pi * k / n_sides
    circ = apothem / np.cos(np.pi / n_sides)
    half_w = circ * np.sin(np.pi / n_sides)
    phi = a - facet_dir
    cphi = np.cos(phi)
    H = (apothem + r) / np.where(cphi > 1e-9, cphi, np.nan)
    # contact point inside the facet: its tangential offset from the facet centre
    t = H * np.sin(phi)
    Hf = np.where((cphi > 1e-9) & (np.abs(t) <= half_w), H, -np.inf)
    d = a - edge_dir
    s2 = r * r - (circ * np.sin(d)) ** 2
    He = np.where((s2 >= 0) & (np.cos(d) > 0), circ * np.cos(d) + np.sqrt(np.maximum(s2, 0)), -np.inf)
    return np.maximum(np.nanmax(Hf, -1), He.max(-1))


def standard_last_mesh(name="running/265M.json", n_angles=72, every=2):
    """A real standard last (resources/lastdb), its sections sampled at n_angles points,
    every `every`-th section (3 mm apart in the file), closed by planar caps."""
    from LastWorkbench.core.lastdb import load_last
    last = load_last(os.path.join(ROOT, "resources", "lastdb", name))
    secs = last.sections[::every]
    if last.sections[-1] is not secs[-1]:
        secs = list(secs) + [last.sections[-1]]
    rings = np.array([s.sample(n_angles) for s in secs])
    return ring_mesh(rings)


def domed(radius=20.0, length=30.0, m=240, n_body=4, cap_rings=16, squash=1.0, body=None):
    """A body of revolution along Z (0..length; radius `radius`, or body(z) if given)
    closed by two half-ellipsoid domes (axial semi-axis squash * end radius) that turn
    across the axis smoothly, like a last's heel and toe since the ends are closed by
    the surface itself (no flat caps).  Each dome ends in a small fan (2 % of its
    radius) on the axis, inside any clamp stub."""
    rho_of = body or (lambda z: np.full_like(np.asarray(z, float), radius))
    z_body = np.linspace(0.0, length, n_body)
    r_body = rho_of(z_body)
    phi = np.linspace(np.arcsin(0.02), np.pi / 2, cap_rings)
    heel = [(r_body[0] * np.sin(p), -squash * r_body[0] * np.cos(p)) for p in phi]
    toe = [(r_body[-1] * np.sin(p), length + squash * r_body[-1] * np.cos(p)) for p in phi[::-1]]
    prof = heel[:-1] + list(zip(r_body, z_body)) + toe[1:]
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    rings = np.array([np.c_[rho * np.sin(th), rho * np.cos(th), np.full(m, z)] for rho, z in prof])
    return ring_mesh(rings)


def spheroid(a=15.0, b=25.0, m=120, n_rings=60):
    """A prolate spheroid along Z (radial semi-axis a, axial b): convex along the axis
    everywhere, with a smoothly varying meridian curvature; small fans at the poles."""
    phi = np.linspace(np.arcsin(0.02), np.pi - np.arcsin(0.02), n_rings)
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    rings = np.array([np.c_[a * np.sin(p) * np.sin(th), a * np.sin(p) * np.cos(th),
                            np.full(m, -b * np.cos(p))] for p in phi])
    return ring_mesh(rings)


def capsule_surface(radius=20.0, length=60.0, nu=12, wobble=3.0, zs=None, scale=None):
    """Periodic cubic in u (nu poles on a circle, a wobble around so the bending varies),
    clamped in v, both end rows collapsed on the axis: closed like a skinned last.
    `zs` and `scale`: the pole rows' z and radius factors (9 each)."""
    th = 2 * np.pi * np.arange(nu) / nu
    rows = []
    zs = zs or [-8.0, -8.0, -2.0, 10.0, 30.0, 50.0, length + 2.0, length + 8.0, length + 8.0]
    scale = scale or [0.0, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.9, 0.0]
    for z, s in zip(zs, scale):
        rho = s * (radius + wobble * np.cos(3 * th) * (z > 0) * (z < length))
        rows.append(np.c_[rho * np.cos(th), rho * np.sin(th), np.full(nu, z)])
    poles = np.stack(rows, axis=1)                        # (nu, nv, 3)
    nv = poles.shape[1]
    inner = np.linspace(0.0, 1.0, nv - 2)
    v_knots = inner * 80.0
    v_mults = np.r_[4, np.ones(nv - 4, int), 4]
    return Surface(poles, np.arange(nu + 1) / nu, np.ones(nu + 1, int), v_knots, v_mults)
