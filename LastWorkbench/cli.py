"""`lastwb`: the pipeline from the command line (runs without the FreeCAD GUI).

Problems with the input end in one line on stderr, `lastwb: error: WHERE: WHAT`, and
exit status 2; no output file is left behind (every file is written to a temporary
name and renamed when complete).
"""
import argparse
import json
import os
import sys
import time

from LastWorkbench.core.atomic import atomic_open
from LastWorkbench.core.errors import LastWBError

EXIT_BAD_INPUT = 2


class Progress:
    """A one-line progress bar on stderr (quiet when stderr is not a terminal)."""

    def __init__(self, label, stream=sys.stderr):
        self.label, self.stream = label, stream
        self.tty = stream.isatty()
        self.last = 0.0

    def __call__(self, done, total, message=""):
        now = time.monotonic()
        if not self.tty or (done < total and now - self.last < 0.1):
            return
        self.last = now
        width = 30
        fill = int(width * done / max(total, 1))
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total} {message[:40]:40s}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _load_scan(path):
    from LastWorkbench.core.scanio import read_scan
    return read_scan(path)


def cmd_fit(args):
    from LastWorkbench.core.scanfit import fit_scan
    scan = _load_scan(args.scan)
    result = fit_scan(scan, spacing=args.spacing, tolerance=args.tolerance, units=args.units,
                      parametrization=args.param, progress=Progress("fit"))
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    doc = result.to_dict()
    if args.out:
        with atomic_open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
    if args.fcstd:
        from LastWorkbench.document.headless import write_fit_document
        write_fit_document(args.scan, result, args.fcstd, tolerance=args.tolerance,
                           spacing=args.spacing, units=args.units)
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
    """The whole pipeline on the bundled sample foot (grows as stages land)."""
    from LastWorkbench import RESOURCES
    out = args.out
    os.makedirs(out, exist_ok=True)
    sample = os.path.join(RESOURCES, "samples", "foot_right.stl")
    print(f"demo: fitting the bundled sample foot {sample}")
    ns = argparse.Namespace(scan=sample, spacing=2.0, tolerance=0.05, units=None, param="chord",
                            out=os.path.join(out, "curves.json"),
                            fcstd=os.path.join(out, "foot_fit.FCStd"))
    cmd_fit(ns)
    print(f"demo: results in {out}")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="lastwb", description="Foot scan to custom shoe last.")
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fit", help="fit closed NURBS cross-sections to a foot or last scan")
    f.add_argument("scan", help="STL, PLY, OBJ, XYZ/ASC/CSV or PCD file")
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
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if getattr(args, "spacing", None) is not None and not (0.5 <= args.spacing <= 20):
        print(f"lastwb: error: --spacing: {args.spacing} mm is outside 0.5-20 mm", file=sys.stderr)
        return EXIT_BAD_INPUT
    if getattr(args, "tolerance", None) is not None and not (0 < args.tolerance <= 5):
        print(f"lastwb: error: --tolerance: {args.tolerance} mm is outside (0, 5] mm", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return args.func(args)
    except LastWBError as exc:
        print(f"lastwb: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("lastwb: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
