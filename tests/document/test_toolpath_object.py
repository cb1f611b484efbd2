"""The toolpath as a FreeCAD Path object: built from our G-code (same moves, machine
words), drawn on the last (its Placement takes the machine frame onto the part), saved
and reopened; the FreeCAD 1.x guards of the module (Path/PathApp, CAM naming)."""
import sys
import types

import numpy as np
import pytest

from LastWorkbench.core.errors import InputError, LastWBError
from LastWorkbench.core.toolpath.post import count_moves

from . import pathdraw

RADIUS, LENGTH, AXIS_Y = 14.0, 24.0, 18.0     # the capsule: a 52 mm "last" along Z


def capsule(doc, freecad, placement=None):
    import Part
    solid = Part.makeCylinder(RADIUS, LENGTH, freecad.Vector(0, AXIS_Y, 0), freecad.Vector(0, 0, 1))
    obj = doc.addObject("Part::Feature", "Last")
    obj.Shape = solid.fuse([Part.makeSphere(RADIUS, freecad.Vector(0, AXIS_Y, 0)),
                            Part.makeSphere(RADIUS, freecad.Vector(0, AXIS_Y, LENGTH))]).removeSplitter()
    if placement is not None:
        obj.Placement = placement
    doc.recompute()
    return obj


@pytest.fixture
def last(doc, freecad):
    return capsule(doc, freecad)


@pytest.fixture(scope="module")
def placed(freecad):
    """A capsule turned 35 deg about a skew axis and moved, as a scan can place a last,
    and its finishing toolpath (6 mm ball, 0.2 mm scallop, LinuxCNC)."""
    from LastWorkbench.document.toolpath_feature import make_toolpath
    doc = freecad.newDocument("ToolpathPlaced")
    where = freecad.Placement(freecad.Vector(40, -25, 12), freecad.Rotation(freecad.Vector(1, 0.3, 0.2), 35))
    last = capsule(doc, freecad, where)
    path = make_toolpath(doc, last, ToolDiameter=6, Scallop=0.2, Post="linuxcnc", Roughing=False)
    name = doc.Name
    yield doc, last, path
    if name in freecad.listDocuments():
        freecad.closeDocument(name)


