"""The fibres' lower length bound: no shortening at it, a return from below it."""

from __future__ import annotations

import numpy as np

from histmuscle.maths import NUMPY
from histmuscle.muscles import get
from histmuscle.muscles.base import _FLOOR_RETURN_S, _MIN_FIBRE_LENGTH, mtu_dynamics
from histmuscle.muscles.params import MuscleParams


def test_a_fibre_below_its_length_bound_returns_and_one_at_it_does_not_shorten() -> None:
    """An inactive MTU with a slack tendon lets its fibres shorten at vmax; at the bound
    the rate is 0, below it the fibre returns at (bound - l) / tau (without the return a BDF
    step past the bound saw a zero rate and extrapolated the shortening: a hamstring fibre of
    a falling optimiser candidate reached -0.97 l_opt); above it the drive is unchanged."""
    lm = np.array([0.10, 0.19, _MIN_FIBRE_LENGTH, 0.50])
    n = lm.size
    p = MuscleParams(
        [f"m{i}" for i in range(n)],
        np.full(n, 1000.0),
        np.full(n, 0.08),
        np.full(n, 0.25),
        np.full(n, 0.0),
        np.full(n, 10.0),
    )
    states = {"activation": np.full(n, 0.01), "fibre_length": lm}
    L = p.tendon_slack_m + lm * p.l_opt_m - 0.004  # tendon slack: nothing holds the fibre
    rates, _, _ = mtu_dynamics(
        NUMPY, get("hill"), p, 0.0, np.zeros(n), L, np.full(n, -2.0), states, {}
    )
    v = rates["fibre_length"]
    assert v[3] < 0.0  # the drive: shortening
    np.testing.assert_allclose(v[:2], (_MIN_FIBRE_LENGTH - lm[:2]) / _FLOOR_RETURN_S)
    assert v[2] == 0.0
