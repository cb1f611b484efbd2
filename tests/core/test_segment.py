"""Feature segmentation (paper 3.2) on synthetic scans whose planes are known by construction."""
import json
from functools import lru_cache

import numpy as np
import pytest

from LastWorkbench.core.errors import InputError
from LastWorkbench.core.plane_cut import parallel_crossings
from LastWorkbench.core.scan import Scan
from LastWorkbench.core.segment import PLANE_ORDER, plan_outline, segment_foot, segment_scan
from LastWorkbench.core.synthetic_foot import (FootParameters, make_foot, medial_sign,
                                               simulate_scan_defects, to_scanner_pose)

RES = 1.25          # mm, the bundled samples' resolution; the ball maxima need it (README)
TOL = 2.0           # mm, every plane
# the generator's landmark for each plane (planes H has none: its point is on the sole)
LANDMARK = {"A": "toe_tip", "B": "hallux_prominence", "C": "little_toe_prominence",
            "D": "mtp1_medial_ball_point", "E": "mtp5_lateral_ball_point", "F": "waist_medial",
            "G": "heel_centre", "I": "heel_point"}
FEET = {
    "right_265": dict(),
    "left_230": dict(side="left", foot_length=230.0, ball_width=90.0, heel_width=58.0,
                     ball_girth=225.0, instep_height=58.0),
    "right_290": dict(foot_length=290.0, ball_width=108.0, heel_width=70.0, ball_girth=270.0,
                      instep_height=70.0, top_height=120.0),
    "right_hv10": dict(hallux_valgus_deg=10.0),
    "left_hv20_bunion": dict(side="left", hallux_valgus_deg=20.0, bunion_mm=6.0),
}


def lateral_maximum_z(model):
    """z of the most lateral point of the clean surface's outline near plane E.

    synthetic_foot puts its landmarks at the construction fractions, across the
    construction axis; make_foot then shears the foot (axis_shear, 0.034 = 2 deg for a
    20 deg hallux valgus) so the footprint axis is +Z.  On a hallux valgus foot the
    outline's lateral maximum across +Z therefore lies behind plane E (2.7 mm at 20 deg):
    this is the position the segmentation's definition has on the clean surface."""
    zE = model.planes["E"]
    zs = np.arange(zE - 12.0, zE + 12.0, 0.05)
    g, p = parallel_crossings(model.vertices, model.faces, zs)
    s = -medial_sign(model.params.side)
    low = p[:, 1] < 0.12 * model.params.foot_length
    x = np.full(len(zs), -np.inf)
    np.maximum.at(x, g[low], s * p[low, 0])
    return zs[int(np.argmax(x))]


@lru_cache(maxsize=None)
def posed_scan(name):
    """(model, Segmentation, truth canonical -> found canonical 4x4) of a scanned foot in
    the scanner pose (noise 0.05 mm along the normals, the arch hole); shared with
    test_measure.py."""
    model = make_foot(FootParameters(**FEET[name]), resolution=RES)
    v, f = simulate_scan_defects(model, noise_sigma=0.05, hole=("arch", 1.0), rng=11)
    posed, T = to_scanner_pose(v)
    seg = segment_scan(Scan(posed, f, source=name))
    return model, seg, seg.frame_matrix @ T


@pytest.fixture(scope="module", params=sorted(FEET))
def scanned(request):
    return (request.param, *posed_scan(request.param))


def truth_z(model, MT, name, z_plane=None):
    p = np.array(model.landmarks[LANDMARK[name]], float) if name in LANDMARK else np.zeros(3)
    p[2] = model.planes[name] if z_plane is None else z_plane
    return float((MT @ np.r_[p, 1.0])[2])


def test_every_plane_within_2_mm_of_the_construction(scanned):
    name, model, seg, MT = scanned
    hv = model.params.hallux_valgus_deg > 0
    errors = {}
    for plane in "IHGFEDCBA":
        if plane == "E" and hv:
            zt = truth_z(model, MT, "E", lateral_maximum_z(model))
        else:
            zt = truth_z(model, MT, plane)
        errors[plane] = seg.z(plane) - zt
    assert max(abs(e) for e in errors.values()) < TOL, (name, {k: round(e, 2) for k, e in errors.items()})


def test_points_lie_where_the_landmarks_are(scanned):
    """Plan-view position of each outline point (x across, at its plane); the toe tip's
    front is blunt (a foremost point moves across it with the noise)."""
    name, model, seg, MT = scanned
    for plane, tol in (("D", 1.0), ("E", 1.0), ("A", 3.0)):
        truth = MT @ np.r_[model.landmarks[LANDMARK[plane]], 1.0]
        assert abs(seg.point(plane)[0] - truth[0]) < tol, (name, plane, seg.point(plane), truth)
    assert abs(seg.point("I")[1] - model.params.heel_point_height) < 1.0


def test_side_is_the_hallux_side(scanned):
    name, model, seg, _ = scanned
    assert seg.side == model.params.side
    # the medial ball point is on the medial side of x = 0 and in front of the lateral one
    assert medial_sign(seg.side) * seg.point("D")[0] > 0 > medial_sign(seg.side) * seg.point("E")[0]


