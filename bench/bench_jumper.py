"""Benchmark of the whole-body jumper (not a test): wall time per plugin, accuracy, profile.

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_jumper.py [--duration 1.0] [--profile]``.
Prints, for the default jump on one core: integration wall time per plugin, real-time factor,
RHS and Jacobian evaluations, the hill_fd_fe / hill ratio, and the largest COM deviation from
a reference run of the same jump at rtol 1e-9 (same plugin).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from histmuscle.model.excitations import ExcitationPattern  # noqa: E402
from histmuscle.model.posture import standing_posture  # noqa: E402
from histmuscle.simulate.jumper import DEFAULT_EXCITATIONS, Jumper, simulate  # noqa: E402


def run(plugin: str, duration: float, rtol: float, atol: float, method: str = "BDF"):
    """One simulation of the default jump; returns the Trajectory."""
    posture = standing_posture()
    j = Jumper(plugin, ExcitationPattern.from_json(DEFAULT_EXCITATIONS))
    y0, d0 = j.initial_state(posture.q)
    return simulate(j, y0, d0, duration, output_dt_s=0.002, method=method, rtol=rtol,
                    atol=atol, stop_at_apex=False, standing_com_y_m=posture.com_y_m)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--atol", type=float, default=1e-6)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--plugins", default="hill,hill_fd,hill_fd_fe")
    args = ap.parse_args()
    standing_posture()  # solve (and cache) the posture outside the timings
    rows = []
    for plugin in args.plugins.split(","):
        tr = run(plugin, args.duration, args.rtol, args.atol)
        ref = run(plugin, args.duration, 1e-9, 1e-10)
        n = min(len(tr.time_s), len(ref.time_s))
        dev = float(np.max(np.linalg.norm(tr.com_m[:n] - ref.com_m[:n], axis=1)))
        rows.append((plugin, tr.wall_time_s, args.duration / tr.wall_time_s, tr.n_rhs,
                     tr.n_jac, tr.n_steps, tr.n_discrete_events, dev, ref.wall_time_s))
    print(f"default jump, {args.duration} s, BDF rtol {args.rtol} atol {args.atol}, one core")
    print(f"{'plugin':<11} {'wall s':>7} {'x real':>7} {'RHS':>6} {'Jac':>5} {'steps':>6} "
          f"{'events':>6} {'COM dev mm':>10} {'ref wall s':>10}")
    for r in rows:
        print(f"{r[0]:<11} {r[1]:7.2f} {r[2]:7.2f} {r[3]:6d} {r[4]:5d} {r[5]:6d} {r[6]:6d} "
              f"{r[7] * 1e3:10.3f} {r[8]:10.1f}")
    walls = {r[0]: r[1] for r in rows}
    if "hill" in walls and "hill_fd_fe" in walls:
        print(f"hill_fd_fe / hill wall-time ratio: {walls['hill_fd_fe'] / walls['hill']:.2f}")
    if args.profile:
        for plugin in ("hill", "hill_fd_fe"):
            pr = cProfile.Profile()
            t0 = time.perf_counter()
            pr.enable()
            run(plugin, args.duration, args.rtol, args.atol)
            pr.disable()
            print(f"\n--- cProfile {plugin} ({time.perf_counter() - t0:.2f} s with profiling)")
            pstats.Stats(pr).sort_stats("tottime").print_stats(18)


if __name__ == "__main__":
    main()
