"""`lastwb fit` and `lastwb demo`."""
import argparse
import json
import os
import sys

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.atomic import atomic_open
from LastWorkbench.core.errors import LastWBError


def _load_scan(path):
    from LastWorkbench.cli.scanfile import read_scan_file
    return read_scan_file(path)


def check_output_file(path):
    """Before any work: an output file that could not be written is refused now, not
    after a minute of fitting."""
    if os.path.isdir(path):
        raise LastWBError(path, "is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise LastWBError(path, f"the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise LastWBError(path, f"cannot write in the folder {folder}")


def check_fit_args(args):
    if not 0.5 <= args.spacing <= 20:
        raise LastWBError("--spacing", f"{args.spacing} mm is outside 0.5-20 mm")
    if not 0 < args.tolerance <= 5:
        raise LastWBError("--tolerance", f"{args.tolerance} mm is outside (0, 5] mm")


def cmd_fit(args):
    from LastWorkbench.core.scanfit import fit_scan
    check_fit_args(args)
    if args.fcstd and str(args.scan).lower().endswith(".fcstd"):
        raise LastWBError("--fcstd", "the scan is a FreeCAD document already; add the Fit to it "
                                     "in FreeCAD, or give the scan file")
    for out in (args.out, args.fcstd):
        if out:
            check_output_file(out)
    scan = _load_scan(args.scan)
    result = fit_scan(scan, spacing=args.spacing, tolerance=args.tolerance, units=args.units,
                      parametrization=args.param, progress=Progress("fit"))
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    doc = result.to_dict()
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except ValueError:
        raise LastWBError(args.scan, "the fit produced NaN or Inf values (a degenerate or "
                                     "self-intersecting section?); nothing written") from None
    written = []
    try:                    # both outputs or neither
        if args.out:
            with atomic_open(args.out, "w") as fh:
                fh.write(text)
            written.append(args.out)
        if args.fcstd:
            from LastWorkbench.document.headless import write_fit_document
            write_fit_document(args.scan, result, args.fcstd, tolerance=args.tolerance,
                               spacing=args.spacing, units=args.units)
    except BaseException as exc:
        for path in written:
            os.remove(path)
        if isinstance(exc, OSError):        # disk full, permissions changed meanwhile
            raise LastWBError(exc.filename or args.out, f"cannot write ({exc.strerror or exc})") from None
        raise
    secs = result.sections
    print(f"{len(secs)} sections from z={secs[0].z:.1f} to {secs[-1].z:.1f} mm; "
          f"poles {min(len(s.curve.poles) for s in secs)}-{max(len(s.curve.poles) for s in secs)}; "
          f"max deviation {max(s.max_deviation for s in secs):.3f} mm; "
          f"fit {result.timings_s['fit'] * 1000 / len(secs):.2f} ms/section")
    for path in (args.out, args.fcstd):
        if path:
            print(f"wrote {path}")
    return 0


def cmd_demo(args):
    """The whole pipeline on the bundled sample foot: a simulated scan of it, the fit of
    that scan's sections, the custom running last (segment, measure, standard last,
    4.1-4.3, solid, STEP) and its milling program with the stock-removal check.  The
    toolpath uses a demo-sized cut (10 mm ball, 0.1 mm scallop): on the sample's last
    343k cutter locations, half those of a 6 mm / 0.02 mm finish."""
    import time
    from LastWorkbench import RESOURCES
    out = args.out
    os.makedirs(out, exist_ok=True)
    sample = os.path.join(RESOURCES, "samples", "foot_right.stl")
    t0 = time.monotonic()

    def stage(text):
        print(f"demo [{time.monotonic() - t0:5.0f} s]: {text}", flush=True)

    from LastWorkbench.cli.main import build_parser
    parser = build_parser()

    def run(*argv):
        ns = parser.parse_args([str(x) for x in argv])
        rc = ns.func(ns)
        if rc:
            from LastWorkbench.core.errors import LastWBError
            raise LastWBError("demo", f"the {argv[0]} stage stopped (exit status {rc})")

    scan = os.path.join(out, "scan.ply")
    stage(f"scanning the bundled sample foot on the simulated light-section scanner ({sample})")
    run("scan", "--simulate", sample, "--out", scan)
    stage("fitting closed NURBS cross-sections to the scan")
    run("fit", scan, "--out", os.path.join(out, "curves.json"),
        "--fcstd", os.path.join(out, "foot_fit.FCStd"))
    stage("customizing a running last for the foot (girths are cut from the foot's mesh)")
    run("customize", "--foot", sample, "--shoe-type", "running", "--out", out)
    stage("milling program for the last (roughing, helical finish, stock-removal check)")
    run("toolpath", "--last", os.path.join(out, "last.step"), "--tool-diameter", 10,
        "--scallop", 0.1, "--post", "linuxcnc", "--out", os.path.join(out, "last.ngc"))
    stage(f"results in {out}: scan.ply, curves.json, foot_fit.FCStd, last.step, last.FCStd, "
          f"report.json, report.png, last.ngc, last.json, last_map.png")
    return 0


def register(sub):
    f = sub.add_parser("fit", help="fit closed NURBS cross-sections to a foot or last scan")
    f.add_argument("scan", help="STL, PLY, OBJ, XYZ/ASC/CSV or PCD file, or an FCStd holding a mesh")
    f.add_argument("--tolerance", type=float, default=0.05, help="max deviation in mm (default 0.05)")
    f.add_argument("--spacing", type=float, default=2.0, help="section spacing in mm (default 2, min 0.5)")
    f.add_argument("--units", choices=["mm", "cm", "m", "in"], help="override the detected scan units")
    f.add_argument("--param", choices=["chord", "centripetal"], default="chord", help="parametrisation")
    f.add_argument("--out", help="curves JSON to write")
    f.add_argument("--fcstd", help="also write a FreeCAD document with the curves")
    f.set_defaults(func=cmd_fit)
    d = sub.add_parser("demo", help="run the pipeline on the bundled sample foot")
    d.add_argument("--out", default="build/demo")
    d.set_defaults(func=cmd_demo)
