"""Collocation NLP of the jumper: node dynamics against the forward simulator, standing NLP."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from histmuscle.collocation.model import CollocationModel  # noqa: E402
from histmuscle.collocation.path_surrogates import fit_path_surrogates  # noqa: E402
from histmuscle.collocation.run import CollocationOptions  # noqa: E402
from histmuscle.collocation.solver import solve  # noqa: E402
from histmuscle.collocation.transcription import build_jump, build_standing  # noqa: E402
from histmuscle.model.body import load_body  # noqa: E402
from histmuscle.model.paths import (  # noqa: E402
    MusclePaths,
    load_muscle_table,
    moment_arms,
    mtu_lengths_and_velocities,
    path_kinematics,
)
from histmuscle.model.posture import standing_posture  # noqa: E402
from histmuscle.simulate.jumper import Jumper  # noqa: E402


@pytest.fixture(scope="module")
def cm() -> CollocationModel:
    return CollocationModel("hill")  # the exact paths (default)


@pytest.fixture(scope="module")
def cm_surrogate(tmp_path_factory: pytest.TempPathFactory) -> CollocationModel:
    body, table = load_body(), load_muscle_table()
    sur = fit_path_surrogates(
        body,
        table,
        MusclePaths(body, table),
        seed=0,
        cache_path=tmp_path_factory.mktemp("sur") / "paths.npz",
    )
    return CollocationModel("hill", body=body, table=table, paths=sur)


@pytest.fixture(scope="module")
def _default_jump_once(tmp_path_factory: pytest.TempPathFactory) -> tuple:
    from histmuscle.simulate.jumper import simulate_to_dir

    run = tmp_path_factory.mktemp("default_jump") / "run"
    return run, simulate_to_dir("hill", None, 1.0, str(run))


@pytest.fixture
def default_jump(_default_jump_once: tuple, tmp_path) -> tuple:
    """(folder, summary) of a private copy of ``histmuscle simulate``'s default jump (hill,
    1 s; simulated once per module): a warm start or tracking reference to edit freely."""
    src, summary = _default_jump_once
    shutil.copytree(src, tmp_path / "run")
    return tmp_path / "run", dict(summary)


def _random_states(cm: CollocationModel, rng: np.random.Generator):
    p = standing_posture()
    q = p.q + rng.normal(0.0, 0.05, cm.nq)
    v = rng.normal(0.0, 0.5, cm.nv)
    act = rng.uniform(0.01, 1.0, cm.n_mtu)
    lm = p.fibre_length * rng.uniform(0.95, 1.05, cm.n_mtu)
    u = rng.uniform(0.01, 1.0, cm.n_mtu)
    return q, v, act, lm, u


def test_core_dynamics_match_simulator(cm: CollocationModel) -> None:
    """Same model two ways: at the simulator's accelerations the residual vanishes."""
    rng = np.random.default_rng(7)
    core = cm.core_function()
    for _ in range(4):
        q, v, act, lm, u = _random_states(cm, rng)
        jm = Jumper("hill", lambda t, u=u: u)
        y = np.concatenate([q, v, act, lm])
        r = jm.evaluate(0.0, y, {}, full=True)
        kin = path_kinematics(jm.model.paths, jm.data, q, v)
        R = moment_arms(jm.model.paths, jm.data, q)
        res, xd, F, _ = core(q, v, r["a"], np.r_[act, lm], u, kin.L, kin.Ld, R)
        tau_scale = np.max(np.abs(r["tau"]))
        assert np.max(np.abs(np.array(res).ravel())) <= 1e-6 * tau_scale
        rates = r["ydot"][cm.nq + cm.nv :]
        assert np.allclose(
            np.array(xd).ravel(), rates, rtol=1e-6, atol=1e-6 * np.max(np.abs(rates))
        )
        assert np.allclose(np.array(F).ravel(), r["outputs"].tendon_force_N, rtol=1e-9, atol=1e-6)


def test_implicit_fibre_balance_matches_explicit(cm: CollocationModel) -> None:
    """The implicit force balance is zero at the explicit model's fibre velocity."""
    rng = np.random.default_rng(3)
    q, v, act, lm, u = _random_states(cm, rng)
    node, imp = cm.node_function(), cm.implicit_node_function()
    a = np.zeros(cm.nv)
    x = np.r_[act, lm]
    _, xd, _, _ = node(q, v, a, x, u)
    vm_exp = np.array(xd).ravel()[cm.n_mtu :] / cm.params.vmax_lopt_per_s
    inside = np.abs(vm_exp) < 0.999  # explicit velocity not clipped at vmax
    res_i, xd_i, eq, _, _ = imp(q, v, a, x, u, vm_exp)
    res_e = node(q, v, a, x, u)[0]
    assert np.max(np.abs(np.array(eq).ravel()[inside])) < 1e-8
    assert np.allclose(np.array(res_i), np.array(res_e), atol=1e-8)
    assert np.allclose(np.array(xd_i).ravel(), np.array(xd).ravel(), atol=1e-8)


def test_node_dynamics_with_exact_paths_match_simulator(cm: CollocationModel) -> None:
    """The model's own (exact, symbolic) paths: lengths and moment arms equal the path
    module's through Pinocchio, so at the simulator's accelerations the node residual
    vanishes and the forces agree to round-off."""
    rng = np.random.default_rng(11)
    for _ in range(3):
        q, v, act, lm, u = _random_states(cm, rng)
        jm = Jumper("hill", lambda t, u=u: u)
        L, R = (np.array(z) for z in cm.path_function(q))
        L_ref, _ = mtu_lengths_and_velocities(jm.model.paths, jm.data, q, v)
        assert np.allclose(L.ravel(), L_ref, atol=1e-12)
        assert np.allclose(R, moment_arms(jm.model.paths, jm.data, q), atol=1e-9)
        r = jm.evaluate(0.0, np.concatenate([q, v, act, lm]), {}, full=True)
        res, _, F, _ = cm.node_function()(q, v, r["a"], np.r_[act, lm], u)
        assert np.max(np.abs(np.array(res))) <= 1e-6 * np.max(np.abs(r["tau"]))
        assert np.allclose(np.array(F).ravel(), r["outputs"].tendon_force_N, rtol=1e-9, atol=1e-6)


