"""Rotary stock-removal check: what the program leaves on the last, and where it digs in.

FreeCAD's CAM simulators do not turn a rotary axis; this check is built for it.  Two
measures, both normal to the design surface: the last's B-spline where the plan has it
(`surface_part`: the mesh's samples are moved onto it, and distances are taken to it),
else its mesh, in the part frame:

- The material left and any cut below the surface, along the surface normal at points
  on `n_theta` meridians, against the swept volume of the ball (envelope.py: exact for
  the sampled centre path; the cusps refined to a few 1e-4 mm).  This gives the scallop,
  the PNG map and a gouge figure on the meridians.
- A gouge bound over the whole finishing path, between the meridians too: samples at
  most 0.155 mm apart (6 mm ball) along every move, its ends included (moves.py).  On
  the B-spline, each sample's depth is the ball's exact distance to the surface (not
  the drop-cutter's R* - R: a contact the drop missed would go unseen; R* - R only
  where the closest point does not settle, a few centres at the heel point); on a mesh,
  R* - R of the exact mesh drop-cutter bounds it, replaced by the exact distance where
  over 1e-3 mm.  Plus each move's margin (the ball between two samples: 0.001 mm), this
  bounds every point of every move, not only the sampled ones.  The shank (as wide as
  the ball, above it along the ray) is clear at every cutter location, which the
  drop-cutter finds coming from outside, and the planner bounds R* - R, the whole
  tool's depth, over every move (strategy.bound_moves).

Not every surface point can be reached by a radial cutter; those are reported apart,
with their area, and left out of the scallop figure (never out of the gouge):
- `stub`: the ball touching there would cut into a clamp stub or pass within
  `stub_band_margin` of it (the band where a stub meets the last: left by design with
  the machine file's `clamp_stubs`);
- `undercut`: the surface faces the axis (the ball would touch it with its shank side);
- `axis`: the ball touching there would cross the rotary axis;
- `shadow`: the tool touching there collides with the last or a stub elsewhere (only
  tested where the material left is over the target, with the drop-cutter).
Why by hand: no library simulates a rotary 4-axis ball-end cut.
"""
import numpy as np

from .envelope import (MeshDistance, SweptBall, ball_depth, face_normals, meridian_segments, path_samples,
                       profile)
from .moves import cover_path, spacing_for_margin, xyz
from .post import move_table
from .surface_drop import mesh_reach

REASONS = ("machined", "stub", "undercut", "axis", "shadow")
# 2.5, 7.5, ... deg: halfway between the planner's 5 deg meridians, where it
# interpolates their needs (on its own meridians it knows them)
SIM_MERIDIANS = 72
UNDERCUT_COS = -0.02          # normal . radial below this: the shank side would touch


def classify(P, N, r, stubs, band=1.0, z_range=None):
    """Reason codes (index into REASONS) from the ball that would touch at P: its centre
    c = P + r N, its radial direction u.  `band`: the ball closer than r + band to a
    stub marks the band where the stub meets the last; so does a centre beyond the
    path's `z_range` (the stubs' lengths less the ball radius: the toe and heel faces
    that the ball would reach only from over the clamp)."""
    c = P + r * N
    rho = np.hypot(c[:, 0], c[:, 1])
    code = np.zeros(len(P), np.int8)
    u = c[:, :2] / np.maximum(rho, 1e-12)[:, None]
    code[np.einsum("ij,ij->i", N[:, :2], u) < UNDERCUT_COS] = 2
    for z0, z1, rs in stubs:
        d_rho = np.maximum(rho - rs, 0.0)
        d_z = np.maximum(np.maximum(z0 - c[:, 2], c[:, 2] - z1), 0.0)
        code[np.hypot(d_rho, d_z) < r + band] = 1
    if z_range is not None:
        code[(c[:, 2] < z_range[0] - 1e-6) | (c[:, 2] > z_range[1] + 1e-6)] = 1
    code[rho < r] = 3
    return code


