"""Benchmark: one in situ trial (9 mm stretch at 9 mm/s, 0-9.3 s) per muscle model.

    OPENBLAS_NUM_THREADS=1 python bench/bench_insitu.py [--repeats 5]

Prints wall time (best of N), right-hand-side evaluations, discrete events and the ratio of
each plugin's time to ``hill``'s, all measured in this run.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from histmuscle.experiments.insitu import InSituMuscle, simulate_trial
from histmuscle.muscles import registry
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    muscle = InSituMuscle.from_json()
    protocol = LengthProtocol(np.array([2.4, 3.4]), np.array([0.0, 9e-3]))
    stim = Stimulation(1.0, 8.3)
    rows = []
    for plugin in registry.available():
        best = np.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            r = simulate_trial(plugin, muscle, protocol, stim, 9.3)
            best = min(best, time.perf_counter() - t0)
        rows.append((plugin, best, r.n_rhs, r.n_events))
    base = dict((p, t) for p, t, _, _ in rows)["hill"]
    print(
        f"in situ trial, 9.3 s simulated; {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}, best of {args.repeats}"
    )
    print(
        f"{'plugin':20s} {'wall_s':>8s} {'x_realtime':>10s} {'rhs_evals':>9s} "
        f"{'events':>6s} {'ratio_to_hill':>13s}"
    )
    for plugin, t, n_rhs, n_ev in rows:
        print(f"{plugin:20s} {t:8.3f} {9.3 / t:10.1f} {n_rhs:9d} {n_ev:6d} {t / base:13.2f}")


if __name__ == "__main__":
    main()
