"""Local adaptive modification of a closed NURBS section (paper section 4.2).

The paper changes control points AND weights together, by the minimum change of a thin
beam's strain energy, subject to point constraints.  Written here because no library
does it: OCCT's movePoint moves poles by a least-norm change (not energy, no weights).

Homogeneous form.  With eps_i = (w_i d_i, w_i), P^h(u) = sum N_i(u) w_i d_i and
w^h(u) = sum N_i(u) w_i, the curve is p = P^h / w^h, and a change deps = (dP, dw) moves it
by dp = (dP^h - p dw^h) / w^h to first order (the paper's eq. 5 rearranged), linear in
deps; so are dp' and dp''.  Constraint rows hold the point's new position and, with the
derivative rows, its tangent (and curvature), so the change blends in instead of
kinking.  The objective is a strain energy of the change, x^T Q x, and the solution is
the paper's eq. (7): x = Q^-1 A^T (A Q^-1 A^T)^-1 b.  The first-order step is followed
by one exact pole-only correction (with the weights fixed the curve is linear in its
poles), so the constraints hold to rounding.

Decisions the paper leaves open (ALGORITHM.md):
- L is singular (translations bend nothing), and bending energy alone would rather
  translate the whole section than bulge it locally.  We minimise the energy of a beam
  on an elastic (Winkler) foundation instead: int |dp''|^2 + int |dp|^2 / l^4, with the
  mass matrix int N_i N_j for the second term.  M is then definite, and l, the
  `blend_length` (mm of girth, since sections are parametrised by arc length), sets how
  far the change spreads on either side of a constraint.
- Points and weights are not in the same units, so the energy is not taken on the
  homogeneous coordinates as such: we use the first-order CARTESIAN change
  dp = (dP^h - p dw^h) / w^h, whose energy is a quadratic form Q in (dP, dw).  Then
  control points and weights are traded off by what they do to the curve, and the
  control-points-only change (use_weights=False: dw = 0) is a special case, never better.
- Weights must stay positive: a solution that would make any weight < 10 % of its old
  value is refused with a reason.
"""
from dataclasses import dataclass, field

import numpy as np

from .bspline import ClosedNurbs, PeriodicBasis
from .errors import LastWBError
from .polygon import curve_is_simple


@dataclass
class PointConstraint:
    u: float                       # curve parameter of the shape point
    displacement: np.ndarray       # required change of the point (dim,)
    hold_tangent: bool = True      # derivative row: the tangent stays as it was
    hold_curvature: bool = False   # second-derivative row: so does the curvature


@dataclass
class Modification:
    curve: ClosedNurbs
    residual: float                # max |p_new(u_l) - target_l|, mm
    energy: float                  # strain_energy_change(old, new, blend_length)
    min_weight: float
    max_weight: float = 1.0
    notes: list = field(default_factory=list)


def strain_energy_change(old, new, blend_length=None, samples=1024):
    """int |new'' - old''|^2 du (the paper's beam energy), plus the foundation term
    int |new - old|^2 / l^4 when blend_length l is given: what modify_section minimises."""
    u = old.knots[0] + old.period * (np.arange(samples) + 0.5) / samples
    d = new.evaluate(u, 2) - old.evaluate(u, 2)
    e = np.sum(d * d)
    if blend_length:
        d0 = new.evaluate(u) - old.evaluate(u)
        e += np.sum(d0 * d0) / blend_length ** 4
    return float(e * old.period / samples)


