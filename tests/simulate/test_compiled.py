"""The compiled engine (CasADi graph + CVODES through scikit-sundae) against the
Pinocchio/numpy reference engine."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from histmuscle.model.contact import contact_dynamics
from histmuscle.model.excitations import ExcitationPattern
from histmuscle.model.jumper_model import JumperModel
from histmuscle.model.paths import path_kinematics
from histmuscle.model.posture import standing_posture
from histmuscle.muscles.hill_fd_fe import AFTER_STRETCH, DESCENDING
from histmuscle.simulate.compiled import _Buffered, compiled_jumper
from histmuscle.simulate.jumper import DEFAULT_EXCITATIONS, Jumper, simulate
from histmuscle.simulate.results import _numpy_outputs


@pytest.fixture(scope="module")
def posture():
    return standing_posture()


@pytest.fixture(scope="module")
def pattern():
    return ExcitationPattern.from_json(DEFAULT_EXCITATIONS)


def test_state_function_equals_the_function_and_returns_new_arrays():
    t, y, p, c = ca.SX.sym("t"), ca.SX.sym("y", 3), ca.SX.sym("p", 2), ca.SX.sym("c")
    f = ca.Function("f", [t, y, p, c], [ca.vertcat(t * y, ca.dot(p, p) + c)])
    call = _Buffered(f).state_function()
    rng = np.random.default_rng(1)
    args = [
        (float(rng.normal()), rng.normal(size=3), rng.normal(size=2), float(rng.normal()))
        for _ in range(2)
    ]
    first = call(*args[0])
    second = call(*args[1])
    for a, got in zip(args, (first, second), strict=True):  # the first result not overwritten
        np.testing.assert_array_equal(got, np.array(f(*a)).ravel())
    with pytest.raises(ValueError):
        call(0.0, np.zeros(4), np.zeros(2), 0.0)  # a state of the wrong size


def _random_state(j: Jumper, y0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    y = y0.copy()
    y[: j.model.nq] += rng.normal(0.0, 0.05, j.model.nq)
    y[j.model.nq : j.model.nq + j.model.nv] = rng.normal(0.0, 1.0, j.model.nv)
    n = j.model.n_mtu
    x = j.model.layout.unpack(y[j.model.nq + j.model.nv :])
    x["activation"] = rng.uniform(0.02, 1.0, n)
    x["fibre_length"] = x["fibre_length"] * rng.uniform(0.97, 1.03, n)
    for k in j.model.plugin.history_states:
        x[k] = rng.uniform(0.0, 0.05, n)
    y[j.model.nq + j.model.nv :] = j.model.layout.pack(x)
    return y


def _random_discrete(j: Jumper, d0: dict, rng: np.random.Generator) -> dict:
    """hill_fd_fe: every phase and limb, stretches in progress or ended; else ``d0``."""
    d = {k: v.copy() for k, v in d0.items()}
    if "fe_phase" in d:
        n = j.model.n_mtu
        d["fe_phase"] = rng.integers(0, 3, n).astype(float)
        d["fe_limb"] = rng.integers(0, 3, n).astype(float)
        d["fe_start_length_m"] = 0.9 * j.model.paths.table.tendon_slack_m
        d["fe_stretch_end"] = rng.uniform(0.0, 0.2, n)
        d["fe_end_time_s"] = np.full(n, 0.1)
        d["fe_amp"] = rng.uniform(0.0, 0.05, n)
        assert np.any(d["fe_phase"] == AFTER_STRETCH) and np.any(d["fe_limb"] == DESCENDING)
    return d


@pytest.mark.parametrize("plugin", ["hill", "hill_fd", "hill_fd_fe", "hill_fd_fe_smooth"])
def test_compiled_rhs_equals_pinocchio_rhs(plugin, posture, pattern):
    rng = np.random.default_rng(3)
    j = Jumper(plugin, pattern)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    for _ in range(3):
        y = _random_state(j, y0, rng)
        d = _random_discrete(j, d0, rng)
        t = float(rng.uniform(0.0, 0.8))
        ref = j.rhs(t, y, d)
        got = np.array(c.rhs(t, y, c.parameters(d, pattern))).ravel()
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("plugin", ["hill", "hill_fd_fe"])
def test_recorded_outputs_from_the_graph_equal_the_pinocchio_pass(plugin, posture, pattern):
    """What a Trajectory records per sample (forces, FE, FD, GRF per foot and its centre of
    pressure, COM and its velocity and acceleration) from the graph equals the numpy /
    Pinocchio evaluation at the standing state and at random ones."""
    rng = np.random.default_rng(5)
    j = Jumper(plugin, pattern)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    sides = [j.model.contact.indices(f"_{side}") for side in ("r", "l")]
    states = [(0.0, y0, d0)] + [
        (float(rng.uniform(0.0, 0.8)), _random_state(j, y0, rng), _random_discrete(j, d0, rng))
        for _ in range(3)
    ]
    standing = _numpy_outputs(j, sides, *states[0])
    assert np.all(standing["grf_feet_N"][:, 1] > 100.0)  # both feet loaded: centres of pressure
    for t, y, d in states:
        ref = _numpy_outputs(j, sides, t, y, d)
        got = c.outputs_at(t, y, c.parameters(d, pattern))
        assert got.keys() == ref.keys()
        for k in ref:
            r = np.asarray(ref[k], dtype=float)
            g = np.reshape(got[k], r.shape)
            np.testing.assert_allclose(
                g, r, rtol=1e-9, atol=1e-9 * max(np.abs(r).max(), 1.0), err_msg=k
            )


def test_probe_equals_pinocchio_kinematics(posture, pattern):
    rng = np.random.default_rng(4)
    j = Jumper("hill", pattern)
    y0, _ = j.initial_state(posture.q)
    y = _random_state(j, y0, rng)
    y[1] -= 0.01  # press the feet into the ground: contact forces on
    q, v = y[: j.model.nq], y[j.model.nq : j.model.nq + j.model.nv]
    L, Ld, fy, com_y, vcom_y = compiled_jumper(j.model, j.pattern).probe(y)
    pin.computeJointJacobians(j.model.pin_model, j.data, q)
    kin = path_kinematics(j.model.paths, j.data, q, v)
    np.testing.assert_allclose(L, kin.L, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Ld, kin.Ld, rtol=0, atol=1e-11)
    cs = contact_dynamics(j.model.contact, j.model.pin_model, j.data, q, v)
    assert fy > 100.0
    assert fy == pytest.approx(float(cs.forces[:, 1].sum()), rel=1e-10)
    c, vc = j.com(y)
    assert com_y == pytest.approx(c[1], abs=1e-12)
    assert vcom_y == pytest.approx(vc[1], abs=1e-11)


@pytest.mark.parametrize("plugin", ["hill_fd", "hill_fd_fe"])
def test_graph_switching_equals_numpy_switching(plugin, posture, pattern):
    """The switching functions traced into the graph (the event rows without watched events)
    equal the plugin's numpy code on Pinocchio kinematics."""
    rng = np.random.default_rng(6)
    j = Jumper(plugin, pattern)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    assert c.has_switching
    switching = c.roots_function(0)
    ys = [_random_state(j, y0, rng) for _ in range(5)]
    ts = rng.uniform(0.0, 0.8, len(ys))
    for t, y in zip(ts, ys):
        for d in (d0, _random_discrete(j, d0, rng)):  # hill_fd_fe holds rows by phase
            np.testing.assert_allclose(
                switching(float(t), y, c.parameters(d, pattern)),
                j.switching(float(t), y, d),
                rtol=1e-10,
                atol=1e-12,
            )


