"""Drop-cutter queries spread over the machine's cores.

A cutter-location query is numpy work on small-to-middling arrays, which holds the GIL
for most of its time: two threads ran 40k queries of a 10 mm ball on a real last in
5.6 s against 6.0 s on one.  So big batches go to worker processes instead, forked once
the drop-cutter is built: they inherit its cell lists and seed trees (hundreds of MB)
without pickling, and only the query points and the radii travel.

Forking is for the command line and freecadcmd; the FreeCAD GUI keeps `workers=1` (a
forked Qt process is not safe to run).  Where fork is not available (Windows, macOS's
default) everything runs in this process.
"""
import multiprocessing as mp
import os

import numpy as np

_DROPS = {}      # registry the forked workers inherit: id -> drop-cutter


def _work(job):
    key, a, z, floor = job
    drop = _DROPS[key]
    stats = getattr(drop, "stats", None)
    before = dict(stats) if stats is not None else None
    R = drop.centre_radius(a, z, floor=floor)
    delta = None if stats is None else {k: stats[k] - before.get(k, 0) for k in stats}
    return R, delta


def default_workers():
    """Cores this process may use (the affinity mask, not the machine's count)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:
        return max(os.cpu_count() or 1, 1)


class ParallelDrop:
    """The drop-cutter interface (centre_radius with a scalar floor, tip_radius, r,
    axis, stats) of `drop`, with batches of at least `min_batch` points split over `workers` processes."""

    def __init__(self, drop, workers, min_batch=20_000):
        self.drop = drop
        self.r = drop.r
        self.axis = drop.axis
        self.workers = int(workers)
        self.min_batch = int(min_batch)
        self._pool = None
        if self.workers > 1 and "fork" in mp.get_all_start_methods():
            prepare = getattr(drop, "prepare", None)
            if prepare:
                prepare()                   # lazy state built once, before the fork
            self._key = id(self)
            _DROPS[self._key] = drop
            self._pool = mp.get_context("fork").Pool(self.workers)

    @property
    def stats(self):
        return getattr(self.drop, "stats", None)

    def centre_radius(self, a_deg, z, floor=-np.inf):
        a_deg, z = np.broadcast_arrays(np.asarray(a_deg, float), np.asarray(z, float))
        floor = float(floor)
        if self._pool is None or a_deg.size < self.min_batch:
            return self.drop.centre_radius(a_deg, z, floor=floor)
        shape = a_deg.shape
        a, zz = a_deg.ravel(), z.ravel()
        # a few chunks per worker, contiguous: the planner's points come in helix order,
        # and neighbouring points read the same cells
        parts = np.array_split(np.arange(a.size), 4 * self.workers)
        out = self._pool.map(_work, [(self._key, a[i], zz[i], floor) for i in parts])
        stats = self.stats
        for _, delta in out:
            if stats is not None and delta:
                for k, n in delta.items():
                    stats[k] = stats.get(k, 0) + n
        return np.concatenate([R for R, _ in out]).reshape(shape)

    def tip_radius(self, a_deg, z, floor=-np.inf):
        return self.centre_radius(a_deg, z, floor) - self.r

    def close(self):
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
            _DROPS.pop(self._key, None)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __getstate__(self):
        # a Toolpath may be copied or pickled: the copy runs in-process
        state = dict(self.__dict__)
        state["_pool"] = None
        return state
