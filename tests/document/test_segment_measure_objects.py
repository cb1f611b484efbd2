"""The Segmentation object and the measurement Spreadsheet, in FreeCAD without the GUI."""
import os

import pytest

from ..conftest import SAMPLES


def test_segmentation_object_planes_and_reopen(doc, freecad, tmp_path):
    from LastWorkbench.document.scan_import import import_scan
    from LastWorkbench.document.segment_feature import make_segmentation
    scan = import_scan(doc, os.path.join(SAMPLES, "foot_hallux_valgus_left.ply"))
    seg = make_segmentation(doc, scan)
    doc.recompute()
    assert "Invalid" not in seg.State
    assert list(seg.PlaneNames) == ["I", "H", "G", "F", "E", "D", "C", "B", "A"]
    assert all(a < b for a, b in zip(seg.PlaneZ, seg.PlaneZ[1:]))
    assert seg.Side == "left" and 255 < seg.FootLength.Value < 275
    assert len(seg.Shape.Faces) == 9
    # the planes sit on the scan: every plane face crosses the scan's bounding box
    box = scan.Mesh.BoundBox
    for f in seg.Shape.Faces:
        assert f.BoundBox.intersect(box)
    seg.ToeAllowance = 14.0
    doc.recompute()
    assert seg.PlaneNames[-1] == "O'" and seg.PlaneZ[-1] == pytest.approx(seg.PlaneZ[-2] + 14.0, abs=1e-6)
    path = str(tmp_path / "seg.FCStd")
    doc.saveAs(path)
    freecad.closeDocument(doc.Name)
    again = freecad.openDocument(path)
    try:
        o = again.getObject("Segmentation")
        assert type(o.Proxy).__name__ == "SegmentationFeature" and len(o.PlaneNames) == 10
    finally:
        freecad.closeDocument(again.Name)


def test_measure_sheet_columns(doc):
    from LastWorkbench.document.measure_sheet import make_measure_sheet
    sheet = make_measure_sheet(doc, [("Foot", {"ball_girth": 251.04, "foot_length": 265.0}),
                                     ("Standard last", {"ball_girth": 250.0, "stick_length": 290.0})])
    assert sheet.get("A1") == "Measurement (mm)" and sheet.get("B1") == "Foot"
    assert sheet.get("A2") == "Foot length" and float(sheet.get("B2")) == pytest.approx(265.0)
    assert sheet.get("A4") == "Ball (joint) girth" and float(sheet.get("C4")) == pytest.approx(250.0)
