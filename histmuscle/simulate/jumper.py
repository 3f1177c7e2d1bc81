"""Whole-body jumps: :func:`simulate` integrates a :class:`~histmuscle.simulate.reference.Jumper`
with one of the engines (:data:`ENGINES`) and collects a :class:`Trajectory`;
:func:`simulate_jump` starts it from the standing posture; :func:`simulate_to_dir` writes the
run folder."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from histmuscle.model.excitations import ExcitationPattern
from histmuscle.model.posture import JointPassive
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel
from histmuscle.resources import DATA_DIR
from histmuscle.simulate.compiled import compiled_jumper
from histmuscle.simulate.hybrid import CVODES, HybridSystem, integrate_hybrid
from histmuscle.simulate.reference import Jumper
from histmuscle.simulate.results import Trajectory

__all__ = [
    "DEFAULT_EXCITATIONS",
    "ENGINES",
    "JointPassive",
    "auto_engine",
    "Jumper",
    "Trajectory",
    "simulate",
    "simulate_jump",
    "simulate_to_dir",
]

DEFAULT_EXCITATIONS = DATA_DIR / "default_excitations.json"
ENGINES = ("sundials", "pinocchio")
# Default relative tolerances; absolute: a tenth, the same for every state. sundials at 1e-5:
# over the 3 default jumps' full second (push-off, flight, landing impact) and 12 seeded
# optimiser-like candidates (the embedded control + N(0, 0.1 x range); most stumble or fall,
# fibres at vmax and their length bound), COM against CVODES at rtol 1e-9, order <= 3
# (bench/README.md):
#   rtol 3e-5, velocities' atol 10x: worst 8.5 mm (hill_fd's landing), 5 of 15 > 1 mm,
#                                   71k right-hand sides in all;
#   rtol 3e-5, uniform atol:        worst 6.8 mm (a candidate), 3 > 1 mm, 85k;
#   rtol 1e-5, uniform atol:        worst 0.38 mm, median 0.016 mm, none > 1 mm, 134k.
# (At 1e-4 two of the candidates were 23 and 53 mm off; BDF order 2 at 3e-5: worst 2.3 mm.)
_DEFAULT_RTOL = {"sundials": 1e-5, "pinocchio": 1e-5}
# Crossings this close after an event are handled with it (fast_events): the legs of a
# symmetric jump cross within rounding of each other. Far below what the integrators resolve.
_COALESCE_S = 1e-8


def auto_engine(jumper: Jumper) -> str:
    """The engine ``"auto"`` takes: sundials where the compiled graph applies (an excitation
    pattern, every force on), else pinocchio."""
    return "sundials" if jumper.compilable else "pinocchio"


def simulate(
    jumper: Jumper,
    y0: np.ndarray,
    d0: dict,
    duration_s: float,
    output_dt_s: float = 0.002,
    method: str = "BDF",
    rtol: float | None = None,
    atol: float | None = None,
    stop_at_apex: bool = True,
    max_step: float = np.inf,
    use_jacobian: bool = True,
    standing_com_y_m: float | None = None,
    fast_events: bool = True,
    engine: str = "auto",
    collapse_below_m: float | None = None,
    jit: bool = False,
    max_steps: int = 300_000,
) -> Trajectory:
    """Integrate ``jumper`` from ``(y0, d0)`` for ``duration_s`` s and collect the results.

    ``engine``: ``"sundials"`` integrates the right-hand side compiled into one CasADi graph
    (:mod:`histmuscle.simulate.compiled`; needs an :class:`ExcitationPattern` and all force
    sources on; ``method`` is ignored), the graph and its sparse Jacobian as callbacks of
    SUNDIALS CVODES (scikit-sundae), whose own root finding stops at the discrete events,
    going on without a restart where an event leaves the right-hand side continuous
    (:func:`integrate_hybrid` with ``method="CVODES"``; BDF order <= 3); ``"pinocchio"``
    evaluates it with ``pin.aba`` and numpy and integrates with scipy's ``method`` (the
    reference); ``"auto"`` (default): :func:`auto_engine`. Default tolerances
    (``_DEFAULT_RTOL``; ``atol`` a tenth): 1e-5 (centre of mass of the default jumps over
    their whole second, from an rtol 1e-9 run: sundials 0.01-0.36 mm, pinocchio 0.06-0.61 mm;
    bench/README.md).

    ``fast_events``: at discrete-history events skip crossings whose update changes nothing,
    keep the solver going across updates of discrete states the dynamics ignore
    (:meth:`Jumper.same_dynamics`), restart the solver warm (last step size and Jacobian) and
    locate crossings by regula falsi (:func:`integrate_hybrid` options), and handle crossings
    within 1e-8 s of an event with it (the only one of these that applies to sundials, whose
    own loop skips null updates and restarts only where needed); False gives the
    cold-restart/bisection reference.
    ``jit`` (sundials): compile the graph to C first (:class:`CompiledJumper`; 20-40 s the
    first time, then loaded from a disk cache; about 2x faster). ``collapse_below_m``: stop
    when the COM falls below this height (see :meth:`Jumper.events`; the trajectory then
    records ``collapse_time_s`` in ``extra``). ``max_steps`` (sundials): the budget of solver
    steps over the run, past which it fails (a limit on work, not on wall time, so the result
    does not depend on the machine's load).

    Raises RuntimeError naming the time and the reason when the integration fails.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s}")
    if not (isinstance(max_steps, int) and max_steps > 0):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if engine not in (*ENGINES, "auto"):
        raise ValueError(f"unknown engine {engine!r}; choose from {(*ENGINES, 'auto')}")
    if engine == "auto":
        engine = auto_engine(jumper)
    compiled = engine == "sundials"
    rtol = _DEFAULT_RTOL[engine] if rtol is None else float(rtol)
    atol = 0.1 * rtol if atol is None else float(atol)
    n_out = int(np.floor(duration_s / output_dt_s + 1e-9))
    t_eval = np.linspace(0.0, n_out * output_dt_s, n_out + 1)
    if t_eval[-1] < duration_s - 1e-12:
        t_eval = np.append(t_eval, duration_s)
    if compiled:  # the graph, its Jacobian and event rows built before the clock starts
        if not jumper.compilable:
            raise ValueError(
                "engine 'sundials' needs an ExcitationPattern (burst parameters, not an "
                "excitation callable) and every force source on; use engine='pinocchio'"
            )
        c = compiled_jumper(jumper.model, jumper.pattern, jit)  # kept while the model lives
        c.jacobian_function()
        c.roots_function(0)
    jac = (
        jumper.jacobian if (use_jacobian and not compiled and method in ("BDF", "Radau")) else None
    )

    def counts() -> tuple[int, int]:
        if compiled:  # CVODES's right-hand-side and Jacobian evaluations
            st = c.stats
            return int(st.get("nfevals", 0)), int(st.get("n_call_jacF", 0))
        return jumper.n_rhs, jumper.n_jac

    n_rhs0, n_jac0 = counts()
    wall0 = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise"):
            events = jumper.events(
                stop_at_apex, probe=c.probe if compiled else None, collapse_below_m=collapse_below_m
            )
            coalesce = _COALESCE_S if fast_events else 0.0
            if compiled:
                system = c.hybrid_system(jumper, len(events), collapse_below_m)
            else:
                system = HybridSystem(
                    jumper.rhs, jumper.switching, jumper.update, jac, jumper.same_dynamics
                )
            sol = integrate_hybrid(
                system,
                y0,
                d0,
                t_eval,
                method=CVODES if compiled else method,
                rtol=rtol,
                atol=atol,
                max_step=max_step,
                events=events,
                skip_null_events=fast_events,
                warm_restart=fast_events,
                crossing="illinois" if fast_events else "bisection",
                coalesce_s=coalesce,
                max_steps=max_steps,
            )
    except (RuntimeError, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        raise RuntimeError(
            f"jumper integration failed ({jumper.model.plugin.name}): {exc}"
        ) from exc
    wall = time.perf_counter() - wall0
    n_rhs1, n_jac1 = counts()  # before the outputs pass, which evaluates the right-hand side
    traj = Trajectory.from_solution(
        jumper, sol, standing_com_y_m=standing_com_y_m, compiled=c if compiled else None
    )
    traj.wall_time_s = wall
    traj.n_rhs, traj.n_jac = n_rhs1 - n_rhs0, n_jac1 - n_jac0
    traj.n_steps = sol.n_steps
    traj.n_null_events = sol.n_null_events
    traj.n_restarts = sol.n_restarts
    traj.engine = engine
    if collapse_below_m is not None and len(sol.t_events) > 2 and sol.t_events[2]:
        traj.extra["collapse_time_s"] = sol.t_events[2][0]
    return traj


def _load_pattern(excitations: ExcitationPattern | str | Path | None) -> ExcitationPattern:
    if excitations is None:
        return ExcitationPattern.from_json(DEFAULT_EXCITATIONS)
    if isinstance(excitations, ExcitationPattern):
        return excitations
    return ExcitationPattern.from_json(excitations)


def simulate_jump(
    muscle_model: str | MuscleModel,
    excitations: ExcitationPattern | str | Path | None = None,
    duration_s: float = 1.5,
    *,
    output_dt_s: float = 0.002,
    method: str = "BDF",
    rtol: float | None = None,
    atol: float | None = None,
    stop_at_apex: bool = True,
    engine: str = "auto",
    jit: bool = False,
    **posture_options: Any,
) -> Trajectory:
    """Simulate a jump from the standing posture of :func:`histmuscle.model.posture.standing`.

    ``excitations``: a pattern, a JSON path, or None for ``data/default_excitations.json``.
    Initial activations are the pattern's excitations at t = 0 (the default pattern starts with
    the standing activations, so the body starts in equilibrium); fibres start in static
    equilibrium. Integration stops at ``duration_s`` or at the apex (``stop_at_apex``).
    ``muscle_model``: a registry name or a plugin instance (e.g. with options).
    Errors: unknown plugin -> the registry's ValueError; bad excitations -> the excitation
    module's errors; failed integration -> RuntimeError with the time and the reason.
    """
    from histmuscle.model.posture import standing_posture

    plugin = registry.get(muscle_model) if isinstance(muscle_model, str) else muscle_model
    pattern = _load_pattern(excitations)
    t0 = time.perf_counter()
    posture = standing_posture(**posture_options)
    jumper = Jumper(plugin, pattern)
    y0, d0 = jumper.initial_state(posture.q)
    traj = simulate(
        jumper,
        y0,
        d0,
        duration_s,
        output_dt_s,
        method,
        rtol,
        atol,
        stop_at_apex,
        standing_com_y_m=posture.com_y_m,
        engine=engine,
        jit=jit,
    )
    traj.total_wall_time_s = time.perf_counter() - t0
    return traj


def simulate_to_dir(
    muscle_model: str,
    excitations_path: str | None,
    duration_s: float,
    out_dir: str,
    engine: str = "auto",
    jit: bool = False,
) -> dict:
    """Simulate a jump and write ``summary.json``, ``grf.csv``, ``kinematics.csv``,
    ``muscles.csv`` and PNG plots into ``out_dir``. Returns the summary dict.

    The folder appears complete or not at all (:func:`histmuscle.io.run_dir.staged`): an
    earlier run in it is replaced as a whole; a folder holding files no command writes is
    refused before the simulation."""
    from histmuscle.io import run_dir

    with run_dir.staged(out_dir) as tmp:
        traj = simulate_jump(muscle_model, excitations_path, duration_s, engine=engine, jit=jit)
        traj.write(tmp)
    return traj.summary()
