"""Customize in FreeCAD: last.step and last.FCStd, and the parametric CustomLast object."""
import json
import os

import pytest

from ..conftest import SAMPLES

FOOT = os.path.join(SAMPLES, "foot_right.stl")


@pytest.fixture(scope="module")
def customized(freecad, tmp_path_factory, customize_memo):
    from LastWorkbench.core.customize import customize
    from LastWorkbench.document.customize_doc import write_outputs
    out = tmp_path_factory.mktemp("custom")
    result = customize(FOOT, "running")
    paths, facts = write_outputs(result, str(out))
    return result, paths, facts


def test_step_re_reads_to_the_same_solid(customized, freecad):
    import Part
    result, paths, facts = customized
    assert facts["valid"] and facts["volume_mm3"] > 5e5          # a last is about 1 litre
    again = Part.read(paths["step"])
    assert again.isValid() and len(again.Solids) == 1
    assert again.Volume == pytest.approx(facts["volume_mm3"], rel=1e-3)
    box = again.BoundBox
    # the surface itself closes on the heel point and the toe tip (skin.close_ends): the
    # solid is as long as the stick length the report measures, and one face with two
    # degenerate ends, no flat caps
    stick = result.report["last"]["stick_length"]
    assert box.ZLength == pytest.approx(stick, abs=0.3)
    assert len(again.Faces) == 1
    assert sum(e.Degenerated for e in again.Faces[0].Edges) == 2


def test_fcstd_holds_native_objects(customized, freecad):
    _, paths, _ = customized
    doc = freecad.openDocument(paths["fcstd"])
    try:
        names = {o.Name for o in doc.Objects}
        assert {"Foot", "StandardLastSections", "CustomLastSections", "CustomLast"} <= names
        assert doc.getObject("CustomLast").Shape.isValid()
        edges = doc.getObject("CustomLastSections").Shape.Edges
        assert edges and all(e.Curve.isPeriodic() for e in edges)
        sheets = [o for o in doc.Objects if o.TypeId == "Spreadsheet::Sheet"]
        assert sheets and sheets[0].get("B1") == "Foot" and sheets[0].get("D1") == "Custom last"
    finally:
        freecad.closeDocument(doc.Name)


def test_custom_last_without_base_recomputes_on_shoe_type(freecad, customize_memo):
    """A CustomLast of the first version (no StandardLast object): its own ShoeType picks
    the last; changing it recomputes.  The chain with a StandardLast is in
    test_pipeline_objects.py."""
    from LastWorkbench.document.custom_last_feature import make_custom_last
    from LastWorkbench.document.last_solid import solid_from_sections
    from LastWorkbench.document.feature_base import periodic_curves
    from LastWorkbench.document.scan_import import import_scan
    doc = freecad.newDocument("TestCustomLast")
    try:
        foot = import_scan(doc, FOOT)
        last = make_custom_last(doc, foot, ShoeType="running")
        assert last.getEditorMode("ShoeType") == []          # its own, not a Base's
        doc.recompute()
        assert "Invalid" not in last.State
        first = json.loads(last.Report)
        assert first["shoe_type"]["name"] == "running"
        vol = solid_from_sections(periodic_curves(last)).Volume
        last.ShoeType = "work_boot"
        assert "Touched" in last.State
        doc.recompute()
        assert json.loads(last.Report)["shoe_type"]["name"] == "work_boot"
        # a roomier last, not the same one
        assert abs(solid_from_sections(periodic_curves(last)).Volume - vol) > 1000.0
    finally:
        freecad.closeDocument(doc.Name)
