"""Optimisers behind one interface, chosen by name: ``sa`` and ``cmaes``.

- ``sa``: simulated annealing, ``scipy.optimize.dual_annealing`` (generalised SA of Tsallis &
  Stariolo with a local search; it covers what the paper used Goffe et al. 1994 for). SA is a
  single chain: its evaluations are sequential, so extra workers run independent chains
  (seeds ``seed, seed+1, ...``) that share the budget, and the best chain wins.
- ``cmaes``: CMA-ES (Hansen; the ``cma`` package), each generation's population evaluated in
  parallel through a ``concurrent.futures.Executor`` (a process pool, or Dask's
  ``client.get_executor()``).

Variables are scaled to [0, 1] between their bounds. Every evaluation goes through an
:class:`EvaluationLog`: a cache keyed by the exact variable vector, written to a checkpoint file
every N evaluations. Resuming replays the optimiser from the start with the same seed; the
logged evaluations return instantly, so a resumed run follows the very same path and reaches the
same result as an uninterrupted one, and nothing computed is lost.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Objective = Callable[[np.ndarray], float]
OPTIMIZERS = ("sa", "cmaes")


class BudgetExhausted(Exception):
    """Raised inside an optimiser's loop when the evaluation budget is used up."""


@dataclass
class EvaluationLog:
    """All evaluations so far (the cache), checkpointed to ``path`` as JSON."""

    path: Path | None = None
    every: int = 50
    cache: dict[bytes, float] = field(default_factory=dict)
    history: list[tuple[int, float, float]] = field(default_factory=list)  # (n, cost, best)
    _xs: list[list[float]] = field(default_factory=list)
    _fs: list[float] = field(default_factory=list)
    _unsaved: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @classmethod
    def resume(cls, path: Path, every: int = 50) -> EvaluationLog:
        """Load a checkpoint written by a previous (possibly killed) run."""
        if not path.is_file():
            raise FileNotFoundError(f"no checkpoint to resume at {path}")
        saved = json.loads(path.read_text())
        log = cls(path, every)
        for x, f in zip(saved["x"], saved["f"]):
            log._add(np.asarray(x, dtype=float), float(f))
        return log

    def lookup(self, x: np.ndarray) -> float | None:
        return self.cache.get(np.asarray(x, dtype=float).tobytes())

    def _add(self, x: np.ndarray, f: float) -> None:
        self.cache[x.tobytes()] = f
        self._xs.append(x.tolist())
        self._fs.append(f)
        best = min(f, self.history[-1][2]) if self.history else f
        self.history.append((len(self._fs), f, best))

    def add(self, x: np.ndarray, f: float) -> None:
        with self._lock:
            self._add(np.asarray(x, dtype=float), float(f))
            self._unsaved += 1
            if self._unsaved >= self.every:
                self._save()

    def save(self) -> None:
        with self._lock:
            self._save()

    def _save(self) -> None:
        if self.path is None:
            return
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"x": self._xs, "f": self._fs}))
        os.replace(tmp, self.path)  # atomic: a kill never leaves a half-written checkpoint
        self._unsaved = 0

    @property
    def n(self) -> int:
        return len(self._fs)


@dataclass
class OptimizationResult:
    x: np.ndarray
    cost: float
    n_evaluations: int
    history: list[tuple[int, float, float]]
    wall_time_s: float
    method: str
    seed: int


class _Scaled:
    """The objective on [0, 1]^n variables, cached, counted and budgeted."""

    def __init__(
        self,
        fun: Objective,
        lower: np.ndarray,
        upper: np.ndarray,
        log: EvaluationLog,
        budget: int,
        executor: Executor | None,
        progress: Callable[[str], None] | None,
        t0: float,
    ) -> None:
        self.fun, self.lower, self.span = fun, lower, upper - lower
        self.log, self.budget, self.executor, self.progress = log, budget, executor, progress
        self.t0, self.calls, self.last_report = t0, 0, 0.0

    def physical(self, z: np.ndarray) -> np.ndarray:
        return self.lower + np.clip(z, 0.0, 1.0) * self.span

    def batch(self, zs: Sequence[np.ndarray]) -> list[float]:
        """Costs of a population (in parallel when there is an executor)."""
        if self.calls + len(zs) > self.budget:
            raise BudgetExhausted
        xs = [self.physical(np.asarray(z, dtype=float)) for z in zs]
        known = [self.log.lookup(x) for x in xs]
        todo = [i for i, f in enumerate(known) if f is None]
        if todo:
            todo_x = [xs[i] for i in todo]
            if self.executor is not None and len(todo) > 1:
                new = list(self.executor.map(self.fun, todo_x))
            else:
                new = [self.fun(x) for x in todo_x]
            for i, f in zip(todo, new):
                f = float(f) if math.isfinite(f) else 1e12  # a failed simulation is just bad
                known[i] = f
        for x, f in zip(xs, known):
            if self.log.lookup(x) is None:
                self.log.add(x, f)
        self.calls += len(zs)
        self._report()
        return [float(f) for f in known]

    def __call__(self, z: np.ndarray) -> float:
        return self.batch([z])[0]

    def _report(self) -> None:
        if self.progress is None:
            return
        now = time.perf_counter()
        if now - self.last_report < 2.0 and self.calls < self.budget:
            return
        self.last_report = now
        rate = self.calls / max(now - self.t0, 1e-9)
        left = (self.budget - self.calls) / rate if rate > 0 else float("nan")
        best = self.log.history[-1][2] if self.log.history else float("nan")
        self.progress(
            f"evaluations {self.calls}/{self.budget}  best cost {best:.6g}  "
            f"{rate:.1f} eval/s  ~{left:.0f} s left"
        )


