"""The last as a FreeCAD solid: the skinned B-spline surface, capped at heel and toe.

The surface comes straight from the core's control net (core/skin.py): periodic in U
(around the last), clamped in V (heel to toe).  Its two V-boundaries are planar closed
curves, closed by planar faces.  The result is checked the way a CAM system will:
valid, closed, one solid of positive volume.
"""
import numpy as np

import FreeCAD
import Part

from LastWorkbench.core.atomic import atomic_path
from LastWorkbench.core.errors import LastWBError
from LastWorkbench.document.feature_base import (FeatureProxy, make_feature, periodic_curves,
                                                 prop, result)


def net_surface(net):
    poles = [[FreeCAD.Vector(*p) for p in row] for row in np.transpose(net.poles, (1, 0, 2))]
    s = Part.BSplineSurface()
    # U: columns around the last (periodic); V: rows along it (clamped)
    s.buildFromPolesMultsKnots(poles, [1] * len(net.u_knots), [int(m) for m in net.v_mults],
                               [float(x) for x in net.u_knots], [float(x) for x in net.v_knots],
                               True, False, net.degree_u, net.degree_v)
    return s


def solid_from_net(net, where="last"):
    surface = net_surface(net)
    face = Part.Face(surface)
    # an end the net closes itself (skin.close_ends: a degenerate pole row at the heel
    # point or the toe tip) is a degenerate edge; the other ends get planar caps that
    # share the face's own closed boundary edges, so the shell is closed by topology
    ends = [e for e in face.Edges if e.isClosed() and not e.Degenerated
            and not e.isSeam(face)]
    expected = 2 - sum(bool(c) for c in getattr(net, "capped", (False, False)))
    if len(ends) != expected:
        raise LastWBError(where, f"the skinned surface has {len(ends)} open ends, expected {expected}")
    caps = [Part.Face(Part.Wire([e])) for e in ends]
    shell = Part.Shell([face] + caps)
    shell.fix(1e-7, 1e-7, 1e-7)     # orients the caps consistently with the surface
    solid = Part.Solid(shell)
    if solid.Volume < 0:
        solid = Part.Solid(shell.reversed())
    check_solid(solid, where)
    return solid


def check_solid(solid, where="last"):
    """The checks a milling shop's CAM will make; a one-line error says which failed."""
    if solid.isNull() or solid.ShapeType != "Solid":
        raise LastWBError(where, f"not a solid ({solid.ShapeType})")
    if not solid.isValid():
        raise LastWBError(where, "the solid is not valid (OCCT BRepCheck)")
    if not solid.Shells or not all(s.isClosed() for s in solid.Shells):
        raise LastWBError(where, "the shell is not closed")
    if solid.Volume <= 0:
        raise LastWBError(where, f"volume {solid.Volume:.1f} mm3 is not positive")
    return True


def export_step(shape, path):
    """STEP (AP214 by FreeCAD's default), written atomically."""
    with atomic_path(path) as tmp:
        shape.exportStep(tmp)
    return path


def read_step_volume(path):
    shape = Part.read(path)
    return shape, shape.Volume


# ------------------------------------------------------------------ from sections

def skin_sections(curves, ends=None):
    """The 4.3 control net of closed sections (ClosedNurbs, heel to toe), as Customize
    skins them (core.customize.skin_sections), closed on ends = (heel point, toe tip)
    when given."""
    from LastWorkbench.core.customize import skin_sections as core_skin
    if len(curves) < 4:
        raise LastWBError("last", f"{len(curves)} sections are too few to skin (at least 4)")
    return core_skin(curves, ends)


def solid_from_sections(curves, where="last", ends=None):
    return solid_from_net(skin_sections(curves, ends), where)


def base_grid(base):
    """A CustomLast's own shape points (ClearancePoints, sections x angles, canonical
    frame): the grid Customize measured, smoothed in V (4.3) and skinned, or None."""
    n_around = int(getattr(base, "ClearanceAngles", 0) or 0)
    pts = getattr(base, "ClearancePoints", None)
    if n_around < 8 or not pts or len(pts) % n_around:
        return None
    grid = np.array([(p.x, p.y, p.z) for p in pts], float).reshape(-1, n_around, 3)
    return grid if len(grid) >= 4 and np.isfinite(grid).all() else None


def skin_grid(grid, ends=None):
    """4.3's control net of a grid of shape points, as Customize skins it (core's skin
    with its V-tolerance fallbacks): the solid `lastwb customize` writes."""
    from LastWorkbench.core.customize import skin_grid as core_skin_grid
    return core_skin_grid(grid, ends)


class LastSolidFeature(FeatureProxy):
    """Proxy of a LastSolid object (module/class names are stored in files: keep them).

    The skinned last: the solid Loft makes, ExportStep writes and the toolpath mills.
    Base is a CustomLast: the surface is skinned from its shape points (ClearancePoints,
    the grid Customize measured and skinned, 4.3) and closes on its HeelPoint and ToeTip.
    A StandardLast or a Fit as Base has no such points: its ends get flat caps (EndCaps
    says which)."""

    PROPERTIES = (
        prop("App::PropertyLink", "Base", "Last solid", "The last whose sections are lofted (a CustomLast)"),
        result("App::PropertyFloat", "Volume", "Volume of the solid (mm3)"),
        result("App::PropertyFloat", "MaxVDeviation", "Largest distance of a shape point from its V curve (mm)"),
        result("App::PropertyInteger", "SectionCount", "Sections lofted"),
        result("App::PropertyString", "EndCaps",
               "How the ends are closed: on the base's HeelPoint and ToeTip (a CustomLast), "
               "else by flat caps"),
    )

    def execute(self, obj):
        if obj.Base is None:
            raise ValueError(f"{obj.Label}: no Base last is set")
        curves = periodic_curves(obj.Base)
        ends = None
        heel, toe = getattr(obj.Base, "HeelPoint", None), getattr(obj.Base, "ToeTip", None)
        if heel is not None and toe is not None and (heel - toe).Length > 1.0:
            ends = (np.array([heel.x, heel.y, heel.z]), np.array([toe.x, toe.y, toe.z]))
        grid = base_grid(obj.Base) if ends is not None else None
        try:
            # a CustomLast: the grid Customize skinned (its rings, smoothed in V by 4.3),
            # so the solid is the CLI's last.step; other bases: their rings
            net = skin_grid(grid, ends) if grid is not None else skin_sections(curves, ends)
            solid = solid_from_net(net, where=obj.Label)
        except LastWBError as exc:
            FreeCAD.Console.PrintError(f"Loft: {exc}\n")
            raise
        obj.Shape = solid
        obj.Placement = obj.Base.Placement
        obj.Volume = float(solid.Volume)
        obj.MaxVDeviation = float(net.max_v_deviation)
        obj.SectionCount = len(curves)
        obj.EndCaps = ("closed at the heel point and the toe tip" if ends is not None else
                       f"flat caps ({obj.Base.Label} has no HeelPoint/ToeTip)")


def make_last_solid(doc, base, name="LastSolid", **params):
    return make_feature(doc, LastSolidFeature, name, {"Base": base}, params,
                        "LastWorkbench.gui.view_providers:ViewProviderLastSolid")


def canonical_solid(obj):
    """A LastSolid's solid in the last's own frame (heel to toe along +Z, +Y up), the frame
    `lastwb customize` writes last.step in and the CAM works in."""
    solid = obj.Shape.copy()
    solid.Placement = FreeCAD.Placement()
    return solid
