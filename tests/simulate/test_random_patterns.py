"""Random valid excitation patterns on the default engine: every run ends, with a status.

The generator is a user's view of the pattern format: per muscle group 0-4 Hann bursts with
onset uniform in [-0.3, 0.6] s, width in [0, 0.6] s and magnitude in [0, 1]; every other seed
keeps the standing bursts of ``data/default_excitations.json``. Seeds 7 and 10 are patterns on
which the sundials engine once looped for ever (CVODES returning one root again and again).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from histmuscle.model.excitations import ExcitationPattern
from histmuscle.simulate.jumper import DEFAULT_EXCITATIONS, simulate_jump

STATUSES = {"jumped", "fell", "collapsed", "no_takeoff"}
MAX_BURSTS = 4


def random_pattern(seed: int) -> ExcitationPattern:
    base = json.loads(DEFAULT_EXCITATIONS.read_text())
    rng = np.random.default_rng(seed)
    spec: dict = {"_min_excitation": base["_min_excitation"]}
    for group in (g for g in base if not g.startswith("_")):
        bursts = [b for b in base[group] if b["onset_s"] == -0.3] if seed % 2 == 0 else []
        for _ in range(rng.integers(0, 5)):
            onset, width = rng.uniform(-0.3, 0.6), rng.uniform(0.0, 0.6)
            bursts.append(
                {"onset_s": onset, "offset_s": onset + width, "magnitude": rng.uniform(0, 1)}
            )
        spec[group] = bursts[:MAX_BURSTS]
    return ExcitationPattern.from_dict(spec)


def check_run(seed: int) -> dict:
    traj = simulate_jump("hill_fd_fe", random_pattern(seed), 1.5)
    summary = traj.summary()
    assert summary["status"] in STATUSES, summary["status"]
    for name in ("q", "v", "force_N", "fe_N", "fd_N", "grf_N", "com_m"):
        assert np.all(np.isfinite(getattr(traj, name))), (seed, name)
    assert summary["n_steps"] <= 300_000
    return summary


@pytest.mark.parametrize("seed", [7, 10])
def test_random_pattern_finishes(seed: int) -> None:
    check_run(seed)


@pytest.mark.slow
def test_two_hundred_random_patterns_finish() -> None:
    statuses = [check_run(seed)["status"] for seed in range(200)]
    assert set(statuses) <= STATUSES