@pytest.mark.parametrize("plugin", ["hill", "hill_fd_fe_smooth"])
def test_plugins_without_events_have_no_graph_switching(plugin, pattern):
    assert not compiled_jumper(JumperModel.build(plugin), pattern).has_switching


def test_tree_ltdl_solve_equals_dense_solve(posture):
    import casadi as ca

    from histmuscle.model.symbolic_body import SymbolicBody

    j = Jumper("hill", None)
    sb = SymbolicBody(j.model.body)
    q = sb.q_symbol
    b = ca.SX.sym("b", j.model.nv, 2)
    f = ca.Function("f", [q, b], [sb.solve_mass_matrix(sb.mass_matrix(q), b)])
    rng = np.random.default_rng(5)
    for _ in range(3):
        qq = posture.q + rng.normal(0.0, 0.3, j.model.nq)
        bb = rng.normal(0.0, 10.0, (j.model.nv, 2))
        M = pin.crba(j.model.pin_model, j.data, qq)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(
            np.array(f(qq, bb)), np.linalg.solve(M, bb), rtol=1e-9, atol=1e-9
        )


def test_engines_agree_on_the_default_jump(posture, pattern):
    """Same jump (to the apex) with the compiled engine at its default tolerance and the
    reference engine."""
    runs = {}
    for engine in ("sundials", "pinocchio"):
        j = Jumper("hill", pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[engine] = simulate(j, y0, d0, 1.0, engine=engine, standing_com_y_m=posture.com_y_m)
    a, b = runs["sundials"], runs["pinocchio"]
    assert a.takeoff_time_s is not None and b.takeoff_time_s is not None
    assert a.takeoff_time_s == pytest.approx(b.takeoff_time_s, abs=2e-3)
    n = min(a.time_s.size, b.time_s.size) - 1  # the last row is the apex itself
    np.testing.assert_array_equal(a.time_s[:n], b.time_s[:n])
    assert np.max(np.linalg.norm(a.com_m[:n] - b.com_m[:n], axis=1)) < 1e-3
    assert a.summary()["jump_height_m"] == pytest.approx(b.summary()["jump_height_m"], abs=1e-3)
    assert a.n_rhs > 0 and a.n_jac > 0


def test_compiled_engine_keeps_a_symmetric_jump_symmetric(posture, pattern):
    """Both legs share the excitations and start alike: the compiled graph evaluates the two
    legs by the same operations, so at every state of the default jump made symmetric (the
    mean of the legs) its right-hand side is symmetric to the last bit (a rewrite that broke
    this, the root dropped from the path lengths, let rounding grow to 1e-3 rad/s by take-off,
    and the one-leg collocation refused the jump as a warm start). The integration itself
    parts the legs by the sparse LU's rounding only (~5e-7 rad by take-off)."""
    j = Jumper("hill", pattern)
    y0, d0 = j.initial_state(posture.q)
    tr = simulate(j, y0, d0, 1.0, engine="sundials", standing_com_y_m=posture.com_y_m)
    names = list(j.model.body.coordinate_names)
    mirror_q = np.arange(j.model.nq)
    for i, n in enumerate(names):
        if n.endswith(("_l", "_r")):
            mirror_q[i] = names.index(n[:-2] + ("_r" if n.endswith("_l") else "_l"))
    mtu = list(j.model.paths.table.names)
    mirror_m = np.array([mtu.index(n[:-2] + ("_l" if n.endswith("_r") else "_r")) for n in mtu])
    assert np.count_nonzero(mirror_q != np.arange(j.model.nq)) == 10 and len(mtu) == 50
    up = tr.time_s <= tr.takeoff_time_s
    assert np.max(np.abs(tr.q[up] - tr.q[up][:, mirror_q])) < 1e-5
    c = compiled_jumper(j.model, j.pattern)
    p = c.parameters(d0, pattern)
    mirror_x = np.concatenate([mirror_m, mirror_m + j.model.n_mtu])  # activation, fibre length
    assert j.model.layout.names == ("activation", "fibre_length")
    for k in range(0, tr.time_s.size, 5):
        q, v = (0.5 * (z[k] + z[k][mirror_q]) for z in (tr.q, tr.v))
        a, lm = (0.5 * (z[k] + z[k][mirror_m]) for z in (tr.activation, tr.fibre_length_m))
        x = j.model.layout.pack({"activation": a, "fibre_length": lm / j.model.params.l_opt_m})
        ydot = c.rhs_at(float(tr.time_s[k]), np.concatenate([q, v, x]), p)
        acc, xdot = ydot[j.model.nq : j.model.nq + j.model.nv], ydot[j.model.nq + j.model.nv :]
        np.testing.assert_array_equal(acc, acc[mirror_q])
        np.testing.assert_array_equal(xdot, xdot[mirror_x])


def test_engines_agree_with_discrete_history_events(posture, pattern):
    runs = {}
    for engine in ("sundials", "pinocchio"):
        j = Jumper("hill_fd_fe", pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[engine] = simulate(j, y0, d0, 0.45, engine=engine, stop_at_apex=False)
    a, b = runs["sundials"], runs["pinocchio"]
    assert b.n_discrete_events > 5 and b.fe_N.max() > 10.0
    assert abs(a.n_discrete_events - b.n_discrete_events) <= 2
    assert np.max(np.linalg.norm(a.com_m - b.com_m, axis=1)) < 1e-3
    # FE jumps at limb switches: a sample that falls between the two engines' event times
    # (which differ by far less than an output interval) differs by the jump; all others agree
    off = np.abs(a.fe_N - b.fe_N) > 0.5
    assert off.sum() <= 2 * max(a.n_discrete_events, 1) and off.mean() < 1e-3
    assert np.median(np.abs(a.fe_N - b.fe_N)[b.fe_N > 1.0]) < 0.05


def test_graph_jacobian_equals_finite_differences(posture, pattern):
    """The graph's sparse Jacobian (engine "sundials") against central differences of its
    right-hand side, column by column, at random states and discrete states."""
    rng = np.random.default_rng(8)
    j = Jumper("hill_fd_fe", pattern)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    S = c.jacobian_sparsity()
    for _ in range(2):
        y, d = _random_state(j, y0, rng), _random_discrete(j, d0, rng)
        y[1] -= 0.005  # feet in contact
        t, p = float(rng.uniform(0.0, 0.8)), c.parameters(d, pattern)
        J = S.copy()
        J.data = c.jacobian_at(t, y, p)
        J = J.toarray()
        fd = np.empty_like(J)
        for k in range(y.size):
            h = 1e-6 * max(1.0, abs(y[k]))
            e = np.zeros_like(y)
            e[k] = h
            fd[:, k] = (c.rhs_at(t, y + e, p) - c.rhs_at(t, y - e, p)) / (2.0 * h)
        scale = np.abs(fd).max(axis=0, keepdims=True) + 1.0
        assert np.max(np.abs(J - fd) / scale) < 1e-4  # differencing error ~1e-5


def test_event_rows_in_one_call_equal_the_event_functions(posture, pattern):
    """The sundials engine's root function (switching rows and watched events in one graph
    call) against the plugin's numpy switching functions on Pinocchio kinematics and the
    numpy take-off, apex and collapse functions, at random states and discrete states."""
    rng = np.random.default_rng(11)
    j = Jumper("hill_fd_fe", pattern)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    floor = posture.com_y_m - 0.3
    watched = j.events(True, collapse_below_m=floor)
    roots = c.roots_function(len(watched), floor)
    for k in range(4):
        y, d = _random_state(j, y0, rng), _random_discrete(j, d0, rng)
        y[1] -= 0.005 if k % 2 else -0.5  # feet in contact, or airborne (apex row live)
        t = float(rng.uniform(0.0, 0.8))
        want = np.concatenate([j.switching(t, y, d), [g(t, y, d) for g in watched]])
        got = roots(t, y, c.parameters(d, pattern))
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)
    # standing in equilibrium: the take-off row is body weight less the 1 N threshold
    weight = pin.computeTotalMass(j.model.pin_model) * 9.81
    assert roots(0.0, y0, c.parameters(d0, pattern))[-3] == pytest.approx(weight - 1.0, rel=0.01)
    assert c.roots_function(2)(0.1, y0, c.parameters(d0, pattern)).size == want.size - 1


def test_sundials_holds_its_openmp_runtime_to_one_thread():
    """scikit-sundae's bundled OpenMP runtime, loaded through histmuscle, runs one thread
    (its default team spun on every core), and the caller's OMP_NUM_THREADS is left as it
    was. In a fresh interpreter, so that the library loads here."""
    import subprocess
    import sys

    code = """
import ctypes, os
os.environ["OMP_NUM_THREADS"] = "2"
from histmuscle.simulate.hybrid import _sksundae
_sksundae()
libs = {line.split()[-1] for line in open("/proc/self/maps") if "libgomp" in line}
mine = [p for p in libs if "sundae" in p]
assert mine, libs
print(ctypes.CDLL(mine[0]).omp_get_max_threads(), os.environ["OMP_NUM_THREADS"])
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == ["1", "2"]


def test_held_switching_rows_change_nothing_but_the_crossings(posture, pattern):
    """hill_fd_fe holds the switching rows that cannot change its state at a constant sign;
    with every row live the default jump is the same to the integration tolerance (the
    restarts fall on other steps), with many more crossings to locate."""
    from histmuscle.muscles.hill_fd_fe import HillFDFE

    class AllRowsLive(HillFDFE):
        def switching_functions(self, m, p, s, h, d):
            o = self.options
            tol = o["velocity_tolerance_lopt_per_s"] * m.const(p.l_opt_m)
            hy, low = o["fe_limb_hysteresis"], o["fe_ascending_limit"]
            v, lm = s.v_mtu_m_per_s, s.fibre_length
            return m.stack(
                [
                    v - tol,
                    v + tol,
                    s.activation - o["active_threshold"],
                    *(lm - e for e in (1.0 + hy, 1.0 - hy, low + hy, low - hy)),
                ]
            )

    runs = {}
    for plugin in (HillFDFE(), AllRowsLive()):
        j = Jumper(plugin, pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[type(plugin)] = simulate(
            j, y0, d0, 1.0, engine="sundials", standing_com_y_m=posture.com_y_m
        )
    held, live = runs[HillFDFE], runs[AllRowsLive]
    assert held.n_discrete_events > 20 and held.fe_N.max() > 100.0
    assert live.n_null_events > 10 * max(held.n_null_events, 1)
    n = min(held.time_s.size, live.time_s.size) - 1
    # each run's COM error against an rtol 1e-9 run: ~1e-5 m
    assert np.max(np.abs(held.com_m[:n] - live.com_m[:n])) < 3e-5
    assert np.max(np.abs(held.fe_N[:n] - live.fe_N[:n])) < 1.0
    assert held.summary()["jump_height_m"] == pytest.approx(
        live.summary()["jump_height_m"], abs=3e-5
    )


def test_sundials_engine_is_within_a_millimetre_of_a_tight_reference(posture, pattern):
    """The default jump with hill_fd_fe: the sundials engine (warm across events) at its
    default tolerance against itself at rtol 1e-9 (centre of mass, jump height, FE, events);
    most events leave the right-hand side continuous and need no restart."""
    runs = {}
    for rtol in (None, 1e-9):
        j = Jumper("hill_fd_fe", pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[rtol] = simulate(
            j, y0, d0, 1.0, engine="sundials", rtol=rtol, standing_com_y_m=posture.com_y_m
        )
    a, ref = runs[None], runs[1e-9]
    assert a.engine == "sundials" and a.apex_time_s is not None
    assert a.apex_time_s == pytest.approx(ref.apex_time_s, abs=1e-3)
    n = min(a.time_s.size, ref.time_s.size) - 1
    assert np.max(np.linalg.norm(a.com_m[:n] - ref.com_m[:n], axis=1)) < 1e-3
    assert a.summary()["jump_height_m"] == pytest.approx(ref.summary()["jump_height_m"], abs=1e-3)
    assert a.fe_N.max() == pytest.approx(ref.fe_N.max(), rel=0.02)
    assert a.n_discrete_events > 20 and a.n_restarts < 0.7 * a.n_discrete_events
    # the rows an update redefines do not cross again after a coalesced pair (24 of 53 did)
    assert a.n_null_events < 0.25 * a.n_discrete_events


def test_engine_errors(posture, pattern):
    j = Jumper("hill", lambda t: np.zeros(50))
    y0, d0 = j.initial_state(posture.q)
    with pytest.raises(ValueError, match="ExcitationPattern"):
        simulate(j, y0, d0, 0.01, engine="sundials")
    with pytest.raises(ValueError, match="unknown engine"):
        simulate(j, y0, d0, 0.01, engine="euler")
    assert not j.compilable and Jumper("hill", pattern).compilable


def test_collapse_event_stops_a_falling_body(posture):
    """No excitation: the body sinks; the terminal collapse event stops it at the floor."""
    j = Jumper("hill", ExcitationPattern.zeros())
    y0, d0 = j.initial_state(posture.q, activation=posture.activation)
    floor = posture.com_y_m - 0.2
    tr = simulate(j, y0, d0, 1.5, collapse_below_m=floor, standing_com_y_m=posture.com_y_m)
    t_c = tr.extra["collapse_time_s"]
    assert 0.0 < t_c < 1.5 and tr.time_s[-1] == t_c and tr.engine == "sundials"
    assert tr.com_m[-1, 1] == pytest.approx(floor, abs=1e-6)
    assert np.all(tr.com_m[:-1, 1] > floor)


@pytest.mark.slow
def test_jit_compiled_engine_equals_the_virtual_machine(posture, pattern, tmp_path, monkeypatch):
    """The graph compiled to C (gcc, ~2 min) integrates the same jump as CasADi's VM; a
    second process-like build loads the compiled functions from the disk cache."""
    monkeypatch.setenv("HISTMUSCLE_JIT_CACHE", str(tmp_path))
    runs = {}
    for jit in (False, True, "cached"):
        j = Jumper("hill_fd_fe", pattern)
        y0, d0 = j.initial_state(posture.q)
        runs[jit] = simulate(j, y0, d0, 0.45, stop_at_apex=False, jit=bool(jit))
    assert runs[True].engine == "sundials"  # auto, for a plugin with discrete states
    assert len(list(tmp_path.glob("*.casadi"))) == 5  # probe, rhs, Jacobian, roots, outputs
    np.testing.assert_allclose(runs[True].com_m, runs[False].com_m, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(runs["cached"].com_m, runs[True].com_m)
    assert runs[True].n_discrete_events == runs[False].n_discrete_events > 5


def test_switching_functions_that_do_not_trace_are_refused(pattern):
    """A plugin whose switching functions need numeric arrays (here a float conversion)
    instead of the namespace m: a clear error naming it when the compiled graph is built,
    not a silent fallback."""
    from histmuscle.muscles.hill_fd_fe import HillFDFE

    class NumpyOnly(HillFDFE):
        def switching_functions(self, m, p, s, h, d):
            return np.vstack([np.asarray(s.activation, dtype=float) - 0.05])

    with pytest.raises(TypeError, match="'hill_fd_fe'.*namespace m"):
        compiled_jumper(JumperModel.build(NumpyOnly()), pattern)


def test_an_excitation_cap_is_the_same_in_the_graph(posture, pattern):
    """A pattern's ``max_excitation`` caps the graph's excitations as numpy's evaluate does:
    the recorded excitations agree at times where the default pattern exceeds the cap."""
    capped = ExcitationPattern(
        pattern.groups, pattern.params, pattern.n_bursts, pattern.min_excitation, max_excitation=0.3
    )
    j = Jumper("hill", capped)
    y0, d0 = j.initial_state(posture.q)
    c = compiled_jumper(j.model, j.pattern)
    times = np.linspace(0.0, 0.8, 41)
    full = pattern.evaluate(times)
    assert full.max() > 0.3  # the cap binds somewhere
    columns = j.model.excitation_columns(capped)
    for t in times:
        got = np.asarray(c.outputs_at(float(t), y0, c.parameters(d0, capped))["excitation"])
        np.testing.assert_allclose(got, capped.evaluate(float(t))[columns], atol=1e-12)
        assert got.max() <= 0.3 + 1e-12


def test_jumpers_of_one_model_share_its_graph_and_it_goes_with_the_model(pattern):
    """The compiled graph is kept per model (not per evaluator) and holds no reference to it:
    a model no longer used releases its graphs."""
    import gc
    import weakref

    model = JumperModel.build("hill")
    a, b = Jumper(model, pattern), Jumper(model, ExcitationPattern.zeros())
    graph = compiled_jumper(a.model, a.pattern)
    assert compiled_jumper(b.model, b.pattern) is graph  # same layout: same graph
    assert compiled_jumper(JumperModel.build("hill"), pattern) is not graph
    gone = weakref.ref(graph)
    del a, b, graph, model
    gc.collect()
    assert gone() is None
