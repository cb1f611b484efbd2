"""The parametric chain FootScan -> Fit, Segmentation -> StandardLast -> CustomLast ->
LastSolid -> ClearanceMap in FreeCAD without the GUI: each object valid, a changed property
recomputes what depends on it and nothing else (counted per execute), save and reopen keep
everything."""
import json
import os

import numpy as np
import pytest

from ..conftest import SAMPLES

FOOT = os.path.join(SAMPLES, "foot_right.stl")
STAGES = ("Fit", "Segmentation", "StandardLast", "CustomLast", "LastSolid", "ClearanceMap")


def _ran(start, doc_name):
    from LastWorkbench.document.feature_base import RECOMPUTES
    return [name for d, name in list(RECOMPUTES)[start:] if d == doc_name]


def _mark():
    from LastWorkbench.document.feature_base import RECOMPUTES
    return len(RECOMPUTES)


@pytest.fixture(scope="module")
def chain(freecad, customize_memo):
    from LastWorkbench.document.clearance_map import make_clearance_map
    from LastWorkbench.document.custom_last_feature import make_custom_last
    from LastWorkbench.document.fit_feature import make_fit
    from LastWorkbench.document.last_solid import make_last_solid
    from LastWorkbench.document.scan_import import import_scan
    from LastWorkbench.document.segment_feature import make_segmentation
    from LastWorkbench.document.standard_last_feature import make_standard_last
    doc = freecad.newDocument("PipelineChain")
    scan = import_scan(doc, FOOT)
    fit = make_fit(doc, scan, Spacing=4.0)
    seg = make_segmentation(doc, scan)
    std = make_standard_last(doc, seg, ShoeType="running")
    custom = make_custom_last(doc, scan, base=std, fit=fit, segmentation=seg)
    solid = make_last_solid(doc, custom)
    cmap = make_clearance_map(doc, custom)
    doc.recompute()
    objs = {"Scan": scan, "Fit": fit, "Segmentation": seg, "StandardLast": std,
            "CustomLast": custom, "LastSolid": solid, "ClearanceMap": cmap}
    name = doc.Name
    yield doc, objs
    if name in freecad.listDocuments():
        freecad.closeDocument(name)


@pytest.fixture
def fast_customize(monkeypatch, customize_memo):
    """Customize answers with the sample's first result whatever the inputs: for tests that
    count recomputes, not for tests of the result."""
    from LastWorkbench.document import custom_last_feature
    first = next(iter(customize_memo["memo"].values()))
    monkeypatch.setattr(custom_last_feature, "run_customize", lambda obj, progress=None: first)


def test_chain_objects_are_valid_and_linked(chain):
    doc, o = chain
    for name in STAGES:
        assert "Invalid" not in o[name].State, (name, o[name].getStatusString())
        assert "Touched" not in o[name].State
    std, custom, solid, cmap = o["StandardLast"], o["CustomLast"], o["LastSolid"], o["ClearanceMap"]
    # the standard last: picked from the database by size and width, its solid and rings
    assert std.ChosenLast == "running 265M" and std.LastFile.endswith("265M.json")
    assert any("size 265" in r for r in std.Reasons) and std.Side == "right"
    assert len(std.Shape.Solids) == 1 and std.Shape.Solids[0].isValid()
    # (the solid's degenerate edges at the heel point and the toe tip have no curve)
    rings = [e for e in std.Shape.Edges if not e.Degenerated
             and e.Curve.TypeId == "Part::GeomBSplineCurve" and e.isClosed()
             and e.Curve.isPeriodic()]
    assert len(rings) >= 50
    assert 200 < float(std.Measures["ball_girth"]) < 300
    assert set(std.getEnumerationsOfProperty("LastName")) >= {"auto", "265M", "220N", "300W"}
    # the custom last links the whole upstream chain and follows the standard last's type
    assert custom.Base is std and custom.Fit is o["Fit"] and custom.Segmentation is o["Segmentation"]
    assert custom.ShoeType == "running" and custom.getEditorMode("ShoeType") == ["ReadOnly"]
    rep = json.loads(custom.Report)
    assert rep["standard_last"]["source"] == std.LastFile
    assert all(e.Curve.isPeriodic() for e in custom.Shape.Edges) and len(custom.Shape.Edges) > 50
    # the solid: valid, closed, about a litre, placed on the foot like the sections
    s = solid.Shape
    assert s.ShapeType == "Solid" and s.isValid() and s.Shells[0].isClosed()
    assert 5e5 < solid.Volume < 2e6 and solid.SectionCount == len(custom.Shape.Edges)
    assert np.allclose(solid.Placement.toMatrix().A, custom.Placement.toMatrix().A, atol=1e-9)
    # the clearance map: one colour per shape point, the statistics of the report
    assert cmap.Mesh.CountPoints == len(custom.Clearance) == len(cmap.VertexColors)
    assert cmap.MinClearance == pytest.approx(rep["clearance"]["min"], abs=0.01)
    assert cmap.MeanClearance == pytest.approx(rep["clearance"]["mean"], abs=0.01)


def test_loft_equals_customize_net(chain, customize_memo, freecad):
    """The LastSolid lofted from the CustomLast's rings is the solid Customize skinned."""
    from LastWorkbench.core.customize import customize
    from LastWorkbench.document.customize_doc import last_solid
    from LastWorkbench.document.last_solid import canonical_solid
    _, o = chain
    std = o["StandardLast"]
    runs = len(customize_memo["memo"])
    res = customize(_scan(o["Scan"]), "running", last=std.LastFile)     # the memo's result
    assert len(customize_memo["memo"]) == runs, "the chain's customize was not this one"
    direct = last_solid(res)
    mine = canonical_solid(o["LastSolid"])
    assert mine.Volume == pytest.approx(direct.Volume, rel=1e-6)
    assert mine.BoundBox.DiagonalLength == pytest.approx(direct.BoundBox.DiagonalLength, rel=1e-6)


