"""The parametric chain FootScan -> Fit, Segmentation -> StandardLast -> CustomLast ->
LastSolid -> ClearanceMap -> Toolpath in FreeCAD without the GUI: each object valid, the
CustomLast made from the linked Fit's sections (the CLI's last when the Fit has the CLI's
parameters; another last when its tolerance changes), a changed property recomputes what
depends on it and nothing else (counted per execute), the toolpath drawn on the last,
save and reopen keep everything."""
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
    fit = make_fit(doc, scan)          # the CLI's fit: 2 mm spacing, 0.05 mm tolerance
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
    """The LastSolid lofted from the CustomLast's rings is the solid Customize skinned
    from the linked Fit's sections and Segmentation's planes."""
    from LastWorkbench.core.customize import customize
    from LastWorkbench.document.customize_doc import last_solid
    from LastWorkbench.document.last_solid import canonical_solid
    _, o = chain
    std = o["StandardLast"]
    runs = len(customize_memo["memo"])
    res = customize(_scan(o["Scan"]), "running", last=std.LastFile, fit=_fit(o), segmentation=_seg(o))
    assert len(customize_memo["memo"]) == runs, "the chain's customize was not this one"
    direct = last_solid(res)
    mine = canonical_solid(o["LastSolid"])
    assert mine.Volume == pytest.approx(direct.Volume, rel=1e-6)
    assert mine.BoundBox.DiagonalLength == pytest.approx(direct.BoundBox.DiagonalLength, rel=1e-6)
    # closed on the heel point and the toe tip (no flat caps): one face, two degenerate ends
    assert len(mine.Faces) == 1 and sum(e.Degenerated for e in mine.Faces[0].Edges) == 2
    assert o["LastSolid"].EndCaps == "closed at the heel point and the toe tip"


def test_a_standard_last_lofts_with_flat_caps(chain):
    """A LastSolid whose Base has no HeelPoint/ToeTip (a StandardLast, a Fit) falls back
    to flat caps on its end rings, and says so."""
    from LastWorkbench.document.last_solid import make_last_solid
    doc, o = chain
    std = o["StandardLast"]
    solid = make_last_solid(doc, std, name="StandardSolid")
    try:
        doc.recompute()
        assert "Invalid" not in solid.State
        assert solid.EndCaps.startswith("flat caps") and std.Label in solid.EndCaps
        shape = solid.Shape
        assert shape.isValid() and len(shape.Faces) == 3             # the skin and two caps
        assert sum(f.Surface.TypeId == "Part::GeomPlane" for f in shape.Faces) == 2
        assert solid.Volume == pytest.approx(std.Volume, rel=0.05)
    finally:
        doc.removeObject(solid.Name)


def test_a_fit_of_another_scan_is_refused(chain):
    """The CustomLast customizes with its Fit's sections only when they are the foot's."""
    from LastWorkbench.core.errors import LastWBError
    from LastWorkbench.document.custom_last_feature import run_customize
    from LastWorkbench.document.fit_feature import make_fit
    doc, o = chain
    other = doc.addObject("Mesh::Feature", "OtherScan")
    other.Mesh = o["Scan"].Mesh.copy()
    fit2 = make_fit(doc, other)
    custom = o["CustomLast"]
    try:
        custom.Fit = fit2
        with pytest.raises(LastWBError, match="is of OtherScan, not of the foot"):
            run_customize(custom)
    finally:
        custom.Fit = o["Fit"]
        custom.purgeTouched()
        doc.removeObject(fit2.Name)
        doc.removeObject(other.Name)


def test_custom_last_is_the_clis_from_the_same_fit(chain, freecad):
    """`lastwb customize --foot foot_right.stl --shoe-type running` fits the foot with its
    defaults (2 mm, 0.05 mm) and customizes; the chain's Fit has those parameters, so the
    CustomLast made from the Fit object's sections is the CLI's last: same measurements,
    same rings, same solid."""
    from LastWorkbench.core.customize import customize
    from LastWorkbench.document.customize_doc import last_solid
    from LastWorkbench.document.feature_base import periodic_curves
    _, o = chain
    custom = o["CustomLast"]
    assert o["Fit"].Spacing.Value == 2.0 and o["Fit"].Tolerance.Value == 0.05
    cli = customize(FOOT, "running")        # what cli/customize.py runs (memo: one run a session)
    rep = json.loads(custom.Report)
    for k, v in cli.report["last"].items():
        assert rep["last"][k] == pytest.approx(v, abs=0.02), k
    assert rep["clearance"]["mean"] == pytest.approx(cli.report["clearance"]["mean"], abs=0.02)
    mine = np.vstack([c.poles for c in periodic_curves(custom)])
    theirs = np.vstack([c.poles for c in cli.modified_sections])
    assert mine.shape == theirs.shape and np.abs(mine - theirs).max() < 0.02
    assert o["LastSolid"].Volume == pytest.approx(last_solid(cli).Volume, rel=1e-5)


