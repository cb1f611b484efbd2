"""End to end on the simulator: rendered images -> virtual Grbl on a pty -> driver ->
stripes -> triangulation -> sections -> PLY -> Fit.  Only the renderer reads the mesh; the
tests read it again to measure the scan against it.

"Closed" is the pipeline's own verdict (Section.closed, from the points alone): the largest
angular gap between a section's points, seen from its centroid across the stage axis, is at
most processing.closed_gap_deg (10, the gap the Fit stage counts) and that gap's arc at most
processing.closed_gap_mm (8 mm).  The tests hold every section to it wherever the true
section (the mesh cut by the section's sheets) is a closed loop, down to CLOSED_FROM_MM of
the heel and toe tips (measured: the heel closes from 2.6 mm, the toe from 3.5 mm, with
every noise seed).  Nearer, where the section shrinks to a point and the sheets graze the
tip, the last section may be open (and is flagged so in the PLY).  That the heel closes
takes each unit's sheet from the stage step that puts it with the others (the sheets of
this simulated build are 3 mm apart along the foot: the heel's outline rises 10 mm per mm
there), and a stripe finder that keeps the grazing stripe of the heel's back ridge, holes
left by glints and stripes under stray light.  Gaps are printed.  Where the true section
is open (the sample is cut at the ankle and has a hole under the arch) the scan may miss no
more of its surface than MISSING_DEG of angle: the profiles the mesh's own edge cuts in half
are rejected.
"""
import numpy as np
import pytest

from LastWorkbench.core.scanio import read_ply_vertex_props, read_scan
from LastWorkbench.core.scanning.triangulation import Section
from LastWorkbench.scanner.session import run_scan, section_gaps

from .conftest import FOOT
from .meshdist import missing_arc_deg, point_mesh_distance, slice_points

END_MM = 10.0           # the caps: the sections within this of a tip (printed)
CLOSED_FROM_MM = {"heel": 2.5, "toe": 3.0}   # closed from this far from the tip on
MISSING_DEG = 15.0
CAPS = np.r_[np.arange(4.0, 22.1, 2.0), np.arange(254.0, 270.1, 2.0)]   # heel and toe caps
NOISE_SEEDS = (1, 2)    # the caps again with other noise (the full scan is the config's seed)


@pytest.fixture(scope="module")
def full_scan(cfg, sim_calibration):
    return run_scan(cfg, mesh_path=FOOT, calibration=sim_calibration)


def _boundary_x(faces, vertices):
    """X extent (lo, hi) of each open edge of the mesh (where the true sections open)."""
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    return np.sort(vertices[u[cnt == 1]][:, :, 0], axis=1)


def _closure_report(result, mesh):
    """Per scanned section: (x, distance to the nearer tip, true section closed?, Section)."""
    V, F = mesh.points, mesh.faces
    bx = _boundary_x(F, V)
    x_lo, x_hi = V[:, 0].min(), V[:, 0].max()
    rows = []
    for s in result.sections:
        if not len(s.points):
            continue
        x0 = float(np.median(s.points[:, 0]))
        # the units' sheets are up to a few mm apart along the foot: the true section is
        # open if an open edge of the mesh lies within the points' extent along it
        xa, xb = s.points[:, 0].min() - 0.5, s.points[:, 0].max() + 0.5
        t_closed = not ((bx[:, 0] <= xb) & (bx[:, 1] >= xa)).any()
        rows.append((x0, min(x0 - x_lo, x_hi - x0), t_closed, s))
    return rows


