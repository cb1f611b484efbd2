"""Tape girths of exact shapes, the measurements of synthetic feet, and of a last-like body."""
import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from LastWorkbench.core import synthetic_foot as sf
from LastWorkbench.core.errors import InputError
from LastWorkbench.core.measure import measure_foot, measure_last
from LastWorkbench.core.plane_cut import girth, hull_perimeter, plane_section
from LastWorkbench.core.segment import segment_last

from .shapes import ellipsoid_mesh
from .test_segment import FEET, canonical_foot, posed_scan


# ----------------------------------------------------------------------- exact shapes

def prism(outline, z0=0.0, z1=260.0, dz=2.0):
    """A closed prism along z over a closed 2D outline (side faces only: it is cut
    between its ends)."""
    n = len(outline)
    zs = np.arange(z0, z1 + 1e-9, dz)
    v = np.vstack([np.c_[outline, np.full(n, z)] for z in zs])
    faces = []
    for r in range(len(zs) - 1):
        a = r * n + np.arange(n)
        b = r * n + (np.arange(n) + 1) % n
        faces += [np.c_[a, b, b + n], np.c_[a, b + n, a + n]]
    return v, np.vstack(faces)


def ramanujan(a, b):
    """Ramanujan's second approximation of the perimeter of an ellipse (relative error
    below 1e-9 for these eccentricities)."""
    h = ((a - b) / (a + b)) ** 2
    return np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))


