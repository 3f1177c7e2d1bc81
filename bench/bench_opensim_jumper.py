"""Whole body side by side: OpenSim 4.6's DynamicJumperModel replaying the Sky High tutorial's
optimal jump vs histmuscle's jumper (per plugin), real-time factors measured in one run.

    OPENBLAS_NUM_THREADS=1 python bench/bench_opensim_jumper.py \\
        --opensim-jumper ../shared/opensim-models/DynamicJumperModel.osim \\
        --controls ../shared/opensim-models/sky_high/OptimalJump_DefaultControls.xml \\
        --states ../shared/opensim-models/sky_high/OptimalJump_IntialStates.sto

Without the three files only histmuscle's rows are printed (by default they are looked for in
``../shared/opensim-models/`` beside the repository). OpenSim runs in a subprocess
(the ControlSet replayed through a PrescribedController of piecewise-linear functions;
integrator accuracy 1e-4). histmuscle simulates its default jump up to the apex.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from histmuscle.simulate.jumper import simulate_jump

_SCRIPT = r"""
import json, sys, time
import xml.etree.ElementTree as ET
import opensim as osim
osim.Logger.setLevelString("error")
model_path, controls_path, states_path = sys.argv[1:4]
t_end = float(sys.argv[4])
model = osim.Model(model_path)
ctrl = osim.PrescribedController()
names = {model.getActuators().get(i).getName() for i in range(model.getActuators().getSize())}
for cl in ET.parse(controls_path).getroot().iter("ControlLinear"):
    name = cl.get("name").replace(".excitation", "")
    if name not in names:
        continue
    f = osim.PiecewiseLinearFunction()
    for node in cl.find("x_nodes").iter("ControlLinearNode"):
        f.addPoint(float(node.find("t").text), float(node.find("value").text))
    ctrl.addActuator(model.getActuators().get(name))
    ctrl.prescribeControlForActuator(name, f)
model.addController(ctrl)
state = model.initSystem()
init = osim.TimeSeriesTable(states_path)
labels = list(init.getColumnLabels())
row = init.getRowAtIndex(0)
coords = model.getCoordinateSet()
for i, lab in enumerate(labels):
    short = lab.split("/")[-2] if lab.startswith("/") else lab
    if coords.contains(short) and (lab.endswith("/value") or "/" not in lab):
        coords.get(short).setValue(state, row[i], False)
model.assemble(state)
model.equilibrateMuscles(state)
manager = osim.Manager(model)
manager.setIntegratorAccuracy(1e-4)
state.setTime(0.0)
manager.initialize(state)
t0 = time.perf_counter()
manager.integrate(t_end)
print(json.dumps({"wall_time_s": time.perf_counter() - t0, "simulated_s": t_end,
                  "n_muscles": model.getMuscles().getSize(),
                  "n_coordinates": model.getNumCoordinates()}))
"""


def _exists(path: Path) -> Path | None:
    return path if path.is_file() else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shared = Path(__file__).resolve().parents[2] / "shared" / "opensim-models"
    ap.add_argument(
        "--opensim-jumper", type=Path, default=_exists(shared / "DynamicJumperModel.osim")
    )
    ap.add_argument(
        "--controls",
        type=Path,
        default=_exists(shared / "sky_high" / "OptimalJump_DefaultControls.xml"),
    )
    ap.add_argument(
        "--states", type=Path, default=_exists(shared / "sky_high" / "OptimalJump_IntialStates.sto")
    )
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--plugins", default="hill,hill_fd_fe")
    args = ap.parse_args()
    rows = []
    if args.opensim_jumper and args.controls and args.states:
        for p in (args.opensim_jumper, args.controls, args.states):
            if not p.is_file():
                raise SystemExit(f"not found: {p}")
        proc = subprocess.run(
            [
                sys.executable,
                "-c",
                _SCRIPT,
                str(args.opensim_jumper),
                str(args.controls),
                str(args.states),
                str(args.duration),
            ],
            capture_output=True,
            text=True,
            timeout=1800,
        )
        if proc.returncode != 0:
            raise SystemExit(f"OpenSim failed: {proc.stderr[-800:]}")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(
            (
                f"OpenSim DynamicJumper ({r['n_muscles']} Thelen muscles, "
                f"{r['n_coordinates']} coords)",
                r["simulated_s"],
                r["wall_time_s"],
            )
        )
    for plugin in args.plugins.split(","):
        t0 = time.perf_counter()
        traj = simulate_jump(plugin, None, args.duration)
        wall = time.perf_counter() - t0
        rows.append((f"histmuscle jumper, {plugin} (to apex)", float(traj.time_s[-1]), wall))
    base = rows[0][2] / rows[0][1]
    print(
        f"{'simulation':58s} {'simulated_s':>11s} {'wall_s':>8s} {'x_realtime':>10s} "
        f"{'speed_vs_first':>14s}"
    )
    for name, sim, wall in rows:
        print(f"{name:58s} {sim:11.3f} {wall:8.2f} {sim / wall:10.3f} {base / (wall / sim):14.2f}")


if __name__ == "__main__":
    main()
