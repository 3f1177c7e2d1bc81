"""MuscleModel.dynamics_discrete: discrete states with equal views give the same dynamics."""

from __future__ import annotations

import numpy as np

from histmuscle.maths import NUMPY
from histmuscle.muscles import get
from histmuscle.muscles.base import mtu_dynamics
from histmuscle.muscles.params import MuscleParams


def test_hill_fd_fe_view_keeps_rates_and_forces() -> None:
    """Random discrete states of hill_fd_fe and their views: rates and outputs bit-equal, and
    the view ignores the limb before a stretch (the case that saves solver restarts)."""
    rng = np.random.default_rng(3)
    n = 300
    p = MuscleParams(
        [f"m{i}" for i in range(n)],
        np.full(n, 1000.0),
        np.full(n, 0.08),
        np.full(n, 0.25),
        np.full(n, 0.1),
        np.full(n, 10.0),
    )
    model = get("hill_fd_fe")
    d = {
        "fe_phase": rng.integers(0, 3, n).astype(float),
        "fe_limb": rng.integers(0, 3, n).astype(float),
        "fe_start_length_m": rng.uniform(0.30, 0.34, n),
        "fe_stretch_end": rng.uniform(0.0, 0.25, n),
        "fe_end_time_s": rng.uniform(0.0, 0.5, n),
        "fe_amp": rng.uniform(0.0, 0.1, n),
    }
    view = model.dynamics_discrete(d)
    states = {
        "activation": rng.uniform(0.0, 1.0, n),
        "fibre_length": rng.uniform(0.6, 1.4, n),
        "fd_work": rng.uniform(0.0, 0.1, n),
        "fd_transient": rng.uniform(0.0, 0.1, n),
    }
    L, Ld = rng.uniform(0.31, 0.35, n), rng.uniform(-0.5, 0.5, n)
    u = rng.uniform(0.0, 1.0, n)
    r1, o1, _ = mtu_dynamics(NUMPY, model, p, 0.7, u, L, Ld, states, d)
    r2, o2, _ = mtu_dynamics(NUMPY, model, p, 0.7, u, L, Ld, states, view)
    for k in r1:
        np.testing.assert_array_equal(r1[k], r2[k])
    np.testing.assert_array_equal(o1.tendon_force_N, o2.tendon_force_N)
    np.testing.assert_array_equal(o1.fe_N, o2.fe_N)
    none = d["fe_phase"] == 0.0
    d2 = {k: v.copy() for k, v in d.items()}
    d2["fe_limb"][none] = (d2["fe_limb"][none] + 1.0) % 3.0
    v2 = model.dynamics_discrete(d2)
    assert all(np.array_equal(view[k], v2[k]) for k in view)
    d2["fe_limb"][~none] = (d2["fe_limb"][~none] + 1.0) % 3.0
    assert not np.array_equal(model.dynamics_discrete(d2)["fe_limb"], view["fe_limb"])
