"""Benchmark of the whole-body jumper (not a test): wall time per plugin, accuracy, profile.

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_jumper.py [--duration 1.0] [--profile]``.
Prints, for the default jump on one core: integration wall time per plugin, real-time factor,
RHS and Jacobian evaluations, discrete events (and crossings skipped because their update
changed nothing), the hill_fd_fe / hill ratio, and the largest COM deviation from a reference
run of the same jump at ``--ref-rtol`` (default 1e-8, atol 10x smaller; same plugin, cold
restarts at events). ``--apex`` stops at the apex like :func:`simulate_jump`; ``--no-ref``
skips the reference runs.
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


def run(plugin: str, duration: float, rtol: float, atol: float, method: str = "BDF",
        apex: bool = False, fast_events: bool = True):
    """One simulation of the default jump; returns the Trajectory."""
    posture = standing_posture()
    j = Jumper(plugin, ExcitationPattern.from_json(DEFAULT_EXCITATIONS))
    y0, d0 = j.initial_state(posture.q)
    return simulate(j, y0, d0, duration, output_dt_s=0.002, method=method, rtol=rtol,
                    atol=atol, stop_at_apex=apex, standing_com_y_m=posture.com_y_m,
                    fast_events=fast_events)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--atol", type=float, default=1e-6)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--plugins", default="hill,hill_fd,hill_fd_fe")
    ap.add_argument("--ref-rtol", type=float, default=1e-8)
    ap.add_argument("--no-ref", action="store_true")
    ap.add_argument("--apex", action="store_true", help="stop at the apex (simulate_jump)")
    args = ap.parse_args()
    standing_posture()  # solve (and cache) the posture outside the timings
    rows = []
    for plugin in args.plugins.split(","):
        tr = run(plugin, args.duration, args.rtol, args.atol, apex=args.apex)
        simulated = float(tr.time_s[-1])
        dev, ref_wall = float("nan"), float("nan")
        if not args.no_ref:
            ref = run(plugin, args.duration, args.ref_rtol, 0.1 * args.ref_rtol,
                      apex=args.apex, fast_events=False)
            n = min(len(tr.time_s), len(ref.time_s))
            dev = float(np.max(np.linalg.norm(tr.com_m[:n] - ref.com_m[:n], axis=1)))
            ref_wall = ref.wall_time_s
        rows.append((plugin, tr.wall_time_s, simulated / tr.wall_time_s, tr.n_rhs,
                     tr.n_jac, tr.n_steps, tr.n_discrete_events,
                     getattr(tr, "n_null_events", 0), dev, ref_wall, simulated))
        print(rows[-1], flush=True)
    print(f"default jump, {args.duration} s{' (to the apex)' if args.apex else ''}, BDF rtol "
          f"{args.rtol} atol {args.atol}, one core; reference rtol {args.ref_rtol}")
    print(f"{'plugin':<11} {'sim s':>6} {'wall s':>7} {'x real':>7} {'RHS':>6} {'Jac':>5} "
          f"{'steps':>6} {'events':>6} {'null':>5} {'COM dev mm':>10} {'ref wall s':>10}")
    for r in rows:
        print(f"{r[0]:<11} {r[10]:6.3f} {r[1]:7.2f} {r[2]:7.2f} {r[3]:6d} {r[4]:5d} {r[5]:6d} "
              f"{r[6]:6d} {r[7]:5d} {r[8] * 1e3:10.3f} {r[9]:10.1f}")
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
