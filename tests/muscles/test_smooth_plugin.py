"""``hill_fd_fe_smooth``: the differentiable hill_fd_fe, against hill_fd_fe and the paper.

- Convergence: on the nine Herzog & Leonard (2002) ramps and a stretch-shorten cycle, the force
  RMSE between the smooth plugin and the event-driven ``hill_fd_fe`` falls monotonically as all
  widths shrink (4x, 2x, 1x the defaults) and is < 0.2 N at the defaults (cat soleus fit).
- Smoothness: across the stretch-to-shortening switch, FE and the fibre velocity (the RHS of
  the fibre-length state) of the smooth plugin are Lipschitz with a constant ~ 1/width;
  hill_fd_fe's jump (the same step at any sampling interval).
- Differentiability: CasADi Jacobians finite on a grid including the switch points, and equal
  to finite differences of the numpy equations; numpy and CasADi evaluations agree to 1e-12.
- Forward simulation: Eqs. 1a-4 after a 9 mm stretch, FE abolished by shortening, reset on
  deactivation, FE/FD >= 0.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from histmuscle.experiments.insitu import InSituMuscle, cycle_protocol, rmse, simulate_trial
from histmuscle.maths import NUMPY, casadi_namespace
from histmuscle.muscles import get, mtu_dynamics
from histmuscle.muscles.hill_fd_fe_smooth import SMOOTHING_DEFAULTS, HillFDFESmooth
from histmuscle.muscles.params import MuscleParams
from histmuscle.resources import data_file
from histmuscle.simulate.ergometer import (
    ErgometerResult,
    LengthProtocol,
    Stimulation,
    run_ergometer,
)

ca = pytest.importorskip("casadi")

PLUGIN = "hill_fd_fe_smooth"
STATES = ("activation", "fibre_length", *HillFDFESmooth.history_states)
FACTORS = (4.0, 2.0, 1.0)  # width multipliers: coarse to default


def _widths(factor: float) -> dict[str, float]:
    return {k: v * factor for k, v in SMOOTHING_DEFAULTS.items()}


# --- convergence to hill_fd_fe on the in situ protocols ------------------------------------
def _insitu_cases() -> list[tuple[str, LengthProtocol, Stimulation, float]]:
    """The nine ramps of run_protocols (lengths relative to 0 mm) and one stretch-shorten cycle."""
    with open(data_file("herzog_leonard_2002_summary.csv"), newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    cases = []
    for r in rows:
        speed, stretch = float(r["speed_mm_per_s"]), float(r["stretch_mm"])
        end, off = float(r["ramp_end_s"]), float(r["stim_off_s"])
        ramp = LengthProtocol(
            np.array([end - stretch / speed, end]), np.array([9.0 - stretch, 9.0]) * 1e-3
        )
        # Past stimulation off, so the deactivation reset is compared too.
        cases.append((f"{speed:g}mm/s-{stretch:g}mm", ramp, Stimulation(1.0, off), off + 0.3))
    assert len(cases) == 9
    cases.append(
        ("stretch_shorten-4mm", cycle_protocol("stretch_shorten", 4), Stimulation(0.5, 6.0), 6.5)
    )
    return cases


@pytest.fixture(scope="module")
def convergence_table() -> dict[str, list[float]]:
    muscle = InSituMuscle.from_json()
    table = {}
    for name, protocol, stim, t_end in _insitu_cases():
        ref = simulate_trial("hill_fd_fe", muscle, protocol, stim, t_end)
        table[name] = []
        for f in FACTORS:
            r = simulate_trial(PLUGIN, muscle, protocol, stim, t_end, **_widths(f))
            np.testing.assert_array_equal(r.time_s, ref.time_s)
            table[name].append(rmse(r.force_N, ref.force_N))
    return table


def test_smooth_approaches_hill_fd_fe_as_width_shrinks(convergence_table: dict) -> None:
    report = "\n".join(
        f"{k}: " + ", ".join(f"{e:.4f}" for e in v) for k, v in convergence_table.items()
    )
    for name, errs in convergence_table.items():
        assert errs[0] > errs[1] > errs[2], f"{name} not monotone in the width:\n{report}"
        assert errs[2] < 0.2, f"{name}: RMSE {errs[2]:.3f} N at the default width\n{report}"
    defaults = [v[2] for v in convergence_table.values()]
    assert np.mean(defaults) < 0.08, report
    # The comparison is not trivial: at 4x the widths the two models clearly differ.
    assert max(v[0] for v in convergence_table.values()) > 0.1, report


def test_sharp_limit_is_hill_fd_fe_without_limb_hysteresis() -> None:
    """Below the default width the remaining gap on limb crossings is hill_fd_fe's hysteresis
    (its limb switch sits at L = 1 +- 0.005); against a near-zero hysteresis the RMSE keeps
    falling with the width: the smooth model's sharp limit is the paper's switch at L = 1."""
    muscle = InSituMuscle.from_json()
    protocol, stim = cycle_protocol("shorten_stretch", 4), Stimulation(0.5, 6.0)  # crosses L=1
    ref = simulate_trial("hill_fd_fe", muscle, protocol, stim, 6.5, fe_limb_hysteresis=2e-4)
    errs = [
        rmse(simulate_trial(PLUGIN, muscle, protocol, stim, 6.5, **_widths(f)).force_N, ref.force_N)
        for f in (1.0, 0.5, 0.25)
    ]
    assert errs[0] > 1.5 * errs[1] > 2.25 * errs[2], errs
    assert errs[2] < 0.01, errs


# --- smoothness across the stretch-to-shortening switch ------------------------------------
@pytest.fixture(scope="module")
def switch_runs() -> dict[tuple[str, float, float], ErgometerResult]:
    """Stretch 4 mm (1.5-2.5 s) then shorten 4 mm at 4 mm/s, sampled at 1 and 0.5 ms."""
    muscle = InSituMuscle.from_json()
    cyc = cycle_protocol("stretch_shorten", 4)
    protocol = LengthProtocol(cyc.corner_times_s, cyc.corner_lengths_m + muscle.zero_length_m)
    runs = {}
    for name, factor in (("hill_fd_fe", 0.0), (PLUGIN, 1.0), (PLUGIN, 2.0)):
        opts = {**muscle.plugin_options(name), **(_widths(factor) if factor else {})}
        for dt in (1e-3, 5e-4):
            runs[(name, factor, dt)] = run_ergometer(
                get(name, **opts), muscle.params, protocol, Stimulation(0.5, 6.0), 2.65, dt_out_s=dt
            )
    return runs


def _max_step(r: ErgometerResult, column: str, scale: float = 1.0) -> float:
    """Largest change between consecutive samples in 2.4-2.65 s (switch at 2.5 s)."""
    w = r.time_s >= 2.4
    return float(np.max(np.abs(np.diff(getattr(r, column)[w] * scale))))


def test_fe_and_fibre_velocity_continuous_across_the_switch(switch_runs: dict) -> None:
    tau = SMOOTHING_DEFAULTS["smooth_reset_time_constant_s"]
    sharp_fe = [_max_step(switch_runs[("hill_fd_fe", 0.0, dt)], "fe_N") for dt in (1e-3, 5e-4)]
    sharp_v = [
        _max_step(switch_runs[("hill_fd_fe", 0.0, dt)], "fibre_velocity_m_per_s", 1e3)
        for dt in (1e-3, 5e-4)
    ]
    fe_before = switch_runs[("hill_fd_fe", 0.0, 5e-4)].fe_N
    t = switch_runs[("hill_fd_fe", 0.0, 5e-4)].time_s
    # hill_fd_fe: FE falls from FE_dyn to 0 in one sample, whatever the sampling (a jump), and
    # so the fibre velocity (the fibre-length RHS) jumps too.
    assert fe_before[(t > 2.45) & (t < 2.5)].min() > 1.0
    assert sharp_fe[1] == pytest.approx(sharp_fe[0], rel=0.02)
    assert sharp_fe[1] > 0.95 * fe_before[(t > 2.45) & (t < 2.5)].max()
    assert sharp_v[1] > 0.9 * sharp_v[0] and sharp_v[1] > 1.5  # mm/s
    for factor in (1.0, 2.0):
        steps = {
            dt: (
                _max_step(switch_runs[(PLUGIN, factor, dt)], "fe_N"),
                _max_step(switch_runs[(PLUGIN, factor, dt)], "fibre_velocity_m_per_s", 1e3),
            )
            for dt in (1e-3, 5e-4)
        }
        # Continuous: halving the sampling interval halves the largest step (Lipschitz) ...
        for k in (0, 1):
            assert 0.4 < steps[5e-4][k] / steps[1e-3][k] < 0.65, (factor, steps)
        # ... with a Lipschitz constant that scales with 1/width: FE decays no faster than
        # FE_peak / (factor * tau_reset).
        fe_peak = switch_runs[(PLUGIN, factor, 5e-4)].fe_N.max()
        assert steps[5e-4][0] / 5e-4 < 1.5 * fe_peak / (factor * tau), (factor, steps)
        assert steps[5e-4][0] < 0.3 * sharp_fe[1] and steps[5e-4][1] < 0.3 * sharp_v[1]
    # Wider is smoother.
    fe_rate = {f: _max_step(switch_runs[(PLUGIN, f, 5e-4)], "fe_N") for f in (1.0, 2.0)}
    assert fe_rate[2.0] < 0.75 * fe_rate[1.0]


# --- numpy vs CasADi, Jacobians -------------------------------------------------------------
def _params(n: int, rng: np.random.Generator) -> MuscleParams:
    return MuscleParams(
        tuple(f"m{i}" for i in range(n)),
        fmax_N=rng.uniform(20.0, 3000.0, n),
        l_opt_m=rng.uniform(0.03, 0.12, n),
        tendon_slack_m=rng.uniform(0.05, 0.4, n),
        pennation_rad=rng.uniform(0.0, 0.3, n),
        vmax_lopt_per_s=rng.uniform(3.0, 12.0, n),
    )


def _l_mtu(p: MuscleParams, lm: np.ndarray, tendon_stretch: np.ndarray) -> np.ndarray:
    width = p.l_opt_m * np.sin(p.pennation_rad)
    along = np.sqrt((lm * p.l_opt_m) ** 2 - width**2)
    return along + tendon_stretch * p.tendon_slack_m


def _casadi_function(model: HillFDFESmooth, p: MuscleParams):
    """Rates and outputs as a CasADi Function of (t, excitation, l_mtu, v_mtu, states)."""
    m, n = casadi_namespace(), p.n
    t = ca.SX.sym("t")
    u, l_mtu, v_mtu = (ca.SX.sym(k, n) for k in ("u", "l_mtu", "v_mtu"))
    x = {k: ca.SX.sym(k, n) for k in STATES}
    rates, out, _ = mtu_dynamics(m, model, p, t, u, l_mtu, v_mtu, x, {})
    r = ca.vertcat(*(rates[k] for k in STATES))
    inputs = ca.vertcat(u, l_mtu, v_mtu, *(x[k] for k in STATES))
    outs = ca.vertcat(out.tendon_force_N, out.fe_N, out.fd_N)
    return ca.Function("smooth", [t, inputs], [r, outs, ca.jacobian(r, inputs)])


def _numpy_rates(model: HillFDFESmooth, p: MuscleParams, z: np.ndarray, t: float = 0.4):
    n = p.n
    parts = z.reshape(-1, n)
    x = dict(zip(STATES, parts[3:]))
    rates, out, _ = mtu_dynamics(NUMPY, model, p, t, parts[0], parts[1], parts[2], x, {})
    r = np.concatenate([np.broadcast_to(rates[k], (n,)) for k in STATES])
    return r, np.concatenate([out.tendon_force_N, out.fe_N, out.fd_N])


def _random_inputs(p: MuscleParams, rng: np.random.Generator, model: HillFDFESmooth):
    n = p.n
    tol = model.options["velocity_tolerance_lopt_per_s"]
    lm = rng.uniform(0.6, 1.5, n)
    lm[:4] = [0.85, 1.0, 0.85 + 1e-4, 1.0 - 1e-4]
    v_lopt = rng.uniform(-0.5, 0.5, n)
    v_lopt[4:8] = [0.0, tol, -tol, 0.0]
    a = rng.uniform(0.0, 1.0, n)
    a[8:10] = [0.0, model.options["active_threshold"]]
    cols = [
        rng.uniform(0.0, 1.0, n),  # excitation
        _l_mtu(p, lm, rng.uniform(0.99, 1.05, n)),
        v_lopt * p.l_opt_m,
        a,
        lm,
        rng.uniform(0.0, 0.2, n),  # fd_work
        rng.uniform(0.0, 0.1, n),  # fd_transient
        rng.uniform(0.0, 0.35, n),  # fe_stretch (some beyond the 25 % cap)
        rng.uniform(0.0, 1.0, n),  # fe_transient_factor
    ]
    return np.concatenate(cols)


@pytest.mark.parametrize("form", ["exponential", "linear"])
def test_numpy_and_casadi_agree(form: str) -> None:
    rng = np.random.default_rng(11)
    model = get(PLUGIN, fe_transient_form=form)
    p = _params(40, rng)
    z = _random_inputs(p, rng, model)
    r_np, o_np = _numpy_rates(model, p, z)
    r_ca, o_ca, _ = (np.array(v) for v in _casadi_function(model, p)(0.4, z))
    for a, b in ((r_np, r_ca.ravel()), (o_np, o_ca.ravel())):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a).max()))
    fe = o_np[p.n : 2 * p.n]
    assert fe.min() >= 0.0 and fe.max() > 0.0


@pytest.mark.parametrize(
    "fd",
    [
        {"fd_action": "multiplicative", "fd_work_coefficient": 4.0},
        {"fd_transient_timing": "after_shortening"},
        {"fd_transient_drive": "net_work", "fd_saturation": 2.0},
        {
            "fd_action": "multiplicative",
            "fd_transient_timing": "after_shortening",
            "fd_saturation": 0.5,
        },
    ],
    ids=["mult", "after", "net-sat", "mult-after-sat"],
)
def test_numpy_and_casadi_agree_fd_forms(fd: dict) -> None:
    """hill_fd's FD forms in the smooth plugin (its smooth gate and positive part)."""
    rng = np.random.default_rng(13)
    model = get(PLUGIN, **fd)
    p = _params(40, rng)
    z = _random_inputs(p, rng, model).reshape(-1, p.n)
    z[6] -= 0.03  # fd_transient: some < 0 (net work; the others' equations take it as well)
    z = z.ravel()
    r_np, o_np = _numpy_rates(model, p, z)
    r_ca, o_ca, jac = (np.array(v) for v in _casadi_function(model, p)(0.4, z))
    for a, b in ((r_np, r_ca.ravel()), (o_np, o_ca.ravel())):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(a).max()))
    assert np.all(np.isfinite(jac))