def shadowed(shape, dist, P, N, r, stubs, tol=2e-3, k=8):
    """True where the tool touching at P (ball centre c = P + r N) cannot be there: the
    ball at c, or at one of `k` points of its radial line out to where the drop-cutter of
    the protected shape first touches, cuts into the last or a stub (the balls along
    that line sweep the whole tool, shank included), by more than `tol`.  On a mesh
    (tol 2e-3) a wall met at the ball's equator (an end face across the axis) is only
    grazed and does not count; on the B-spline (1e-4, simulate) the drop-cutter stops
    the ball where it first touches such a wall, and the face below, which the ball
    could reach only by cutting 0.002 mm into the wall on its way (the custom last's
    heel back, 0.033 mm left on it), is no more reachable than any other."""
    c = P + r * N
    out = dist(c, reach=r) < r - tol                 # the ball there cuts in elsewhere
    rest = np.flatnonzero(~out)
    if not len(rest):
        return out
    c = c[rest]
    rho = np.hypot(c[:, 0], c[:, 1])
    a = np.degrees(np.arctan2(c[:, 0], c[:, 1])) % 360.0
    top = np.maximum(shape.centre_radius(a, c[:, 2]), rho)
    far = np.flatnonzero(top > rho + tol)
    if not len(far):
        return out
    c, rho, top = c[far], rho[far], top[far]
    t = np.linspace(0.0, 1.0, k + 1)[None, 1:]
    R = rho[:, None] + t * (top - rho)[:, None]                          # (m, k)
    u = c[:, :2] / np.maximum(rho, 1e-12)[:, None]
    pts = np.concatenate([R[..., None] * u[:, None, :],
                          np.broadcast_to(c[:, None, 2:3], R.shape + (1,))], -1).reshape(-1, 3)
    hit = dist(pts, reach=r) < r - tol
    zz, rr = pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])
    for z0, z1, rs in stubs:
        d_rho = np.maximum(rr - rs, 0.0)
        d_z = np.maximum(np.maximum(z0 - zz, zz - z1), 0.0)
        hit |= np.hypot(d_rho, d_z) < r - tol
    out[rest[far]] = hit.reshape(R.shape).any(1)
    return out


def reach_distance(surface, mesh_distance):
    """Distance from points to the last, as the drop-cutter sees it: to the B-spline
    where there is one and its closest point settles (the mesh is only within its
    tolerance of it: at the custom last's heel back, balls the drop rests 2.6 mm
    higher, on the surface, cleared the mesh), else to the mesh."""
    if surface is None:
        return mesh_distance

    def distance(points, reach):
        _, X, _, ok = surface.closest(points)
        d = np.linalg.norm(points - X, axis=1)
        if not ok.all():
            d[~ok] = mesh_distance(points[~ok], reach=reach)
        return d
    return distance


def path_gouge(toolpath, spacing=None, margin=1e-3, flag=1e-3, dist=None, chunk=5_000):
    """A bound on the depth of the tool into the last over the whole of every finishing
    move (moves.py: samples at most `spacing` apart, by default the spacing whose margin
    is `margin`, the moves' ends included; see also the module docstring).  Returns
    (bound mm, (a, z, R) of the worst sample, samples checked, spacing).

    On the B-spline every sample's depth is its exact distance to the surface: the
    drop-cutter's R* is not trusted to find every contact (a missed ridge gives R* too
    low and R* - R = 0 at a location that sits in the last).  On a mesh (the mesh
    drop-cutter is exact) R* - R bounds the depth, and exact distances are taken only
    where it is over `flag`, deepest first."""
    drop = toolpath.params.get("drop")
    surface = toolpath.params.get("surface_part")
    pv, f = toolpath.params["mesh_part"]
    r = toolpath.tool.radius
    h = float(spacing or spacing_for_margin(r, margin))
    dist = dist or MeshDistance(pv, f)

    def depth_exact(a, z, R):
        # on the custom last's heel point, where the surface's rows meet, Newton did not
        # settle for a few centres; the mesh there, only within its tolerance of the
        # surface, made 0.012 mm of a ball that touches: the drop-cutter's bound instead
        return ball_depth(xyz(a, z, R), r, surface, dist,
                          lambda m: drop.centre_radius(np.mod(a[m], 360.0), z[m]) - R[m])

    if drop is None:
        from .droptool import DropCutter
        drop = DropCutter(pv, f, r, axis=(0.0, 0.0))
    worst, where, n = 0.0, None, 0
    for p in toolpath.passes:
        if p.op != "finish" or len(p.a) < 2:
            continue
        a, z, R, e = cover_path(p.a, p.z, p.R, r, h)
        n += len(a)
        if surface is not None:
            step = 20 * chunk
            depth = np.concatenate([depth_exact(a[lo:lo + step], z[lo:lo + step], R[lo:lo + step])
                                    for lo in range(0, len(a), step)])
            bound = depth + e
        else:
            bound = _mesh_bound(drop, depth_exact, a, z, R, e, flag, worst, chunk)
        k = int(np.argmax(bound))
        if bound[k] > worst:
            worst, where = float(bound[k]), (float(a[k]), float(z[k]), float(R[k]))
    return worst, where, n, h


