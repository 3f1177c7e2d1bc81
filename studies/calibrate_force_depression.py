"""Calibrate the work-based force-depression constants of ``hill_fd`` (REFERENCE section 3).

Data: Herzog & Leonard (1997) J Biomech 30:865, Fig. 1A, cat soleus, digitised
(``../shared/data/herzog_leonard_1997/``): 4 mm of active shortening (+4 -> 0 mm) at five
speeds, and 4 mm of active stretch (-4 -> 0 mm) at the same speeds, all ending at the same
length; the slower the shortening, the more work and the lower the final force. The isometric
reference at 0 mm was not recorded with these curves; it lies between the two groups. So Fmax
of that cat (which sets the reference) and the three FD constants (``fd_work_coefficient``,
``fd_transient_coefficient``, ``fd_transient_time_constant_s``) are fitted jointly on all ten
curves from the start of the ramp: shortening curves with ``hill_fd``, stretch curves with
``hill_fd_fe`` (whose FE after a stretch ending near l_opt is the paper's small 1-3 % of F:
these curves pin the reference force). Geometry from ``data/cat_soleus.json``.

    python studies/calibrate_force_depression.py ../shared/data/herzog_leonard_1997 [--out data]

Writes ``fd_calibration.json`` (constants, fit error per curve) and a figure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from histmuscle.experiments.insitu import InSituMuscle, rmse
from histmuscle.io.traces import read_digitized_blocks
from histmuscle.muscles import registry
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation, run_ergometer

SHORTENING = ("c01", "c02", "c03", "c04", "c05")
STRETCH = ("c06", "c07", "c08", "c09", "c10")
STIM_ON_S = 0.3  # force rises from the passive level here (README of the data set)
FD_KEYS = ("fd_work_coefficient", "fd_transient_coefficient", "fd_transient_time_constant_s")


def load(data_dir: Path) -> dict[str, tuple[LengthProtocol, np.ndarray]]:
    forces = read_digitized_blocks(data_dir / "fig_HerzogLeonard1997Fig1A_forces.csv")
    lengths = read_digitized_blocks(data_dir / "fig_HerzogLeonard1997Fig1A_length.csv")
    lengths = {("c10" if k == "c010" else k): v for k, v in lengths.items()}
    out = {}
    for name in SHORTENING + STRETCH:
        corners = lengths[name]
        t = np.maximum(corners[:, 0], 0.0)
        t[0] = 0.0
        out[name] = (LengthProtocol(t, corners[:, 1] * 1e-3), forces[name])
    return out


def simulate(plugin: str, muscle: InSituMuscle, protocol: LengthProtocol, t_end: float,
             **options: float):
    shifted = LengthProtocol(protocol.corner_times_s,
                             protocol.corner_lengths_m + muscle.zero_length_m)
    return run_ergometer(registry.get(plugin, **options), muscle.params, shifted,
                         Stimulation(STIM_ON_S, t_end + 1.0), t_end)


def fit_window(protocol: LengthProtocol, force: np.ndarray) -> np.ndarray:
    """Digitised samples from the start of the ramp on."""
    return force[:, 0] >= protocol.corner_times_s[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_dir", type=Path, help="folder with the Herzog & Leonard 1997 CSVs")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    ap.add_argument("--figure-dir", type=Path, default=None)
    args = ap.parse_args()
    curves = load(args.data_dir)
    base = InSituMuscle.from_json()
    t_end = max(float(f[-1, 0]) for _, f in curves.values())

    def residuals(x: np.ndarray) -> np.ndarray:
        muscle = base.with_fmax(x[0])
        opts = dict(zip(FD_KEYS, x[1:]))
        res = []
        for name in SHORTENING + STRETCH:
            protocol, force = curves[name]
            plugin = "hill_fd" if name in SHORTENING else "hill_fd_fe"
            r = simulate(plugin, muscle, protocol, t_end, **opts)
            w = fit_window(protocol, force)
            res.append(np.interp(force[w, 0], r.time_s, r.force_N) - force[w, 1])
        return np.concatenate(res)

    t0 = time.perf_counter()
    x0 = np.array([45.0, 0.5, 0.5, 0.3])
    fit = least_squares(residuals, x0, bounds=([10.0, 0.0, 0.0, 0.02], [100.0, 20.0, 50.0, 5.0]),
                        x_scale=[10.0, 0.2, 0.2, 0.2], diff_step=1e-3)
    wall = time.perf_counter() - t0
    fmax, constants = float(fit.x[0]), dict(zip(FD_KEYS, map(float, fit.x[1:])))
    muscle = base.with_fmax(fmax)

    report: dict[str, dict[str, float]] = {}
    series = {}
    for plugin, names in (("hill", SHORTENING + STRETCH), ("hill_fd", SHORTENING + STRETCH),
                          ("hill_fd_fe", SHORTENING + STRETCH)):
        opts = constants if plugin != "hill" else {}
        for name in names:
            protocol, force = curves[name]
            r = simulate(plugin, muscle, protocol, t_end, **opts)
            series[(plugin, name)] = r
            w = fit_window(protocol, force)
            sim = np.interp(force[:, 0], r.time_s, r.force_N)
            final = float(np.interp(4.15, r.time_s, r.force_N))
            report.setdefault(plugin, {})[name] = {
                "rmse_from_ramp_N": rmse(sim[w], force[w, 1]),
                "final_force_sim_N": final,
                "final_force_measured_N": float(np.interp(4.15, force[:, 0], force[:, 1])),
            }
    result = {
        "_source": "Herzog W, Leonard TR (1997) J Biomech 30:865-872, Fig. 1A (cat soleus), "
        "digitised in mjhmilla/Millard2023VexatMuscle; fitted by "
        "studies/calibrate_force_depression.py (least squares over all ten curves from the "
        "start of the ramp: shortening with hill_fd, stretch with hill_fd_fe).",
        "constants": constants,
        "fitted_fmax_N": fmax,
        "geometry": "data/cat_soleus.json (l_opt 36 mm, tendon slack 74 mm, 0 mm = l_opt)",
        "fit_rmse_N": float(np.sqrt(np.mean(fit.fun**2))),
        "fit_wall_time_s": wall,
        "per_curve": report,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fd_calibration.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: result[k] for k in ("constants", "fitted_fmax_N", "fit_rmse_N")},
                     indent=2))
    for plugin, rows in report.items():
        for name, row in rows.items():
            print(f"{plugin:11s} {name}: rmse {row['rmse_from_ramp_N']:.2f} N, final "
                  f"{row['final_force_sim_N']:.2f} (measured {row['final_force_measured_N']:.2f})")
    if args.figure_dir:
        plot(curves, series, args.figure_dir / "fd_calibration.png")


def plot(curves: dict, series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, names, plugin in ((axes[0], SHORTENING, "hill_fd"), (axes[1], STRETCH, "hill_fd_fe")):
        for k, name in enumerate(names):
            _, force = curves[name]
            ax.plot(force[:, 0], force[:, 1], "o", ms=3, color=f"C{k}", alpha=0.6)
            r = series[(plugin, name)]
            ax.plot(r.time_s, r.force_N, color=f"C{k}", label=name)
        ax.set_title(f"{plugin}: Herzog & Leonard 1997 (dots)")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("force (N)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
