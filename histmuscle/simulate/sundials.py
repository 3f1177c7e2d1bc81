"""Hybrid integration with SUNDIALS CVODES kept warm across events (scikit-sundae).

CasADi's CVODES re-initialises at every call, so each discrete event of a history model
restarts BDF at order 1 with fresh Jacobians (~54 times per ``hill_fd_fe`` jump). Most of those
events leave the right-hand side continuous (a stretch starts with FE_dyn(0) = 0; at its end
FE_dyn = FE_res + FE_trans(0)): BDF's history stays valid across them and only the
parameters need to change. Here CVODES (through scikit-sundae, with the compiled graph's
right-hand side, sparse Jacobian and event rows as callbacks) integrates from output time to
output time and stops at each root of the switching functions, which its own root finding
locates on its interpolant; the discrete update is applied there, and the solver is
re-initialised only if the update moved a state or changed the right-hand side by more than
its error test absorbs (``_JUMP_WRMS``); otherwise the new discrete states go into its user
data and it goes on.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import threading
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import sparse

from histmuscle.simulate.hybrid import Discrete, HybridSolution, terminal_outputs, update_unchanged

__all__ = ["integrate_warm"]

# BDF steps on across an update that changes the right-hand side by df when h df, h the last
# step, is this small in the error norm (the weighted RMS that CVODES's error test bounds by 1):
# its corrector and error test absorb such a jump, where a restart costs ~5 steps at order 1.
# Default hill_fd_fe jump, restarts / right-hand sides / COM error vs rtol 1e-9 at 0 (restart
# at any change), 0.1, 0.3, 1: 22 / 1265 / 0.629 mm, 14 / 1140 / 0.638, 12 / 1108 / 0.627,
# 4 / 1108 / 0.732 (MTU force error 21 N at each).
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


def _step(solver: Any, tt: float, t_end: float) -> tuple[Any, str]:
    """CVODES to ``tt`` (or its next root); scikit-sundae prints SUNDIALS's error messages:
    they are returned instead, for the caller to show unless it handles the error. Only in
    the main thread: the redirection swaps ``sys.stdout`` for the whole process, and two
    threads' overlapping swaps could leave it swapped (e.g. a dask worker's task threads)."""
    if threading.current_thread() is not threading.main_thread():
        return solver.step(tt, method="normal", tstop=t_end), ""
    said = io.StringIO()
    with contextlib.redirect_stdout(said):
        r = solver.step(tt, method="normal", tstop=t_end)
    return r, said.getvalue()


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
    max_steps: int = 300_000,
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
    (:func:`integrate_hybrid`'s option; at least ``_PAST_ROOT_S`` here). ``n_restarts`` counts
    the (re)initialisations, ``n_steps`` the times the right-hand side was first called at a
    later time (steps tried).
    ``max_steps``: the budget of solver work, steps tried over the whole run; beyond it the
    run fails (RuntimeError) instead of grinding on (the default jumps take 1,000-3,000, the
    slowest of 200 random valid ``hill_fd_fe`` patterns 72,000).
    ``max_order``: BDF's highest order. 3 by default: orders 4-5 are unstable for lightly damped
    modes far off the real axis, and the jumper's light foot segments ring in flight (arch and
    toe modes near -120 + 950j and -11 + 180j per s); on the default ``hill`` jump order 3
    takes 1375 right-hand sides instead of 1914, at the same accuracy.

    CVODES checks the rows at every internal step end and locates a sign change on its
    interpolant (to ~1e-14 s); the Python side runs only at output times and roots (a loop
    taking one internal step per call and locating the crossings itself was 1.1-1.3x slower
    on the default jumps).
    """
    sksundae = _sksundae()
    t_eval = np.asarray(t_eval, dtype=float)
    t0, t_end = float(t_eval[0]), float(t_eval[-1])
    y, d = update(t0, np.array(y0, dtype=float), d0)
    # t_a, t_b: the last two distinct times the right-hand side was called at (the last step)
    data: dict[str, Any] = {"p": params(d), "t_a": t0, "t_b": t0, "n_steps": 0}
    watched = list(events)
    n_rows = roots(t0, y, data["p"]).size
    n_sw = n_rows - len(watched)
    terminal = [bool(getattr(g, "terminal", False)) for g in watched]

    def rhsfn(t: float, yy: np.ndarray, yp: np.ndarray, ud: dict) -> None:
        if t != ud["t_b"]:
            ud["n_steps"] += t > ud["t_b"]
            ud["t_a"], ud["t_b"] = ud["t_b"], t
        yp[:] = rhs(t, yy, ud["p"])

    def jacfn(t: float, yy: np.ndarray, yp: np.ndarray, jj: np.ndarray, ud: dict) -> None:
        jj[:] = jac(t, yy, ud["p"])

    def rowsfn(t: float, yy: np.ndarray, ee: np.ndarray, ud: dict) -> None:
        ee[:] = roots(t, yy, ud["p"])

    rowsfn.terminal = [False] * n_rows  # type: ignore[attr-defined]  # stops are ours
    rowsfn.direction = [0] * n_sw + [  # type: ignore[attr-defined]
        int(np.sign(getattr(g, "direction", 0))) for g in watched
    ]
    options: dict[str, Any] = {
        "userdata": data,
        "rtol": rtol,
        "atol": atol,
        "linsolver": "sparse",
        "sparsity": sparsity,
        "jacfn": jacfn,
        "max_num_steps": int(max_steps),
        "max_order": int(max_order),
        "max_step": 0.0 if not np.isfinite(max_step) else float(max_step),
    }
    if n_rows:
        options.update(eventsfn=rowsfn, num_events=n_rows)
    with warnings.catch_warnings():  # "custom sparse Jacobian ... ignored": jacfn is given
        warnings.filterwarnings("ignore", message="Custom sparse Jacobian", category=UserWarning)
        solver = sksundae.cvode.CVODE(rhsfn, **options)
    solver.init_step(t0, y)

    after_root = False
    stalled = [0]  # consecutive CVODES calls that returned at the time they started from

    def restart() -> None:
        """Re-initialise CVODES at the current ``(t, y)`` (BDF from order 1)."""
        nonlocal n_restarts
        solver.init_step(t, y)
        data["t_a"] = data["t_b"] = t
        n_restarts += 1

    def advance(tt: float) -> tuple[float, np.ndarray, np.ndarray | None]:
        """(t, y, rows hit): to ``tt``, or to the first root before it (hit: a mask), from the
        last state returned (``t``, ``y``, as updated)."""
        nonlocal after_root
        if 0.0 < abs(tt - t) < 2.0 * np.finfo(float).eps * max(abs(t), abs(tt)):
            # a rounding step away (an output time at a root): y is the state there; CVODES,
            # if just restarted, would refuse ("tout too close to t0")
            after_root = False
            return tt, y.copy(), None
        r, said = _step(solver, tt, t_end)
        if after_root and (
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
            restart()
            r, said = _step(solver, tt, t_end)
        if said:
            sys.stdout.write(said)
        if not r.success:
            raise RuntimeError(f"CVODES failed after t = {t:.6g} s: {r.message}")
        if data["n_steps"] > max_steps:
            raise RuntimeError(
                f"CVODES took more than max_steps = {max_steps} steps by t = {t:.6g} s"
            )
        after_root = r.status == _ROOT_RETURN
        hit = np.asarray(r.i_events[-1]) != 0 if after_root else None
        for name in ("_i", "_t", "_y"):  # scikit-sundae keeps every root; copied at each call
            getattr(rowsfn, name, []).clear()
        t_new = float(np.ravel(r.t)[-1])
        stalled[0] = stalled[0] + 1 if t_new == t else 0
        if stalled[0] > _MAX_STALLED_CALLS:
            raise RuntimeError(f"CVODES made no progress past t = {t!r} s (roots at t)")
        return t_new, np.array(r.y, dtype=float).reshape(-1), hit

    out_y = np.empty((t_eval.size, y.size))
    out_d: list[Discrete] = [d] * t_eval.size
    out_y[0] = y
    k = 1
    t = t0
    n_events = n_null = 0
    n_restarts = 1
    event_times: list[float] = []
    t_events: list[list[float]] = [[] for _ in watched]
    t_terminal: float | None = None
    null_tol = 1e-3 * np.asarray(atol, dtype=float)

    def watch(t: float, hit: np.ndarray) -> bool:
        """Record the watched rows hit at ``t``; True if one of them is terminal."""
        nonlocal t_terminal
        for i in np.flatnonzero(hit[n_sw:]):
            t_events[i].append(t)
            if terminal[i] and t_terminal is None:
                t_terminal = t
        return t_terminal is not None

    while k < t_eval.size:
        t_next = float(t_eval[k])
        t, y, hit = advance(t_next)
        if hit is not None and not watch(t, hit) and hit[:n_sw].any():
            # the update is applied a little past the root, and handles the roots up to there;
            # an output time on the way is recorded before it
            t_c = min(t + max(coalesce_s, _PAST_ROOT_S), t_end)
            while t < t_c and t_terminal is None:
                if t == t_next:
                    out_y[k], out_d[k] = y, d
                    k += 1
                    t_next = float(t_eval[k])
                t, y, more = advance(min(t_c, t_next))
                if more is not None:
                    watch(t, more)
            if t_terminal is None:
                y2, d2 = update(t, y, d)
                if update_unchanged(y, y2, d, d2, null_tol):
                    n_null += 1
                else:
                    n_events += 1
                    event_times.append(t)
                    if n_events > max_events:
                        raise RuntimeError(f"more than {max_events} discrete events: chattering?")
                    p2 = params(d2)
                    f_old, f_new = rhs(t, y, data["p"]), rhs(t, y2, p2)
                    h = abs(data["t_b"] - data["t_a"])
                    jump = h * (f_new - f_old) / (rtol * np.abs(y) + atol)
                    data["p"], d = p2, d2
                    moved = np.any(np.abs(y2 - y) > null_tol)
                    y = y2
                    if moved or np.sqrt(np.mean(jump * jump)) > _JUMP_WRMS:
                        restart()
                    elif not after_root:
                        # CVODES compares the rows' next values with their last ones, here
                        # from before the update (after a root return, not this coalesced
                        # time, it re-evaluates them): a second call at t evaluates them under
                        # the new parameters (a root it reports is a row the update redefined)
                        advance(t)
        if t_terminal is not None:
            break
        if t == t_next:
            out_y[k], out_d[k] = y, d
            k += 1
    t_out, out_y, out_d = terminal_outputs(t_eval, out_y, out_d, k, t_terminal, y, d)
    return HybridSolution(
        t_out,
        out_y,
        out_d,
        0,
        data["n_steps"],
        n_events,
        event_times,
        t_events,
        t_terminal,
        n_null,
        n_restarts,
    )
