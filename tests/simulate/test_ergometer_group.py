"""run_ergometer_group: several protocols as one vectorised system, against run_ergometer."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.muscles import get
from histmuscle.muscles.params import MuscleParams
from histmuscle.simulate.ergometer import (
    ErgometerResult,
    LengthProtocol,
    Stimulation,
    run_ergometer,
    run_ergometer_group,
)

L_OPT, SLACK = 0.036, 0.074
L_REST = L_OPT + SLACK * 1.049


@pytest.fixture
def soleus() -> MuscleParams:
    return MuscleParams(
        ("soleus",),
        fmax_N=28.6,
        l_opt_m=L_OPT,
        tendon_slack_m=SLACK,
        vmax_lopt_per_s=3.3,
        pennation_rad=0.1,
    )


@pytest.mark.parametrize(
    "options",
    [{}, {"fd_action": "multiplicative", "fd_transient_timing": "after_shortening"}],
    ids=["default", "mult-after"],
)
def test_group_equals_separate_runs(soleus: MuscleParams, options: dict) -> None:
    protocols = [  # 1, 3 and 5 corners; the ramps at different times
        LengthProtocol(np.array([0.0]), np.array([L_REST])),
        LengthProtocol.ramps(L_REST + 0.004, [(0.6, 1.0, -0.004)]),
        LengthProtocol.ramps(L_REST, [(0.5, 0.9, 0.004), (1.3, 1.5, -0.004)]),
    ]
    stim = Stimulation(0.1, 1.8)
    model = get("hill_fd_fe", **options)
    group = run_ergometer_group(model, soleus, protocols, stim, 2.0)
    assert len(group) == len(protocols)
    for protocol, g in zip(protocols, group):
        r = run_ergometer(model, soleus, protocol, stim, 2.0)
        np.testing.assert_array_equal(g.time_s, r.time_s)
        np.testing.assert_array_equal(g.l_mtu_m, r.l_mtu_m)  # the same protocol lengths
        np.testing.assert_allclose(g.activation, r.activation, atol=1e-6)
        # The same equations; a shared step size: equal to the integration error.
        for col, tol in (("force_N", 2e-3), ("fe_N", 2e-3), ("fd_N", 2e-3), ("l_fibre_m", 1e-7)):
            np.testing.assert_allclose(getattr(g, col), getattr(r, col), atol=tol, err_msg=col)
    assert group[1].fd_N.max() > 0.5 and group[2].fe_N.max() > 0.5  # history effects present
    assert isinstance(group[0], ErgometerResult)


def test_group_validates(soleus: MuscleParams) -> None:
    two = MuscleParams(("a", "b"), fmax_N=10.0, l_opt_m=0.03, tendon_slack_m=0.07)
    protocol = LengthProtocol(np.array([0.0]), np.array([L_REST]))
    with pytest.raises(ValueError, match="one MTU"):
        run_ergometer_group("hill", two, [protocol], Stimulation(0.1, 1.0), 1.0)
    with pytest.raises(ValueError, match="at least one"):
        run_ergometer_group("hill", soleus, [], Stimulation(0.1, 1.0), 1.0)
