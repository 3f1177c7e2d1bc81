"""Predictive jump by direct collocation, written like the forward simulator's output.

:func:`collocate_to_dir` warm-starts :func:`histmuscle.collocation.problem.build_jump` from a
forward simulation of the default jump (``data/default_excitations.json``) sampled at the
nodes, solves it with IPOPT, writes ``summary.json``, ``kinematics.csv``, ``grf.csv``,
``muscles.csv`` (node values) and, with ``replay=True``, replays the optimal excitations in the
forward simulator (:class:`histmuscle.simulate.jumper.Jumper` with a per-MTU excitation
callable, linear between nodes) and reports the RMSE of the hip (pelvis, ``trunk_ty``) height
between the two.

Imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from histmuscle.collocation.problem import (
    CollocationModel,
    G,
    Solution,
    build_jump,
    guess_from_trajectory,
    solve,
)

__all__ = ["collocate_to_dir", "replay"]


def _write_csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    keys = list(cols)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in zip(*(np.asarray(cols[k]).ravel() for k in keys), strict=True):
            w.writerow([f"{float(x):.9g}" for x in row])


def _mtu_excitation(cm: CollocationModel, sol: Solution):
    """Per-MTU excitation callable u(t) (linear between nodes, held after the last node)."""
    t, ug = sol.time_s, sol.u

    def u(tt: float) -> np.ndarray:
        g = np.array([np.interp(tt, t, ug[:, j]) for j in range(ug.shape[1])])
        return g[cm.group_index]

    return u


def replay(cm: CollocationModel, sol: Solution, posture: Any, muscle_model: str) -> dict:
    """Forward-simulate the optimal excitations over [0, T]; hip-height RMSE at the nodes."""
    from histmuscle.simulate.jumper import Jumper, simulate

    jumper = Jumper(muscle_model, _mtu_excitation(cm, sol))
    y0, d0 = jumper.initial_state(posture.q, activation=np.maximum(posture.activation, 0.01))
    T = float(sol.time_s[-1])
    traj = simulate(jumper, y0, d0, T, output_dt_s=T / 200, stop_at_apex=False,
                    standing_com_y_m=posture.com_y_m)
    iy = 1  # trunk_ty
    sim = np.interp(sol.time_s, traj.time_s, traj.q[:, iy])
    rmse = float(np.sqrt(np.mean((sim - sol.q[:, iy]) ** 2)))
    return {"resim_hip_height_rmse_m": rmse, "resim_wall_time_s": traj.wall_time_s,
            "resim_takeoff_time_s": traj.takeoff_time_s}


def collocate_to_dir(muscle_model: str, nodes: int, out_dir: str | Path,
                     track_dir: str | Path | None = None, *, replay_solution: bool = True,
                     hessian: str = "exact", max_iter: int = 1000,
                     print_level: int = 0) -> dict:
    """Solve the predictive countermovement jump with ``nodes`` nodes; write ``out_dir``.

    ``track_dir``: if given, the warm-start forward simulation is also written there (the
    simulator's own files). Returns the summary dict (also ``out_dir/summary.json``):
    ``status``, ``iterations``, ``solve_time_s``, ``jump_height_m`` (COM height at take-off
    plus ``v_y^2 / 2g`` above standing), ``takeoff_time_s``, ``resim_hip_height_rmse_m``
    (replay), ``muscle_model``, ``nodes``, timings.
    """
    from histmuscle.model.posture import standing_posture
    from histmuscle.simulate.jumper import simulate_jump

    t_all = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    posture = standing_posture()
    cm = CollocationModel(muscle_model)
    t0 = time.perf_counter()
    traj = simulate_jump(muscle_model)
    t_sim = time.perf_counter() - t0
    if track_dir is not None:
        traj.write(Path(track_dir), plots=False)
    guess = guess_from_trajectory(cm, traj, nodes)
    t0 = time.perf_counter()
    nlp = build_jump(cm, nodes, guess=guess, posture=posture)
    t_build = time.perf_counter() - t0
    sol = solve(nlp, max_iter=max_iter, hessian=hessian, print_level=print_level)
    height, C, VC, F, GRF = (np.array(z) for z in nlp.info["outputs"](sol.stats["w_opt"]))
    summary: dict[str, Any] = {
        "muscle_model": muscle_model,
        "nodes": nodes,
        "status": sol.status,
        "success": sol.success,
        "iterations": sol.iterations,
        "solve_time_s": sol.solve_time_s,
        "nlp_build_time_s": t_build + sol.stats["build_time_s"],
        "warm_start_simulation_s": t_sim,
        "objective": sol.objective,
        "jump_height_m": float(height.ravel()[0]),
        "takeoff_time_s": float(sol.time_s[-1]),
        "takeoff_com_velocity_m_per_s": float(VC[1, -1]),
        "com_lowering_m": float(posture.com_y_m - C[1].min()),
        "peak_vertical_grf_bw": float(GRF[1].max() / (cm.mass_kg * G)),
        "warm_start_jump_height_m": traj.summary()["jump_height_m"],
        "hessian_approximation": hessian,
    }
    if replay_solution:
        try:
            summary.update(replay(cm, sol, posture, muscle_model))
        except RuntimeError as exc:  # report, do not hide
            summary["resim_error"] = str(exc)
    t = sol.time_s
    kin = {"time_s": t}
    for i, name in enumerate(cm.body.coordinate_names):
        kin[f"{name}_{'m' if name in ('trunk_tx', 'trunk_ty') else 'rad'}"] = sol.q[:, i]
    kin["com_x_m"], kin["com_y_m"] = C[0], C[1]
    _write_csv(out / "kinematics.csv", kin)
    _write_csv(out / "grf.csv", {"time_s": t, "fx_N": GRF[0], "fy_N": GRF[1]})
    n = cm.n_mtu
    ia = cm.layout.names.index("activation")
    il = cm.layout.names.index("fibre_length")
    mus: dict[str, np.ndarray] = {"time_s": t}
    u_mtu = sol.u[:, cm.group_index]
    for k, name in enumerate(cm.table.names):
        mus[f"{name}_force_N"] = F[k]
        mus[f"{name}_activation"] = sol.x[:, ia * n + k]
        mus[f"{name}_excitation"] = u_mtu[:, k]
        mus[f"{name}_fibre_length_m"] = sol.x[:, il * n + k] * cm.params.l_opt_m[k]
    _write_csv(out / "muscles.csv", mus)
    summary["total_wall_time_s"] = time.perf_counter() - t_all
    summary = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
               for k, v in summary.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
