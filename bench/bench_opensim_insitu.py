"""Side by side: one in situ stretch in OpenSim 4.6 (DeGrooteFregly2016Muscle) and in
histmuscle (``hill``, and the history plugins), same parameters, same prescribed length.

    OPENBLAS_NUM_THREADS=1 python bench/bench_opensim_insitu.py [--repeats 3]

Prints wall time (best of N, integration only), the force RMSE against OpenSim (% Fmax) and
the wall-time ratio to OpenSim, measured in this run. OpenSim runs in its own process.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from histmuscle.muscles import registry
from histmuscle.muscles.params import MuscleParams
from histmuscle.peers.opensim_ergometer import run_opensim_ergometer
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation, run_ergometer

FMAX = 28.6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    p = MuscleParams(("cat_soleus",), FMAX, 0.036, 0.074, 0.0, 3.3)
    t_end = 9.0
    t = np.unique(
        np.round(
            np.concatenate([np.arange(0.0, t_end + 1e-9, 0.05), np.linspace(2.4, 3.4, 101)]), 9
        )
    )
    s = np.clip((t - 2.4) / 1.0, 0.0, 1.0)
    length = 0.110 + 9e-3 * (10 * s**3 - 15 * s**4 + 6 * s**5)  # 9 mm at ~9 mm/s
    out_t = np.arange(0.0, t_end + 1e-9, 0.01)
    peer = min(
        (run_opensim_ergometer(p, t, length, out_t) for _ in range(args.repeats)),
        key=lambda r: r["wall_time_s"],
    )
    rows = [("opensim DeGroote", peer["wall_time_s"], 0.0)]
    for plugin in ("hill", "hill_fd", "hill_fd_fe"):
        best, force = np.inf, None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            r = run_ergometer(
                registry.get(plugin),
                p,
                LengthProtocol(t, length),
                Stimulation(-1.0, 1e3, 1.0, 1.0),
                t_end,
            )
            best, force = min(best, time.perf_counter() - t0), r.force_N
        rmse = float(np.sqrt(np.mean((force - peer["force_N"]) ** 2)))
        rows.append((f"histmuscle {plugin}", best, 100 * rmse / FMAX))
    print(f"in situ stretch, {t_end} s simulated, full excitation, best of {args.repeats}")
    print(
        f"{'implementation':24s} {'wall_s':>8s} {'x_realtime':>10s} {'rmse_%Fmax':>10s} "
        f"{'ratio_to_opensim':>16s}"
    )
    for name, wall, err in rows:
        print(
            f"{name:24s} {wall:8.3f} {t_end / wall:10.1f} {err:10.4f} "
            f"{wall / peer['wall_time_s']:16.2f}"
        )
    print("(rmse of the history plugins is their history effect, not an error)")


if __name__ == "__main__":
    main()