def test_surrogate_dynamics_close_to_simulator(cm_surrogate: CollocationModel) -> None:
    """With the path surrogates the residual is small (length errors < 0.5 mm)."""
    cm = cm_surrogate
    rng = np.random.default_rng(11)
    q, v, act, lm, u = _random_states(cm, rng)
    jm = Jumper("hill", lambda t: u)
    r = jm.evaluate(0.0, np.concatenate([q, v, act, lm]), {}, full=True)
    res, _, F, _ = cm.node_function()(q, v, r["a"], np.r_[act, lm], u)
    Fs = r["outputs"].tendon_force_N
    assert np.max(np.abs(np.array(res))) < 0.02 * np.max(np.abs(r["tau"])) + 5.0
    assert np.max(np.abs(np.array(F).ravel() - Fs)) < 0.1 * np.max(Fs) + 10.0


def test_unknown_path_model_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="unknown path model 'splines'"):
        CollocationModel("hill", paths="splines")


@pytest.mark.parametrize(
    "n_nodes, duration_s, hessian_shift",
    [
        (8, 0.15, 0.0),  # ~20 s in all
        # the damped Newton steps reach a KKT point too (IPOPT's convergence test uses the
        # exact first derivatives, not the Hessian), if more slowly near it: without its
        # "acceptable" stop, which fires on the slow tail (17 iterations here)
        (8, 0.15, 0.01),
        pytest.param(20, 0.3, 0.0, marks=pytest.mark.slow),  # ~75 s (178 iterations)
    ],
)
def test_standing_nlp_solves(
    cm: CollocationModel, n_nodes: int, duration_s: float, hessian_shift: float
) -> None:
    nlp = build_standing(cm, n_nodes=n_nodes, duration_s=duration_s)
    extra = {"constr_viol_tol": 1e-6, **({"acceptable_iter": 0} if hessian_shift else {})}
    sol = solve(nlp, max_iter=500, tol=1e-4, extra=extra, hessian_shift=hessian_shift)
    print(
        f"\nstanding NLP ({n_nodes} nodes, shift {hessian_shift}): {sol.status}, "
        f"{sol.iterations} it, {sol.solve_time_s:.1f} s"
    )
    assert sol.status == "Solve_Succeeded"
    assert np.max(np.abs(sol.q - sol.q[0])) < 0.02
    assert np.all(sol.u >= 0.01 - 1e-6) and np.all(sol.u <= 1.0 + 1e-6)


def test_ctrl_c_during_ipopt_raises_keyboard_interrupt(cm: CollocationModel) -> None:
    """CasADi catches a Ctrl-C inside IPOPT and returns a status; solve() raises it instead,
    so a run stops where the user stopped it."""
    import signal
    import threading

    nlp = build_standing(cm, n_nodes=20, duration_s=0.3)
    solve(nlp, max_iter=1)  # build the solver first: the signal must arrive in IPOPT
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt, match="IPOPT interrupted"):
            solve(nlp, max_iter=1000)  # ~178 iterations, > 30 s
    finally:
        timer.cancel()


