"""The jump problem: decision vector <-> excitations, equilibrium start, tracking costs."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from histmuscle.model.excitations import GROUPS, ExcitationPattern
from histmuscle.model.posture import standing_posture
from histmuscle.optimize.jump import (
    BOUNDS,
    FAILED_COST,
    JumpProblem,
    TrackingTarget,
    decode,
    encode,
    tracking_errors,
)
from histmuscle.resources import data_file

POSTURE = {"hip_flexion_rad": 0.15, "knee_flexion_rad": 0.2}


def test_decode_starts_every_candidate_in_standing_equilibrium():
    rng = np.random.default_rng(0)
    x = BOUNDS[0] + rng.random(BOUNDS[0].size) * (BOUNDS[1] - BOUNDS[0])
    x[:2] = [POSTURE["hip_flexion_rad"], POSTURE["knee_flexion_rad"]]
    x[2::3] = np.maximum(x[2::3], 0.05)  # free bursts start after t = 0 here
    posture, pattern = decode(x)
    standing = standing_posture(**posture).group_activation
    u0 = pattern.evaluate(0.0)
    for g, name in enumerate(GROUPS):
        assert u0[g] == pytest.approx(max(standing[name], 0.01), abs=1e-12)


def test_encode_decode_round_trip_of_the_default_pattern():
    pattern = ExcitationPattern.from_json(data_file("default_excitations.json"))
    x = encode(POSTURE, pattern)
    posture, back = decode(x)
    assert posture == POSTURE
    t = np.linspace(-0.2, 1.2, 400)
    np.testing.assert_allclose(back.evaluate(t), pattern.evaluate(t), atol=1e-9)


def test_bad_decision_vectors_are_named():
    with pytest.raises(ValueError, match="must have 119 entries"):
        decode(np.zeros(5))
    x = encode(POSTURE, ExcitationPattern.from_json(data_file("default_excitations.json")))
    x[7] = np.nan
    with pytest.raises(ValueError, match=r"NaN/inf at entries \[7\]"):
        decode(x)


def test_problem_is_picklable_and_a_failed_simulation_is_just_costly():
    problem = pickle.loads(pickle.dumps(JumpProblem("hill", duration_s=0.05)))
    assert problem(np.full(BOUNDS[0].size, np.nan)) == FAILED_COST


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    problem = JumpProblem("hill", duration_s=0.25)
    x = encode(POSTURE, ExcitationPattern.from_json(data_file("default_excitations.json")))
    traj = problem.simulate(x)
    out = tmp_path_factory.mktemp("run")
    traj.write(out, plots=False)
    return problem, x, traj, out


def test_tracking_a_run_against_itself_costs_nothing(short_run):
    _, x, traj, out = short_run
    target = TrackingTarget.from_run(out)
    errors = tracking_errors(traj, target)
    assert max(errors.values()) < 1e-6  # only the CSV's 9 significant digits differ
    # and a different run does not track it
    other = JumpProblem("hill", duration_s=0.25).simulate(
        np.where(np.arange(x.size) == 1, x + 0.2, x)
    )
    assert tracking_errors(other, target)["angles_rmse_deg"] > 0.5


def test_predictive_terms_see_the_missing_countermovement(short_run):
    problem, _, traj, _ = short_run
    terms = problem.terms(traj)
    # 0.25 s is before take-off and the countermovement is not yet 0.15 m deep
    assert terms["no_takeoff"] == 1.0
    assert terms["depth_shortfall_m"] > 0
    assert problem.cost_of(terms) > 0
    # without take-off the height is the largest rise after a take-off the COM's upward
    # velocity would have given (from the trajectory's own COM velocity, not from terms())
    vy = np.maximum(traj.com_velocity_m_per_s[:, 1], 0.0)
    assert terms["jump_height_m"] == pytest.approx(np.max(vy) ** 2 / (2 * 9.81), abs=1e-12)


def test_the_height_without_take_off_joins_the_jump_height_at_take_off():
    """A run that takes off scores v_takeoff^2 / 2g; cut just before take-off (none
    recorded), the largest v_y^2 / 2g it reached: at least that, and above it only by the
    COM's slowing in the last milliseconds of stance, less than the no-take-off penalty."""
    problem = JumpProblem("hill", duration_s=1.2)
    x = encode(POSTURE, ExcitationPattern.from_json(data_file("default_excitations.json")))
    full = problem.simulate(x)
    assert full.takeoff_time_s is not None
    cut = JumpProblem("hill", duration_s=full.takeoff_time_s - 1e-3).simulate(x)
    assert cut.takeoff_time_s is None
    h_full = problem.terms(full)["jump_height_m"]
    h_cut = problem.terms(cut)["jump_height_m"]
    assert h_full > 0.05
    assert h_full - 1e-3 <= h_cut < h_full + 0.05


def test_a_simulation_past_its_step_budget_counts_as_failed():
    x = encode(POSTURE, ExcitationPattern.from_json(data_file("default_excitations.json")))
    steps = JumpProblem("hill", duration_s=1.0).simulate(x).n_steps
    assert JumpProblem("hill", duration_s=1.0, max_steps=steps)(x) < FAILED_COST
    assert JumpProblem("hill", duration_s=1.0, max_steps=steps // 2)(x) == FAILED_COST


def test_tracking_target_from_opensim_files_matches_the_csv_target(short_run):
    _, _, traj, out = short_run
    from_mot = TrackingTarget.from_opensim(
        out / "kinematics.mot", out / "grf.mot", traj.body_mass_kg
    )
    errors = tracking_errors(traj, from_mot)
    assert max(errors.values()) < 1e-6
    with pytest.raises(ValueError, match="needs columns"):
        TrackingTarget.from_opensim(out / "muscles.sto", out / "grf.mot", 70.0)


@pytest.mark.slow
def test_jit_problem_simulates_the_same_jump(short_run, tmp_path, monkeypatch):
    """``JumpProblem(jit=True)`` (compiled graph, ~70 s the first time) gives the jump of the
    virtual machine; the flag survives pickling (process pools, Dask); compiling and loading
    from the cache leave nothing in the working directory."""
    monkeypatch.setenv("HISTMUSCLE_JIT_CACHE", str(tmp_path / "cache"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    _, x, traj, _ = short_run
    problem = pickle.loads(pickle.dumps(JumpProblem("hill", duration_s=0.25, jit=True)))
    assert problem.jit
    fast = problem.simulate(x)
    np.testing.assert_allclose(fast.com_m, traj.com_m, rtol=0, atol=1e-6)
    from histmuscle.optimize import jump

    jump._JUMPERS.clear()  # a new jumper loads the compiled functions from the cache
    again = problem.simulate(x)
    np.testing.assert_array_equal(again.com_m, fast.com_m)
    assert list(work.iterdir()) == []
