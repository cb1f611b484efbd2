"""The synthetic foot: a valid open-topped surface whose features are where it says."""
import json
import os

import numpy as np
import pytest

from LastWorkbench.core import synthetic_foot as sf
from LastWorkbench.core.synthetic_foot import FootParameters, make_foot

SAMPLES = os.path.join(os.path.dirname(__file__), "..", "..", "resources", "samples")
RES = 2.5           # coarse enough to keep the suite fast, fine enough for 0.5 mm checks
HV = dict(side="left", hallux_valgus_deg=20.0, bunion_mm=6.0, ball_girth=260.0)


@pytest.fixture(scope="module")
def right():
    return make_foot(FootParameters(), resolution=RES)


@pytest.fixture(scope="module")
def left():
    return make_foot(FootParameters(side="left"), resolution=RES)


@pytest.fixture(scope="module")
def valgus():
    return make_foot(FootParameters(**HV), resolution=RES)


@pytest.fixture(scope="module")
def scanned(right):
    return sf.simulate_scan_defects(right, noise_sigma=0.05, hole=("arch", 1.0), rng=7)


# ----------------------------------------------------------------------------- helpers

def edge_counts(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e[:, 0] * (faces.max() + 1) + e[:, 1], return_counts=True)
    return cnt


def capped_volume(v, f):
    """Signed volume with every boundary loop closed by a fan to its centroid."""
    tris = [v[f]]
    for loop in sf.boundary_loops(f):
        c = v[loop].mean(axis=0)
        a, b = v[np.roll(loop, -1)], v[loop]
        tris.append(np.stack([np.broadcast_to(c, a.shape), a, b], axis=1))
    t = np.concatenate(tris)
    return np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6


def closest_distance(p, v, f, reach=15.0):
    """Distance from point p to the nearest triangle of the mesh."""
    tri = v[f]
    tri = tri[np.linalg.norm(tri.mean(axis=1) - p, axis=1) < reach]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    e0, e1 = b - a, c - a
    n = np.cross(e0, e1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = p - np.einsum("ij,ij->i", p - a, n)[:, None] * n          # projection on the plane
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    w2 = q - a
    d20, d21 = np.einsum("ij,ij->i", w2, e0), np.einsum("ij,ij->i", w2, e1)
    den = d00 * d11 - d01 * d01
    bv, bw = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    inside = (bv >= 0) & (bw >= 0) & (bv + bw <= 1)
    best = np.where(inside, np.linalg.norm(q - p, axis=1), np.inf)
    for s, e in ((a, b), (b, c), (c, a)):
        t = np.clip(np.einsum("ij,ij->i", p - s, e - s) / np.einsum("ij,ij->i", e - s, e - s), 0, 1)
        best = np.minimum(best, np.linalg.norm(s + (e - s) * t[:, None] - p, axis=1))
    return float(best.min())


def polygon_is_simple(pts, closed):
    """No two non-adjacent edges of the polyline cross (orientation tests)."""
    p = np.vstack([pts, pts[:1]]) if closed else pts
    a, b = p[:-1], p[1:]
    n = len(a)
    i, j = np.triu_indices(n, k=2)
    if closed:
        keep = ~((i == 0) & (j == n - 1))
        i, j = i[keep], j[keep]

    def orient(p, q, r):
        return np.sign((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0]))

    o1, o2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
    o3, o4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
    return not np.any((o1 * o2 < 0) & (o3 * o4 < 0))


def ring_centroid(xy):
    xn = np.roll(xy, -1, axis=0)
    cr = xy[:, 0] * xn[:, 1] - xn[:, 0] * xy[:, 1]
    a = cr.sum() / 2
    return np.array([((xy[:, 0] + xn[:, 0]) * cr).sum(), ((xy[:, 1] + xn[:, 1]) * cr).sum()]) / (6 * a), a


# ----------------------------------------------------------------------------- topology

def test_closed_except_the_top_hole(right):
    v, f = right.vertices, right.faces
    cnt = edge_counts(f)
    assert set(np.unique(cnt)) <= {1, 2}
    loops = sf.boundary_loops(f)
    assert len(loops) == 1
    assert np.count_nonzero(cnt == 1) == len(loops[0])
    assert np.allclose(v[loops[0], 1], right.params.top_height)
    # the hole is the leg cut: an oval some 50-70 mm across, above the heel
    hole = v[loops[0]]
    assert 45 < np.ptp(hole[:, 0]) < 70 and 50 < np.ptp(hole[:, 2]) < 80
    assert hole[:, 2].min() > 0 and hole[:, 2].max() < right.planes["F"]


