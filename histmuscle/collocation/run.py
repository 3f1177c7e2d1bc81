"""Predictive (or tracking) jump by direct collocation, written like the forward simulator's
output.

:func:`collocate_to_dir`:

1. warm start: the forward simulation of the default jump (``data/default_excitations.json``,
   plugin ``hill``: with the history plugins these excitations do not make a jump), or the
   excitations and take-off time of ``track_dir`` or ``warm_start_dir``, integrated node by
   node by the NLP's own discretised dynamics
   (:func:`histmuscle.collocation.guess.consistent_guess`; the predictive stance ends where
   they take off on this mesh, :func:`_takeoff_stance`), so IPOPT starts feasible; or an
   earlier solution of the same plugin interpolated to the new mesh
   (:func:`interpolated_solution`);
2. :func:`histmuscle.collocation.transcription.build_jump` (predictive: maximum height; with
   ``track_dir``: least-squares tracking of the reference's joint angles, hip height and GRF),
   solved with IPOPT (MUMPS, exact Hessian, monotone barrier). The predictive problem is
   solved by continuation (:data:`CONTINUATION`): a tracking term of the warm start's own
   kinematics and GRF with weight 1, 0.1, 0.01, 0.001, then 0, each stage warm-started from
   the previous one (straight from the warm start, or ending at 0.01, IPOPT wandered off with
   huge dual infeasibility; L-BFGS did not converge either); checkpointed into
   ``out_dir/checkpoint.npz`` as it goes (``resume=True`` continues from there);
3. ``summary.json``, ``kinematics.csv``, ``grf.csv``, ``muscles.csv`` (node values, the
   columns of ``histmuscle simulate``), ``solution.npz`` (every node array: the warm start of
   a finer mesh) and, with ``replay_solution``, the optimal excitations replayed in the
   forward simulator (held piecewise constant, as the NLP's activation dynamics see them):
   ``resim_hip_height_rmse_m`` is the RMSE of the hip (``trunk_ty``) height between the two
   at the nodes.

Imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
import warnings
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from histmuscle.collocation.guess import (
    consistent_guess,
    excitations_from_trajectory,
    group_excitations,
    guess_reference,
)
from histmuscle.collocation.hessian import checked_hessian_shift
from histmuscle.collocation.mesh import Mesh
from histmuscle.collocation.model import CollocationModel, G, Solution
from histmuscle.collocation.solver import solve_continuation
from histmuscle.collocation.symmetric import SymmetricCollocationModel
from histmuscle.collocation.transcription import (
    GRF_RATE_WEIGHT,
    NLP,
    OBJECTIVES,
    SKELETON_SCHEME,
    build_jump,
    mesh_of,
)
from histmuscle.io import run_dir
from histmuscle.io.force_plate import GrfTarget, flight_height_m
from histmuscle.model.posture import StandingPosture
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel

if TYPE_CHECKING:
    from histmuscle.simulate.results import Trajectory

__all__ = ["collocate_to_dir", "reference_from_dir", "replay"]

DEFAULT_SCHEME = "radau2"
"""Discretisation of every state (:mod:`histmuscle.collocation.mesh`): Radau IIA with two
points per interval (order 3, L-stable). The first-order scheme it replaced
(:data:`FIRST_ORDER_SCHEME`) let the predictive optimum lean on its own error: replayed in the
forward simulator, a 0.35 m optimum at 50 nodes drifted 6.8 cm (hip height); radau2 at 50
nodes replays within 0.1 mm. It is solved from a first-order solution (see
:func:`collocate_to_dir`), where IPOPT converges in a few hundred iterations: from a shooting
warm start directly, radau2 crawled (Hessian regularisation ~1e2 every iteration)."""
FIRST_ORDER_SCHEME = SKELETON_SCHEME
"""Trapezoidal q, backward-Euler v and muscle states: the pre-solve of a Radau problem, and
the default scheme of plugins with history states (:func:`default_scheme`)."""
IPOPT_WARM = {"bound_push": 1e-8, "bound_frac": 1e-8, "mu_init": 1e-4, "mu_strategy": "monotone"}
"""IPOPT options: keep the (feasible) warm start instead of pushing it off the bounds, and a
monotone barrier (the adaptive strategy raised mu to ~25 within 3 iterations on the jump and
never recovered). Termination: :func:`histmuscle.collocation.solver.solve`."""


CONTINUATION = (1.0, 0.1, 0.01, 0.001, 0.0)
"""Weights of the tracking term (of the warm start's kinematics and GRF) in the predictive
continuation; the last stage (0) is the pure predictive problem."""
RESIM_TOLERANCE_M = 0.01
"""The cross-check of the two solvers: the optimal excitations replayed in the forward
simulator reproduce the stance-phase hip height within this RMSE, else ``collocate_to_dir``
warns and ``summary["resim_within_tolerance"]`` is False (seen: 50 radau2 nodes, an optimum
of 0.404 m that replays 4.1 cm off and jumps 0.152 m)."""
TAKEOFF_GRF_BW = 0.05
"""Vertical GRF (body weights) below which the predictive stance counts as ended (without
this constraint two optima ended the stance mid-push, at 0.8 and 1.4 BW)."""
TAKEOFF_SEARCH_WINDOW = 0.1
"""A warm start's excitations are integrated this fraction past the run's recorded take-off
to find where they take off on the mesh (:func:`_takeoff_stance`)."""
TAKEOFF_SEARCH_STEP, TAKEOFF_SEARCH_STEPS = 0.005, 10
"""Then the stance is lengthened by at most this many steps of this fraction while its final
vertical GRF is above the take-off bound and falls (:func:`_takeoff_stance`)."""
CONTINUATION_FROM_RUN = (0.001, 0.0)
"""The continuation when warm-started from another run's excitations (a shooting optimum, a
simulation, another plugin's solution)."""
CONTINUATION_FROM_SOLUTION = (0.0,)
"""The continuation when warm-started from an earlier solution (``warm_start_dir``): the pure
problem at once. radau2, 50 nodes, from the first-order solution: 327 iterations, 265 s,
0.3756 m; with a first stage at beta = 0.001: 387 iterations, 332 s, 0.3751 m (that stage's
barrier restart cost 1.3 cm of height that the second did not win back)."""
SMOOTHING_SCALE = 3.0
"""The collocation's ``hill_fd_fe_smooth``: every smoothing width and fast time constant
(:data:`histmuscle.muscles.hill_fd_fe_smooth.SMOOTHING_DEFAULTS`) times this factor
(:meth:`MuscleModel.scaled`). The predictive jump (first order, 50 nodes, from the
re-optimised ``hill_fd_fe`` jump) converged at 3x (329 iterations, 393 s) and not at 1x
(662 iterations, 900 s wall limit, then restoration); the sharper switches (curvature
~1 / width) left IPOPT's KKT system ill-conditioned. The cost in fidelity, force RMSE
against ``hill_fd_fe`` on the nine Herzog & Leonard (2002) ramps and a stretch-shorten
cycle: at most 0.22 N at 3x against 0.15 N at 1x (peaks 25-39 N). The replay simulates the
same scaled plugin."""
TARGET_TRUNK_PITCH_BOUNDS_RAD = (-0.8, 0.1)
"""How far the trunk may pitch from standing (negative: forward) when tracking a force-plate
target, which says nothing of the posture. People bend forward at the hips and knees in a
countermovement; with the vertical GRF and COM alone, the tracking found a straight-legged
hinge with the trunk ~90 deg forward, or a deep knee bend with the trunk 34 deg backward and
the hip extensors nearly idle. The model's own maximal jump leans forward to 0.72 rad."""
IPOPT_FROM_SOLUTION = {"acceptable_tol": 1e-2, "acceptable_constr_viol_tol": 1e-6}
"""IPOPT's acceptable level when warm-started from a solution (mesh refinement, the Radau
stage after the first-order pre-solve): near the optimum the dual infeasibility stalls at
~1e-3 while the objective changes < 1e-4 (relative) over 10 iterations; the constraints must
still hold to 1e-6 (on the 50-node radau2 jump this stop came after 286 iterations instead of
a crawl past 300 in the first stage alone)."""


def collocation_plugin(
    muscle_model: str, smoothing_scale: float | None = None, options: dict[str, Any] | None = None
) -> MuscleModel:
    """The plugin ``muscle_model`` (with ``options``) as the collocation uses it: a smooth
    plugin (one with :attr:`~histmuscle.muscles.base.MuscleModel.smoothing_widths`) at
    ``smoothing_scale`` (default :data:`SMOOTHING_SCALE`) times its default widths
    (:meth:`~histmuscle.muscles.base.MuscleModel.scaled`); ValueError if a scale other than 1
    is asked of a plugin without widths."""
    plugin = registry.get(muscle_model, **(options or {}))
    if not plugin.smoothing_widths:
        if smoothing_scale not in (None, 1.0):
            raise ValueError(
                f"smoothing_scale: muscle model {muscle_model!r} has no smoothing widths to scale"
            )
        return plugin
    scale = SMOOTHING_SCALE if smoothing_scale is None else float(smoothing_scale)
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"smoothing_scale must be a positive number, got {smoothing_scale!r}")
    return plugin.scaled(scale)