def _check_closure(result, mesh, label):
    """Every section whose true section is closed and which lies CLOSED_FROM_MM or more from
    its tip is closed.  Returns (sections over END_MM from the tips, cap sections), rows of
    _closure_report, the true-closed ones only."""
    rows = _closure_report(result, mesh)
    mid = 0.5 * (mesh.points[:, 0].min() + mesh.points[:, 0].max())
    inner = [r for r in rows if r[1] >= END_MM and r[2]]
    caps = [r for r in rows if r[1] < END_MM and r[2]]
    print(f"\n{label}: caps (x from the nearer tip: largest gap): "
          + ", ".join(f"{'heel' if x < mid else 'toe'} {d:.1f} mm: {s.gap_deg:.1f} deg {s.gap_mm:.1f} mm"
                      f"{'' if s.closed else ' OPEN'}" for x, d, _, s in caps))
    for x0, d, t_closed, s in rows:
        end = "heel" if x0 < mid else "toe"
        if t_closed and d >= CLOSED_FROM_MM[end]:
            assert s.closed, (f"{label}: {end} section at x={x0:.1f} mm ({d:.1f} mm from the tip) "
                              f"open: gap {s.gap_deg:.1f} deg, {s.gap_mm:.1f} mm")
    worst = max(inner, key=lambda r: r[3].gap_deg) if inner else (np.nan, 0, 0, Section(0, 0, None, None))
    print(f"{label}: {len(inner)} closed true sections over {END_MM} mm from the tips, largest gap "
          f"{worst[3].gap_deg:.1f} deg ({worst[3].gap_mm:.1f} mm) at x={worst[0]:.1f}")
    return inner, caps


def test_full_foot_accuracy(full_scan, foot_mesh):
    """Every scanned point's exact distance to the true surface (meshdist: closest point on
    the nearest triangle, no sampling), after the session's outlier rejection."""
    r = full_scan
    assert r.complete, r.notes
    d = point_mesh_distance(r.points, foot_mesh.points, foot_mesh.faces)
    rms, mx = float(np.sqrt(np.mean(d ** 2))), float(d.max())
    print(f"\nfull foot: {len(d)} points, {len(r.sections)} sections, RMS {rms:.4f} mm, "
          f"max {mx:.4f} mm, p99 {np.percentile(d, 99):.4f} mm")
    assert rms <= 0.1
    assert mx <= 0.5
    assert len(d) > 200_000


def test_sections_at_the_set_spacing(full_scan, cfg):
    r = full_scan
    h = cfg["stage"]["spacing_mm"]
    stage = np.array([s.stage_mm for s in r.sections])
    assert np.allclose(np.diff(stage), h, atol=1e-3)
    assert len(r.sections) == int(round((cfg["stage"]["end_mm"] - cfg["stage"]["start_mm"]) / h)) + 1
    # from the images: each camera's points of a section lie on its unit's laser sheet (as
    # that camera's calibration has it); the sheet fitted to them moves by the spacing from
    # one section to the next
    from LastWorkbench.core.scanning.triangulation import plane_from_points
    for k in range(len(cfg["cameras"])):
        offs = []
        for sec in r.sections:
            p = sec.points[sec.cameras == k]
            if len(p) > 100:
                n, _, rms = plane_from_points(p)
                n = n * np.sign(n[0])
                offs.append((sec.index, n @ p.mean(axis=0)))
                assert rms < 0.02
        o = np.array(offs)
        step = np.diff(o[:, 1]) / np.diff(o[:, 0])
        assert len(step) > 60 and np.abs(step - h).max() < 0.01
    assert np.array_equal(np.bincount(r.section_ids, minlength=len(r.sections)),
                          [len(s.points) for s in r.sections])
    # the units' sheets of one section lie together along the foot (each unit's curve taken
    # from the stage step that puts it nearest the others): where its sheet crosses the
    # section's centroid, at most spacing * (1 - 1 / units) apart (the sheets of this build
    # are 3.1 mm apart at one stage step), plus the sheets' tilt across the foot
    n_u = len(cfg["units"])
    spread = []
    for sec in r.sections:
        if len(sec.points) < 2000 or len(np.unique(sec.units)) < n_u:
            continue
        c = sec.points.mean(axis=0)
        at = []
        for j in range(n_u):
            n, d, _ = plane_from_points(sec.points[sec.units == j])
            at.append((d - n[1:] @ c[1:]) / n[0])
        spread.append(np.ptp(at))
    print(f"\nunits' sheets within a section: {max(spread):.2f} mm apart at most "
          f"(median {np.median(spread):.2f}) over {len(spread)} sections")
    assert len(spread) > 60 and max(spread) <= h * (1 - 1 / n_u) + 0.25


