"""Closed (periodic) B-spline and NURBS curves on top of scipy's B-spline machinery.

scipy builds design matrices for open knot vectors; a periodic curve is the open one on
the knot vector extended by `degree` knots at each end, with its first `degree`
coefficients tied to its last ones.  The fold matrix F does that tying, so every matrix
the paper needs (data rows N, derivative rows N' N'', the bending Gram matrix L) comes
from one place and the fit (3.1) and the local modification (4.2) share it.

Convention (the same as FreeCAD/OCCT's periodic BSplineCurve, pole order included): knots
t_0 < ... < t_n with t_n = t_0 + period, all of multiplicity 1, and n poles.
"""
import numpy as np
from scipy.interpolate import BSpline

try:   # scipy's own Cython kernels behind BSpline; skipping the Python wrappers is what
    # makes a section fit ~1 ms.  Fallbacks below use only the public API.
    from scipy.interpolate import _bspl as _kernels
    _kernels.evaluate_spline, _kernels._make_design_matrix   # noqa: B018
except (ImportError, AttributeError):   # pragma: no cover - other scipy builds
    _kernels = None


class PeriodicBasis:
    """The n periodic B-spline basis functions of one knot vector and degree."""

    def __init__(self, knots, degree=3):
        t = np.asarray(knots, dtype=float)
        if t.ndim != 1 or len(t) < degree + 2 or np.any(np.diff(t) <= 0):
            raise ValueError("periodic knots must be strictly increasing, at least degree+2 of them")
        self.knots = t
        self.degree = k = int(degree)
        self.n = n = len(t) - 1
        self.period = t[-1] - t[0]
        inner = t[:-1] - t[0]
        # extended knot vector: k knots wrapped in front, k+1 wrapped behind
        self.ext = np.concatenate([inner[n - k:] - self.period, inner, inner[:k + 1] + self.period]) + t[0]
        fold = np.zeros((n + k, n))
        fold[np.arange(n + k), np.arange(n + k) % n] = 1.0   # OCCT's pole order
        self.fold = fold
        self._fold_rows = np.arange(n + k) % n            # fold @ c, as a gather
        self._deriv_ops = {0: np.eye(n + k)}
        self._gram = {}

    # -- parameters ---------------------------------------------------------------
    def wrap(self, u):
        """Map parameters into [t_0, t_n)."""
        t0 = self.knots[0]
        return t0 + np.mod(np.asarray(u, dtype=float) - t0, self.period)

    def span_index(self, u):
        """Index s of the knot span [t_s, t_s+1) holding each (wrapped) parameter."""
        return np.clip(np.searchsorted(self.knots, self.wrap(u), side="right") - 1, 0, self.n - 1)

    # -- matrices -----------------------------------------------------------------
    def _derivative_operator(self, d):
        """Matrix taking extended coefficients to those of the d-th derivative spline."""
        if d not in self._deriv_ops:
            prev = self._derivative_operator(d - 1)
            t = self.ext[d - 1:len(self.ext) - d + 1]
            p = self.degree - d + 1
            rows = len(t) - p - 2
            op = np.zeros((rows, rows + 1))
            scale = p / (t[p + 1:p + 1 + rows] - t[1:1 + rows])
            op[np.arange(rows), np.arange(rows)] = -scale
            op[np.arange(rows), np.arange(rows) + 1] = scale
            self._deriv_ops[d] = op @ prev
        return self._deriv_ops[d]

    def design(self, u, deriv=0):
        """Rows N^(deriv)_i(u): (len(u), n) so that C^(deriv)(u) = design(u) @ poles."""
        u = self.wrap(np.atleast_1d(u))
        p = self.degree - deriv
        if p < 0:
            return np.zeros((len(u), self.n))
        if deriv == 0:                    # the hot path of the fit
            data, cols = self.design_rows(u)
            out = np.zeros((len(u), self.n))
            out[np.arange(len(u))[:, None], cols] = data   # folded columns of a row differ
            return out
        if _kernels is not None:
            # the spline whose coefficient columns are the fold: column j is N_j itself
            out = np.empty((len(u), self.n))
            _kernels.evaluate_spline(self.ext, self.fold, self.degree, u, deriv, False, out)
            return out
        t = self.ext[deriv:len(self.ext) - deriv]
        a = BSpline.design_matrix(u, t, p).toarray()
        return a @ self._derivative_operator(deriv) @ self.fold

    def design_rows(self, u):
        """The degree+1 non-zero basis values of each wrapped parameter and their columns."""
        k, m = self.degree, len(u)
        if _kernels is not None:
            idx = np.empty(m * (k + 1), dtype=np.int32)
            data, idx = _kernels._make_design_matrix(u, self.ext, k, False, idx)
        else:
            dm = BSpline.design_matrix(u, self.ext, k)
            data, idx = dm.data, dm.indices
        return np.asarray(data).reshape(m, k + 1), np.asarray(idx).reshape(m, k + 1) % self.n

    def evaluate(self, coefficients, u, deriv=0):
        """sum_i c_i N^(deriv)_i(u) for periodic coefficients (n, dim), u already wrapped."""
        return self.evaluate_upto(coefficients, u, deriv, only_last=True)[0]

    def evaluate_upto(self, coefficients, u, deriv, only_last=False):
        """[sum_i c_i N^(d)_i(u) for d = 0..deriv] (or the last one alone): the periodic
        coefficients are unfolded once for all derivatives."""
        c = np.ascontiguousarray(np.asarray(coefficients, float)[self._fold_rows])
        ds = (deriv,) if only_last else range(deriv + 1)
        if _kernels is None:
            s = BSpline(self.ext, c, self.degree)
            return [s(u, d) for d in ds]
        out = []
        for d in ds:
            o = np.empty((len(u), c.shape[1]))
            _kernels.evaluate_spline(self.ext, c, self.degree, u, d, False, o)
            out.append(o)
        return out

    def gram(self, deriv=2):
        """L_ij = integral over one period of N^(deriv)_i N^(deriv)_j (exact Gauss quadrature)."""
        if deriv not in self._gram:
            self._gram[deriv] = self._gram_matrix(deriv)
        return self._gram[deriv]

    def _gram_matrix(self, deriv):
        g, w = np.polynomial.legendre.leggauss(self.degree + 1)
        a, b = self.knots[:-1], self.knots[1:]
        u = ((b - a)[:, None] * (g[None, :] + 1) / 2 + a[:, None]).ravel()
        wt = ((b - a)[:, None] * w[None, :] / 2).ravel()
        rows = self.design(u, deriv)   # Gauss points are inside spans: no knot ambiguity
        return rows.T @ (rows * wt[:, None])