@pytest.mark.parametrize("form", ["exponential", "linear"])
def test_history_rates_keep_states_in_range(form: str) -> None:
    """Invariance: at W = z = dL = y = 0 every history rate is >= 0, and at y = 1 y's rate is
    <= 0, for any inputs: so FE and FD cannot become negative (Eq. 5; hill_fd)."""
    rng = np.random.default_rng(5)
    model = get(PLUGIN, fe_transient_form=form)
    p = _params(200, rng)
    n = p.n
    for y_value in (0.0, 1.0):
        z = _random_inputs(p, rng, model).reshape(-1, n)
        z[5:9] = 0.0  # fd_work, fd_transient, fe_stretch, fe_transient_factor
        z[8] = y_value
        z[7, ::2] = rng.uniform(0.0, 0.3, n)[::2]  # some stretched: y's rate must still be ok
        r = _numpy_rates(model, p, z.ravel())[0].reshape(-1, n)
        if y_value == 0.0:
            assert np.all(r[2:5][:, 1::2] >= 0.0)  # W, z, dL where all are 0
            assert np.all(r[2:4] >= 0.0) and np.all(r[5] >= 0.0)
        else:
            assert np.all(r[5] <= 1e-12)


def test_jacobian_finite_on_switch_grid() -> None:
    """Every combination of the switch points: v = 0, +-tol; a = 0, threshold; L = 0.85, 1."""
    model = get(PLUGIN)
    o = model.options
    tol, thr = o["velocity_tolerance_lopt_per_s"], o["active_threshold"]
    grid = np.array(
        np.meshgrid(
            [-0.2, -tol, 0.0, tol, 0.2],  # MTU velocity, l_opt/s
            [0.0, thr, 1.0],  # activation
            [0.5, 0.85, 1.0, 1.3],  # fibre length
            [0.0, 0.25],  # fe_stretch: none, exactly at the cap
            [0.0, 1.0],  # fe_transient_factor
            [0.0, 1.0],  # excitation
            indexing="ij",
        )
    ).reshape(6, -1)
    n = grid.shape[1]
    p = MuscleParams(
        tuple(f"g{i}" for i in range(n)),
        fmax_N=1000.0,
        l_opt_m=0.05,
        tendon_slack_m=0.2,
        pennation_rad=0.1,
        vmax_lopt_per_s=10.0,
    )
    v, a, lm, dl, y, u = grid
    z = np.concatenate(
        [u, _l_mtu(p, lm, np.full(n, 1.02)), v * 0.05, a, lm, np.zeros(n), np.zeros(n), dl, y]
    )
    for form in ("exponential", "linear"):
        jac = _casadi_function(get(PLUGIN, fe_transient_form=form), p)(0.4, z)[2]
        values = np.array(jac.nonzeros())
        assert values.size > 10 * n
        assert np.all(np.isfinite(values)), form


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    model = get(PLUGIN)
    p = _params(12, rng)
    z = _random_inputs(p, rng, model)
    z[p.n * 2 : p.n * 3] = rng.uniform(-0.3, 0.3, p.n) * p.l_opt_m  # generic, off the switches
    jac = np.array(_casadi_function(model, p)(0.4, z)[2].full())
    h = 1e-7 * np.maximum(np.abs(z), 1e-3)
    fd = np.empty_like(jac)
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h[j]
        up, down = _numpy_rates(model, p, z + e)[0], _numpy_rates(model, p, z - e)[0]
        fd[:, j] = (up - down) / (2 * h[j])
    scale = np.abs(jac).max(axis=1, keepdims=True) + 1e-12
    np.testing.assert_allclose(jac / scale, fd / scale, atol=2e-5)


