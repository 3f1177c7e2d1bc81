"""The in situ ergometer in OpenSim 4.6, for side-by-side checks of the ``hill`` plugin.

One ``DeGrooteFregly2016Muscle`` (explicit tendon compliance, activation dynamics ignored:
full excitation) between ground and a sled on a slider joint whose coordinate, the MTU
length, is prescribed. OpenSim runs in a subprocess (``python -c``): OpenSim 4.6 bundles its
own CasADi and cannot share a process with the CasADi that histmuscle uses.
"""

from __future__ import annotations

import json

import numpy as np

from histmuscle.muscles.params import MuscleParams
from histmuscle.peers.runner import opensim_available, run_python_json

__all__ = ["opensim_available", "run_opensim_ergometer"]

_SCRIPT = r"""
import json, sys, time
import numpy as np
import opensim as osim
osim.Logger.setLevelString("error")
cfg = json.loads(sys.stdin.read())
m = osim.Model()
g = m.getGround()
sled = osim.Body("sled", 1.0, osim.Vec3(0), osim.Inertia(1e-4))
m.addBody(sled)
joint = osim.SliderJoint("slider", g, osim.Vec3(0), osim.Vec3(0), sled, osim.Vec3(0),
                         osim.Vec3(0))
m.addJoint(joint)
mus = osim.DeGrooteFregly2016Muscle()
mus.setName("mtu")
mus.set_max_isometric_force(cfg["fmax_N"])
mus.set_optimal_fiber_length(cfg["l_opt_m"])
mus.set_tendon_slack_length(cfg["tendon_slack_m"])
mus.set_max_contraction_velocity(cfg["vmax_lopt_per_s"])
mus.set_pennation_angle_at_optimal(cfg["pennation_rad"])
mus.set_tendon_strain_at_one_norm_force(cfg["tendon_strain"])
mus.set_passive_fiber_strain_at_one_norm_force(cfg["passive_strain"])
mus.set_ignore_activation_dynamics(True)
mus.set_ignore_tendon_compliance(False)
mus.set_tendon_compliance_dynamics_mode("explicit")
mus.addNewPathPoint("origin", g, osim.Vec3(0))
mus.addNewPathPoint("insertion", sled, osim.Vec3(0))
m.addForce(mus)
spline = osim.SimmSpline()
for t, x in zip(cfg["times_s"], cfg["lengths_m"]):
    spline.addPoint(t, x)
coord = joint.updCoordinate()
coord.setPrescribedFunction(spline)
coord.setDefaultIsPrescribed(True)
ctrl = osim.PrescribedController()
ctrl.addActuator(mus)
ctrl.prescribeControlForActuator("mtu", osim.Constant(1.0))
m.addController(ctrl)
state = m.initSystem()
m.equilibrateMuscles(state)
manager = osim.Manager(m)
manager.setIntegratorAccuracy(cfg["accuracy"])
state.setTime(cfg["output_times_s"][0])
manager.initialize(state)
m.realizeDynamics(state)
force = [mus.getTendonForce(state)]
t0 = time.perf_counter()
for t in cfg["output_times_s"][1:]:
    state = manager.integrate(t)
    m.realizeDynamics(state)
    force.append(mus.getTendonForce(state))
wall = time.perf_counter() - t0
print(json.dumps({"force_N": force, "wall_time_s": wall}))
"""


def run_opensim_ergometer(
    params: MuscleParams,
    times_s: np.ndarray,
    lengths_m: np.ndarray,
    output_times_s: np.ndarray,
    accuracy: float = 1e-8,
    timeout_s: float = 600,
) -> dict:
    """Tendon force (N) at ``output_times_s`` for MTU length through (``times_s``,
    ``lengths_m``) (a SimmSpline in OpenSim), full excitation; and OpenSim's wall time.

    Raises RuntimeError if OpenSim is not importable or its simulation fails.
    """
    if params.n != 1:
        raise ValueError("the OpenSim ergometer drives one MTU")
    cfg = {
        k: float(getattr(params, k)[0])
        for k in (
            "fmax_N",
            "l_opt_m",
            "tendon_slack_m",
            "vmax_lopt_per_s",
            "pennation_rad",
            "tendon_strain",
            "passive_strain",
        )
    }
    cfg.update(
        times_s=list(map(float, times_s)),
        lengths_m=list(map(float, lengths_m)),
        output_times_s=list(map(float, output_times_s)),
        accuracy=accuracy,
    )
    out = run_python_json(_SCRIPT, stdin=json.dumps(cfg), timeout_s=timeout_s)
    return {"force_N": np.array(out["force_N"]), "wall_time_s": out["wall_time_s"]}