def default_scheme(plugin: MuscleModel) -> Any:
    """:data:`DEFAULT_SCHEME` (radau2), or :data:`FIRST_ORDER_SCHEME` for a plugin with
    history states (``hill_fd_fe_smooth``): its radau2 KKT systems cost ~7.5 s per IPOPT
    iteration at 50 nodes (MUMPS; ~0.8 s for ``hill``; METIS ordering, a capped pivot
    tolerance: no gain), ~40 min for a solve, while its first-order optimum (50 nodes, 393 s)
    already replays within 4.0 mm hip-height RMSE (the criterion is 1 cm)."""
    return FIRST_ORDER_SCHEME if plugin.history_states else DEFAULT_SCHEME


HISTORY_HESSIAN_SHIFT = 0.01
"""The Hessian shift (:func:`histmuscle.collocation.solver.solve`, scaled variables) of
plugins with history states: IPOPT regularised the smooth plugin's Hessian at nearly every
iteration, after a first, failed factorisation without (2.7 MUMPS factorisations per
iteration). Larger shifts stop sooner and lower (0.03: 4.6 min, 0.122 m; 0.1: 2.0 min,
0.112 m, from a 0.109 m start; 0.02 stalled from one start). Measured with
:data:`IPOPT_WITH_SHIFT`: bench/README.md."""


IPOPT_WITH_SHIFT = {"perturb_dec_fact": 0.8}
"""IPOPT options of a solve with a Hessian shift: about half of the iterations still need
IPOPT's own regularisation on top of it (454 of 919), and IPOPT then tries its last value
x 0.8 first instead of / 3 (its default ``perturb_dec_fact``), which more often holds.
``hill_fd_fe_smooth``, 100 nodes, ``--jit``, alone, shift 0.01: from the quick study's
``out/cmj/modified`` 297 + 620 iterations, 9.3 min, 0.142 m, replay 6.4 mm (557 + 890,
14.7 min, 0.146 m with IPOPT's default; without a shift the second stage left the feasible
region and stalled); from its control 290 + 107, 4.0 min, 0.123 m, replay 4.0 mm (322 + 448,
9.7 min, 0.132 m; without a shift still improving at 16 min): sooner, a few per cent lower,
as IPOPT's acceptable stop falls elsewhere on the crawl."""


def default_hessian_shift(plugin: MuscleModel) -> float:
    """:data:`HISTORY_HESSIAN_SHIFT` for a plugin with history states, else 0 (``hill``
    converges without one; its 5-minute target was met without it and it was not measured
    with one)."""
    return HISTORY_HESSIAN_SHIFT if plugin.history_states else 0.0


def default_paths(plugin: MuscleModel) -> str:
    """The collocation's path model (:data:`~histmuscle.collocation.model.PATH_MODELS`)
    for ``plugin``: ``exact``, or ``surrogate`` for a plugin with history states. Why: the
    smooth plugin's 100-node jump (first order, from the re-optimised ``hill_fd_fe`` jump,
    ``--jit``) converges with the surrogates in 453 iterations (5.5 min, replay 0.6 mm),
    while with the exact paths IPOPT's first stage was still improving after 675 iterations
    (~8 min; an earlier, infeasible start fell into the restoration phase); its first-order
    scheme's own error (~1 cm at 100 nodes) dwarfs the surrogates' anyway, while radau2
    (``hill``) needs the exact paths to replay within 1 cm."""
    return "surrogate" if plugin.history_states else "exact"


def held_excitation(time_s: np.ndarray, u_groups: np.ndarray, group_index: np.ndarray):
    """Per-MTU excitation callable u(t) of node excitations ``u_groups`` (N, n_groups) at
    ``time_s`` (N,), MTU i driven by group ``group_index[i]``: on (t_k, t_k+1] the value at
    node k+1, the control the NLP's activation dynamics imply (backward Euler; on a Radau
    mesh the excitation is held over each interval, whose last point this is); after the
    last node its value. Linear interpolation between the nodes would shift the activation by
    ~h/2 and, at 50 backward-Euler nodes, the replayed hip height by ~2 cm."""
    t = np.asarray(time_s, float)
    ug = np.asarray(u_groups, float)[:, np.asarray(group_index, np.intp)]
    last = len(t) - 1

    def u(tt: float) -> np.ndarray:
        return ug[int(np.clip(np.searchsorted(t, tt - 1e-12, side="left"), 0, last))]

    return u


def _simulate_held(
    plugin: str | MuscleModel,
    time_s: np.ndarray,
    u_groups: np.ndarray,
    posture: StandingPosture,
    after_s: float,
) -> Trajectory:
    """The forward simulation of node excitations (:func:`held_excitation`) from ``posture``
    over the stance ``[0, time_s[-1]]`` and ``after_s`` on to take-off and apex (the last
    excitations held), sampled at a 200th of the stance."""
    from histmuscle.model.excitations import GROUPS
    from histmuscle.simulate.jumper import Jumper, simulate

    jumper = Jumper(plugin)
    group_index = np.array([GROUPS.index(g) for g in jumper.model.table.groups], dtype=np.intp)
    jumper.set_excitation(held_excitation(time_s, u_groups, group_index))
    y0, d0 = jumper.initial_state(posture.q, activation=np.maximum(posture.activation, 0.01))
    T = float(time_s[-1])
    return simulate(
        jumper,
        y0,
        d0,
        T + after_s,
        output_dt_s=T / 200,
        stop_at_apex=True,
        standing_com_y_m=posture.com_y_m,
    )


