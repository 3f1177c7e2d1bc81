"""``hill`` against OpenSim 4.6's DeGrooteFregly2016Muscle on the same in situ stretch:
same parameters, same prescribed MTU length, full excitation (a peer implementation)."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.muscles.params import MuscleParams
from histmuscle.peers.opensim_ergometer import opensim_available, run_opensim_ergometer
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation, run_ergometer

pytestmark = pytest.mark.skipif(not opensim_available(), reason="opensim not importable")


def smooth_stretch(l0: float, stretch: float, start: float, end: float, t_end: float):
    """Quintic smooth-step ramp sampled densely (OpenSim fits a spline through it)."""
    t = np.unique(
        np.round(
            np.concatenate([np.arange(0.0, t_end + 1e-9, 0.05), np.linspace(start, end, 101)]), 9
        )
    )
    s = np.clip((t - start) / (end - start), 0.0, 1.0)
    return t, l0 + stretch * (10 * s**3 - 15 * s**4 + 6 * s**5)


@pytest.mark.parametrize(
    "pennation, tendon_strain, stretch",
    [(0.0, 0.049, 9e-3), (0.25, 0.06, -6e-3)],
)
def test_force_traces_agree(pennation, tendon_strain, stretch):
    p = MuscleParams(
        ("cat_soleus",), 28.6, 0.036, 0.074, pennation, 3.3, tendon_strain=tendon_strain
    )
    t, length = smooth_stretch(0.110, stretch, 1.0, 1.8, 3.0)
    out_t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    peer = run_opensim_ergometer(p, t, length, out_t)
    ours = run_ergometer(
        "hill", p, LengthProtocol(t, length), Stimulation(-1.0, 1e3, level=1.0, baseline=1.0), 3.0
    )
    err = ours.force_N - peer["force_N"]
    assert np.sqrt(np.mean(err**2)) < 1e-3 * 28.6  # < 0.1 % of Fmax (issue asks < 1 %)
    assert np.ptp(peer["force_N"]) > 5.0  # the stretch really changes the force
