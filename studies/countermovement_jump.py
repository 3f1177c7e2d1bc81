"""Paper section "Countermovement jumping" (Figs. 5-6): jumps with and without history effects.

    python studies/countermovement_jump.py [--quick] [--budget N] [--workers N] [--out DIR]

1. control: ``hill``, predictive optimisation of the countermovement jump;
2. replay: the control excitations unchanged with ``hill_fd_fe`` (what history does alone);
3. modified: ``hill_fd_fe`` re-optimised to track the control run, as the paper did.

Writes ``control/``, ``replay/``, ``modified/`` (each as ``histmuscle jump``/``simulate``),
``fig5_kinematics_grf.png``, ``fig6_muscles.png`` and ``cmj_table.csv``. ``--resume``
continues interrupted optimisations from their checkpoints.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

# One BLAS thread per simulation process, set before numpy loads (OpenBLAS reads it once; the
# workers inherit it), as the CLI does: REFERENCE section 7 saw one simulation 15x slower with
# default threading and a second busy process (the quick study here, 2 workers: CMA-ES
# 53 / 70 s with it, 56 / 76 s without).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.integrate import trapezoid  # noqa: E402

from histmuscle.optimize.jump import TrackingTarget, run_jump  # noqa: E402
from histmuscle.resources import DATA_DIR  # noqa: E402
from histmuscle.simulate.jumper import simulate_jump  # noqa: E402

# McGowan et al. 2013, Results: modified vs control RMSE and peak FE / FD (N) per muscle.
PAPER = {"grf_rmse_bw": 0.053, "angles_rmse_deg": 2.4, "hip_height_rmse_m": 0.005,
         "SOL": (761, 245), "VAS": (536, 596), "GMAX": (676, 449)}
FIG6 = {"SOL": "soleus_r", "VAS": "vas_lat_r", "GMAX": "glut_max_r"}
G = 9.81


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/studies/cmj"))
    ap.add_argument("--budget", type=int, default=2000, help="control optimisation")
    ap.add_argument("--modified-budget", type=int, default=None,
                    help="modified (hill_fd_fe tracking) optimisation; default --budget")
    ap.add_argument("--sigma0", type=float, default=0.05)
    ap.add_argument("--control-start", type=Path, default=None,
                    help="folder with best_excitations.json/best_posture.json to start the "
                         "control optimisation from (default: data/default_excitations.json; "
                         "with --quick: the optimised control jump in data/cmj_control/)")
    ap.add_argument("--quick", action="store_true", help="60 simulations per optimisation")
    ap.add_argument("--optimizer", default="cmaes", choices=("cmaes", "sa"))
    ap.add_argument("--workers", type=int, default=None,
                    help="parallel simulations (default: every core for cmaes, whose result "
                         "does not depend on it; 1 for sa, one chain per worker)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    budget = 60 if args.quick else args.budget
    if args.quick and args.control_start is None:
        args.control_start = DATA_DIR / "cmj_control"
    budget_mod = 60 if args.quick else (args.modified_budget or args.budget)
    out = args.out
    t0 = time.perf_counter()
    common = dict(optimizer=args.optimizer, seed=args.seed, workers=args.workers,
                  sigma0=args.sigma0)

    def resume(stage: str) -> bool:  # --resume continues the stages that have a checkpoint
        return args.resume and (out / stage / "checkpoint.json").is_file()

    control = run_jump(out / "control", "hill", budget=budget, start=args.control_start,
                       resume=resume("control"), **common)
    t_control = time.perf_counter() - t0

    # replay: the control's excitations and posture, history effects on
    posture = json.loads((out / "control" / "best_posture.json").read_text())
    from histmuscle.model.excitations import ExcitationPattern

    pattern = ExcitationPattern.from_json(out / "control" / "best_excitations.json")
    replay = simulate_jump("hill_fd_fe", pattern, 1.2, **posture)
    replay.write(out / "replay")

    t1 = time.perf_counter()
    target = TrackingTarget.from_run(out / "control")
    modified = run_jump(out / "modified", "hill_fd_fe", target=target, start=out / "control",
                        budget=budget_mod, resume=resume("modified"), **common)
    t_modified = time.perf_counter() - t1

    runs = {"control": _load(out / "control"), "replay": _load(out / "replay"),
            "modified": _load(out / "modified")}
    rows = table(runs, control, modified, target, out, t_control, t_modified)
    with open(out / "cmj_table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=("quantity", "control", "replay", "modified", "paper"))
        w.writeheader()
        w.writerows(rows)
    plot_fig5(runs, out / "fig5_kinematics_grf.png")
    plot_fig6(runs, out / "fig6_muscles.png")
    for r in rows:
        print(f"{r['quantity']:34s} {_fmt(r['control']):>10s} {_fmt(r['replay']):>10s} "
              f"{_fmt(r['modified']):>10s} {_fmt(r['paper']):>10s}")


def _fmt(v: object) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _load(run_dir: Path) -> dict:
    def read(name: str) -> dict[str, np.ndarray]:
        with open(run_dir / name, newline="") as fh:
            rows = list(csv.reader(fh))
        return {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(rows[0])}

    return {"summary": json.loads((run_dir / "summary.json").read_text()),
            "kin": read("kinematics.csv"), "grf": read("grf.csv"), "mus": read("muscles.csv")}


def table(runs: dict, control: dict, modified: dict, target: TrackingTarget, out: Path,
          t_control: float, t_modified: float) -> list[dict]:
    rows = []

    def add(q: str, key: str | None = None, paper: object = "", fn=None) -> None:
        vals = {}
        for name, run in runs.items():
            s = run["summary"]
            vals[name] = float(fn(run)) if fn else (s.get(key) if s.get(key) is not None
                                                  else "")
        rows.append({"quantity": q, **vals, "paper": paper})

    add("jump_height_m", "jump_height_m")
    add("peak_vertical_grf_bw", "peak_vertical_grf_bw")
    add("countermovement_depth_m", "com_lowering_m")
    add("takeoff_time_s", "takeoff_time_s")
    errors = {}
    for name in ("replay", "modified"):
        traj = _trajectory_like(runs[name])
        errors[name] = _tracking(traj, target)
    for k in ("grf_rmse_bw", "angles_rmse_deg", "hip_height_rmse_m"):
        rows.append({"quantity": f"rmse_vs_control_{k}", "control": 0.0,
                     "replay": errors["replay"][k], "modified": errors["modified"][k],
                     "paper": PAPER[k]})
    for group, mtu in FIG6.items():
        for comp, j in (("fe", 0), ("fd", 1)):
            add(f"peak_{comp.upper()}_{group}_N", paper=PAPER[group][j],
                fn=lambda run, c=comp, m=mtu: np.max(run["mus"][f"{m}_{c}_N"]))
    for group, mtu in FIG6.items():
        add(f"excitation_impulse_{group}_s",
            fn=lambda run, m=mtu: trapezoid(run["mus"][f"{m}_excitation"],
                                               run["mus"]["time_s"]))
    rows.append({"quantity": "optimization_wall_time_s", "control": t_control, "replay": "",
                 "modified": t_modified, "paper": ""})
    rows.append({"quantity": "evaluations", "control": control["evaluations"], "replay": "",
                 "modified": modified["evaluations"], "paper": ""})
    return rows


class _trajectory_like:
    """Just enough of a Trajectory (from the CSVs) for tracking_errors."""

    def __init__(self, run: dict) -> None:
        kin, grf = run["kin"], run["grf"]
        self.time_s = kin["time_s"]
        names = [k.rsplit("_", 1)[0] for k in kin if k not in ("time_s", "com_x_m", "com_y_m")]
        self.coordinate_names = tuple(names)
        self.q = np.stack([kin[k] for k in kin if k not in ("time_s", "com_x_m", "com_y_m")],
                          axis=1)
        self.grf_N = np.stack([grf["fx_N"], grf["fy_N"]], axis=1)
        self.body_mass_kg = run["summary"]["body_mass_kg"]


def _tracking(traj, target: TrackingTarget) -> dict[str, float]:
    from histmuscle.optimize.jump import tracking_errors

    return tracking_errors(traj, target)


def plot_fig5(runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    style = {"control": ("C0", "-"), "replay": ("C2", ":"), "modified": ("C3", "--")}
    for name, run in runs.items():
        c, ls = style[name]
        kin, grf, s = run["kin"], run["grf"], run["summary"]
        w = s["body_mass_kg"] * G
        panels = [(grf["time_s"], grf["fy_N"] / w, "vertical GRF (BW)"),
                  (grf["time_s"], grf["fx_N"] / w, "horizontal GRF (BW)"),
                  (kin["time_s"], kin["trunk_ty_m"], "hip height (m)"),
                  (kin["time_s"], np.degrees(kin["hip_r_rad"]), "hip flexion (deg)"),
                  (kin["time_s"], np.degrees(kin["knee_r_rad"]), "knee angle (deg)"),
                  (kin["time_s"], np.degrees(kin["ankle_r_rad"]), "ankle angle (deg)")]
        for ax, (t, y, label) in zip(axes.flat, panels):
            ax.plot(t, y, ls, color=c, label=name)
            ax.set_ylabel(label)
    axes[0][0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig6(runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    for j, (group, mtu) in enumerate(FIG6.items()):
        for name, c, ls in (("control", "C0", "-"), ("modified", "C3", "--")):
            m = runs[name]["mus"]
            t = m["time_s"]
            axes[0][j].plot(t, m[f"{mtu}_activation"], ls, color=c, label=name)
            axes[1][j].plot(t, m[f"{mtu}_fibre_length_m"] * 100, ls, color=c)
            axes[2][j].plot(t, m[f"{mtu}_force_N"], ls, color=c)
            if name == "modified":
                f = m[f"{mtu}_force_N"]
                axes[2][j].fill_between(t, f, f - m[f"{mtu}_fe_N"], color="C1", alpha=0.3,
                                        label="FE")
                axes[2][j].fill_between(t, f, f + m[f"{mtu}_fd_N"], color="C4", alpha=0.3,
                                        label="FD")
        axes[0][j].set_title(f"{group} ({mtu})")
        axes[2][j].set_xlabel("time (s)")
    axes[0][0].set_ylabel("activation")
    axes[1][0].set_ylabel("fibre length (cm)")
    axes[2][0].set_ylabel("force (N)")
    axes[0][0].legend(fontsize=8)
    axes[2][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
