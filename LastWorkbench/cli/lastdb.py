"""`lastwb lastdb build | list | select`: the standard last database."""
import json
import os
import time

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.errors import LastWBError


def cmd_build(args):
    from LastWorkbench.core import lastdb
    if not 1.0 <= args.spacing <= 10.0:
        raise LastWBError("--spacing", f"{args.spacing} mm is outside 1-10 mm")
    if not 0 < args.tolerance <= 1.0:
        raise LastWBError("--tolerance", f"{args.tolerance} mm is outside (0, 1] mm")
    lengths = None
    if args.lengths:
        try:
            lengths = [int(v) for v in args.lengths.split(",")]
        except ValueError:
            raise LastWBError("--lengths", f"{args.lengths!r}: expected comma-separated foot lengths in mm")
    widths = args.widths.split(",") if args.widths else None
    out = args.out or lastdb.default_db_dir()
    t0 = time.monotonic()
    summary = lastdb.build_database(out, shoe_types=args.shoe_type or None, lengths=lengths, widths=widths,
                                    spacing=args.spacing, tolerance=args.tolerance, jobs=args.jobs,
                                    progress=Progress("lastdb"))
    for name, n in summary["types"].items():
        print(f"{name}: {n} lasts in {os.path.join(out, name)}")
    print(f"{summary['lasts']} lasts, {summary['bytes'] / 1e6:.1f} MB written in "
          f"{time.monotonic() - t0:.0f} s")
    return 0


def cmd_list(args):
    from LastWorkbench.core import lastdb
    db = lastdb.load_database(args.db)
    if not db.entries:
        print(f"no lasts in {db.root}")
        return 0
    for t in db.types():
        es = db.of_type(t)
        sizes = sorted({float(e.metadata["size"]) for e in es})
        widths = sorted({str(e.metadata.get("width")) for e in es})
        scanned = sum(e.kind == "scanned" for e in es)
        size_mb = sum(os.path.getsize(e.path) for e in es) / 1e6
        extra = f", {scanned} scanned" if scanned else ""
        print(f"{t}: {len(es)} lasts, sizes {sizes[0]:g}-{sizes[-1]:g} mm, widths "
              f"{' '.join(widths)}{extra}, {size_mb:.1f} MB")
    return 0


def cmd_select(args):
    from LastWorkbench.core import lastdb
    foot = {"foot_length": args.foot_length, "ball_girth": args.ball_girth}
    if args.ball_width is not None:
        foot["ball_width"] = args.ball_width
    sel = lastdb.select_last(foot, args.shoe_type, args.db)
    md = sel.last.metadata
    keys = ("shoe_type", "size_system", "size", "width", "side", "stick_length", "last_bottom_length",
            "ball_girth", "waist_girth", "instep_girth", "long_heel_girth", "short_heel_girth",
            "ball_width", "heel_width", "heel_height", "toe_spring", "cone_height")
    if args.json:
        print(json.dumps({"file": sel.entry.path, "reasons": sel.reasons,
                          "metadata": {k: md.get(k) for k in keys}, "candidates": sel.candidates},
                         indent=1))
        return 0
    print(f"{md['shoe_type']} {md['size']}{md.get('width') or ''}: {sel.entry.path}")
    for r in sel.reasons:
        print(f"  {r}")
    print("  last: " + ", ".join(f"{k.replace('_', ' ')} {md[k]:.1f}" for k in keys[5:] if k in md))
    return 0


def register(sub):
    p = sub.add_parser("lastdb", help="the standard last database: build, list, select")
    s = p.add_subparsers(dest="lastdb_command", required=True)
    b = s.add_parser("build", help="build the graded standard lasts (default into resources/lastdb)")
    b.add_argument("--out", help="database folder (default: the bundled resources/lastdb)")
    b.add_argument("--shoe-type", action="append", help="only this shoe type (repeatable; default all)")
    b.add_argument("--lengths", help="foot lengths in mm, comma-separated (default: the grading's 220-300 by 5)")
    b.add_argument("--widths", help="width fittings, comma-separated (default: the grading's N,M,W)")
    b.add_argument("--spacing", type=float, default=3.0, help="section spacing in mm (default 3)")
    b.add_argument("--tolerance", type=float, default=0.05, help="section fit tolerance in mm (default 0.05)")
    b.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel processes (default: all CPUs)")
    b.set_defaults(func=cmd_build)
    ls = s.add_parser("list", help="list the lasts in a database")
    ls.add_argument("--db", help="database folder (default: the bundled resources/lastdb)")
    ls.set_defaults(func=cmd_list)
    sel = s.add_parser("select", help="pick the standard last for a foot")
    sel.add_argument("--shoe-type", required=True, help="shoe type name, e.g. running")
    sel.add_argument("--foot-length", type=float, required=True, help="foot length in mm")
    sel.add_argument("--ball-girth", type=float, required=True, help="foot ball girth in mm")
    sel.add_argument("--ball-width", type=float, help="foot ball width in mm")
    sel.add_argument("--db", help="database folder (default: the bundled resources/lastdb)")
    sel.add_argument("--json", action="store_true", help="print the selection as JSON")
    sel.set_defaults(func=cmd_select)
