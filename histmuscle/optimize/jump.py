"""The countermovement-jump optimisation problem (paper Figs. 5-6): decision vector, costs.

Decision vector (documented bounds in :data:`BOUNDS`):

- ``[0:2]``: initial posture, hip and knee flexion (rad); the rest of the posture and the
  standing activations follow from :func:`histmuscle.model.posture.standing_posture`
  (static standing with slightly flexed legs, as the paper's starting guess);
- then, per muscle group (13, in :data:`~histmuscle.model.excitations.GROUPS` order), bursts
  2-4 as (onset_s, duration_s, magnitude): 117 values. Burst 1 of every group is the
  *standing* burst: a Hann window on [-0.3, 0.3] s whose peak at t = 0 is the group's
  standing activation (none for groups at the 0.01 floor), so every candidate starts in
  static equilibrium; its decay is the unweighting. Of the paper's 4 bursts per group, 3 are
  free.

Costs (smaller is better):

- ``predictive``: -(jump height, m, by the force-plate convention: take-off velocity^2 / 2g)
  + 3 x (countermovement shortfall below ``countermovement_depth_m``, m) + 0.05 if no
  take-off + 2 x (trunk pitch beyond +-0.6 rad from standing) + 0.2 x (peak vertical GRF
  above 3.5 BW); a failed simulation costs 1e3. Without a take-off the "height" is the
  largest v_y^2 / 2g the COM reached, which at take-off is the jump height (the cost is
  continuous up to the COM's slowing in the last milliseconds of stance, less than the
  0.05 m penalty): with a -1 m / +1 penalty for no take-off, CMA-ES found nothing better
  than its start in 330 evaluations. The GRF term stops the optimiser from "jumping" by
  crashing (a quick run found a 11 BW hop whose apex was below standing).
- ``tracking`` a run (:class:`TrackingTarget`): the paper's tracking cost against a target
  (another run's ``kinematics.csv`` and ``grf.csv``, or experimental data): RMSE of
  hip/knee/ankle angles (deg) / 5 deg + hip height (m; the trunk/pelvis origin) / 0.02 m +
  vertical and horizontal GRF (BW) / 0.05 BW, from the start to the target's take-off.

With ``max_excitation`` < 1 every group's excitation is capped (a submaximal jump).
:func:`grf_tracking_errors` compares a run with a force-plate target (a measured person's
vertical GRF and the COM height it implies), as the tracking control of
``studies/countermovement_jump.py`` does.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from histmuscle.blas import one_thread
from histmuscle.io import run_dir as run_folder
from histmuscle.io.force_plate import GrfTarget, flight_height_m, movement_onset_index
from histmuscle.model.excitations import GROUPS, MAX_BURSTS, ExcitationPattern

if TYPE_CHECKING:  # pragma: no cover
    from histmuscle.simulate.reference import Jumper

STANDING_BURST = (-0.3, 0.3)  # s
FREE_BURSTS = MAX_BURSTS - 1
# Bounds of one free burst: onset (s), duration (s), magnitude.
BURST_BOUNDS = ((-0.1, 1.0), (0.0, 0.8), (0.0, 1.0))
POSTURE_BOUNDS = ((0.0, 0.5), (0.05, 0.6))  # hip, knee flexion (rad)
FAILED_COST = 1e3
MIN_EXCITATION = 0.01
# Human countermovement jumps peak at 2.0-3.4 BW on force plates; more is a crash.
MAX_PLAUSIBLE_GRF_BW = 3.5  # excitation floor, as the standing posture's activation bound
G = 9.81
# A COM this far below standing is a collapse, not a countermovement (human CMJs lower it
# 0.15-0.4 m on force plates): the simulation stops there and the candidate scores as
# a jump without take-off.
COLLAPSE_DROP_M = 0.5
# Solver steps a candidate may take (CVODES steps tried over the run) before it counts as
# failed: the default jumps take 1,000-3,000, typical candidates up to 10,000, the slowest of
# 200 random valid hill_fd_fe patterns 72,000. A limit on work, not on wall time, so a
# candidate's cost does not depend on the machine's load.
MAX_STEPS = 100_000


def _bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = [b[0] for b in POSTURE_BOUNDS] + [b[0] for b in BURST_BOUNDS] * len(GROUPS) * FREE_BURSTS
    hi = [b[1] for b in POSTURE_BOUNDS] + [b[1] for b in BURST_BOUNDS] * len(GROUPS) * FREE_BURSTS
    return np.array(lo), np.array(hi)


BOUNDS = _bounds()


def decode(
    x: np.ndarray, max_excitation: float = 1.0
) -> tuple[dict[str, float], ExcitationPattern]:
    """(posture keyword arguments, excitation pattern) of a decision vector; every group's
    excitation capped at ``max_excitation``."""
    from histmuscle.model.posture import standing_posture

    x = np.asarray(x, dtype=float)
    if x.shape != BOUNDS[0].shape:
        raise ValueError(f"decision vector must have {BOUNDS[0].size} entries, got {x.size}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(x))
        raise ValueError(f"decision vector has NaN/inf at entries {bad}")
    posture = {"hip_flexion_rad": float(x[0]), "knee_flexion_rad": float(x[1])}
    standing = standing_posture(**posture).group_activation
    bursts = x[2:].reshape(len(GROUPS), FREE_BURSTS, 3)
    params = np.zeros((len(GROUPS), MAX_BURSTS, 3))
    for g, name in enumerate(GROUPS):
        if standing[name] > MIN_EXCITATION + 1e-9:  # at the floor, the floor holds it
            params[g, 0] = (*STANDING_BURST, standing[name])
        onset, duration, magnitude = bursts[g].T
        params[g, 1:] = np.stack([onset, onset + duration, magnitude], axis=1)
    return posture, ExcitationPattern.from_vector(
        params.reshape(-1), GROUPS, min_excitation=MIN_EXCITATION, max_excitation=max_excitation
    )


def encode(posture: dict[str, float], pattern: ExcitationPattern) -> np.ndarray:
    """Decision vector of a posture and a pattern: its bursts other than the standing one
    (a burst on exactly :data:`STANDING_BURST`, implied by the posture); at most 3 a group."""
    x = [posture["hip_flexion_rad"], posture["knee_flexion_rad"]]
    for g, name in enumerate(pattern.groups):
        free = [
            b
            for b in pattern.params[g]
            if b[2] > 0 and not (b[0] == STANDING_BURST[0] and b[1] == STANDING_BURST[1])
        ]
        if len(free) > FREE_BURSTS:
            raise ValueError(
                f"group {name}: {len(free)} bursts besides the standing one; "
                f"at most {FREE_BURSTS} are free"
            )
        free += [np.zeros(3)] * (FREE_BURSTS - len(free))
        for onset, offset, mag in free:
            x += [onset, max(offset - onset, 0.0), mag]
    return np.clip(np.array(x), *BOUNDS)


@dataclass(frozen=True)
class TrackingTarget:
    """Time series to track: hip/knee/ankle angles (rad), hip height (m), GRF (BW)."""

    time_s: np.ndarray
    angles_rad: dict[str, np.ndarray]
    hip_height_m: np.ndarray
    grf_bw: dict[str, np.ndarray]
    end_s: float

    @classmethod
    def from_run(cls, run_dir: str | Path) -> TrackingTarget:
        """From a ``histmuscle simulate``/``jump`` output folder (kinematics.csv, grf.csv,
        summary.json); :class:`~histmuscle.io.run_dir.RunFolderError` if it lacks them."""
        run = run_folder.read_run(
            run_dir,
            kinematics=("hip_r_rad", "knee_r_rad", "ankle_r_rad", ("hip_height_m", "trunk_ty_m")),
            grf=("fx_N", "fy_N"),
            summary=("body_mass_kg",),
        )
        kin, grf, summary = run.kinematics, run.grf, run.summary
        weight = summary["body_mass_kg"] * G
        angles = {k: kin[f"{k}_r_rad"] for k in ("hip", "knee", "ankle")}
        end = summary.get("takeoff_time_s") or float(kin["time_s"][-1])
        return cls(
            kin["time_s"],
            angles,
            kin["hip_height_m"] if "hip_height_m" in kin else kin["trunk_ty_m"],
            {
                "fy": np.interp(kin["time_s"], grf["time_s"], grf["fy_N"]) / weight,
                "fx": np.interp(kin["time_s"], grf["time_s"], grf["fx_N"]) / weight,
            },
            float(end),
        )

    @classmethod
    def from_opensim(
        cls, kinematics_mot: str | Path, grf_mot: str | Path, body_mass_kg: float
    ) -> TrackingTarget:
        """From OpenSim files: a kinematics .mot/.sto with gait2392 coordinate names
        (``hip_flexion_r``, ``knee_angle_r``, ``ankle_angle_r``, ``pelvis_ty``) or this
        project's (``hip_r``, ``knee_r``, ``ankle_r``, ``trunk_ty``), angles in degrees or
        radians as its header says; and a GRF .mot whose ``*force_vy``/``*force_vx`` columns
        are summed (all plates)."""
        from histmuscle.io.opensim_files import read_table

        namings = (
            ("hip_flexion_r", "knee_angle_r", "ankle_angle_r", "pelvis_ty"),
            ("hip_r", "knee_r", "ankle_r", "trunk_ty"),
        )
        header, kin = read_table(kinematics_mot)
        names = next((n for n in namings if all(c in kin for c in n)), None)
        if names is None:
            raise ValueError(f"{kinematics_mot}: needs columns {namings[0]} or {namings[1]}")
        _, kin = read_table(kinematics_mot, to_radians=names[:3])
        _, grf = read_table(grf_mot)
        fy = [v for k, v in grf.items() if k.endswith("force_vy")]
        fx = [v for k, v in grf.items() if k.endswith("force_vx")]
        if not fy:
            raise ValueError(f"{grf_mot}: no '*force_vy' column")
        weight = body_mass_kg * G
        t = kin["time"]
        return cls(
            t,
            dict(zip(("hip", "knee", "ankle"), (kin[c] for c in names[:3]))),
            kin[names[3]],
            {
                "fy": np.interp(t, grf["time"], sum(fy)) / weight,
                "fx": np.interp(t, grf["time"], sum(fx)) / weight,
            },
            float(t[-1]),
        )


@dataclass(frozen=True)
class JumpProblem:
    """A picklable cost function of the decision vector (for process pools and Dask).

    ``target``: None (predictive) or a run to track (:class:`TrackingTarget`); see the module
    docstring. ``max_excitation``: cap of every group's excitation. ``muscle_options``: the
    plugin's options as (name, value) pairs. ``max_steps``: the solver-step budget of one
    candidate (:data:`MAX_STEPS`).
    """

    def fingerprint(self) -> dict[str, Any]:
        """What decides the costs (JSON-able; the target as a digest), for checkpoints."""
        from histmuscle.optimize.optimizers import array_digest

        target = None
        if self.target is not None:
            t = self.target
            target = array_digest(
                t.time_s,
                *(t.angles_rad[k] for k in sorted(t.angles_rad)),
                t.hip_height_m,
                *(t.grf_bw[k] for k in sorted(t.grf_bw)),
                np.array([t.end_s]),
            )
        return {
            "muscle_model": self.muscle_model,
            "muscle_options": [list(kv) for kv in self.muscle_options],
            "duration_s": self.duration_s,
            "countermovement_depth_m": self.countermovement_depth_m,
            "target": target,
            "rtol": self.rtol,
            "max_steps": self.max_steps,
            "jit": self.jit,
            "max_excitation": self.max_excitation,
        }

    muscle_model: str = "hill"
    duration_s: float = 1.2
    countermovement_depth_m: float = 0.15
    target: TrackingTarget | None = None
    rtol: float | None = None  # the engine's default (see simulate)
    # A candidate that falls or lands can make the integration crawl (stiff knee limits and
    # impacts); past this many solver steps it counts as failed (see MAX_STEPS).
    max_steps: int = MAX_STEPS
    # compile the jumper's graph to C (see histmuscle.simulate.jumper.simulate): the first
    # process compiles (20-40 s), every later one loads it from the disk cache
    jit: bool = False
    max_excitation: float = 1.0
    muscle_options: tuple[tuple[str, float | str], ...] = ()

    def decode(self, x: np.ndarray) -> tuple[dict[str, float], ExcitationPattern]:
        return decode(x, self.max_excitation)

    def simulate(self, x: np.ndarray):
        """The jump of decision vector ``x`` (a Trajectory), on this process's jumper."""
        from histmuscle.model.posture import standing_posture
        from histmuscle.simulate.jumper import simulate

        posture_kw, pattern = self.decode(x)
        posture = standing_posture(**posture_kw)
        jumper = _jumper(self.muscle_model, self.muscle_options)
        jumper.set_excitation(pattern)
        y0, d0 = jumper.initial_state(posture.q)
        traj = simulate(
            jumper,
            y0,
            d0,
            self.duration_s,
            rtol=self.rtol,
            standing_com_y_m=posture.com_y_m,
            collapse_below_m=posture.com_y_m - COLLAPSE_DROP_M,
            jit=self.jit,
            max_steps=self.max_steps,
        )
        n_steps = getattr(traj, "n_steps", None)  # the reference engine has no budget
        if n_steps is not None and n_steps > self.max_steps:
            raise RuntimeError(f"the simulation took {n_steps} > max_steps = {self.max_steps}")
        return traj

    def terms(self, traj) -> dict[str, float]:
        """The cost's terms for a trajectory (see module docstring)."""
        if self.target is not None:
            return tracking_errors(traj, self.target)
        s = traj.summary()
        rz = traj.q[:, traj.coordinate_names.index("trunk_rz")]
        height = s["jump_height_m"]
        if s["takeoff_time_s"] is None:
            vy = np.maximum(traj.com_velocity_m_per_s[:, 1], 0.0)
            height = flight_height_m(float(np.max(vy)))
        return {
            "jump_height_m": height,
            "depth_shortfall_m": max(0.0, self.countermovement_depth_m - s["com_lowering_m"]),
            "no_takeoff": float(s["takeoff_time_s"] is None),
            "trunk_pitch_excess_rad": max(0.0, float(np.max(np.abs(rz - rz[0]))) - 0.6),
            "grf_excess_bw": max(0.0, s["peak_vertical_grf_bw"] - MAX_PLAUSIBLE_GRF_BW),
        }

    def cost_of(self, terms: dict[str, float]) -> float:
        if self.target is not None:
            return (
                terms["angles_rmse_deg"] / 5.0
                + terms["hip_height_rmse_m"] / 0.02
                + terms["grf_rmse_bw"] / 0.05
            )
        return (
            -terms["jump_height_m"]
            + 3.0 * terms["depth_shortfall_m"]
            + 0.05 * terms["no_takeoff"]
            + 2.0 * terms["trunk_pitch_excess_rad"]
            + 0.2 * terms["grf_excess_bw"]
        )

    def __call__(self, x: np.ndarray) -> float:
        try:
            traj = self.simulate(x)
        except (RuntimeError, ValueError):
            return FAILED_COST
        c = self.cost_of(self.terms(traj))
        return c if math.isfinite(c) else FAILED_COST