def test_a_resumed_solve_reaches_the_uninterrupted_optimum(cm: CollocationModel) -> None:
    """Stopped halfway and resumed from the saved iterate and its multipliers, IPOPT starts
    there (not pushed off the bounds beyond a 1e-9 push, its multipliers not re-estimated: the
    constraints' as saved, the bounds' to IPOPT's 1e-9 push) and ends
    converged within 0.5 % of the optimum of the same solve left alone, in about its
    remaining iterations.

    Not an exact continuation: IPOPT's filter and barrier history are gone, and both the
    uninterrupted path and where a resume lands depend on rounding, so on the BLAS's thread
    count and kernels. Measured: with 1 OpenBLAS thread the solve took 123 iterations here
    (239 on another machine) and resumes from 35 / 60 / 85 / 110 converged in 61 / 64 / 33 /
    18 more, 0.05 / 0.05 / 0.03 / 0 % off; with 2 threads 93 iterations (to an optimum 15 %
    lower: this NLP has many) and from 25 / 45 / 65 / 80 in 111 / 30 / 32 (acceptable
    level) / 11, 0.07 / 0 / 0 / 0 % off. Restarting from the primal iterate alone moves its
    first iterate 1e-2 (scaled) and the objective by ~100 %, and took 71-229 more
    iterations, landing up to 5 % off."""
    from histmuscle.collocation.solver import solve_continuation

    nlp = build_standing(cm, n_nodes=8, duration_s=0.15)
    every = 5  # IPOPT iterations between reported states
    kw = dict(max_iter=500, tol=1e-4, extra={"constr_viol_tol": 1e-6}, on_iterate_every=every)
    ref, _ = solve_continuation(nlp, (None,), **kw)
    stop = every * (ref.iterations // (2 * every))  # about halfway, on the reporting grid
    states: list[dict] = []

    def stop_halfway(state: dict) -> None:
        states.append(state)
        if every * (len(states) - 1) == stop:  # iterations 0, every, ..., stop
            raise KeyboardInterrupt

    with pytest.raises(ValueError, match="on_iterate_every"):
        solve(nlp, on_iterate=states.append, on_iterate_every=0)
    with pytest.raises(KeyboardInterrupt):
        solve_continuation(nlp, (None,), on_progress=stop_halfway, **kw)
    saved = states[-1]
    assert saved["lam"] is not None and stop > 0
    resumed: list[dict] = []
    sol, log = solve_continuation(nlp, (None,), resume=saved, on_progress=resumed.append, **kw)
    print(
        f"\nuninterrupted {ref.iterations} iterations, f = {ref.objective:.10g}; "
        f"resumed at {stop}: {sol.iterations} more, f = {sol.objective:.10g}"
    )
    first = resumed[0]
    # within IPOPT's warm-start push of 1e-9 (its default 1e-2 would show): with casadi 3.8.2
    # one variable 1e-8 inside its bound moves by 1.4e-10
    scale = max(1.0, float(np.abs(saved["w"]).max()))
    np.testing.assert_allclose(first["w"], saved["w"], rtol=0, atol=1e-9 * scale)
    (lam_x, lam_g), (saved_x, saved_g) = first["lam"], saved["lam"]
    np.testing.assert_allclose(lam_g, saved_g, rtol=0, atol=1e-9 * np.abs(saved_g).max())
    # warm_start_mult_bound_push (1e-9) moves only the smallest bound multipliers
    np.testing.assert_allclose(lam_x, saved_x, rtol=0, atol=2e-9)
    assert sol.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and len(log) == 1
    assert abs(sol.objective - ref.objective) <= 5e-3 * abs(ref.objective)
    assert stop + sol.iterations <= 1.5 * ref.iterations


def test_jump_nlp_builds_and_evaluates(cm: CollocationModel) -> None:
    """The jump NLP assembles; at a standing guess its height is ~0 and the g are finite."""
    nlp = build_jump(cm, n_nodes=6)
    f = ca.Function("f", [nlp.problem["x"]], [nlp.problem["f"], nlp.problem["g"]])
    fv, gv = (np.array(z).ravel() for z in f(nlp.w0))
    assert np.all(np.isfinite(gv)) and np.isfinite(fv[0])
    assert gv.size == nlp.lbg.size == nlp.ubg.size
    height = float(nlp.info["outputs"](nlp.w0)[0])
    assert abs(height) < 1e-3
    assert nlp.lbw.size == nlp.w0.size == nlp.problem["x"].numel()


# -- scaling, consistent warm start -------------------------------------------------------------


def test_scaled_variables_unpack_to_si(cm: CollocationModel) -> None:
    """The NLP sees w / scale; unpack returns SI values equal to the guess packed in."""
    from histmuscle.collocation.transcription import default_scaling

    N = 5
    rng = np.random.default_rng(5)
    guess = {
        "T": np.array([0.5]),
        "q": rng.normal(0, 0.1, (cm.nq, N)),
        "v": rng.normal(0, 3.0, (cm.nv, N)),
        "a": rng.normal(0, 300.0, (cm.nv, N)),
        "x": rng.uniform(0.2, 0.9, (cm.nx, N)),
        "u": rng.uniform(0.1, 0.9, (13, N)),
        "vm": rng.uniform(-0.5, 0.5, (cm.n_mtu, N)),
    }
    guess["q"][:, 0] = standing_posture().q
    guess["v"][:, 0] = 0.0
    sc = default_scaling(cm, N, 0.5, guess)
    assert np.all(sc.a >= 10.0) and np.all(sc.v >= 1.0)
    nlp = build_jump(cm, n_nodes=N, guess=guess)
    assert not np.allclose(nlp.scale_w, 1.0)
    T, Q, V, A, X, U, VM = (np.array(z) for z in nlp.unpack(nlp.w0))
    inside = guess["x"] >= 0.01  # activations at t = 0 are fixed by bounds
    assert np.allclose(V[:, 1:], guess["v"][:, 1:]) and np.allclose(A, guess["a"])
    assert np.allclose(X[:, 1:][inside[:, 1:]], guess["x"][:, 1:][inside[:, 1:]])
    assert np.allclose(U, guess["u"]) and np.isclose(float(T.ravel()[0]), 0.5)
    # what pack clips is reported per block: the t = 0 values that the bounds fix (random
    # here), then two more: a fibre below its length bound at two points
    n = cm.n_mtu
    assert nlp.outside_bounds(guess) == {"x": n, "vm": n}
    il = cm.layout.names.index("fibre_length") * n
    guess["x"][il + 3, 2:4] = -0.4
    assert nlp.outside_bounds(guess) == {"x": n + 2, "vm": n}


@pytest.mark.parametrize("scheme,nodes", [(None, 8), ("radau2", 5), ("radau3", 4)])
def test_consistent_guess_satisfies_the_nlp(cm: CollocationModel, scheme, nodes) -> None:
    """The interval-by-interval integration of the discretised dynamics is feasible for the
    NLP (evaluated by the NLP's own constraint function, not by the integrator), also the
    held excitations of a Radau mesh."""
    from histmuscle.collocation.guess import consistent_guess
    from histmuscle.collocation.transcription import mesh_of

    post = standing_posture()
    T = 0.2
    kw = {} if scheme is None else {"scheme": scheme}
    N = mesh_of(nodes, **kw).n_points
    ug = np.tile(np.linspace(0.05, 0.6, N)[None, :], (13, 1))
    g = consistent_guess(cm, ug, T, post, **kw)
    nlp = build_jump(cm, n_nodes=nodes, guess=g, T_bounds=(0.1, 1.0), **kw)
    f = ca.Function("g", [nlp.problem["x"]], [nlp.problem["g"]])
    gv = np.array(f(nlp.w0)).ravel()[: nlp.info["n_dynamics_constraints"]]
    assert np.max(np.abs(gv)) < 1e-6
    assert np.allclose(g["q"][:, 0], post.q) and np.allclose(g["v"][:, 0], 0.0)


def test_discretised_jump_close_to_forward_simulation(cm: CollocationModel) -> None:
    """The NLP's discretisation (trapezoidal q, backward-Euler v and muscles, 50 nodes) driven
    by the default jump's excitations stays within 1 cm (hip height RMSE) of the forward
    simulator's BDF integration of the same jump, up to take-off."""
    from histmuscle.collocation.guess import consistent_guess, guess_from_trajectory
    from histmuscle.collocation.run import FIRST_ORDER_SCHEME
    from histmuscle.simulate.jumper import simulate_jump

    traj = simulate_jump("hill")
    N = 50
    ref = guess_from_trajectory(cm, traj, N)
    g = consistent_guess(
        cm, ref["u"], float(traj.takeoff_time_s), standing_posture(), scheme=FIRST_ORDER_SCHEME
    )
    err = g["q"][1] - ref["q"][1]
    assert np.sqrt(np.mean(err**2)) < 0.01
    assert np.max(np.abs(err)) < 0.02


def test_radau_discretisation_converges_to_the_forward_simulation(cm: CollocationModel) -> None:
    """The issue's cross-check, on the discretisation alone: the NLP's discretised dynamics
    driven by the default jump's excitations (held over each mesh interval) against the
    forward simulator (CVODES) replaying exactly those excitations. With 61 points, Radau IIA
    (radau2, 30 intervals) stays within 5 mm (hip height RMSE, up to take-off; measured
    0.6 mm) and is at least 3x closer than the first-order scheme on 61 nodes (9.5 mm)."""
    from histmuscle.collocation.guess import consistent_guess, guess_from_trajectory
    from histmuscle.collocation.model import Solution
    from histmuscle.collocation.run import FIRST_ORDER_SCHEME, replay
    from histmuscle.collocation.transcription import mesh_of
    from histmuscle.simulate.jumper import simulate_jump

    traj = simulate_jump("hill")
    post = standing_posture()
    T = float(traj.takeoff_time_s)
    rmse = {}
    for scheme, nodes in (("radau2", 31), (FIRST_ORDER_SCHEME, 61)):
        mesh = mesh_of(nodes, scheme)
        tau = mesh.tau
        u = guess_from_trajectory(cm, traj, mesh.n_points, tau=tau)["u"]
        g = consistent_guess(cm, u, T, post, scheme=scheme)
        sol = Solution(
            "guess",
            True,
            0,
            0.0,
            0.0,
            T * tau,
            g["q"].T,
            g["v"].T,
            g["a"].T,
            g["x"].T,
            g["u"].T,
            g["vm"].T,
        )
        r, _ = replay(cm, sol, post)
        rmse[str(scheme)] = r["resim_hip_height_rmse_m"]
        c, vc = (np.array(z).ravel() for z in cm.com_function()(g["q"][:, -1], g["v"][:, -1]))
        height = c[1] + max(vc[1], 0.0) ** 2 / (2 * 9.81) - post.com_y_m
        if scheme == "radau2":  # the jump height the NLP would report, replayed (13 mm:
            # the take-off transient of the contact inside the last 20 ms interval)
            assert r["resim_com_apex_rise_m"] == pytest.approx(height, abs=0.02)
    assert rmse["radau2"] < 0.005, rmse
    assert rmse["radau2"] < rmse[str(FIRST_ORDER_SCHEME)] / 3, rmse


def test_replay_excitation_is_the_backward_euler_hold(cm: CollocationModel) -> None:
    """On (t_k, t_k+1] the replayed excitation is node k+1's (the NLP's activation dynamics)."""
    from histmuscle.collocation.run import held_excitation

    N = 4
    t = np.linspace(0.0, 0.3, N)
    u = np.arange(N * 13, dtype=float).reshape(N, 13) / (N * 13)
    f = held_excitation(t, u, cm.group_index)
    assert np.allclose(f(0.0), u[0, cm.group_index])
    assert np.allclose(f(0.05), u[1, cm.group_index])
    assert np.allclose(f(0.1), u[1, cm.group_index])
    assert np.allclose(f(0.1001), u[2, cm.group_index])
    assert np.allclose(f(1.0), u[-1, cm.group_index])


def test_warm_start_from_a_previous_run_is_feasible(
    cm: CollocationModel, default_jump, tmp_path
) -> None:
    """``warm_start_dir``: the excitations and take-off time of an earlier run's folder (here a
    forward simulation written by ``histmuscle simulate``), integrated at another node count,
    start the NLP feasible; a folder without excitations is refused by name."""
    from histmuscle.collocation.run import DEFAULT_SCHEME, _warm_start

    run, summary = default_jump
    post = standing_posture()
    N = 40  # KINSOL needs h below ~30 ms on the stiff contact
    g, info = _warm_start(cm, N, post, DEFAULT_SCHEME, None, None, warm_start_dir=run)
    assert info["warm_start"].startswith("excitations of")
    assert g["T"] == pytest.approx(summary["takeoff_time_s"])
    nlp = build_jump(
        cm, n_nodes=N, guess=g, T_bounds=(0.1, 1.0), scheme=DEFAULT_SCHEME, posture=post
    )
    f = ca.Function("g", [nlp.problem["x"]], [nlp.problem["g"]])
    gv = np.array(f(nlp.w0)).ravel()[: nlp.info["n_dynamics_constraints"]]
    assert np.max(np.abs(gv)) < 1e-6

    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("summary.json", "kinematics.csv", "grf.csv"):
        (bare / name).write_bytes((run / name).read_bytes())
    with pytest.raises(ValueError, match="muscles.csv"):
        _warm_start(cm, N, post, DEFAULT_SCHEME, None, None, warm_start_dir=bare)


def test_warm_start_ends_where_its_integration_takes_off(
    cm: CollocationModel, default_jump, tmp_path
) -> None:
    """A run whose recorded take-off is off (moved back to where the simulated vertical GRF
    was still 0.2 BW, or 40 ms into the flight) gives a predictive warm start whose stance
    ends where the integrated excitations take off: its last vertical GRF, as the NLP's own
    take-off constraint evaluates it, is below the threshold, and both stances end within a
    mesh interval of the forward simulator's take-off."""
    from histmuscle.collocation.run import DEFAULT_SCHEME, _warm_start
    from histmuscle.io.run_dir import read_columns as read_csv

    run, summary = default_jump
    grf = read_csv(run / "grf.csv")
    weight = summary["body_mass_kg"] * 9.80665
    t_off = summary["takeoff_time_s"]
    pushing = (grf["time_s"] < t_off) & (grf["fy_N"] > 0.2 * weight)
    post = standing_posture()
    N, limit = 40, 0.05 * weight
    ends = []
    for t_rec in (float(grf["time_s"][pushing][-1]), t_off + 0.04):
        (run / "summary.json").write_text(json.dumps({**summary, "takeoff_time_s": t_rec}))
        g, info = _warm_start(
            cm, N, post, DEFAULT_SCHEME, None, None, warm_start_dir=run, takeoff_N=limit
        )
        nlp = build_jump(
            cm,
            n_nodes=N,
            guess=g,
            T_bounds=(0.1, 1.0),
            scheme=DEFAULT_SCHEME,
            posture=post,
            takeoff_grf_N=limit,
        )
        f = ca.Function("g", [nlp.problem["x"]], [nlp.problem["g"]])
        gv = np.array(f(nlp.w0)).ravel()
        assert gv[-1] <= limit
        assert info["warm_start_final_grf_bw"] * weight == pytest.approx(gv[-1], rel=1e-6)
        assert np.max(np.abs(gv[: nlp.info["n_dynamics_constraints"]])) < 1e-6
        ends.append(float(g["T"][0]))
    interval = t_off / (N - 1)
    assert abs(ends[0] - t_off) < interval and abs(ends[1] - t_off) < interval


def test_interpolated_solution_refines_the_mesh(tmp_path) -> None:
    """A saved solution (``solution.npz``) re-sampled on a finer mesh: node arrays that are
    linear in time come back exactly at the new nodes, T and the layout are kept."""
    from histmuscle.collocation.run import SOLUTION_FILE, interpolated_solution

    n_old, n_new, T = 5, 9, 0.7
    s = np.linspace(0.0, 1.0, n_old)
    rows = {"q": 13, "v": 13, "a": 13, "x": 100, "u": 13, "vm": 50, "grf": 2}
    arrays = {k: np.outer(np.arange(1, r + 1), s) + 0.5 for k, r in rows.items()}
    np.savez(tmp_path / SOLUTION_FILE, T=T, com_y=0.9 - 0.1 * s, **arrays)
    g = interpolated_solution(tmp_path / SOLUTION_FILE, n_new)
    s_new = np.linspace(0.0, 1.0, n_new)
    for k, r in rows.items():
        assert g[k].shape == (r, n_new)
        assert np.allclose(g[k], np.outer(np.arange(1, r + 1), s_new) + 0.5)
    assert np.allclose(g["com_y"], 0.9 - 0.1 * s_new)
    assert float(g["T"][0]) == T


def test_takeoff_constraint_bounds_the_final_vertical_grf(cm: CollocationModel) -> None:
    """``takeoff_grf_N``: the predictive NLP gets one more constraint, the vertical GRF at the
    last node, bounded above by that force (evaluated by the NLP's own constraint function)."""
    from histmuscle.collocation.guess import consistent_guess

    post = standing_posture()
    N, T = 8, 0.2
    g = consistent_guess(cm, np.full((13, N), 0.05), T, post)
    free = build_jump(cm, n_nodes=N, guess=g, T_bounds=(0.1, 1.0))
    cut = build_jump(cm, n_nodes=N, guess=g, T_bounds=(0.1, 1.0), takeoff_grf_N=35.0)
    assert cut.ubg.size == free.ubg.size + 1
    assert cut.ubg[-1] == 35.0 and cut.lbg[-1] == -np.inf
    f = ca.Function("g", [cut.problem["x"]], [cut.problem["g"]])
    assert float(np.array(f(cut.w0)).ravel()[-1]) == pytest.approx(g["grf"][1, -1], rel=1e-6)


def test_grf_rate_term_is_the_integrated_squared_grf_rate(cm: CollocationModel) -> None:
    """The objective's GRF-rate regularisation equals the weight times the sum over the point
    intervals of (dGRF / BW)^2 / dt, computed here from the consistent guess's own GRF (the
    forward integration) and the mesh times, on a Radau mesh (unequal point spacing)."""
    from histmuscle.collocation.guess import consistent_guess
    from histmuscle.collocation.model import G
    from histmuscle.collocation.transcription import mesh_of

    post = standing_posture()
    nodes, T, w = 5, 0.2, 3e-5
    mesh = mesh_of(nodes, "radau2")
    ug = np.tile(np.linspace(0.05, 0.6, mesh.n_points)[None, :], (13, 1))
    g = consistent_guess(cm, ug, T, post, scheme="radau2")
    f = {}
    for weight in (0.0, w):
        nlp = build_jump(
            cm, n_nodes=nodes, guess=g, T_bounds=(0.1, 1.0), scheme="radau2", grf_rate_weight=weight
        )
        f[weight] = float(ca.Function("f", [nlp.problem["x"]], [nlp.problem["f"]])(nlp.w0))
    rate = np.diff(g["grf"], axis=1) / (cm.mass_kg * G) / (T * np.diff(mesh.tau))
    expected = w * np.sum(rate**2 * T * np.diff(mesh.tau))
    assert expected > 1e-6  # the guess's GRF changes: the test can fail
    assert f[w] - f[0.0] == pytest.approx(expected, rel=1e-6)


def test_a_warm_start_keeps_the_standing_posture_of_its_run(tmp_path) -> None:
    """A `jump` output's best_posture.json (or a `collocate` output's posture.json) sets the
    collocation's initial posture, so both solvers start the same jump; none: the default."""
    import json

    from histmuscle.collocation.run import _posture_args

    assert _posture_args(None) == {} and _posture_args(tmp_path) == {}
    (tmp_path / "best_posture.json").write_text(
        json.dumps({"hip_flexion_rad": 0.13, "knee_flexion_rad": 0.24})
    )
    assert _posture_args(tmp_path) == {"hip_flexion_rad": 0.13, "knee_flexion_rad": 0.24}
    (tmp_path / "posture.json").write_text(json.dumps({"knee_flexion_rad": 0.3}))
    assert _posture_args(tmp_path) == {"knee_flexion_rad": 0.3}


def test_collocate_runs_the_first_order_presolve_then_radau(
    cm: CollocationModel, default_jump, tmp_path
) -> None:
    """The default pipeline on a tiny mesh (a few IPOPT iterations, the plumbing only): the
    first-order problem on the same nodes is solved into ``first_order/``, the radau2 problem
    starts from its solution (interpolated to 2 * nodes - 1 points) with the pure predictive
    stage, and the standing posture of the warm start's run is kept."""
    import json

    from histmuscle.collocation.run import (
        CONTINUATION_FROM_SOLUTION,
        CollocationOptions,
        collocate_to_dir,
    )

    run = default_jump[0]
    (run / "best_posture.json").write_text(
        json.dumps({"hip_flexion_rad": 0.15, "knee_flexion_rad": 0.25})
    )
    out = tmp_path / "colloc"
    s = collocate_to_dir(
        "hill",
        6,
        out,
        CollocationOptions(warm_start_dir=run, max_iter=3, replay_solution=False),
        cm=cm,
    )
    assert s["scheme"] == "radau2" and s["points"] == 11 and s["nodes"] == 6
    assert s["first_order"]["scheme"] == ["trapezoidal", "backward_euler"]
    assert [st["beta"] for st in s["continuation"]] == list(CONTINUATION_FROM_SOLUTION)
    assert s["warm_start"].startswith(f"solution in {out / 'first_order'}")
    for d in (out, out / "first_order"):
        assert json.loads((d / "posture.json").read_text())["knee_flexion_rad"] == 0.25
        with np.load(d / "solution.npz") as z:
            assert z["q"].shape[1] == (11 if d == out else 6)
    assert s["standing_posture"] == {"hip_flexion_rad": 0.15, "knee_flexion_rad": 0.25}


def test_collocate_checkpoints_and_resumes_where_it_stopped(
    cm: CollocationModel, default_jump, tmp_path, monkeypatch
) -> None:
    """An interrupted run (Ctrl-C arrives as a KeyboardInterrupt) leaves OUT/checkpoint.npz;
    ``resume=True`` solves only the unfinished stage, from exactly the saved iterate, and
    removes the checkpoint once the results are written; a checkpoint of another problem is
    refused by name."""
    from histmuscle.collocation import run, solver
    from histmuscle.collocation.run import CHECKPOINT_FILE, CONTINUATION_FROM_RUN

    src = default_jump[0]
    out = tmp_path / "colloc"
    args = dict(warm_start_dir=src, scheme="first_order", max_iter=8, replay_solution=False)
    monkeypatch.setattr(run, "CHECKPOINT_EVERY", 2)
    save, saved = run._save_checkpoint, []

    def save_then_interrupt(path, fingerprint, state):
        save(path, fingerprint, state)
        saved.append({"stage": state["stage"], "w": state["w"].copy()})
        if [z["stage"] for z in saved].count(1) == 3:  # stage 1's iteration 2
            raise KeyboardInterrupt

    monkeypatch.setattr(run, "_save_checkpoint", save_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run.collocate_to_dir("hill", 6, out, CollocationOptions(**args), cm=cm)
    assert (out / CHECKPOINT_FILE).exists() and not (out / "summary.json").exists()
    assert len(CONTINUATION_FROM_RUN) == 2 and saved[-1]["stage"] == 1

    monkeypatch.setattr(run, "_save_checkpoint", save)
    calls = []
    real_solve = solver.solve

    def spy(nlp, w0=None, p=None, lam0=None, **kw):
        calls.append((np.array(w0), p, lam0))
        return real_solve(nlp, w0=w0, p=p, lam0=lam0, **kw)

    monkeypatch.setattr(solver, "solve", spy)
    s = run.collocate_to_dir("hill", 6, out, CollocationOptions(resume=True, **args), cm=cm)
    assert len(calls) == 1  # stage 0 is not solved again
    assert np.array_equal(calls[0][0], saved[-1]["w"]) and calls[0][1] == 0.0
    assert calls[0][2] is not None  # mid-stage: its multipliers too
    assert s["resumed_from"]["stage"] == 1
    assert [z["beta"] for z in s["continuation"]] == list(CONTINUATION_FROM_RUN)
    assert (out / "summary.json").exists() and not (out / CHECKPOINT_FILE).exists()

    np.savez(
        out / CHECKPOINT_FILE,
        w=calls[0][0],
        stage=1,
        objective=0.0,
        log="[]",
        fingerprint="another problem",
    )
    with pytest.raises(ValueError, match="another problem"):
        run.collocate_to_dir("hill", 6, out, CollocationOptions(resume=True, **args), cm=cm)


def test_resume_reuses_a_finished_first_order_presolve(
    cm: CollocationModel, default_jump, tmp_path, monkeypatch
) -> None:
    """Interrupted in the radau2 stage, the default pipeline resumes there: the finished
    first-order presolve (its files and summary) is not solved again."""
    from histmuscle.collocation import run
    from histmuscle.collocation.run import CHECKPOINT_FILE

    src = default_jump[0]
    out = tmp_path / "colloc"
    args = dict(warm_start_dir=src, max_iter=3, replay_solution=False)
    save = run._save_checkpoint

    def interrupt_in_radau(path, fingerprint, state):
        save(path, fingerprint, state)
        if path.parent == out:
            raise KeyboardInterrupt

    monkeypatch.setattr(run, "_save_checkpoint", interrupt_in_radau)
    with pytest.raises(KeyboardInterrupt):
        run.collocate_to_dir("hill", 6, out, CollocationOptions(**args), cm=cm)
    fo = out / "first_order"
    assert (fo / "summary.json").exists() and not (fo / CHECKPOINT_FILE).exists()
    assert (out / CHECKPOINT_FILE).exists()
    stamp = (fo / "summary.json").stat().st_mtime_ns
    monkeypatch.setattr(run, "_save_checkpoint", save)
    s = run.collocate_to_dir("hill", 6, out, CollocationOptions(resume=True, **args), cm=cm)
    assert s["scheme"] == "radau2" and s["resumed_from"]["stage"] == 0
    assert s["first_order"]["scheme"] == ["trapezoidal", "backward_euler"]
    assert (fo / "summary.json").stat().st_mtime_ns == stamp  # not solved again
    assert not (out / CHECKPOINT_FILE).exists()


def test_tracking_runs_as_one_stage_without_parameter(
    cm: CollocationModel, default_jump, tmp_path
) -> None:
    """``track_dir`` solves the tracking NLP (one stage, no continuation parameter; the
    plumbing on a tiny mesh) and reports its tracking errors; no checkpoint is left."""
    from histmuscle.collocation.run import CHECKPOINT_FILE, CollocationOptions, collocate_to_dir

    src = default_jump[0]
    out = tmp_path / "track"
    s = collocate_to_dir(
        "hill",
        6,
        out,
        CollocationOptions(track_dir=src, scheme="first_order", max_iter=3, replay_solution=False),
        cm=cm,
    )
    assert s["mode"] == "track" and "continuation" not in s and s["iterations"] == 3
    assert np.isfinite(s["track_hip_height_rmse_m"]) and s["track_dir"] == str(src)
    assert (out / "summary.json").exists() and not (out / CHECKPOINT_FILE).exists()


def test_collocation_plugin_scales_the_smooth_widths_only() -> None:
    """The smooth plugin's widths times the scale (default SMOOTHING_SCALE); a scale for a
    plugin without widths, or a non-positive one, is refused by name."""
    from histmuscle.collocation.run import SMOOTHING_SCALE, collocation_plugin
    from histmuscle.muscles.hill_fd_fe_smooth import SMOOTHING_DEFAULTS

    default = collocation_plugin("hill_fd_fe_smooth")
    for k, v in SMOOTHING_DEFAULTS.items():
        assert default.options[k] == pytest.approx(SMOOTHING_SCALE * v)
    assert (
        collocation_plugin("hill_fd_fe_smooth", 1.0).options["smooth_length_width"]
        == SMOOTHING_DEFAULTS["smooth_length_width"]
    )
    assert collocation_plugin("hill").name == "hill"
    with pytest.raises(ValueError, match="'hill' has no smoothing widths"):
        collocation_plugin("hill", 2.0)
    with pytest.raises(ValueError, match="positive"):
        collocation_plugin("hill_fd_fe_smooth", 0.0)


def test_default_scheme_is_radau_without_history_states() -> None:
    from histmuscle.collocation.run import (
        DEFAULT_SCHEME,
        FIRST_ORDER_SCHEME,
        HISTORY_HESSIAN_SHIFT,
        collocation_plugin,
        default_hessian_shift,
        default_paths,
        default_scheme,
    )

    assert default_scheme(collocation_plugin("hill")) == DEFAULT_SCHEME
    assert default_scheme(collocation_plugin("hill_fd_fe_smooth")) == FIRST_ORDER_SCHEME
    assert default_paths(collocation_plugin("hill")) == "exact"
    assert default_paths(collocation_plugin("hill_fd_fe_smooth")) == "surrogate"
    assert default_hessian_shift(collocation_plugin("hill")) == 0.0
    smooth = collocation_plugin("hill_fd_fe_smooth")
    assert default_hessian_shift(smooth) == HISTORY_HESSIAN_SHIFT > 0
    from histmuscle.collocation.transcription import block_schemes

    assert block_schemes("first_order", None) == block_schemes(FIRST_ORDER_SCHEME, None)


@pytest.mark.parametrize("option", ["warm_start_dir", "track_dir"])
def test_collocate_names_a_missing_run_folder(tmp_path, option):
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir

    with pytest.raises(FileNotFoundError, match=f"{option} .*missing: no such folder"):
        collocate_to_dir(
            "hill", 6, tmp_path / "out", CollocationOptions(**{option: tmp_path / "missing"})
        )
    assert not (tmp_path / "out").exists()  # refused before writing anything


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"hessian_shift": -0.01}, "hessian_shift must be finite and >= 0"),
        ({"hessian_shift": float("inf")}, "hessian_shift must be finite and >= 0"),
        ({"hessian_shift": 0.01, "hessian": "limited-memory"}, "applies to the exact Hessian"),
    ],
)
def test_collocate_refuses_a_bad_hessian_shift(tmp_path, kwargs, message):
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir

    with pytest.raises(ValueError, match=message):
        collocate_to_dir("hill", 6, tmp_path / "out", CollocationOptions(**kwargs))
    assert not (tmp_path / "out").exists()  # refused before writing anything