def _linear_maps(curve, u):
    """Matrices D0, D1, D2 of shape (len(u), dim, n*dim + n): dp^(k)(u) = Dk x to first
    order in x = [dP (pole-major per coordinate), dw]; exact when dw = 0."""
    b = curve.basis
    n, dim = curve.poles.shape
    u = b.wrap(np.atleast_1d(u))
    N0, N1, N2 = (b.design(u, k) for k in (0, 1, 2))
    h = curve.homogeneous
    H0, H1, H2 = (b.evaluate(h, u, k) for k in (0, 1, 2))
    W, W1, W2 = H0[:, -1:], H1[:, -1:], H2[:, -1:]
    p0 = H0[:, :-1] / W
    p1 = (H1[:, :-1] - W1 * p0) / W
    p2 = (H2[:, :-1] - 2 * W1 * p1 - W2 * p0) / W
    m, nv = len(u), n * dim + n
    D = np.zeros((3, m, dim, nv))
    for k in range(dim):
        c = slice(k * n, (k + 1) * n)
        g = np.zeros((3, m, nv))            # g = dP^h_k - p_k dw^h and its derivatives
        g[0][:, c], g[1][:, c], g[2][:, c] = N0, N1, N2
        g[0][:, dim * n:] = -p0[:, k:k + 1] * N0
        g[1][:, dim * n:] = -p1[:, k:k + 1] * N0 - p0[:, k:k + 1] * N1
        g[2][:, dim * n:] = -p2[:, k:k + 1] * N0 - 2 * p1[:, k:k + 1] * N1 - p0[:, k:k + 1] * N2
        d0 = g[0] / W                                      # dp = g / W
        d1 = (g[1] - W1 * d0) / W
        d2 = (g[2] - 2 * W1 * d1 - W2 * d0) / W
        D[0][:, k], D[1][:, k], D[2][:, k] = d0, d1, d2
    return D, (p0, p1, p2)


def _energy_operator(curve, blend_length, samples=512):
    """Q with x^T Q x = int |dp''|^2 + |dp|^2 / l^4: a thin beam on an elastic foundation."""
    u = curve.knots[0] + curve.period * (np.arange(samples) + 0.5) / samples
    D, _ = _linear_maps(curve, u)
    du = curve.period / samples
    d0 = D[0].reshape(-1, D.shape[-1])
    d2 = D[2].reshape(-1, D.shape[-1])
    return (d2.T @ d2 + d0.T @ d0 / blend_length ** 4) * du


LENGTH_SAMPLES = 256


def section_length(curve, samples=LENGTH_SAMPLES):
    """The section's perimeter (midpoint rule on |p'|; exact to ~1e-4 mm here)."""
    u = curve.knots[0] + curve.period * (np.arange(samples) + 0.5) / samples
    return float(np.linalg.norm(curve.evaluate(u, 1), axis=1).sum() * curve.period / samples)


def _length_row(curve, samples=LENGTH_SAMPLES):
    """Row g with dL = g x to first order: dL = int t . dp' du (t the unit tangent)."""
    u = curve.knots[0] + curve.period * (np.arange(samples) + 0.5) / samples
    D, (_, p1, _) = _linear_maps(curve, u)
    t = p1 / np.linalg.norm(p1, axis=1, keepdims=True)
    return np.einsum("md,mdv->v", t, D[1]) * curve.period / samples


_POLE_ENERGY = {}


def _pole_energy(curve, blend_length):
    """The energy operator's pole block (regularised).  It depends on the knots, the
    weights and the blend length only, not on the poles: a section's passes, retries and
    rounds share it, so it is kept (a few dozen entries)."""
    key = (curve.knots.tobytes(), curve.weights.tobytes(), curve.degree, curve.poles.shape,
           float(blend_length))
    Q = _POLE_ENERGY.get(key)
    if Q is None:
        n, dim = curve.poles.shape
        Q = _energy_operator(curve, blend_length)[:dim * n, :dim * n]
        Q = Q + 1e-9 * np.trace(Q) / len(Q) * np.eye(len(Q))
        if len(_POLE_ENERGY) > 512:
            _POLE_ENERGY.clear()
        _POLE_ENERGY[key] = Q
    return Q


def _constraint_rows(curve, constraints, targets, length=None):
    """Rows A x = b taking the current curve to the targets (point, tangent, curvature)
    and, with length (mm), to that perimeter (to first order)."""
    us = np.array([c.u for c in constraints])
    D, (p0, p1, p2) = _linear_maps(curve, us)
    rows, rhs = [], []
    if length is not None:
        rows.append(_length_row(curve)[None])
        rhs.append([length - section_length(curve)])
    for i, c in enumerate(constraints):
        point, tangent, curvature = targets[i]
        rows.append(D[0][i])
        rhs.append(point - p0[i])
        if c.hold_tangent:
            rows.append(D[1][i])
            rhs.append(tangent - p1[i])
        if c.hold_curvature:
            rows.append(D[2][i])
            rhs.append(curvature - p2[i])
    return np.vstack(rows), np.concatenate(rhs)