_JUMPERS: dict[tuple, Jumper] = {}


def _jumper(muscle_model: str, options: tuple = ()) -> Jumper:
    """One Jumper per process, plugin and options, reused by every evaluation: its compiled
    graph and its Jacobian are built once (~1 s) and the bursts are graph parameters."""
    from histmuscle.muscles import registry
    from histmuscle.simulate.jumper import Jumper

    key = (muscle_model, options)
    if key not in _JUMPERS:
        _JUMPERS[key] = Jumper(
            registry.get(muscle_model, **dict(options)), ExcitationPattern.zeros()
        )
    return _JUMPERS[key]


def tracking_errors(traj, target: TrackingTarget) -> dict[str, float]:
    """RMSE of joint angles (deg), hip height (m) and GRF (BW) over the target's stance."""
    t = target.time_s[target.time_s <= target.end_s]
    names = traj.coordinate_names
    weight = traj.body_mass_kg * G

    def sim(col: np.ndarray) -> np.ndarray:
        # after the simulation ends (e.g. at its apex) hold the last value
        return np.interp(t, traj.time_s, col)

    angle_err = [
        sim(traj.q[:, names.index(f"{j}_r")]) - np.interp(t, target.time_s, a)
        for j, a in target.angles_rad.items()
    ]
    hip = sim(traj.q[:, names.index("trunk_ty")]) - np.interp(t, target.time_s, target.hip_height_m)
    grf_err = [
        sim(traj.grf_N[:, k] / weight) - np.interp(t, target.time_s, target.grf_bw[c])
        for k, c in ((1, "fy"), (0, "fx"))
    ]
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    return {
        "angles_rmse_deg": float(np.degrees(rms(np.concatenate(angle_err)))),
        "hip_height_rmse_m": rms(hip),
        "grf_rmse_bw": rms(np.concatenate(grf_err)),
    }