def test_solve_refuses_a_shift_without_the_structured_exact_hessian(cm: CollocationModel):
    nlp = build_standing(cm, n_nodes=4, duration_s=0.1)
    with pytest.raises(ValueError, match="structured exact Hessian only"):
        solve(nlp, max_iter=1, hessian="limited-memory", hessian_shift=0.01)


# -- force-plate targets, bounds, objectives ---------------------------------------------------


def test_excitation_cap_and_trunk_pitch_bound_the_variables(cm: CollocationModel) -> None:
    """``max_excitation`` is every excitation's upper bound; ``trunk_pitch_bounds_rad`` bounds
    the trunk's pitch relative to standing at every node but the fixed first one."""
    post = standing_posture()
    nlp = build_jump(cm, n_nodes=6, max_excitation=0.9, trunk_pitch_bounds_rad=(-0.8, 0.1))
    _, Qlo, *_ = (np.array(z) for z in nlp.unpack(nlp.lbw))
    _, Qhi, _, _, _, Uhi, _ = (np.array(z) for z in nlp.unpack(nlp.ubw))
    assert np.allclose(Uhi, 0.9)
    rz = cm.body.coordinate_names.index("trunk_rz")
    assert np.allclose(Qlo[rz, 1:], post.q[rz] - 0.8) and np.allclose(Qhi[rz, 1:], post.q[rz] + 0.1)
    free = build_jump(cm, n_nodes=6)
    assert np.allclose(np.array(free.unpack(free.ubw)[5]), 1.0)
    with pytest.raises(ValueError, match="max_excitation"):
        build_jump(cm, n_nodes=6, max_excitation=0.0)


