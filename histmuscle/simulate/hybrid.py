"""Integration of ODEs with discrete, event-updated states (hybrid systems).

History-dependent muscles carry discrete states (a stretch began, a stretch ended, the muscle
was deactivated). Between events they are constant and the continuous states follow an
ordinary (stiff) ODE, integrated by a scipy ``OdeSolver`` stepped by hand. After each accepted
step the switching functions are evaluated; where any changed sign, the first crossing is
located on the solver's dense output by bisection, the step is cut there, the discrete update
is applied and the solver restarts. Fixed stop times (corners of a prescribed protocol,
stimulation on/off) restart the solver too, so it never steps across a known discontinuity.

Options for expensive stiff systems (off by default): ``skip_null_events`` keeps stepping with
the same solver when the discrete update at a crossing changes neither ``y`` nor ``d`` (a
switching function crossed but the rule left the state as it was: nothing to restart for), or
changes only entries of ``d`` that the right-hand side ignores (``HybridSystem.same_dynamics``:
the update is applied, counted as an event, and the solver keeps going);
``warm_restart`` starts the solver after an event with the last step size and the last
Jacobian (recomputed by the solver only if its Newton iteration fails) instead of a cold start
that selects a tiny first step and evaluates a fresh Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import integrate

Discrete = dict[str, np.ndarray]
_METHODS = {
    "LSODA": integrate.LSODA,
    "BDF": integrate.BDF,
    "Radau": integrate.Radau,
    "RK45": integrate.RK45,
}


@dataclass
class HybridSystem:
    """``rhs(t, y, d)``, ``switching(t, y, d)`` (1-D array or None), ``update(t, y, d)``;
    optional ``same_dynamics(d1, d2)``: True if ``rhs(t, y, d1) == rhs(t, y, d2)`` for all
    ``(t, y)`` (lets ``skip_null_events`` keep the solver across such an update)."""

    rhs: Callable[[float, np.ndarray, Discrete], np.ndarray]
    switching: Callable[[float, np.ndarray, Discrete], np.ndarray | None]
    update: Callable[[float, np.ndarray, Discrete], tuple[np.ndarray, Discrete]]
    jac: Callable[[float, np.ndarray, Discrete], np.ndarray] | None = None
    same_dynamics: Callable[[Discrete, Discrete], bool] | None = None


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
    # Watched events (``events=`` of :func:`integrate_hybrid`): crossing times of each, and the
    # time at which a terminal one stopped the integration (None if it ran to the end).
    t_events: list[list[float]] = field(default_factory=list)
    t_terminal: float | None = None
    n_null_events: int = 0  # crossings whose update changed nothing (``skip_null_events``)
    n_restarts: int = 0  # solver (re)starts: events that changed the dynamics, and stops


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
    events: tuple[Callable[[float, np.ndarray, Discrete], float], ...] | list = (),
    skip_null_events: bool = False,
    warm_restart: bool = False,
    crossing: str = "bisection",
    coalesce_s: float = 0.0,
) -> HybridSolution:
    """Integrate from ``t_eval[0]`` to ``t_eval[-1]``, returning the states at ``t_eval``.

    ``events``: optional watched scalar functions ``g(t, y, d)`` (as in ``solve_ivp``: an
    attribute ``direction`` of -1 / +1 / 0 selects falling / rising / any crossings, and
    ``terminal = True`` stops the integration at the first crossing). Crossings are located by
    bisection on the dense output after each accepted step; their times are in ``t_events``.
    After a terminal crossing at ``t_terminal`` the returned ``t``/``y``/``discrete`` hold the
    output times up to it, with the state at ``t_terminal`` appended as the last row.

    ``method``: a scipy method name (:data:`_METHODS`).
    ``skip_null_events`` / ``warm_restart``: see the module docstring. ``crossing``:
    ``"bisection"`` or ``"illinois"`` (regula falsi on the switching values, bracketing to the
    same tolerance in a few evaluations instead of ~30). ``coalesce_s``: crossings that follow
    the first one within this time are handled by the same update, ``coalesce_s`` after it
    (the two legs of a symmetric jump cross within rounding of each other: one event, not two).
    """
    if crossing not in ("bisection", "illinois"):
        raise ValueError(f"unknown crossing locator {crossing!r}; 'bisection' or 'illinois'")
    regula_falsi = crossing == "illinois"
    if method not in _METHODS:
        raise ValueError(f"unknown integration method {method!r}; choose from {list(_METHODS)}")
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size < 2 or np.any(np.diff(t_eval) <= 0):
        raise ValueError("t_eval must be a strictly increasing array of at least 2 times")
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    stops = sorted({float(s) for s in tstops if t0 < s < t1} | {t1})
    n_rhs = [0]
    null_tol = 1e-3 * np.asarray(atol, dtype=float)  # far below what the solver resolves

    t, y = t0, np.array(y0, dtype=float)
    y, d = system.update(t, y, d0)
    out_y = np.empty((t_eval.size, y.size))
    out_d: list[Discrete] = [d] * t_eval.size
    k_out = 0  # next output index
    n_steps = n_events = n_null = n_restarts = 0
    last_jac: list[Any] = [None]  # last Jacobian evaluated by a solver (warm restarts)
    h_last: float | None = None  # step size of the solver before the last event
    event_times: list[float] = []
    watched = list(events)
    t_events: list[list[float]] = [[] for _ in watched]
    t_terminal: float | None = None
    w_prev = [float(g(t, y, d)) for g in watched]

    def record(dense: Callable[[float], np.ndarray], t_hi: float, inclusive: bool = True) -> None:
        """Outputs inside a step; one at an event/stop time waits for the update there."""
        nonlocal k_out
        while k_out < t_eval.size and (
            t_eval[k_out] < t_hi or (inclusive and t_eval[k_out] == t_hi)
        ):
            out_y[k_out] = dense(t_eval[k_out])
            out_d[k_out] = d
            k_out += 1

    def record_now() -> None:
        """Outputs at the current time ``t``, after a discrete update."""
        nonlocal k_out
        while k_out < t_eval.size and t_eval[k_out] <= t:
            out_y[k_out] = y
            out_d[k_out] = d
            k_out += 1

    record_now()

    for stop in stops:
        while t < stop:
            # Inputs switch at a stop time and take their new value there; inside the
            # segment the right-hand side must see their left limit, so time is capped
            # just below the stop.
            t_cap = float(np.nextafter(stop, -np.inf))

            def fun(tt: float, yy: np.ndarray, _d: Discrete = d, _c: float = t_cap) -> np.ndarray:
                n_rhs[0] += 1
                return system.rhs(min(tt, _c), yy, _d)

            kwargs: dict[str, Any] = {"rtol": rtol, "atol": atol, "max_step": max_step}
            warm = warm_restart and h_last is not None
            if system.jac is not None and method in ("BDF", "Radau", "LSODA"):
                kwargs["jac"] = _jac_wrapper(
                    system.jac, d, t_cap, last_jac, reuse_first=warm and last_jac[0] is not None
                )
            if warm and method != "LSODA":
                kwargs["first_step"] = min(float(h_last), stop - t)  # type: ignore[arg-type]
            solver = _METHODS[method](fun, t, y, stop, **kwargs)
            n_restarts += 1
            v_prev = _values(system.switching(t, y, d))  # switching values, step start
            g_prev = _signs(v_prev)
            switched = False
            while solver.status == "running":
                message = solver.step()
                n_steps += 1
                if solver.status == "failed":
                    raise RuntimeError(f"integration failed at t = {solver.t:.6g} s: {message}")
                if not np.all(np.isfinite(solver.y)):
                    raise FloatingPointError(f"non-finite state at t = {solver.t:.6g} s")
                v_new = _values(system.switching(solver.t, solver.y, d))
                g_new = _signs(v_new)
                dense = solver.dense_output()
                t_lo, g_lo, v_lo = solver.t_old, g_prev, v_prev
                t_w = solver.t_old  # watched events are checked up to here
                event: tuple[float, np.ndarray, Discrete] | None = None
                hit = None
                while g_lo is not None and np.any(g_new != g_lo):

                    def values(tt: float, _d: Discrete = d, _dense: Callable = dense) -> np.ndarray:
                        return _values(system.switching(tt, _dense(tt), _d))

                    t_hi, _ = _first_crossing(
                        values, g_lo, t_lo, solver.t, regula_falsi, v_lo, v_new
                    )
                    if coalesce_s > 0.0:
                        t_hi = _coalesce(values, g_lo, t_hi, min(t_hi + coalesce_s, solver.t))
                    y_hi = dense(t_hi)
                    y2, d2 = system.update(t_hi, y_hi, d)
                    if skip_null_events and update_unchanged(y_hi, y2, d, d, null_tol):  # y kept
                        if update_unchanged(y_hi, y2, d, d2, null_tol):
                            n_null += 1
                        elif system.same_dynamics is not None and system.same_dynamics(d, d2):
                            # a real update the right-hand side cannot see: apply, keep stepping
                            if watched:
                                hit = _watch(watched, w_prev, dense, d, t_w, t_hi, t_events)
                                if hit is not None:
                                    break
                                t_w = t_hi
                            record(dense, t_hi, inclusive=False)
                            d = d2
                            v_new = _values(system.switching(solver.t, solver.y, d))
                            g_new = _signs(v_new)
                            n_events += 1
                            event_times.append(t_hi)
                            if n_events > max_events:
                                raise RuntimeError(
                                    f"more than {max_events} discrete events: chattering?"
                                )
                        else:
                            event = (t_hi, y2, d2)
                            break
                        v_lo = _values(system.switching(t_hi, y_hi, d))
                        t_lo, g_lo = t_hi, _signs(v_lo)
                        continue
                    event = (t_hi, y2, d2)
                    break
                if hit is not None:  # a terminal watched event before a silent update
                    record(dense, hit)
                    t_terminal, y = hit, dense(hit)
                    break
                if event is not None:
                    t_hi = event[0]
                    if watched:
                        hit = _watch(watched, w_prev, dense, d, t_w, t_hi, t_events)
                        if hit is not None:
                            record(dense, hit)
                            t_terminal, y = hit, dense(hit)
                            break
                    record(dense, t_hi, inclusive=False)
                    t, y, d = event
                    record_now()
                    n_events += 1
                    event_times.append(t)
                    if n_events > max_events:
                        raise RuntimeError(f"more than {max_events} discrete events: chattering?")
                    h_last = solver.step_size
                    switched = True
                    break
                if watched:
                    hit = _watch(watched, w_prev, dense, d, t_w, solver.t, t_events)
                    if hit is not None:
                        record(dense, hit)
                        t_terminal, y = hit, dense(hit)
                        break
                record(dense, solver.t, inclusive=solver.status == "running")
                g_prev, v_prev = g_new, v_new
            if t_terminal is not None:
                break
            if not switched:
                h_last = solver.step_size
                t, y = stop, solver.y.copy()
                y, d = system.update(t, y, d)
                record_now()
        if t_terminal is not None:
            break
    t_out, out_y, out_d = terminal_outputs(t_eval, out_y, out_d, k_out, t_terminal, y, d)
    return HybridSolution(
        t_out,
        out_y,
        out_d,
        n_rhs[0],
        n_steps,
        n_events,
        event_times,
        t_events,
        t_terminal,
        n_null,
        n_restarts,
    )


def terminal_outputs(
    t_eval: np.ndarray,
    out_y: np.ndarray,
    out_d: list[Discrete],
    k: int,
    t_terminal: float | None,
    y: np.ndarray,
    d: Discrete,
) -> tuple[np.ndarray, np.ndarray, list[Discrete]]:
    """Output times, states and discrete states: all of them, or after a terminal event at
    ``t_terminal`` the ``k`` before it and ``(y, d)`` there as the last row."""
    if t_terminal is None:
        return t_eval, out_y, out_d
    return np.append(t_eval[:k], t_terminal), np.vstack([out_y[:k], y]), [*out_d[:k], d]


def _jac_wrapper(
    jac: Callable, d: Discrete, t_cap: float, last: list, reuse_first: bool
) -> Callable[[float, np.ndarray], Any]:
    """The solver's ``jac(t, y)``; remembers each result in ``last[0]``. With ``reuse_first``
    the first call (the solver's initialisation) returns ``last[0]`` instead of evaluating."""
    first = [reuse_first]

    def wrapped(tt: float, yy: np.ndarray) -> Any:
        if first[0]:
            first[0] = False
            return last[0]
        last[0] = jac(min(tt, t_cap), yy, d)
        return last[0]

    return wrapped


def update_unchanged(
    y: np.ndarray, y2: np.ndarray, d: Discrete, d2: Discrete, y_tol: float | np.ndarray = 0.0
) -> bool:
    """True if a discrete update left the discrete state as it was and moved no continuous
    state by more than ``y_tol`` (a reset of a state that is zero up to the solver's round-off
    is no event)."""
    if np.any(np.abs(y2 - y) > y_tol) or d.keys() != d2.keys():
        return False
    return all(np.array_equal(d[k], d2[k]) for k in d)


def _watch(
    watched: list,
    w_prev: list[float],
    dense: Callable[[float], np.ndarray],
    d: Discrete,
    t_lo: float,
    t_hi: float,
    t_events: list[list[float]],
) -> float | None:
    """Record crossings of watched events in (t_lo, t_hi]; the first terminal time or None.

    ``w_prev`` holds each function's value at ``t_lo`` and is advanced to ``t_hi``.
    """
    terminal_at: float | None = None
    for i, g in enumerate(watched):
        g_hi = float(g(t_hi, dense(t_hi), d))
        direction = getattr(g, "direction", 0)
        up = w_prev[i] < 0.0 <= g_hi
        down = w_prev[i] > 0.0 >= g_hi
        if (up and direction >= 0) or (down and direction <= 0):
            a, b = t_lo, t_hi
            sign_lo = w_prev[i] > 0.0
            tol = 1e-10 * max(1.0, abs(t_hi))
            while b - a > tol:
                mid = 0.5 * (a + b)
                if (float(g(mid, dense(mid), d)) > 0.0) == sign_lo:
                    a = mid
                else:
                    b = mid
            t_events[i].append(b)
            if getattr(g, "terminal", False) and (terminal_at is None or b < terminal_at):
                terminal_at = b
        w_prev[i] = g_hi
    return terminal_at


def _values(g: np.ndarray | None) -> np.ndarray | None:
    return None if g is None else np.asarray(g, dtype=float).ravel()


def _signs(g: np.ndarray | None) -> np.ndarray | None:
    return None if g is None else np.asarray(g).ravel() > 0.0


def _coalesce(
    values: Callable[[float], np.ndarray], g_lo: np.ndarray, t_hi: float, t_join: float
) -> float:
    """``t_join`` if every switching function (``values(t)``) crossed at ``t_hi`` is still
    crossed there and more have joined them; else ``t_hi``."""
    if t_join <= t_hi:
        return t_hi
    at_hi = (values(t_hi) > 0.0) != g_lo
    at_join = (values(t_join) > 0.0) != g_lo
    return t_join if at_join[at_hi].all() and at_join.sum() > at_hi.sum() else t_hi


def _first_crossing(
    values: Callable[[float], np.ndarray],
    g_prev: np.ndarray,
    t_lo: float,
    t_hi: float,
    regula_falsi: bool = False,
    v_lo: np.ndarray | None = None,
    v_hi: np.ndarray | None = None,
    mask: np.ndarray | bool = True,
) -> tuple[float, np.ndarray | None]:
    """Earliest time in (t_lo, t_hi] at which any switching function (``values(t)``) has
    changed sign, and the values there (None if not evaluated).

    The upper end of a bracket narrower than the tolerance whose lower end has the signs
    ``g_prev``. Trial points bisect the bracket, or with ``regula_falsi`` come from the
    Illinois variant of regula falsi on the earliest crossing component, with a bisection
    whenever a trial does not at least halve the bracket. ``v_lo`` / ``v_hi``: the values at
    the ends if already known (saves two evaluations). ``mask``: the rows whose crossings
    count (e.g. of a watched event, only those in its direction).
    """
    tol = 1e-10 * max(1.0, abs(t_hi))
    if regula_falsi:
        g_lo = v_lo if v_lo is not None else values(t_lo)
        g_hi = v_hi if v_hi is not None else values(t_hi)
    else:  # only regula falsi needs the values at the ends
        g_lo = g_hi = np.zeros(0)
    at_hi = v_hi  # the values at t_hi (g_hi is halved by Illinois)
    side = 0  # end kept twice in a row: -1 lower, +1 upper (Illinois halving)
    width_prev = t_hi - t_lo
    bisect = not regula_falsi
    while t_hi - t_lo > tol:
        mid = 0.5 * (t_lo + t_hi)
        if not bisect:
            changed = ((g_hi > 0.0) != g_prev) & mask
            den = g_lo[changed] - g_hi[changed]
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(den != 0.0, g_lo[changed] / den, 0.5)
            frac = float(np.clip(np.nanmin(frac) if frac.size else 0.5, 0.0, 1.0))
            mid = t_lo + frac * (t_hi - t_lo)
            # stay strictly inside, at least a fraction of the tolerance from the ends
            eps = 0.25 * tol
            mid = min(max(mid, t_lo + eps), t_hi - eps)
        g_mid = values(mid)
        if np.any(((g_mid > 0.0) != g_prev) & mask):
            t_hi, g_hi, at_hi = mid, g_mid, g_mid
            if side == 1:
                g_lo = 0.5 * g_lo
            side = 1
        else:
            t_lo, g_lo = mid, g_mid
            if side == -1:
                g_hi = 0.5 * g_hi
            side = -1
        width = t_hi - t_lo
        if regula_falsi:
            bisect = (not bisect) and width > 0.5 * width_prev
        width_prev = width
    return t_hi, at_hi