def minimize(
    fun: Objective,
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    method: str = "cmaes",
    budget: int = 1000,
    seed: int = 0,
    executor: Executor | None = None,
    workers: int = 1,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    checkpoint_every: int = 50,
    sigma0: float = 0.2,
    popsize: int | None = None,
    progress: Callable[[str], None] | None = print,
) -> OptimizationResult:
    """Minimise ``fun`` over the box [lower, upper] with at most ``budget`` evaluations.

    ``fun`` must be picklable (a module-level function or object) when an executor is used.
    """
    if method not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {method!r}; choose from {list(OPTIMIZERS)}")
    x0, lower, upper = (np.asarray(a, dtype=float) for a in (x0, lower, upper))
    if not (x0.shape == lower.shape == upper.shape and x0.ndim == 1):
        raise ValueError("x0, lower and upper must be 1-D arrays of the same length")
    if np.any(~np.isfinite(lower)) or np.any(~np.isfinite(upper)) or np.any(upper <= lower):
        bad = int(np.argmax(~(upper > lower)))
        raise ValueError(f"bounds must be finite with lower < upper (variable {bad})")
    if np.any((x0 < lower) | (x0 > upper)):
        outside = int(np.argmax((x0 < lower) | (x0 > upper)))
        raise ValueError(f"x0 outside the bounds at variable {outside}")
    if budget < 1 or not isinstance(budget, int):
        raise ValueError(f"budget must be a positive integer, got {budget!r}")
    path = Path(checkpoint) if checkpoint else None
    log = (
        EvaluationLog.resume(path, checkpoint_every)
        if resume and path
        else EvaluationLog(path, checkpoint_every)
    )
    t0 = time.perf_counter()
    z0 = (x0 - lower) / (upper - lower)
    if method == "cmaes":
        z, f = _cmaes(
            _Scaled(fun, lower, upper, log, budget, executor, progress, t0),
            z0,
            seed,
            sigma0,
            popsize,
        )
    else:
        z, f = _sa(fun, lower, upper, log, budget, executor, workers, progress, t0, z0, seed)
    log.save()
    x = lower + np.clip(z, 0, 1) * (upper - lower)
    return OptimizationResult(x, f, log.n, log.history, time.perf_counter() - t0, method, seed)


def _cmaes(
    obj: _Scaled, z0: np.ndarray, seed: int, sigma0: float, popsize: int | None
) -> tuple[np.ndarray, float]:
    import cma

    opts = {"seed": seed + 1, "bounds": [0.0, 1.0], "verbose": -9, "maxfevals": obj.budget}
    if popsize:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(z0, sigma0, opts)
    best_z, best_f = z0.copy(), obj(z0)
    try:
        while not es.stop():
            zs = es.ask()
            fs = obj.batch(zs)
            es.tell(zs, fs)
            i = int(np.argmin(fs))
            if fs[i] < best_f:
                best_z, best_f = np.array(zs[i]), fs[i]
    except BudgetExhausted:
        pass
    return best_z, best_f


def _sa(
    fun: Objective,
    lower: np.ndarray,
    upper: np.ndarray,
    log: EvaluationLog,
    budget: int,
    executor: Executor | None,
    workers: int,
    progress: Callable[[str], None] | None,
    t0: float,
    z0: np.ndarray,
    seed: int,
) -> tuple[np.ndarray, float]:
    from scipy.optimize import dual_annealing

    chains = max(1, int(workers))
    share = budget // chains

    def chain(k: int) -> tuple[np.ndarray, float]:
        obj = _Scaled(fun, lower, upper, log, share, None, progress if k == 0 else None, t0)
        best = [z0.copy(), obj(z0)]

        def f(z: np.ndarray) -> float:
            v = obj(z)
            if v < best[1]:
                best[0], best[1] = np.array(z), v
            return v

        try:
            dual_annealing(f, [(0.0, 1.0)] * z0.size, x0=z0, maxfun=share - 1, seed=seed + k)
        except BudgetExhausted:
            pass
        return best[0], best[1]

    if chains == 1 or executor is None:
        results = [chain(k) for k in range(chains)]
    else:
        # Each chain runs in the caller (cheap optimiser logic) but evaluates in order; the
        # chains themselves are independent, so they advance in threads over the executor.
        from concurrent.futures import ThreadPoolExecutor

        def remote_chain(k: int) -> tuple[np.ndarray, float]:
            obj_fun = _RemoteObjective(fun, executor)
            return _sa(
                obj_fun,
                lower,
                upper,
                log,
                share,
                None,
                1,
                progress if k == 0 else None,
                t0,
                z0,
                seed + k,
            )

        with ThreadPoolExecutor(chains) as pool:
            results = list(pool.map(remote_chain, range(chains)))
    return min(results, key=lambda r: r[1])


class _RemoteObjective:
    """Evaluate ``fun`` on an executor, one call at a time (for parallel SA chains)."""

    def __init__(self, fun: Objective, executor: Executor) -> None:
        self.fun, self.executor = fun, executor

    def __call__(self, x: np.ndarray) -> float:
        return self.executor.submit(self.fun, x).result()