def test_hallux_valgus_keeps_the_hallux_plane_at_its_prior_place(scanned):
    name, model, seg, _ = scanned
    if model.params.hallux_valgus_deg >= 10:
        assert "no outline maximum" in seg.planes["B"].method
    else:
        assert seg.planes["B"].method.startswith("outline maximum")
    assert seg.planes["F"].method.startswith("convention") and seg.planes["G"].method.startswith("convention")


def test_order_segments_and_json(scanned):
    name, model, seg, _ = scanned
    zs = [seg.z(n) for n in PLANE_ORDER if n in seg.planes]
    assert zs == sorted(zs)
    segs = seg.segments()
    assert [s[:2] for s in segs][4] == ("E", "D") and len(segs) == 8
    doc = json.loads(json.dumps(seg.to_dict()))
    assert doc["units"] == "mm" and doc["side"] == model.params.side
    assert set(doc["planes"]) == set("ABCDEFGHI")
    assert doc["planes"]["D"]["point"][2] == pytest.approx(doc["planes"]["D"]["z"])


@lru_cache(maxsize=None)
def canonical_foot():
    """A right foot scanned in its own canonical frame (no pose, no frame error), and its
    segmentation; shared with test_measure.py."""
    model = make_foot(FootParameters(), resolution=RES)
    v, f = simulate_scan_defects(model, noise_sigma=0.05, hole=("arch", 1.0), rng=3)
    return model, v, f, segment_foot(v, f, toe_allowance=14.0)


@pytest.fixture(scope="module")
def canonical():
    return canonical_foot()[:3]


def test_mirrored_foot_is_a_left_foot_with_the_same_planes(canonical):
    model, v, f = canonical
    right = canonical_foot()[3]
    left = segment_foot(v * [-1, 1, 1], f[:, ::-1])
    assert right.side == "right" and left.side == "left"
    for n in "IHGFEDCBA":
        assert left.z(n) == pytest.approx(right.z(n), abs=1e-6)
        assert left.point(n)[0] == pytest.approx(-right.point(n)[0], abs=1e-6)


def test_toe_allowance_gives_the_last_toe_end():
    seg = canonical_foot()[3]
    assert seg.z("O'") == pytest.approx(seg.z("A") + 14.0)
    assert "O'" not in posed_scan("right_265")[1].planes
    model, v, f = canonical_foot()[:3]
    with pytest.raises(InputError, match="toe allowance"):
        segment_foot(v, f, toe_allowance=-3)


def test_point_cloud(canonical):
    """A cloud has no faces: slabs stand in for cuts; the maxima are looser there."""
    model, v, f = canonical
    seg = segment_foot(v, None)
    assert seg.side == "right"
    for n in "IHGFEDCBA":
        assert abs(seg.z(n) - model.planes[n]) < 3.5, n


def compact(v, f, keep):
    f = f[keep]
    used = np.unique(f)
    return v[used], np.searchsorted(used, f)


@pytest.mark.parametrize("cut", [0.88])
def test_toe_cut_off_is_refused(canonical, cut):
    model, v, f = canonical
    L = model.params.foot_length
    cv, cf = compact(v, f, ~(v[f][:, :, 2] > cut * L).any(axis=1))
    with pytest.raises(InputError, match="toe end is cut off"):
        segment_foot(cv, cf, where="cut.stl")
    with pytest.raises(InputError, match="toe end is cut off"):
        segment_foot(cv, None)                     # the same foot as a point cloud


def test_heel_cut_off_is_refused(canonical):
    model, v, f = canonical
    cv, cf = compact(v, f, ~(v[f][:, :, 2] < 0.05 * model.params.foot_length).any(axis=1))
    with pytest.raises(InputError, match="heel"):
        segment_foot(cv, cf)


def test_huge_hole_is_refused_with_its_size(canonical):
    model, _, _ = canonical
    v, f = simulate_scan_defects(model, noise_sigma=0.05, hole=("arch", 2.5), rng=3)
    with pytest.raises(InputError, match=r"a hole of \d+ x \d+ mm .*too much of the foot is missing"):
        segment_foot(v, f, where="holey.stl")
    # the usual arch hole is bridged and reported
    assert any("hole" in n for n in canonical_foot()[3].notes)


def test_missing_sole_under_the_heel_is_refused(canonical):
    model, v, f = canonical
    c = v[f].mean(axis=1)
    cv, cf = compact(v, f, ~((c[:, 2] < 0.3 * model.params.foot_length) & (c[:, 1] < 6.0)))
    with pytest.raises(InputError, match="heel"):
        segment_foot(cv, cf)


def test_not_a_foot_is_refused():
    from tests.core.shapes import ellipsoid_mesh
    v, f = ellipsoid_mesh()
    v = v - [0, v[:, 1].min(), 0]
    with pytest.raises(InputError):
        segment_foot(v, f, where="egg.stl")


def test_outline_is_exact_on_the_clean_surface(canonical):
    """The footprint outline's width at the heel centre is the generator's heel width."""
    model = canonical[0]
    ol = plan_outline(model.vertices, model.faces)
    k = int(np.argmin(np.abs(ol.z - model.planes["G"])))
    assert ol.width[k] == pytest.approx(model.measurements["heel_width"], abs=0.2)
    assert np.nanmax(ol.ybottom[(ol.z > 30) & (ol.z < 60)]) < 0.01     # the heel print is on y = 0
