"""Physics tests of the whole-body jumper (conservation laws, Newton, statics, plugins, files)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pinocchio as pin
import pytest

from histmuscle.model.excitations import ExcitationPattern
from histmuscle.model.paths import (
    moment_arms,
    mtu_lengths_and_velocities,
    path_generalized_forces,
    path_kinematics,
)
from histmuscle.model.posture import standing_posture
from histmuscle.simulate.jumper import DEFAULT_EXCITATIONS, Jumper, simulate, simulate_to_dir


@pytest.fixture(scope="module")
def posture():
    return standing_posture()


@pytest.fixture(scope="module")
def default_runs():
    """0.3 s of the default jump with each plugin (shared by several tests)."""
    from histmuscle.simulate.jumper import simulate_jump

    return {
        m: simulate_jump(m, None, 0.3, output_dt_s=0.002) for m in ("hill", "hill_fd", "hill_fd_fe")
    }


def _free_jumper() -> Jumper:
    return Jumper("hill", None, muscles_on=False, contact_on=False, passive_on=False)


def _momenta(j: Jumper, y: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Linear momentum (2,), angular momentum about the COM (z), and total energy."""
    q, v = y[: j.model.nq], y[j.model.nq : j.model.nq + j.model.nv]
    pin.computeCentroidalMomentum(j.model.pin_model, j.data, q, v)
    h = j.data.hg
    ke = pin.computeKineticEnergy(j.model.pin_model, j.data, q, v)
    pe = pin.computePotentialEnergy(j.model.pin_model, j.data, q)
    return np.array(h.linear[:2]), float(h.angular[2]), float(ke + pe)


def test_aba_agrees_with_rnea_and_crba(posture):
    j = _free_jumper()
    rng = np.random.default_rng(1)
    q = posture.q + rng.normal(0, 0.2, j.model.nq)
    v = rng.normal(0, 1.0, j.model.nv)
    tau = rng.normal(0, 10.0, j.model.nv)
    a = pin.aba(j.model.pin_model, j.data, q, v, tau)
    assert np.allclose(pin.rnea(j.model.pin_model, j.data, q, v, a), tau, atol=1e-9)
    M = pin.crba(j.model.pin_model, j.data, q)
    M = np.triu(M) + np.triu(M, 1).T
    nle = pin.nonLinearEffects(j.model.pin_model, j.data, q, v)
    assert np.allclose(M @ a + nle, tau, atol=1e-9)


def test_free_flight_conserves_momentum_and_energy(posture):
    j = _free_jumper()
    rng = np.random.default_rng(2)
    y0 = np.zeros(j.model.n_y)
    y0[: j.model.nq] = posture.q + rng.normal(0, 0.1, j.model.nq)
    y0[j.model.nq : j.model.nq + j.model.nv] = rng.normal(0, 1.0, j.model.nv)
    y0[j.model.nq + j.model.nv :] = j.initial_state(posture.q)[0][j.model.nq + j.model.nv :]
    p0, l0, e0 = _momenta(j, y0)
    t_end = 0.5
    from scipy.integrate import solve_ivp

    nb = j.model.nq + j.model.nv
    muscle = y0[nb:]

    def rhs(t: float, x: np.ndarray) -> np.ndarray:  # skeleton only (muscles are off)
        return j.rhs(t, np.concatenate([x, muscle]), {})[:nb]

    sol = solve_ivp(rhs, (0.0, t_end), y0[:nb], method="DOP853", rtol=1e-10, atol=1e-10)
    y_end = np.concatenate([sol.y[:, -1], muscle])
    p1, l1, e1 = _momenta(j, y_end)
    m = j.model.mass_kg
    assert abs(p1[0] - p0[0]) < 1e-8 * m
    assert abs(p1[1] - (p0[1] - m * 9.81 * t_end)) < 1e-6 * m
    assert abs(l1 - l0) < 1e-6 * max(1.0, abs(l0))
    assert abs(e1 - e0) < 1e-6 * max(1.0, abs(e0))


def test_muscle_force_map_equals_moment_arms(posture):
    j = Jumper("hill", lambda t: posture.activation)
    y0, d0 = j.initial_state(posture.q, activation=posture.activation)
    rng = np.random.default_rng(3)
    q = posture.q + rng.normal(0, 0.2, j.model.nq)
    y0[: j.model.nq] = q
    r = j.evaluate(0.0, y0, d0, full=True)  # kinematics at q
    F = rng.uniform(0, 1000.0, j.model.n_mtu)
    kin = path_kinematics(j.model.paths, j.data, q, y0[j.model.nq : j.model.nq + j.model.nv])
    tau = path_generalized_forces(j.model.paths, j.data, kin, F)
    R = moment_arms(j.model.paths, j.data, q)
    assert r["ydot"].shape == y0.shape
    np.testing.assert_allclose(tau, R.T @ F, atol=1e-9 * np.abs(R.T @ F).max())