def grf_tracking_errors(traj, target: GrfTarget, onset_s: float | None = None) -> dict[str, float]:
    """Vertical GRF (BW) and COM height (m, above standing) RMSE of a run against a
    force-plate target over the target's contact phase (onset to take-off), the target's
    movement onset placed at ``onset_s`` on the run's clock; None: at the run's own onset,
    found by the target's rule (:func:`~histmuscle.io.force_plate.movement_onset_index`;
    the start if none). Returns also ``onset_time_s``, the placement used."""
    f_bw = traj.grf_N[:, 1] / (traj.body_mass_kg * G)
    if onset_s is None:
        end = None
        if traj.takeoff_time_s is not None:
            end = int(np.searchsorted(traj.time_s, traj.takeoff_time_s))
        onset = movement_onset_index(traj.time_s, f_bw, end)
        t0 = float(traj.time_s[onset]) if onset is not None else float(traj.time_s[0])
    else:
        t0 = float(onset_s)
    contact = (target.time_s >= 0.0) & (target.time_s <= target.takeoff_s)
    tau = target.time_s[contact]
    # after the simulation ends (e.g. at its apex) hold the last value
    grf = np.interp(t0 + tau, traj.time_s, f_bw)
    com = np.interp(t0 + tau, traj.time_s, traj.com_m[:, 1]) - traj.standing_com_y_m
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    return {
        "grf_rmse_bw": rms(grf - target.grf_bw[contact]),
        "com_height_rmse_m": rms(com - target.com_height_m[contact]),
        "onset_time_s": t0,
    }