def test_path_lies_on_the_last(placed, freecad):
    """In the Path's own frame (FreeCAD's Path.BoundBox: the walker's drawing, rotary
    moves turned back by -A about X), the path wraps the last brought there by the
    inverse Placement: its radial faces on the last's within 0.1 mm, the retract 8 mm
    above it (3 mm blank margin + 5 mm clearance), past each end by the clamp stub's
    length less the ball radius.  In the document, the feed tips (placed) touch the
    capsule and never enter it by more than the meshing tolerance."""
    import Part
    from LastWorkbench.core.toolpath.post import load_machine
    doc, last, path = placed
    assert path.PathFrame == "part" and "Invalid" not in path.State
    machine = load_machine("linuxcnc")
    r = 3.0
    heel, toe = (machine["clamp_stubs"][k]["length"] for k in ("heel", "toe"))
    retract = machine["blank"]["margin"] + machine["clearance"]
    # the Path's frame: FreeCAD's own box of the drawn path around the last's
    local = last.Shape.copy()
    local.transformShape(path.Placement.inverse().toMatrix())
    out = pathdraw.excess(pathdraw.freecad_box(path.Path.BoundBox), pathdraw.freecad_box(local.BoundBox))
    xmin, ymin, zmin, xmax, ymax, zmax = out
    assert xmin == pytest.approx(heel - r, abs=0.05) and xmax == pytest.approx(toe - r, abs=0.05), out
    assert max(abs(ymin), abs(zmin), abs(ymax)) < 0.1, out
    assert zmax == pytest.approx(retract, abs=0.1), out
    # our reading of the drawing is FreeCAD's (same box), so the placed points are where
    # the 3D view draws them
    pts, kind = pathdraw.drawn(path.Path)
    assert np.allclose(pathdraw.box(pts), pathdraw.freecad_box(path.Path.BoundBox), atol=0.01)
    world = pathdraw.placed(pts, path.Placement)
    lb = pathdraw.freecad_box(last.Shape.BoundBox)
    world_out = pathdraw.excess(pathdraw.box(world), lb)
    assert np.all(world_out > -0.1), world_out                            # around the last
    assert np.all(world_out < max(heel, toe) + retract), world_out        # and near it
    # the finishing tips along the helix (feeds in the last's length: no plunge, no stub)
    to_local = pathdraw.placed(world, last.Placement.inverse())
    mid = (kind == 1) & (to_local[:, 2] > 2.0) & (to_local[:, 2] < LENGTH - 2.0)
    rho = np.hypot(to_local[mid, 0], to_local[mid, 1] - AXIS_Y)
    assert mid.sum() > 1000 and rho.min() > RADIUS - 0.06, rho.min()
    assert np.median(rho) - RADIUS < 0.2                  # on the surface (a 0.2 mm scallop)
    # and the shape itself says so at a sample of them
    shape = last.Shape
    for p in world[np.flatnonzero(mid)[::max(1, mid.sum() // 40)]]:
        v = freecad.Vector(*p)
        d = shape.distToShape(Part.Vertex(v))[0]
        d = -d if shape.isInside(v, 1e-7, True) else d
        assert -0.06 < d < 0.3, (p, d)


def test_path_object_same_moves_as_gcode(placed):
    import Path
    from LastWorkbench.document.toolpath_feature import count_path_moves
    doc, _, obj = placed
    assert obj.TypeId == "Path::FeaturePython"
    assert isinstance(obj.Path, Path.Path)
    n = count_moves(obj.GCode)
    assert n > 500 and count_path_moves(obj.Path) == n
    names = {c.Name for c in obj.Path.Commands}
    assert {"G0", "G1", "G93", "G94"} <= names
    assert any("A" in c.Parameters for c in obj.Path.Commands)
    assert obj.CutterLocations > 0 and obj.CycleTime > 0
    # the words are the machine's: the program's X (axial) and Z (tip radius), whatever
    # the Placement; the G-code in the file is the GCode text
    first = [ln for ln in obj.GCode.splitlines() if ln.startswith("G1 ")][0]
    cmd = [c for c in obj.Path.Commands if c.Name == "G1"][0]
    words = dict((w[0], float(w[1:])) for w in first.split()[1:] if w[0] in "XZA")
    assert all(cmd.Parameters[k] == pytest.approx(v, abs=1e-4) for k, v in words.items())
    # edited like any Path: change a parameter, recompute, the path follows
    obj.Scallop = 0.4
    doc.recompute()
    assert count_path_moves(obj.Path) < n and obj.PathFrame == "part"


def test_bad_parameters(doc, last):
    from LastWorkbench.document.toolpath_feature import make_toolpath
    with pytest.raises(InputError):
        make_toolpath(doc, last, ToolDiameter=0)
    with pytest.raises(InputError):
        make_toolpath(doc, last, Post="no_such_post")
    assert doc.getObject("Toolpath") is None


def test_save_and_reopen(placed, freecad, tmp_path):
    """The Path, its Placement, the program and the figures are in the file; the reopened
    object still recomputes (its proxy is restored from the installed workbench).  (The
    module's toolpath, after the tests above: closed here.)"""
    from LastWorkbench.document.toolpath_feature import count_path_moves
    doc, _, obj = placed
    n, text, cls = count_path_moves(obj.Path), obj.GCode, obj.CutterLocations
    place, scallop = obj.Placement, obj.Scallop.Value
    assert obj.PathFrame == "part" and not _same(place, freecad.Placement(), 1e-6)
    path = str(tmp_path / "toolpath.FCStd")
    doc.saveAs(path)
    freecad.closeDocument(doc.Name)
    again = freecad.openDocument(path)
    try:
        o = again.getObject("Toolpath")
        assert o.Proxy is not None and o.Proxy.result is None       # results are not pickled
        assert o.TypeId == "Path::FeaturePython" and o.Last.Name == "Last"
        assert count_path_moves(o.Path) == n and o.GCode == text and o.CutterLocations == cls
        assert _same(o.Placement, place, 1e-9) and o.PathFrame == "part"
        assert o.Post == "linuxcnc" and o.Scallop.Value == scallop and o.Roughing is False
        o.Scallop = scallop / 2
        again.recompute()
        assert "Invalid" not in o.State and count_path_moves(o.Path) > n
        assert o.Proxy.result["n_cutter_locations"] == o.CutterLocations > cls
        assert _same(o.Placement, place, 1e-6)       # the same last: the same placement
    finally:
        freecad.closeDocument(again.Name)


def _same(p, q, tol):
    """Placement.isSame is 0.21+."""
    return np.allclose(np.array(p.toMatrix().A), np.array(q.toMatrix().A), atol=tol)


# -- the placement, machine by machine (no planning: a frame and the machine's axes) ----

def _frame(deg=12.0, origin=(5.0, -3.0, 2.0)):
    """A part frame as strategy.part_frame returns it: a rotation about X by `deg`."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {"rotation": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "origin": np.array(origin)}


def _machine(sx=1, sr=1, sa=1, ox=0.0, oz=0.0, letters="XZA"):
    return {"axes": {"axial": {"letter": letters[0], "sign": sx, "offset": ox},
                     "radial": {"letter": letters[1], "sign": sr, "offset": oz},
                     "rotary": {"letter": letters[2], "sign": sa}}}


@pytest.mark.parametrize("sx, sr, sa, ox, oz", [(1, 1, 1, 0.0, 0.0), (1, 1, 1, 25.0, -40.0),
                                                 (-1, 1, -1, 300.0, 0.0), (1, -1, 1, 0.0, 120.0)])
def test_placement_takes_freecads_drawing_onto_the_part(freecad, sx, sr, sa, ox, oz):
    """Cutter tips at part angles a, axial z and radius tip, written as machine words,
    drawn the way FreeCAD draws them (checked against Path.BoundBox with the machine's
    Path.Center), and placed: they land on (tip sin a, tip cos a, z) in the part frame,
    i.e. R^T p + origin in the document."""
    from LastWorkbench.document.toolpath_feature import (machine_placement, path_from_gcode,
                                                         rotation_centre)
    rng = np.random.default_rng(7)
    a = np.sort(rng.uniform(0, 720, 40))
    z = rng.uniform(0, 250, 40)
    tip = rng.uniform(20, 60, 40)
    X, Z, A = sx * z + ox, sr * tip + oz, sa * a
    m = _machine(sx, sr, sa, ox, oz)
    frame = _frame()
    text = "G90\n" + "".join(f"G1 X{x:.6f} Z{zz:.6f} A{aa:.6f} F1000\n" for x, zz, aa in zip(X, Z, A))
    path = path_from_gcode(text, rotation_centre(m))
    pts, _ = pathdraw.drawn(path, step_deg=0.25)
    assert np.allclose(pathdraw.box(pts), pathdraw.freecad_box(path.BoundBox), atol=0.05)
    ends = pathdraw.turned(np.c_[X, np.zeros_like(X), Z], A, tuple(path.Center))
    place = machine_placement(frame, m)
    assert place is not None
    doc_pts = pathdraw.placed(ends, place)
    part = np.c_[tip * np.sin(np.radians(a)), tip * np.cos(np.radians(a)), z]
    expect = part @ frame["rotation"] + frame["origin"]          # R^T p + origin, row-wise
    assert np.abs(doc_pts - expect).max() < 1e-6


@pytest.mark.parametrize("m, why", [(_machine(sa=-1), "A against the right-hand rule about +X"),
                                    (_machine(sx=-1), "the axial word runs heel <- toe with A about +X"),
                                    (_machine(letters="YZB"), "a B axis: FreeCAD turns it about Y")])
def test_no_placement_where_freecad_would_draw_a_mirror_or_another_axis(freecad, m, why):
    from LastWorkbench.document.toolpath_feature import machine_placement
    assert machine_placement(_frame(), m) is None, why


# -- FreeCAD 1.x guards ------------------------------------------------------------------

def test_path_module_on_020_and_1x(freecad, monkeypatch):
    """0.20: `Path` is the C++ module with Command; 1.x: `Path` is the CAM package over
    PathApp (from PathApp import *); a package without the C++ names falls back to
    PathApp itself; neither: a one-line error."""
    from LastWorkbench.document import toolpath_feature as tf
    real = tf.path_module()
    assert hasattr(real, "Command") and hasattr(real, "Path")       # this FreeCAD (0.20)
    app = types.ModuleType("PathApp")
    app.Command, app.Path = object(), object()
    package = types.ModuleType("Path")
    package.__path__ = []                 # a package, as src/Mod/CAM/Path/__init__.py
    package.Command, package.Path = app.Command, app.Path
    monkeypatch.setitem(sys.modules, "Path", package)
    monkeypatch.setitem(sys.modules, "PathApp", app)
    assert tf.path_module() is package
    bare = types.ModuleType("Path")
    bare.__path__ = []
    monkeypatch.setitem(sys.modules, "Path", bare)
    assert tf.path_module() is app
    monkeypatch.setitem(sys.modules, "PathApp", None)        # import PathApp -> ImportError
    with pytest.raises(LastWBError, match="Path .CAM. module is missing"):
        tf.path_module()


@pytest.mark.parametrize("version, name", [(["0", "20", "2"], "PathWorkbench"),
                                           (["0", "21", "2"], "PathWorkbench"),
                                           (["1", "0", "0"], "CAMWorkbench"),
                                           (["1", "1", "0dev"], "CAMWorkbench")])
def test_cam_workbench_name(freecad, monkeypatch, version, name):
    from LastWorkbench.document import toolpath_feature as tf
    from LastWorkbench import freecad_env
    monkeypatch.setattr(freecad, "Version", lambda: version + ["", "", ""], raising=False)
    assert freecad_env.freecad_version(freecad) == (int(version[0]), int(version[1]))
    assert tf.cam_workbench() == name