# --- forward simulation on the ergometer ----------------------------------------------------
FMAX, L_OPT, SLACK = 28.6, 0.036, 0.074
# The history ODEs keep W, z, dL and y >= 0 exactly (each rate is >= 0 where its state is 0);
# the integrator may still undershoot 0 by ~ its atol (1e-9 on normalised states) while a state
# decays with the 5 ms reset time constant: ~1e-9 Fmax * fd_transient_coefficient ~ 2e-7 N.
NEG_TOL_N = 1e-6
L_REST = L_OPT + SLACK * 1.049  # fibre near l_opt at full activation (as test_history_physics)


def test_ergometer_runs_smooth_plugin_eqs_1a_to_4(cat_soleus: MuscleParams) -> None:
    """9 mm stretch at 9 mm/s, then a hold: FE_res + A exp(k t) with Eqs. 1a, 2 and 4."""
    protocol = LengthProtocol.ramps(L_REST, [(0.5, 1.5, 0.009)])
    r = run_ergometer(PLUGIN, cat_soleus, protocol, Stimulation(0.1, 4.0), 4.5)
    assert r.n_events == 0
    assert r.fe_N.min() >= -NEG_TOL_N and r.fd_N.min() >= -NEG_TOL_N
    t, a = r.time_s, r.activation
    assert np.all(r.fe_N[t < 0.5] < 1e-9)  # no FE before any stretch
    dl = 0.25  # 9 mm / 36 mm: at the 25 % cap
    fe_res = -2.0 * dl**2 + 1.1 * dl
    k = 9.61 * dl**2 - 5.44 * dl
    after = (t > 1.55) & (t < 4.0)
    expected = a[after] * FMAX * fe_res * (1.0 + np.exp(k * (t[after] - 1.5)))
    assert r.l_fibre_m[after].min() > 1.1 * L_OPT
    np.testing.assert_allclose(r.fe_N[after], expected, rtol=0.01)
    # Deactivation (stimulation off at 4 s): the history is reset, not only scaled down.
    off = (t > 4.0) & (a < 0.5 * get(PLUGIN).options["active_threshold"])
    assert off.sum() > 10
    assert np.all(r.fe_N[off] / (a[off] * FMAX) < 1e-3)
    assert np.all(r.fd_N[off] / (a[off] * FMAX) < 1e-3)


