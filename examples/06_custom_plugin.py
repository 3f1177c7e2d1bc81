"""Add a muscle model: a small plugin with one history state, registered and run by name.

    python examples/06_custom_plugin.py [OUT_DIR]

``hill_stretch_memory`` (a demonstration, not a published law) remembers recent active
stretch in one ODE state ``z`` (fibre lengths), dz/dt = max(v_fibre, 0) - z / tau, and adds
the force enhancement FE = k a z (normalised by Fmax) to the contractile force. The equations
use only the math namespace ``m``, so the same code would run on CasADi symbols. The plugin is
then run on the in situ ergometer beside ``hill``. Writes ``custom_plugin.csv`` into OUT_DIR
(default: a temporary folder).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from types import MappingProxyType

import numpy as np

from histmuscle import muscles
from histmuscle.experiments import insitu
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation


@muscles.register("hill_stretch_memory", description="Hill MTU + a decaying memory of stretch")
class HillStretchMemory(muscles.MuscleModel):
    """Hill MTU whose force is enhanced by a decaying memory of active stretch."""

    option_defaults = MappingProxyType({"fe_gain": 1.5, "memory_time_constant_s": 2.0})
    history_states = ("stretch_memory",)

    def history_forces(self, m, p, s, h, d):
        fe = self.options["fe_gain"] * s.activation * h["stretch_memory"]
        return fe, 0.0 * s.activation  # (FE, FD), both normalised by Fmax

    def history_rates(self, m, p, s, h, d):
        tau = self.options["memory_time_constant_s"]
        lengthening = m.fmax(s.fibre_velocity, 0.0)  # l_opt per s
        return {"stretch_memory": lengthening - h["stretch_memory"] / tau}


def main(out_dir: Path) -> None:
    print("registered:", muscles.available())
    muscle = insitu.InSituMuscle.from_json()
    stim = Stimulation(1.0, 8.3)
    ramp = LengthProtocol(np.array([2.38, 3.38]), np.array([0.0, 9e-3]))  # 9 mm at 9 mm/s
    lines = ["plugin,force_at_ramp_end_N,force_before_stim_off_N,peak_fe_N"]
    for plugin in ("hill", "hill_stretch_memory"):
        r = insitu.simulate_trial(plugin, muscle, ramp, stim, 8.8)
        at_end = float(np.interp(3.38, r.time_s, r.force_N))
        steady = insitu.steady_force(r.time_s, r.force_N, 8.3)
        lines.append(f"{plugin},{at_end:.3f},{steady:.3f},{float(np.max(r.fe_N)):.3f}")
        print(f"{plugin:20s} force at ramp end {at_end:6.2f} N, before stim off {steady:6.2f} N")
    (out_dir / "custom_plugin.csv").write_text("\n".join(lines) + "\n")
    print(f"results in {out_dir}: custom_plugin.csv")


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="plugin_"))
    out.mkdir(parents=True, exist_ok=True)
    main(out)
