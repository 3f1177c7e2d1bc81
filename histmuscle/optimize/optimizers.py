"""Optimisers behind one interface, chosen by name: ``sa`` and ``cmaes``.

- ``sa``: simulated annealing, ``scipy.optimize.dual_annealing`` (generalised SA of Tsallis &
  Stariolo with a local search; it covers what the paper used Goffe et al. 1994 for). SA is a
  single chain: its evaluations are sequential, so extra workers run independent chains
  (seeds ``seed, seed+1, ...``) that share the budget, and the best chain wins.
- ``cmaes``: CMA-ES (Hansen; the ``cma`` package), each generation's population evaluated in
  parallel through a ``concurrent.futures.Executor`` (a process pool, or Dask's
  ``client.get_executor()``).

Variables are scaled to [0, 1] between their bounds. Every evaluation goes through an
:class:`EvaluationLog`: a cache keyed by the exact variable vector, written atomically to a
checkpoint file after every evaluation batch (at most every ``checkpoint_interval_s`` seconds,
or sooner after ``checkpoint_every`` new evaluations), at the end, and when the run stops on
an error, Ctrl-C or SIGTERM. Resuming replays the optimiser from the start with the same seed;
the logged evaluations return instantly, so a resumed run follows the very same path and
reaches the same result as an uninterrupted one, and nothing computed is lost. A checkpoint
carries a fingerprint of what decides the result (method, budget, seed, bounds, start, step
size, and what the caller adds, e.g. the objective's settings) and a digest of its content;
resuming refuses a checkpoint whose fingerprint differs, naming what differs, or whose
content is damaged.

Seeds are integers in 0..2**32-1 (:data:`MAX_SEED`); every seed gives the same run each time
(CMA-ES and SA draw from :func:`numpy.random.default_rng` streams of the seed, not from the
global numpy state).
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histmuscle.io import run_dir

Objective = Callable[[np.ndarray], float]
OPTIMIZERS = ("sa", "cmaes")
MAX_SEED = 2**32 - 1
CHECKPOINT_FORMAT = 1
FAILED_VALUE = 1e12  # what a non-finite objective value is recorded as


class BudgetExhausted(Exception):
    """Raised inside an optimiser's loop when the evaluation budget is used up."""


class Interrupted(KeyboardInterrupt):
    """The run stopped on Ctrl-C or SIGTERM after saving its checkpoint."""


def check_seed(seed: object) -> int:
    """``seed`` as an int; ValueError unless it is an integer in 0..:data:`MAX_SEED`."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer in 0..{MAX_SEED}, got {seed!r}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"seed must be in 0..{MAX_SEED}, got {seed}")
    return int(seed)


def check_budget(budget: object) -> int:
    """``budget`` as an int; ValueError unless it is a positive integer."""
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ValueError(f"budget must be a positive integer, got {budget!r}")
    return int(budget)


def array_digest(*arrays: np.ndarray) -> str:
    """SHA-256 of float arrays' exact values (for fingerprints)."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _content_digest(fingerprint: Mapping[str, Any], xs: list, fs: list) -> str:
    return hashlib.sha256(json.dumps([fingerprint, xs, fs], sort_keys=True).encode()).hexdigest()


def _jsonable(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples as lists), for comparing fingerprints."""
    return json.loads(json.dumps(value))


def fingerprint_differences(saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """One line per entry that differs between two fingerprints."""
    lines = []
    for key in sorted(set(saved) | set(now)):
        a, b = saved.get(key, "<absent>"), now.get(key, "<absent>")
        if a != b:
            lines.append(f"{key}: {a!r} in the checkpoint, {b!r} now")
    return lines


class StopRequest:
    """Ctrl-C/SIGTERM as a request: the first signal asks the optimiser to stop at its next
    safe point (between evaluations), a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self.forced = False

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            self.forced = True
            raise Interrupted(f"signal {signum}")
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise Interrupted("stop requested")


class _SignalScope:
    """Install :class:`StopRequest`'s handler for SIGINT and SIGTERM (main thread only)."""

    def __init__(self, stop: StopRequest) -> None:
        self.stop, self.previous = stop, {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self.stop._handle)
        return self.stop

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