def _apply(curve, x, use_weights):
    n, dim = curve.poles.shape
    dP = x[:dim * n].reshape(dim, n).T
    dw = x[dim * n:] if use_weights else np.zeros(n)
    w_new = curve.weights + dw
    if np.any(w_new <= 0.1 * curve.weights):
        return None
    Ph = curve.poles * curve.weights[:, None] + dP
    return ClosedNurbs(Ph / w_new[:, None], curve.knots, curve.degree, w_new)


def _kkt(Q, g, A, rhs):
    """min 1/2 x^T Q x + g^T x subject to A x = rhs (the paper's eq. 7 when g = 0)."""
    Qi_At = np.linalg.solve(Q, A.T)
    Qi_g = np.linalg.solve(Q, g)
    lam = np.linalg.lstsq(A @ Qi_At, rhs + A @ Qi_g, rcond=None)[0]
    return Qi_At @ lam - Qi_g


LENGTH_TOL = 0.01          # mm: the kept perimeter, after at most LENGTH_STEPS corrections
LENGTH_STEPS = 3


def _pole_only(curve, constraints, targets, blend_length, length=None):
    """Minimum-energy pole change meeting the constraints: exact, the curve being linear
    in its poles when the weights stay.  length: the perimeter to keep, a nonlinear
    constraint met by re-solving with its row's right-hand side corrected (the other
    rows stay exact: only the change along the length direction moves)."""
    n, dim = curve.poles.shape
    A, rhs = _constraint_rows(curve, constraints, targets, length)
    Q = _pole_energy(curve, blend_length)
    A = A[:, :dim * n]
    new = _apply(curve, _kkt(Q, np.zeros(len(Q)), A, rhs), False)
    if length is None:
        return new
    for _ in range(LENGTH_STEPS):
        miss = length - section_length(new)
        if abs(miss) <= LENGTH_TOL:
            break
        rhs[0] += miss
        new = _apply(curve, _kkt(Q, np.zeros(len(Q)), A, rhs), False)
    return new


