"""Core geometry <-> FreeCAD geometry, with nothing lost on the way.

A ClosedNurbs becomes a periodic Part.BSplineCurve with the same poles, knots and
weights (the pole order is OCCT's, see core/bspline.py), so both evaluate alike.
"""
import numpy as np

import FreeCAD
import Part

from LastWorkbench.core.bspline import ClosedNurbs
from LastWorkbench.core.scan import Scan


def curve_to_part(curve: ClosedNurbs):
    bs = Part.BSplineCurve()
    d = curve.to_dict()
    poles = [FreeCAD.Vector(*p) for p in d["poles"]]
    bs.buildFromPolesMultsKnots(poles, d["mults"], d["knots"], True, d["degree"], d["weights"])
    return bs


def part_to_curve(bs):
    """A periodic Part.BSplineCurve with simple knots back to the core's ClosedNurbs."""
    if not bs.isPeriodic():
        raise ValueError("only periodic (closed) B-spline sections convert")
    poles = np.array([tuple(p) for p in bs.getPoles()])
    return ClosedNurbs(poles, bs.getKnots(), bs.Degree, np.array(bs.getWeights()))


def sections_compound(curves):
    """One Part.Compound of the section edges: the Shape of a Fit object."""
    return Part.Compound([curve_to_part(c).toShape() for c in curves])


def mesh_from_arrays(vertices, faces):
    import Mesh
    m = Mesh.Mesh()
    m.addFacets(([FreeCAD.Vector(*p) for p in np.asarray(vertices, float).tolist()],
                 [tuple(f) for f in np.asarray(faces, int).tolist()]))
    return m


def points_from_array(points):
    import Points
    kernel = Points.Points()
    kernel.addPoints([tuple(p) for p in np.asarray(points, float).tolist()])
    return kernel


def scan_from_object(obj):
    """A Mesh, Points or Part object of a document as the core's Scan."""
    label = f"{obj.Document.Name}/{obj.Label}"
    if hasattr(obj, "Mesh"):
        pts, facets = obj.Mesh.Topology
        return Scan(np.array([tuple(p) for p in pts], float), np.array(facets, np.int64), label)
    if hasattr(obj, "Points"):
        return Scan(np.array([tuple(p) for p in obj.Points.Points], float), None, label)
    if hasattr(obj, "Shape") and not obj.Shape.isNull():
        pts, facets = obj.Shape.tessellate(0.05)
        return Scan(np.array([tuple(p) for p in pts], float), np.array(facets, np.int64), label)
    from LastWorkbench.core.errors import InputError
    raise InputError(label, "is not a Mesh, Points or Part object")