def test_flight_height_objective_leaves_out_the_rise_before_take_off(cm: CollocationModel) -> None:
    """The two predictive objectives differ by the COM's height above standing at T; the
    default is the flight height."""
    from histmuscle.collocation.guess import consistent_guess

    post = standing_posture()
    g = consistent_guess(cm, np.full((13, 8), 0.3), 0.25, post)
    apex = build_jump(cm, n_nodes=8, guess=g, posture=post, objective="com_apex_rise")
    flight = build_jump(cm, n_nodes=8, guess=g, posture=post)  # the default
    f = [float(ca.Function("f", [n.problem["x"]], [n.problem["f"]])(n.w0)) for n in (apex, flight)]
    height, C, VC, *_ = (np.array(z) for z in apex.info["outputs"](apex.w0))
    assert f[1] - f[0] == pytest.approx(float(C[1, -1]) - post.com_y_m, abs=1e-9)
    assert abs(float(C[1, -1]) - post.com_y_m) > 1e-4  # the two differ here
    with pytest.raises(ValueError, match="objective"):
        build_jump(cm, n_nodes=8, guess=g, posture=post, objective="apex")


def _force_record(run: Path, quiet_s: float = 0.5) -> Path:
    """A run's vertical GRF written as a force plate records it (quiet standing first)."""
    from histmuscle.io.run_dir import read_columns as read_csv

    grf = read_csv(run / "grf.csv")
    t0 = np.arange(0.0, quiet_s, 0.002)
    t = np.concatenate([t0, quiet_s + grf["time_s"]])
    f = np.concatenate([np.full(t0.size, grf["fy_N"][0]), grf["fy_N"]])
    path = run / "force_record.csv"
    np.savetxt(path, np.column_stack([t, f]), delimiter=",", header="time_s,fz_N", comments="")
    return path


