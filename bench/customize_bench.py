"""make bench, Customize: fitted foot sections to custom solid plus STEP (issue 4: < 3 s).

Per sample foot: the stages after the fit (segmentation and measures, the standard last,
4.1 + 4.2 rounds, 4.3 skin, clearance), then the solid and its STEP file in FreeCAD, each
timed in this run.  The same-run reference is FreeCAD's own loft (Part.makeLoft, ruled
off, solid on) through the same custom sections: what a user would do without 4.3.
Wall time and process CPU time are both printed: on a shared machine the CPU time is the
steadier of the two.
"""
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from LastWorkbench.freecad_env import import_freecad  # noqa: E402

SAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "resources", "samples")
FEET = ("foot_right.stl", "foot_hallux_valgus_left.ply")
TARGET_S = 3.0


def bench_foot(path):
    FreeCAD = import_freecad()  # noqa: F841
    import Part
    from LastWorkbench.core import scanfit
    from LastWorkbench.core.customize import customize
    from LastWorkbench.core.scanio import read_scan
    from LastWorkbench.document.convert import curve_to_part
    from LastWorkbench.document.last_solid import export_step, solid_from_net

    scan = read_scan(path)
    fit = scanfit.fit_scan(scan)                 # issue 4 counts from the fitted sections
    real_fit = scanfit.fit_scan
    scanfit.fit_scan = lambda *a, **k: fit
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        result = customize(scan, "running")
        w1, c1 = time.perf_counter(), time.process_time()
    finally:
        scanfit.fit_scan = real_fit
    solid = solid_from_net(result.net)
    w2 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        export_step(solid, os.path.join(tmp, "last.step"))
    w3, c3 = time.perf_counter(), time.process_time()
    stages = {k: v for k, v in result.report["timings_s"].items() if k != "fit"}
    stages.update({"solid": w2 - w1, "step": w3 - w2})
    # the reference: OCCT's loft through the same sections
    wires = [Part.Wire([Part.Edge(curve_to_part(s))]) for s in result.modified_sections]
    r0 = time.perf_counter()
    try:
        loft_valid = Part.makeLoft(wires, True, False).isValid()
    except Part.OCCError as exc:
        loft_valid = f"failed: {' '.join(str(exc).split())}"
    r1 = time.perf_counter()
    err = {k: abs(result.report["last"][k] - result.report["targets"][k]) for k in result.report["targets"]}
    return {"stages": stages, "wall": w3 - w0, "cpu": c3 - c0, "loft": r1 - r0,
            "loft_valid": loft_valid, "worst": max(err.items(), key=lambda kv: kv[1]),
            "rounds": result.report["timings_detail_s"]["rounds"]}


def main():
    print("\nCustomize (issue 4): fitted foot sections -> custom solid + STEP, running shoe")
    for name in FEET:
        r = bench_foot(os.path.join(SAMPLES, name))
        st = "  ".join(f"{k} {v:.2f}" for k, v in r["stages"].items())
        print(f"  {name}: {st}")
        print(f"    total wall {r['wall']:.2f} s, cpu {r['cpu']:.2f} s  (target < {TARGET_S:.0f} s: "
              f"{'ok' if r['wall'] < TARGET_S else 'MISSED'}; {r['rounds']} rounds; worst target "
              f"miss {r['worst'][0]} {r['worst'][1]:.2f} mm)")
        print(f"    reference, Part.makeLoft through the same sections: {r['loft']:.2f} s "
              f"(valid: {r['loft_valid']}); loft time / ours = {r['loft'] / max(r['wall'], 1e-9):.1f}")


if __name__ == "__main__":
    main()
