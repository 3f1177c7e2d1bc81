"""Hybrid integration with SUNDIALS CVODES kept warm across events (scikit-sundae).

CasADi's CVODES re-initialises at every call, so each discrete event of a history model
restarts BDF at order 1 with fresh Jacobians (~54 times per ``hill_fd_fe`` jump). Most of those
events leave the right-hand side continuous (a stretch starts with FE_dyn(0) = 0; at its end
FE_dyn = FE_res + FE_trans(0)): BDF's history stays valid across them and only the
parameters need to change. Here CVODES (through scikit-sundae, with the compiled graph's
right-hand side and sparse Jacobian as callbacks) finds the switching functions' roots itself,
the discrete update is applied at the root, and the solver is re-initialised only if the
update moved a state or changed the right-hand side there; otherwise the new discrete states
go into its user data and it steps on.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import sparse

from histmuscle.simulate.hybrid import Discrete, HybridSolution, _outputs, _unchanged

__all__ = ["integrate_warm"]

# A right-hand side counts as continuous across an update when it changes by less than this,
# relative to its largest entry (the update's own rounding is ~1e-16).
_CONTINUITY_RTOL = 1e-9
_ROOT_RETURN = 2  # CVODE's CV_ROOT_RETURN: the step stopped at a root of the events function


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
    """
    sksundae = _sksundae()
    t_eval = np.asarray(t_eval, dtype=float)
    t0 = float(t_eval[0])
    y, d = update(t0, np.array(y0, dtype=float), d0)
    data: dict[str, Any] = {"p": params(d)}
    watched = list(events)
    n_sw = int(np.size(roots(t0, y, data["p"]))) - len(watched)

    def rhsfn(t: float, yy: np.ndarray, yp: np.ndarray, ud: dict) -> None:
        yp[:] = rhs(t, yy, ud["p"])

    def jacfn(t: float, yy: np.ndarray, yp: np.ndarray, jj: np.ndarray, ud: dict) -> None:
        jj[:] = jac(t, yy, ud["p"])

    def eventsfn(t: float, yy: np.ndarray, ev: np.ndarray, ud: dict) -> None:
        ev[:] = roots(t, yy, ud["p"])

    n_ev = n_sw + len(watched)
    eventsfn.terminal = [True] * n_ev  # type: ignore[attr-defined]  # stop at every root
    eventsfn.direction = [0] * n_sw + [int(getattr(g, "direction", 0))  # type: ignore[attr-defined]
                                       for g in watched]
    options: dict[str, Any] = {
        "userdata": data, "rtol": rtol, "atol": atol, "linsolver": "sparse",
        "sparsity": sparsity, "jacfn": jacfn, "max_num_steps": 1_000_000,
        "max_step": 0.0 if not np.isfinite(max_step) else float(max_step),
    }
    if n_ev:
        options.update(eventsfn=eventsfn, num_events=n_ev)
    with warnings.catch_warnings():  # "custom sparse Jacobian ... ignored": jacfn is given
        warnings.filterwarnings("ignore", message="Custom sparse Jacobian", category=UserWarning)
        solver = sksundae.cvode.CVODE(rhsfn, **options)
    solver.init_step(t0, y)
    out_y = np.empty((t_eval.size, y.size))
    out_d: list[Discrete] = [d] * t_eval.size
    out_y[0] = y
    k = 1
    n_events = n_null = 0
    n_restarts = 1
    event_times: list[float] = []
    t_events: list[list[float]] = [[] for _ in watched]
    t_terminal: float | None = None
    null_tol = 1e-3 * np.asarray(atol, dtype=float)
    while k < t_eval.size:
        r = solver.step(float(t_eval[k]))
        if not r.success:
            raise RuntimeError(f"CVODES failed at t = {float(np.ravel(r.t)[-1]):.6g} s: "
                               f"{r.message}")
        t, y = float(np.ravel(r.t)[-1]), np.array(r.y, dtype=float).reshape(-1)
        if r.status != _ROOT_RETURN:  # reached the output time
            out_y[k], out_d[k] = y, d
            k += 1
            continue
        flags = np.asarray(r.i_events).reshape(-1, n_ev)[-1]
        for i, g in enumerate(watched):
            if flags[n_sw + i]:
                t_events[i].append(t)
                if getattr(g, "terminal", False) and t_terminal is None:
                    t_terminal = t
        if t_terminal is not None:
            break
        if not flags[:n_sw].any():
            continue
        joined = coalesce_s > 0.0
        if joined:  # roots right after this one are handled by the same update
            t_join = t + coalesce_s
            while t < t_join:
                r = solver.step(t_join)
                if not r.success:
                    raise RuntimeError(f"CVODES failed at t = {t:.6g} s: {r.message}")
                t, y = float(np.ravel(r.t)[-1]), np.array(r.y, dtype=float).reshape(-1)
        y2, d2 = update(t, y, d)
        if _unchanged(y, y2, d, d2, null_tol):
            n_null += 1
            continue
        n_events += 1
        event_times.append(t)
        if n_events > max_events:
            raise RuntimeError(f"more than {max_events} discrete events: chattering?")
        p2 = params(d2)
        f_old, f_new = rhs(t, y, data["p"]), rhs(t, y2, p2)
        data["p"] = p2
        d = d2
        moved = np.any(np.abs(y2 - y) > null_tol)
        if moved or np.max(np.abs(f_new - f_old)) > _CONTINUITY_RTOL * np.max(np.abs(f_old)):
            solver.init_step(t, y2)
            n_restarts += 1
        elif joined:
            # The stop at t_join left CVODES holding the event rows of the old discrete
            # states; a zero-length step makes it take the new ones, else every row the update
            # redefined counts as a crossing on the next step (null crossings of the default
            # hill_fd_fe jump 24 -> 5, the same jump).
            r = solver.step(t)
            if not r.success:
                raise RuntimeError(f"CVODES failed at t = {t:.6g} s: {r.message}")
        y = y2
    t_out, out_y, out_d = _outputs(t_eval, out_y, out_d, k, t_terminal, y, d)
    return HybridSolution(t_out, out_y, out_d, 0, 0, n_events, event_times, t_events,
                          t_terminal, n_null, n_restarts)