def _weights_descent(original, start, constraints, targets, blend_length, iterations, samples=512,
                     length=None):
    """Gauss-Newton on the true energy of the change over poles AND weights, each step
    projected back onto the constraints by a pole-only correction; only steps that lower
    the energy are taken, so the result is never worse than the pole-only change."""
    n, dim = original.poles.shape
    u = original.knots[0] + original.period * (np.arange(samples) + 0.5) / samples
    ref0, ref2 = original.evaluate(u), original.evaluate(u, 2)
    du = original.period / samples
    best, best_e = start, strain_energy_change(original, start, blend_length)
    pts = original.sample(256)
    scale = float(np.mean(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
    for _ in range(iterations):
        D, _ = _linear_maps(best, u)
        d0, d2 = D[0].reshape(-1, D.shape[-1]), D[2].reshape(-1, D.shape[-1])
        r0 = (best.evaluate(u) - ref0).ravel()
        r2 = (best.evaluate(u, 2) - ref2).ravel()
        Q = (d2.T @ d2 + d0.T @ d0 / blend_length ** 4) * du
        g = (d2.T @ r2 + d0.T @ r0 / blend_length ** 4) * du
        ridge = np.ones(len(Q))
        ridge[dim * n:] = scale ** 2        # weights in length units
        Q = Q + 1e-6 * np.trace(Q) / len(Q) * np.diag(ridge)
        A, rhs = _constraint_rows(best, constraints, targets, length)
        gauge = np.zeros(A.shape[1])        # scaling all eps_i alike changes nothing
        gauge[dim * n:] = 1.0
        x = _kkt(Q, g, np.vstack([A, gauge]), np.r_[rhs, 0.0])
        improved = False
        for alpha in (1.0, 0.5, 0.25):
            cand = _apply(best, alpha * x, True)
            if cand is None:
                continue
            cand = _pole_only(cand, constraints, targets, blend_length, length)
            e = strain_energy_change(original, cand, blend_length)
            if e < best_e * (1 - 1e-6):
                best, best_e, improved = cand, e, True
                break
        if not improved:
            break
    return best


# A change is refused, with a reason, rather than returned when it does not meet every
# constraint to MET mm, when it moves the section anywhere by more than SPREAD times the
# largest change asked plus SPREAD_MM (constraints too close for the section's poles give
# a wild minimum-energy change: a 1 mm change moved one by 54 mm), or when the changed
# section, sampled CHECK_SAMPLES times, crosses itself (two changes 0.5 mm apart and
# 19 mm different, a 1 mm slide 0.5 mm from a held point: no section meets them unfolded).
MET = 1e-6
SPREAD, SPREAD_MM = 2.0, 2.0
MOVE_SAMPLES = 400
CHECK_SAMPLES = 720
# refine_knots: before the change is refused, knots are inserted around the constraints,
# REFINE_STEPS[0] x the blend length apart out to REFINE_REACH blend lengths on either
# side, then (if that fails too) REFINE_STEPS[1] x the blend length apart
REFINE_STEPS = (0.5, 0.25)
REFINE_REACH = 2.0


def modify_section(curve, constraints, use_weights=True, blend_length=12.0, iterations=6,
                   where="section", keep_length=False, energy=True, refine_knots=False):
    """Apply point constraints to a closed section by the minimum strain-energy change of
    control points and weights (use_weights=False: control points only).

    energy=False leaves Modification.energy nan (a loop that does not report it saves
    the integral).
    keep_length: the section's perimeter stays as it was (to LENGTH_TOL): where the
    room is made at a joint whose girth is targeted, the girth the room adds is taken
    back where the change is cheapest, not by scaling the whole section down.
    refine_knots: where the change on the section's own knots fails (see MET, SPREAD,
    CHECK_SAMPLES), knots are inserted around the constraints (the section itself does
    not change) and the change made again: constraints a few mm apart then have poles
    of their own.  The result then has more poles than `curve`.
    A change that still fails is refused with LastWBError saying why."""
    if not constraints:
        return Modification(curve, 0.0, 0.0, float(curve.weights.min()), float(curve.weights.max()))
    n, dim = curve.poles.shape
    for c in constraints:
        if np.shape(c.displacement) != (dim,) or not np.all(np.isfinite(c.displacement)):
            raise LastWBError(where, f"constraint displacement must be {dim} finite numbers")
    if blend_length <= 0:
        raise LastWBError(where, f"blend length must be positive, got {blend_length}")
    args = (use_weights, blend_length, iterations, where, keep_length, energy)
    first = None
    try:
        m = _modify(curve, constraints, *args)
        first = _fault(curve, constraints, m, where)
        if first is None:
            return m
    except LastWBError as exc:
        if not refine_knots:
            raise
        first = exc
    if refine_knots:
        for step in REFINE_STEPS:
            finer = refine_around(curve, [c.u for c in constraints], step * blend_length,
                                  REFINE_REACH * blend_length)
            if finer is None:
                continue
            try:
                m = _modify(finer, constraints, *args)
            except LastWBError:
                continue
            if _fault(curve, constraints, m, where) is None:
                m.notes.append(f"{len(finer.poles) - n} knots inserted around the constraints")
                return m
    raise first


def _modify(curve, constraints, use_weights, blend_length, iterations, where, keep_length, energy):
    """The change itself (paper eq. 7, then the weight descent), unchecked."""
    n, dim = curve.poles.shape
    us = np.array([c.u for c in constraints])
    _, (p0, p1, p2) = _linear_maps(curve, us)
    targets = [(p0[i] + np.asarray(c.displacement, float), p1[i], p2[i]) for i, c in enumerate(constraints)]
    length = section_length(curve) if keep_length else None
    A, _ = _constraint_rows(curve, constraints, targets, length)
    if np.linalg.matrix_rank(A[:, :dim * n]) < len(A):
        raise LastWBError(where, f"{len(constraints)} constraints are too many or too close together "
                                 f"for a section of {n} poles")
    new = _pole_only(curve, constraints, targets, blend_length, length)
    if use_weights:
        new = _weights_descent(curve, new, constraints, targets, blend_length, iterations,
                               length=length)
    got = np.array([new.evaluate([c.u])[0] for c in constraints])
    residual = float(np.abs(got - np.array([t[0] for t in targets])).max())
    notes = []
    if keep_length:
        miss = section_length(new) - length
        if abs(miss) > LENGTH_TOL:
            notes.append(f"perimeter kept to {miss:+.3f} mm")
    e = strain_energy_change(curve, new, blend_length) if energy else float("nan")
    return Modification(new, residual, e, float(new.weights.min()), float(new.weights.max()), notes)


def _closest(curve, constraints):
    """The two constraints nearest each other along the girth: (mm apart, mm of change
    between them)."""
    if len(constraints) < 2:
        return None
    scale = section_length(curve) / curve.period          # parameter -> mm of girth
    us = np.array([c.u for c in constraints])
    d = np.abs(us[:, None] - us[None, :])
    d = np.minimum(d, curve.period - d) * scale
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    dd = np.linalg.norm(np.asarray(constraints[i].displacement) - constraints[j].displacement)
    return float(d[i, j]), float(dd)


def _fault(curve, constraints, m, where):
    """Why the change m of `curve` cannot be used (a LastWBError), or None."""
    def refuse(problem):
        pair = _closest(curve, constraints)
        near = (f"; the nearest constraints are {pair[0]:.1f} mm apart along the girth and ask "
                f"for changes {pair[1]:.1f} mm apart" if pair else "")
        return LastWBError(where, problem.format(near=near))

    if not (np.isfinite(m.curve.poles).all() and np.isfinite(m.curve.weights).all()):
        return refuse("the change is not finite{near}")
    if not m.residual <= MET:
        return refuse(f"the constraints are met only to {m.residual:.2g} mm{{near}}")
    u = curve.knots[0] + curve.period * np.arange(MOVE_SAMPLES) / MOVE_SAMPLES
    moved = float(np.linalg.norm(m.curve.evaluate(u) - curve.evaluate(u), axis=1).max())
    asked = max(float(np.linalg.norm(c.displacement)) for c in constraints)
    if moved > SPREAD * asked + SPREAD_MM:
        return refuse(f"a change of {asked:.1f} mm would move the section by {moved:.0f} mm "
                      f"elsewhere{{near}}: too close for a section of {len(m.curve.poles)} poles")
    if not curve_is_simple(m.curve, CHECK_SAMPLES):
        return refuse("the change would fold the section over itself (it would cross itself){near}")
    return None


def refine_around(curve, us, step, reach):
    """The same curve with knots inserted every `step` (parameter units, about mm of
    girth) within `reach` of each parameter in us, none nearer than step/4 to another
    knot.  Exact: the refined spline space holds the old curve, whose homogeneous
    coordinates are solved for in it by least squares (to rounding).  None if nothing
    could be inserted."""
    b = curve.basis
    t0, period = curve.knots[0], curve.period
    new = []
    for u in us:
        new.append(u + step * np.arange(-np.floor(reach / step), np.floor(reach / step) + 1))
    new = np.sort(np.mod(np.concatenate(new) - t0, period) + t0)
    gap = 0.25 * step
    kept = list(curve.knots)
    for x in new:
        d = np.abs(np.asarray(kept) - x)
        d = np.minimum(d, period - d)
        if d.min() >= gap:
            kept.append(x)
    if len(kept) == len(curve.knots):
        return None
    t = np.sort(np.array(kept))
    t = t[t < t0 + period - 1e-12]
    t = np.r_[t, t0 + period]
    fine = PeriodicBasis(t, curve.degree)
    w = np.linspace(0.05, 0.95, curve.degree + 3)
    uu = (t[:-1, None] + np.diff(t)[:, None] * w[None, :]).ravel()
    h = b.evaluate(curve.homogeneous, b.wrap(uu))
    ph = np.linalg.lstsq(fine.design(uu), h, rcond=None)[0]
    return ClosedNurbs(ph[:, :-1] / ph[:, -1:], t, curve.degree, ph[:, -1].copy())
