"""make bench: every stage against its reference, measured in the same run.

The section fit (issue 2) against OCCT's approximate and scipy's splprep(per=1), here;
then Customize (customize_bench.py), the scanner's stripe extraction (scan_bench.py)
and the toolpath against OpenCAMLib (toolpath_bench.py).

Same sections, same run, same machine: cross-sections of the clean parametric sample
foot (no noise, no holes), resampled to 360 points each like a scanner's profile, and the
same sections with 0.05 mm Gaussian noise.  Prints per method: time per section, max
deviation, poles, seam continuity (tangent kink in degrees), then the ratios against
the targets of issue 2.
"""
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from LastWorkbench.core.fit import fit_closed_section  # noqa: E402
from LastWorkbench.core.sections import mesh_sections  # noqa: E402
from LastWorkbench.core.synthetic_foot import FootParameters, make_foot  # noqa: E402
from LastWorkbench.freecad_env import import_freecad  # noqa: E402

TOLERANCE = 0.05
NOISE = 0.05
POINTS = 360
REPEAT = 3


def resample(points, count=POINTS):
    closed = np.vstack([points, points[:1]])
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))]
    t = np.linspace(0, s[-1], count, endpoint=False)
    return np.c_[np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])]


def bench_sections():
    foot = make_foot(FootParameters())
    secs = mesh_sections(foot.vertices, foot.faces, 2.0)
    length = secs[-1].z
    picked = [s for s in secs if 0.08 * length < s.z < 0.97 * length][::8]
    return [resample(s.points) for s in picked]


def dense_distance(points, curve_points):
    from scipy.spatial import cKDTree
    return cKDTree(curve_points).query(points)[0].max()


def kink_deg(d_start, d_end):
    a, b = d_start / np.linalg.norm(d_start), d_end / np.linalg.norm(d_end)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))


def timed(fn):
    best, out = np.inf, None
    for _ in range(REPEAT):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def ours(q, tolerance=TOLERANCE):
    t, r = timed(lambda: fit_closed_section(q, tolerance))
    c = r.curve
    u0, u1 = c.knots[0], c.knots[-1] - 1e-9
    kink = kink_deg(c.evaluate([u1], 1)[0], c.evaluate([u0], 1)[0])
    return t, dense_distance(q, c.sample(20000)), len(c.poles), kink


def occt(q):
    FreeCAD = import_freecad()
    import Part
    pts = [FreeCAD.Vector(x, y, 0) for x, y in q] + [FreeCAD.Vector(q[0, 0], q[0, 1], 0)]

    def run():
        bs = Part.BSplineCurve()
        bs.approximate(Points=pts, DegMin=3, DegMax=3, Tolerance=TOLERANCE,
                       Continuity="C2", ParamType="ChordLength")
        return bs
    t, bs = timed(run)
    a, b = bs.FirstParameter, bs.LastParameter
    dense = np.array([tuple(bs.value(u))[:2] for u in np.linspace(a, b, 20000)])
    kink = kink_deg(np.array(tuple(bs.tangent(b)[0]))[:2], np.array(tuple(bs.tangent(a)[0]))[:2])
    return t, dense_distance(q, dense), bs.NbPoles, kink


def scipy_splprep(q):
    from scipy.interpolate import splev, splprep
    closed = np.vstack([q, q[:1]])
    s = len(q) * (TOLERANCE / 2.5) ** 2        # a smoothing budget that lands near the tolerance

    def run():
        return splprep([closed[:, 0], closed[:, 1]], s=s, per=1, k=3, quiet=1)[0]
    t, tck = timed(run)
    uu = np.linspace(0, 1, 20000)
    dense = np.array(splev(uu, tck)).T
    d0, d1 = np.array(splev(0.0, tck, der=1)), np.array(splev(1.0 - 1e-9, tck, der=1))
    poles = len(tck[0]) - 2 * tck[2] - 1
    return t, dense_distance(q, dense), poles, kink_deg(d1, d0)


def table(label, sections):
    print(f"\n{label}: {len(sections)} sections x {POINTS} points, tolerance {TOLERANCE} mm")
    print(f"{'method':28s} {'ms/section':>10s} {'max dev mm':>10s} {'poles':>6s} {'seam kink deg':>13s}")
    rows = {}
    for name, fn in (("LastWorkbench fit", ours), ("OCCT approximate", occt), ("scipy splprep(per=1)", scipy_splprep)):
        res = np.array([fn(q) for q in sections])
        rows[name] = res
        print(f"{name:28s} {res[:, 0].mean() * 1000:10.2f} {res[:, 1].max():10.4f} "
              f"{res[:, 2].mean():6.1f} {res[:, 3].max():13.3f}")
    return rows


def main():
    clean = bench_sections()
    rng = np.random.default_rng(2009)
    noisy = [q + rng.normal(0, NOISE, q.shape) for q in clean]
    a = table("clean sections", clean)
    b = table(f"sections with {NOISE} mm noise", noisy)
    ours_c, occt_c = a["LastWorkbench fit"], a["OCCT approximate"]
    ours_n, occt_n = b["LastWorkbench fit"], b["OCCT approximate"]
    speed_c = occt_c[:, 0].mean() / ours_c[:, 0].mean()
    speed_n = occt_n[:, 0].mean() / ours_n[:, 0].mean()
    fewer = np.mean(ours_c[:, 2] <= occt_c[:, 2])
    # equal max deviation: ours run at the max deviation OCCT reached on each section
    equal = np.array([ours(q, dev)[2] for q, dev in zip(clean, occt_c[:, 1])])
    fewer_equal = np.mean(equal <= occt_c[:, 2])
    print("\ntargets (issue 2):")
    print(f"  speed vs OCCT, clean: {speed_c:6.1f}x  (target >= 20x)  {'ok' if speed_c >= 20 else 'MISSED'}")
    print(f"  speed vs OCCT, noisy: {speed_n:6.1f}x  (target >= 20x)  {'ok' if speed_n >= 20 else 'MISSED'}")
    print(f"  poles <= OCCT's at the same tolerance: {fewer * 100:.0f}% of clean sections "
          f"(mean {ours_c[:, 2].mean():.1f} vs {occt_c[:, 2].mean():.1f}; max dev {ours_c[:, 1].max():.4f} "
          f"vs {occt_c[:, 1].max():.4f} mm)")
    print(f"  poles <= OCCT's at equal max deviation: {fewer_equal * 100:.0f}% of clean sections "
          f"(mean {equal.mean():.1f} vs {occt_c[:, 2].mean():.1f})  {'ok' if fewer_equal == 1 else 'MISSED'}")
    print(f"  poles on noisy sections: max {ours_n[:, 2].max():.0f} (target < 40; OCCT mean "
          f"{occt_n[:, 2].mean():.0f})  {'ok' if ours_n[:, 2].max() < 40 else 'MISSED'}")
    print(f"  seam: ours {ours_c[:, 3].max():.4f} deg vs OCCT {occt_c[:, 3].max():.2f} deg")


def all_benches():
    main()
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    import customize_bench
    import scan_bench
    import toolpath_bench
    customize_bench.main()
    scan_bench.main()
    toolpath_bench.main([])


if __name__ == "__main__":
    all_benches()
