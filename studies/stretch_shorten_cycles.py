"""Paper section "Single muscle in situ simulations", Fig. 3: stretch-shorten and
shorten-stretch cycles (Herzog & Leonard 2000; Lee et al. 2001), 4 mm/s, ending at l_opt.

    python studies/stretch_shorten_cycles.py [--out DIR]

Writes cycles.csv, cycles.png and a check of the paper's claim: effects cumulative in
shorten-stretch cycles, not in stretch-shorten cycles.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from histmuscle.experiments import insitu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/studies/cycles"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows, series = insitu.run_cycles()
    insitu.write_csv(
        args.out / "cycles.csv", rows, ("plugin", "cycle", "preceding_mm", "final_force_N")
    )
    insitu.plot_cycles(series, args.out / "cycles.png")
    for plugin in dict.fromkeys(r["plugin"] for r in rows):
        for cycle in ("stretch_shorten", "shorten_stretch"):
            f = np.array(
                [r["final_force_N"] for r in rows if r["plugin"] == plugin and r["cycle"] == cycle]
            )
            print(
                f"{plugin:11s} {cycle:16s} final force after 0/2/4 mm: "
                f"{' / '.join(f'{x:.2f}' for x in f)} N (spread {np.ptp(f) / f.mean():.1%})"
            )


if __name__ == "__main__":
    main()
