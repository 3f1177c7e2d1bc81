"""IPOPT on the collocation NLPs of :mod:`histmuscle.collocation.transcription`.

:func:`solve` (IPOPT, MUMPS, structured derivatives, solver cached per NLP) and
:func:`solve_continuation` (tracking weight ``beta`` of the warm start's kinematics/GRF
lowered stage by stage to 0). With the exact Hessian of the scaled NLP, a consistent warm
start and a monotone barrier, tracking problems on 50 nodes converge in about 100 iterations
(``bench/bench_collocation.py``).

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import casadi as ca
import numpy as np

from histmuscle.blas import one_thread
from histmuscle.collocation.model import Solution
from histmuscle.collocation.transcription import NLP

__all__ = ["IPOPT_DUAL_WARM_START", "solve", "solve_continuation"]


class _IterateSink(ca.Callback):
    """IPOPT's iteration callback (CasADi ``iteration_callback``, called every iteration):
    hands every ``every``-th iterate to ``target({"w", "objective", "lam_x", "lam_g"})`` (the
    scaled variables, objective and multipliers).
    An exception there (a KeyboardInterrupt too: Python sees the signal only when it runs)
    stops IPOPT and is kept in ``error`` for :func:`solve` to re-raise; CasADi itself would
    only log it and go on."""

    def __init__(self, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.n = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1, "lam_p": np_}
        self.target: Callable[[dict], None] | None = None
        self.every, self.count = 1, 0
        self.error: BaseException | None = None
        self.construct("iterate_sink", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n[ca.nlpsol_out(i)], 1)

    def eval(self, arg: list) -> list:
        try:
            if self.target is not None and self.count % self.every == 0:
                d = dict(zip(ca.nlpsol_out(), arg, strict=True))
                self.target(
                    {
                        "w": np.array(d["x"]).ravel(),
                        "objective": float(d["f"]),
                        "lam_x": np.array(d["lam_x"]).ravel(),
                        "lam_g": np.array(d["lam_g"]).ravel(),
                    }
                )
            self.count += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised by solve()
            self.error = exc
            return [1]  # non-zero: stop
        return [0]


IPOPT_DUAL_WARM_START = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
"""IPOPT options to go on from a mid-solve iterate and its multipliers (:func:`solve`'s
``lam0``): no push off the bounds, and the barrier parameter where the runs here spend
their last hundreds of iterations (lg(mu) = -6)."""


@contextmanager
def _sigint_noted() -> Iterator[list]:
    """Ctrl-C during a CasADi solve only ends IPOPT (status NonIpopt_Exception_Thrown: CasADi
    catches the KeyboardInterrupt): note it, so :func:`solve` can raise it afterwards."""
    hits: list = []
    if threading.current_thread() is not threading.main_thread():
        yield hits
        return

    def handler(signum: int, _frame: Any) -> None:
        hits.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield hits
    finally:
        signal.signal(signal.SIGINT, previous)


def solve(
    nlp: NLP,
    max_iter: int = 1000,
    tol: float = 1e-6,
    print_level: int = 0,
    hessian: str = "exact",
    expand: bool = True,
    extra: dict | None = None,
    w0: np.ndarray | None = None,
    p: Any = None,
    structured: bool = True,
    jit: bool = False,
    on_iterate: Callable[[dict], None] | None = None,
    on_iterate_every: int = 10,
    lam0: tuple[np.ndarray, np.ndarray] | None = None,
    hessian_shift: float = 0.0,
) -> Solution:
    """Solve with IPOPT (MUMPS). ``hessian``: ``"exact"`` or ``"limited-memory"``;
    ``structured``: the derivatives (exact Hessian, constraint Jacobian, gradient) assembled
    from one point's (:mod:`histmuscle.collocation.hessian`; the NLPs of
    :func:`~histmuscle.collocation.transcription.build_jump` and
    :func:`~histmuscle.collocation.transcription.build_standing`),
    else CasADi's symbolic derivatives of the whole graph (the same matrices; minutes to
    build at 100 nodes); ``jit``: their point functions compiled to C (cached on disk,
    :func:`histmuscle.jit.jit_cache_dir`; ~1 min to compile once per model, then point
    derivatives ~4x and IPOPT iterations 1.5-2x faster);
    ``w0`` overrides the NLP's (scaled) initial guess, e.g. a previous solution's
    ``stats["w_opt"]`` of the same NLP layout; ``p`` the NLP parameter (``beta`` of
    :func:`~histmuscle.collocation.transcription.build_jump`, default 0). The solver is
    cached on the NLP per option set (building it costs ~30 s at 50 nodes with CasADi's
    derivatives, ~1 s structured). ``stats`` gets
    IPOPT's final primal and dual infeasibilities (``inf_pr``, ``inf_du``) and the largest
    unscaled constraint violation. ``on_iterate(iterate)``: called every ``on_iterate_every``
    IPOPT iterations with the current iterate (dict: scaled ``w``, ``objective``,
    multipliers ``lam_x``, ``lam_g``), e.g. to checkpoint a long solve; an exception it
    raises stops IPOPT and propagates from here, and so does Ctrl-C (a KeyboardInterrupt;
    CasADi alone would end IPOPT's solve and go on). ``lam0``: multipliers ``(lam_x, lam_g)``
    of ``w0`` (a mid-solve iterate): IPOPT then starts from them too
    (:data:`IPOPT_DUAL_WARM_START`), as if it had not stopped.
    ``hessian_shift``: a constant added to the exact Hessian's diagonal in the scaled
    variables (structured derivatives only). Where IPOPT must regularise the Hessian at nearly
    every iteration, it factorises the KKT matrix first unmodified, then with its own shift,
    raised until the inertia is right (2.7 factorisations per iteration on the smooth
    history plugin's jump); a shift at least that large makes the first factorisation the
    last. The steps are those of a damped (Levenberg-Marquardt) Newton method: IPOPT's
    convergence test uses the exact first derivatives, so it still ends at a KKT point of the
    NLP (another one where there are many), but the damped steps are shorter, and on a slow
    crawl its acceptable stop fires sooner and lower (bench/README.md).

    Termination: ``tol``, or IPOPT's "acceptable" level once the objective has changed by less
    than 1e-4 (relative) for 10 iterations: on the 100-node jump the tail past that point
    took 300 of 441 s for 0.5 % of the objective (1.7 mm of jump height)."""
    ipopt = {
        "max_iter": max_iter,
        "tol": tol,
        "print_level": print_level,
        "linear_solver": "mumps",
        "hessian_approximation": hessian,
        "mu_strategy": "adaptive",
        "acceptable_tol": 1e-3,
        "acceptable_iter": 10,
        "acceptable_obj_change_tol": 1e-4,
        "nlp_scaling_method": "gradient-based",
    }
    if on_iterate is not None and not (
        isinstance(on_iterate_every, (int, np.integer)) and on_iterate_every >= 1
    ):
        raise ValueError(
            f"on_iterate_every must be a positive whole number of iterations, "
            f"got {on_iterate_every!r}"
        )
    if extra:
        ipopt.update(extra)
    if lam0 is not None:
        ipopt.update(IPOPT_DUAL_WARM_START)
    opts: dict[str, Any] = {"expand": expand, "print_time": False, "ipopt": ipopt}
    structured = structured and "structure" in nlp.info
    if hessian_shift and not (structured and hessian == "exact"):
        raise ValueError(
            "hessian_shift applies to the structured exact Hessian only "
            f"(hessian={hessian!r}, structured={structured})"
        )
    key = repr(sorted((k, repr(v)) for k, v in ipopt.items())) + repr(
        (expand, structured, jit, hessian_shift)
    )
    cache = nlp.info.setdefault("_solvers", {})
    np_ = int(nlp.problem["p"].numel()) if "p" in nlp.problem else 0
    t0 = time.perf_counter()
    if key not in cache:
        # every solver gets the sink (idle without on_iterate): one solver per option set
        sink = _IterateSink(int(nlp.problem["x"].numel()), int(nlp.problem["g"].numel()), np_)
        opts.update(iteration_callback=sink)
        if structured:
            d = nlp.derivatives(jit, hessian_shift)
            opts.update(d if hessian == "exact" else {k: d[k] for k in ("jac_g", "grad_f")})
            # nlpsol would still differentiate the whole graph for the final multipliers of
            # the parameters (12 s at 100 nodes); IPOPT's own bound multipliers are kept
            opts.update(no_nlp_grad=True, calc_lam_p=False)
        cache[key] = (ca.nlpsol("colloc", "ipopt", nlp.problem, opts), sink)
    solver, sink = cache[key]
    t_build = time.perf_counter() - t0
    pv = np.zeros(np_) if p is None else np.atleast_1d(np.asarray(p, float))
    sink.target, sink.every = on_iterate, int(on_iterate_every)
    sink.count, sink.error = 0, None
    duals = {} if lam0 is None else {"lam_x0": lam0[0], "lam_g0": lam0[1]}
    t1 = time.perf_counter()
    try:
        # one BLAS thread: IPOPT's path (and optimum) depends on the thread count
        with _sigint_noted() as interrupted, one_thread():
            x0 = nlp.w0 if w0 is None else w0
            r = solver(x0=x0, lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg, p=pv, **duals)
    finally:
        sink.target = None
    if interrupted:
        raise KeyboardInterrupt("IPOPT interrupted")
    if sink.error is not None:
        raise sink.error
    t_solve = time.perf_counter() - t1
    st = solver.stats()
    T, *blocks = (np.array(z) for z in nlp.unpack(r["x"]))
    dur = float(T.ravel()[0]) if nlp.free_time else float(nlp.info["duration_s"])
    it = st.get("iterations", {})
    gv = np.array(r["g"]).ravel()
    viol = np.maximum(nlp.lbg - gv, 0.0) + np.maximum(gv - nlp.ubg, 0.0)
    stats = {
        "build_time_s": t_build,
        "return_status": st.get("return_status"),
        "w_opt": np.array(r["x"]).ravel(),
        "inf_pr": float(it["inf_pr"][-1]) if it.get("inf_pr") else float("nan"),
        "inf_du": float(it["inf_du"][-1]) if it.get("inf_du") else float("nan"),
        "max_constraint_violation": float(np.max(viol)) if viol.size else 0.0,
    }
    return Solution(
        status=str(st.get("return_status")),
        success=bool(st.get("success")),
        iterations=int(st.get("iter_count", -1)),
        solve_time_s=t_solve,
        objective=float(r["f"]),
        time_s=dur * nlp.info.get("tau", np.linspace(0.0, 1.0, nlp.n_points)),
        **{k: z.T for k, z in zip(("q", "v", "a", "x", "u", "vm"), blocks, strict=True)},
        stats=stats,
    )


def solve_continuation(
    nlp: NLP,
    betas: tuple = (1.0, 0.1, 0.01, 0.001, 0.0),
    *,
    resume: dict | None = None,
    on_progress: Callable[[dict], None] | None = None,
    **kwargs: Any,
) -> tuple[Solution, list[dict]]:
    """Solve ``nlp`` (built with ``track`` and ``predictive=True``) for each tracking weight
    ``beta`` in turn, each warm-started from the previous solution; the last one (``beta = 0``:
    the pure predictive problem) is returned with a log of the stages (``beta``, status,
    iterations, solve time, objective). A ``beta`` of None solves ``nlp`` without a parameter
    (a tracking NLP). ``kwargs`` go to :func:`solve`. Iterations and solve times in the
    returned solution are the totals over the logged stages (a resumed stage counts from
    its resumption).

    ``on_progress(state)``: called every ``on_iterate_every`` IPOPT iterations (a ``kwargs``
    of :func:`solve`) and after each stage with the state ``{"stage": index of the stage
    under way, "w": its current (scaled) iterate, "objective": f(w), "log": the finished
    stages, "lam": the iterate's multipliers (lam_x, lam_g), None at a stage's start}``
    (after a stage: the next index and its start). ``resume``: such a state to go on from;
    earlier stages are not solved again, and a mid-stage state resumes with its multipliers
    (``lam0`` of :func:`solve`); a state past the last stage re-solves the last one from
    its solution."""
    stage, w, log, lam = (
        (0, nlp.w0, [], None)
        if resume is None
        else (
            min(int(resume["stage"]), len(betas) - 1),
            np.asarray(resume["w"], float),
            list(resume["log"]),
            resume.get("lam"),
        )
    )
    if stage < len(log):  # past the last stage: re-solve it from its solution
        log, lam = log[:stage], None
    sol = None
    for i in range(stage, len(betas)):
        b = betas[i]
        watch = (
            None
            if on_progress is None
            else (
                lambda it, i=i: on_progress(
                    {
                        "stage": i,
                        "w": it["w"],
                        "objective": it["objective"],
                        "log": list(log),
                        "lam": (it["lam_x"], it["lam_g"]),
                    }
                )
            )
        )
        sol = solve(nlp, w0=w, p=b, on_iterate=watch, lam0=lam, **kwargs)
        lam = None
        log.append(
            {
                "beta": None if b is None else float(b),
                "status": sol.status,
                "iterations": sol.iterations,
                "solve_time_s": sol.solve_time_s,
                "objective": sol.objective,
                "build_time_s": sol.stats["build_time_s"],
            }
        )
        w = sol.stats["w_opt"]
        if on_progress is not None:
            on_progress(
                {"stage": i + 1, "w": w, "objective": sol.objective, "log": list(log), "lam": None}
            )
    assert sol is not None
    sol.iterations = int(sum(z["iterations"] for z in log))
    sol.solve_time_s = float(sum(z["solve_time_s"] for z in log))
    sol.stats["build_time_s"] = float(sum(z["build_time_s"] for z in log))
    sol.stats["stages"] = log
    return sol, log
