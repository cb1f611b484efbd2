"""`lastwb batch`: a folder of foot scans through customize (and toolpath), on Dask.

The work is in LastWorkbench/batch.py (why a subprocess per job: its docstring).  Exit
status 0 when every scan is done (now or before), 1 when some failed (their rows in
summary.csv say why), 2 when the batch itself cannot start.
"""
import sys

from LastWorkbench.cli.main import Progress


def cmd_batch(args):
    from LastWorkbench.batch import FAILED, run_batch
    toolpath = None
    if args.toolpath:
        toolpath = {"tool_diameter": args.tool_diameter, "scallop": args.scallop, "post": args.post}

    def log(row):
        err = f": {row['error']}" if row.get("error") else ""
        t = row.get("time_job_s")
        took = f" ({t:.1f} s)" if isinstance(t, (int, float)) and row["status"] != "skipped" else ""
        print(f"{row['status']:8s} {row['file']}{took}{err}", flush=True)

    rows, summary = run_batch(args.scans_dir, args.out, args.shoe_type, scheduler=args.scheduler,
                              workers=args.workers, toolpath=toolpath, last_db=args.last_db,
                              allowances=args.allowances, timeout=args.timeout,
                              progress=Progress("batch"), log=log)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    print(f"{len(rows)} scans: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
          + f"; wrote {summary}")
    bad = sum(n for s, n in counts.items() if s in FAILED)
    if bad:
        print(f"lastwb: batch: {bad} of {len(rows)} scans failed (see {summary})", file=sys.stderr)
    return 1 if bad else 0


def register(sub):
    p = sub.add_parser("batch", help="customize every scan in a folder (Dask; resumable)")
    p.add_argument("scans_dir", metavar="SCANS_DIR", help="folder of foot scans (STL, PLY, OBJ...)")
    p.add_argument("--shoe-type", required=True, help="shoe type for every scan (as customize)")
    p.add_argument("--out", required=True, help="output folder: one sub-folder per scan "
                                                "(customize's files) and summary.csv")
    p.add_argument("--last-db", help="last database folder (as customize)")
    p.add_argument("--allowances", help="JSON of rule overrides for every scan (as customize)")
    p.add_argument("--toolpath", action="store_true",
                   help="also run `lastwb toolpath` on each last: OUT/<scan>/last.ngc")
    p.add_argument("--tool-diameter", type=float, default=6.0, help="toolpath: ball end mill mm (6)")
    p.add_argument("--scallop", type=float, default=0.02, help="toolpath: scallop height mm (0.02)")
    p.add_argument("--post", default="linuxcnc", help="toolpath: post processor (linuxcnc)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler (default: a local cluster on this machine)")
    p.add_argument("--workers", type=int, help="local cluster: worker processes "
                                               "(default: the number of cores)")
    p.add_argument("--timeout", type=float, default=900.0,
                   help="seconds after which a job is killed (default 900)")
    p.set_defaults(func=cmd_batch)
