"""The canonical frame found from scans in an arbitrary scanner pose."""
import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.frame import find_frame
from LastWorkbench.core.synthetic_foot import FootParameters, make_foot, simulate_scan_defects, to_scanner_pose
from LastWorkbench.core.units import detect_units


@pytest.fixture(scope="module", params=[("right", 0.0), ("left", 0.0), ("left", 20.0)])
def posed_foot(request):
    side, hv = request.param
    model = make_foot(FootParameters(side=side, hallux_valgus_deg=hv, bunion_mm=6.0 if hv else 0.0))
    v, f = simulate_scan_defects(model)
    posed, T = to_scanner_pose(v, yaw_deg=33.0, tilt_deg=4.0, offset=(-90.0, 40.0, 12.0))
    return posed, T, model


def test_frame_recovers_the_pose(posed_foot):
    posed, T, model = posed_foot
    M = find_frame(posed).matrix @ T          # truth canonical -> found canonical
    up_error = np.degrees(np.arccos(np.clip(M[1, 1], -1, 1)))
    assert up_error < 0.3                      # the plantar plane is found exactly
    # Z is the footprint's principal axis: within a few degrees of the generator's
    # heel-midline axis (a different, equally common definition of the foot axis)
    z_error = np.degrees(np.arccos(np.clip(M[2, 2], -1, 1)))
    assert z_error < 3.0
    assert np.linalg.norm(M[:3, 3]) < 2.0      # heel point, mm
    assert np.allclose(M[:3, :3] @ M[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(M[:3, :3]) > 0        # right-handed for left and right feet


def test_canonical_points_stand_on_the_ground(posed_foot):
    posed, T, model = posed_foot
    pts = find_frame(posed).apply(posed)
    assert pts[:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert pts[:, 2].min() == pytest.approx(0.0, abs=0.5)
    assert pts[:, 2].max() == pytest.approx(model.params.foot_length, abs=3.0)


@pytest.mark.parametrize("scale, unit", [(1.0, "mm"), (0.1, "cm"), (0.001, "m"), (1 / 25.4, "in")])
def test_units_detected_from_foot_length(scale, unit):
    pts = np.array([[0, 0, 0], [100, 90, 265.0]]) * scale
    factor, found, note = detect_units(pts)
    assert found == unit and factor * scale == pytest.approx(1.0) and "assumed" in note


def test_implausible_size_needs_explicit_units():
    with pytest.raises(InputError, match="not a foot length"):
        detect_units(np.array([[0, 0, 0], [1, 1, 1500.0]]), "huge.stl")
    assert detect_units(np.array([[0, 0, 0], [1, 1, 1500.0]]), "huge.stl", "mm")[1] == "mm"


def test_flat_points_refused():
    pts = np.random.default_rng(0).uniform(0, 200, (500, 3))
    pts[:, 1] = 0
    with pytest.raises(InputError, match="flat|tall"):
        find_frame(pts, "flat.xyz")
