"""4.3 in FreeCAD: skinned surface, capped solid, STEP that re-reads to the same solid."""
import numpy as np
import pytest

from ..conftest import SAMPLES


@pytest.fixture(scope="module")
def sample_fit():
    import os
    from LastWorkbench.core.scanfit import fit_scan
    from LastWorkbench.core.scanio import read_scan
    return fit_scan(read_scan(os.path.join(SAMPLES, "foot_right.stl")))


def section_volume(result):
    areas = []
    for s in result.sections:
        p = s.curve.sample(2000)[:, :2]
        areas.append(0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    return np.trapz(areas, [s.z for s in result.sections])


def test_solid_from_sections_is_valid_and_steps_back(freecad, sample_fit, tmp_path):
    import Part
    from LastWorkbench.core.skin import shape_point_grid, skin
    from LastWorkbench.document.last_solid import export_step, solid_from_net
    grid = shape_point_grid([s.curve for s in sample_fit.sections], sample_fit.axis)
    net = skin(grid)
    assert net.max_v_deviation <= 0.11
    solid = solid_from_net(net)
    assert solid.isValid() and solid.ShapeType == "Solid" and solid.Shells[0].isClosed()
    assert solid.Volume == pytest.approx(section_volume(sample_fit), rel=0.01)
    path = export_step(solid, str(tmp_path / "last.step"))
    again = Part.read(path)
    assert again.isValid()
    assert again.Volume == pytest.approx(solid.Volume, rel=1e-3)
    assert again.BoundBox.DiagonalLength == pytest.approx(solid.BoundBox.DiagonalLength, rel=1e-4)
