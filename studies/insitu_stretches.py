"""Paper section "Single muscle in situ simulations", Fig. 2: the nine active stretches.

    python studies/insitu_stretches.py [--traces ../shared/data/herzog_leonard_2002] [--out DIR]

Without --traces: the stretches as protocols vs the published steady-state values. With it:
each trial driven by its measured length, RMSE per plugin/trial/window (Fmax scaled to each
speed's reference trial, as ``histmuscle insitu --scale-to-reference``), a Fig. 2 panel per
speed, and the mean RMSE next to the paper's (0.72 N history model, 4.41 N Hill).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from histmuscle.experiments import insitu
from histmuscle.resources import data_file

PAPER_MEAN_RMSE_N = {"hill_fd_fe": 0.72, "hill": 4.41}  # McGowan et al. 2013, Results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--traces", type=Path)
    ap.add_argument("--out", type=Path, default=Path("out/studies/insitu"))
    ap.add_argument("--plugins", default="hill,hill_fd,hill_fd_fe")
    args = ap.parse_args()
    plugins = tuple(args.plugins.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    rows = insitu.run_protocols(plugins)
    insitu.write_csv(
        args.out / "insitu_protocols.csv",
        rows,
        ("plugin", "speed_mm_per_s", "stretch_mm", "quantity", "simulated_N", "published_N"),
    )
    insitu.plot_protocols(rows, args.out / "insitu_protocols.png")
    if args.traces is None:
        print(f"wrote {args.out}/insitu_protocols.csv (no --traces: protocols only)")
        return
    results = insitu.run_manifest(
        data_file("herzog_leonard_2002_manifest.csv"), args.traces, plugins, scale_to_reference=True
    )
    table = insitu.write_rmse_table(results, args.out / "insitu_rmse.csv")
    insitu.plot_trials(results, args.out)
    means = insitu.mean_rmse(table)
    for r in means:
        r["paper_mean_rmse_N"] = PAPER_MEAN_RMSE_N.get(r["plugin"], float("nan"))
    insitu.write_csv(
        args.out / "insitu_rmse_mean.csv",
        means,
        ("plugin", "window", "mean_rmse_N", "paper_mean_rmse_N"),
    )
    for r in means:
        print(
            f"{r['plugin']:11s} {r['window']:13s} {r['mean_rmse_N']:.3f} N "
            f"(paper {r['paper_mean_rmse_N']:.2f} N)"
        )


if __name__ == "__main__":
    main()
