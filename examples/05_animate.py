"""Look at a jump: simulate it, then animate the run folder and export the model to OpenSim.

    python examples/05_animate.py [OUT_DIR]

Writes ``OUT_DIR/run/`` (a forward run of the default jump), ``OUT_DIR/jump.gif`` (a stick
figure with the ground reaction force vector), ``OUT_DIR/jump.html`` (the same animation as a
self-contained page a browser plays) and ``OUT_DIR/jumper.osim`` (an OpenSim model whose
coordinates are the columns of ``run/kinematics.mot``: open both in the OpenSim GUI).
The command-line equivalents are ``histmuscle simulate``, ``histmuscle animate RUN_DIR --out
FILE`` and ``histmuscle export-osim --out FILE``. OUT_DIR defaults to a temporary folder.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from histmuscle.model.osim_export import export_osim
from histmuscle.simulate.jumper import simulate_to_dir
from histmuscle.viz.animate import animate


def main(out_dir: Path) -> None:
    run = out_dir / "run"
    summary = simulate_to_dir("hill", None, 1.5, str(run))
    print(f"simulated: {summary['status']}, jump height {summary['jump_height_m']:.3f} m")
    gif = animate([run], out_dir / "jump.gif", labels=["hill"], fps=15)
    html = animate([run], out_dir / "jump.html", labels=["hill"])
    osim = export_osim(out_dir / "jumper.osim")
    print(f"results in {out_dir}: {run.name}/, {gif.name}, {html.name}, {osim.name}")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="animate_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
