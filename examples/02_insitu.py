"""In situ stretch: one Herzog & Leonard (2002) trial with and without history effects.

    python examples/02_insitu.py [OUT_DIR]

The cat soleus (``data/cat_soleus_fitted.json``) is fully stimulated from 1 s to 8.3 s while
the muscle is stretched by 9 mm at 9 mm/s, ending at +9 mm; an isometric trial at +9 mm is
the reference. ``hill`` returns to the isometric force after the stretch; ``hill_fd_fe`` keeps
a residual force enhancement, as the muscle does (published: 4.16 N). Writes
``insitu_stretch.csv`` and ``insitu_stretch.png`` into OUT_DIR (default: a temporary folder).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from histmuscle.experiments import insitu  # noqa: E402
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation  # noqa: E402

STIM_ON_S, RAMP_END_S, STIM_OFF_S = 1.0, 3.38, 8.3
STRETCH_M, SPEED_M_PER_S = 9e-3, 9e-3


def main(out_dir: Path) -> None:
    muscle = insitu.InSituMuscle.from_json()
    stim = Stimulation(STIM_ON_S, STIM_OFF_S)
    # Length change from the experiments' 0 mm: the isometric reference, and the ramp.
    iso = LengthProtocol(np.array([0.0]), np.array([STRETCH_M]))
    start = RAMP_END_S - STRETCH_M / SPEED_M_PER_S
    ramp = LengthProtocol(np.array([start, RAMP_END_S]), np.array([0.0, STRETCH_M]))

    fig, ax = plt.subplots(figsize=(7, 4))
    rows = []
    for plugin in ("hill", "hill_fd_fe"):
        ref = insitu.simulate_trial(plugin, muscle, iso, stim, STIM_OFF_S + 0.5)
        run = insitu.simulate_trial(plugin, muscle, ramp, stim, STIM_OFF_S + 0.5)
        f_ref = insitu.steady_force(ref.time_s, ref.force_N, STIM_OFF_S)
        f_run = insitu.steady_force(run.time_s, run.force_N, STIM_OFF_S)
        rows.append((plugin, f_ref, f_run - f_ref, float(np.max(run.fe_N))))
        ax.plot(run.time_s, run.force_N, label=f"{plugin}: 9 mm stretch")
        ax.plot(ref.time_s, ref.force_N, "--", label=f"{plugin}: isometric +9 mm")
        run.to_csv(out_dir / f"insitu_stretch_{plugin}.csv")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("MTU force (N)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "insitu_stretch.png", dpi=120)

    with open(out_dir / "insitu_stretch.csv", "w") as fh:
        fh.write("plugin,isometric_N,steady_fe_N,peak_fe_N\n")
        for r in rows:
            fh.write(f"{r[0]},{r[1]:.3f},{r[2]:.3f},{r[3]:.3f}\n")
    print("plugin      isometric (N)  steady FE (N)  peak FE (N)")
    for r in rows:
        print(f"{r[0]:11s} {r[1]:13.2f}  {r[2]:13.2f}  {r[3]:11.2f}")
    print(f"published steady FE: 4.16 N; results in {out_dir}")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="insitu_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
