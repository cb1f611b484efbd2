"""Stripe extraction speed on one core: frames per second at 640x480 (issue 5 target >= 100).

Frames are rendered once by the simulator (the sample foot at the heel cap, mid-foot,
forefoot and toe cap, every camera under its unit's laser), then laser_difference + extract
run on them in a loop, for both estimators.
"""
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from LastWorkbench.core.scanio import read_scan  # noqa: E402
from LastWorkbench.core.scanning.config import load_config  # noqa: E402
from LastWorkbench.core.scanning.render import MeshScene, VirtualScene  # noqa: E402
from LastWorkbench.core.scanning.stripe import StripeParams, extract, laser_difference  # noqa: E402

TARGET_FPS = 100.0


def main():
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import cv2
        cv2.setNumThreads(1)
    except ImportError:
        pass
    cfg = load_config()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    mesh = read_scan(os.path.join(root, "resources", "samples", "foot_right.stl"))
    scene = VirtualScene(cfg, MeshScene(mesh.points, mesh.faces))
    for c in scene.hw.cameras:          # the ray maps are built once per camera, not per frame
        c.camera.ray_map()
    t = time.perf_counter()
    # heel cap (wide, dim grazing stripes), mid-foot, forefoot, toe cap; every camera
    frames = [(scene.frame(k, s, [c["unit"]]), scene.frame(k, s, [])) for s in (10.0, 60.0, 160.0, 262.0)
              for k, c in enumerate(cfg["cameras"])]
    render_s = (time.perf_counter() - t) / len(frames)
    h, w = frames[0][0].shape[:2]
    print(f"scan bench: {len(frames)} rendered frame pairs {w}x{h}, render {1000 * render_s:.1f} ms/pair")
    for method in ("centroid", "steger"):
        p = StripeParams.from_config({**cfg["stripe"], "method": method})
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < 2.0:
            for on, off in frames:
                extract(laser_difference(on, off), on, p)
                n += 1
        fps = n / (time.perf_counter() - t0)
        ok = "meets" if fps >= TARGET_FPS else "MISSES"
        print(f"stripe extraction ({method}): {fps:.0f} frames/s on one core "
              f"({ok} the {TARGET_FPS:.0f} fps target)")


if __name__ == "__main__":
    main()
