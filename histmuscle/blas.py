"""Linear algebra whose result does not depend on the machine.

OpenBLAS splits large products and factorisations over threads, and the split changes their
rounding: the standing posture solved with 2 threads differs from the 1-thread one by 1e-12,
and a jump simulated from it can take another step path (a random collapsing pattern: 29,000
steps against 186,000). Computations whose results are reported run with one BLAS thread.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["one_thread"]


def one_thread() -> threadpool_limits:
    """Context manager: BLAS and LAPACK on one thread inside, as before outside."""
    return threadpool_limits(limits=1, user_api="blas")