def _scan(obj):
    from LastWorkbench.document.convert import scan_from_object
    return scan_from_object(obj)


@pytest.mark.parametrize("owner, prop, value, expect", [
    ("ClearanceMap", "High", 12.0, ["ClearanceMap"]),
    ("LastSolid", "Label", "Last solid", []),
    ("CustomLast", "Allowances", {"toe_allowance": "14"}, ["CustomLast", "LastSolid", "ClearanceMap"]),
    ("Fit", "Tolerance", 0.08, ["Fit", "CustomLast", "LastSolid", "ClearanceMap"]),
    ("StandardLast", "LastName", "265M", ["StandardLast", "CustomLast", "LastSolid", "ClearanceMap"]),
    ("Segmentation", "ToeAllowance", 0.5,
     ["Segmentation", "StandardLast", "CustomLast", "LastSolid", "ClearanceMap"]),
])
def test_a_change_recomputes_its_dependents_only(chain, fast_customize, owner, prop, value, expect):
    doc, o = chain
    start = _mark()
    setattr(o[owner], prop, value)
    doc.recompute()
    executed = _ran(start, doc.Name)
    assert sorted(executed) == sorted(expect), f"{owner}.{prop} recomputed {executed}"
    assert executed == [n for n in STAGES if n in executed], "an object ran before its input"
    assert all("Invalid" not in o[n].State for n in STAGES)


def test_shoe_type_change_rebuilds_the_last(chain):
    """A real recompute: work boot instead of running gives another standard last, a
    custom last with the work boot's allowances, and a roomier solid."""
    doc, o = chain
    std, custom, solid = o["StandardLast"], o["CustomLast"], o["LastSolid"]
    vol, chosen = solid.Volume, std.ChosenLast
    start = _mark()
    std.ShoeType = "work_boot"
    assert std.LastName in std.getEnumerationsOfProperty("LastName")
    std.LastName = "auto"
    doc.recompute()
    executed = _ran(start, doc.Name)
    assert sorted(executed) == sorted(["StandardLast", "CustomLast", "LastSolid", "ClearanceMap"])
    assert std.ChosenLast.startswith("work_boot") and std.ChosenLast != chosen
    assert custom.ShoeType == "work_boot"
    assert json.loads(custom.Report)["shoe_type"]["name"] == "work_boot"
    assert abs(solid.Volume - vol) > 1000.0 and solid.Shape.isValid()


def test_toolpath_scallop_recomputes_only_the_toolpath(chain):
    """With the toolpath helper's object (document/toolpath_feature.py), a scallop change
    (the stepover follows from it) recomputes the toolpath alone, and a change upstream
    (the standard last's type) recomputes it too."""
    toolpath = pytest.importorskip("LastWorkbench.document.toolpath_feature",
                                   reason="document/toolpath_feature.py is not written yet")
    doc, o = chain
    # coarse: a 12 mm cutter, 1 mm scallop, no roughing: seconds, not a minute
    path = toolpath.make_toolpath(doc, o["LastSolid"], ToolDiameter=12.0, Scallop=1.0,
                                  MeshTolerance=0.5, Roughing=False, Simulate=False)
    doc.recompute()
    assert "Invalid" not in path.State, path.getStatusString()
    start = _mark()
    path.Scallop = 1.2
    doc.recompute()
    assert "Invalid" not in path.State and "Touched" not in path.State
    ran = _ran(start, doc.Name)
    assert set(ran) <= {path.Name}, f"the scallop recomputed {ran}"
    assert not any("Touched" in o[n].State for n in STAGES)


def test_save_and_reopen_keep_the_chain(chain, freecad, tmp_path):
    doc, o = chain
    before = {n: (o[n].Shape.Volume if n in ("LastSolid",) else None) for n in STAGES}
    clearance = np.array(o["CustomLast"].Clearance)
    report = o["CustomLast"].Report
    path = str(tmp_path / "chain.FCStd")
    doc.saveAs(path)
    freecad.closeDocument(doc.Name)
    again = freecad.openDocument(path)
    try:
        names = {type(x.Proxy).__name__ for x in again.Objects if getattr(x, "Proxy", None) is not None}
        assert {"FitFeature", "SegmentationFeature", "StandardLastFeature", "CustomLastFeature",
                "LastSolidFeature", "ClearanceMapFeature"} <= names
        std, custom = again.getObject("StandardLast"), again.getObject("CustomLast")
        solid, cmap = again.getObject("LastSolid"), again.getObject("ClearanceMap")
        assert custom.Base is std and solid.Base is custom and cmap.Last is custom
        assert custom.Report == report
        back = np.array(custom.Clearance)
        assert back.shape == clearance.shape
        assert np.array_equal(np.isnan(back), np.isnan(clearance))
        assert np.allclose(back[np.isfinite(back)], clearance[np.isfinite(clearance)])
        assert solid.Shape.Volume == pytest.approx(before["LastSolid"], rel=1e-9)
        assert len(cmap.VertexColors) == cmap.Mesh.CountPoints
        assert std.LastName in std.getEnumerationsOfProperty("LastName")
        assert [x.Name for x in again.Objects if "Touched" in x.State or "Invalid" in x.State] == []
    finally:
        freecad.closeDocument(again.Name)

