"""Hybrid integration with SUNDIALS CVODES kept warm across events (scikit-sundae).

CasADi's CVODES re-initialises at every call, so each discrete event of a history model
restarts BDF at order 1 with fresh Jacobians (~54 times per ``hill_fd_fe`` jump). Most of those
events leave the right-hand side continuous (a stretch starts with FE_dyn(0) = 0; at its end
FE_dyn = FE_res + FE_trans(0)): BDF's history stays valid across them and only the
parameters need to change. Here CVODES (through scikit-sundae, with the compiled graph's
right-hand side and sparse Jacobian as callbacks) takes one internal step at a time; the
switching functions' crossings in each step are located on its interpolant, the discrete
update is applied there, and the solver is re-initialised only if the update moved a state or
changed the right-hand side by more than its error test absorbs (``_JUMP_WRMS``); otherwise
the new discrete states go into its user data and it steps on.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import sparse

from histmuscle.simulate.hybrid import (
    Discrete,
    HybridSolution,
    _first_crossing,
    _outputs,
    _unchanged,
)

__all__ = ["integrate_warm"]

# BDF steps on across an update that changes the right-hand side by df when h df, h the last
# step, is this small in the error norm (the weighted RMS that CVODES's error test bounds by 1):
# its corrector and error test absorb such a jump, where a restart costs ~5 steps at order 1.
# Default hill_fd_fe jump, restarts / right-hand sides / COM error vs rtol 1e-9 at 0 (restart
# at any change), 0.1, 0.3, 1: 22 / 1265 / 0.629 mm, 14 / 1140 / 0.638, 12 / 1108 / 0.627,
# 4 / 1108 / 0.732 (MTU force error 21 N at each).
_JUMP_WRMS = 0.3


def _sksundae() -> Any:
    """scikit-sundae, imported with its bundled OpenMP runtime held to one thread: its SuperLU_MT
    runs one thread as asked, but OpenMP's default team spins on every other core (1.6 cores
    busy for one jump on this 2-core machine, and a 0.23 s jump took 1.5 s beside a second job).
    The runtime reads OMP_NUM_THREADS once, when the library loads; the caller's value is
    restored afterwards (other libraries load their own OpenMP copies)."""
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


def integrate_warm(
    roots: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    update: Callable[[float, np.ndarray, Discrete], tuple[np.ndarray, Discrete]],
    rhs: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    jac: Callable[[float, np.ndarray, np.ndarray], np.ndarray],
    sparsity: sparse.csc_matrix,
    params: Callable[[Discrete], np.ndarray],
    y0: np.ndarray,
    d0: Discrete,
    t_eval: np.ndarray,
    rtol: float = 1e-4,
    atol: float | np.ndarray = 1e-5,
    max_step: float = np.inf,
    events: tuple | list = (),
    max_events: int = 100_000,
    coalesce_s: float = 0.0,
    max_order: int = 3,
) -> HybridSolution:
    """Integrate the right-hand side ``rhs(t, y, params(d))`` (its Jacobian's nonzeros
    ``jac(t, y, p)`` in the CSC order of ``sparsity``) with the discrete update
    ``update(t, y, d)`` (as in :class:`~histmuscle.simulate.hybrid.HybridSystem`) from
    ``t_eval[0]`` to ``t_eval[-1]``; states at ``t_eval``. The parameters are computed once
    per discrete state, not per call.

    ``roots(t, y, params(d))``: every event row at once, the switching functions (an update
    at each sign change) and then one row per watched event of ``events`` (functions as for
    :func:`~histmuscle.simulate.hybrid.integrate_hybrid`, here giving only ``direction`` and
    ``terminal``; a terminal one stops the integration, the last row is the state there).
    ``coalesce_s``: roots within this time after a root are handled by one update at its end
    (:func:`integrate_hybrid`'s option). ``n_restarts`` counts the (re)initialisations.
    ``max_order``: BDF's highest order. 3 by default: orders 4-5 are unstable for lightly damped
    modes far off the real axis, and the jumper's light foot segments ring in flight (arch and
    toe modes near -120 + 950j and -11 + 180j per s); on the default ``hill`` jump order 3
    takes 1375 right-hand sides instead of 1914, at the same accuracy.

    CVODES steps one internal step at a time; the rows are evaluated once per step and their
    crossings located on its interpolant by :func:`integrate_hybrid`'s locator (Illinois, to
    1e-10 s). CVODES's own root finding evaluated every row at every output time too and
    located each root to ~1e-14 s (~12 evaluations): 2226 against ~1300 evaluations per
    default ``hill_fd_fe`` jump, at 72 us each.
    """
    sksundae = _sksundae()
    t_eval = np.asarray(t_eval, dtype=float)
    t0, t_end = float(t_eval[0]), float(t_eval[-1])
    y, d = update(t0, np.array(y0, dtype=float), d0)
    data: dict[str, Any] = {"p": params(d)}
    watched = list(events)
    v_lo = roots(t0, y, data["p"])
    n_sw = v_lo.size - len(watched)
    falling = np.zeros(v_lo.size, dtype=bool)
    rising = np.zeros(v_lo.size, dtype=bool)
    for i, g in enumerate(watched):
        falling[n_sw + i] = getattr(g, "direction", 0) < 0
        rising[n_sw + i] = getattr(g, "direction", 0) > 0
    terminal = [bool(getattr(g, "terminal", False)) for g in watched]

    def counts(v: np.ndarray) -> np.ndarray:
        """Rows whose crossing from ``v`` counts (a watched event's only in its direction)."""
        return ~((falling & (v <= 0.0)) | (rising & (v > 0.0)))

    def rhsfn(t: float, yy: np.ndarray, yp: np.ndarray, ud: dict) -> None:
        yp[:] = rhs(t, yy, ud["p"])

    def jacfn(t: float, yy: np.ndarray, yp: np.ndarray, jj: np.ndarray, ud: dict) -> None:
        jj[:] = jac(t, yy, ud["p"])

    options: dict[str, Any] = {
        "userdata": data, "rtol": rtol, "atol": atol, "linsolver": "sparse",
        "sparsity": sparsity, "jacfn": jacfn, "max_num_steps": 1_000_000,
        "max_order": int(max_order),
        "max_step": 0.0 if not np.isfinite(max_step) else float(max_step),
    }
    with warnings.catch_warnings():  # "custom sparse Jacobian ... ignored": jacfn is given
        warnings.filterwarnings("ignore", message="Custom sparse Jacobian", category=UserWarning)
        solver = sksundae.cvode.CVODE(rhsfn, **options)
    solver.init_step(t0, y)
    t_n, y_n = t0, y

    def dense(tt: float) -> np.ndarray:
        """The state at ``tt`` in the last step, from CVODES's interpolant."""
        if tt == t_n:
            return y_n
        return np.array(solver.step(tt, method="normal").y, dtype=float).reshape(-1)

    def values(tt: float) -> np.ndarray:
        return roots(tt, dense(tt), data["p"])

    out_y = np.empty((t_eval.size, y.size))
    out_d: list[Discrete] = [d] * t_eval.size
    out_y[0] = y
    k = 1

    def record(t_hi: float, inclusive: bool) -> None:
        nonlocal k
        while k < t_eval.size and (t_eval[k] < t_hi or (inclusive and t_eval[k] == t_hi)):
            out_y[k], out_d[k] = dense(float(t_eval[k])), d
            k += 1

    n_events = n_null = n_steps = 0
    n_restarts = 1
    event_times: list[float] = []
    t_events: list[list[float]] = [[] for _ in watched]
    t_terminal: float | None = None
    null_tol = 1e-3 * np.asarray(atol, dtype=float)
    t_lo = t0
    while t_terminal is None and t_n < t_end:
        t_prev = t_n
        # CVODES first returns a step end left for interpolation; the next output time is its
        # scale for a first step (t_end there: twice the right-hand sides)
        t_next = float(t_eval[min(k, t_eval.size - 1)])
        t_next = t_next if t_next - t_n > 1e-9 else t_end
        while t_n == t_prev:
            r = solver.step(t_next, method="onestep", tstop=t_end)
            if not r.success:
                raise RuntimeError(f"CVODES failed at t = {float(np.ravel(r.t)[-1]):.6g} s: "
                                   f"{r.message}")
            t_n, y_n = float(np.ravel(r.t)[-1]), np.array(r.y, dtype=float).reshape(-1)
        n_steps += 1
        v_n = roots(t_n, y_n, data["p"])
        restarted = False
        while True:  # the crossings in (t_lo, t_n], in time order
            mask = counts(v_lo)
            g_lo = v_lo > 0.0
            if not np.any(((v_n > 0.0) != g_lo) & mask):
                break
            t_hi, v_hi = _first_crossing(values, g_lo, t_lo, t_n, True, v_lo, v_n, mask)
            v_hi = values(t_hi) if v_hi is None else v_hi
            hit = ((v_hi > 0.0) != g_lo) & mask
            for i in np.flatnonzero(hit[n_sw:]):
                t_events[i].append(t_hi)
                if terminal[i]:
                    t_terminal = t_hi
            if t_terminal is not None:
                record(t_hi, inclusive=False)
                y = dense(t_hi)
                break
            if not hit[:n_sw].any():  # a watched event only
                t_lo, v_lo = t_hi, v_hi
                continue
            if coalesce_s > 0.0:  # roots right after this one are handled by the same update
                t_hi, v_hi = min(t_hi + coalesce_s, t_n), None
            y_hi = dense(t_hi)
            y2, d2 = update(t_hi, y_hi, d)
            if _unchanged(y_hi, y2, d, d2, null_tol):
                n_null += 1
                t_lo, v_lo = t_hi, values(t_hi) if v_hi is None else v_hi
                continue
            n_events += 1
            event_times.append(t_hi)
            if n_events > max_events:
                raise RuntimeError(f"more than {max_events} discrete events: chattering?")
            record(t_hi, inclusive=False)
            p2 = params(d2)
            f_old, f_new = rhs(t_hi, y_hi, data["p"]), rhs(t_hi, y2, p2)
            data["p"], d = p2, d2
            moved = np.any(np.abs(y2 - y_hi) > null_tol)
            jump = (t_n - t_prev) * (f_new - f_old) / (rtol * np.abs(y_hi) + atol)
            if moved or np.sqrt(np.mean(jump * jump)) > _JUMP_WRMS:
                solver.init_step(t_hi, y2)
                n_restarts += 1
                t_n = t_lo = t_hi
                y_n = y2
                v_lo = roots(t_hi, y2, p2)
                record(t_hi, inclusive=True)
                restarted = True
                break
            # continuous, or a jump its error test absorbs: BDF steps on with the new parameters;
            # the rows the update redefines are evaluated afresh at both ends
            t_lo, v_lo = t_hi, roots(t_hi, y_hi, p2)
            v_n = roots(t_n, y_n, p2)
        if t_terminal is not None or restarted:
            continue
        record(t_n, inclusive=True)
        t_lo, v_lo = t_n, v_n
    t_out, out_y, out_d = _outputs(t_eval, out_y, out_d, k, t_terminal, y, d)
    return HybridSolution(t_out, out_y, out_d, 0, n_steps, n_events, event_times, t_events,
                          t_terminal, n_null, n_restarts)
