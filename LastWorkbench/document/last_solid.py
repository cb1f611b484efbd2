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
    # the caps share the face's own closed boundary edges (heel and toe ends), so the
    # shell is closed by topology, not by tolerance
    ends = [e for e in face.Edges if e.isClosed()]
    if len(ends) != 2:
        raise LastWBError(where, f"the skinned surface has {len(ends)} closed boundaries, expected 2")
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
