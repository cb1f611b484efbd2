"""Toolpath bench: our radial drop-cutter against OpenCAMLib's BatchDropCutter on the same
cutter-location grid of a real last (issue 6: >= 20x faster, within 0.005 mm).

The last: the bundled standard last resources/lastdb/running/265M.json, every section
sampled at 360 points (about 66k triangles).  Grid: angles every 1.25 deg, z every 0.5 mm
(the figure of FIELD.md).  OpenCAMLib drops only along -Z, so it gets the mesh rotated to
each angle and a fresh STLSurf each time (what a rotary job with it costs).  Both run
the whole grid (about 4.5 min for OpenCAMLib on 2 cores); `--ocl-every N` runs
OpenCAMLib on every N-th angle only and extrapolates its full-grid time per angle.
"""
import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from LastWorkbench.core.toolpath.droptool import DropCutter, axis_from_mesh  # noqa: E402
from tests.core.toolpath_meshes import standard_last_mesh  # noqa: E402

R = 3.0


def ocl_grid(v, f, axis, angles, zs):
    from opencamlib import ocl
    vv = v - [axis[0], axis[1], 0.0]
    out = np.zeros((len(angles), len(zs)))
    for i, a in enumerate(np.radians(angles)):
        s, c = np.sin(a), np.cos(a)
        P = np.c_[vv[:, 0] * c - vv[:, 1] * s, vv[:, 2], vv[:, 0] * s + vv[:, 1] * c]
        surf = ocl.STLSurf()
        for tri in f:
            surf.addTriangle(ocl.Triangle(*[ocl.Point(*P[k]) for k in tri]))
        bdc = ocl.BatchDropCutter()
        bdc.setSTL(surf)
        bdc.setCutter(ocl.BallCutter(2 * R, 20.0))
        for z in zs:
            bdc.appendPoint(ocl.CLPoint(0.0, float(z), -1e3))
        bdc.run()
        out[i] = [p.z for p in bdc.getCLPoints()]
    return out


def clocked(fn):
    """(result, wall seconds, CPU seconds of this process: OpenCAMLib's OpenMP threads
    included)."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ocl-every", type=int, default=1)
    ap.add_argument("--n-angles", type=int, default=360)
    a = ap.parse_args(argv)
    v, f = standard_last_mesh(n_angles=a.n_angles, every=1)
    angles = np.arange(0.0, 360.0, 1.25) + 0.1
    zs = np.arange(v[:, 2].min() - 2.75, v[:, 2].max() + 2.75, 0.5)
    sub = angles[::a.ocl_every]
    n_full, n_sub = len(angles) * len(zs), len(sub) * len(zs)
    print(f"toolpath bench: last mesh {len(f)} triangles, grid {len(angles)} angles x {len(zs)} z "
          f"= {n_full} cutter locations, ball {2 * R:g} mm")
    # warm both up (first-touch allocation, OpenMP thread start) on one angle, untimed
    DropCutter(v, f, R).tip_radius(sub[:1, None], zs[None, :])
    ocl_grid(v, f, axis_from_mesh(v, f), sub[:1], zs)
    dc, w_build, c_build = clocked(lambda: DropCutter(v, f, R))
    _, w_full, c_full = clocked(lambda: dc.tip_radius(angles[:, None], zs[None, :], floor=-1e3))
    w_full, c_full = w_full + w_build, c_full + c_build
    # side by side on the same subgrid, each from scratch: our binning against
    # OpenCAMLib's STLSurf + kd-tree per angle
    ours_sub, w_sub, c_sub = clocked(lambda: DropCutter(v, f, R).tip_radius(sub[:, None], zs[None, :], floor=-1e3))
    ref, w_ocl, c_ocl = clocked(lambda: ocl_grid(v, f, dc.axis, sub, zs))
    hit = ref > -999
    dev = float(np.abs(ours_sub - ref)[hit].max())
    print(f"  ours, full grid:        {w_full:8.2f} s wall {c_full:8.2f} s CPU  ({n_full / w_full:7.0f} CL/s, "
          f"binning {w_build:.2f} s once)")
    print(f"  ours, {len(sub)} angles:        {w_sub:8.2f} s wall {c_sub:8.2f} s CPU  ({n_sub / w_sub:7.0f} CL/s, "
          f"binning included)")
    print(f"  OpenCAMLib, {len(sub)} angles:  {w_ocl:8.2f} s wall {c_ocl:8.2f} s CPU  ({n_sub / w_ocl:7.0f} CL/s)")
    side = w_ocl / w_sub
    if a.ocl_every == 1:
        print(f"  speed ratio, full grid ({n_full} CLs, both measured from scratch): {side:6.1f}x wall, "
              f"{c_ocl / c_sub:6.1f}x CPU  (target >= 20x)  {'ok' if side >= 20 else 'MISSED'}")
        ratio = side
    else:
        print(f"  speed ratio side by side, {len(sub)} angles ({n_sub} CLs, both from scratch): {side:6.1f}x "
              f"wall, {c_ocl / c_sub:6.1f}x CPU")
        # OpenCAMLib's cost is per angle (a new STLSurf and kd-tree each), so its
        # full-grid time is its per-angle time times the angles; ours bins once
        w_ocl_full = w_ocl * len(angles) / len(sub)
        ratio = w_ocl_full / w_full
        print(f"  speed ratio, full grid ({n_full} CLs, OpenCAMLib extrapolated: its per-angle time x "
              f"{len(angles)}, {w_ocl_full:.0f} s): {ratio:6.1f}x wall, "
              f"{c_ocl * len(angles) / len(sub) / c_full:6.1f}x CPU  (target >= 20x)  "
              f"{'ok' if ratio >= 20 else 'MISSED'}")
    print(f"  max |ours - OpenCAMLib|: {dev:.2e} mm over {int(hit.sum())} CLs (target <= 0.005)  "
          f"{'ok' if dev <= 0.005 else 'MISSED'}")
    return ratio, side, dev


if __name__ == "__main__":
    main()
