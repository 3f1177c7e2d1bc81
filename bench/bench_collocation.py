"""Benchmark of the direct collocation of the jump (not a test): build and solve times.

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_collocation.py [--plugins hill,hill_fd_fe_smooth]
[--nodes 50,100] [--max-iter 3000] [--out DIR] [--no-replay] [--warm-start DIR] [--refine]
[--scheme radau2] [--legs one,both] [--jit] [--hessian-shift 0.01]``.

``--warm-start DIR``: every plugin's coarsest mesh starts from DIR (e.g. a shooting run,
``histmuscle collocate --warm-start``); ``--refine``: each finer mesh starts from the
previous mesh's solution (interpolated), and the ``total s`` column adds the coarser solves.
``total s`` is the whole wall time of each run (model, the first-order pre-solve of a Radau
scheme -- also shown as ``1st-ord s`` --, NLP builds, solves, replay, files).

For each plugin and node count, :func:`histmuscle.collocation.run.collocate_to_dir` solves the
predictive countermovement jump (warm start, continuation, IPOPT with MUMPS and the exact
Hessian) and the table gives: build time (symbolic model + NLP + IPOPT solver set-up, s),
IPOPT iterations and solve time (summed over the continuation stages), IPOPT's status, the
jump height and, unless ``--no-replay``, the hip-height RMSE of the optimal excitations
replayed in the forward simulator. ``--legs``: ``one`` solves for the base and one leg
(:class:`~histmuscle.collocation.symmetric.SymmetricCollocationModel`, the default of
``collocate``), ``both`` for both legs' variables; with both, the last table gives the ratio
of the two runs' times. ``--jit``: the point derivatives compiled to C (the first run of a
model compiles them, ~1 min, inside its build time; later runs load them). One process, one
core (BLAS one thread). Each run's files go to ``OUT/<plugin>_<nodes>_<legs>/`` (default: a
temporary folder).
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def run_one(
    plugin: str,
    nodes: int,
    out: Path,
    max_iter: int,
    replay: bool,
    max_wall_s: float,
    warm_start: Path | None = None,
    scheme: str | None = None,
    legs: str = "one",
    jit: bool = False,
    hessian_shift: float | None = None,
) -> dict:
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir

    return collocate_to_dir(
        plugin,
        nodes,
        out / f"{plugin}_{nodes}_{legs}",
        CollocationOptions(
            max_iter=max_iter,
            replay_solution=replay,
            warm_start_dir=warm_start,
            ipopt_options={"max_wall_time": float(max_wall_s)},
            symmetric=legs == "one",
            jit=jit,
            hessian_shift=hessian_shift,
            **{"scheme": scheme} if scheme else {},
        ),
    )


def _fmt(x: object, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plugins", default="hill,hill_fd_fe_smooth")
    ap.add_argument("--nodes", default="50,100")
    ap.add_argument("--max-iter", type=int, default=3000, help="per continuation stage")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument(
        "--max-wall-s",
        type=float,
        default=600.0,
        help="IPOPT wall-time limit per continuation stage (the targets are "
        "5 min for hill and 10 min for the smooth plugin at 100 nodes)",
    )
    ap.add_argument(
        "--warm-start",
        type=Path,
        default=None,
        help="start every plugin's coarsest mesh from this run folder",
    )
    ap.add_argument(
        "--scheme",
        default=None,
        help="collocation scheme (radau2, radau3, backward_euler, ...; default: "
        "the library's, radau2)",
    )
    ap.add_argument(
        "--refine",
        action="store_true",
        help="start each finer mesh from the previous mesh's solution",
    )
    ap.add_argument(
        "--legs", default="one", help="one (base + one leg, the default model), both, or one,both"
    )
    ap.add_argument("--jit", action="store_true", help="compiled point derivatives")
    ap.add_argument(
        "--hessian-shift",
        type=float,
        default=None,
        help="added to the exact Hessian's diagonal (default: the library's, "
        "0.01 for plugins with history states, 0 for hill)",
    )
    args = ap.parse_args(argv)
    legs_list = args.legs.split(",")
    if any(x not in ("one", "both") for x in legs_list):
        ap.error(f"--legs: one, both or one,both, not {args.legs!r}")
    out = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="bench_colloc_"))
    rows = []
    for plugin in args.plugins.split(","):
        for legs in legs_list:
            start, total = args.warm_start, 0.0
            for n in sorted(int(z) for z in args.nodes.split(",")):
                s = run_one(
                    plugin,
                    n,
                    out,
                    args.max_iter,
                    not args.no_replay,
                    args.max_wall_s,
                    start,
                    args.scheme,
                    legs,
                    args.jit,
                    args.hessian_shift,
                )
                build = (s.get("model_build_time_s") or 0.0) + (s.get("nlp_build_time_s") or 0.0)
                total = (total if args.refine else 0.0) + s["total_wall_time_s"]
                pre = s.get("first_order") or {}
                rows.append(
                    (
                        plugin,
                        n,
                        s.get("points", n),
                        pre.get("total_wall_time_s"),
                        build,
                        s["iterations"],
                        s["solve_time_s"],
                        total,
                        s["status"],
                        s["jump_height_m"],
                        s.get("resim_hip_height_rmse_m"),
                        legs,
                        s.get("nlp_variables"),
                        pre.get("iterations"),
                    )
                )
                print(rows[-1], flush=True)
                if args.refine:
                    start = out / f"{plugin}_{n}_{legs}"
    print(
        f"predictive CMJ by direct collocation (exact structured derivatives"
        f"{', compiled' if args.jit else ''}, MUMPS), one core; files: {out}"
    )
    print(
        f"{'plugin':<18} {'legs':>4} {'nodes':>5} {'points':>6} {'vars':>6} "
        f"{'1st-ord s':>9} {'1st it':>6} {'build s':>8} {'iter':>5} {'solve s':>8} "
        f"{'total s':>8} {'status':<28} {'jump m':>7} {'resim cm':>8}"
    )
    for r in rows:
        print(
            f"{r[0]:<18} {r[11]:>4} {r[1]:5d} {r[2]:6d} {_fmt(r[12], '6d')} "
            f"{_fmt(r[3], '9.1f')} {_fmt(r[13], '6d')} {r[4]:8.1f} {r[5]:5d} "
            f"{r[6]:8.1f} {r[7]:8.1f} {r[8]:<28} {_fmt(r[9], '7.3f')} "
            f"{_fmt(None if r[10] is None else 100 * r[10], '8.2f')}"
        )
    one = {(r[0], r[1]): r for r in rows if r[11] == "one"}
    pairs = [(one[(r[0], r[1])], r) for r in rows if r[11] == "both" and (r[0], r[1]) in one]
    if pairs:
        print("both legs / one leg (same problem, same start):")
        print(f"{'plugin':<18} {'nodes':>5} {'vars':>6} {'total s':>8} {'solve s/iter':>12}")
        for a, b in pairs:
            per = (b[6] / max(b[5], 1)) / max(a[6] / max(a[5], 1), 1e-12)
            print(f"{a[0]:<18} {a[1]:5d} {b[12] / a[12]:6.2f} {b[7] / a[7]:8.2f} {per:12.2f}")


if __name__ == "__main__":
    main()
