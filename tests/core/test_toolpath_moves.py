"""The samples of the joint-space moves bound the tool's depth over the whole move."""
import numpy as np
import pytest

from LastWorkbench.core.toolpath.moves import cover_moves, cover_path, spacing_for_margin, xyz


def test_spacing_gives_the_margin_on_a_straight_move():
    h = spacing_for_margin(3.0, 1e-3)
    assert abs(np.sqrt(9.0 + 0.25 * h * h) - 3.0 - 1e-3) < 1e-12
    # a pure z move of 10 mm (no A): pieces no longer than h, the margin at most 0.001
    k, t, e = cover_moves([0.0], [0.0], [20.0], [0.0], [10.0], [20.0], 3.0, h)
    assert len(k) == int(np.ceil(10.0 / h)) - 1 and np.all((t > 0) & (t < 1))
    assert 0.9e-3 < e[0] <= 1e-3


def test_samples_are_at_most_h_apart_along_every_move():
    rng = np.random.default_rng(1)
    a = np.cumsum(rng.uniform(0.0, 4.0, 200))
    z = np.cumsum(rng.uniform(0.0, 0.05, 200))
    R = 20.0 + np.cumsum(rng.normal(0.0, 0.3, 200))
    h = 0.155
    sa, sz, sR, e = cover_path(a, z, R, 3.0, h)
    P = xyz(sa, sz, sR)
    assert np.linalg.norm(np.diff(P, axis=0), axis=1).max() < h
    # every cutter location is one of the samples
    assert np.isin(np.round(a, 12), np.round(sa, 12)).all() and len(e) == len(sa)


@pytest.mark.parametrize("seed", range(6))
def test_the_samples_bound_the_depth_between_them(seed):
    """A round bump of the last (a sphere of 0.05 to 3 mm) anywhere just under a move,
    between two samples: the depth of the ball swept along the move into it, found on
    20,001 points of the move, is at most the samples' depth plus the margin."""
    rng = np.random.default_rng(seed)
    r = 3.0
    a0 = rng.uniform(0, 360)
    a1 = a0 + rng.uniform(0.5, 6.0)
    z0 = rng.uniform(0, 5)
    z1 = z0 + rng.uniform(-0.5, 0.5)
    R0 = rng.uniform(15, 40)
    R1 = R0 + rng.uniform(-2, 2)
    h = spacing_for_margin(r, 1e-3)
    k, t, e = cover_moves([a0], [z0], [R0], [a1], [z1], [R1], r, h)
    ts = np.r_[0.0, t, 1.0]
    lin = lambda tt: xyz(a0 + tt * (a1 - a0), z0 + tt * (z1 - z0), R0 + tt * (R1 - R0))
    S, dense = lin(ts), lin(np.linspace(0, 1, 20001))
    checked = 0
    for _ in range(60):
        i = rng.integers(len(ts) - 1)
        q = lin(np.array([ts[i] + rng.uniform(0, 1) * (ts[i + 1] - ts[i])]))[0]
        n = rng.normal(size=3)
        s, g = rng.uniform(0.05, 3.0), rng.uniform(0.0, 0.05)
        p = q + n / np.linalg.norm(n) * (r + s - g)      # the ball at q enters it by g
        near = np.linalg.norm(dense - p, axis=1).min()
        if near < r:                                      # swallowed whole: not a gouge
            continue
        swept = r + s - near
        bound = r + s - np.linalg.norm(S - p, axis=1).min() + e[0]
        assert g - 1e-9 <= swept <= bound + 1e-12
        assert bound - swept <= e[0] + 1e-12
        checked += 1
    assert checked > 40
