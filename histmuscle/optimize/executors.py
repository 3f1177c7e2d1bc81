"""Executors for population evaluation: a local process pool, or a Dask cluster.

The pool's workers die with the process that started them (Linux: ``PR_SET_PDEATHSIG``;
elsewhere a thread that watches the parent's pid), ignore Ctrl-C (the parent handles it and
stops them) and run one BLAS thread each. A Dask run fails with a clear error when the
scheduler cannot be reached or has no worker for a while.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor

PR_SET_PDEATHSIG = 1
CONNECT_TIMEOUT_S = 30.0
NO_WORKER_TIMEOUT_S = 60.0


def _exit_when_orphaned(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(0.5)


def _worker_init(parent_pid: int) -> None:
    """Pool worker set-up: die with the parent, leave Ctrl-C to it, one BLAS thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    # One BLAS thread per worker: with default threading and a second busy process, one
    # simulation ran 15x slower on a 2-core machine.
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"


class LocalPool(ProcessPoolExecutor):
    """A process pool whose workers die with this process; :meth:`terminate` stops them
    without waiting for the running tasks."""

    def __init__(self, max_workers: int) -> None:
        super().__init__(max_workers=max_workers, initializer=_worker_init, initargs=(os.getpid(),))

    def terminate(self) -> None:
        processes = list((self._processes or {}).values())
        self.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=5.0)


class DaskExecutor(Executor):
    """``client.get_executor()`` of a Dask scheduler, with a connection timeout and a check
    that some worker is alive (:meth:`check_alive`, called while waiting for results)."""

    def __init__(
        self,
        address: str,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        no_worker_timeout_s: float = NO_WORKER_TIMEOUT_S,
    ) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--dask-scheduler needs dask[distributed] installed") from None
        self.address, self.no_worker_timeout_s = address, float(no_worker_timeout_s)
        try:
            self.client = Client(address, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise RuntimeError(
                f"no Dask scheduler reachable at {address!r} within {connect_timeout_s:g} s "
                f"({type(exc).__name__}: {exc})"
            ) from None
        self._executor = self.client.get_executor()
        self._no_worker_since: float | None = None
        self._last_check = -float("inf")

    def submit(self, fn, /, *args, **kwargs) -> Future:
        return self._executor.submit(fn, *args, **kwargs)

    def check_alive(self) -> None:
        """RuntimeError if the scheduler is gone or has had no worker for
        ``no_worker_timeout_s``."""
        now = time.monotonic()
        if now - self._last_check < 1.0:
            return
        self._last_check = now
        try:
            n = len(self.client.nthreads())
        except Exception as exc:  # comm errors of every kind: the scheduler is gone
            raise RuntimeError(
                f"lost the Dask scheduler at {self.address!r} ({type(exc).__name__}: {exc})"
            ) from None
        if n:
            self._no_worker_since = None
            return
        if self._no_worker_since is None:
            self._no_worker_since = now
        elif now - self._no_worker_since > self.no_worker_timeout_s:
            raise RuntimeError(
                f"the Dask scheduler at {self.address!r} has had no worker for "
                f"{self.no_worker_timeout_s:g} s"
            )

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        try:
            self._executor.shutdown(wait=wait)
        finally:
            self.client.close()

    def terminate(self) -> None:
        self.shutdown(wait=False)


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one): the default
    number of parallel simulations (CMA-ES evaluates a generation at once, and the result is
    the same for any number of workers)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def make_executor(workers: int = 1, dask_scheduler: str | None = None) -> Executor | None:
    """None for serial; a :class:`LocalPool` for ``workers > 1``; a :class:`DaskExecutor`
    when a scheduler is given."""
    if dask_scheduler:
        return DaskExecutor(dask_scheduler)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if workers == 1:
        return None
    return LocalPool(workers)