def test_fit_tolerance_changes_the_custom_last(chain):
    """Fit.Tolerance 0.05 -> 1 mm: the Fit refits (fewer poles, sections up to 1 mm off),
    the CustomLast is made from those sections: its surface moves by millimetres and its
    clearance with it, while the girths the loop holds stay on target; back to 0.05 mm,
    the first last again."""
    doc, o = chain
    fit, custom = o["Fit"], o["CustomLast"]
    poles0, dev0 = sum(fit.PoleCounts), fit.MaxDeviation.Value
    grid0, room0 = np.array(custom.ClearancePoints), np.array(custom.Clearance)
    rep0 = json.loads(custom.Report)
    start = _mark()
    fit.Tolerance = 1.0
    doc.recompute()
    try:
        assert sorted(_ran(start, doc.Name)) == sorted(["Fit", "CustomLast", "LastSolid", "ClearanceMap"])
        assert all("Invalid" not in o[n].State for n in STAGES)
        assert sum(fit.PoleCounts) < 0.7 * poles0
        assert dev0 < 0.5 < fit.MaxDeviation.Value <= 1.0 + 1e-6
        grid1, room1 = np.array(custom.ClearancePoints), np.array(custom.Clearance)
        rep1 = json.loads(custom.Report)
        moved = np.linalg.norm(grid1 - grid0, axis=1)
        ok = np.isfinite(room0) & np.isfinite(room1)
        print(f"\nFit tolerance 0.05 -> 1 mm: fit poles {poles0} -> {sum(fit.PoleCounts)}, the custom "
              f"last's surface points move up to {moved.max():.2f} mm (mean {moved.mean():.3f}), "
              f"clearance up to {np.abs(room1 - room0)[ok].max():.2f} mm, mean clearance "
              f"{rep0['clearance']['mean']} -> {rep1['clearance']['mean']} mm")
        assert moved.max() > 1.0, "the CustomLast did not follow the Fit"
        assert np.abs(room1 - room0)[ok].max() > 1.0
        for k in ("ball_girth", "waist_girth", "instep_girth"):
            assert abs(rep1["deviation"][k]) < 0.5, (k, rep1["deviation"])
    finally:
        fit.Tolerance = 0.05
        doc.recompute()
    assert np.array_equal(np.array(custom.ClearancePoints), grid0)      # the same fit, the same last


def _scan(obj):
    from LastWorkbench.document.convert import scan_from_object
    return scan_from_object(obj)


def _fit(o):
    from LastWorkbench.document.fit_feature import fit_result
    return fit_result(o["Fit"], _scan(o["Scan"]).source)


def _seg(o):
    from LastWorkbench.document.segment_feature import segmentation_result
    return segmentation_result(o["Segmentation"])


