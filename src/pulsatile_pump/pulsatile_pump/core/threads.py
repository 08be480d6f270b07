"""One BLAS thread for the per-period update: small matrices, steady timing.

The learning step works on 50 x 50 to 500 x 50 matrices. A multi-threaded BLAS (OpenBLAS
starts one thread per core) spends more on waking and syncing its threads than on the
arithmetic at that size, and on a 2-core machine shared with the other nodes its threads
wait for each other: the update's worst case was 2-3 times its 99th percentile. One thread
makes it steady (measured in bench/control.py and bench/ilc_seeds.py).
"""

from __future__ import annotations

_LIMITER: object | None = None  # kept alive: the limit holds while the object exists


def limit_blas_threads(threads: int = 1) -> str:
    """Limit the BLAS/LAPACK thread pools of this process; returns a line for the log."""
    global _LIMITER
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return ("threadpoolctl is not installed (pip install threadpoolctl): the BLAS keeps its "
                "default thread count and the update time varies more")
    _LIMITER = threadpool_limits(limits=int(threads), user_api="blas")
    return f"BLAS limited to {int(threads)} thread(s) (threadpoolctl)"
