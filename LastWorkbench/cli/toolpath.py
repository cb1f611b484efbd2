"""`lastwb toolpath`: a last (STEP, or an STL/OBJ/PLY mesh) to a rotary milling program.

Writes OUT (G-code for the chosen post), OUT with .json (tool, stepover, cutter
locations, max gouge, max scallop, cycle time) and OUT with _map.png (material left
after the simulated cut).  Every parameter is checked before any work is done, so bad
input leaves no file behind.
"""
import json
import os

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.atomic import atomic_open, atomic_path
from LastWorkbench.core.errors import InputError

MESH_EXT = (".stl", ".obj", ".ply")
SHAPE_EXT = (".step", ".stp", ".iges", ".igs", ".brep")


def _check(args):
    if not os.path.isfile(args.last):
        raise InputError(args.last, "no such file")
    ext = os.path.splitext(args.last)[1].lower()
    if ext not in MESH_EXT + SHAPE_EXT:
        raise InputError(args.last, f"unsupported last file {ext or '(no extension)'} "
                                    f"(STEP, IGES, BREP or an STL/OBJ/PLY mesh)")
    if not (args.tool_diameter > 0):
        raise InputError("--tool-diameter", f"must be > 0 mm (got {args.tool_diameter:g})")
    if not (args.scallop > 0):
        raise InputError("--scallop", f"must be > 0 mm (got {args.scallop:g})")
    if args.scallop >= args.tool_diameter / 2:
        raise InputError("--scallop", f"{args.scallop:g} mm is not below the ball radius")
    if not (args.sim_angles >= 1):
        raise InputError("--sim-angles", f"must be >= 1 (got {args.sim_angles})")
    if not (args.sim_dz > 0):
        raise InputError("--sim-dz", f"must be > 0 mm (got {args.sim_dz:g})")
    if args.jobs is None:
        from LastWorkbench.core.toolpath.parallel import default_workers
        args.jobs = default_workers()
    if not (args.jobs >= 1):
        raise InputError("--jobs", f"must be >= 1 (got {args.jobs})")
    if not (args.mesh_tolerance > 0):
        raise InputError("--mesh-tolerance", f"must be > 0 mm (got {args.mesh_tolerance:g})")
    from LastWorkbench.core.toolpath.post import load_machine
    machine = load_machine(args.machine or args.post)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        raise InputError(args.out, "the output folder does not exist")
    return ext, machine


def read_last_mesh(path, ext, tolerance, info=None):
    """(vertices, faces, surface) in mm, canonical frame; `surface` is the last's
    B-spline when the STEP holds one (else None: a mesh file, another solid); `info` (a
    dict) gets the mesher and the largest facet deviation it guarantees
    (document.toolpath_feature.shape_mesh_surface)."""
    info = {} if info is None else info
    if ext in MESH_EXT:
        from LastWorkbench.core.scanio import read_scan
        m = read_scan(path, min_points=4, one_body=False)
        if m.faces is None or not len(m.faces):
            raise InputError(path, "a last mesh needs triangles, this file has points only")
        info.update(mesher="the file's own triangles", cutter_locations="on the mesh")
        return m.points, m.faces, None
    from LastWorkbench.freecad_env import import_freecad
    try:
        import_freecad()
    except ImportError as exc:
        raise InputError(path, f"reading STEP needs FreeCAD ({exc}); or give an STL mesh")
    from LastWorkbench.document.toolpath_feature import read_shape, shape_mesh_surface
    return shape_mesh_surface(read_shape(path), tolerance, info)


def run(vertices, faces, args, machine, progress=None, surface=None):
    from LastWorkbench.core.toolpath.post import gcode
    from LastWorkbench.core.toolpath.stock import simulate
    from LastWorkbench.core.toolpath.strategy import plan
    tp = plan(vertices, faces, args.tool_diameter, args.scallop, machine,
              roughing=not args.no_roughing, progress=progress, surface=surface,
              mesh_tolerance=args.mesh_tolerance, workers=args.jobs)
    text = gcode(tp, machine)
    return tp, text, simulate


def cmd_toolpath(args):
    ext, machine = _check(args)
    progress = Progress("toolpath")
    progress(0, 4, "reading the last")
    mesh_info = {}
    v, f, surface = read_last_mesh(args.last, ext, args.mesh_tolerance, mesh_info)
    from LastWorkbench.core.units import check_extent_mm
    # wide bounds: children's lasts, and the small test parts a shop mills first
    check_extent_mm(v, args.last, "a millable part", lo=20.0, hi=1000.0)
    tp, text, simulate = run(v, f, args, machine, progress, surface)
    progress(2, 4, "simulating the cut")
    base = os.path.splitext(args.out)[0]
    png = base + "_map.png"
    with atomic_path(png) as tmp:
        sim, _, _ = simulate(tp, machine, n_theta=args.sim_angles, dz=args.sim_dz, map_png=tmp)
    report = summary(tp, machine, sim, args, len(f))
    report["mesh"].update(mesh_info)
    with atomic_open(args.out, "w", encoding="ascii") as fh:
        fh.write(text)
    js = base + ".json"
    with atomic_open(js, "w", encoding="utf-8") as fh:
        json.dump(report, fh, indent=1)
        fh.write("\n")
    progress(4, 4, "done")
    for p in (args.out, js, png):
        print(f"wrote {p}")
    print(f"{machine['name']}: {report['n_cutter_locations']} cutter locations, stepover "
          f"{report['stepover_mm']['min']:.3f}..{report['stepover_mm']['max']:.3f} mm, "
          f"max gouge {sim['max_gouge_mm']:.4f} mm, max scallop {sim['max_scallop_mm']:.4f} mm "
          f"(target {args.scallop:g}), cycle time {sim['cycle_time_s'] / 60:.1f} min")
    return 0


