"""Analytic test shapes whose sections are known exactly."""
import numpy as np


def superellipse(m=360, a=48.0, b=35.0, e=2.6, start=0.0):
    """A foot-section-like closed curve: flat-ish bottom, full top (girth about 262 mm)."""
    th = start + np.linspace(0, 2 * np.pi, m, endpoint=False)
    c, s = np.cos(th), np.sin(th)
    x = a * np.sign(c) * np.abs(c) ** (2 / e)
    y = b * np.sign(s) * np.abs(s) ** (2 / e)
    return np.c_[x, y]


def ellipse(m=360, a=50.0, b=30.0):
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    return np.c_[a * np.cos(th), b * np.sin(th)]


def ellipsoid_mesh(a=50.0, b=30.0, c=130.0, nu=120, nv=80, y0=30.0):
    """Closed triangulated ellipsoid along z, z from 0 to 2c; sections are ellipses."""
    th = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    ph = np.linspace(0, np.pi, nv)[1:-1]
    T, P = np.meshgrid(th, ph)
    verts = np.c_[(a * np.sin(P) * np.cos(T)).ravel(), (b * np.sin(P) * np.sin(T) + y0).ravel(),
                  (c * (1 - np.cos(P))).ravel()]
    verts = np.vstack([verts, [0, y0, 0], [0, y0, 2 * c]])
    south, north = len(verts) - 2, len(verts) - 1
    faces = []
    rows = len(ph)
    for i in range(rows - 1):
        for j in range(nu):
            p, q = i * nu + j, i * nu + (j + 1) % nu
            faces += [[p, q, q + nu], [p, q + nu, p + nu]]
    for j in range(nu):
        faces.append([south, (j + 1) % nu, j])
        base = (rows - 1) * nu
        faces.append([north, base + j, base + (j + 1) % nu])
    return verts, np.array(faces)


def ellipsoid_cloud(n=200000, a=50.0, b=30.0, c=130.0, y0=30.0, rng=None):
    """Points scattered over the same ellipsoid (uniform in z and angle)."""
    rng = rng or np.random.default_rng(1)
    z = rng.uniform(0, 2 * c, n)
    th = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(np.clip(1 - ((z - c) / c) ** 2, 0, 1))
    return np.c_[a * s * np.cos(th), b * s * np.sin(th) + y0, z]
