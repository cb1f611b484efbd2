"""`lastwb scan`: scan a foot with the light-section scanner, or with its simulator."""
import sys

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.errors import LastWBError


def cmd_scan(args):
    from LastWorkbench.core.scanning.config import load_config
    from LastWorkbench.scanner.session import run_scan
    if bool(args.simulate) == bool(args.port):
        raise LastWBError("scan", "give either --simulate MESH or --port DEVICE")
    overrides = {}
    if args.spacing is not None:
        if not 0.1 <= args.spacing <= 20:
            raise LastWBError("--spacing", f"{args.spacing} mm is outside 0.1-20 mm")
        overrides["stage"] = {"spacing_mm": args.spacing}
    if args.noise is not None and not 0 <= args.noise <= 50:
        raise LastWBError("--noise", f"{args.noise} grey levels is outside 0-50")
    cfg = load_config(args.config, overrides)
    cams = None
    if args.cameras:
        cams = [c.strip() for c in args.cameras.split(",") if c.strip()]
    if args.simulate:
        from LastWorkbench.core.scanio import read_scan
        from LastWorkbench.core.units import PLAUSIBLE_MM, check_extent_mm
        check_extent_mm(read_scan(args.simulate).points, args.simulate, "a foot", *PLAUSIBLE_MM)
        result = run_scan(cfg, "simulate", mesh_path=args.simulate, calibration=args.calibration,
                          progress=Progress("scan"), noise=args.noise)
    else:
        if not args.calibration:
            raise LastWBError("scan", "--port needs --calibration FILE (make one with lastwb calibrate)")
        result = run_scan(cfg, args.port, cameras=cams, calibration=args.calibration,
                          progress=Progress("scan"))
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    if len(result.points) == 0:
        raise LastWBError("scan", result.error or "no points were scanned")
    result.write_ply(args.out)
    state = "complete" if result.complete else "INCOMPLETE"
    scanned = [s for s in result.sections if len(s.points)]
    n_open = sum(1 for s in scanned if not s.closed)
    print(f"{len(result.sections)} sections, {len(result.points)} points ({state}), "
          f"{len(scanned) - n_open} of {len(scanned)} scanned sections closed; wrote {args.out}")
    return 0 if result.complete else 3


def register(sub):
    s = sub.add_parser("scan", help="scan a foot (light-section scanner or its simulator) to PLY")
    s.add_argument("--simulate", metavar="MESH", help="simulate the scanner on this mesh (STL/PLY/OBJ)")
    s.add_argument("--port", metavar="DEVICE", help="serial device of the stage controller")
    s.add_argument("--cameras", help="camera indices or URLs, comma separated, one per camera "
                                    "(default: config; two per unit: ahead, behind)")
    s.add_argument("--calibration", help="calibration JSON (lastwb calibrate); the simulator "
                                         "calibrates itself when omitted")
    s.add_argument("--config", help="scanner config JSON (default resources/scanners/default.json)")
    s.add_argument("--noise", type=float, help="simulator image noise sigma in grey levels (default 2)")
    s.add_argument("--spacing", type=float, help="section spacing in mm (default: config, 2)")
    s.add_argument("--out", required=True, help="PLY to write (points with section, unit, camera "
                                                "and their section's closed flag)")
    s.set_defaults(func=cmd_scan)
