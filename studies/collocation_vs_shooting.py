"""Collocation vs shooting: the same jump solved two ways, side by side.

    OPENBLAS_NUM_THREADS=1 python studies/collocation_vs_shooting.py --shooting DIR \\
        [--collocation DIR | --muscle-model hill --nodes 50] [--out DIR]

``--shooting DIR``: a ``histmuscle jump`` or ``histmuscle simulate`` output folder
(``summary.json``, ``grf.csv``, ``muscles.csv``). ``--collocation DIR``: an existing
``histmuscle collocate`` output folder; without it the predictive collocation is solved here
(``--muscle-model``, ``--nodes``) into ``OUT/collocation``, warm-started from the shooting run
(its excitations, take-off time and standing posture).

Table (``OUT/collocation_vs_shooting.csv`` and a markdown print): jump height (m), peak
vertical GRF (body weights) and, for SOL, VAS and GMAX (the MTUs of the paper's Fig. 6:
``soleus_r``, ``vas_lat_r``, ``glut_max_r``), the peak FE and FD forces (N), for both
solutions, read from their own output files (so a folder from any version of either solver
can be compared).
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from histmuscle.io import run_dir as run_folder  # noqa: E402

MUSCLES = {"SOL": "soleus_r", "VAS": "vas_lat_r", "GMAX": "glut_max_r"}
G = 9.81


def outcomes(run_dir: str | Path) -> dict[str, float]:
    """Scalar outcomes of one output folder (either solver), up to take-off if known."""
    run = run_folder.read_run(run_dir, grf=("fy_N",), muscles=(), summary=())
    s, grf, mus = run.summary, run.grf, run.muscles
    mass = s.get("body_mass_kg")
    if mass is None:
        from histmuscle.model.body import load_body

        mass = float(sum(i.mass for i in load_body().model.inertias))
    out: dict[str, float] = {
        "jump_height_m": float(s["jump_height_m"])
        if s.get("jump_height_m") is not None
        else float("nan"),
        "peak_vertical_grf_bw": float(np.max(grf["fy_N"]) / (mass * G)),
        "takeoff_time_s": float(s.get("takeoff_time_s") or np.nan),
    }
    for key, name in MUSCLES.items():
        for what in ("fe", "fd"):
            col = f"{name}_{what}_N"
            out[f"{key}_peak_{what}_N"] = float(np.max(mus[col])) if col in mus else float("nan")
    return out


def compare(shooting: str | Path, collocation: str | Path) -> list[dict]:
    """Rows (quantity, shooting, collocation, difference)."""
    a, b = outcomes(shooting), outcomes(collocation)
    return [
        {
            "quantity": k,
            "shooting": a[k],
            "collocation": b[k],
            "collocation_minus_shooting": b[k] - a[k],
        }
        for k in a
    ]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shooting", type=Path, required=True)
    ap.add_argument("--collocation", type=Path)
    ap.add_argument("--muscle-model", default="hill", choices=("hill", "hill_fd_fe_smooth"))
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("out/studies/collocation_vs_shooting"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    colloc = args.collocation
    if colloc is None:
        from histmuscle.collocation.run import CollocationOptions, collocate_to_dir

        colloc = args.out / "collocation"
        # the shooting run's excitations, take-off time and standing posture start it
        collocate_to_dir(
            args.muscle_model, args.nodes, colloc, CollocationOptions(warm_start_dir=args.shooting)
        )
    rows = compare(args.shooting, colloc)
    path = args.out / "collocation_vs_shooting.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cs = run_folder.read_summary(colloc)
    print(
        f"shooting: {args.shooting}   collocation: {colloc} ({cs.get('muscle_model')}, "
        f"{cs.get('nodes')} nodes, {cs.get('status')})\n"
    )
    print("| quantity | shooting | collocation | difference |")
    print("|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['quantity']} | {r['shooting']:.4g} | {r['collocation']:.4g} | "
            f"{r['collocation_minus_shooting']:+.4g} |"
        )
    print(f"\nwritten: {path}")


if __name__ == "__main__":
    main()
