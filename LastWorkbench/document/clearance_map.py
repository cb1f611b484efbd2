"""The ClearanceMap document object: foot-to-last distance as colours on the custom last.

A Mesh::FeaturePython: its Mesh is the custom last's shape-point grid (the sections x
180 angles Customize measured the clearance on, closed around, open at the heel and toe
ends and at the leg), one colour per vertex in VertexColors.  The view provider draws
those colours with Coin's per-vertex material binding (the same on 0.20 and 1.x) and a
colour-bar legend in the corner of the 3D view.

Colours, as a last maker reads a fitting: red where the foot presses into the last
(negative room), yellow snug, green comfortable room, blue loose; grey where no foot is
(the leg opening above the cone).
"""
import numpy as np

import FreeCAD

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result

# (mm, rgb): squeeze, touching, snug, comfortable room, loose
STOPS = ((-3.0, (0.80, 0.05, 0.05)), (0.0, (1.00, 0.55, 0.05)), (1.5, (1.00, 0.90, 0.15)),
         (4.0, (0.15, 0.70, 0.25)), (10.0, (0.10, 0.35, 0.90)))
NO_FOOT = (0.62, 0.62, 0.62)


def _stretched(low=None, high=None):
    """The stops' mm, the squeeze side stretched to `low` (< 0) and the room side to
    `high` (> 0); zero stays zero (touching)."""
    zs = np.array([s[0] for s in STOPS], float)
    if low is not None and low < 0:
        zs[zs < 0] *= low / STOPS[0][0]
    if high is not None and high > 0:
        zs[zs > 0] *= high / STOPS[-1][0]
    return zs


def colour_of(mm, low=None, high=None):
    """rgb of a clearance in mm (the stops stretched to [low, high] when given)."""
    zs = _stretched(low, high)
    rgb = np.array([s[1] for s in STOPS], float)
    mm = np.atleast_1d(np.asarray(mm, float))
    out = np.empty((len(mm), 3))
    ok = np.isfinite(mm)
    for k in range(3):
        out[ok, k] = np.interp(mm[ok], zs, rgb[:, k])
    out[~ok] = NO_FOOT
    return out


def legend_stops(low=None, high=None):
    """[(mm, rgb, label)] for the legend, low to high."""
    zs = _stretched(low, high)
    words = ["squeeze", "touching", "snug", "room", "loose"]
    return [(z, s[1], f"{z:+.1f} mm {w}") for z, s, w in zip(zs, STOPS, words)]


def grid_faces(n_sections, n_angles):
    """Triangles of a (sections x angles) ring grid, closed around each ring."""
    i, j = np.meshgrid(np.arange(n_sections - 1), np.arange(n_angles), indexing="ij")
    a = i * n_angles + j
    b = i * n_angles + (j + 1) % n_angles
    c = a + n_angles
    d = b + n_angles
    return np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                           np.stack([a, d, c], -1).reshape(-1, 3)])


class ClearanceMapFeature(FeatureProxy):
    """Proxy of a ClearanceMap object (module/class names are stored in files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Last", "Clearance", "The CustomLast whose clearance is shown"),
        prop("App::PropertyLength", "Low", "Clearance", "Room shown deepest red (squeeze), mm below zero", 3.0),
        prop("App::PropertyLength", "High", "Clearance", "Room shown blue (loose)", 10.0),
        result("App::PropertyFloat", "MinClearance", "Smallest foot-to-last distance (mm)"),
        result("App::PropertyFloat", "MaxClearance", "Largest foot-to-last distance (mm)"),
        result("App::PropertyFloat", "MeanClearance", "Mean foot-to-last distance (mm)"),
        result("App::PropertyFloatList", "VertexClearance", "Clearance at each vertex (mm)"),
        result("App::PropertyColorList", "VertexColors", "Colour of each vertex"),
    )

    def execute(self, obj):
        last = obj.Last
        if last is None:
            raise ValueError(f"{obj.Label}: no Last is set")
        n = int(getattr(last, "ClearanceAngles", 0) or 0)
        pts = np.array([tuple(p) for p in getattr(last, "ClearancePoints", [])], float)
        c = np.asarray(getattr(last, "Clearance", []), float)
        if n < 3 or len(pts) == 0 or len(pts) != len(c) or len(pts) % n:
            raise LastWBError(obj.Label, f"{last.Label} holds no clearance grid; recompute it")
        from LastWorkbench.document.convert import mesh_from_arrays
        obj.Mesh = mesh_from_arrays(pts, grid_faces(len(pts) // n, n))
        obj.Placement = last.Placement
        ok = c[np.isfinite(c)]
        obj.MinClearance = float(ok.min()) if len(ok) else float("nan")
        obj.MaxClearance = float(ok.max()) if len(ok) else float("nan")
        obj.MeanClearance = float(ok.mean()) if len(ok) else float("nan")
        obj.VertexClearance = c.tolist()
        obj.VertexColors = [tuple(map(float, rgb)) for rgb in colour_of(c, -obj.Low.Value, obj.High.Value)]


def make_clearance_map(doc, last, name="ClearanceMap", **params):
    return make_feature(doc, ClearanceMapFeature, name, {"Last": last}, params,
                        "LastWorkbench.gui.view_providers:ViewProviderClearanceMap",
                        kind="Mesh::FeaturePython")