def _mesh_bound(drop, depth_exact, a, z, R, e, flag, found, chunk):
    """The bound per sample on a mesh: R* - R plus the margin, the exact depth in its
    place deepest first while the bound is still over the deepest found (the maximum
    is the same as from every point, at a fraction of the distance queries)."""
    depth = drop.centre_radius(np.mod(a, 360.0), z) - R
    bound = depth + e
    hi = np.flatnonzero((depth > flag) & (bound > found))
    hi = hi[np.argsort(-bound[hi], kind="stable")]
    lo = 0
    while lo < len(hi) and bound[hi[lo]] > found:
        idx = hi[lo:lo + chunk]
        lo += chunk
        bound[idx] = np.minimum(bound[idx], depth_exact(a[idx], z[idx], R[idx]) + e[idx])
        found = max(found, float(bound[idx].max()))
    bound[hi[lo:]] = np.minimum(bound[hi[lo:]], found)     # skipped: at most `found`
    return bound


def simulate(toolpath, machine, n_theta=SIM_MERIDIANS, dz=0.1, map_png=None, include_roughing=False,
             path_check=True, step=0.25):
    """Measure the finishing pass (and the roughing passes with include_roughing: they
    stay the allowance above) against the last: `dz` is the spacing of the surface
    samples along each meridian (mm), `step` the longest straight piece of the centre
    path.  Returns (report, material-left map (n_theta, n_z), (theta, z of the map))."""
    pv, f = toolpath.params["mesh_part"]
    r = toolpath.tool.radius
    lim = toolpath.limits
    stubs = [tuple(s) for s in lim["stubs"]]
    target = toolpath.params.get("scallop")
    ops = ("finish", "rough") if include_roughing else ("finish",)
    swept = SweptBall(*path_samples(toolpath.passes, step, ops), r)
    fn = face_normals(pv, f)
    dist = MeshDistance(pv, f)
    surface = toolpath.params.get("surface_part")
    tol = toolpath.params.get("mesh_tolerance") or 0.05
    project = (lambda P, N: surface.onto(P, N, reach=mesh_reach(tol))) if surface is not None else None
    theta = (np.arange(n_theta) + 0.5) * 360.0 / n_theta
    rows = []
    for j, th in enumerate(theta):
        p0, p1, nf = meridian_segments(pv, f, fn, th)
        seg, s, P, N, left = profile(swept, p0, p1, nf, h=dz, project=project)
        L = np.linalg.norm(p1 - p0, axis=1)
        per = np.bincount(seg, minlength=len(L))
        width = L[seg] / np.maximum(per[seg] - 1, 1)            # arc length per sample
        area = width * np.hypot(P[:, 0], P[:, 1]) * np.radians(360.0 / n_theta)
        rows.append((np.full(len(P), j), P, N, left, area))
    j_all, P, N, left, area = (np.concatenate(x) for x in zip(*rows))
    code = classify(P, N, r, stubs, float(machine.get("stub_band_margin", 1.0)), lim.get("z_range"))
    shape = toolpath.params.get("shape")
    if target and shape is not None:
        sus = np.flatnonzero((code == 0) & (left > 1.1 * target))
        if len(sus):
            code[sus[shadowed(shape, reach_distance(surface, dist), P[sus], N[sus], r, stubs,
                             tol=2e-3 if surface is None else 1e-4)]] = 4
    fin = code == 0
    finite = np.isfinite(left)
    gouge_m = float(max(0.0, -left[finite].min())) if finite.any() else 0.0
    gouge_m_at = None
    if gouge_m > 0:
        k = int(np.flatnonzero(finite)[np.argmin(left[finite])])
        gouge_m_at = (float(theta[j_all[k]]), float(P[k, 2]))
    if path_check:
        gouge_p, gouge_at, n_checked, spacing = path_gouge(toolpath, dist=dist)
    else:
        gouge_p, gouge_at, n_checked, spacing = 0.0, None, 0, None
    sc = np.where(finite, left, np.inf)[fin]
    scallop_at = None
    if sc.size:                     # where people look first on the map
        k = int(np.flatnonzero(fin)[np.argmax(sc)])
        scallop_at = (float(theta[j_all[k]]), float(P[k, 2]))
    total = float(area.sum())
    excluded = {REASONS[c]: {"area_mm2": float(area[code == c].sum()),
                             "fraction": float(area[code == c].sum() / total) if total else 0.0,
                             "max_left_mm": float(np.max(np.where(finite, left, np.inf)[code == c]))
                             if (code == c).any() else 0.0}
                for c in range(1, len(REASONS)) if (code == c).any()}
    report = {
        "max_gouge_mm": max(gouge_m, gouge_p),
        "max_gouge_on_meridians_mm": gouge_m,
        "max_gouge_on_path_mm": gouge_p,
        "gouge_path_worst_at": gouge_at,
        "gouge_meridian_worst_at": gouge_m_at,
        "max_scallop_mm": float(sc.max()) if sc.size else 0.0,
        "scallop_worst_at": scallop_at,
        "p99_scallop_mm": float(np.percentile(sc, 99)) if sc.size else 0.0,
        "mean_left_mm": float(np.mean(sc[np.isfinite(sc)])) if np.isfinite(sc).any() else 0.0,
        "machined_area_mm2": float(area[fin].sum()),
        "machined_fraction": float(area[fin].sum() / total) if total else 0.0,
        "not_machined": excluded,
        "surface_samples": int(len(P)),
        "sim_grid": {"meridians": n_theta, "sample_mm": dz, "path_step_mm": step,
                     "path_points_checked": n_checked, "path_check_spacing_mm": spacing,
                     "method": "material along the surface normal against the swept ball; "
                               "gouge also bounded over the whole of every finishing move"},
        "cycle_time_s": float(move_table(toolpath, machine)["t"].sum() * 60.0),
    }
    grid, zg = _map(j_all, P[:, 2], left, code, n_theta, max(dz, 0.1))
    if map_png:
        plot_map(grid, theta, zg, report, map_png, target)
    return report, grid, (theta, zg)