def test_no_degenerate_or_repeated_faces(right):
    v, f = right.vertices, right.faces
    assert f.dtype == np.int64 and v.dtype == np.float64
    assert f.min() >= 0 and f.max() == len(v) - 1
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0]))
    assert len(np.unique(np.sort(f, axis=1), axis=0)) == len(f)
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.min() > 1e-3
    assert np.unique(v, axis=0).shape[0] == len(v)        # no duplicate vertices


def test_outward_orientation(right, left):
    for m in (right, left):
        assert capped_volume(m.vertices, m.faces) > 8e5        # mm^3: about a litre
        # every face of the skin looks away from its section's centroid
        tri = m.vertices[m.faces]
        c = tri.mean(axis=1)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        cents = np.array([ring_centroid(r[:, :2])[0] for r in m.rings])
        zr = m.ring_z
        skin = (c[:, 2] > zr[0]) & (c[:, 2] < zr[-1])
        d = c[:, :2] - np.c_[np.interp(c[:, 2], zr, cents[:, 0]), np.interp(c[:, 2], zr, cents[:, 1])]
        assert np.all(np.einsum("ij,ij->i", n[skin, :2], d[skin]) > 0)


def test_sections_are_simple_star_shaped_loops(right, valgus):
    for m in (right, valgus):
        for r, opened in zip(m.rings, m.ring_open):
            c, area = ring_centroid(r[:, :2])           # an open ring is closed by its cut
            ang = np.unwrap(np.arctan2(r[:, 1] - c[1], r[:, 0] - c[0]))
            step = np.diff(np.r_[ang, ang[0] + np.sign(area) * 2 * np.pi])
            assert np.all(step * np.sign(area) > 0), f"section at z={r[0, 2]:.1f} is not star-shaped"
        # cuts between the sections are single simple loops: no self-intersection
        zo = m.ring_z[m.ring_open]
        for z in np.linspace(0.5, m.params.foot_length - 0.5, 37):
            chains = sf.plane_section(m.vertices, m.faces, (0, 0, z), (0, 0, 1))
            assert len(chains) == 1
            pts, closed = chains[0]
            assert closed == (not zo.min() < z < zo.max())      # open across the leg cut
            assert polygon_is_simple(pts[:, :2], closed)


def test_arch_hole_version_has_two_boundary_loops(right, scanned):
    v, f = scanned
    assert set(np.unique(edge_counts(f))) <= {1, 2}
    loops = sf.boundary_loops(f)
    assert len(loops) == 2
    top, arch = sorted(loops, key=lambda l: -v[l, 1].mean())
    assert np.allclose(v[top, 1], right.params.top_height, atol=0.5)
    a = np.array(right.landmarks["arch_point"])
    hole = v[arch]
    assert hole[:, 1].max() < 35 and np.abs(hole[:, 2] - a[2]).max() < 45
    assert np.all(hole[:, 0] > right.landmarks["heel_centre"][0])     # medial side (+x, right foot)
    assert np.bincount(f.ravel(), minlength=len(v)).min() > 0         # no unused vertices
    assert 200 < len(right.faces) - len(f) < 2000


def test_noise_is_along_the_normals_with_the_given_sigma(right):
    v, f = sf.simulate_scan_defects(right, noise_sigma=0.05, hole=None, rng=3)
    d = v - right.vertices
    n = sf.vertex_normals(right.vertices, right.faces)
    along = np.einsum("ij,ij->i", d, n)
    assert np.allclose(d, along[:, None] * n, atol=1e-9)
    assert abs(along.std() - 0.05) < 0.003 and abs(along.mean()) < 0.003
    assert np.array_equal(f, right.faces)


# ----------------------------------------------------------------------------- dimensions

def test_foot_length_and_frame(right):
    v = right.vertices
    assert abs(np.ptp(v[:, 2]) - 265.0) < 0.5
    assert abs(v[:, 2].min()) < 1e-9 and 0 <= v[:, 1].min() < 0.01
    assert right.landmarks["heel_point"] == (0.0, 25.0, 0.0)
    assert right.measurements["foot_length"] == pytest.approx(265.0)
    other = make_foot(FootParameters(foot_length=240.0, ball_girth=232.0, ball_width=92.0,
                                     heel_width=60.0), resolution=4.0)
    assert abs(np.ptp(other.vertices[:, 2]) - 240.0) < 0.5
    # the plantar surface touches the ground under the heel and the ball, not the arch
    zr = right.ring_z
    low = np.array([r[:, 1].min() for r in right.rings])
    for plane in "GE":
        assert low[np.argmin(np.abs(zr - right.planes[plane]))] < 0.05
    assert right.landmarks["arch_point"][1] > 10