def test_every_section_closed_but_at_the_tips(full_scan, foot_mesh, cfg):
    """Closed wherever the true section is, down to CLOSED_FROM_MM from the tips; nearer,
    the open ones are flagged."""
    inner, caps = _check_closure(full_scan, foot_mesh, "full foot")
    assert len(inner) >= 50                  # the forefoot to 10 mm from the toe tip
    lim = cfg["processing"]
    for _, _, _, s in inner:
        assert s.gap_deg <= lim["closed_gap_deg"] and s.gap_mm <= lim["closed_gap_mm"]
    assert section_gaps(full_scan) == [s.gap_deg for s in full_scan.sections]


def test_open_true_sections_are_covered(full_scan, foot_mesh):
    """Where the mesh itself is open (ankle cut, arch hole) the scan's gap is the opening:
    the angle where the true section has surface and the scan has none stays small."""
    V, F = foot_mesh.points, foot_mesh.faces
    worst = (0.0, None)
    n = 0
    for x0, dist, t_closed, s in _closure_report(full_scan, foot_mesh):
        if t_closed or dist < 2.0:
            continue
        true = slice_points(V, F, float(np.mean(s.points[:, 0])))
        miss = missing_arc_deg(s.points, true, s.points.mean(axis=0))
        n += 1
        if miss > worst[0]:
            worst = (miss, x0)
    print(f"\n{n} open true sections: scan misses at most {worst[0]:.1f} deg of them (x={worst[1]})")
    assert n >= 50
    assert worst[0] <= MISSING_DEG


@pytest.mark.parametrize("noise_seed", NOISE_SEEDS)
def test_caps_closed_with_other_noise(cfg, sim_calibration, foot_mesh, noise_seed):
    """The heel and toe caps, where closing is hardest, with other sensor noise and other
    reflections, stray light and glints: the same verdict and accuracy."""
    c = dict(cfg, simulator={**cfg["simulator"], "noise_seed": noise_seed})
    r = run_scan(c, mesh_path=FOOT, calibration=sim_calibration, positions=CAPS)
    assert r.complete, r.notes
    inner, caps = _check_closure(r, foot_mesh, f"caps, noise seed {noise_seed}")
    assert len(caps) >= 8
    mid = 0.5 * (foot_mesh.points[:, 0].min() + foot_mesh.points[:, 0].max())
    held = [d for x, d, _, s in caps if x < mid and d >= CLOSED_FROM_MM["heel"]]
    assert len(held) >= 4 and min(held) < 3.0         # the heel's cap sections, 2.6 to 8.5 mm in
    d = point_mesh_distance(r.points, foot_mesh.points, foot_mesh.faces)
    print(f"caps, noise seed {noise_seed}: {len(d)} points, RMS {np.sqrt(np.mean(d ** 2)):.4f} mm, "
          f"max {d.max():.4f} mm")
    assert np.sqrt(np.mean(d ** 2)) <= 0.1 and d.max() <= 0.5


def test_ply_keeps_sections_and_feeds_fit(full_scan, tmp_path):
    from LastWorkbench.core.scanfit import fit_scan
    p = tmp_path / "scan.ply"
    full_scan.write_ply(p)
    scan = read_scan(p)
    assert np.allclose(scan.points, full_scan.points)
    props = read_ply_vertex_props(p)
    assert np.array_equal(props["section"], full_scan.section_ids)
    assert np.array_equal(props["unit"], full_scan.unit_ids)
    assert np.array_equal(props["camera"], full_scan.camera_ids)
    # each point carries its section's verdict; the open ones are listed in the header
    flag = {s.index: s.closed for s in full_scan.sections}
    assert np.array_equal(props["closed"].astype(bool), [flag[i] for i in props["section"]])
    header = p.read_bytes().split(b"end_header")[0].decode("ascii")
    n_open = sum(1 for s in full_scan.sections if len(s.points) and not s.closed)
    assert header.count("comment open section") == n_open
    fit = fit_scan(scan)
    assert len(fit.sections) > 60
    assert 250 < fit.sections[-1].z - fit.sections[0].z < 275        # the foot's length
    print(f"\nfit: {len(fit.sections)} sections, median RMS deviation "
          f"{np.median([s.rms_deviation for s in fit.sections]):.3f} mm")