class ClosedNurbs:
    """A closed NURBS curve: poles (n, dim), weights (n,), periodic knots (n+1,)."""

    def __init__(self, poles, knots, degree=3, weights=None):
        self.poles = np.asarray(poles, dtype=float)
        self.basis = PeriodicBasis(knots, degree)
        if len(self.poles) != self.basis.n:
            raise ValueError(f"{len(self.poles)} poles for {self.basis.n} periodic spans")
        self.weights = np.ones(len(self.poles)) if weights is None else np.asarray(weights, dtype=float)

    knots = property(lambda self: self.basis.knots)
    degree = property(lambda self: self.basis.degree)
    period = property(lambda self: self.basis.period)

    def spline(self):
        """scipy BSpline of the homogeneous coordinates: fast evaluation, no matrices."""
        return BSpline(self.basis.ext, self.basis.fold @ self.homogeneous, self.degree)

    @property
    def homogeneous(self):
        """Control vertices eps_i = (w_i d_i, w_i) of the paper's eq. (4)."""
        return np.hstack([self.poles * self.weights[:, None], self.weights[:, None]])

    def evaluate(self, u, deriv=0):
        """Points (deriv=0) or exact derivatives up to 2 of the rational curve at u."""
        return self.evaluate_all(u, deriv)[-1]

    def evaluate_all(self, u, deriv=0):
        """[point, first derivative, ...] up to `deriv` (at most 2) of the rational curve
        at u, from one pass over the homogeneous spline."""
        if deriv > 2:
            raise ValueError("derivatives up to 2 only")
        u = self.basis.wrap(np.atleast_1d(u))
        rows = self.basis.evaluate_upto(self.homogeneous, u, deriv)
        w0 = rows[0][:, -1:]
        out = [rows[0][:, :-1] / w0]
        if deriv >= 1:
            out.append((rows[1][:, :-1] - rows[1][:, -1:] * out[0]) / w0)
        if deriv >= 2:
            out.append((rows[2][:, :-1] - 2 * rows[1][:, -1:] * out[1] - rows[2][:, -1:] * out[0]) / w0)
        return out

    def sample(self, count):
        """count points evenly spaced in parameter, seam first."""
        return self.evaluate(self.knots[0] + self.period * np.arange(count) / count)

    def to_dict(self):
        """Plain data in FreeCAD's buildFromPolesMultsKnots convention."""
        return {
            "degree": self.degree,
            "periodic": True,
            "knots": self.knots.tolist(),
            "mults": [1] * len(self.knots),
            "poles": self.poles.tolist(),
            "weights": self.weights.tolist(),
        }

    @classmethod
    def from_dict(cls, d):
        if any(m != 1 for m in d["mults"]):
            raise ValueError("only simple knots are supported for closed sections")
        return cls(d["poles"], d["knots"], d["degree"], d["weights"])