def summary(tp, machine, sim, args, n_triangles):
    from LastWorkbench.core.toolpath.post import count_moves  # noqa: F401
    return {
        "source": os.path.abspath(args.last),
        "machine": machine["name"], "post": machine["post"],
        "tool": {"type": "ball", "diameter_mm": tp.tool.diameter, "number": machine.get("tool_number", 1)},
        "scallop_target_mm": args.scallop,
        "stepover_mm": tp.stepover,
        "n_cutter_locations": tp.n_cutter_locations,
        "passes": {"roughing": sum(p.op == "rough" for p in tp.passes),
                   "finishing": sum(p.op == "finish" for p in tp.passes)},
        "max_gouge_mm": sim["max_gouge_mm"],
        "max_scallop_mm": sim["max_scallop_mm"],
        "p99_scallop_mm": sim["p99_scallop_mm"],
        "scallop_worst_at_theta_z": sim["scallop_worst_at"],
        "cycle_time_s": sim["cycle_time_s"],
        "gouge": {"on_meridians_mm": sim["max_gouge_on_meridians_mm"],
                  "along_the_path_mm": sim["max_gouge_on_path_mm"],
                  "worst_at_a_z_R": sim["gouge_path_worst_at"],
                  "meridian_worst_at_theta_z": sim["gouge_meridian_worst_at"]},
        "machined_fraction": sim["machined_fraction"],
        "not_machined": sim["not_machined"],
        "left_by_design": left_by_design(machine, sim),
        "simulation": sim["sim_grid"],
        "mesh": {"triangles": n_triangles, "tolerance_mm": args.mesh_tolerance},
        "limits": tp.limits,
        "safe_radius_mm": tp.safe_radius,
        "part_frame": tp.frame,
    }


def left_by_design(machine, sim):
    """What the scallop figure leaves out, and why (the gouge covers everything)."""
    stubs = machine.get("clamp_stubs", {})
    why = {
        "stub": "the band where a clamp stub meets the last: the machine file's clamp_stubs "
                + ", ".join(f"{k} {v.get('length', 0):g} mm x radius {v.get('radius', 0):g} mm"
                            for k, v in stubs.items())
                + f" are left uncut by design, with the surface whose touching ball would come within "
                  f"stub_band_margin {machine.get('stub_band_margin', 1.0):g} mm of them, or whose ball "
                  f"would be beyond the stubs' lengths less the ball radius along the axis (cut off "
                  f"and finished by hand)",
        "undercut": "surface facing the rotary axis: a radial cutter would touch it with its shank side",
        "axis": "the ball touching there would cross the rotary axis",
        "shadow": "the ball touching there would cut the last elsewhere: detail smaller than the ball, "
                  "such as the tessellation's facets (see mesh.tolerance_mm)",
    }
    return {k: why[k] for k in sim["not_machined"] if k in why}


def register(sub):
    p = sub.add_parser("toolpath", help="rotary milling program for a last (roughing + helical finishing)")
    p.add_argument("--last", required=True, help="the last: STEP/IGES/BREP (through FreeCAD) or an STL/OBJ/PLY mesh")
    p.add_argument("--tool-diameter", type=float, required=True, help="ball-end cutter diameter, mm")
    p.add_argument("--scallop", type=float, required=True, help="target scallop height, mm")
    p.add_argument("--post", default="linuxcnc", help="linuxcnc, grblhal or fanuc (a machine in resources/machines)")
    p.add_argument("--machine", help="a machine JSON file (overrides --post)")
    p.add_argument("--out", required=True, help="G-code file; .json and _map.png are written beside it")
    p.add_argument("--mesh-tolerance", type=float, default=0.05,
                   help="STEP tessellation: largest distance of a facet from the surface, mm")
    p.add_argument("--no-roughing", action="store_true", help="finishing only")
    p.add_argument("--jobs", type=int, help="worker processes for the cutter locations "
                                            "(default: the cores this process may use)")
    from LastWorkbench.core.toolpath.stock import SIM_MERIDIANS
    p.add_argument("--sim-angles", type=int, default=SIM_MERIDIANS,
                   help="meridians of the stock simulation (between the planner's)")
    p.add_argument("--sim-dz", type=float, default=0.1,
                   help="spacing of the simulation's surface samples along each meridian, mm")
    p.set_defaults(func=cmd_toolpath)