def test_a_force_plate_target_of_a_run_gives_its_grf_and_com_back(
    cm: CollocationModel, default_jump
) -> None:
    """The reference of a run's own force record, its onset placed where the run's is, is the
    run's vertical GRF and COM height (the COM from the GRF by impulse-momentum)."""
    from histmuscle.collocation.run import reference_from_target
    from histmuscle.io.force_plate import GrfTarget, movement_onset_index
    from histmuscle.io.run_dir import read_columns as read_csv

    run, summary = default_jump
    target = GrfTarget.from_force_record(_force_record(run))
    grf, kin = read_csv(run / "grf.csv"), read_csv(run / "kinematics.csv")
    weight = cm.mass_kg * 9.81
    onset = grf["time_s"][movement_onset_index(grf["time_s"], grf["fy_N"] / weight)]
    ref = reference_from_target(target, cm, 40, float(onset))
    assert ref["T"] == pytest.approx(summary["takeoff_time_s"], abs=0.003)
    inside = ref["time_s"] < ref["T"] - 0.01
    sim = np.interp(ref["time_s"], grf["time_s"], grf["fy_N"])
    assert np.max(np.abs(ref["grf"][1] - sim)[inside]) / weight < 0.02
    com = np.interp(ref["time_s"], kin["time_s"], kin["com_y_m"]) - kin["com_y_m"][0]
    assert np.max(np.abs(ref["com_rise_m"] - com)[inside]) < 2e-3
    assert np.all(np.isnan(ref["q"])) and np.all(np.isnan(ref["grf"][0]))
    with pytest.raises(ValueError, match="onset_s"):
        reference_from_target(target, cm, 40, 0.5)