def replay_to_dir(
    solution_dir: str | Path,
    muscle_model: str | MuscleModel,
    out_dir: str | Path,
    after_s: float = 0.5,
) -> Trajectory:
    """Forward-simulate a ``collocate`` output's excitations (its :data:`SOLUTION_FILE`, from
    its standing posture) with any plugin: over the stance and ``after_s`` on (the last
    excitations held) to take-off and apex. Writes ``out_dir`` as ``histmuscle simulate``
    does, with the posture (``posture.json``); returns the Trajectory."""
    from histmuscle.model.posture import standing_posture

    src = Path(solution_dir)
    if not (src / SOLUTION_FILE).is_file():
        raise FileNotFoundError(f"{src}: no {SOLUTION_FILE} (give a `collocate` output folder)")
    with np.load(src / SOLUTION_FILE) as z:
        T, tau, u = float(z["T"]), np.asarray(z["tau"], float), np.atleast_2d(z["u"]).T
    posture_args = _posture_args(src)
    traj = _simulate_held(muscle_model, T * tau, u, standing_posture(**posture_args), after_s)
    out = Path(out_dir)
    traj.write(out)
    _write_posture(out, posture_args)
    return traj


def replay(
    cm: CollocationModel, sol: Solution, posture: StandingPosture, after_s: float = 0.5
) -> tuple[dict, Trajectory]:
    """Forward-simulate the optimal excitations with the NLP's own plugin instance (its
    options included) over [0, T] and on for ``after_s`` (the last excitations held) to its
    take-off and apex. Returns (metrics, the replay's Trajectory): hip-height RMSE at the
    nodes and the NLP's height measure on the replay's state at T."""
    traj = _simulate_held(cm.plugin, sol.time_s, sol.u, posture, after_s)
    T = float(sol.time_s[-1])
    iy = 1  # trunk_ty
    sim = np.interp(sol.time_s, traj.time_s, traj.q[:, iy])
    rmse = float(np.sqrt(np.mean((sim - sol.q[:, iy]) ** 2)))
    # the NLP's height measure on the replay's state at T (COM height + v_y^2 / 2g)
    k = min(200, traj.time_s.size - 1)  # the sample at T
    c, vc = (np.array(z).ravel() for z in cm.com_function()(traj.q[k], traj.v[k]))
    height = float(c[1] + max(float(vc[1]), 0.0) ** 2 / (2 * G) - posture.com_y_m)
    stance = traj.time_s <= T + 1e-12
    return {
        "resim_hip_height_rmse_m": rmse,
        "resim_com_apex_rise_m": height,
        "resim_wall_time_s": traj.wall_time_s,
        "resim_takeoff_time_s": traj.takeoff_time_s,
        "resim_jump_height_m": traj.flight_height(),
        "resim_peak_vertical_grf_bw": float(np.max(traj.grf_N[stance, 1]) / (cm.mass_kg * G)),
    }, traj


def _kinematics_column(coordinate: str) -> str:
    """The ``kinematics.csv`` column of a coordinate (m for the base translations, else rad)."""
    return f"{coordinate}_{'m' if coordinate in ('trunk_tx', 'trunk_ty') else 'rad'}"


def reference_from_dir(
    track_dir: str | Path,
    cm: CollocationModel,
    n_points: int,
    tau: np.ndarray | None = None,
    control_tau: np.ndarray | None = None,
    duration_s: float | None = None,
) -> dict:
    """Tracking reference from a ``histmuscle simulate`` / ``jump`` output folder.

    Reads ``summary.json`` (stance = [0, ``duration_s``], default [0, ``takeoff_time_s``],
    else the whole record),
    ``kinematics.csv`` and ``grf.csv`` and samples them at ``n_points`` times (normalised
    ``tau``, default uniform; the excitations at ``control_tau``, default ``tau``, see
    :attr:`histmuscle.collocation.mesh.Mesh.control_tau`): ``q`` (nq, N) with the
    joint angles and ``trunk_ty`` (hip height; ``trunk_tx`` is NaN, i.e. not tracked),
    ``grf`` (2, N) in N, ``T``, and, if ``muscles.csv`` has them, the group excitations
    ``u`` (13, N) for the warm start.
    """
    d = Path(track_dir)
    cm_red, cm = cm, cm.full  # the folder has every coordinate and MTU
    summary = run_dir.read_summary(d)
    kin = run_dir.read_columns(d / run_dir.KINEMATICS)
    grf = run_dir.read_columns(d / run_dir.GRF)
    T = duration_s or summary.get("takeoff_time_s") or float(kin["time_s"][-1])
    tn = float(T) * (np.linspace(0.0, 1.0, n_points) if tau is None else np.asarray(tau, float))
    q = np.full((cm.nq, n_points), np.nan)
    for i, name in enumerate(cm.body.coordinate_names):
        if name != "trunk_tx":
            q[i] = np.interp(tn, kin["time_s"], kin[_kinematics_column(name)])
    ref: dict[str, Any] = {
        "T": float(T),
        "time_s": tn,
        "q": q,
        "ends_at_takeoff": duration_s is None and summary.get("takeoff_time_s") is not None,
        "grf": np.vstack([np.interp(tn, grf["time_s"], grf[k]) for k in ("fx_N", "fy_N")]),
    }
    mpath = d / run_dir.MUSCLES
    if mpath.is_file():
        mus = run_dir.read_columns(mpath)
        cols = [f"{name}_excitation" for name in cm.table.names]
        if all(c in mus for c in cols):
            tu = tn if control_tau is None else float(T) * np.asarray(control_tau, float)
            exc = np.vstack([np.interp(tu, mus["time_s"], mus[c]) for c in cols])
            ref["u"] = group_excitations(cm, exc)
    ref["q"] = cm_red.reduce_coordinates(q, "reference q")
    return ref


def reference_from_target(
    target: GrfTarget,
    cm: CollocationModel,
    n_points: int,
    onset_s: float,
    tau: np.ndarray | None = None,
) -> dict:
    """Tracking reference from a force-plate target: the stance [0, T] with the target's
    movement onset at ``onset_s`` (s after the start of the simulation) and T its take-off
    (``onset_s + target.takeoff_s``); its vertical GRF (N, this model's body weight) and COM
    rise above standing (m) and vertical velocity (m/s) at ``n_points`` times (normalised
    ``tau``, default uniform). The joint angles and the horizontal GRF are not tracked
    (NaN)."""
    if not 0.0 <= onset_s <= -float(target.time_s[0]):
        raise ValueError(
            f"onset_s must be in [0, {-target.time_s[0]:.3g}] s (the target "
            f"starts {-target.time_s[0]:.3g} s before its onset), got {onset_s}"
        )
    T = float(onset_s + target.takeoff_s)
    tn = T * (np.linspace(0.0, 1.0, n_points) if tau is None else np.asarray(tau, float))
    ts = tn - onset_s
    weight = cm.mass_kg * G
    grf = np.vstack(
        [np.full(n_points, np.nan), np.interp(ts, target.time_s, target.grf_bw) * weight]
    )
    return {
        "T": T,
        "time_s": tn,
        "q": np.full((cm.nq, n_points), np.nan),
        "grf": grf,
        "com_rise_m": np.interp(ts, target.time_s, target.com_height_m),
        "com_velocity_m_per_s": np.interp(ts, target.time_s, target.com_velocity_m_per_s),
        "ends_at_takeoff": True,
    }


