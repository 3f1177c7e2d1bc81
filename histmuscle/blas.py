"""Linear algebra whose result does not depend on the machine.

OpenBLAS splits large products and factorisations over threads, and the split changes their
rounding: the standing posture solved with 2 threads differs from the 1-thread one by 1e-12,
and a jump simulated from it can take another step path (a random collapsing pattern: 29,000
steps against 186,000); IPOPT (with MUMPS on CasADi's own OpenBLAS) takes another path to
another local optimum (a small standing NLP: 97 iterations with 2 threads, 203 with 1).
Computations whose results are reported run with one BLAS thread.
"""

from __future__ import annotations

from threadpoolctl import OpenBLASController, register, threadpool_limits

__all__ = ["one_thread"]


class _CasadiOpenBLAS(OpenBLASController):
    """CasADi's bundled OpenBLAS (IPOPT's and MUMPS's), under its own file name."""

    filename_prefixes = ("libcasadi-tp-openblas",)


register(_CasadiOpenBLAS)


def one_thread() -> threadpool_limits:
    """Context manager: the BLAS and LAPACK libraries loaded so far on one thread inside, as
    before outside (a library loaded inside keeps its own setting: enter after it loads)."""
    return threadpool_limits(limits=1, user_api="blas")
