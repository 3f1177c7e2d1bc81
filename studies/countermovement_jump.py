"""Paper section "Countermovement jumping" (Figs. 5-6): jumps with and without history effects.

    python studies/countermovement_jump.py [--quick] [--target-grf FILE] [--out DIR]
    python studies/countermovement_jump.py --objective max-height [--quick] [--out DIR]

``--objective track`` (default), the paper's experiment:

1. control: ``hill`` tracks a measured person's countermovement jump (vertical GRF in body
   weights and the COM height it implies, aligned at movement onset; the embedded
   ``data/human_cmj_target.csv`` or ``--target-grf FILE``), every excitation capped at 0.9
   (activation to spare), by direct collocation on 75 nodes; its excitations replayed in the forward
   simulator are the control run. The target's deviation from body weight is scaled, F* = 1
   + k (F - 1), with k the largest of :data:`SCALE_LADDER` whose control reproduces it (GRF
   RMSE <= 0.15 BW over the person's contact phase, take-off velocity >= 90 % of the
   target's); ``--target-scale K`` fixes k;
2. replay: the control's excitations unchanged with ``hill_fd_fe`` (what history does alone);
3. modified: ``hill_fd_fe_smooth`` tracks the control run (joint angles, hip height, GRF) by
   direct collocation, excitations free up to 1; those excitations replayed with
   ``hill_fd_fe`` are the modified run.

``--objective max-height``: the maximal (predictive) jump, flight height = take-off
velocity^2 / 2g, by collocation with ``hill`` and with ``hill_fd_fe_smooth`` at its force
depression scaled by :data:`FD_SCALES`, each replayed with the sharp plugin: the
sensitivity of the maximal jump to force depression (``max_height_table.csv``,
``max_height.gif``). All start from the shooting optimiser's maximal jump shipped in
``data/cmj_max_height``.

``--quick`` starts from the optimised results shipped in ``data/`` (``cmj_control``,
``cmj_modified``) with short solves; the full study regenerates them (``--save-start data``)
from ``hill``'s maximal jump at cap 0.9 shipped in ``data/cmj_predictive``.
Writes ``control/``, ``replay/``, ``modified/`` (run folders as ``histmuscle simulate``
writes them; the collocations in ``*_collocation/``), ``cmj_table.csv``,
``fig5_kinematics_grf.{png,pdf}``, ``fig6_muscles.{png,pdf}``, ``jump.gif`` and ``jump.html``
(the three jumps side by side). ``--resume`` keeps the
stages already written.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import time
from pathlib import Path

# One BLAS thread per simulation process, as the CLI sets it: before numpy loads (OpenBLAS
# reads it once; the workers inherit it).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from histmuscle.io.force_plate import GrfTarget, embedded_human_target  # noqa: E402
from histmuscle.io.run_dir import read_run, read_summary, write_summary  # noqa: E402
from histmuscle.optimize.jump import grf_tracking_errors  # noqa: E402
from histmuscle.resources import DATA_DIR  # noqa: E402
from histmuscle.viz.animate import animate  # noqa: E402

# McGowan et al. 2013, Results: modified vs control RMSE and peak FE / FD (N) per muscle.
PAPER = {
    "grf_rmse_bw": 0.053,
    "angles_rmse_deg": 2.4,
    "hip_height_rmse_m": 0.005,
    "control_vs_subject_grf_rmse_bw": 0.066,
    "SOL": (761, 245),
    "VAS": (536, 596),
    "GMAX": (676, 449),
}
# Fmax (N) of those muscles in Delp et al. (1990)'s muscle set (gait2392_thelen2003muscle.osim:
# soleus_r, vas_lat_r, glut_max1-3_r), on which the paper's model is built; its own values are
# not given, so the paper's forces as fractions of Fmax are inferred with these.
PAPER_FMAX_N = {"SOL": 3549.0, "VAS": 1871.0, "GMAX": 573.0 + 819.0 + 552.0}
FIG6 = {"SOL": "soleus_r", "VAS": "vas_lat_r", "GMAX": "glut_max_r"}
ACTIVATION_GROUPS = ("VAS", "GMAX", "SOL", "GAS", "HAM", "RF")
CONTROL_MAX_EXCITATION = 0.9
SCALE_LADDER = (1.0, 0.9, 0.8, 0.75, 0.7, 0.65, 0.6, 0.5)
TARGET_ONSET_S = 0.05  # where the target's movement onset sits on the simulation clock
REACH_GRF_RMSE_BW = 0.15
REACH_TAKEOFF_VELOCITY = 0.9
FD_SCALES = (0.0, 0.25, 0.5, 1.0)
G = 9.81
RUNS = ("control", "replay", "modified")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=Path("out/studies/cmj"), help="output folder")
    ap.add_argument(
        "--objective",
        choices=("track", "max-height"),
        default="track",
        help="the paper's tracking experiment, or the maximal jump",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="start from the optimised results in data/ with short solves",
    )
    ap.add_argument(
        "--target-grf",
        type=Path,
        help="measured CMJ: CSV of time_s and vertical force (fz_N), or an OpenSim "
        "GRF .mot (default: data/human_cmj_target.csv)",
    )
    ap.add_argument(
        "--target-scale",
        type=float,
        help="k of F* = 1 + k (F - 1) (default: the largest of the ladder the "
        "control reproduces; with --quick, the shipped control's)",
    )
    ap.add_argument(
        "--nodes",
        type=int,
        default=50,
        help="collocation mesh nodes (the modified jump and the maximal jumps)",
    )
    ap.add_argument(
        "--control-nodes",
        type=int,
        default=75,
        help="collocation mesh nodes of the tracking control (on 50 nodes, the control "
        "reproduces the target only at a smaller k)",
    )
    ap.add_argument(
        "--jit",
        action=argparse.BooleanOptionalAction,
        help="compile the collocation derivatives to C (a minute per model the "
        "first time, then cached; default: on, off with --quick)",
    )
    ap.add_argument(
        "--save-start",
        type=Path,
        help="also write the control and modified solutions there as the quick "
        "form's start (DIR/cmj_control, DIR/cmj_modified; e.g. data)",
    )
    ap.add_argument(
        "--max-excitation",
        type=float,
        help="cap of every excitation (default: 0.9 for the tracking control, 1 for max-height)",
    )
    ap.add_argument("--resume", action="store_true", help="keep the stages already written")
    args = ap.parse_args()
    # every input checked before anything is written
    try:
        target = (
            GrfTarget.from_force_record(args.target_grf)
            if args.target_grf is not None
            else embedded_human_target()
        )
    except (OSError, ValueError) as exc:  # ForcePlateError is a ValueError naming the file
        ap.error(f"--target-grf: {exc}")
    if args.target_scale is not None and not 0.0 < args.target_scale <= 1.0:
        ap.error(f"--target-scale must be in (0, 1], got {args.target_scale}")
    for name in ("nodes", "control_nodes"):
        if getattr(args, name) < 10:
            ap.error(f"--{name.replace('_', '-')} must be at least 10, got {getattr(args, name)}")
    if args.max_excitation is not None and not 0.01 < args.max_excitation <= 1.0:
        ap.error(f"--max-excitation must be in (0.01, 1], got {args.max_excitation}")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.objective == "max-height":
        max_height(args)
    else:
        track(args, target)


# ---------------------------------------------------------------------------------------------
# the tracking experiment
# ---------------------------------------------------------------------------------------------


def track(args: argparse.Namespace, target: GrfTarget) -> None:
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir, replay_to_dir

    out = args.out
    cap = CONTROL_MAX_EXCITATION if args.max_excitation is None else args.max_excitation
    jit = not args.quick if args.jit is None else args.jit
    quick = {"max_iter": 300} if args.quick else {}
    times: dict[str, float] = {}

    def stage(number: int, name: str, what: str) -> bool:
        """Announce stage ``number`` of 3; True: run it (not already written with --resume)."""
        if args.resume and (out / name / "summary.json").is_file():
            print(f"[{number}/3] {name}: kept from the earlier run (--resume)", flush=True)
            return False
        print(f"[{number}/3] {name}: {what}", flush=True)
        return True

    # 1. control
    t0 = time.perf_counter()
    if stage(1, "control", f"hill tracks the human target, excitations <= {cap:g}"):
        if args.target_scale is not None:
            ladder: tuple[float, ...] = (args.target_scale,)
        elif args.quick:
            shipped = json.loads((DATA_DIR / "cmj_control" / "control.json").read_text())
            ladder = (float(shipped["human_target_scale"]),)
        else:
            ladder = SCALE_LADDER
        start = DATA_DIR / "cmj_control" if args.quick else predictive_start(out, cap, jit)
        trials = []
        for k in ladder:
            print(f"  k = {k:g}:", flush=True)
            col = out / "control_collocation" / f"k{k:g}"
            s = collocate_to_dir(
                "hill",
                args.control_nodes,
                col,
                CollocationOptions(
                    warm_start_dir=start,
                    track_target=target.scaled(k),
                    target_onset_s=TARGET_ONSET_S,
                    max_excitation=cap,
                    replay_solution=False,
                    jit=jit,
                    progress=True,
                    **quick,
                ),
            )
            traj = replay_to_dir(col, "hill", col / "run")
            err = grf_tracking_errors(traj, target.scaled(k), TARGET_ONSET_S)
            ok = reaches(traj, target.scaled(k), err)
            trials.append(
                {
                    "k": k,
                    "grf_rmse_bw": err["grf_rmse_bw"],
                    "takeoff_velocity_m_per_s": traj.takeoff_velocity(),
                    "target_takeoff_velocity_m_per_s": target.scaled(k).takeoff_velocity_m_per_s,
                    "reaches": ok,
                    "collocation_status": s["status"],
                }
            )
            print(
                f"  GRF RMSE {err['grf_rmse_bw']:.3f} BW, take-off "
                f"{traj.takeoff_velocity() or 0.0:.2f} m/s (target "
                f"{target.scaled(k).takeoff_velocity_m_per_s:.2f}): "
                f"{'reproduced' if ok else 'not reproduced'}",
                flush=True,
            )
            if ok or k == ladder[-1]:
                break
        _replace(col / "run", out / "control")
        control = read_summary(out / "control")
        control.update(
            {
                "human_target_scale": k,
                "human_target_source": target.source,
                "target_onset_s": TARGET_ONSET_S,
                "max_excitation": cap,
                "scale_trials": trials,
                "collocation": str(col),
            }
        )
        write_summary(out / "control", control)
    times["control"] = time.perf_counter() - t0
    print(f"  ({times['control']:.0f} s)", flush=True)
    control = read_summary(out / "control")
    k = float(control["human_target_scale"])
    col = Path(control["collocation"])

    # 2. replay: the control's excitations with history effects, no re-optimisation
    if stage(2, "replay", "the control's excitations with hill_fd_fe"):
        replay_to_dir(col, "hill_fd_fe", out / "replay")

    # 3. modified: hill_fd_fe_smooth tracks the control; replayed with hill_fd_fe
    t0 = time.perf_counter()
    if stage(
        3,
        "modified",
        "hill_fd_fe_smooth tracks the control (excitations <= 1), replayed with hill_fd_fe",
    ):
        mcol = out / "modified_collocation"
        # from the shipped modified jump (a previous full run's): the control's excitations
        # under the history model collapse (COM 0.21 m below standing; IPOPT then failed)
        shipped = DATA_DIR / "cmj_modified"
        start = shipped if (shipped / "solution.npz").is_file() else out / "control"
        collocate_to_dir(
            "hill_fd_fe_smooth",
            args.nodes,
            mcol,
            CollocationOptions(
                warm_start_dir=start,
                track_dir=out / "control",
                replay_solution=False,
                jit=jit,
                progress=True,
                **quick,
            ),
        )
        replay_to_dir(mcol, "hill_fd_fe", out / "modified")
    times["modified"] = time.perf_counter() - t0
    print(f"  ({times['modified']:.0f} s)", flush=True)

    if args.save_start is not None:
        save_start(args.save_start, col, out / "modified_collocation", k, target)
    runs = {name: load_run(out / name) for name in RUNS}
    scaled = target.scaled(k)
    rows = cmj_table(runs, scaled, times)
    write_table(out / "cmj_table.csv", rows, ("quantity", *RUNS, "human_target", "paper"))
    plot_fig5(runs, scaled, TARGET_ONSET_S, out / "fig5_kinematics_grf")
    plot_fig6(runs, out / "fig6_muscles")
    dirs = [out / name for name in RUNS]
    animate(dirs, out / "jump.gif", labels=list(RUNS), speed=0.5)
    animate(dirs, out / "jump.html", labels=list(RUNS))
    print_table(rows, ("quantity", *RUNS, "human_target", "paper"))
    print(
        f"results in {out}: cmj_table.csv, fig5_kinematics_grf.png/.pdf, "
        f"fig6_muscles.png/.pdf, jump.gif and jump.html (the three jumps side by side, "
        f"half speed in the GIF), control/, replay/, modified/"
    )


def predictive_start(out: Path, cap: float, jit: bool) -> Path:
    """The full form's start for every k: the maximal flight-height collocation jump of
    ``hill`` with excitations <= ``cap``: the one shipped in ``data/cmj_predictive`` for its
    cap (0.9), else solved into ``out/start`` from the shipped maximal shooting jump
    (``data/cmj_max_height``). The tracking's result depends on this start (from a maximal
    jump solved afresh, 0.234 m instead of the shipped 0.229 m, k = 0.75 replayed with a GRF
    RMSE of 0.20 BW instead of 0.14 BW)."""
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir

    shipped = DATA_DIR / "cmj_predictive"
    if json.loads((shipped / "start.json").read_text())["max_excitation"] == cap:
        return shipped
    pred = out / "start" / "predictive"
    if not (pred / "solution.npz").is_file():
        shooting = simulate_shooting_start(out / "start" / "max_height_shooting")
        print(
            f"start: hill's maximal flight-height jump by collocation (excitations <= "
            f"{cap:g}), from the shooting jump in {shooting}",
            flush=True,
        )
        collocate_to_dir(
            "hill",
            50,
            pred,
            CollocationOptions(
                warm_start_dir=shooting,
                max_excitation=cap,
                objective="flight_height",
                replay_solution=False,
                jit=jit,
                progress=True,
            ),
        )
    return pred


def simulate_shooting_start(
    run_dir: Path, muscle_model: str = "hill", options: dict | None = None
) -> Path:
    """``data/cmj_max_height`` (the shooting optimiser's maximal jump) simulated into
    ``run_dir``, a collocation's warm start."""
    from histmuscle.muscles.registry import get
    from histmuscle.simulate.jumper import simulate_jump

    src = DATA_DIR / "cmj_max_height"
    posture = json.loads((src / "best_posture.json").read_text())
    traj = simulate_jump(
        get(muscle_model, **(options or {})), src / "best_excitations.json", 1.2, **posture
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    traj.write(run_dir)
    return run_dir


def save_start(
    dest: Path, control_col: Path, modified_col: Path, k: float, target: GrfTarget
) -> None:
    """The quick form's start: each collocation's solution and posture, and k."""
    for name, src in (("cmj_control", control_col), ("cmj_modified", modified_col)):
        (dest / name).mkdir(parents=True, exist_ok=True)
        for f in ("solution.npz", "posture.json"):
            shutil.copy2(src / f, dest / name / f)
    meta = {
        "human_target_scale": k,
        "human_target_source": Path(target.source).name,
        "written_by": "studies/countermovement_jump.py --save-start",
        "date": time.strftime("%Y-%m-%d"),
    }
    (dest / "cmj_control" / "control.json").write_text(json.dumps(meta, indent=2) + "\n")


def reaches(traj, target: GrfTarget, err: dict[str, float]) -> bool:
    """The control reproduces the target: GRF RMSE <= 0.15 BW over its contact phase and a
    take-off velocity at least 90 % of the target's."""
    v = traj.takeoff_velocity()
    return (
        err["grf_rmse_bw"] <= REACH_GRF_RMSE_BW
        and v is not None
        and v >= REACH_TAKEOFF_VELOCITY * target.takeoff_velocity_m_per_s
    )


def _replace(src: Path, dst: Path) -> None:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)


# ---------------------------------------------------------------------------------------------
# run folders and the table
# ---------------------------------------------------------------------------------------------


class RunRecord:
    """A run folder's files as a trajectory (what the tracking errors and the table read)."""

    def __init__(self, run_dir: Path) -> None:
        r = read_run(
            run_dir,
            kinematics=("com_x_m", "com_y_m"),
            grf=("fx_N", "fy_N"),
            muscles=(),
            summary=("body_mass_kg", "standing_com_y_m"),
        )
        self.summary, self.kin, self.grf, self.mus = r.summary, r.kinematics, r.grf, r.muscles
        self.time_s = self.kin["time_s"]
        skip = ("time_s", "com_x_m", "com_y_m")
        self.coordinate_names = tuple(k.rsplit("_", 1)[0] for k in self.kin if k not in skip)
        self.q = np.stack([self.kin[k] for k in self.kin if k not in skip], axis=1)
        self.grf_N = np.stack([self.grf["fx_N"], self.grf["fy_N"]], axis=1)
        self.com_m = np.stack([self.kin["com_x_m"], self.kin["com_y_m"]], axis=1)
        self.body_mass_kg = float(self.summary["body_mass_kg"])
        self.standing_com_y_m = float(self.summary["standing_com_y_m"])
        self.takeoff_time_s = self.summary.get("takeoff_time_s")


def load_run(run_dir: Path) -> RunRecord:
    return RunRecord(run_dir)


def _fmax() -> dict[str, float]:
    from histmuscle.model.paths import load_muscle_table

    t = load_muscle_table()
    return dict(zip(t.names, map(float, t.fmax_N)))


def _group_mtus(group: str) -> list[str]:
    from histmuscle.model.paths import load_muscle_table

    t = load_muscle_table()
    return [n for n, g, s in zip(t.names, t.groups, t.sides) if g == group and s == "r"]


def cmj_table(runs: dict[str, RunRecord], target: GrfTarget, times: dict[str, float]) -> list[dict]:
    from histmuscle.optimize.jump import TrackingTarget, tracking_errors

    rows: list[dict] = []

    def row(q: str, values: dict, human: object = "", paper: object = "") -> None:
        rows.append(
            {
                "quantity": q,
                **{r: values.get(r, "") for r in RUNS},
                "human_target": human,
                "paper": paper,
            }
        )

    def per_run(fn) -> dict:
        return {name: fn(run) for name, run in runs.items()}

    s = {name: run.summary for name, run in runs.items()}
    row(
        "human_target_scale",
        {"control": runs["control"].summary["human_target_scale"]},
        human=target.scale,
    )
    row("jump_height_m", {n: s[n]["jump_height_m"] for n in RUNS}, target.flight_height_m)
    row("com_apex_rise_m", {n: s[n]["com_apex_rise_m"] for n in RUNS})
    row(
        "takeoff_com_velocity_m_per_s",
        {n: s[n]["takeoff_com_velocity_m_per_s"] for n in RUNS},
        target.takeoff_velocity_m_per_s,
    )
    row(
        "peak_vertical_grf_bw",
        {n: s[n]["peak_vertical_grf_bw"] for n in RUNS},
        float(np.max(target.grf_bw)),
    )
    row("com_lowering_m", {n: s[n]["com_lowering_m"] for n in RUNS}, target.com_lowering_m)
    row(
        "takeoff_time_s",
        {n: s[n]["takeoff_time_s"] for n in RUNS},
        TARGET_ONSET_S + target.takeoff_s,
    )
    # the target where the control tracked it (its onset TARGET_ONSET_S into the run), and
    # at each run's own onset by the target's 5 %-of-body-weight rule
    human = per_run(lambda r: grf_tracking_errors(r, target, TARGET_ONSET_S))
    row(
        "rmse_vs_human_grf_bw",
        {n: human[n]["grf_rmse_bw"] for n in RUNS},
        paper=PAPER["control_vs_subject_grf_rmse_bw"],
    )
    row("rmse_vs_human_com_height_m", {n: human[n]["com_height_rmse_m"] for n in RUNS})
    own = per_run(lambda r: grf_tracking_errors(r, target))
    row("rmse_vs_human_grf_bw_at_own_onset", {n: own[n]["grf_rmse_bw"] for n in RUNS})
    row("movement_onset_s", {n: own[n]["onset_time_s"] for n in RUNS}, TARGET_ONSET_S)
    ref = TrackingTarget(
        runs["control"].time_s,
        {j: runs["control"].kin[f"{j}_r_rad"] for j in ("hip", "knee", "ankle")},
        runs["control"].kin["trunk_ty_m"],
        {
            "fy": runs["control"].grf["fy_N"] / (runs["control"].body_mass_kg * G),
            "fx": runs["control"].grf["fx_N"] / (runs["control"].body_mass_kg * G),
        },
        float(runs["control"].takeoff_time_s or runs["control"].time_s[-1]),
    )
    vs = {n: tracking_errors(runs[n], ref) for n in ("replay", "modified")}
    for key in ("grf_rmse_bw", "angles_rmse_deg", "hip_height_rmse_m"):
        row(
            f"rmse_vs_control_{key}",
            {"control": 0.0, **{n: vs[n][key] for n in vs}},
            paper=PAPER[key],
        )
    for group in ACTIVATION_GROUPS:
        names = _group_mtus(group)
        row(
            f"peak_activation_{group}",
            per_run(lambda r, ns=names: max(float(np.max(r.mus[f"{m}_activation"])) for m in ns)),
        )
    fmax = _fmax()
    for group, mtu in FIG6.items():
        for j, comp in enumerate(("fe", "fd")):
            peak = per_run(lambda r, c=comp, m=mtu: float(np.max(r.mus[f"{m}_{c}_N"])))
            row(f"peak_{comp.upper()}_{group}_N", peak, paper=PAPER[group][j])
            row(
                f"peak_{comp.upper()}_{group}_fmax",
                {n: v / fmax[mtu] for n, v in peak.items()},
                paper=PAPER[group][j] / PAPER_FMAX_N[group],
            )
    row(
        "stage_wall_time_s",
        {"control": times.get("control", ""), "modified": times.get("modified", "")},
    )
    return rows


def write_table(path: Path, rows: list[dict], fields: tuple[str, ...]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _fmt(v: object) -> str:
    if isinstance(v, bool) or v is None:
        return "" if v is None else str(v)
    if isinstance(v, (float, int, np.floating)):
        return f"{float(v):.4g}"
    return str(v)


def print_table(rows: list[dict], fields: tuple[str, ...]) -> None:
    widths = [max(len(f), *(len(_fmt(r[f])) for r in rows)) for f in fields]
    print(
        "  ".join(
            f.ljust(w) if i == 0 else f.rjust(w) for i, (f, w) in enumerate(zip(fields, widths))
        )
    )
    for r in rows:
        print(
            "  ".join(
                _fmt(r[f]).ljust(w) if i == 0 else _fmt(r[f]).rjust(w)
                for i, (f, w) in enumerate(zip(fields, widths))
            )
        )


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------

STYLE = {"control": ("C0", "-"), "replay": ("C2", ":"), "modified": ("C3", "--")}


def _save(fig, stem: Path) -> None:
    fig.tight_layout()
    for ext in (".png", ".pdf"):
        fig.savefig(stem.with_suffix(ext), dpi=150)


def plot_fig5(runs: dict[str, RunRecord], target: GrfTarget, onset_s: float, stem: Path) -> None:
    """Fig. 5: vertical GRF and COM height with the human target, hip height and the right
    leg's angles; take-off marked per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    ax_grf, ax_com, ax_hip, ax_h, ax_k, ax_a = axes.flat
    th = onset_s + target.time_s
    ax_grf.plot(
        th,
        target.grf_bw,
        color="k",
        lw=2.5,
        alpha=0.35,
        label=f"human target (k = {target.scale:g})",
    )
    ax_com.plot(th, target.com_height_m, color="k", lw=2.5, alpha=0.35, label="human target")
    for name, run in runs.items():
        c, ls = STYLE[name]
        w = run.body_mass_kg * G
        t = run.time_s
        ax_grf.plot(run.grf["time_s"], run.grf["fy_N"] / w, ls, color=c, label=name)
        ax_com.plot(t, run.com_m[:, 1] - run.standing_com_y_m, ls, color=c)
        ax_hip.plot(t, run.kin["trunk_ty_m"], ls, color=c)
        ax_h.plot(t, np.degrees(run.kin["hip_r_rad"]), ls, color=c)
        ax_k.plot(t, -np.degrees(run.kin["knee_r_rad"]), ls, color=c)
        ax_a.plot(t, np.degrees(run.kin["ankle_r_rad"]), ls, color=c)
        if run.takeoff_time_s is not None:
            for ax in axes.flat:
                ax.axvline(run.takeoff_time_s, color=c, ls=ls, lw=0.8, alpha=0.7)
    ax_grf.set_ylabel("vertical GRF (body weights)")
    ax_com.set_ylabel("COM height above standing (m)")
    ax_hip.set_ylabel("hip (pelvis) height (m)")
    ax_h.set_ylabel("hip flexion (deg, + flexion)")
    ax_k.set_ylabel("knee flexion (deg, + flexion)")
    ax_a.set_ylabel("ankle angle (deg, + dorsiflexion)")
    ax_grf.legend(fontsize=8, title="thin vertical lines: take-off", title_fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    _save(fig, stem)
    plt.close(fig)


def plot_fig6(runs: dict[str, RunRecord], stem: Path) -> None:
    """Fig. 6: activation, fibre length (l / l_opt) and force of SOL, VAS and GMAX; the
    modified run's force with its FE and FD shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from histmuscle.model.paths import load_muscle_table

    t_ = load_muscle_table()
    l_opt = dict(zip(t_.names, map(float, t_.l_opt_m)))
    fig, axes = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    for j, (group, mtu) in enumerate(FIG6.items()):
        for name in ("control", "modified"):
            c, ls = STYLE[name]
            m = runs[name].mus
            t = m["time_s"]
            axes[0][j].plot(t, m[f"{mtu}_activation"], ls, color=c, label=name)
            axes[1][j].plot(t, m[f"{mtu}_fibre_length_m"] / l_opt[mtu], ls, color=c)
            axes[2][j].plot(t, m[f"{mtu}_force_N"], ls, color=c)
            if name == "modified":
                f = m[f"{mtu}_force_N"]
                axes[2][j].fill_between(
                    t, f, f - m[f"{mtu}_fe_N"], color="C1", alpha=0.3, label="FE (force gained)"
                )
                axes[2][j].fill_between(
                    t, f, f + m[f"{mtu}_fd_N"], color="C4", alpha=0.3, label="FD (force lost)"
                )
        axes[0][j].set_title(f"{group} ({mtu})")
        axes[2][j].set_xlabel("time (s)")
    axes[0][0].set_ylabel("activation")
    axes[1][0].set_ylabel("fibre length (l / l_opt)")
    axes[2][0].set_ylabel("MTU force (N)")
    axes[0][0].legend(fontsize=8)
    axes[2][0].legend(fontsize=8)
    _save(fig, stem)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# the maximal jump and its sensitivity to force depression
# ---------------------------------------------------------------------------------------------


def fd_scaled_options(scale: float) -> dict[str, float]:
    """hill_fd_fe's options with its force depression scaled (both FD coefficients)."""
    from histmuscle.muscles.registry import get

    defaults = get("hill_fd_fe").options
    return {
        k: scale * float(defaults[k]) for k in ("fd_work_coefficient", "fd_transient_coefficient")
    }


def max_height(args: argparse.Namespace) -> None:
    """The maximal flight-height jump by collocation with ``hill`` and with history effects
    at FD scaled by :data:`FD_SCALES` (``hill_fd_fe_smooth`` optimised, its excitations
    replayed with ``hill_fd_fe`` at the same options)."""
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir, replay_to_dir
    from histmuscle.muscles.registry import get

    out = args.out
    cap = 1.0 if args.max_excitation is None else args.max_excitation
    jit = not args.quick if args.jit is None else args.jit
    quick = {"max_iter": 300} if args.quick else {}
    shooting = out / "max_height_shooting"
    if not (shooting / "summary.json").is_file():
        simulate_shooting_start(shooting)
    rows = []
    hill = out / "hill"
    cases = [("hill", "hill", {}, "")] + [
        (f"hill_fd_fe_fd{s:g}", "hill_fd_fe_smooth", fd_scaled_options(s), s) for s in FD_SCALES
    ]
    for name, model, options, scale in cases:
        col = out / name
        if not (args.resume and (col / "summary.json").is_file()):
            print(f"max-height: {name} ({model} collocation, excitations <= {cap:g})", flush=True)
            if model == "hill":
                start = shooting
            else:
                # a start that jumps with this model: it tracks hill's maximal jump first
                # (started from hill's excitations, the optimiser stalled in jumps that
                # barely leave the ground)
                start = out / f"{name}_start"
                collocate_to_dir(
                    model,
                    args.nodes,
                    start,
                    CollocationOptions(
                        warm_start_dir=hill / "replay",
                        track_dir=hill / "replay",
                        max_excitation=cap,
                        muscle_options=options,
                        replay_solution=False,
                        jit=jit,
                        progress=True,
                        max_iter=300 if args.quick else 500,
                    ),
                )
            collocate_to_dir(
                model,
                args.nodes,
                col,
                CollocationOptions(
                    warm_start_dir=start,
                    max_excitation=cap,
                    objective="flight_height",
                    muscle_options=options,
                    replay_solution=False,
                    jit=jit,
                    progress=True,
                    **quick,
                ),
            )
        s = json.loads((col / "summary.json").read_text())
        sharp = "hill" if model == "hill" else "hill_fd_fe"
        traj = replay_to_dir(col, get(sharp, **options), col / "replay")
        r = traj.summary()
        rows.append(
            {
                "run": name,
                "fd_scale": scale,
                "max_excitation": cap,
                "collocation_status": s["status"],
                "collocation_jump_height_m": s["jump_height_m"],
                "collocation_takeoff_velocity_m_per_s": s["takeoff_com_velocity_m_per_s"],
                "replay_model": sharp,
                "jump_height_m": r["jump_height_m"],
                "takeoff_com_velocity_m_per_s": r["takeoff_com_velocity_m_per_s"],
                "com_apex_rise_m": r["com_apex_rise_m"],
                "peak_vertical_grf_bw": r["peak_vertical_grf_bw"],
                "com_lowering_m": r["com_lowering_m"],
                "peak_fd_N": r["peak_fd_N"],
            }
        )
    fields = tuple(rows[0])
    write_table(out / "max_height_table.csv", rows, fields)
    names = [c[0] for c in cases]
    animate([out / n / "replay" for n in names], out / "max_height.gif", labels=names, speed=0.5)
    print_table(rows, fields)
    print(
        f"results in {out}: max_height_table.csv, max_height.gif (the replays side by side, "
        "half speed) and one collocation folder per row"
    )


if __name__ == "__main__":
    main()