CHECKPOINT = "checkpoint.json"


def _read_start(start: str | Path | None) -> tuple[dict[str, float], ExcitationPattern]:
    from histmuscle.resources import data_file

    if start is None:
        pattern = ExcitationPattern.from_json(data_file("default_excitations.json"))
        return {"hip_flexion_rad": 0.15, "knee_flexion_rad": 0.2}, pattern
    start = Path(start)
    for name in ("best_excitations.json", "best_posture.json"):
        if not (start / name).is_file():
            raise FileNotFoundError(f"start run {start} has no {name}")
    pattern = ExcitationPattern.from_json(start / "best_excitations.json")
    try:
        posture = json.loads((start / "best_posture.json").read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{start / 'best_posture.json'}: not JSON ({exc})") from None
    keys = ("hip_flexion_rad", "knee_flexion_rad")
    if not isinstance(posture, dict) or not all(
        isinstance(posture.get(k), (int, float)) and math.isfinite(posture[k]) for k in keys
    ):
        raise ValueError(f"{start / 'best_posture.json'}: needs numbers {keys[0]}, {keys[1]}")
    return {k: float(posture[k]) for k in keys}, pattern


def run_jump(
    out_dir: str | Path,
    muscle_model: str = "hill",
    optimizer: str = "cmaes",
    budget: int = 200,
    seed: int = 0,
    target: TrackingTarget | None = None,
    start: str | Path | None = None,
    workers: int | None = None,
    dask_scheduler: str | None = None,
    resume: bool = False,
    duration_s: float = 1.2,
    checkpoint_every: int = 20,
    sigma0: float = 0.05,
    jit: bool = False,
    max_excitation: float = 1.0,
    muscle_options: dict[str, float | str] | None = None,
    plots: bool = True,
    progress=print,
) -> dict:
    """Optimise a jump and write the best run into ``out_dir``.

    Writes what ``histmuscle simulate`` writes (summary.json, grf.csv, kinematics.csv,
    muscles.csv, plots) for the best candidate, plus ``optimization.csv``
    (evaluation,cost,best_cost), ``best_excitations.json``, ``best_posture.json`` and the
    checkpoint ``checkpoint.json`` (``resume=True`` continues from it; it is refused if it
    was written with other settings). ``sigma0``: the initial CMA-ES step, as a fraction of
    each variable's range (0.05: starting from a jump that works, larger steps mostly sample
    falls). ``start``: a folder with a previous run's best_excitations.json/best_posture.json
    to start from (default: ``data/default_excitations.json`` at the default posture).
    ``jit``: simulate with the compiled graph (:attr:`JumpProblem.jit`). ``max_excitation``,
    ``muscle_options``: see :class:`JumpProblem`. ``workers``: parallel simulations; default
    every core for ``cmaes`` (it evaluates a generation at once: the same result for any
    number) and 1 for ``sa`` (its chains are its workers, so the count changes the result).

    Every argument, the start, the checkpoint (when resuming) and the Dask scheduler are
    checked before anything is written; every file is written atomically, summary.json
    last. Ctrl-C or SIGTERM stops the run with its checkpoint saved
    (:class:`~histmuscle.optimize.optimizers.Interrupted`).
    """
    import time

    from histmuscle.muscles import registry
    from histmuscle.optimize.executors import available_cores, make_executor
    from histmuscle.optimize.optimizers import (
        OPTIMIZERS,
        check_budget,
        check_seed,
        minimize,
        open_log,
    )

    out = Path(out_dir)
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose from {list(OPTIMIZERS)}")
    budget, seed = check_budget(budget), check_seed(seed)
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be positive and finite, got {duration_s!r}")
    if not (MIN_EXCITATION < max_excitation <= 1.0):
        raise ValueError(f"max_excitation must be in ({MIN_EXCITATION}, 1], got {max_excitation}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    run_folder.check_out_dir(out, "out_dir")
    checkpoint = out / CHECKPOINT
    if resume and not checkpoint.is_file():
        raise FileNotFoundError(f"nothing to resume: {checkpoint} does not exist")
    posture, pattern = _read_start(start)
    options = tuple(sorted((muscle_options or {}).items()))
    registry.get(muscle_model, **dict(options))  # the plugin checks its options
    problem = JumpProblem(
        muscle_model,
        duration_s,
        target=target,
        jit=jit,
        max_excitation=max_excitation,
        muscle_options=options,
    )
    x0 = encode(posture, pattern)
    if workers is None:
        workers = available_cores() if optimizer == "cmaes" else 1
    settings = {
        "method": optimizer,
        "budget": budget,
        "seed": seed,
        "workers": workers,
        "checkpoint": checkpoint,
        "checkpoint_every": checkpoint_every,
        "sigma0": sigma0,
        "fingerprint": problem.fingerprint(),
    }
    open_log(x0, *BOUNDS, resume=resume, **settings)  # the checkpoint checked, nothing written
    executor = make_executor(workers, dask_scheduler)
    for stale in out.glob(f".{CHECKPOINT}.*.tmp") if out.is_dir() else ():
        stale.unlink(missing_ok=True)  # left by a run killed while writing its checkpoint
    t0 = time.perf_counter()
    try:
        with one_thread():  # the optimiser's linear algebra the same on any machine
            result = minimize(
                problem,
                x0,
                *BOUNDS,
                executor=executor,
                resume=resume,
                progress=progress,
                **settings,
            )
    except BaseException as exc:
        if executor is not None:
            executor.terminate()
        if isinstance(exc, RuntimeError) and checkpoint.is_file():
            raise RuntimeError(
                f"{exc}; progress kept in {checkpoint} (the same command with --resume "
                "goes on from it)"
            ) from exc
        raise
    if executor is not None:
        executor.shutdown()
    best_posture, best_pattern = problem.decode(result.x)
    traj = problem.simulate(result.x)
    summary = traj.summary()
    summary.update(
        {
            "optimizer": optimizer,
            "budget": budget,
            "seed": seed,
            "evaluations": result.n_evaluations,
            "best_cost": result.cost,
            "cost_terms": problem.terms(traj),
            "mode": "tracking" if target else "predictive",
            "max_excitation": max_excitation,
            "muscle_options": dict(problem.muscle_options),
            "optimization_wall_time_s": time.perf_counter() - t0,
            "workers": workers,
            "sigma0": sigma0,
        }
    )
    out.mkdir(parents=True, exist_ok=True)
    run_folder.write_columns(out / run_folder.GRF, traj.grf_columns())
    run_folder.write_columns(out / run_folder.KINEMATICS, traj.kinematics_columns())
    run_folder.write_columns(out / run_folder.MUSCLES, traj.muscle_columns())
    traj.write_opensim(out)
    if plots:
        traj.plot(out)
    run_folder.write_text(
        out / "best_excitations.json", json.dumps(best_pattern.to_dict(), indent=2) + "\n"
    )
    run_folder.write_text(out / "best_posture.json", json.dumps(best_posture, indent=2) + "\n")
    rows = ["evaluation,cost,best_cost", *(f"{n},{f!r},{b!r}" for n, f, b in result.history)]
    run_folder.write_text(out / "optimization.csv", "\n".join(rows) + "\n")
    run_folder.write_summary(out, summary, default=float)
    return summary
