"""`lastwb customize`: foot scan + shoe type -> custom last (report.json, report.png, and
STEP/FCStd through the FreeCAD layer when it is there)."""
import importlib.util
import json
import os
import sys

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.atomic import atomic_open, atomic_path
from LastWorkbench.core.errors import LastWBError

DOC_MODULE = "LastWorkbench.document.customize_doc"


def _out_dir(path):
    if os.path.exists(path) and not os.path.isdir(path):
        raise LastWBError(path, "--out must be a folder, and this is a file")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise LastWBError(path, f"cannot create the output folder ({exc.strerror or exc})")
    return path


def _json_default(x):
    import numpy as np
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x).__name__)


def write_report(result, out_dir):
    """report.png and report.json in out_dir, each written atomically; report.json last,
    because a complete one marks a finished job (lastwb batch resumes by it)."""
    png = os.path.join(out_dir, "report.png")
    with atomic_path(png) as tmp:
        plot_report(result, tmp)
    path = os.path.join(out_dir, "report.json")
    with atomic_open(path, "w", encoding="utf-8") as fh:
        json.dump(result.report, fh, indent=1, default=_json_default)
        fh.write("\n")
    return path, png


def plot_report(result, path):
    """Foot, standard and custom last side by side: sections at a few planes, side and
    plan views, and the foot-to-last clearance map (positive = room)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    r = result
    sc = r.scaling
    grid, fgrid = r.grid, r.foot_grid
    z = grid[:, 0, 2]
    fz = sc.foot_z
    fig = plt.figure(figsize=(15, 10))
    gs = fig.add_gridspec(2, 4)
    picks = [("G heel centre", fz["G"]), ("waist", fz["F"]),
             ("ball", 0.5 * (fz["D"] + fz["E"])), ("B toes", fz["B"])]
    for k, (name, zz) in enumerate(picks):
        ax = fig.add_subplot(gs[0, k])
        i = int(np.argmin(np.abs(z - zz)))
        std = r.standard_last.sections[i].sample(360)
        ax.plot(*_closed(std[:, :2]), color="0.55", lw=1, label="standard")
        ax.plot(*_closed(r.scaled_sections[i].sample(360)[:, :2]), "--", color="tab:blue", lw=1,
                label="scaled (4.1)")
        ax.plot(*_closed(grid[i, :, :2]), color="tab:red", lw=1.5, label="custom (4.2)")
        f = fgrid[i, :, :2]
        ok = np.isfinite(f[:, 0])
        ax.plot(f[ok, 0], f[ok, 1], ".", ms=2, color="k", label="foot (posed)")
        ax.set_title(f"{name}: z = {z[i]:.0f} mm")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7, loc="lower left")
    # side view: top and bottom lines
    ax = fig.add_subplot(gs[1, 0:2])
    zl = np.array([float(s.poles[0, 2]) for s in r.standard_last.sections])
    sy = np.array([s.sample(180)[:, 1] for s in r.standard_last.sections])
    ax.plot(sc.z, sy.max(1), color="0.55", lw=1, label="standard (at the foot's planes)")
    ax.plot(sc.z, sy.min(1), color="0.55", lw=1)
    ax.plot(z, grid[..., 1].max(1), color="tab:red", lw=1.5, label="custom")
    ax.plot(z, grid[..., 1].min(1), color="tab:red", lw=1.5)
    fy = fgrid[..., 1]
    have = np.isfinite(fy).any(axis=1)
    ax.plot(z[have], np.nanmax(fy[have], 1), color="k", lw=1, label="foot (posed, below the top line)")
    ax.plot(z[have], np.nanmin(fy[have], 1), color="k", lw=1)
    for n, v in fz.items():
        ax.axvline(v, color="0.85", lw=0.8, zorder=0)
        ax.text(v, -4, n, fontsize=7, ha="center", va="top")
    ax.set_xlabel("z (mm, heel to toe)")
    ax.set_ylabel("y (mm)")
    ax.set_title("side view")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper right")
    # plan view
    ax = fig.add_subplot(gs[1, 2])
    sx = np.array([s.sample(180)[:, 0] for s in r.standard_last.sections])
    ax.plot(sx.max(1), sc.z, color="0.55", lw=1, label="standard")
    ax.plot(sx.min(1), sc.z, color="0.55", lw=1)
    ax.plot(grid[..., 0].max(1), z, color="tab:red", lw=1.5, label="custom")
    ax.plot(grid[..., 0].min(1), z, color="tab:red", lw=1.5)
    fx = fgrid[..., 0]
    ax.plot(np.nanmax(fx[have], 1), z[have], color="k", lw=1, label="foot")
    ax.plot(np.nanmin(fx[have], 1), z[have], color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title("plan view")
    ax.legend(fontsize=7)
    # clearance map
    ax = fig.add_subplot(gs[1, 3])
    c = r.clearance
    lim = max(2.0, float(np.nanpercentile(np.abs(c), 98))) if np.isfinite(c).any() else 5.0
    im = ax.imshow(c.T, origin="lower", aspect="auto", cmap="RdBu", vmin=-lim, vmax=lim,
                   extent=[z[0], z[-1], -90, 270])
    fig.colorbar(im, ax=ax, label="clearance mm (+ room, - foot pressed in)")
    ax.set_xlabel("z (mm)")
    ax.set_ylabel("angle (deg, -90 = bottom)")
    ax.set_title("foot-to-last clearance")
    rep = r.report
    dev = rep.get("deviation", {})
    fig.suptitle(f"{rep['shoe_type']['name']} last for {os.path.basename(str(rep['source']))} "
                 f"({rep['side']}): " + ", ".join(f"{k.replace('_girth', '')} {v:+.1f}"
                                                   for k, v in dev.items() if v is not None)
                 + " mm vs target", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90, format="png")
    plt.close(fig)


def _undo(outputs, before, created_dir):
    """After a failure: no half set of outputs.  The files this run wrote go, and with
    them report.json (it would vouch for files that are no longer its own)."""
    changed = [p for p in outputs if _stamp(p) != before[p]]
    for p in outputs:
        if changed and (p in changed or p.endswith("report.json")) and os.path.exists(p):
            os.remove(p)
    if created_dir and os.path.isdir(created_dir) and not os.listdir(created_dir):
        os.rmdir(created_dir)


def _closed(p):
    import numpy as np
    q = np.vstack([p, p[:1]])
    return q[:, 0], q[:, 1]


OUTPUTS = ("last.step", "last.FCStd", "report.png", "report.json")


def _stamp(path):
    try:
        st = os.stat(path)
        return st.st_mtime_ns, st.st_size, st.st_ino
    except OSError:
        return None


def cmd_customize(args):
    from LastWorkbench.cli.scanfile import FCSTD, read_scan_file
    from LastWorkbench.core.customize import customize
    if args.last and args.last_db and not os.path.exists(args.last) and not os.path.isdir(args.last_db):
        raise LastWBError(args.last_db, "no such last database folder")
    created = not os.path.exists(args.out)
    out = _out_dir(args.out)
    outputs = [os.path.join(out, n) for n in OUTPUTS]
    before = {p: _stamp(p) for p in outputs}
    try:
        foot = read_scan_file(args.foot) if args.foot.lower().endswith(FCSTD) else args.foot
        result = customize(foot, args.shoe_type, last=args.last, last_db=args.last_db,
                           overrides=args.allowances, progress=Progress("customize"),
                           designer=args.constraints)
        for note in result.notes:
            print(f"note: {note}", file=sys.stderr)
        written = []
        if importlib.util.find_spec(DOC_MODULE) is not None:
            # the solid first, so report.json can say whether it is valid and its volume
            paths, facts = importlib.import_module(DOC_MODULE).write_outputs(result, out)
            result.report["solid"] = facts
            written += list(paths.values())
        else:
            print(f"note: STEP and FCStd need the FreeCAD layer ({DOC_MODULE}); "
                  "report.json and report.png are written", file=sys.stderr)
        report, png = write_report(result, out)      # report.json last: it marks a finished job
    except BaseException:
        _undo(outputs, before, out if created else None)
        raise
    for p in [report, png] + written:
        print(f"wrote {p}")
    facts = result.report.get("solid")
    if facts:
        print(f"solid: valid {facts['valid']}, volume {facts['volume_mm3'] / 1000:.1f} cm3, "
              f"STEP re-read volume error {facts['step_volume_error']:.1e}")
    rep = result.report
    print(f"{rep['shoe_type']['name']} last from {rep['standard_last']['source']} for the "
          f"{rep['side']} foot (mm):")
    for k, t in rep["targets"].items():
        got = rep["last"].get(k)
        print(f"  {k.replace('_', ' '):20s} target {t:7.1f}  last {got:7.1f}  ({got - t:+.1f})")
    c = rep["clearance"]
    print(f"  clearance            min {c['min']:+.1f}  mean {c['mean']:+.1f}  max {c['max']:+.1f}")
    print("  time " + ", ".join(f"{k} {v:.1f} s" for k, v in rep["timings_s"].items()))
    return 0


def register(sub):
    p = sub.add_parser("customize", help="adapt a standard last to a foot scan (paper 4.1-4.3)")
    p.add_argument("--foot", required=True, help="foot scan: STL, PLY or OBJ mesh, any pose "
                                                 "(or an FCStd holding it)")
    p.add_argument("--shoe-type", required=True, help="bundled shoe type name (running, "
                                                      "dress_oxford, work_boot) or a JSON file")
    p.add_argument("--last", help="the standard last: a last file, or a name in the database "
                                  "(e.g. 265M); default: picked from the database")
    p.add_argument("--last-db", help="last database folder (default resources/lastdb; "
                                     "without one the graded last is built on the fly)")
    p.add_argument("--allowances", help="JSON of rule overrides, e.g. "
                                        "{\"girth_allowance\": {\"ball\": 3}}")
    p.add_argument("--constraints", help="JSON list of designer changes (4.2): {\"z\": mm, "
                                         "\"angle\": deg, \"displacement\": mm} or {\"z\", "
                                         "\"point\": [x, y], \"displacement\": [dx, dy]}")
    p.add_argument("--out", required=True, help="output folder: report.json, report.png "
                                                "(and last.step, last.FCStd with FreeCAD)")
    p.set_defaults(func=cmd_customize)