def test_shortening_abolishes_fe_within_the_reset_time(cat_soleus: MuscleParams) -> None:
    protocol = LengthProtocol.ramps(L_REST, [(0.5, 1.5, 0.009), (2.0, 2.4, -0.004)])
    r = run_ergometer(PLUGIN, cat_soleus, protocol, Stimulation(0.1, 3.0), 3.0, dt_out_s=1e-3)
    t = r.time_s
    tau = SMOOTHING_DEFAULTS["smooth_reset_time_constant_s"]
    before = r.fe_N[np.searchsorted(t, 2.0) - 1]
    assert before > 5.0
    assert np.all(r.fe_N[t > 2.0 + 6 * tau] < 0.01 * before)  # e^-6 ~ 0.25 %
    assert r.fe_N.min() >= -NEG_TOL_N and r.fd_N.min() >= -NEG_TOL_N
    assert r.fd_N[t > 2.4].min() > 0.1  # FD survives shortening (hill_fd)


def test_history_nonnegative_on_stretch_shorten_and_shorten_stretch() -> None:
    muscle = InSituMuscle.from_json()
    for cycle in ("stretch_shorten", "shorten_stretch"):
        r = simulate_trial(PLUGIN, muscle, cycle_protocol(cycle, 4), Stimulation(0.5, 6.0), 6.5)
        assert r.fe_N.min() >= -NEG_TOL_N and r.fd_N.min() >= -NEG_TOL_N, cycle
        assert r.fe_N.max() > 0.5 and r.fd_N.max() > 0.5, cycle
        assert np.all(np.isfinite(r.force_N))


