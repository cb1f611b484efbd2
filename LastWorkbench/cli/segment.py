"""`lastwb segment`: the feature planes of a foot scan (paper 3.2, planes O'..I)."""
import json
import sys

from LastWorkbench.core.errors import LastWBError


def check_segment_args(args):
    if args.toe_allowance is not None and not 0 <= args.toe_allowance <= 80:
        raise LastWBError("--toe-allowance", f"{args.toe_allowance} mm is outside 0-80 mm")


def cmd_segment(args):
    from LastWorkbench.cli.scanfile import read_scan_file
    from LastWorkbench.core.segment import PLANE_NAMES, PLANE_ORDER, segment_scan
    check_segment_args(args)
    seg = segment_scan(read_scan_file(args.scan), toe_allowance=args.toe_allowance, units=args.units)
    for note in seg.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        json.dump({"source": args.scan, **seg.to_dict()}, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    print(f"{args.scan}: {seg.side} foot, foot length {seg.foot_length:.1f} mm")
    print(f"{'plane':5s} {'z mm':>7s} {'% L':>6s}  {'point x, y, z (mm)':26s}  meaning; how found")
    zI = seg.z("I")
    for name in PLANE_ORDER[::-1]:
        if name not in seg.planes:
            continue
        p = seg.planes[name]
        x, y, z = p.point
        print(f"{name:5s} {p.z:7.1f} {100 * (p.z - zI) / seg.foot_length:6.1f}  "
              f"{x:7.1f} {y:7.1f} {z:7.1f}    {PLANE_NAMES[name]}; {p.method}")
    return 0


def register(sub):
    p = sub.add_parser("segment", help="find the feature planes O', A..I of a foot scan")
    p.add_argument("scan", help="STL, PLY, OBJ, XYZ/ASC/CSV or PCD file of a foot "
                                        "(or an FCStd holding it)")
    p.add_argument("--json", action="store_true", help="print JSON (units mm) instead of a table")
    p.add_argument("--toe-allowance", type=float, metavar="MM",
                   help="also report plane O' (the last's toe end) this far in front of the toe tip")
    p.add_argument("--units", choices=["mm", "cm", "m", "in"], help="override the detected scan units")
    p.set_defaults(func=cmd_segment)
