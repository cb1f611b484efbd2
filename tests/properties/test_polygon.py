"""The self-intersection check the property tests rely on, on polygons whose answer is known."""
import numpy as np

from .polygon import is_simple, self_intersections


def test_simple_and_crossing_polygons():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    assert is_simple(np.c_[np.cos(t), np.sin(t)])
    assert is_simple(np.c_[50 * np.cos(t), 0.5 * np.sin(t)])          # thin but simple
    eight = np.c_[np.sin(t), np.sin(t) * np.cos(t)]
    assert not is_simple(eight)
    # a bow tie crosses exactly once, between edges 0 and 2
    assert self_intersections([[0, 0], [1, 1], [1, 0], [0, 1]]) == [(0, 2)]
    # a tiny inward fold (a loop) on a circle is found
    r = 1 + 0.02 * np.exp(-((t - 1.0) / 0.01) ** 2) * np.sin(400 * t)
    loop = np.c_[r * np.cos(t), r * np.sin(t)]
    loop[100:103] = loop[[102, 101, 100]]
    assert not is_simple(loop)


def test_core_check_agrees_with_all_pairs():
    """core/polygon.py (k-d tree candidates, a star-shaped shortcut) finds exactly the
    crossings the all-pairs check here finds, on random, star-shaped, pinched and
    gap-bridged polygons."""
    from LastWorkbench.core import polygon as core
    rng = np.random.default_rng(11)
    for k in range(240):
        n = int(rng.integers(4, 80))
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        r = 5 + rng.uniform(0, 3, n)
        p = np.c_[r * np.cos(t), r * np.sin(t)]
        if k % 4 == 1:
            p = rng.uniform(0, 10, (n, 2))                          # random: mostly crossing
        elif k % 4 == 2:
            p[rng.integers(n)] *= rng.uniform(0, 3)                 # a spike, in or out
        elif k % 4 == 3 and n > 8:
            p[: n // 3] *= 0.2                                      # a long bridged gap
        want = set(self_intersections(p))
        assert {tuple(x) for x in core.self_intersections(p).tolist()} == want, k
        assert core.is_simple(p) == (not want), k