SOLUTION_FILE = "solution.npz"
"""Node arrays of a collocation solution (guess layout: rows x nodes), for warm starts."""
CHECKPOINT_FILE = "checkpoint.npz"
"""A running solve's progress in its output folder (every :data:`CHECKPOINT_EVERY` IPOPT
iterations and after each continuation stage); removed when the run has written its results,
continued by ``resume=True`` (``collocate --resume``)."""
CHECKPOINT_EVERY = 10
"""IPOPT iterations between checkpoints (~5 s at 100 nodes; the callback costs nothing
measurable, `bench/README.md`)."""
_GUESS_KEYS = ("q", "v", "a", "x", "u", "vm", "grf", "com_y")


def interpolated_solution(
    path: Path, n_points: int, tau: np.ndarray | None = None
) -> dict[str, Any]:
    """A guess at ``n_points`` times (normalised ``tau``, default uniform) from a saved
    solution (:data:`SOLUTION_FILE`): every node array linearly interpolated in normalised
    time, the same stance duration ``T``. Not feasible on the new mesh, but close to its
    optimum (mesh refinement)."""
    with np.load(path) as z:
        arrays = {k: np.atleast_2d(z[k]) for k in _GUESS_KEYS}
        T = float(z["T"])
        n_old = arrays["q"].shape[1]
        s_old = z["tau"] if "tau" in z else np.linspace(0.0, 1.0, n_old)
    s_new = np.linspace(0.0, 1.0, n_points) if tau is None else np.asarray(tau, float)
    guess: dict[str, Any] = {
        k: np.stack([np.interp(s_new, s_old, row) for row in a]) for k, a in arrays.items()
    }
    guess["com_y"] = guess["com_y"][0]
    guess["T"] = np.array([T])
    return guess


POSTURE_FILES = ("posture.json", "best_posture.json")
"""The standing posture a run started from (``standing_posture`` keyword arguments): written
by ``collocate``, ``best_posture.json`` by ``histmuscle jump``."""


def _fingerprint(nlp: Any, stages: tuple, cm: CollocationModel, scheme: Any) -> str:
    """Identifies an NLP for its checkpoint: start, bounds, stages, plugin and scheme."""
    h = hashlib.sha256()
    for arr in (nlp.w0, nlp.lbw, nlp.ubw, nlp.lbg, nlp.ubg):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(repr((stages, cm.plugin.name, sorted(cm.plugin.options.items()), scheme)).encode())
    return h.hexdigest()


def _save_checkpoint(path: Path, fingerprint: str, state: dict) -> None:
    """Write ``state`` (see :func:`solve_continuation`) atomically: a crash mid-write leaves
    the previous checkpoint."""
    tmp = path.with_name(path.name + ".tmp.npz")
    lam = (
        {} if state.get("lam") is None else dict(zip(("lam_x", "lam_g"), state["lam"], strict=True))
    )
    np.savez(
        tmp,
        w=state["w"],
        stage=int(state["stage"]),
        objective=float(state["objective"]),
        log=json.dumps(state["log"]),
        fingerprint=fingerprint,
        **lam,
    )
    tmp.replace(path)


PROGRESS_EVERY = 100
"""IPOPT iterations between two progress lines (a multiple of :data:`CHECKPOINT_EVERY`)."""