def test_options_validated() -> None:
    assert set(get("hill_fd_fe").option_defaults) - {"fe_limb_hysteresis"} < set(
        get(PLUGIN).option_defaults
    )
    for key in SMOOTHING_DEFAULTS:
        with pytest.raises(ValueError, match=key):
            get(PLUGIN, **{key: 0.0})
        with pytest.raises(ValueError, match=key):
            get(PLUGIN, **{key: -1.0})
    with pytest.raises(ValueError, match="unknown"):
        get(PLUGIN, fe_limb_hysteresis=0.005)
    with pytest.raises(ValueError, match="fe_transient_form"):
        get(PLUGIN, fe_transient_form="cubic")
    model = get(PLUGIN)
    assert model.discrete_states == () and model.initial_discrete(3) == {}
    assert (
        model.scaled(2.0).options["smooth_length_width"]
        == 2.0 * model.options["smooth_length_width"]
    )
    # The smooth FE_res is Eq. 1a on the descending limb (same constants as hill_fd_fe).
    dl = np.linspace(0.0, 0.25, 11)
    s = type("S", (), {"fibre_length": np.full(11, 1.3), "active_fl": np.full(11, 0.8)})()
    np.testing.assert_allclose(
        model.smooth_residual(NUMPY, s, dl), -2.0 * dl**2 + 1.1 * dl, atol=1e-12
    )
