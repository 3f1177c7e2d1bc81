"""Integration of ODEs with discrete, event-updated states (hybrid systems).

History-dependent muscles carry discrete states (a stretch began, a stretch ended, the muscle
was deactivated). Between events they are constant and the continuous states follow an
ordinary (stiff) ODE. :func:`integrate_hybrid` integrates a :class:`HybridSystem` with one of
two steppers, with one record of the outputs, discrete events and watched events' crossings
for both:

* a scipy ``OdeSolver`` stepped by hand (``method`` of :data:`_METHODS`, the reference
  engine's). After each accepted step the switching functions are evaluated; where any
  changed sign, the first crossing is located on the solver's dense output by bisection, the
  step is cut there, the discrete update is applied and the solver restarts. Fixed stop times
  (corners of a prescribed protocol, stimulation on/off) restart the solver too, so it never
  steps across a known discontinuity.
* SUNDIALS CVODES (``method="CVODES"``, through scikit-sundae; the compiled engine's), with
  the system's right-hand side, sparse Jacobian and event rows as callbacks, from output time
  to output time, stopping at each root of the event rows that its own root finding locates.
  The update is applied there, and CVODES re-initialised only if it moved a state or changed
  the right-hand side by more than the error test absorbs (``_JUMP_WRMS``): most events of a
  history model leave the right-hand side continuous, and BDF's history stays valid across
  them (CasADi's CVODES re-initialises at every call, ~54 times per ``hill_fd_fe`` jump).

Options of the scipy stepper for expensive stiff systems (off by default): ``skip_null_events``
keeps stepping with the same solver when the discrete update at a crossing changes neither
``y`` nor ``d`` (a switching function crossed but the rule left the state as it was: nothing
to restart for), or changes only entries of ``d`` that the right-hand side ignores
(``HybridSystem.same_dynamics``: the update is applied, counted as an event, and the solver
keeps going); ``warm_restart`` starts the solver after an event with the last step size and
the last Jacobian (recomputed by the solver only if its Newton iteration fails) instead of a
cold start that selects a tiny first step and evaluates a fresh Jacobian. CVODES always
skips null updates and restarts only where needed.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import integrate, sparse

Discrete = dict[str, np.ndarray]
_METHODS = {
    "LSODA": integrate.LSODA,
    "BDF": integrate.BDF,
    "Radau": integrate.Radau,
    "RK45": integrate.RK45,
}
CVODES = "CVODES"  # the method name of the CVODES stepper
StateFunction = Callable[[float, np.ndarray, Discrete], np.ndarray]

# CVODES steps on across an update that changes the right-hand side by df when h df, h the
# last step, is this small in the error norm (the weighted RMS that CVODES's error test bounds
# by 1): its corrector and error test absorb such a jump, where a restart costs ~5 steps at
# order 1. Default hill_fd_fe jump, restarts / right-hand sides / COM error vs rtol 1e-9 at 0
# (restart at any change), 0.1, 0.3, 1: 22 / 1265 / 0.629 mm, 14 / 1140 / 0.638, 12 / 1108 /
# 0.627, 4 / 1108 / 0.732 (MTU force error 21 N at each).
_JUMP_WRMS = 0.3
_ROOT_RETURN = 2  # CVODES's CV_ROOT_RETURN: CVode stopped at a root of the event rows
# Updates are applied at least this long after CVODES's root (located to ~1e-14 (|t| + |h|)
# s): there a row can be exactly zero (the states resolve only a few ulps across the final
# bracket) and the update, reading the state, may see the side not yet crossed; then the
# event was lost (default hill_fd_fe jump with updates at the root: 15.5 mm of COM off; at
# 1e-12 / 1e-10 / 1e-9 / 1e-8 s past it: 0.11 / 0.07 / 0.09 / 0.07 mm).
_PAST_ROOT_S = 1e-10
_ILL_INPUT = -22  # CV_ILL_INPUT (here: "root found at and very near t")
# A run fails (instead of looping) after this many CVODES calls in a row that return at the time
# they started from; a handled root at t takes one or two.
_MAX_STALLED_CALLS = 50


@dataclass
class HybridSystem:
    """``rhs(t, y, d)``, ``switching(t, y, d)`` (1-D array or None), ``update(t, y, d)``;
    optional ``jac(t, y, d)``: d rhs / dy (a matrix; with ``jac_sparsity`` its nonzeros in
    that CSC pattern's order); ``same_dynamics(d1, d2)``: True if ``rhs(t, y, d1) ==
    rhs(t, y, d2)`` for all ``(t, y)`` (lets ``skip_null_events`` keep the solver across such
    an update); ``event_rows(t, y, d)``: every event row in one call, the switching functions
    and then one row per watched event (``events`` of :func:`integrate_hybrid`).

    ``method="CVODES"`` needs ``jac`` with ``jac_sparsity``, and ``event_rows``."""

    rhs: StateFunction
    switching: Callable[[float, np.ndarray, Discrete], np.ndarray | None]
    update: Callable[[float, np.ndarray, Discrete], tuple[np.ndarray, Discrete]]
    jac: Callable[[float, np.ndarray, Discrete], np.ndarray | sparse.spmatrix] | None = None
    same_dynamics: Callable[[Discrete, Discrete], bool] | None = None
    event_rows: StateFunction | None = None
    jac_sparsity: sparse.csc_matrix | None = None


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
    max_order: int = 3,
    max_steps: int = 300_000,
) -> HybridSolution:
    """Integrate from ``t_eval[0]`` to ``t_eval[-1]``, returning the states at ``t_eval``.

    ``events``: optional watched scalar functions ``g(t, y, d)`` (as in ``solve_ivp``: an
    attribute ``direction`` of -1 / +1 / 0 selects falling / rising / any crossings, and
    ``terminal = True`` stops the integration at the first crossing); their times are in
    ``t_events``. After a terminal crossing at ``t_terminal`` the returned ``t``/``y``/
    ``discrete`` hold the output times up to it, with the state at ``t_terminal`` appended as
    the last row. ``coalesce_s``: crossings that follow the first one within this time are
    handled by the same update, ``coalesce_s`` after it (the two legs of a symmetric jump
    cross within rounding of each other: one event, not two).

    ``method``: a scipy method name (:data:`_METHODS`), stepped by hand: the crossings of the
    switching functions and of the watched events are located on the dense output after each
    accepted step (``crossing``: ``"bisection"``, or ``"illinois"``: regula falsi on the
    switching values, bracketing to the same tolerance in a few evaluations instead of ~30).
    ``skip_null_events`` / ``warm_restart``: see the module docstring.

    ``method="CVODES"``: CVODES on ``system.event_rows``, whose roots it locates itself (to
    ~1e-14 s; the Python side runs only at output times and roots: a loop taking one internal
    step per call and locating the crossings itself was 1.1-1.3x slower on the default
    jumps); the watched ``events`` give only ``direction`` and ``terminal`` here. No
    ``tstops``; updates follow a root by at least ``_PAST_ROOT_S``. ``n_restarts`` counts the
    (re)initialisations, ``n_steps`` the times the right-hand side was first called at a later
    time (steps tried). ``max_steps``: the budget of solver work, steps tried over the whole
    run; beyond it the run fails (RuntimeError) instead of grinding on (the default jumps take
    1,000-3,000, the slowest of 200 random valid ``hill_fd_fe`` patterns 72,000).
    ``max_order``: BDF's highest order. 3 by default: orders 4-5 are unstable for lightly
    damped modes far off the real axis, and the jumper's light foot segments ring in flight
    (arch and toe modes near -120 + 950j and -11 + 180j per s); on the default ``hill`` jump
    order 3 takes 1375 right-hand sides instead of 1914, at the same accuracy.
    """
    if crossing not in ("bisection", "illinois"):
        raise ValueError(f"unknown crossing locator {crossing!r}; 'bisection' or 'illinois'")
    if method not in _METHODS and method != CVODES:
        raise ValueError(
            f"unknown integration method {method!r}; choose from {[*_METHODS, CVODES]}"
        )
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size < 2 or np.any(np.diff(t_eval) <= 0):
        raise ValueError("t_eval must be a strictly increasing array of at least 2 times")
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    stops = sorted({float(s) for s in tstops if t0 < s < t1} | {t1})
    y, d = system.update(t0, np.array(y0, dtype=float), d0)
    if method == CVODES and len(stops) > 1:
        raise ValueError("method 'CVODES' takes no tstops")
    run = _Run(t_eval, y, d, list(events), atol, max_events)
    flags = (skip_null_events, warm_restart, crossing == "illinois")
    o = _Options(method, rtol, atol, max_step, coalesce_s, max_order, max_steps, *flags)
    steps = (_CvodesSteps if method == CVODES else _ScipySteps)(system, run, y, d, o)
    run.record_now(t0, y, d)
    y, d = steps.integrate(stops)
    return run.solution(y, d, steps.n_rhs)


@dataclass(frozen=True)
class _Options:
    """The options of :func:`integrate_hybrid` that its steppers read."""

    method: str
    rtol: float
    atol: float | np.ndarray
    max_step: float
    coalesce_s: float
    max_order: int
    max_steps: int
    skip_null_events: bool
    warm_restart: bool
    regula_falsi: bool


class _Run:
    """What one run of :func:`integrate_hybrid` records, whichever stepper: the states at the
    output times (``k`` of them so far), the discrete events (at most ``max_events``) and
    null updates, the watched events' crossings and the counts; :meth:`solution` returns
    them."""

    def __init__(
        self,
        t_eval: np.ndarray,
        y: np.ndarray,
        d: Discrete,
        watched: list,
        atol: float | np.ndarray,
        max_events: int,
    ) -> None:
        self.t_eval = t_eval
        self.out_y = np.empty((t_eval.size, y.size))
        self.out_d: list[Discrete] = [d] * t_eval.size
        self.k = 0  # next output index
        self.watched = watched
        self.terminal = [bool(getattr(g, "terminal", False)) for g in watched]
        self.t_events: list[list[float]] = [[] for _ in watched]
        self.t_terminal: float | None = None
        self.event_times: list[float] = []
        self.max_events = max_events
        self.n_steps = self.n_null = self.n_restarts = 0
        self.null_tol = 1e-3 * np.asarray(atol, dtype=float)  # far below what solvers resolve

    def record(
        self, dense: Callable[[float], np.ndarray], t_hi: float, d: Discrete, inclusive: bool
    ) -> None:
        """Outputs inside a step (``dense``: the solver's interpolant), up to ``t_hi``; one at
        an event or stop time (``inclusive`` False) waits for the update there."""
        t_eval = self.t_eval
        while self.k < t_eval.size and (
            t_eval[self.k] < t_hi or (inclusive and t_eval[self.k] == t_hi)
        ):
            self.out_y[self.k] = dense(t_eval[self.k])
            self.out_d[self.k] = d
            self.k += 1

    def record_now(self, t: float, y: np.ndarray, d: Discrete) -> None:
        """Outputs at the current time ``t`` (after a discrete update there)."""
        while self.k < self.t_eval.size and self.t_eval[self.k] <= t:
            self.out_y[self.k] = y
            self.out_d[self.k] = d
            self.k += 1

    def crossed(self, i: int, t: float) -> None:
        """Watched event ``i`` crossed at ``t``; a terminal one stops the run at the earliest."""
        self.t_events[i].append(t)
        if self.terminal[i] and (self.t_terminal is None or t < self.t_terminal):
            self.t_terminal = t

    def unchanged(self, y: np.ndarray, y2: np.ndarray, d: Discrete, d2: Discrete) -> bool:
        """True if an update ``(y, d) -> (y2, d2)`` left the discrete state as it was and moved
        no continuous state by more than ``null_tol`` (a reset of a state that is zero up to
        the solver's round-off is no event)."""
        if np.any(np.abs(y2 - y) > self.null_tol) or d.keys() != d2.keys():
            return False
        return all(np.array_equal(d[k], d2[k]) for k in d)

    def event(self, t: float) -> None:
        """A discrete event at ``t``; RuntimeError past ``max_events``."""
        self.event_times.append(t)
        if len(self.event_times) > self.max_events:
            raise RuntimeError(f"more than {self.max_events} discrete events: chattering?")

    def solution(self, y: np.ndarray, d: Discrete, n_rhs: int) -> HybridSolution:
        """The outputs, with ``(y, d)`` at ``t_terminal`` appended after a terminal event."""
        t, out_y, out_d = self.t_eval, self.out_y, self.out_d
        if self.t_terminal is not None:
            k = self.k
            t, out_y = np.append(t[:k], self.t_terminal), np.vstack([out_y[:k], y])
            out_d = [*out_d[:k], d]
        n = (n_rhs, self.n_steps, len(self.event_times), self.event_times, self.t_events)
        return HybridSolution(t, out_y, out_d, *n, self.t_terminal, self.n_null, self.n_restarts)


class _ScipySteps:
    """scipy's ``method`` stepped by hand from stop to stop, the crossings of the switching
    functions and watched events located on its dense output after each accepted step."""

    def __init__(self, system: HybridSystem, run: _Run, y: np.ndarray, d: Discrete, o: _Options):
        self.system, self.run, self.o = system, run, o
        self.t, self.y, self.d = float(run.t_eval[0]), y, d
        self.jac = system.jac if o.method in ("BDF", "Radau", "LSODA") else None
        sp = system.jac_sparsity
        if self.jac is not None and sp is not None:  # the nonzeros as a matrix
            nonzeros = self.jac

            def matrix(t: float, y: np.ndarray, d: Discrete) -> sparse.csc_matrix:
                return sparse.csc_matrix((nonzeros(t, y, d), sp.indices, sp.indptr), sp.shape)

            self.jac = matrix
        self.n_rhs = 0
        self.last_jac: list[Any] = [None]  # last Jacobian evaluated by a solver (warm restarts)
        self.h_last: float | None = None  # step size of the solver before the last event
        self.w_prev = [float(g(self.t, y, d)) for g in run.watched]  # watched values, t_w
        self.t_w = self.t  # watched events are checked up to here
        # switching values and signs at the last accepted step's start and end
        self.v = self.g = self.v_end = self.g_end = None

    def integrate(self, stops: list[float]) -> tuple[np.ndarray, Discrete]:
        """To the last stop, or to a terminal watched event; the last ``(y, d)``."""
        for stop in stops:
            while self.t < stop and self.run.t_terminal is None:
                self._segment(stop)
        return self.y, self.d

    def _switching(
        self, t: float, y: np.ndarray, d: Discrete
    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        v = _values(self.system.switching(t, y, d))
        return v, None if v is None else v > 0.0

    def _segment(self, stop: float) -> None:
        """One solver from the current state to ``stop``, or to the next event."""
        t, y, d, system = self.t, self.y, self.d, self.system
        # Inputs switch at a stop time and take their new value there; inside the segment the
        # right-hand side must see their left limit, so time is capped just below the stop.
        t_cap = float(np.nextafter(stop, -np.inf))

        def fun(tt: float, yy: np.ndarray) -> np.ndarray:
            self.n_rhs += 1
            return system.rhs(min(tt, t_cap), yy, d)

        o = self.o
        kwargs: dict[str, Any] = {"rtol": o.rtol, "atol": o.atol, "max_step": o.max_step}
        warm = o.warm_restart and self.h_last is not None
        if self.jac is not None:
            reuse = warm and self.last_jac[0] is not None
            kwargs["jac"] = _jac_wrapper(self.jac, d, t_cap, self.last_jac, reuse_first=reuse)
        if warm and o.method != "LSODA":  # LSODA takes no first_step
            kwargs["first_step"] = min(float(self.h_last), stop - t)  # type: ignore[arg-type]
        solver = _METHODS[o.method](fun, t, y, stop, **kwargs)
        self.run.n_restarts += 1
        self.v, self.g = self._switching(t, y, d)
        while solver.status == "running":
            if self._step(solver):
                return
        self.h_last = solver.step_size
        self.t = stop
        self.y, self.d = system.update(stop, solver.y.copy(), self.d)
        self.run.record_now(stop, self.y, self.d)

    def _step(self, solver: integrate.OdeSolver) -> bool:
        """One accepted step and the events in it; True if it ended the segment."""
        run = self.run
        message = solver.step()
        run.n_steps += 1
        if solver.status == "failed":
            raise RuntimeError(f"integration failed at t = {solver.t:.6g} s: {message}")
        if not np.all(np.isfinite(solver.y)):
            raise FloatingPointError(f"non-finite state at t = {solver.t:.6g} s")
        self.v_end, self.g_end = self._switching(solver.t, solver.y, self.d)
        dense = solver.dense_output()
        self.t_w = solver.t_old
        event = self._crossings(solver, dense)
        if run.t_terminal is None:
            self._watch(dense, solver.t if event is None else event[0])
        if run.t_terminal is not None:  # a terminal watched event first
            run.record(dense, run.t_terminal, self.d, inclusive=True)
            self.y = dense(run.t_terminal)
            return True
        if event is not None:
            run.record(dense, event[0], self.d, inclusive=False)
            self.t, self.y, self.d = event
            run.record_now(self.t, self.y, self.d)
            run.event(self.t)
            self.h_last = solver.step_size
            return True
        run.record(dense, solver.t, self.d, inclusive=solver.status == "running")
        self.v, self.g = self.v_end, self.g_end
        return False

    def _crossings(
        self, solver: integrate.OdeSolver, dense: Callable[[float], np.ndarray]
    ) -> tuple[float, np.ndarray, Discrete] | None:
        """The first crossing in the step whose update needs a restart, as ``(t, y, d)``
        there; the updates before it that need none (``skip_null_events``) are applied. None
        if there is none, or a terminal watched event comes first."""
        run, system = self.run, self.system
        t_lo, g_lo, v_lo = solver.t_old, self.g, self.v
        while g_lo is not None and np.any(self.g_end != g_lo):
            d = self.d

            def values(tt: float, _d: Discrete = d) -> np.ndarray:
                return _values(system.switching(tt, dense(tt), _d))

            t_hi, _ = _first_crossing(
                values, g_lo, t_lo, solver.t, self.o.regula_falsi, v_lo, self.v_end
            )
            if self.o.coalesce_s > 0.0:
                t_hi = _coalesce(values, g_lo, t_hi, min(t_hi + self.o.coalesce_s, solver.t))
            y_hi = dense(t_hi)
            y2, d2 = system.update(t_hi, y_hi, d)
            if not (self.o.skip_null_events and run.unchanged(y_hi, y2, d, d)):  # y moved
                return t_hi, y2, d2
            if run.unchanged(y_hi, y2, d, d2):
                run.n_null += 1
            elif system.same_dynamics is not None and system.same_dynamics(d, d2):
                # a real update the right-hand side cannot see: apply, keep stepping
                if self._watch(dense, t_hi):
                    return None
                run.record(dense, t_hi, d, inclusive=False)
                self.d = d2
                self.v_end, self.g_end = self._switching(solver.t, solver.y, d2)
                run.event(t_hi)
            else:
                return t_hi, y2, d2
            v_lo, g_lo = self._switching(t_hi, y_hi, self.d)
            t_lo = t_hi
        return None

    def _watch(self, dense: Callable[[float], np.ndarray], t_hi: float) -> bool:
        """Record the watched events' crossings in (t_w, t_hi] (bisected on ``dense``) and
        move t_w to ``t_hi``; True if a terminal one stops the run."""
        t_lo, d, w_prev = self.t_w, self.d, self.w_prev
        for i, g in enumerate(self.run.watched):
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
                self.run.crossed(i, b)
            w_prev[i] = g_hi
        self.t_w = t_hi
        return self.run.t_terminal is not None


class _CvodesSteps:
    """CVODES (scikit-sundae) from output time to output time and from root to root of the
    event rows, kept warm across updates that leave the right-hand side continuous enough."""

    def __init__(self, system: HybridSystem, run: _Run, y: np.ndarray, d: Discrete, o: _Options):
        rows, jac, sp = system.event_rows, system.jac, system.jac_sparsity
        if rows is None or jac is None or sp is None:
            raise ValueError("method 'CVODES' needs event_rows, jac and jac_sparsity")
        self.system, self.run, self.o = system, run, o
        self.t, self.y, self.d = float(run.t_eval[0]), y, d
        self.t_end = float(run.t_eval[-1])
        self.n_rhs = 0  # CVODES's evaluations are the system's to count
        # t_a, t_b: the last two distinct times the right-hand side was called at (last step)
        self.data: dict[str, Any] = {"d": d, "t_a": self.t, "t_b": self.t, "n_steps": 0}
        n_rows = rows(self.t, y, d).size
        self.n_sw = n_rows - len(run.watched)
        rhs = system.rhs

        def rhsfn(t: float, yy: np.ndarray, yp: np.ndarray, ud: dict) -> None:
            if t != ud["t_b"]:
                ud["n_steps"] += t > ud["t_b"]
                ud["t_a"], ud["t_b"] = ud["t_b"], t
            yp[:] = rhs(t, yy, ud["d"])

        def jacfn(t: float, yy: np.ndarray, yp: np.ndarray, jj: np.ndarray, ud: dict) -> None:
            jj[:] = jac(t, yy, ud["d"])

        def rowsfn(t: float, yy: np.ndarray, ee: np.ndarray, ud: dict) -> None:
            ee[:] = rows(t, yy, ud["d"])

        rowsfn.terminal = [False] * n_rows  # type: ignore[attr-defined]  # stops are ours
        rowsfn.direction = [0] * self.n_sw + [  # type: ignore[attr-defined]
            int(np.sign(getattr(g, "direction", 0))) for g in run.watched
        ]
        self.rowsfn = rowsfn
        options: dict[str, Any] = {
            "userdata": self.data,
            "rtol": o.rtol,
            "atol": o.atol,
            "linsolver": "sparse",
            "sparsity": sp,
            "jacfn": jacfn,
            "max_num_steps": int(o.max_steps),
            "max_order": int(o.max_order),
            "max_step": 0.0 if not np.isfinite(o.max_step) else float(o.max_step),
        }
        if n_rows:
            options.update(eventsfn=rowsfn, num_events=n_rows)
        with warnings.catch_warnings():  # "custom sparse Jacobian ... ignored": jacfn is given
            warnings.filterwarnings("ignore", "Custom sparse Jacobian", UserWarning)
            self.solver = _sksundae().cvode.CVODE(rhsfn, **options)
        self.solver.init_step(self.t, y)
        run.n_restarts += 1
        self.after_root = False
        self.stalled = 0  # consecutive CVODES calls that returned at the time they started from

    def integrate(self, stops: list[float]) -> tuple[np.ndarray, Discrete]:
        """To the last output time, or to a terminal watched event; the last ``(y, d)``."""
        run = self.run
        while run.k < run.t_eval.size:
            t_next = float(run.t_eval[run.k])
            self.t, self.y, hit = self._advance(t_next)
            if hit is not None and not self._watch(hit) and hit[: self.n_sw].any():
                self._update_past_root()
            if run.t_terminal is not None:
                break
            run.record_now(self.t, self.y, self.d)
        self.run.n_steps = self.data["n_steps"]
        return self.y, self.d

    def _restart(self) -> None:
        """Re-initialise CVODES at the current ``(t, y)`` (BDF from order 1)."""
        self.solver.init_step(self.t, self.y)
        self.data["t_a"] = self.data["t_b"] = self.t
        self.run.n_restarts += 1

    def _advance(self, tt: float) -> tuple[float, np.ndarray, np.ndarray | None]:
        """(t, y, rows hit): to ``tt``, or to the first root before it (hit: a mask), from the
        last state returned (``t``, ``y``, as updated)."""
        t = self.t
        if 0.0 < abs(tt - t) < 2.0 * np.finfo(float).eps * max(abs(t), abs(tt)):
            # a rounding step away (an output time at a root): y is the state there; CVODES,
            # if just restarted, would refuse ("tout too close to t0")
            self.after_root = False
            return tt, self.y.copy(), None
        r, said = _step(self.solver, tt, self.t_end)
        if self.after_root and (
            r.status == _ILL_INPUT or (r.status == _ROOT_RETURN and float(np.ravel(r.t)[-1]) == t)
        ):
            # "root found at and very near t": a row exactly zero at the last root is still
            # zero ~1e-14 (|t| + |h|) s later (early in a run that is below its rounding);
            # or a root returned again at the last root's time (two rows crossing within
            # rounding of each other, in opposite order at the two ends of CVODES's last
            # bracket: the left and right copies of a muscle under a symmetric pattern, rows
            # 0 and 4e-16 at one time, -4e-16 and 0 at the next; CVODES returned that root
            # for ever). Restarted there, CVODES sets rows that are zero aside until they move
            # (its message is dropped: handled)
            self._restart()
            r, said = _step(self.solver, tt, self.t_end)
        if said:
            sys.stdout.write(said)
        if not r.success:
            raise RuntimeError(f"CVODES failed after t = {t:.6g} s: {r.message}")
        if self.data["n_steps"] > self.o.max_steps:
            raise RuntimeError(
                f"CVODES took more than max_steps = {self.o.max_steps} steps by t = {t:.6g} s"
            )
        self.after_root = r.status == _ROOT_RETURN
        hit = np.asarray(r.i_events[-1]) != 0 if self.after_root else None
        for name in ("_i", "_t", "_y"):  # scikit-sundae keeps every root; copied at each call
            getattr(self.rowsfn, name, []).clear()
        t_new = float(np.ravel(r.t)[-1])
        self.stalled = self.stalled + 1 if t_new == t else 0
        if self.stalled > _MAX_STALLED_CALLS:
            raise RuntimeError(f"CVODES made no progress past t = {t!r} s (roots at t)")
        return t_new, np.array(r.y, dtype=float).reshape(-1), hit

    def _watch(self, hit: np.ndarray) -> bool:
        """Record the watched rows hit at ``t``; True if one of them is terminal."""
        for i in np.flatnonzero(hit[self.n_sw :]):
            self.run.crossed(int(i), self.t)
        return self.run.t_terminal is not None

    def _update_past_root(self) -> None:
        """The update a little past a root of the switching rows, handling the roots up to
        there (an output time on the way is recorded before it); CVODES restarted if needed."""
        run, data = self.run, self.data
        t_c = min(self.t + max(self.o.coalesce_s, _PAST_ROOT_S), self.t_end)
        while self.t < t_c and run.t_terminal is None:
            run.record_now(self.t, self.y, self.d)
            self.t, self.y, more = self._advance(min(t_c, float(run.t_eval[run.k])))
            if more is not None:
                self._watch(more)
        if run.t_terminal is not None:
            return
        t, y, d = self.t, self.y, self.d
        y2, d2 = self.system.update(t, y, d)
        if run.unchanged(y, y2, d, d2):
            run.n_null += 1
            return
        run.event(t)
        f_old, f_new = self.system.rhs(t, y, d), self.system.rhs(t, y2, d2)
        h = abs(data["t_b"] - data["t_a"])
        jump = h * (f_new - f_old) / (self.o.rtol * np.abs(y) + self.o.atol)
        data["d"] = self.d = d2
        self.y = y2
        if np.any(np.abs(y2 - y) > run.null_tol) or np.sqrt(np.mean(jump * jump)) > _JUMP_WRMS:
            self._restart()
        elif not self.after_root:
            # CVODES compares the rows' next values with their last ones, here from before the
            # update (after a root return, not this coalesced time, it re-evaluates them): a
            # second call at t evaluates them under the new discrete states (a root it reports
            # is a row the update redefined)
            self._advance(t)


def _sksundae() -> Any:
    """scikit-sundae, loaded with its bundled OpenMP runtime held to one thread (its default
    team spins on every core: 1.6 cores busy for one jump on 2 cores). The runtime reads
    OMP_NUM_THREADS once, at load; the caller's value is restored (other libraries load their
    own OpenMP copies)."""
    if "sksundae" in sys.modules:
        return sys.modules["sksundae"]
    old = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import sksundae
    finally:
        if old is None:
            del os.environ["OMP_NUM_THREADS"]
        else:
            os.environ["OMP_NUM_THREADS"] = old
    return sksundae


def _step(solver: Any, tt: float, t_end: float) -> tuple[Any, str]:
    """CVODES to ``tt`` (or its next root), and SUNDIALS's messages (printed by scikit-sundae)
    for the caller to show unless it handles the error; captured in the main thread only (the
    swap of ``sys.stdout`` is process-wide: overlapping swaps in threads could leave it)."""
    if threading.current_thread() is not threading.main_thread():
        return solver.step(tt, method="normal", tstop=t_end), ""
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        r = solver.step(tt, method="normal", tstop=t_end)
    return r, said.getvalue()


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


def _values(g: np.ndarray | None) -> np.ndarray | None:
    return None if g is None else np.asarray(g, dtype=float).ravel()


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