def _map(j, z, left, code, n_theta, dz):
    """The samples binned on (meridian, z): the largest material left per bin on the
    machined surface, nan where nothing is machined."""
    z0, z1 = float(z.min()), float(z.max())
    zg = np.arange(z0, z1 + dz, dz)
    k = np.clip(((z - z0) / dz).astype(int), 0, len(zg) - 1)
    grid = np.full((n_theta, len(zg)), -np.inf)
    val = np.where(code == 0, np.where(np.isfinite(left), left, 1e3), -np.inf)
    np.maximum.at(grid, (j, k), val)
    grid[np.isneginf(grid)] = np.nan
    return grid, zg


def plot_map(grid, theta, zg, report, path, target=None):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    hi = max(2 * (target or 0.02), 1e-3)
    fig, ax = plt.subplots(figsize=(11, 4.5))
    cmap = matplotlib.colormaps["viridis"].copy() if hasattr(matplotlib, "colormaps") else \
        plt.get_cmap("viridis").copy()
    cmap.set_bad("0.75")
    step = theta[1] - theta[0] if len(theta) > 1 else 360.0
    im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, vmin=-0.01,
                   vmax=hi, interpolation="nearest",
                   extent=[zg[0], zg[-1], theta[0] - step / 2, theta[-1] + step / 2])
    fig.colorbar(im, ax=ax, label="material left, mm normal to the surface (< 0: gouge)")
    ax.set_xlabel("z along the rotary axis (mm, heel to toe); grey: not machined (stubs, undercut)")
    ax.set_ylabel("A angle (deg, 0 = top)")
    ax.set_title(f"material left: max scallop {report['max_scallop_mm']:.4f} mm, max gouge "
                 f"{report['max_gouge_mm']:.4f} mm, cycle {report['cycle_time_s'] / 60:.1f} min"
                 + (f" (target {target} mm)" if target else ""), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90, format="png")
    plt.close(fig)