def test_fused_path_evaluation_equals_reference_functions(posture):
    """One-pass lengths, rates and R^T F (the RHS) equal the separate reference functions."""
    j = Jumper("hill")
    rng = np.random.default_rng(5)
    for _ in range(4):
        q = posture.q + rng.normal(0, 0.3, j.model.nq)
        v = rng.normal(0, 1.5, j.model.nv)
        F = rng.uniform(0, 2000.0, j.model.n_mtu)
        L, Ld = mtu_lengths_and_velocities(j.model.paths, j.data, q, v)
        R = moment_arms(j.model.paths, j.data, q)  # also computeJointJacobians at q
        kin = path_kinematics(j.model.paths, j.data, q, v)
        np.testing.assert_allclose(kin.L, L, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kin.Ld, Ld, rtol=0, atol=1e-12 * max(1.0, np.abs(Ld).max()))
        tau = path_generalized_forces(j.model.paths, j.data, kin, F)
        ref = R.T @ F
        np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        # and the RHS uses exactly these lengths
        y, d = j.initial_state(q)
        y[j.model.nq : j.model.nq + j.model.nv] = v
        r = j.evaluate(0.0, y, d, full=True)
        np.testing.assert_array_equal(r["L"], kin.L)


def test_fast_events_agree_with_cold_restarts(posture):
    """Skipping null events, warm restarts and regula falsi: same jump within tolerance."""
    pattern = ExcitationPattern.from_json(DEFAULT_EXCITATIONS)
    runs = {}
    for fast in (True, False):
        j = Jumper("hill_fd_fe", pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[fast] = simulate(
            j, y0, d0, 0.4, stop_at_apex=False, fast_events=fast, engine="pinocchio"
        )  # the first stretches start by 0.4 s
    fast, cold = runs[True], runs[False]
    assert fast.n_null_events > 0
    assert fast.n_discrete_events < cold.n_discrete_events
    assert fast.n_jac < cold.n_jac
    assert np.max(np.linalg.norm(fast.com_m - cold.com_m, axis=1)) < 2e-4


def test_hybrid_fast_options_on_a_bouncing_ball():
    """integrate_hybrid's skip_null_events / warm_restart / illinois keep the event times."""
    import math

    from histmuscle.simulate.hybrid import HybridSystem, integrate_hybrid

    g, e = 9.81, 0.8

    def update(t, y, d):
        if y[0] <= 0.0 and y[1] < 0.0:
            return np.array([-y[0], -e * y[1]]), {"n": d["n"] + 1}
        return y, d

    # the second switching function (height 0.5 m) crosses without changing anything
    system = HybridSystem(
        lambda t, y, d: np.array([y[1], -g]),
        lambda t, y, d: np.array([y[0], y[0] - 0.5]),
        update,
        lambda t, y, d: np.array([[0.0, 1.0], [0.0, 0.0]]),
    )
    t1 = math.sqrt(2.0 / g)
    times = [t1, t1 + 2 * e * g * t1 / g, t1 + 2 * e * g * t1 / g + 2 * e * e * g * t1 / g]
    t_eval = np.linspace(0.0, times[2] + 0.05, 50)
    for method in ("Radau", "BDF", "LSODA"):
        sol = integrate_hybrid(
            system,
            np.array([1.0, 0.0]),
            {"n": 0},
            t_eval,
            method=method,
            rtol=1e-10,
            atol=1e-12,
            skip_null_events=True,
            warm_restart=True,
            crossing="illinois",
        )
        assert sol.discrete[-1]["n"] == 3
        np.testing.assert_allclose(sol.event_times, times, atol=1e-6)
        assert sol.n_events == 3 and sol.n_null_events >= 1  # crossings of 0.5 m
    with pytest.raises(ValueError, match="crossing"):
        integrate_hybrid(system, np.array([1.0, 0.0]), {"n": 0}, t_eval, crossing="newton")


def test_structured_jacobian_matches_finite_differences(posture):
    j = Jumper("hill_fd", lambda t: np.full(50, 0.3))
    y, d = j.initial_state(posture.q, activation=posture.activation)
    rng = np.random.default_rng(4)
    y[j.model.nq : j.model.nq + j.model.nv] += rng.normal(0, 0.3, j.model.nv)
    y[j.model.nq + j.model.nv + 50 : j.model.nq + j.model.nv + 100] *= 1.02
    J = j.jacobian(0.0, y, d).toarray()
    f0 = j.rhs(0.0, y, d)
    D = np.empty_like(J)
    for k in range(y.size):
        e = y.copy()
        h = 1e-7 * max(1.0, abs(y[k]))
        e[k] += h
        D[:, k] = (j.rhs(0.0, e, d) - f0) / h
    scale = np.abs(D).max(axis=1, keepdims=True) + 1.0
    assert np.max(np.abs(J - D) / scale) < 1e-3


def test_quiet_standing_moves_com_less_than_5_mm(posture):
    assert posture.residual < 1e-6
    assert abs(posture.vertical_grf_N - 71.2 * 9.81) < 1.0
    a = posture.activation.copy()
    j = Jumper("hill", lambda t: a)
    y0, d0 = j.initial_state(posture.q, activation=a)
    # A tiny push (1 um/s up) so that the solver has to work. The posture is an unstable
    # equilibrium (a 1 mm/s push grows to ~4 cm in 1 s: low co-contraction, no reflexes).
    y0[j.model.nq + 1] += 1e-6
    tr = simulate(j, y0, d0, 1.0, output_dt_s=0.01, stop_at_apex=False)
    drift = np.max(np.linalg.norm(tr.com_m - tr.com_m[0], axis=1))
    assert drift < 5e-3, drift


def test_newton_grf_equals_mass_times_com_acceleration(default_runs):
    tr = default_runs["hill"]
    m, g = tr.body_mass_kg, 9.81
    expected = m * (tr.com_acceleration_m_per_s2 + np.array([0.0, g]))
    err = np.abs(tr.grf_N - expected)
    assert np.max(err[:, 1]) < 0.01 * m * g
    assert np.max(err[:, 0]) < 0.01 * m * g


def test_plugins_run_and_history_zero_for_hill(default_runs):
    hill = default_runs["hill"]
    assert np.all(hill.fe_N == 0.0) and np.all(hill.fd_N == 0.0)
    for name, tr in default_runs.items():
        assert tr.muscle_model == name
        assert tr.time_s[-1] == pytest.approx(0.3)
        assert np.all(np.isfinite(tr.q))
    assert np.max(default_runs["hill_fd"].fd_N) > 0.0
    # COM paths of the three plugins stay close over 0.3 s (history effects are small early)
    for name in ("hill_fd", "hill_fd_fe"):
        assert np.max(np.abs(default_runs[name].com_m - hill.com_m)) < 0.05


def test_errors():
    from histmuscle.simulate.jumper import simulate_jump

    with pytest.raises(ValueError, match="unknown muscle model"):
        simulate_jump("nope", None, 0.1)
    with pytest.raises(ValueError):
        ExcitationPattern.from_dict(
            {"VAS": [{"onset_s": 0.1, "offset_s": float("nan"), "magnitude": 0.5}]}
        )


def test_simulate_to_dir_writes_files(tmp_path):
    summary = simulate_to_dir("hill", str(DEFAULT_EXCITATIONS), 0.1, str(tmp_path))
    for key in (
        "jump_height_m",
        "takeoff_time_s",
        "peak_vertical_grf_bw",
        "body_mass_kg",
        "wall_time_s",
        "muscle_model",
    ):
        assert key in summary
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["muscle_model"] == "hill"
    assert on_disk["body_mass_kg"] == pytest.approx(71.2, abs=1e-3)

    def header(name: str) -> list[str]:
        with open(tmp_path / name) as fh:
            return next(csv.reader(fh))

    assert header("grf.csv") == ["time_s", "fx_N", "fy_N"]
    kin = header("kinematics.csv")
    for col in (
        "time_s",
        "trunk_tx_m",
        "trunk_ty_m",
        "trunk_rz_rad",
        "knee_r_rad",
        "toe_l_rad",
        "com_x_m",
        "com_y_m",
    ):
        assert col in kin
    mus = header("muscles.csv")
    for col in (
        "vas_lat_r_force_N",
        "vas_lat_r_fe_N",
        "vas_lat_r_fd_N",
        "vas_lat_r_activation",
        "soleus_l_fibre_length_m",
    ):
        assert col in mus
    for png in ("grf.png", "joint_angles.png", "com_height.png", "muscles.png"):
        assert (tmp_path / png).stat().st_size > 1000
