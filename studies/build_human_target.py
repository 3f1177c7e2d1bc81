"""The embedded tracking target ``data/human_cmj_target.csv`` from a measured CMJ.

    python studies/build_human_target.py ../shared/data/human_cmj/cmj_vertical_grf.csv [--out data]

Reads the force record (time, vertical force), takes the body weight from its first 0.3 s,
finds movement onset and take-off, integrates the COM motion from rest
(:class:`histmuscle.io.force_plate.GrfTarget`), and writes 200 evenly spaced samples from
0.2 s before onset to take-off: GRF in body weights, COM height above standing (m) and COM
velocity (m/s), with the source in the file's header.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from histmuscle.io.force_plate import EMBEDDED_TARGET, GrfTarget

CITATION = """\
Derived from one measured countermovement jump (vertical GRF, 1000 Hz): the test data of
Gidiel-Machado, Silveira, Saccol & Lanferdini (2025), "Automated script for calculating
biomechanical metrics across all phases of vertical jumps", repository
gidiel-machado/Vertical-Jumps-Fz-Automated-Analysis, file Fz-Jumps (test)/Single-CMJ-Fz.txt
(MIT licence). Body weight from the first 0.3 s; time 0 at movement onset (the force leaves
body weight by > 5 % for 50 ms); COM motion by integrating (F - W)/m twice from rest;
written by studies/build_human_target.py."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("force_record", type=Path, help="CSV (time_s, fz_N) or OpenSim GRF .mot")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    args = ap.parse_args()
    target = GrfTarget.from_force_record(args.force_record)
    args.out.mkdir(parents=True, exist_ok=True)
    target.to_csv(args.out / EMBEDDED_TARGET, citation=CITATION)
    print(
        f"{args.out / EMBEDDED_TARGET}: body mass {target.body_mass_kg:.1f} kg, take-off "
        f"{target.takeoff_s:.3f} s after onset at {target.takeoff_velocity_m_per_s:.3f} m/s "
        f"(flight height {target.flight_height_m:.3f} m), COM lowering "
        f"{target.com_lowering_m:.3f} m"
    )


if __name__ == "__main__":
    main()