@dataclass
class EvaluationLog:
    """All evaluations so far (the cache), checkpointed atomically to ``path`` as JSON.

    ``history``: (evaluation, cost, best cost so far) of the distinct points the optimiser
    asked for in this run, in the order it asked (the cached ones of a resumed run included).
    """

    path: Path | None = None
    every: int = 50
    interval_s: float = 2.0
    fingerprint: dict[str, Any] = field(default_factory=dict)
    cache: dict[bytes, float] = field(default_factory=dict)
    history: list[tuple[int, float, float]] = field(default_factory=list)  # (n, cost, best)
    _xs: list[list[float]] = field(default_factory=list)
    _fs: list[float] = field(default_factory=list)
    _visited: set[bytes] = field(default_factory=set)
    _unsaved: int = 0
    _last_save: float = -math.inf
    _lock: threading.RLock = field(default_factory=threading.RLock)

    @classmethod
    def resume(
        cls,
        path: Path,
        every: int = 50,
        fingerprint: Mapping[str, Any] | None = None,
        n_variables: int | None = None,
        interval_s: float = 2.0,
    ) -> EvaluationLog:
        """Load a checkpoint written by a previous (possibly killed) run; ValueError naming
        the file if it is damaged or its fingerprint differs from ``fingerprint``."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no checkpoint to resume at {path}")
        fingerprint = _jsonable(dict(fingerprint or {}))
        try:
            saved = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"checkpoint {path} is damaged (not JSON: {exc})") from None
        if not isinstance(saved, dict) or not {"x", "f"} <= set(saved):
            raise ValueError(
                f"checkpoint {path} is not an optimiser checkpoint (a JSON object with "
                f"'x' and 'f' expected, found {type(saved).__name__})"
            )
        if saved.get("format") != CHECKPOINT_FORMAT or "fingerprint" not in saved:
            raise ValueError(
                f"checkpoint {path} has no fingerprint of the run that wrote it (another "
                "format or version), so it cannot be checked: delete it or run without resume"
            )
        if saved.get("digest") != _content_digest(
            saved["fingerprint"], xs := saved["x"], fs := saved["f"]
        ):
            raise ValueError(f"checkpoint {path} is damaged or was edited (digest mismatch)")
        differences = fingerprint_differences(saved["fingerprint"], fingerprint)
        if differences:
            raise ValueError(
                f"checkpoint {path} was written by another run; what differs:\n  "
                + "\n  ".join(differences)
                + "\nrun with the same arguments, or delete it / run without resume"
            )
        log = cls(path, every, interval_s, dict(fingerprint))
        try:
            xa = np.array(xs, dtype=float)
            fa = np.array(fs, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"checkpoint {path}: 'x' and 'f' must hold numbers") from None
        n = xa.shape[1] if xa.ndim == 2 else None
        if xa.ndim != 2 or fa.shape != (len(xa),) or (n_variables is not None and n != n_variables):
            raise ValueError(
                f"checkpoint {path}: 'x' must be {len(fs)} vectors of "
                f"{n_variables or 'equal'} numbers and 'f' one number each"
            )
        if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(fa))):
            raise ValueError(f"checkpoint {path} holds NaN or infinite values")
        for x, f in zip(xa, fa):
            log._record(x, float(f))
        log._last_save = time.monotonic()
        return log

    def lookup(self, x: np.ndarray) -> float | None:
        return self.cache.get(np.asarray(x, dtype=float).tobytes())

    def _record(self, x: np.ndarray, f: float) -> None:
        key = x.tobytes()
        if key in self.cache:
            return
        self.cache[key] = f
        self._xs.append(x.tolist())
        self._fs.append(f)

    def add(self, x: np.ndarray, f: float) -> None:
        """Record a new evaluation (for the cache and the checkpoint)."""
        with self._lock:
            n = len(self._fs)
            self._record(np.asarray(x, dtype=float), float(f))
            self._unsaved += len(self._fs) - n

    def visit(self, x: np.ndarray, f: float) -> None:
        """Note that the optimiser asked for ``x`` (its cost ``f``): extends the history the
        first time."""
        key = np.asarray(x, dtype=float).tobytes()
        with self._lock:
            if key in self._visited:
                return
            self._visited.add(key)
            best = min(f, self.history[-1][2]) if self.history else f
            self.history.append((len(self.history) + 1, f, best))

    def batch_done(self) -> None:
        """Save when there is something new and the last save is ``interval_s`` old (or
        ``every`` evaluations were added since)."""
        with self._lock:
            if self._unsaved and (
                self._unsaved >= self.every or time.monotonic() - self._last_save >= self.interval_s
            ):
                self._save()

    def save(self) -> None:
        with self._lock:
            self._save()

    def _save(self) -> None:
        if self.path is None:
            return
        content = {
            "format": CHECKPOINT_FORMAT,
            "fingerprint": self.fingerprint,
            "x": self._xs,
            "f": self._fs,
            "digest": _content_digest(self.fingerprint, self._xs, self._fs),
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        run_dir.write_text(self.path, json.dumps(content))
        self._unsaved = 0
        self._last_save = time.monotonic()

    @property
    def n(self) -> int:
        """Evaluations in the cache."""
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
        stop: StopRequest | None = None,
    ) -> None:
        self.fun, self.lower, self.span = fun, lower, upper - lower
        self.log, self.budget, self.executor, self.progress = log, budget, executor, progress
        self.t0, self.calls, self.last_report, self.stop = t0, 0, 0.0, stop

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
            for i, f in zip(todo, self._evaluate([xs[i] for i in todo])):
                known[i] = f
        for x, f in zip(xs, known):
            self.log.visit(x, f)
        self.calls += len(zs)
        self.log.batch_done()
        self._report()
        return [float(f) for f in known]

    def _evaluate(self, xs: list[np.ndarray]) -> list[float]:
        """Evaluate new points, each recorded in the log as soon as it is known (in the
        batch's order), so an interruption keeps every finished evaluation."""
        if self.stop is not None:
            self.stop.check()
        if self.executor is None or len(xs) == 1:
            out = []
            for x in xs:
                f = _clean(self.fun(x))
                if self.stop is not None and self.stop.forced:
                    # interrupted inside the objective: its value may be the interruption's
                    raise Interrupted("interrupted during an evaluation")
                self.log.add(x, f)
                out.append(f)
                if self.stop is not None and len(out) < len(xs):
                    self.stop.check()
            return out
        futures = [self.executor.submit(self.fun, x) for x in xs]
        try:
            pending = set(futures)
            while pending:
                _, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                if self.stop is not None:
                    self.stop.check()
                if pending and hasattr(self.executor, "check_alive"):
                    self.executor.check_alive()
            out = [_clean(fu.result()) for fu in futures]
            for x, f in zip(xs, out):
                self.log.add(x, f)
            return out
        except BaseException:
            for x, fu in zip(xs, futures):
                if fu.done() and not fu.cancelled() and fu.exception() is None:
                    self.log.add(x, _clean(fu.result()))
                fu.cancel()
            raise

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


def _clean(f: object) -> float:
    """An objective value as a float; a failed (non-finite) one is just bad."""
    f = float(f)
    return f if math.isfinite(f) else FAILED_VALUE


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
    fingerprint: Mapping[str, Any] | None = None,
    checkpoint_interval_s: float = 2.0,
) -> OptimizationResult:
    """Minimise ``fun`` over the box [lower, upper] with at most ``budget`` evaluations.

    ``fun`` must be picklable (a module-level function or object) when an executor is used.
    ``fingerprint``: what else decides ``fun``'s values (JSON-able), stored in the checkpoint
    beside :func:`run_fingerprint`'s entries; ``resume`` refuses a checkpoint whose
    fingerprint differs. Ctrl-C or SIGTERM (in the main thread) stops the run at the next
    evaluation, saves the checkpoint and raises :class:`Interrupted`; any other error saves
    it too.
    """
    log = open_log(
        x0,
        lower,
        upper,
        method,
        budget,
        seed,
        workers,
        checkpoint,
        resume,
        checkpoint_every,
        sigma0,
        popsize,
        fingerprint,
        checkpoint_interval_s,
    )
    x0, lower, upper = (np.asarray(a, dtype=float) for a in (x0, lower, upper))
    t0 = time.perf_counter()
    z0 = (x0 - lower) / (upper - lower)
    with _SignalScope(StopRequest()) as stop:
        try:
            if method == "cmaes":
                z, f = _cmaes(
                    _Scaled(fun, lower, upper, log, budget, executor, progress, t0, stop),
                    z0,
                    seed,
                    sigma0,
                    popsize,
                )
            else:
                z, f = _sa(
                    fun, lower, upper, log, budget, executor, workers, progress, t0, z0, seed, stop
                )
        finally:
            log.save()
    x = lower + np.clip(z, 0, 1) * (upper - lower)
    return OptimizationResult(
        x, f, len(log.history), log.history, time.perf_counter() - t0, method, seed
    )