def test_collocate_tracks_a_force_plate_target_and_replays_it(
    cm: CollocationModel, default_jump, tmp_path
) -> None:
    """``track_target``: one tracking stage over [0, onset + take-off] with the take-off
    constraint, reporting GRF and COM errors (no joint angles); ``replay_to_dir`` then drives
    any plugin with the solution's excitations, held as the NLP sees them."""
    from histmuscle.collocation.run import CollocationOptions, collocate_to_dir, replay_to_dir
    from histmuscle.io.force_plate import GrfTarget
    from histmuscle.io.run_dir import read_columns as read_csv

    run, _ = default_jump
    target = GrfTarget.from_force_record(_force_record(run)).scaled(0.8)
    out = tmp_path / "track"
    s = collocate_to_dir(
        "hill",
        6,
        out,
        CollocationOptions(
            track_target=target,
            target_onset_s=0.05,
            warm_start_dir=run,
            scheme="first_order",
            max_iter=3,
            replay_solution=False,
            max_excitation=0.9,
        ),
        cm=cm,
    )
    assert s["mode"] == "track" and s["takeoff_time_s"] == pytest.approx(0.05 + target.takeoff_s)
    assert np.isfinite(s["track_grf_rmse_bw"]) and np.isfinite(s["track_com_height_rmse_m"])
    assert "track_joint_angle_rmse_deg" not in s and s["track_target"]["scale"] == 0.8
    mus = read_csv(out / "muscles.csv")
    assert mus["vas_lat_r_excitation"].max() <= 0.9 + 1e-9
    traj = replay_to_dir(out, "hill_fd", tmp_path / "replay")
    assert traj.muscle_model == "hill_fd" and (tmp_path / "replay" / "summary.json").is_file()
    replayed = read_csv(tmp_path / "replay" / "muscles.csv")
    # at the nodes (after the first) the replay's excitation is the solution's
    u = np.interp(mus["time_s"][1:] - 1e-9, replayed["time_s"], replayed["vas_lat_r_excitation"])
    assert np.allclose(u, mus["vas_lat_r_excitation"][1:], atol=0.02)
    with pytest.raises(ValueError, match="not both"):
        collocate_to_dir(
            "hill", 6, tmp_path / "x", CollocationOptions(track_target=target, track_dir=run), cm=cm
        )


