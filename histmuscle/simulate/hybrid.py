"""Integration of ODEs with discrete, event-updated states (hybrid systems).

History-dependent muscles carry discrete states (a stretch began, a stretch ended, the muscle
was deactivated). Between events they are constant and the continuous states follow an
ordinary (stiff) ODE, integrated by a scipy ``OdeSolver`` stepped by hand. After each accepted
step the switching functions are evaluated; where any changed sign, the first crossing is
located on the solver's dense output by bisection, the step is cut there, the discrete update
is applied and the solver restarts. Fixed stop times (corners of a prescribed protocol,
stimulation on/off) restart the solver too, so it never steps across a known discontinuity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy import integrate

Discrete = dict[str, np.ndarray]
_METHODS = {"LSODA": integrate.LSODA, "BDF": integrate.BDF, "Radau": integrate.Radau,
            "RK45": integrate.RK45}


@dataclass
class HybridSystem:
    """``rhs(t, y, d)``, ``switching(t, y, d)`` (1-D array or None), ``update(t, y, d)``."""

    rhs: Callable[[float, np.ndarray, Discrete], np.ndarray]
    switching: Callable[[float, np.ndarray, Discrete], np.ndarray | None]
    update: Callable[[float, np.ndarray, Discrete], tuple[np.ndarray, Discrete]]
    jac: Callable[[float, np.ndarray, Discrete], np.ndarray] | None = None


@dataclass
class HybridSolution:
    """States at the output times and, for each, the discrete state in force."""

    t: np.ndarray
    y: np.ndarray  # (n_t, n_y)
    discrete: list[Discrete]
    n_rhs: int = 0
    n_steps: int = 0
    n_events: int = 0
    event_times: list[float] = field(default_factory=list)


def integrate_hybrid(
    system: HybridSystem,
    y0: np.ndarray,
    d0: Discrete,
    t_eval: np.ndarray,
    tstops: tuple[float, ...] | list[float] = (),
    method: str = "LSODA",
    rtol: float = 1e-6,
    atol: float | np.ndarray = 1e-8,
    max_step: float = np.inf,
    max_events: int = 100_000,
) -> HybridSolution:
    """Integrate from ``t_eval[0]`` to ``t_eval[-1]``, returning the states at ``t_eval``."""
    if method not in _METHODS:
        raise ValueError(f"unknown integration method {method!r}; choose from {list(_METHODS)}")
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size < 2 or np.any(np.diff(t_eval) <= 0):
        raise ValueError("t_eval must be a strictly increasing array of at least 2 times")
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    stops = sorted({float(s) for s in tstops if t0 < s < t1} | {t1})
    n_rhs = [0]

    t, y = t0, np.array(y0, dtype=float)
    y, d = system.update(t, y, d0)
    out_y = np.empty((t_eval.size, y.size))
    out_d: list[Discrete] = [d] * t_eval.size
    out_y[0] = y
    k_out = 1  # next output index
    n_steps = n_events = 0
    event_times: list[float] = []

    def record(dense: Callable[[float], np.ndarray], t_hi: float) -> None:
        nonlocal k_out
        while k_out < t_eval.size and t_eval[k_out] <= t_hi:
            out_y[k_out] = dense(t_eval[k_out])
            out_d[k_out] = d
            k_out += 1

    for stop in stops:
        while t < stop:
            def fun(tt: float, yy: np.ndarray, _d: Discrete = d) -> np.ndarray:
                n_rhs[0] += 1
                return system.rhs(tt, yy, _d)

            kwargs: dict[str, Any] = {"rtol": rtol, "atol": atol, "max_step": max_step}
            if system.jac is not None and method in ("BDF", "Radau", "LSODA"):
                kwargs["jac"] = lambda tt, yy, _d=d: system.jac(tt, yy, _d)
            solver = _METHODS[method](fun, t, y, stop, **kwargs)
            g_prev = _signs(system.switching(t, y, d))
            switched = False
            while solver.status == "running":
                message = solver.step()
                n_steps += 1
                if solver.status == "failed":
                    raise RuntimeError(f"integration failed at t = {solver.t:.6g} s: {message}")
                if not np.all(np.isfinite(solver.y)):
                    raise FloatingPointError(f"non-finite state at t = {solver.t:.6g} s")
                g_new = _signs(system.switching(solver.t, solver.y, d))
                dense = solver.dense_output()
                if g_prev is not None and np.any(g_new != g_prev):
                    t_hi = _first_crossing(system, dense, d, g_prev, solver.t_old, solver.t)
                    record(dense, t_hi)
                    t, y = t_hi, dense(t_hi)
                    y, d = system.update(t, y, d)
                    n_events += 1
                    event_times.append(t)
                    if n_events > max_events:
                        raise RuntimeError(f"more than {max_events} discrete events: chattering?")
                    switched = True
                    break
                record(dense, solver.t)
                g_prev = g_new
            if not switched:
                t, y = stop, solver.y.copy()
                y, d = system.update(t, y, d)
    return HybridSolution(t_eval, out_y, out_d, n_rhs[0], n_steps, n_events, event_times)


def _signs(g: np.ndarray | None) -> np.ndarray | None:
    return None if g is None else np.asarray(g).ravel() > 0.0


def _first_crossing(
    system: HybridSystem,
    dense: Callable[[float], np.ndarray],
    d: Discrete,
    g_prev: np.ndarray,
    t_lo: float,
    t_hi: float,
) -> float:
    """Earliest time in (t_lo, t_hi] at which any switching function has changed sign."""
    tol = 1e-10 * max(1.0, abs(t_hi))
    while t_hi - t_lo > tol:
        mid = 0.5 * (t_lo + t_hi)
        if np.any(_signs(system.switching(mid, dense(mid), d)) != g_prev):
            t_hi = mid
        else:
            t_lo = mid
    return t_hi