def test_planes_sit_at_the_feature_fractions(right):
    L = right.params.foot_length
    assert right.planes["A"] == L and right.planes["I"] == 0
    frac = right.params.fractions()
    for k, z in right.planes.items():
        assert z == pytest.approx(frac[k] * L)
    lm = right.landmarks
    for name, plane in [("toe_tip", "A"), ("hallux_prominence", "B"), ("little_toe_prominence", "C"),
                        ("mtp1_medial_ball_point", "D"), ("mtp5_lateral_ball_point", "E"),
                        ("waist_medial", "F"), ("heel_centre", "G"), ("heel_point", "I")]:
        assert lm[name][2] == pytest.approx(right.planes[plane])


def test_landmarks_lie_on_the_surface(right, valgus):
    for m in (right, valgus):
        for name, p in m.landmarks.items():
            assert closest_distance(np.array(p), m.vertices, m.faces) < 0.5, name


def test_ball_girth_and_widths_by_construction(right):
    lm, meas = right.landmarks, right.measurements
    p1, p5 = np.array(lm["mtp1_medial_ball_point"]), np.array(lm["mtp5_lateral_ball_point"])
    n = np.cross(p1 - p5, [0, 1, 0])
    chains = sf.plane_section(right.vertices, right.faces, p1, n)
    loop = min((c for c, closed in chains if closed), key=lambda c: np.linalg.norm(c - p1, axis=1).min())
    girth = np.linalg.norm(np.diff(np.vstack([loop, loop[:1]]), axis=0), axis=1).sum()
    assert girth == pytest.approx(250.0, abs=0.5)
    assert meas["ball_girth"] == pytest.approx(girth, abs=0.05)
    assert meas["ball_width"] == pytest.approx(100.0, abs=0.5)
    assert meas["heel_width"] == pytest.approx(65.0, abs=0.5)
    assert meas["instep_height"] == pytest.approx(65.0, abs=0.1)
    assert p1[0] > 0 > p5[0]                    # right foot: medial side at +x
    assert lm["toe_tip"][0] > 0                 # the toe tip is on the hallux side


def test_plan_view_outline(right):
    zr, L, planes = right.ring_z, right.params.foot_length, right.planes
    width = np.array([np.ptp(r[:, 0]) for r in right.rings])
    # widest at the ball, between the 5th and 1st metatarsal heads
    assert planes["E"] - 5 <= zr[np.argmax(width)] <= planes["D"] + 5
    assert width.max() > right.measurements["heel_width"] + 25
    # the footprint (the surface within 1.5 mm of the ground) is narrowest at the waist
    foot = []
    for r in right.rings:
        q = np.vstack([r, r[:1]])
        t = np.linspace(0, len(r), 40 * len(r) + 1)          # the ring, densified
        x, y = np.interp(t, np.arange(len(q)), q[:, 0]), np.interp(t, np.arange(len(q)), q[:, 1])
        c = x[y < 1.5]
        foot.append(np.ptp(c) if len(c) > 1 else 0.0)
    foot = np.array(foot)
    mid = (zr > planes["G"]) & (zr < planes["D"])
    assert abs(zr[mid][np.argmin(foot[mid])] - planes["F"]) < 0.08 * L
    heel = foot[np.argmin(np.abs(zr - planes["G"]))]
    ball = foot[(zr > planes["E"]) & (zr < planes["D"])].max()
    # Chippaux-Smirak index (waist over ball footprint width) of a normal arch: 0.25-0.45
    assert foot[mid].min() < heel and 0.25 < foot[mid].min() / ball < 0.45
    # the toe tip is the most anterior point, on the medial (hallux) side
    assert right.vertices[np.argmax(right.vertices[:, 2]), 0] > 10


# ----------------------------------------------------------------------------- variants

def test_left_is_the_mirror_of_right(right, left):
    assert np.allclose(left.vertices, right.vertices * [-1, 1, 1])
    assert np.array_equal(left.faces, right.faces[:, ::-1])
    for k, p in right.landmarks.items():
        assert np.allclose(left.landmarks[k], np.array(p) * [-1, 1, 1])
    assert left.planes == right.planes
    assert sf.medial_sign("left") == -1 and left.landmarks["mtp1_medial_ball_point"][0] < 0