def test_toolpath_on_the_last_solid(chain, monkeypatch, fast_customize):
    """The toolpath of the chain's LastSolid (the running last; coarse: a 12 mm ball, 3 mm
    scallop, 1 mm meshing deflection, no roughing), planned in the last's own frame, its Path drawn on the LastSolid
    that the scan's pose placed in the document.  In the Path's frame (FreeCAD's
    Path.BoundBox; the last brought there by the inverse Placement): the radial faces on
    the last's within the meshing tolerance, the retract 8 mm (blank margin + clearance)
    beyond the last's farthest point from the axis, past the heel and toe by the clamp
    stubs' lengths less the ball radius.  Then, with the plan kept (counting, not
    planning): a scallop change recomputes the toolpath alone, a change upstream
    recomputes it too.  The object is removed at the end (a work boot's toolpath, after
    the next tests' shoe type change, takes a minute)."""
    from LastWorkbench.core.toolpath.post import load_machine
    from . import pathdraw
    toolpath = pytest.importorskip("LastWorkbench.document.toolpath_feature")
    doc, o = chain
    solid = o["LastSolid"]
    plans = []
    real = toolpath.compute

    def keep(*a, **k):
        plans.append(real(*a, **k))
        return plans[-1]
    monkeypatch.setattr(toolpath, "compute", keep)
    path = toolpath.make_toolpath(doc, solid, ToolDiameter=12.0, Scallop=3.0, MeshTolerance=1.0,
                                  Roughing=False, Simulate=False)
    try:
        assert "Invalid" not in path.State and path.PathFrame == "part", path.getStatusString()
        m, r, tol = load_machine(path.Post), 6.0, 1.0       # tol: the meshing deflection
        local = solid.Shape.copy()
        local.transformShape(path.Placement.inverse().toMatrix())
        pts = toolpath.shape_mesh(local, 0.1)[0]            # (MeshPart: Part's tessellate is 50x slower)
        out = pathdraw.excess(pathdraw.freecad_box(path.Path.BoundBox), pathdraw.box(pts))
        xmin, ymin, zmin, xmax, ymax, zmax = out
        print(f"\nPath box (its frame) out of the LastSolid's, mm: heel {xmin:.2f}, toe {xmax:.2f}, "
              f"sides {ymin:.2f} / {ymax:.2f}, bottom {zmin:.2f}, top (retract) {zmax:.2f}")
        assert xmin == pytest.approx(m["clamp_stubs"]["heel"]["length"] - r, abs=0.05), out
        assert xmax == pytest.approx(m["clamp_stubs"]["toe"]["length"] - r, abs=0.05), out
        assert max(abs(ymin), abs(zmin), abs(ymax)) < tol, out
        rho = np.hypot(pts[:, 1], pts[:, 2]).max()
        assert zmax == pytest.approx(rho + m["blank"]["margin"] + m["clearance"] - pts[:, 2].max(),
                                     abs=tol), out
        # in the document: the drawn feed moves (FreeCAD's reading, checked on its box)
        # around the solid's box, within a stub's length past the ends, on its faces elsewhere
        drawn, kind = pathdraw.drawn(path.Path)
        assert np.allclose(pathdraw.box(drawn), pathdraw.freecad_box(path.Path.BoundBox), atol=0.01)
        world = pathdraw.placed(drawn[kind == 1], path.Placement)
        gb = pathdraw.box(toolpath.shape_mesh(solid.Shape, 0.1)[0])
        feed = pathdraw.excess(pathdraw.box(world), gb)
        print(f"feed moves' box out of the LastSolid's box in the document, mm: {np.round(feed, 2).tolist()}")
        assert np.all(feed > -tol) and np.all(feed < m["clamp_stubs"]["heel"]["length"]), feed
        # counting: the plan is kept
        monkeypatch.setattr(toolpath, "compute", lambda *a, **k: plans[0])
        start = _mark()
        path.Scallop = 1.2
        doc.recompute()
        assert "Invalid" not in path.State and "Touched" not in path.State
        assert _ran(start, doc.Name) == [path.Name], "the scallop recomputed more than the toolpath"
        assert not any("Touched" in o[n].State for n in STAGES)
        allowances = dict(o["CustomLast"].Allowances)
        start = _mark()
        o["CustomLast"].Allowances = {**allowances, "toe_allowance": "15"}
        doc.recompute()
        assert sorted(_ran(start, doc.Name)) == sorted(["CustomLast", "LastSolid", "ClearanceMap", path.Name])
        o["CustomLast"].Allowances = allowances
        doc.recompute()
    finally:
        doc.removeObject(path.Name)
        doc.recompute()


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


def test_save_and_reopen_keep_the_chain(chain, freecad, tmp_path):
    doc, o = chain
    fit1, seg1 = _fit(o), _seg(o)
    o_names = {"Scan": o["Scan"].Name}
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
        # what a recompute of the reopened CustomLast customizes with: the Fit's sections
        # rebuilt from the file (BRep text: the poles to ~1e-17 mm) and the planes found
        # again (the proxy's Segmentation is not saved) are the session's
        fit2, seg2 = _fit({"Fit": again.getObject("Fit"), "Scan": again.getObject(o_names["Scan"])}), \
            _seg({"Segmentation": again.getObject("Segmentation")})
        assert [s.z for s in fit2.sections] == [s.z for s in fit1.sections]
        assert max(np.abs(a.shape_points - b.shape_points).max()
                   for a, b in zip(fit1.sections, fit2.sections)) < 1e-9
        assert np.allclose(fit2.frame_matrix, fit1.frame_matrix, rtol=0, atol=1e-9)
        assert np.allclose(fit2.axis["x"], fit1.axis["x"], rtol=0, atol=1e-9)
        assert {k: p.z for k, p in seg2.planes.items()} == {k: p.z for k, p in seg1.planes.items()}
    finally:
        freecad.closeDocument(again.Name)

