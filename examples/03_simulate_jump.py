"""Forward simulation of the jumper: the default countermovement jump and its summary.

    python examples/03_simulate_jump.py [OUT_DIR]

The planar 13-DOF jumper starts standing in equilibrium and is driven by the shipped
excitation pattern (``data/default_excitations.json``: Hann bursts per muscle group); the
simulation stops at the apex. The same jump is run with ``hill`` and ``hill_fd_fe``. Each run
folder (``OUT_DIR/hill``, ``OUT_DIR/hill_fd_fe``) holds what ``histmuscle simulate`` writes:
``summary.json``, ``kinematics.csv/.mot``, ``grf.csv/.mot``, ``muscles.csv/.sto`` and plots.
OUT_DIR defaults to a temporary folder.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from histmuscle.simulate.jumper import simulate_to_dir

KEYS = (
    ("status", "{}"),
    ("jump_height_m", "{:.3f}"),  # take-off velocity^2 / 2g, as a force plate measures it
    ("com_apex_rise_m", "{:.3f}"),  # apex COM height above standing
    ("takeoff_com_velocity_m_per_s", "{:.2f}"),
    ("peak_vertical_grf_bw", "{:.2f}"),
    ("com_lowering_m", "{:.3f}"),  # countermovement depth of the COM below standing
    ("peak_fe_N", "{:.0f}"),
    ("peak_fd_N", "{:.0f}"),
    ("engine", "{}"),
)


def main(out_dir: Path) -> None:
    summaries = {}
    for plugin in ("hill", "hill_fd_fe"):
        summaries[plugin] = simulate_to_dir(plugin, None, 1.5, str(out_dir / plugin))
    print(f"{'quantity':30s} {'hill':>10s} {'hill_fd_fe':>10s}")
    for key, fmt in KEYS:
        cells = []
        for s in summaries.values():
            v = s.get(key)
            cells.append("-" if v is None else fmt.format(v))
        print(f"{key:30s} {cells[0]:>10s} {cells[1]:>10s}")
    print(f"results in {out_dir}: hill/, hill_fd_fe/")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="jump_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