def test_hallux_valgus_has_a_bunion_and_a_deviated_toe(right, valgus):
    def medial(m, name):            # (medial coordinate, z): mirrors the left foot
        p = m.landmarks[name]
        return sf.medial_sign(m.params.side) * p[0], p[2]

    # wider at the 1st MTP by about the bunion
    dw = valgus.measurements["ball_width"] - right.measurements["ball_width"]
    assert dw == pytest.approx(6.0, abs=1.0)

    # the medial border turns laterally at the 1st MTP by about hallux_valgus_deg
    def border_angle(m):
        u1, z1 = medial(m, "mtp1_medial_ball_point")
        ub, zb = medial(m, "hallux_prominence")
        return np.degrees(np.arctan2(u1 - ub, zb - z1))

    assert border_angle(valgus) - border_angle(right) == pytest.approx(20.0, abs=5.0)
    # the toe tip moves to the lateral side of the ball
    def tip_offset(m):
        return medial(m, "mtp1_medial_ball_point")[0] - medial(m, "toe_tip")[0]

    assert tip_offset(valgus) > tip_offset(right) + 15
    assert np.ptp(valgus.vertices[:, 2]) == pytest.approx(265.0, abs=0.5)
    assert valgus.measurements["ball_girth"] == pytest.approx(260.0, abs=0.5)
    assert abs(valgus.measurements["footprint_axis_deg"]) < 0.05


def test_output_is_deterministic(right, scanned):
    again = make_foot(FootParameters(), resolution=RES)
    assert np.array_equal(again.vertices, right.vertices) and np.array_equal(again.faces, right.faces)
    v, f = sf.simulate_scan_defects(again, noise_sigma=0.05, hole=("arch", 1.0), rng=7)
    assert np.array_equal(v, scanned[0]) and np.array_equal(f, scanned[1])
    v2, _ = sf.simulate_scan_defects(again, noise_sigma=0.05, hole=("arch", 1.0), rng=8)
    assert not np.array_equal(v2, v)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        make_foot(FootParameters(side="both"))
    with pytest.raises(ValueError):
        make_foot(FootParameters(waist_fraction=0.7))
    with pytest.raises(ValueError):
        make_foot(FootParameters(heel_width=120.0))


# ----------------------------------------------------------------------------- pose, samples

def test_scanner_pose_is_rigid_and_not_axis_aligned(right):
    pts, T = sf.to_scanner_pose(right.vertices)
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.all(np.abs(R).max(axis=0) < np.cos(np.radians(1.0)))  # every axis turned > 1 deg
    back = (pts - T[:3, 3]) @ R
    assert np.allclose(back, right.vertices)
    # the foot lies along the scanner's x with z up
    assert np.ptp(pts[:, 0]) > 250 and np.ptp(pts[:, 2]) < 120


def test_the_frame_module_recovers_the_canonical_frame():
    """frame.py (vertex-based) agrees with the construction at the samples' resolution:
    the mesh density is kept even so that a vertex PCA sees the footprint's own axis."""
    from LastWorkbench.core.frame import find_frame
    m = make_foot(FootParameters(), resolution=sf.SAMPLE_RESOLUTION)
    assert abs(m.measurements["footprint_axis_deg"]) < 0.05
    pts, T = sf.to_scanner_pose(m.vertices)
    M = find_frame(pts).matrix @ T                  # canonical -> found canonical
    cosang = (np.trace(M[:3, :3]) - 1) / 2
    assert np.degrees(np.arccos(min(cosang, 1.0))) < 0.3
    assert np.linalg.norm(M[:3, 3]) < 0.1


def test_bundled_samples_are_reproducible(tmp_path):
    path = os.path.join(SAMPLES, "samples.json")
    if not os.path.exists(path):
        pytest.skip("resources/samples not generated")
    with open(path) as fh:
        info = json.load(fh)
    fresh = sf.write_samples(str(tmp_path))
    assert fresh == info
    for name in ["samples.json"] + [s["file"] for s in info["samples"]]:
        with open(os.path.join(SAMPLES, name), "rb") as a, open(tmp_path / name, "rb") as b:
            assert a.read() == b.read(), name
    from LastWorkbench.core.scanio import read_scan
    for s in info["samples"]:
        scan = read_scan(os.path.join(SAMPLES, s["file"]))
        assert len(scan.faces) == s["triangles"] and 60000 <= s["triangles"] <= 100000
        assert os.path.getsize(os.path.join(SAMPLES, s["file"])) < 6e6
        T = np.array(s["canonical_to_scanner"])
        canon = (scan.points - T[:3, 3]) @ T[:3, :3]
        assert np.ptp(canon[:, 2]) == pytest.approx(s["parameters"]["foot_length"], abs=0.5)
        assert len(sf.boundary_loops(scan.faces)) == 2