class _Progress:
    """The collocation's ``on_progress``: saves the checkpoint and, with ``report``, prints
    where the solve is every :data:`PROGRESS_EVERY` iterations."""

    def __init__(
        self, checkpoint: Path, fingerprint: str, n_stages: int, max_iter: int, report: bool
    ) -> None:
        self.checkpoint, self.fingerprint = checkpoint, fingerprint
        self.n_stages, self.max_iter, self.report = n_stages, max_iter, report
        self.stage, self.calls, self.t0 = -1, 0, time.perf_counter()

    def __call__(self, state: dict) -> None:
        _save_checkpoint(self.checkpoint, self.fingerprint, state)
        if state["stage"] != self.stage:
            self.stage, self.calls = state["stage"], 0
            return
        self.calls += 1
        iteration = self.calls * CHECKPOINT_EVERY
        if self.report and iteration % PROGRESS_EVERY == 0:
            print(
                f"  IPOPT stage {self.stage + 1}/{self.n_stages}: iteration {iteration} "
                f"(at most {self.max_iter}), objective {state['objective']:.6g}, "
                f"{time.perf_counter() - self.t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )


def _read_checkpoint(path: Path) -> tuple[str, dict]:
    """The fingerprint and the state saved in ``path``; ValueError naming the file if it is
    not a complete checkpoint (empty, truncated, another file)."""
    try:
        with path.open("rb") as fh, np.load(fh) as z:
            return str(z["fingerprint"]), {
                "w": z["w"],
                "stage": int(z["stage"]),
                "objective": float(z["objective"]),
                "log": json.loads(str(z["log"])),
                "lam": (z["lam_x"], z["lam_g"]) if "lam_x" in z.files else None,
            }
    except (OSError, EOFError, KeyError, ValueError, AttributeError, zipfile.BadZipFile) as exc:
        raise ValueError(
            f"checkpoint {path} cannot be read ({type(exc).__name__}: {exc}): it is not a "
            "complete collocate checkpoint; delete it or run without --resume"
        ) from None


def _load_checkpoint(path: Path, fingerprint: str) -> dict | None:
    """The state saved in ``path``, None if there is none; ValueError if it belongs to
    another problem."""
    if not path.exists():
        warnings.warn(
            f"collocate: nothing to resume ({path} does not exist); starting afresh", stacklevel=3
        )
        return None
    saved, state = _read_checkpoint(path)
    if saved != fingerprint:
        raise ValueError(
            f"{path} was written by another problem (node count, scheme, "
            "muscle model or its options, warm start or continuation "
            "differ); delete it or run without resume"
        )
    return state


def _write_posture(folder: Path, posture_args: dict[str, float]) -> None:
    """Record the standing posture of a run (``standing_posture`` keyword arguments)."""
    run_dir.write_text(folder / POSTURE_FILES[0], json.dumps(posture_args, indent=1) + "\n")


def _posture_args(run_dir: str | Path | None) -> dict[str, float]:
    """The standing posture of an earlier run (:data:`POSTURE_FILES`; {} = the default), so
    that a warm start or a tracking reference starts from the same quiet standing."""
    for name in POSTURE_FILES if run_dir is not None else ():
        if (path := Path(run_dir) / name).is_file():
            args = json.loads(path.read_text())
            return {k: float(args[k]) for k in ("hip_flexion_rad", "knee_flexion_rad") if k in args}
    return {}


def _is_solution(cm: CollocationModel, run_dir: str | Path | None) -> bool:
    """True if ``run_dir`` holds a collocation solution of this plugin's state layout."""
    if run_dir is None or not (path := Path(run_dir) / SOLUTION_FILE).is_file():
        return False
    with np.load(path) as z:
        return int(np.atleast_2d(z["x"]).shape[0]) == cm.full.layout.size


def _takeoff_stance(
    cm: CollocationModel,
    excitations: Any,
    T: float,
    posture: StandingPosture,
    scheme: Any,
    mesh: Mesh,
    takeoff_N: float,
) -> tuple[float, dict]:
    """(stance duration s, consistent guess) for a run's excitations ``excitations(t_end)``
    whose recorded take-off is ``T``: integrated on this mesh for
    :data:`TAKEOFF_SEARCH_WINDOW` longer, the stance ends where the vertical GRF first falls
    to ``takeoff_N`` (N) after the countermovement's lowest point, or if it never does, where
    it is lowest (``T`` if that integration fails); then it is lengthened in steps of
    :data:`TAKEOFF_SEARCH_STEP` while its final vertical GRF is above ``takeoff_N`` and
    falls (the finer mesh of [0, T] can end a bit early) and the longer stance integrates.

    Why: integrated on the mesh, or by another plugin, a run does not take off when it did:
    the quick study's ``hill_fd_fe`` jump (take-off 0.715 s) with the smooth plugin at 100
    nodes unloads to 0.03 BW at 0.63 s and then touches down with its toes (0.06-0.09 BW),
    so its recorded take-off left the guess 0.22 BW and falling back, infeasible (IPOPT
    starts from inf_pr 122); from the other ``hill_fd_fe`` jump it still pushed at 0.077 BW
    (IPOPT spent its first ~125 iterations on that)."""

    def integrate(t_end: float) -> dict:
        return consistent_guess(cm, excitations(t_end), t_end, posture, scheme=scheme)

    T_long = T * (1.0 + TAKEOFF_SEARCH_WINDOW)
    try:
        long = integrate(T_long)
    except RuntimeError:
        pass
    else:
        low = int(np.argmin(np.where(mesh.tau * T_long <= T, long["com_y"], np.inf)))
        grf = long["grf"][1, low:]
        below = np.flatnonzero(grf <= takeoff_N)
        T = float(mesh.tau[low + (below[0] if below.size else int(np.argmin(grf)))] * T_long)
    guess = integrate(T)
    for _ in range(TAKEOFF_SEARCH_STEPS):
        if guess["grf"][1, -1] <= takeoff_N:
            break
        try:
            longer = integrate(T * (1.0 + TAKEOFF_SEARCH_STEP))
        except RuntimeError:  # Newton fails on the longer mesh intervals: keep this stance
            break
        if longer["grf"][1, -1] >= guess["grf"][1, -1]:
            break
        T, guess = T * (1.0 + TAKEOFF_SEARCH_STEP), longer
    return T, guess


def _warm_start(
    cm: CollocationModel,
    nodes: int,
    posture: StandingPosture,
    scheme: Any,
    ref: dict | None,
    warm_start_out: str | Path | None,
    warm_start_dir: str | Path | None = None,
    takeoff_N: float | None = None,
) -> tuple[dict, dict]:
    """(consistent guess, info) -- see the module docstring. For the predictive problem
    (``ref`` None) the stance of the excitations ends where their integration takes off
    below ``takeoff_N`` (N), the take-off constraint's bound (:func:`_takeoff_stance`)."""
    from histmuscle.simulate.jumper import simulate_jump

    info: dict[str, Any] = {}
    mesh = mesh_of(nodes, scheme)
    P = mesh.n_points
    if _is_solution(cm, warm_start_dir):  # same plugin: refine the mesh / raise the order
        guess = cm.reduce_guess(
            interpolated_solution(Path(warm_start_dir) / SOLUTION_FILE, P, mesh.tau)
        )
        guess["u"] = mesh.hold(guess["u"])  # as the NLP ties them (its muscle schemes)
        info["warm_start"] = f"solution in {warm_start_dir}, interpolated to {nodes} nodes"
        return guess, info
    # excitations(t_end): the group excitations at the mesh points of a stance of t_end s
    if warm_start_dir is not None:  # another plugin's solution, or a simulation
        prev = reference_from_dir(warm_start_dir, cm, P, mesh.tau, mesh.control_tau)
        if "u" not in prev:
            raise ValueError(
                f"{warm_start_dir}: muscles.csv with every MTU's excitation "
                "column is needed for a warm start"
            )
        T = prev["T"] if ref is None else ref["T"]  # tracking: the reference's stance

        def excitations(t_end: float) -> np.ndarray:
            return reference_from_dir(
                warm_start_dir, cm, P, mesh.tau, mesh.control_tau, duration_s=t_end
            )["u"]

        info["warm_start"] = f"excitations of {warm_start_dir}"
    elif ref is not None and "u" in ref:  # tracking: the reference's own stance
        T = ref["T"]

        def excitations(t_end: float) -> np.ndarray:
            return ref["u"]

        info["warm_start"] = "reference excitations"
    else:
        t0 = time.perf_counter()
        traj = simulate_jump("hill")
        info["warm_start_simulation_s"] = time.perf_counter() - t0
        info["warm_start_jump_height_m"] = traj.summary()["jump_height_m"]
        if warm_start_out is not None:
            traj.write(Path(warm_start_out), plots=False)
        T = float(ref["T"]) if ref is not None else float(traj.takeoff_time_s)

        def excitations(t_end: float) -> np.ndarray:
            return excitations_from_trajectory(cm, traj, P, t_end=t_end, tau=mesh.control_tau)

        info["warm_start"] = "default excitations (hill forward simulation)"
    t0 = time.perf_counter()
    if ref is None and takeoff_N is not None:
        T, guess = _takeoff_stance(cm, excitations, T, posture, scheme, mesh, takeoff_N)
        info["warm_start_final_grf_bw"] = float(guess["grf"][1, -1] / (cm.mass_kg * G))
    else:
        guess = consistent_guess(cm, excitations(T), T, posture, scheme=scheme)
    info["warm_start_integration_s"] = time.perf_counter() - t0
    return guess, info


@dataclass(frozen=True)
class CollocationOptions:
    """How :func:`collocate_to_dir` solves: the predictive countermovement jump, or tracking
    a reference. Validated when made; change one with :func:`dataclasses.replace`.

    ``track_dir``: a ``histmuscle simulate`` / ``jump`` output folder to track (kinematics
    and GRF, see :func:`reference_from_dir`) instead of maximising the height. The summary
    has ``status``, ``iterations``, ``solve_time_s``, ``jump_height_m`` (``v_y^2 / 2g`` at the
    end of stance, the force-plate convention), ``com_apex_rise_m`` (COM height at the end of
    stance plus ``v_y^2 / 2g`` above standing), ``takeoff_time_s``,
    ``resim_hip_height_rmse_m`` (replay), ``muscle_model``, ``nodes``, timings; with tracking
    the tracking RMSEs; for the predictive problem ``continuation`` (status, iterations, time
    of each stage; the top-level ``iterations`` and ``solve_time_s`` are their sums,
    ``status`` the last stage's). ``max_iter`` is per stage.

    The jump starts from the standing posture recorded by ``warm_start_dir`` (else
    ``track_dir``; :data:`POSTURE_FILES`), else the default; it is written to
    ``out_dir/posture.json``.

    ``takeoff_grf_bw``: the predictive stance ends at take-off, the vertical ground reaction
    at T at most this (body weights; None: no such constraint, T may end mid-push).
    ``warm_start_dir``: start from an earlier run's folder instead of the default jump: a
    ``collocate`` output of the same plugin (its :data:`SOLUTION_FILE`, interpolated to this
    node count: mesh refinement), else (another plugin's solution, a ``simulate``/``jump``
    folder) its excitations and take-off time, integrated at this node count. The predictive
    continuation then defaults to :data:`CONTINUATION_FROM_SOLUTION` (the start is already
    near an optimum) with :data:`IPOPT_FROM_SOLUTION`, or for another run's excitations to
    :data:`CONTINUATION_FROM_RUN`; without a warm start to :data:`CONTINUATION`.

    ``scheme``: default :func:`default_scheme` of the plugin (radau2 for ``hill``),
    ``"first_order"`` (:data:`FIRST_ORDER_SCHEME`), or any of
    :data:`histmuscle.collocation.mesh.SCHEMES`; ``nodes`` are mesh nodes (interval
    boundaries; a Radau scheme adds its collocation points between them). With ``presolve``
    and a Radau scheme, unless ``warm_start_dir`` already holds a solution of this plugin, the
    problem is first solved with :data:`FIRST_ORDER_SCHEME` on the same nodes (into
    ``out_dir/first_order``, summarised under ``first_order``) and the Radau problem starts
    from that solution.

    ``smoothing_scale``: for ``hill_fd_fe_smooth``, its widths times this (default
    :data:`SMOOTHING_SCALE`, see :func:`collocation_plugin`; the options used are the
    summary's ``muscle_options``).

    ``symmetric``: solve for the base and right-leg variables only
    (:class:`~histmuscle.collocation.symmetric.SymmetricCollocationModel`: both legs share
    the excitations and start alike, so the left leg's variables are copies; the outputs
    have every coordinate and MTU); False solves for both legs. ``jit``: the point
    derivatives compiled to C (see :func:`histmuscle.collocation.solver.solve`; the first run
    of a model compiles for about a minute, later ones load from the cache).
    ``grf_rate_weight``: the objective's GRF-rate regularisation (see
    :data:`~histmuscle.collocation.transcription.GRF_RATE_WEIGHT`; 0 switches it off).
    ``hessian_shift``: added to the exact Hessian's diagonal (see
    :func:`histmuscle.collocation.solver.solve`); default :func:`default_hessian_shift`.

    ``track_target``: track a force-plate jump instead (vertical GRF and COM height, see
    :func:`reference_from_target`; its movement onset at ``target_onset_s``). A tracking
    reference that ends at its take-off (``track_dir`` of a run that took off, or
    ``track_target``) gets the predictive problem's take-off constraint (``takeoff_grf_bw``).
    ``max_excitation``: upper bound of the excitations; ``effort_weight``: of the integrated
    squared excitation (default that of
    :func:`~histmuscle.collocation.transcription.build_jump`); ``trunk_pitch_bounds_rad``: see
    there (default: :data:`TARGET_TRUNK_PITCH_BOUNDS_RAD` with ``track_target``, else free).
    ``objective``: of the predictive problem, ``com_apex_rise`` or ``flight_height`` (see
    :func:`~histmuscle.collocation.transcription.build_jump`). ``muscle_options``: the plugin's
    options (e.g. a scaled force depression). ``progress``: a line on stderr every
    :data:`PROGRESS_EVERY` IPOPT iterations (stage, iteration, objective, time so far).

    ``replay_solution``: also write the forward replay as a run folder, ``out_dir/replay``
    (the files of ``histmuscle simulate``), integrated on to take-off and apex with the last
    excitations held.

    The solve checkpoints into ``out_dir`` (:data:`CHECKPOINT_FILE`, every
    :data:`CHECKPOINT_EVERY` IPOPT iterations). ``resume``: go on from that checkpoint (the
    same arguments; ValueError if it belongs to another problem); a finished first-order
    presolve is reused. A resumed run's summary says where it resumed (``resumed_from``).
    """

    track_dir: str | Path | None = None
    replay_solution: bool = True
    hessian: str = "exact"
    max_iter: int = 3000
    print_level: int = 0
    tol: float = 1e-6
    scheme: Any = None
    ipopt_options: dict | None = None
    continuation: tuple | None = None
    warm_start_dir: str | Path | None = None
    takeoff_grf_bw: float | None = TAKEOFF_GRF_BW
    presolve: bool = True
    smoothing_scale: float | None = None
    symmetric: bool = True
    jit: bool = False
    grf_rate_weight: float = GRF_RATE_WEIGHT
    resume: bool = False
    hessian_shift: float | None = None
    track_target: GrfTarget | None = None
    target_onset_s: float = 0.1
    max_excitation: float = 1.0
    effort_weight: float | None = None
    trunk_pitch_bounds_rad: tuple[float, float] | None = None
    objective: str = "flight_height"
    muscle_options: dict[str, Any] | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.hessian_shift is not None:
            object.__setattr__(self, "hessian_shift", checked_hessian_shift(self.hessian_shift))
        if self.hessian_shift and self.hessian != "exact":
            raise ValueError(f"hessian_shift applies to the exact Hessian, not {self.hessian!r}")
        if self.track_dir is not None and self.track_target is not None:
            raise ValueError("give track_dir or track_target, not both")
        if not 0.01 < self.max_excitation <= 1.0:
            raise ValueError(f"max_excitation must be in (0.01, 1], got {self.max_excitation}")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if not (math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"tol must be positive and finite, got {self.tol!r}")
        if not (math.isfinite(self.grf_rate_weight) and self.grf_rate_weight >= 0):
            raise ValueError(f"grf_rate_weight must be >= 0, got {self.grf_rate_weight!r}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")


def _tracking_errors(
    cm: CollocationModel,
    sol: Solution,
    ref: dict,
    C: np.ndarray,
    GRF: np.ndarray,
    standing_com_y_m: float,
) -> dict[str, float]:
    """RMSEs of the tracked quantities the reference gives: joint angles (deg), hip height (m),
    GRF (BW) and COM height (m)."""
    rows = [i for i in range(cm.nq) if np.all(np.isfinite(ref["q"][i]))]
    ang = [i for i in rows if i >= 2]
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    out: dict[str, float] = {}
    if ang:
        out["track_joint_angle_rmse_deg"] = float(np.degrees(rms(sol.q[:, ang].T - ref["q"][ang])))
    if 1 in rows:
        out["track_hip_height_rmse_m"] = rms(sol.q[:, 1] - ref["q"][1])
    grows = [i for i in range(2) if np.all(np.isfinite(ref["grf"][i]))]
    out["track_grf_rmse_bw"] = rms(GRF[grows] - ref["grf"][grows]) / (cm.mass_kg * G)
    if "com_rise_m" in ref:
        out["track_com_height_rmse_m"] = rms(C[1] - standing_com_y_m - ref["com_rise_m"])
    return out


def _replay_into(
    out: Path, cm: CollocationModel, sol: Solution, posture: StandingPosture, posture_args: dict
) -> dict[str, Any]:
    """Replay the optimum in the forward simulator (:func:`replay`) into ``out/replay``; its
    metrics (or ``resim_error``) and ``resim_within_tolerance``, warning when it fails."""
    res: dict[str, Any] = {}
    try:
        metrics, traj = replay(cm, sol, posture)
    except RuntimeError as exc:  # report, do not hide
        res["resim_error"] = str(exc)
    else:
        res.update(metrics)
        traj.write(out / "replay")
        _write_posture(out / "replay", posture_args)
    rmse = res.get("resim_hip_height_rmse_m")
    res["resim_within_tolerance"] = rmse is not None and rmse <= RESIM_TOLERANCE_M
    if not res["resim_within_tolerance"]:
        warnings.warn(
            f"collocate: the optimum does not replay in the forward simulator "
            f"(hip-height RMSE {rmse if rmse is None else f'{rmse:.4f} m'} > "
            f"{RESIM_TOLERANCE_M} m): it leans on the discretisation; refine the "
            "mesh or start elsewhere",
            stacklevel=3,
        )
    return res


def _write_tables(
    out: Path,
    cm: CollocationModel,
    sol: Solution,
    C: np.ndarray,
    GRF: np.ndarray,
    forces: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """The node values as the run folder's kinematics, GRF and muscle tables (the columns of
    ``histmuscle simulate``) and ``solution.npz``; ``forces``: tendon force, FE and FD (N)."""
    t = sol.time_s
    kin = {"time_s": t}
    kin.update(
        (_kinematics_column(name), sol.q[:, i]) for i, name in enumerate(cm.body.coordinate_names)
    )
    kin["com_x_m"], kin["com_y_m"] = C[0], C[1]
    run_dir.write_columns(out / run_dir.KINEMATICS, kin)
    run_dir.write_columns(out / run_dir.GRF, {"time_s": t, "fx_N": GRF[0], "fy_N": GRF[1]})
    n = cm.n_mtu
    ia, il = (cm.layout.names.index(k) for k in ("activation", "fibre_length"))
    mus: dict[str, np.ndarray] = {"time_s": t}
    u_mtu = sol.u[:, cm.group_index]
    F, FE, FD = forces
    for k, name in enumerate(cm.table.names):
        mus[f"{name}_force_N"], mus[f"{name}_fe_N"], mus[f"{name}_fd_N"] = F[k], FE[k], FD[k]
        mus[f"{name}_activation"] = sol.x[:, ia * n + k]
        mus[f"{name}_excitation"] = u_mtu[:, k]
        mus[f"{name}_fibre_length_m"] = sol.x[:, il * n + k] * cm.params.l_opt_m[k]
    run_dir.write_columns(out / run_dir.MUSCLES, mus)
    nodes_t = {k: getattr(sol, k).T for k in ("q", "v", "a", "x", "u", "vm")}
    np.savez(out / SOLUTION_FILE, T=float(t[-1]), tau=t / t[-1], **nodes_t, grf=GRF, com_y=C[1])


def _solve_checkpointed(
    nlp: NLP,
    stages: tuple,
    cm: CollocationModel,
    scheme: Any,
    hessian_shift: float,
    ipopt_options: dict,
    o: CollocationOptions,
    checkpoint: Path,
    info: dict,
) -> tuple[Solution, list]:
    """:func:`solve_continuation` over ``stages``, the iterate checkpointed into
    ``checkpoint`` as it goes and, with ``o.resume``, resumed from it if it belongs to this
    problem (``info["resumed_from"]`` then says where)."""
    fingerprint = _fingerprint(nlp, stages, cm, scheme)
    state = _load_checkpoint(checkpoint, fingerprint) if o.resume else None
    if state is not None:
        info["resumed_from"] = {"stage": state["stage"], "objective": state["objective"]}
    elif checkpoint.exists():
        warnings.warn(
            f"collocate: {checkpoint} exists; starting afresh (resume=True, "
            "--resume, goes on from it)",
            stacklevel=3,
        )
    return solve_continuation(
        nlp,
        stages,
        resume=state,
        on_progress=_Progress(checkpoint, fingerprint, len(stages), o.max_iter, o.progress),
        max_iter=o.max_iter,
        hessian=o.hessian,
        print_level=o.print_level,
        tol=o.tol,
        extra=ipopt_options,
        jit=o.jit,
        on_iterate_every=CHECKPOINT_EVERY,
        hessian_shift=hessian_shift,
    )


def collocate_to_dir(
    muscle_model: str,
    nodes: int,
    out_dir: str | Path,
    options: CollocationOptions | None = None,
    *,
    warm_start_out: str | Path | None = None,
    cm: CollocationModel | None = None,
) -> dict:
    """Solve the predictive countermovement jump (or track a reference) with ``muscle_model``
    on ``nodes`` mesh nodes as ``options`` say (:class:`CollocationOptions`, its defaults if
    None); write ``out_dir``. ``warm_start_out``: if given, the warm-start forward simulation is
    written there (the simulator's own files). ``cm`` overrides the model (and so the plugin
    instance). Returns the summary dict (also ``out_dir/summary.json``)."""
    from histmuscle.model.posture import standing_posture

    o = options if options is not None else CollocationOptions()
    # the settings whose defaults are resolved below
    scheme, continuation, hessian_shift = o.scheme, o.continuation, o.hessian_shift
    warm_start_dir, trunk_pitch_bounds_rad = o.warm_start_dir, o.trunk_pitch_bounds_rad

    for option, folder in (("warm_start_dir", warm_start_dir), ("track_dir", o.track_dir)):
        if folder is not None and not Path(folder).is_dir():
            raise FileNotFoundError(
                f"{option} {folder}: no such folder (give a `histmuscle "
                "simulate`, `jump` or `collocate` output folder)"
            )
    t_all = time.perf_counter()
    out = Path(out_dir)
    if o.resume:  # an unreadable checkpoint is refused before any work
        for saved in (out / CHECKPOINT_FILE, out / "first_order" / CHECKPOINT_FILE):
            if saved.exists():
                _read_checkpoint(saved)
    out.mkdir(parents=True, exist_ok=True)
    posture_args = _posture_args(warm_start_dir if warm_start_dir is not None else o.track_dir)
    posture = standing_posture(**posture_args)
    _write_posture(out, posture_args)
    t0 = time.perf_counter()
    if cm is None:
        plugin = collocation_plugin(muscle_model, o.smoothing_scale, o.muscle_options)
        cm = CollocationModel(plugin, paths=default_paths(plugin))
        if o.symmetric:
            cm = SymmetricCollocationModel(cm)
    t_model = time.perf_counter() - t0
    scheme = default_scheme(cm.plugin) if scheme is None else scheme
    if hessian_shift is None:
        hessian_shift = default_hessian_shift(cm.plugin) if o.hessian == "exact" else 0.0
    first_order = None
    if o.presolve and mesh_of(2, scheme).degree > 1 and not _is_solution(cm, warm_start_dir):
        # solve the first-order problem on the same nodes, then start from its solution
        fo = out / "first_order"
        if o.resume and (fo / run_dir.SUMMARY).exists() and not (fo / CHECKPOINT_FILE).exists():
            first_order = run_dir.read_summary(fo)  # finished before
        else:
            fo_settings = {"scheme": FIRST_ORDER_SCHEME, "hessian_shift": hessian_shift}
            fo_options = replace(o, replay_solution=False, presolve=False, **fo_settings)
            first_order = collocate_to_dir(
                muscle_model, nodes, fo, fo_options, warm_start_out=warm_start_out, cm=cm
            )
        warm_start_dir, continuation = fo, None
    mesh = mesh_of(nodes, scheme)
    ref = None
    if o.track_target is not None:
        ref = reference_from_target(o.track_target, cm, mesh.n_points, o.target_onset_s, mesh.tau)
    elif o.track_dir is not None:
        ref = reference_from_dir(o.track_dir, cm, mesh.n_points, mesh.tau, mesh.control_tau)
    takeoff_N = None if o.takeoff_grf_bw is None else float(o.takeoff_grf_bw) * cm.mass_kg * G
    guess, info = _warm_start(
        cm, nodes, posture, scheme, ref, warm_start_out, warm_start_dir, takeoff_N
    )
    from_solution = _is_solution(cm, warm_start_dir)
    if continuation is None:
        from_run = CONTINUATION if warm_start_dir is None else CONTINUATION_FROM_RUN
        continuation = CONTINUATION_FROM_SOLUTION if from_solution else from_run
    t0 = time.perf_counter()
    weights: dict[str, Any] = {} if o.effort_weight is None else {"effort_weight": o.effort_weight}
    if trunk_pitch_bounds_rad is None and o.track_target is not None:
        trunk_pitch_bounds_rad = TARGET_TRUNK_PITCH_BOUNDS_RAD
    weights["trunk_pitch_bounds_rad"] = trunk_pitch_bounds_rad
    # predictive: tracking the warm start with the continuation's weight; else the reference
    nlp = build_jump(
        cm,
        nodes,
        guess=guess,
        posture=posture,
        scheme=scheme,
        track=guess_reference(guess) if ref is None else ref,
        predictive=ref is None,
        takeoff_grf_N=takeoff_N if ref is None or ref["ends_at_takeoff"] else None,
        grf_rate_weight=o.grf_rate_weight,
        max_excitation=o.max_excitation,
        objective=o.objective,
        **weights,
    )
    t_build = time.perf_counter() - t0
    w_guess = nlp.w0.copy()
    opts = {
        **IPOPT_WARM,
        **(IPOPT_WITH_SHIFT if hessian_shift else {}),
        **(IPOPT_FROM_SOLUTION if from_solution else {}),
        **(o.ipopt_options or {}),
    }
    stages = continuation if ref is None else (None,)  # tracking: one stage, no parameter
    checkpoint = out / CHECKPOINT_FILE
    sol, log = _solve_checkpointed(
        nlp, stages, cm, scheme, hessian_shift, opts, o, checkpoint, info
    )
    if ref is None:
        info["continuation"] = log
    height, C, VC, F, GRF = (np.array(z) for z in nlp.info["outputs"](sol.stats["w_opt"]))
    FE, FD = (
        np.array(z)
        for z in cm.history_force_function().map(mesh.n_points)(sol.q.T, sol.v.T, sol.x.T, sol.vm.T)
    )
    weight = cm.mass_kg * G
    summary: dict[str, Any] = {
        "muscle_model": muscle_model,
        "muscle_options": dict(cm.plugin.options),
        "nodes": nodes,
        "points": mesh.n_points,
        "symmetric": cm.full is not cm,
        "paths": "exact" if cm.surrogates is None else "surrogate",
        "nlp_variables": int(nlp.problem["x"].numel()),
        "mode": "track" if ref is not None else "predictive",
        "status": sol.status,
        "success": sol.success,
        "iterations": sol.iterations,
        "solve_time_s": sol.solve_time_s,
        "nlp_build_time_s": t_build + sol.stats["build_time_s"],
        "model_build_time_s": t_model,
        "objective": sol.objective,
        "jump_height_m": flight_height_m(float(VC[1, -1])),
        "com_apex_rise_m": float(height.ravel()[0]),
        "takeoff_time_s": float(sol.time_s[-1]),
        "takeoff_com_velocity_m_per_s": float(VC[1, -1]),
        "com_lowering_m": float(posture.com_y_m - C[1].min()),
        "peak_vertical_grf_bw": float(GRF[1].max() / weight),
        "final_vertical_grf_bw": float(GRF[1, -1] / weight),
        "peak_fe_N": float(FE.max()),
        "peak_fd_N": float(FD.max()),
        "max_constraint_violation": sol.stats["max_constraint_violation"],
        "inf_pr": sol.stats["inf_pr"],
        "inf_du": sol.stats["inf_du"],
        "hessian_approximation": o.hessian,
        "hessian_shift": hessian_shift,
        "jit": o.jit,
        "grf_rate_weight": o.grf_rate_weight,
        "scheme": list(scheme) if not isinstance(scheme, str) else scheme,
        "standing_posture": posture_args or "default",
        "warm_start_height_m": float(np.array(nlp.info["outputs"](w_guess)[0]).ravel()[0]),
        "warm_start_outside_bounds": nlp.outside_bounds(guess),
        **info,
    }
    if first_order is not None:
        keys = "scheme status iterations solve_time_s nlp_build_time_s jump_height_m"
        summary["first_order"] = {
            k: first_order.get(k) for k in (*keys.split(), "total_wall_time_s")
        }
    if ref is not None:
        summary.update(_tracking_errors(cm, sol, ref, C, GRF, posture.com_y_m))
        summary["track_dir"] = None if o.track_dir is None else str(o.track_dir)
        if o.track_target is not None:
            summary["track_target"] = {
                "source": o.track_target.source,
                "scale": o.track_target.scale,
                "onset_s": o.target_onset_s,
            }
    summary["max_excitation"] = o.max_excitation
    summary["objective_kind"] = o.objective if ref is None else "tracking"
    summary["trunk_pitch_bounds_rad"] = trunk_pitch_bounds_rad
    summary["effort_weight"] = o.effort_weight
    # from here on every coordinate and MTU (the full model's layout)
    sol, (F, FE, FD) = cm.expand_solution(sol), (cm.expand_mtu(z) for z in (F, FE, FD))
    cm = cm.full
    if o.replay_solution:
        summary.update(_replay_into(out, cm, sol, posture, posture_args))
    _write_tables(out, cm, sol, C, GRF, (F, FE, FD))
    summary["total_wall_time_s"] = time.perf_counter() - t_all
    summary = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in summary.items()
    }
    run_dir.write_summary(out, summary, indent=1, final_newline=False)
    checkpoint.unlink(missing_ok=True)
    return summary