def test_a_solve_does_not_depend_on_blas_threads(printed_with_blas_threads) -> None:
    """IPOPT (MUMPS on CasADi's OpenBLAS) run with 1 or 2 BLAS threads takes the same path to
    the same optimum (its rounding, and so its path among this NLP's many optima, otherwise
    follows the thread count: 97 iterations with 2 threads, 203 with 1)."""
    code = (
        "from histmuscle.collocation.model import CollocationModel;"
        "from histmuscle.collocation.transcription import build_standing;"
        "from histmuscle.collocation.solver import solve_continuation as s;"
        "nlp=build_standing(CollocationModel('hill'),n_nodes=8,duration_s=0.15);"
        "r,_=s(nlp,(None,),max_iter=500,tol=1e-4,extra={'constr_viol_tol':1e-6});"
        "print(r.iterations, float(r.objective).hex())"
    )
    out = printed_with_blas_threads(code)
    assert out["1"] == out["2"], out


@pytest.mark.parametrize(
    "options, message",
    [
        ({"hessian": "bfgs"}, "hessian must be"),
        ({"max_iter": 0}, "max_iter must be a positive integer"),
        ({"tol": -1.0}, "tol must be positive"),
        ({"max_excitation": 1.5}, "max_excitation must be in"),
        ({"objective": "fastest"}, "objective must be one of"),
        ({"grf_rate_weight": float("nan")}, "grf_rate_weight must be >= 0"),
    ],
)
def test_collocation_options_are_validated_when_made(options, message):
    with pytest.raises(ValueError, match=message):
        CollocationOptions(**options)
    # a valid change of a valid set is validated again
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(CollocationOptions(), **options)


def test_a_collocation_reports_its_progress(
    cm: CollocationModel, default_jump: tuple, tmp_path: Path, monkeypatch, capsys
) -> None:
    """With ``progress``, a line per PROGRESS_EVERY IPOPT iterations of each stage, naming the
    stage and the iteration; the count matches the iterations the solve reports."""
    from histmuscle.collocation import run

    monkeypatch.setattr(run, "CHECKPOINT_EVERY", 2)
    monkeypatch.setattr(run, "PROGRESS_EVERY", 4)
    options = CollocationOptions(
        warm_start_dir=default_jump[0],
        scheme="first_order",
        max_iter=9,
        replay_solution=False,
        progress=True,
    )
    s = run.collocate_to_dir("hill", 6, tmp_path / "c", options, cm=cm)
    lines = [x for x in capsys.readouterr().err.splitlines() if "IPOPT stage" in x]
    expected = [
        f"stage {i + 1}/{len(s['continuation'])}: iteration {k}"
        for i, stage in enumerate(s["continuation"])
        for k in range(4, stage["iterations"] + 1, 4)
    ]
    assert expected and [x.split("IPOPT ")[1].split(" (")[0] for x in lines] == expected
