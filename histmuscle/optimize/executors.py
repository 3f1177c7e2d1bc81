"""Executors for population evaluation: a local process pool, or a Dask cluster."""

from __future__ import annotations

import os
from concurrent.futures import Executor, ProcessPoolExecutor


def _single_thread_blas() -> None:
    # One BLAS thread per worker: with default threading and a second busy process, one
    # simulation ran 15x slower here (REFERENCE section 7).
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one): the default
    number of parallel simulations (CMA-ES evaluates a generation at once, and the result is
    the same for any number of workers)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def make_executor(workers: int = 1, dask_scheduler: str | None = None) -> Executor | None:
    """None for serial; a process pool for ``workers > 1``; Dask when a scheduler is given."""
    if dask_scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--dask-scheduler needs dask[distributed] installed") from None
        return Client(dask_scheduler).get_executor()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        return None
    return ProcessPoolExecutor(max_workers=workers, initializer=_single_thread_blas)
