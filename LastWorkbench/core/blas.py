"""One BLAS thread for the pipeline's many small dense problems.

The fit (3.1) and the local modification (4.2) solve hundreds of systems of 30-150
unknowns.  OpenBLAS (Debian's libblas alternative) hands each one to all cores, and the
thread hand-over costs more than the solve: on 2 cores a single thread runs 4.2 twice
as fast.  threadpoolctl (Debian's python3-threadpoolctl) sets the limit for the
duration of a stage and restores it after; without it, nothing changes.
"""
import contextlib


def small_problems():
    """Context manager: BLAS single-threaded inside."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                     # pragma: no cover - the Makefile installs it
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")
