"""End to end on the simulator: rendered images -> virtual Grbl on a pty -> driver ->
stripes -> triangulation -> sections -> PLY -> Fit.  Only the renderer reads the mesh; the
tests read it again to measure the scan against it."""
import numpy as np
import pytest

from LastWorkbench.core.scanio import read_ply_vertex_props, read_scan
from LastWorkbench.scanner.session import run_scan, section_gaps

from .conftest import FOOT
from .meshdist import point_mesh_distance

GAP_BOUND_DEG = 10.0
END_CAP_MM = 20.0


@pytest.fixture(scope="module")
def full_scan(cfg, sim_calibration):
    return run_scan(cfg, mesh_path=FOOT, calibration=sim_calibration)


def _boundary_edges(faces):
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    return u[cnt == 1]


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
    assert len(d) > 100_000


def test_sections_at_the_set_spacing(full_scan, cfg):
    r = full_scan
    h = cfg["stage"]["spacing_mm"]
    stage = np.array([s.stage_mm for s in r.sections])
    assert np.allclose(np.diff(stage), h, atol=1e-3)
    assert len(r.sections) == int(round((cfg["stage"]["end_mm"] - cfg["stage"]["start_mm"]) / h)) + 1
    # from the images: each unit's points of a section lie on its laser sheet; the sheet
    # fitted to them moves by the spacing from one section to the next
    from LastWorkbench.core.scanning.triangulation import plane_from_points
    for k in range(len(cfg["units"])):
        offs = []
        for sec in r.sections:
            p = sec.points[sec.units == k]
            if len(p) > 100:
                n, _, rms = plane_from_points(p)
                n = n * np.sign(n[0])
                offs.append((sec.index, n @ p.mean(axis=0)))
                assert rms < 0.02
        o = np.array(offs)
        step = np.diff(o[:, 1]) / np.diff(o[:, 0])
        assert len(step) > 100 and np.abs(step - h).max() < 0.01
    assert np.array_equal(np.bincount(r.section_ids, minlength=len(r.sections)),
                          [len(s.points) for s in r.sections])


def test_every_closed_section_is_closed(full_scan, foot_mesh):
    """Where the true foot's section is a closed loop (the sample is open at the ankle cut
    and has a hole under the arch), the scanned section has no angular gap over the bound.

    Excluded: the end caps, the last END_CAP_MM at heel and toe, where the surface runs
    nearly parallel to the laser sheet and a light-section scanner cannot close the section
    (their gaps are printed)."""
    V, F = foot_mesh.points, foot_mesh.faces
    be = _boundary_edges(F)
    bx = np.sort(V[be][:, :, 0], axis=1)
    gaps = section_gaps(full_scan)
    checked, caps = [], []
    lo, hi = V[:, 0].min() + END_CAP_MM, V[:, 0].max() - END_CAP_MM
    for s, g in zip(full_scan.sections, gaps):
        if len(s.points) < 50:
            continue
        x0 = np.median(s.points[:, 0])
        if ((bx[:, 0] <= x0 + 1.5) & (bx[:, 1] >= x0 - 1.5)).any():
            continue                         # the true section is open here
        (checked if lo <= x0 <= hi else caps).append((x0, g))
    assert len(checked) >= 40                # most of the forefoot and midfoot
    worst = max(g for _, g in checked)
    print(f"\n{len(checked)} closed sections, largest angular gap {worst:.1f} deg; end caps: "
          + ", ".join(f"x={x:.0f}: {g:.0f} deg" for x, g in caps))
    assert worst <= GAP_BOUND_DEG, [c for c in checked if c[1] > GAP_BOUND_DEG]


def test_ply_keeps_sections_and_feeds_fit(full_scan, tmp_path):
    from LastWorkbench.core.scanfit import fit_scan
    p = tmp_path / "scan.ply"
    full_scan.write_ply(p)
    scan = read_scan(p)
    assert np.allclose(scan.points, full_scan.points)
    props = read_ply_vertex_props(p)
    assert np.array_equal(props["section"], full_scan.section_ids)
    assert np.array_equal(props["unit"], full_scan.unit_ids)
    fit = fit_scan(scan)
    assert len(fit.sections) > 60
    assert 250 < fit.sections[-1].z - fit.sections[0].z < 275        # the foot's length
    print(f"\nfit: {len(fit.sections)} sections, median RMS deviation "
          f"{np.median([s.rms_deviation for s in fit.sections]):.3f} mm")
