"""Direct collocation: a small predictive countermovement jump solved by IPOPT.

    python examples/04_collocation_small.py [OUT_DIR]

The jump that maximises the flight height (take-off velocity^2 / 2g) with ``hill``, on a
coarse mesh of 20 nodes and the first-order scheme, so that it solves in seconds. The optimum
is replayed in the forward simulator; on a mesh this coarse the replay misses the
collocation's motion (``resim_hip_height_rmse_m``, and a warning): the production meshes are
50-100 nodes of ``radau2`` (``histmuscle collocate --nodes 100``). Writes the collocation's
folder (``summary.json``, ``solution.npz``, the run files, ``replay/``) into OUT_DIR
(default: a temporary folder).
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

from histmuscle.collocation.run import CollocationOptions, collocate_to_dir


def main(out_dir: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the coarse mesh's replay warning
        s = collocate_to_dir(
            "hill", 20, out_dir, CollocationOptions(scheme="first_order", presolve=False)
        )
    print(f"IPOPT: {s['status']} after {s['iterations']} iterations, {s['solve_time_s']:.1f} s")
    for stage in s.get("continuation", []):
        print(f"  stage beta={stage['beta']:g}: {stage['status']}, {stage['iterations']} it")
    print(f"jump height (collocation) {s['jump_height_m']:.3f} m")
    print(f"replay hip-height RMSE {s['resim_hip_height_rmse_m']:.3f} m (coarse mesh)")
    print(f"results in {out_dir}")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="colloc_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