def run_fingerprint(
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    method: str,
    budget: int,
    seed: int,
    workers: int,
    sigma0: float,
    popsize: int | None,
) -> dict[str, Any]:
    """The optimiser's part of a checkpoint's fingerprint."""
    fp: dict[str, Any] = {
        "method": method,
        "budget": budget,
        "seed": seed,
        "sigma0": float(sigma0),
        "popsize": popsize,
        "bounds": array_digest(lower, upper),
        "start": array_digest(x0),
    }
    if method == "sa":
        fp["chains"] = max(1, int(workers))  # one chain per worker: the count decides
    return fp


def open_log(
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    method: str = "cmaes",
    budget: int = 1000,
    seed: int = 0,
    workers: int = 1,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    checkpoint_every: int = 50,
    sigma0: float = 0.2,
    popsize: int | None = None,
    fingerprint: Mapping[str, Any] | None = None,
    checkpoint_interval_s: float = 2.0,
) -> EvaluationLog:
    """Check :func:`minimize`'s arguments and open its evaluation log (loading and checking
    the checkpoint when resuming); writes nothing."""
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
    budget, seed = check_budget(budget), check_seed(seed)
    if not (math.isfinite(sigma0) and sigma0 > 0):
        raise ValueError(f"sigma0 must be positive, got {sigma0!r}")
    fp = {**run_fingerprint(x0, lower, upper, method, budget, seed, workers, sigma0, popsize)}
    fp.update(dict(fingerprint or {}))
    fp = _jsonable(fp)
    path = Path(checkpoint) if checkpoint else None
    if resume and path:
        return EvaluationLog.resume(path, checkpoint_every, fp, x0.size, checkpoint_interval_s)
    return EvaluationLog(path, checkpoint_every, checkpoint_interval_s, fp)


