"""The Segmentation document object: the feature planes O', A..I of a foot (paper 3.2).

A thin Part::FeaturePython over core.segment.segment_scan.  Its Shape is a compound of
plane faces perpendicular to the long axis, sized to the foot, in the canonical frame
and placed back onto the scan like the Fit.  The plane names, z and the points they came
from are properties (saved with the file); the view provider labels them.
"""
import numpy as np

import FreeCAD
import Part

from LastWorkbench.core.errors import LastWBError
from LastWorkbench.core.segment import PLANE_ORDER, segment_scan
from LastWorkbench.document.convert import scan_from_object
from LastWorkbench.document.feature_base import FeatureProxy, make_feature, prop, result


class SegmentationFeature(FeatureProxy):
    """Proxy of a Segmentation object (module/class names are stored in files: keep them)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Source", "Segmentation", "Foot scan: a Mesh or Points object"),
        prop("App::PropertyLength", "ToeAllowance", "Segmentation",
             "Toe allowance for plane O' (the last's toe end); 0 leaves O' out", 0.0),
        result("App::PropertyString", "Side", "left or right foot"),
        result("App::PropertyLength", "FootLength", "Heel point to toe tip"),
        result("App::PropertyStringList", "PlaneNames", "Feature planes, heel to toe"),
        result("App::PropertyFloatList", "PlaneZ", "z of each plane, canonical frame (mm)"),
        result("App::PropertyVectorList", "PlanePoints", "The point each plane came from"),
        result("App::PropertyStringList", "Methods", "How each plane was found"),
        result("App::PropertyStringList", "Notes", "What was assumed"),
    )

    segmentation = None    # the last core Segmentation (with its mesh): not saved

    def execute(self, obj):
        if obj.Source is None:
            raise ValueError(f"{obj.Label}: no Source scan is set")
        scan = scan_from_object(obj.Source)
        self.segmentation = None
        try:
            seg = segment_scan(scan, toe_allowance=obj.ToeAllowance.Value or None)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Segment: {exc}\n")
            raise
        apply_segmentation(obj, seg)
        self.segmentation = seg


def segmentation_result(obj, scan=None):
    """The core Segmentation of a Segmentation object, for customize(): the one its last
    recompute found when the session still has it, else found again from its Source
    with its own parameters (the object keeps planes, not the canonical mesh the
    measurements need), and checked against the planes it shows."""
    seg = getattr(obj.Proxy, "segmentation", None)
    if seg is None or not _same_planes(obj, seg):
        if obj.Source is None:
            raise LastWBError(obj.Label, "no Source scan is set")
        try:
            seg = segment_scan(scan if scan is not None else scan_from_object(obj.Source),
                               toe_allowance=obj.ToeAllowance.Value or None)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Segment: {exc}\n")
            raise
        if obj.PlaneNames and not _same_planes(obj, seg):
            raise LastWBError(obj.Label, "its planes differ from the scan's now: recompute it")
    return seg


def _same_planes(obj, seg):
    names = [n for n in PLANE_ORDER if n in seg.planes]
    return list(obj.PlaneNames) == names and \
        np.allclose(list(obj.PlaneZ), [seg.z(n) for n in names], atol=1e-6)


def plane_faces(seg, margin=8.0):
    """One rectangle per plane, spanning the foot's width and height plus a margin."""
    v = seg.vertices
    lo, hi = v.min(axis=0) - margin, v.max(axis=0) + margin
    faces = []
    for name in PLANE_ORDER:
        if name not in seg.planes:
            continue
        z = seg.z(name)
        corners = [FreeCAD.Vector(lo[0], lo[1], z), FreeCAD.Vector(hi[0], lo[1], z),
                   FreeCAD.Vector(hi[0], hi[1], z), FreeCAD.Vector(lo[0], hi[1], z)]
        faces.append(Part.Face(Part.makePolygon(corners + corners[:1])))
    return Part.Compound(faces)


def apply_segmentation(obj, seg):
    names = [n for n in PLANE_ORDER if n in seg.planes]
    obj.Shape = plane_faces(seg)
    obj.Side = seg.side
    obj.FootLength = float(seg.foot_length)
    obj.PlaneNames = names
    obj.PlaneZ = [float(seg.z(n)) for n in names]
    obj.PlanePoints = [FreeCAD.Vector(*map(float, seg.point(n))) for n in names]
    obj.Methods = [seg.planes[n].method for n in names]
    obj.Notes = list(seg.notes)
    placement = obj.Source.Placement if obj.Source is not None else FreeCAD.Placement()
    matrix = FreeCAD.Matrix(*np.asarray(seg.frame_matrix).ravel().tolist())
    obj.Placement = placement.multiply(FreeCAD.Placement(matrix.inverse()))


def make_segmentation(doc, source, name="Segmentation", **params):
    return make_feature(doc, SegmentationFeature, name, {"Source": source}, params,
                        "LastWorkbench.gui.view_providers:ViewProviderSegmentation")
