"""Optimiser throughput: simulations per second for ``sa`` and ``cmaes`` with 1 and 2 workers.

    OPENBLAS_NUM_THREADS=1 python bench/bench_optimizers.py [--evals 16] [--duration 0.3]

Each evaluation is a jumper simulation (``hill``, the first ``--duration`` s of the default
jump with perturbed excitations); the ratio column is throughput relative to 1 worker.
"""

from __future__ import annotations

import argparse
import time

from histmuscle.model.excitations import ExcitationPattern
from histmuscle.optimize.executors import make_executor
from histmuscle.optimize.jump import BOUNDS, JumpProblem, encode
from histmuscle.optimize.optimizers import minimize
from histmuscle.resources import data_file


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evals", type=int, default=16)
    ap.add_argument("--duration", type=float, default=0.3)
    args = ap.parse_args()
    problem = JumpProblem("hill", duration_s=args.duration)
    pattern = ExcitationPattern.from_json(data_file("default_excitations.json"))
    x0 = encode({"hip_flexion_rad": 0.15, "knee_flexion_rad": 0.2}, pattern)
    problem(x0)  # warm the posture cache
    rows = []
    for method in ("cmaes", "sa"):
        base = None
        for workers in (1, 2):
            executor = make_executor(workers)
            t0 = time.perf_counter()
            r = minimize(
                problem,
                x0,
                *BOUNDS,
                method=method,
                budget=args.evals,
                seed=0,
                executor=executor,
                workers=workers,
                popsize=8,
                progress=None,
            )
            wall = time.perf_counter() - t0
            if executor is not None:
                executor.shutdown()
            rate = r.n_evaluations / wall
            base = base or rate
            rows.append((method, workers, r.n_evaluations, wall, rate, rate / base))
    print(f"jumper evaluations of {args.duration} s each")
    print(
        f"{'optimizer':10s} {'workers':>7s} {'evals':>6s} {'wall_s':>8s} {'evals_per_s':>11s} "
        f"{'ratio_to_1':>10s}"
    )
    for m, w, n, wall, rate, ratio in rows:
        print(f"{m:10s} {w:7d} {n:6d} {wall:8.1f} {rate:11.2f} {ratio:10.2f}")


if __name__ == "__main__":
    main()