def _cmaes(
    obj: _Scaled, z0: np.ndarray, seed: int, sigma0: float, popsize: int | None
) -> tuple[np.ndarray, float]:
    import cma

    rng = np.random.default_rng(seed)
    opts = {
        # cma seeds the global numpy state only with its default randn; this stream is the
        # run's own, for every seed (cma reads a seed 0 as "from the clock")
        "randn": lambda lam, n: rng.standard_normal((lam, n)),
        "seed": np.nan,
        "bounds": [0.0, 1.0],
        "verbose": -9,
        "maxfevals": obj.budget,
    }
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
    stop: StopRequest | None = None,
    first_chain: int = 0,
) -> tuple[np.ndarray, float]:
    from scipy.optimize import dual_annealing

    chains = max(1, int(workers))
    share = budget // chains

    def chain(k: int) -> tuple[np.ndarray, float]:
        obj = _Scaled(fun, lower, upper, log, share, None, progress if k == 0 else None, t0, stop)
        best = [z0.copy(), obj(z0)]

        def f(z: np.ndarray) -> float:
            v = obj(z)
            if v < best[1]:
                best[0], best[1] = np.array(z), v
            return v

        rng = np.random.default_rng([seed, first_chain + k])
        try:
            dual_annealing(f, [(0.0, 1.0)] * z0.size, x0=z0, maxfun=share - 1, seed=rng)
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
            obj_fun = _RemoteObjective(fun, executor, stop)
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
                seed,
                stop,
                k,
            )

        with ThreadPoolExecutor(chains) as pool:
            results = list(pool.map(remote_chain, range(chains)))
    return min(results, key=lambda r: r[1])


class _RemoteObjective:
    """Evaluate ``fun`` on an executor, one call at a time (for parallel SA chains)."""

    def __init__(self, fun: Objective, executor: Executor, stop: StopRequest | None) -> None:
        self.fun, self.executor, self.stop = fun, executor, stop

    def __call__(self, x: np.ndarray) -> float:
        future = self.executor.submit(self.fun, x)
        try:
            while not wait([future], timeout=0.5).done:
                if self.stop is not None:
                    self.stop.check()
                if hasattr(self.executor, "check_alive"):
                    self.executor.check_alive()
        except BaseException:
            future.cancel()
            raise
        return future.result()
