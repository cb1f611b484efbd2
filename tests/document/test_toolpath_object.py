"""The toolpath as a FreeCAD Path object: built from our G-code, same moves."""
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.toolpath.post import count_moves


@pytest.fixture
def last(doc, freecad):
    import Part
    solid = Part.makeCylinder(14, 24, freecad.Vector(0, 18, 0), freecad.Vector(0, 0, 1))
    obj = doc.addObject("Part::Feature", "Last")
    obj.Shape = solid.fuse([Part.makeSphere(14, freecad.Vector(0, 18, 0)),
                            Part.makeSphere(14, freecad.Vector(0, 18, 24))]).removeSplitter()
    doc.recompute()
    return obj


def test_path_object_same_moves_as_gcode(doc, last):
    import Path
    from LastWorkbench.document.toolpath_feature import count_path_moves, make_toolpath
    obj = make_toolpath(doc, last, ToolDiameter=6, Scallop=0.1, Post="linuxcnc", Roughing=False)
    assert obj.TypeId == "Path::FeaturePython"
    assert isinstance(obj.Path, Path.Path)
    n = count_moves(obj.GCode)
    assert n > 500 and count_path_moves(obj.Path) == n
    names = {c.Name for c in obj.Path.Commands}
    assert {"G0", "G1", "G93", "G94"} <= names
    assert any("A" in c.Parameters for c in obj.Path.Commands)
    assert obj.CutterLocations > 0 and obj.CycleTime > 0
    # edited like any Path: change a parameter, recompute, the path follows
    obj.Scallop = 0.2
    doc.recompute()
    assert count_path_moves(obj.Path) < n


def test_bad_parameters(doc, last):
    from LastWorkbench.document.toolpath_feature import make_toolpath
    with pytest.raises(InputError):
        make_toolpath(doc, last, ToolDiameter=0)
    with pytest.raises(InputError):
        make_toolpath(doc, last, Post="no_such_post")
    assert doc.getObject("Toolpath") is None


def test_save_and_reopen(doc, last, freecad, tmp_path):
    """The Path, the program and the figures are in the file; the reopened object still
    recomputes (its proxy is restored from the installed workbench)."""
    from LastWorkbench.document.toolpath_feature import count_path_moves, make_toolpath
    obj = make_toolpath(doc, last, ToolDiameter=6, Scallop=0.2, Post="grblhal", Roughing=False)
    n, text, cls = count_path_moves(obj.Path), obj.GCode, obj.CutterLocations
    path = str(tmp_path / "toolpath.FCStd")
    doc.saveAs(path)
    freecad.closeDocument(doc.Name)
    again = freecad.openDocument(path)
    try:
        o = again.getObject("Toolpath")
        assert o.Proxy is not None and o.Proxy.result is None       # results are not pickled
        assert o.TypeId == "Path::FeaturePython" and o.Last.Name == "Last"
        assert count_path_moves(o.Path) == n and o.GCode == text and o.CutterLocations == cls
        assert o.Post == "grblhal" and o.Scallop.Value == 0.2 and o.Roughing is False
        o.Scallop = 0.1
        again.recompute()
        assert "Invalid" not in o.State and count_path_moves(o.Path) > n
        assert o.Proxy.result["n_cutter_locations"] == o.CutterLocations > cls
    finally:
        freecad.closeDocument(again.Name)