def quadric_section_axes(D, centre, point, normal):
    """Semi-axes of the ellipse in which the plane (point, normal) cuts the quadric
    (x - centre)^T diag(D) (x - centre) = 1 (a cylinder has a 0 in D)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(n, [0.3, 1.0, 0.2])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    B = np.c_[u, w]
    Dm = np.diag(D)
    p = np.asarray(point, float) - centre
    M = B.T @ Dm @ B
    q = B.T @ Dm @ p
    k = q @ np.linalg.solve(M, q) - (p @ Dm @ p - 1.0)
    lam = np.linalg.eigvalsh(M)
    return np.sqrt(k / lam)


A_CYL, B_CYL = 50.0, 30.0


@pytest.fixture(scope="module")
def cylinder():
    th = np.linspace(0, 2 * np.pi, 1440, endpoint=False)
    return prism(np.c_[A_CYL * np.cos(th), B_CYL * np.sin(th)])


@pytest.mark.parametrize("normal", [(0, 0, 1), (-0.5, 0, 1), (0, -0.6, 1), (0.4, -0.3, 1), (1, 0.2, 2)])
def test_oblique_cut_of_an_elliptic_cylinder(cylinder, normal):
    v, f = cylinder
    point = np.array([3.0, -2.0, 130.0])
    g = girth(v, f, point, normal)
    a, b = quadric_section_axes(np.array([1 / A_CYL ** 2, 1 / B_CYL ** 2, 0.0]), np.zeros(3), point, normal)
    assert g.value == pytest.approx(ramanujan(a, b), abs=0.1)
    assert g.closed and np.allclose((g.hull - point) @ g.normal, 0, atol=1e-6)


@pytest.mark.parametrize("normal", [(0, 0, 1), (0.3, 0, 1), (0, 0.5, 1), (0.2, -0.4, 1)])
def test_oblique_cut_of_an_ellipsoid(normal):
    """Facets of 1 deg: the cut lies within 0.01 mm inside the true ellipse."""
    a, b, c, y0 = 50.0, 30.0, 130.0, 30.0
    v, f = ellipsoid_mesh(a, b, c, nu=360, nv=240, y0=y0)
    point = np.array([2.0, 31.0, 120.0])
    g = girth(v, f, point, normal)
    ax = quadric_section_axes(np.array([1 / a ** 2, 1 / b ** 2, 1 / c ** 2]), np.array([0, y0, c]),
                              point, normal)
    assert g.value == pytest.approx(ramanujan(*ax), abs=0.1)


def test_a_tape_spans_hollows_and_holes():
    """A peanut-shaped section: the tape is its convex hull, not its outline; a hole in
    the mesh is bridged by the tape."""
    th = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    r = 40.0 * (1 + 0.7 * np.cos(2 * th))
    outline = np.c_[r * np.cos(th), r * np.sin(th)]
    v, f = prism(outline)
    g = girth(v, f, [0, 0, 101.0], [0, 0, 1])
    h = ConvexHull(outline)
    ring = outline[h.vertices]
    hull_len = np.linalg.norm(ring - np.roll(ring, -1, axis=0), axis=1).sum()
    own_len = np.linalg.norm(outline - np.roll(outline, -1, axis=0), axis=1).sum()
    assert g.value == pytest.approx(hull_len, abs=1e-6) and own_len > hull_len + 10
    # punch a hole where the plane passes (an arc of 5 degrees at the tip)
    c = v[f].mean(axis=1)
    ang = np.degrees(np.arctan2(c[:, 1], c[:, 0]))
    keep = ~((np.abs(ang) < 2.5) & (np.abs(c[:, 2] - 101.0) < 6))
    g2 = girth(v, f[keep], [0, 0, 101.0], [0, 0, 1])
    assert not g2.closed and g2.value == pytest.approx(g.value, abs=0.05)


def test_plane_section_matches_the_generators(cylinder):
    model = canonical_foot()[0]
    p1 = np.array(model.landmarks["mtp1_medial_ball_point"])
    p5 = np.array(model.landmarks["mtp5_lateral_ball_point"])
    n = np.cross(p1 - p5, [0, 1, 0])
    ours = plane_section(model.vertices, model.faces, p1, n)
    theirs = sf.plane_section(model.vertices, model.faces, p1, n)
    assert len(ours) == len(theirs) == 1 and ours[0][1] and theirs[0][1]
    a, b = ours[0][0], theirs[0][0]
    assert len(a) == len(b)
    assert hull_perimeter(a[:, :2] @ np.eye(2))[0] > 0
    # the same points (each chain may start elsewhere and run either way)
    d = np.linalg.norm(a[:, None] - b[None], axis=2).min(axis=1)
    assert d.max() < 1e-9
    assert girth(model.vertices, model.faces, p1, n).value == pytest.approx(
        model.measurements["ball_girth"], abs=0.01)


# ----------------------------------------------------------------------- feet

@pytest.mark.parametrize("name", ["right_265", "left_230", "right_290", "left_hv20_bunion"])
def test_synthetic_foot_measurements(name):
    """From a scan in the scanner pose (noise, arch hole): the ball girth within 1 mm of
    the generator's.  On the hallux valgus foot the found 5th MTP point lies up to 2 mm
    behind the generator's plane E (its landmarks are taken across the construction
    axis, which make_foot shears by 2 deg: see test_segment.lateral_maximum_z), which
    tilts the ball plane: 2.5 mm there."""
    model, seg, _ = posed_scan(name)
    m = measure_foot(seg.vertices, seg.faces, seg, where=name)
    truth = model.measurements
    hv = model.params.hallux_valgus_deg > 0
    assert m["ball_girth"] == pytest.approx(truth["ball_girth"], abs=2.5 if hv else 1.0)
    assert m["ball_width"] == pytest.approx(truth["ball_width"], abs=1.0)
    assert m["heel_width"] == pytest.approx(truth["heel_width"], abs=0.5)
    assert m["instep_height"] == pytest.approx(truth["instep_height"], abs=0.5)
    assert m["foot_length"] == pytest.approx(truth["foot_length"], abs=0.5)
    # plausible magnitudes of the rest (a man's foot, synthetic_foot proportions)
    L = truth["foot_length"]
    assert 0.85 * m["ball_girth"] < m["waist_girth"] < 1.1 * m["ball_girth"]
    assert m["long_heel_girth"] > m["short_heel_girth"] > m["instep_girth"]
    assert 1.25 * L < m["long_heel_girth"] < 1.5 * L
    assert 0.07 * L < m["toe_height"] < 0.14 * L
    # every girth plane is a unit normal pointing to the toe, through its landmark
    for k, g in m.planes.items():
        assert np.linalg.norm(g.normal) == pytest.approx(1.0) and g.normal[2] >= 0, k
        assert np.allclose((g.hull - g.point) @ g.normal, 0, atol=1e-6), k
    doc = json.loads(json.dumps(m.to_dict()))
    assert doc["units"] == "mm" and set(doc["planes"]) == {k for k in m if k.endswith("girth")}


def test_measure_foot_segments_when_not_given_features():
    model, v, f, seg = canonical_foot()
    a = measure_foot(v, f)
    b = measure_foot(v, f, {k: p.point for k, p in seg.planes.items()})
    assert a["ball_girth"] == pytest.approx(b["ball_girth"], abs=1e-9)
    assert a["ball_girth"] == pytest.approx(model.measurements["ball_girth"], abs=1.0)
    with pytest.raises(InputError, match="missing"):
        measure_foot(v, f, {"I": seg.point("I"), "A": seg.point("A")})
    with pytest.raises(InputError, match="point cloud"):
        measure_foot(v, None, seg)


# ----------------------------------------------------------------------- a last-like body

HEEL, SPRING = 22.0, 9.0


def raised(v, L):
    """The foot turned into a last-like body on the ground at the ball tread: the heel
    seat lifted by HEEL (fully behind 30 % of L, not at all from 60 %), the toe lifted by
    SPRING (not behind 80 %, fully from 90 %)."""
    z = v[:, 2] / L
    heel = HEEL * (1 - sf._smoother((z - 0.3) / 0.3))
    toe = SPRING * sf._smoother((z - 0.8) / 0.1)
    return v + np.c_[np.zeros(len(v)), heel + toe, np.zeros(len(v))]


def test_last_measurements_follow_heel_height_and_toe_spring():
    model, v, f, seg = canonical_foot()
    L = seg.foot_length
    known = dict(side="right", foot_length=L, ball_points=(seg.point("D"), seg.point("E")))
    flat = measure_last(v, f, **known)
    last = measure_last(raised(v, L), f, **known)
    assert last["heel_height"] == pytest.approx(flat["heel_height"] + HEEL, abs=0.05)
    assert last["toe_spring"] == pytest.approx(flat["toe_spring"] + SPRING, abs=0.05)
    assert last["stick_length"] == pytest.approx(flat["stick_length"], abs=1e-6)
    # nothing moved at the ball: the same tape
    assert last["ball_girth"] == pytest.approx(flat["ball_girth"], abs=1e-6)
    # the bottom now climbs the heel and the toe spring: longer than flat, than the stick
    assert last["last_bottom_length"] > flat["last_bottom_length"] > 0.9 * flat["stick_length"]
    # without help it finds the ball points on its own plan outline
    auto = measure_last(raised(v, L), f)
    assert auto.points["D"][2] == pytest.approx(seg.z("D"), abs=3.0)
    assert auto["ball_girth"] == pytest.approx(last["ball_girth"], abs=2.0)
    assert any("foot length not given" in n for n in auto.notes)
    # its planes: heel point, ball points, toe end (O')
    planes = segment_last(raised(v, L), f, foot_length=L)
    assert planes.side == "right"
    assert planes.z("O'") - planes.z("I") == pytest.approx(last["stick_length"], abs=1e-6)
    assert planes.z("D") == pytest.approx(auto.points["D"][2]) and planes.z("F") == pytest.approx(planes.z("I") + 0.41 * L)
    assert [s[:2] for s in planes.segments()] == [("I", "G"), ("G", "F"), ("F", "E"), ("E", "D"), ("D", "O'")]


def test_last_input_is_checked():
    model, v, f, seg = canonical_foot()
    with pytest.raises(TypeError, match="heel_pitch"):
        measure_last(v, f, heel_pitch=3)
    with pytest.raises(InputError, match="below the ground"):
        measure_last(v - [0, 40, 0], f)
    with pytest.raises(InputError, match="point cloud"):
        measure_last(v, None)
    with pytest.raises(InputError, match="not a last"):
        measure_last(v * [1, 1, 0.3], f)
