"""`lastwb measure`: foot or last measurements (ISO 19409 vocabulary), a table or JSON."""
import json
import sys

from LastWorkbench.core.errors import LastWBError

# report order: lengths, ball, girths heel-ward, heights
ORDER = ("foot_length", "stick_length", "last_bottom_length", "ball_girth", "ball_width",
         "ball_width_oblique", "waist_girth", "instep_girth", "long_heel_girth",
         "short_heel_girth", "heel_width", "instep_height", "toe_height", "toe_spring",
         "heel_height")


def _measure(args):
    from LastWorkbench.core.measure import measure_foot, measure_last
    from LastWorkbench.cli.scanfile import read_scan_file
    scan = read_scan_file(args.scan)
    if not scan.is_mesh:
        raise LastWBError(args.scan, "measurements need a triangle mesh (girths are cut from its "
                                     "faces); this is a point cloud")
    if args.last:
        # a last is read in the canonical frame the last database writes (+Y up, +Z heel to toe)
        from LastWorkbench.core.units import detect_units
        factor, _, note = detect_units(scan.points, scan.source, args.units)
        known = {k: v for k, v in (("foot_length", args.foot_length), ("side", args.side))
                 if v is not None}
        m = measure_last(scan.points * factor, scan.faces, **known)
        m.notes.insert(0, note)
        return m, None
    if args.foot_length is not None or args.side is not None:
        raise LastWBError("--foot-length/--side", "only for a last (--last); a foot's are measured")
    from LastWorkbench.core.segment import segment_scan
    seg = segment_scan(scan, units=args.units)
    m = measure_foot(seg.vertices, seg.faces, seg, where=args.scan)
    m.notes[:0] = seg.notes
    return m, seg


def cmd_measure(args):
    from LastWorkbench.core.measure import DEFINITIONS
    m, seg = _measure(args)
    for note in m.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        doc = {"source": args.scan, **m.to_dict()}
        if seg is not None:
            doc["side"] = seg.side
            doc["frame"] = {"scan_to_canonical": seg.frame_matrix.tolist()}
        json.dump(doc, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    what = f"{seg.side} foot" if seg is not None else "last"
    print(f"{args.scan}: {what} (mm)")
    for name in ORDER:
        if name in m:
            print(f"  {name.replace('_', ' '):20s} {m[name]:8.1f}   {DEFINITIONS[name]}")
    return 0


def register(sub):
    p = sub.add_parser("measure", help="measure a foot scan or a last (girths, widths, lengths)")
    p.add_argument("scan", help="STL, PLY or OBJ mesh (or an FCStd holding it) of a foot "
                                        "(any pose) or of a last (--last)")
    p.add_argument("--json", action="store_true", help="print JSON (units mm, girth planes) "
                                                       "instead of a table")
    p.add_argument("--last", action="store_true",
                   help="the mesh is a last in the canonical frame (+Y up, +Z heel to toe, "
                        "ground y = 0 under the ball tread), as the last database writes it")
    p.add_argument("--foot-length", type=float, metavar="MM",
                   help="last only: the foot length it is made for (places the measuring planes)")
    p.add_argument("--side", choices=["right", "left"], help="last only: right or left last")
    p.add_argument("--units", choices=["mm", "cm", "m", "in"], help="override the detected units")
    p.set_defaults(func=cmd_measure)
