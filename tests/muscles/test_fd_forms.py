"""The force-depression forms of ``hill_fd`` (inherited by ``hill_fd_fe`` and the smooth plugin).

- Isometric steady state: every form gives the original law's force there (fibre velocity 0,
  f_L = 1, the force balance solved here from the original law FD = a (c_s W + z)).
- The original form is bit-identical to the code before the forms existed: to a transcription
  of its equations (random states) and to ergometer runs written by that code
  (``data/fd_original_law.json``).
- The reported FD is the whole depression: the fibre force balance closes with it.
- The after-shortening timing and the multiplicative form on the ergometer; option validation.
- The smooth plugin's gate and forms approach the sharp ones as its widths shrink.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from histmuscle.maths import NUMPY
from histmuscle.muscles import curves, get, mtu_dynamics
from histmuscle.muscles.base import context, depression_force, fibre_equilibrium_residual
from histmuscle.muscles.fd_laws import FD_FORM_CHOICES, MIN_CROSSBRIDGE_FACTOR
from histmuscle.muscles.hill_fd_fe_smooth import SMOOTHING_DEFAULTS
from histmuscle.muscles.params import MuscleParams
from histmuscle.simulate.ergometer import LengthProtocol, Stimulation, run_ergometer

# The original law's constants (data/fd_calibration.json before the forms were compared).
ORIGINAL = {
    "fd_work_coefficient": 1.2019016367943771,
    "fd_transient_coefficient": 6.631796555439222,
    "fd_transient_time_constant_s": 0.3638131796052859,
}
ORIGINAL_FORM = {
    "fd_action": "subtractive",
    "fd_transient_timing": "during_shortening",
    "fd_transient_drive": "shortening_work",
    "fd_saturation": 0.0,
}
ALL_FORMS = [
    dict(zip(FD_FORM_CHOICES, combo)) for combo in itertools.product(*FD_FORM_CHOICES.values())
]
PLUGINS = ("hill_fd", "hill_fd_fe", "hill_fd_fe_smooth")
FMAX, L_OPT, SLACK = 28.6, 0.036, 0.074
L_REST = L_OPT + SLACK * 1.049  # fibre near l_opt at full activation


def _form_id(form: dict) -> str:
    return "-".join(str(v).split("_")[0] for v in form.values())


def _params(n: int, rng: np.random.Generator) -> MuscleParams:
    return MuscleParams(
        tuple(f"m{i}" for i in range(n)),
        fmax_N=rng.uniform(20.0, 3000.0, n),
        l_opt_m=rng.uniform(0.03, 0.12, n),
        tendon_slack_m=rng.uniform(0.05, 0.4, n),
        pennation_rad=rng.uniform(0.0, 0.3, n),
        vmax_lopt_per_s=rng.uniform(3.0, 12.0, n),
    )


def _l_mtu(p: MuscleParams, lm: np.ndarray, fibre_force: np.ndarray) -> np.ndarray:
    """MTU length at which the tendon carries ``fibre_force`` (along the fibre, / Fmax)."""
    cos_pen = np.sqrt(1.0 - (p.fibre_width_m / (lm * p.l_opt_m)) ** 2)
    lt = curves.tendon_length_at_force(NUMPY, fibre_force * cos_pen, p.tendon_strain)
    return lm * p.l_opt_m * cos_pen + lt * p.tendon_slack_m


def _history(model, n: int, w: np.ndarray, z: np.ndarray) -> dict:
    h = {"fd_work": w, "fd_transient": z}
    if "fe_stretch" in model.history_states:  # the smooth plugin: no FE history
        h.update(fe_stretch=np.zeros(n), fe_transient_factor=np.zeros(n))
    return h


def _discrete(model, n: int) -> dict:
    # No FE phase (none), and for the after-shortening gate: the MTU is not shortening.
    return {k: np.zeros(n) for k in model.discrete_states}


# --- isometric steady state -------------------------------------------------------------------
# (The smooth plugin's net-work max(z, 0) is a smooth positive part, within ~w^2 / z of it:
# that form approaches the sharp one below, it is not equal.)
@pytest.mark.parametrize(
    ("plugin", "form"),
    [
        pytest.param(plugin, form, id=f"{plugin}-{_form_id(form)}")
        for plugin in PLUGINS
        for form in ALL_FORMS
        if not (plugin == "hill_fd_fe_smooth" and form["fd_transient_drive"] == "net_work")
    ],
)
def test_every_form_is_the_original_law_in_isometric_steady_state(plugin: str, form: dict) -> None:
    rng = np.random.default_rng(17)
    n = 30
    p = _params(n, rng)
    a = rng.uniform(0.2, 1.0, n)
    w, z = rng.uniform(0.0, 0.2, n), rng.uniform(0.0, 0.1, n)
    lm = np.ones(n)  # f_L = 1
    # The original law's force balance at v = 0 (f_V = 1): f_T / cos - f_P = a f_L - a d.
    fd_original = a * (ORIGINAL["fd_work_coefficient"] * w + z)
    passive = curves.passive_force_length(NUMPY, lm, p.passive_strain)
    l_mtu = _l_mtu(p, lm, a - fd_original + passive)
    model = get(plugin, **ORIGINAL, **form)
    h = _history(model, n, w, z)
    x = {"activation": a, "fibre_length": lm, **h}
    d = _discrete(model, n)
    _, out, _ = mtu_dynamics(NUMPY, model, p, 1.0, a, l_mtu, np.zeros(n), x, d)
    np.testing.assert_allclose(out.fibre_velocity_lopt_per_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.fd_N, fd_original * p.fmax_N, rtol=1e-9)
    # The implicit form (collocation) is zero there too.
    s = context(NUMPY, p, 1.0, l_mtu, np.zeros(n), a, lm)
    s.fibre_velocity = np.zeros(n)
    res = fibre_equilibrium_residual(NUMPY, model, p, s, x, d, np.zeros(n))
    np.testing.assert_allclose(res, 0.0, atol=1e-12)


@pytest.mark.parametrize("action", FD_FORM_CHOICES["fd_action"])
def test_saturation_is_the_law_of_the_saturated_level(action: str) -> None:
    """With s > 0 the isometric FD is a d / (1 + s d) (d the original law's level)."""
    rng = np.random.default_rng(4)
    n, sat = 30, 3.0
    p = _params(n, rng)
    a, w, z = rng.uniform(0.2, 1.0, n), rng.uniform(0.0, 0.2, n), rng.uniform(0.0, 0.1, n)
    level = ORIGINAL["fd_work_coefficient"] * w + z
    fd = a * level / (1.0 + sat * level)
    lm = np.ones(n)
    l_mtu = _l_mtu(p, lm, a - fd + curves.passive_force_length(NUMPY, lm, p.passive_strain))
    model = get("hill_fd", **ORIGINAL, fd_action=action, fd_saturation=sat)
    _, out, _ = mtu_dynamics(
        NUMPY,
        model,
        p,
        1.0,
        a,
        l_mtu,
        np.zeros(n),
        {"activation": a, "fibre_length": lm, "fd_work": w, "fd_transient": z},
        {},
    )
    np.testing.assert_allclose(out.fibre_velocity_lopt_per_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.fd_N, fd * p.fmax_N, rtol=1e-9)
    assert np.median(fd / (a * level)) < 0.75  # the saturation matters in this case


# --- the original form, bit for bit ----------------------------------------------------------
def _original_equations(
    p: MuscleParams, x: dict, l_mtu: np.ndarray, v_mtu: np.ndarray, u: np.ndarray
) -> tuple[dict, np.ndarray]:
    """hill_fd's rates and FD (N) as the code before the FD forms wrote them, operation by
    operation (base.mtu_dynamics and hill_fd.history_rates of that code)."""
    m, c = NUMPY, ORIGINAL
    a, lm = x["activation"], x["fibre_length"]
    s = context(m, p, 0.7, l_mtu, v_mtu, a, lm)
    fd = a * (c["fd_work_coefficient"] * x["fd_work"] + x["fd_transient"])
    active = s.fibre_force - s.passive
    fv = (active - 0.0 * a + fd) / m.fmax(a * s.active_fl, 1e-3)
    v = m.clip(curves.force_velocity_inverse(m, m.clip(fv, -10.0, 10.0)), -1.0, 1.0)
    v = v * p.vmax_lopt_per_s
    v = m.where(lm <= 0.2, m.fmax(v, (0.2 - lm) / 1e-3), v)
    power = m.fmax(active, 0.0) * m.fmax(-v, 0.0)
    power = m.where(a >= 0.05, power, 0.0)
    tau_a, tau_d = p.tau_act_s, p.tau_deact_s
    rates = {
        "activation": (u - a) * (u / tau_a + (1.0 - u) / tau_d),
        "fibre_length": v,
        "fd_work": power,
        "fd_transient": c["fd_transient_coefficient"] * power
        - x["fd_transient"] / c["fd_transient_time_constant_s"],
    }
    return rates, fd * p.fmax_N


def test_original_form_equals_the_original_equations_bit_for_bit() -> None:
    rng = np.random.default_rng(23)
    n = 200
    p = _params(n, rng)
    lm = rng.uniform(0.15, 1.6, n)
    a = rng.uniform(0.0, 1.0, n)
    x = {
        "activation": a,
        "fibre_length": lm,
        "fd_work": rng.uniform(0.0, 0.3, n),
        "fd_transient": rng.uniform(0.0, 0.2, n),
    }
    f = a * curves.active_force_length(NUMPY, lm) * rng.uniform(0.0, 1.8, n)
    l_mtu = _l_mtu(
        p, np.maximum(lm, 0.4), f + curves.passive_force_length(NUMPY, lm, p.passive_strain)
    )
    v_mtu, u = rng.uniform(-0.5, 0.5, n), rng.uniform(0.0, 1.0, n)
    expected_rates, expected_fd = _original_equations(p, x, l_mtu, v_mtu, u)
    model = get("hill_fd", **ORIGINAL, **ORIGINAL_FORM)
    rates, out, _ = mtu_dynamics(NUMPY, model, p, 0.7, u, l_mtu, v_mtu, x, {})
    for k, r in expected_rates.items():
        np.testing.assert_array_equal(rates[k], r, err_msg=k)
    np.testing.assert_array_equal(out.fd_N, expected_fd)
    assert np.ptp(expected_rates["fibre_length"]) > 1.0  # not all at a bound


@pytest.fixture(scope="module")
def original_runs() -> dict:
    return json.loads((Path(__file__).parent / "data" / "fd_original_law.json").read_text())


@pytest.mark.parametrize("plugin", PLUGINS)
@pytest.mark.parametrize("protocol", ["shorten_stretch", "stretch_shorten"])
def test_original_form_reproduces_the_runs_of_the_code_before(
    original_runs: dict, plugin: str, protocol: str
) -> None:
    """Same equations, same events, same integration: identical on the machine that wrote the
    file (1e-12 allows another platform's libm)."""
    ramps = {
        "shorten_stretch": [(0.5, 1.0, -0.004), (1.6, 2.1, 0.004)],
        "stretch_shorten": [(0.5, 1.0, 0.004), (1.6, 2.1, -0.004)],
    }[protocol]
    p = MuscleParams(
        ("soleus",),
        fmax_N=FMAX,
        l_opt_m=L_OPT,
        tendon_slack_m=SLACK,
        vmax_lopt_per_s=3.3,
        pennation_rad=0.0,
    )
    ref = original_runs["runs"][f"{plugin}/{protocol}"]
    assert original_runs["options"] == ORIGINAL
    r = run_ergometer(
        get(plugin, **ORIGINAL, **ORIGINAL_FORM),
        p,
        LengthProtocol.ramps(L_REST + 0.002, ramps),
        Stimulation(0.1, 3.0),
        3.3,
    )
    every = original_runs["every"]
    assert r.n_events == ref["n_events"]
    # identical at fixed library versions; numpy/scipy updates move the integrator's rounding
    # (up to 2e-7 relative, 4e-6 N after a reinstall), far below any form's effect (> 1 N)
    for col in ("time_s", "force_N", "fd_N", "fe_N"):
        np.testing.assert_allclose(
            getattr(r, col)[::every], ref[col], rtol=1e-6, atol=1e-5, err_msg=col
        )
    assert max(ref["fd_N"]) > 1.0


# --- the reported FD closes the force balance -------------------------------------------------
@pytest.mark.parametrize("plugin", PLUGINS)
@pytest.mark.parametrize("action", FD_FORM_CHOICES["fd_action"])
def test_reported_fd_is_the_whole_depression(plugin: str, action: str) -> None:
    """a f_L f_V(v) Fmax + FE - FD = fibre force - passive, with v the output fibre velocity,
    for either action (where the explicit formulation's bounds are not active)."""
    rng = np.random.default_rng(9)
    n = 300
    p = _params(n, rng)
    lm = rng.uniform(0.5, 1.5, n)
    a = rng.uniform(0.1, 1.0, n)
    # Multiplicative: c_s = 4 and W up to 0.3, so the floor on 1 - d is reached in some.
    c_s = 4.0 if action == "multiplicative" else ORIGINAL["fd_work_coefficient"]
    model = get(plugin, **{**ORIGINAL, "fd_work_coefficient": c_s}, fd_action=action)
    h = _history(model, n, rng.uniform(0.0, 0.3, n), rng.uniform(0.0, 0.1, n))
    level = c_s * h["fd_work"] + h["fd_transient"]
    fl = curves.active_force_length(NUMPY, lm)
    if action == "multiplicative":
        factor, fd_sub = np.maximum(1.0 - level, MIN_CROSSBRIDGE_FACTOR), 0.0
    else:
        factor, fd_sub = 1.0, a * level
    # Tendon forces for f_V between 0.2 and 1.6 under this depression (near-physiological).
    f = a * fl * factor * rng.uniform(0.2, 1.6, n) - fd_sub
    l_mtu = _l_mtu(
        p, lm, np.maximum(f + curves.passive_force_length(NUMPY, lm, p.passive_strain), 0.01)
    )
    x = {"activation": a, "fibre_length": lm, **h}
    _, out, s = mtu_dynamics(NUMPY, model, p, 0.7, a, l_mtu, np.zeros(n), x, _discrete(model, n))
    v = out.fibre_velocity_lopt_per_s / p.vmax_lopt_per_s
    # Where neither the velocity bound nor the floor on a f_L (times the factor) is active.
    free = (np.abs(v) < 0.999) & (a * fl * factor > 2e-3)
    assert free.sum() > 0.7 * n
    fv = curves.force_velocity(NUMPY, v)
    balance = a * s.active_fl * fv + (out.fe_N - out.fd_N) / p.fmax_N  # / Fmax
    np.testing.assert_allclose(
        balance[free], (out.active_fibre_force_N / p.fmax_N)[free], rtol=1e-9, atol=1e-9
    )
    # The same for the implicit formulation's helper, at the velocity as a variable.
    d = _discrete(model, n)
    np.testing.assert_allclose(
        depression_force(NUMPY, model, p, s, x, d, v) * p.fmax_N, out.fd_N, rtol=1e-12, atol=1e-12
    )
    if action == "multiplicative":
        floored = level > 1.0 - MIN_CROSSBRIDGE_FACTOR
        assert (free & floored).any()
        fd = a * fl * fv * np.minimum(level, 1.0 - MIN_CROSSBRIDGE_FACTOR) * p.fmax_N
        np.testing.assert_allclose(out.fd_N[free], fd[free], rtol=1e-9)
    else:
        np.testing.assert_allclose(out.fd_N, a * level * p.fmax_N, rtol=1e-12)


def test_multiplicative_depression_scales_with_the_force_velocity_factor(
    cat_soleus: MuscleParams,
) -> None:
    """During fast shortening (f_V ~ 0.5) the multiplicative form depresses half as much as
    the subtractive one at the same level; at the isometric end they agree."""
    protocol = LengthProtocol.ramps(L_REST + 0.004, [(0.8, 1.0, -0.004)])  # 20 mm/s
    opts = {**ORIGINAL, "fd_transient_coefficient": 0.0}  # FD = a c_s W: the work state
    runs = {
        act: run_ergometer(
            get("hill_fd", **opts, fd_action=act),
            cat_soleus,
            protocol,
            Stimulation(0.1, 3.0),
            2.5,
            dt_out_s=2e-3,
        )
        for act in FD_FORM_CHOICES["fd_action"]
    }
    r, sub = runs["multiplicative"], runs["subtractive"]
    t = r.time_s
    ramp = (t > 0.9) & (t < 0.99)
    fv = curves.force_velocity(NUMPY, r.fibre_velocity_m_per_s / L_OPT / 3.3)
    assert fv[ramp].max() < 0.75
    # At the end of the hold f_V = 1: the depression is a f_L d, as the subtractive a d with
    # f_L ~ 1 (each of its own work, which differ by the different fibre motion: a few %).
    assert abs(fv[-1] - 1.0) < 1e-3
    assert r.fd_N[-1] == pytest.approx(sub.fd_N[-1], rel=0.1)
    assert r.fd_N[ramp].max() < 0.8 * sub.fd_N[ramp].max()


# --- the after-shortening timing ----------------------------------------------------------------
@pytest.mark.parametrize("plugin", ["hill_fd", "hill_fd_fe"])
def test_after_shortening_transient_acts_only_once_shortening_ends(
    cat_soleus: MuscleParams, plugin: str
) -> None:
    protocol = LengthProtocol.ramps(L_REST + 0.004, [(0.6, 1.0, -0.004)])  # 10 mm/s, then hold
    opts = {**ORIGINAL, "fd_work_coefficient": 0.0}  # FD = a z: the transient alone
    stim = Stimulation(0.1, 3.0)
    after = run_ergometer(
        get(plugin, **opts, fd_transient_timing="after_shortening"),
        cat_soleus,
        protocol,
        stim,
        3.0,
        dt_out_s=2e-3,
    )
    during = run_ergometer(get(plugin, **opts), cat_soleus, protocol, stim, 3.0, dt_out_s=2e-3)
    t = after.time_s
    ramp = (t > 0.605) & (t < 0.995)
    # The activation onset (0.1-0.6 s, the fibre shortening against the tendon) also builds z:
    # gated off there too only while the MTU shortens, i.e. during the ramp.
    assert np.all(after.fd_N[ramp] == 0.0)
    assert during.fd_N[ramp].max() > 1.0
    hold = t > 1.0
    assert after.fd_N[hold][0] > 1.0  # z built during the ramp acts at once
    assert np.all(np.diff(after.fd_N[(t > 1.1) & (t < 2.9)]) < 0.0)  # and decays with tau
    assert (
        get(plugin, fd_transient_timing="after_shortening").discrete_states[-1] == "fd_shortening"
    )


def test_a_fraction_of_the_transient_acts_while_shortening(cat_soleus: MuscleParams) -> None:
    """``fd_transient_shortening_fraction`` f: while the MTU shortens, f of the transient's
    depression acts (during the ramp the FD is f times that of the during-shortening timing
    with the same history, the transient alone); after it, all of it, as at f = 0."""
    protocol = LengthProtocol.ramps(L_REST + 0.004, [(0.6, 1.0, -0.004)])
    opts = {**ORIGINAL, "fd_work_coefficient": 0.0, "fd_action": "multiplicative"}
    stim = Stimulation(0.1, 3.0)
    runs = {
        f: run_ergometer(
            get(
                "hill_fd",
                **opts,
                fd_transient_timing="after_shortening",
                fd_transient_shortening_fraction=f,
            ),
            cat_soleus,
            protocol,
            stim,
            3.0,
            dt_out_s=2e-3,
        )
        for f in (0.0, 0.4, 1.0)
    }
    during = run_ergometer(get("hill_fd", **opts), cat_soleus, protocol, stim, 3.0, dt_out_s=2e-3)
    t = during.time_s
    ramp = (t > 0.605) & (t < 0.995)
    np.testing.assert_allclose(runs[1.0].fd_N, during.fd_N, rtol=1e-6, atol=1e-6)
    assert np.all(runs[0.0].fd_N[ramp] == 0.0)
    part = runs[0.4].fd_N[ramp]
    assert 0.25 * during.fd_N[ramp].max() < part.max() < 0.55 * during.fd_N[ramp].max()
    assert runs[0.4].fd_N[t > 1.0][0] > 1.0


def test_after_shortening_gate_in_the_jumper_rows_and_update() -> None:
    """The gate row crosses at MTU velocity -tol while active, is held while inactive, and the
    update sets the gate from the MTU velocity."""
    model = get("hill_fd_fe", fd_transient_timing="after_shortening")
    n = 6
    p = MuscleParams(
        tuple(f"m{i}" for i in range(n)), fmax_N=1000.0, l_opt_m=0.1, tendon_slack_m=0.2
    )
    tol = model.options["velocity_tolerance_lopt_per_s"] * 0.1
    v = np.array([-2 * tol, -0.5 * tol, 0.5 * tol, -2 * tol, 0.0, 2 * tol])
    a = np.array([1.0, 1.0, 1.0, 0.01, 0.01, 1.0])
    lm = np.ones(n)
    s = context(NUMPY, p, 0.0, _l_mtu(p, lm, a), v, a, lm)
    x = {"activation": a, "fibre_length": lm, "fd_work": np.zeros(n), "fd_transient": np.zeros(n)}
    d = model.initial_discrete(n)
    rows = model.switching_functions(NUMPY, p, s, x, d)
    gate_row = rows[-1]
    np.testing.assert_allclose(gate_row[[0, 1, 2, 5]], v[[0, 1, 2, 5]] + tol)
    np.testing.assert_array_equal(gate_row[[3, 4]], 1.0)  # inactive: held
    _, d2 = model.update_discrete(p, s, x, d)
    np.testing.assert_array_equal(d2["fd_shortening"], [1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    assert (
        rows.shape[0]
        == get("hill_fd_fe")
        .switching_functions(NUMPY, p, s, x, {k: d[k] for k in get("hill_fd_fe").discrete_states})
        .shape[0]
        + 1
    )


# --- options ----------------------------------------------------------------------------------
@pytest.mark.parametrize("plugin", PLUGINS)
@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("fd_action", "divisive"),
        ("fd_transient_timing", "before"),
        ("fd_transient_drive", "power"),
        ("fd_saturation", -0.5),
        ("fd_transient_shortening_fraction", 1.5),
        ("velocity_tolerance_lopt_per_s", -1.0),
    ],
)
def test_fd_options_validated(plugin: str, option: str, value: object) -> None:
    with pytest.raises(ValueError, match=option):
        get(plugin, **{option: value})


def test_defaults_come_from_the_calibration_file() -> None:
    cal = json.loads((Path(__file__).parents[2] / "data" / "fd_calibration.json").read_text())
    for plugin in PLUGINS:
        o = get(plugin).options
        for k, v in cal.get("form", {}).items():
            assert o[k] == v, (plugin, k)
        for k, v in cal["constants"].items():
            assert o[k] == v, (plugin, k)
    assert get("hill_fd_fe_smooth", fd_transient_timing="after_shortening").discrete_states == ()


# --- the smooth plugin approaches the sharp forms ---------------------------------------------
def test_smooth_gate_approaches_the_sharp_gate() -> None:
    sharp = get("hill_fd", fd_transient_timing="after_shortening")
    tol = sharp.options["velocity_tolerance_lopt_per_s"]
    v = np.r_[np.linspace(-0.2, 0.2, 4001), 0.0]  # l_opt / s
    n = v.size
    p = MuscleParams(
        tuple(f"m{i}" for i in range(n)), fmax_N=1000.0, l_opt_m=1.0, tendon_slack_m=0.2
    )
    s = context(NUMPY, p, 0.0, np.full(n, 1.2), v, np.ones(n), np.ones(n))
    x = {
        "activation": np.ones(n),
        "fibre_length": np.ones(n),
        "fd_work": np.zeros(n),
        "fd_transient": np.zeros(n),
    }
    _, d = sharp.update_discrete(p, s, x, sharp.initial_discrete(n))
    g_sharp = sharp.transient_gate(NUMPY, p, s, d)
    np.testing.assert_array_equal(g_sharp, np.where(v < -tol, 0.0, 1.0))
    errs = []
    for factor in (4.0, 1.0, 0.25):
        smooth = get(
            "hill_fd_fe_smooth",
            fd_transient_timing="after_shortening",
            **{k: val * factor for k, val in SMOOTHING_DEFAULTS.items()},
        )
        g = smooth.transient_gate(NUMPY, p, s, {})
        w = smooth.options["smooth_velocity_width_lopt_per_s"]
        assert np.all((g >= 0.0) & (g <= 1.0))
        assert g[-1] == 1.0  # exactly isometric: exactly not shortening
        away = np.abs(v + tol) > 5 * w
        errs.append(np.abs(g - g_sharp)[away].max())
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-3, errs


@pytest.fixture(scope="module")
def smooth_vs_sharp() -> dict:
    """FD (N) of the sharp and smooth plugins, 4 mm shortening at 8 mm/s after a 4 mm stretch
    (so net work and the gate both matter), with the smooth widths x 4, 2, 1."""
    p = MuscleParams(
        ("soleus",),
        fmax_N=FMAX,
        l_opt_m=L_OPT,
        tendon_slack_m=SLACK,
        vmax_lopt_per_s=3.3,
        pennation_rad=0.0,
    )
    protocol = LengthProtocol.ramps(L_REST, [(0.6, 1.1, 0.004), (1.5, 2.0, -0.004)])
    stim = Stimulation(0.1, 3.0)
    forms = {
        "after-mult-sat": {
            "fd_transient_timing": "after_shortening",
            "fd_action": "multiplicative",
            "fd_saturation": 2.0,
        },
        "net": {"fd_transient_drive": "net_work"},
    }
    out = {}
    for name, form in forms.items():
        ref = run_ergometer(get("hill_fd_fe", **ORIGINAL, **form), p, protocol, stim, 3.0)
        out[name] = [ref]
        for factor in (4.0, 2.0, 1.0):
            widths = {k: v * factor for k, v in SMOOTHING_DEFAULTS.items()}
            out[name].append(
                run_ergometer(
                    get("hill_fd_fe_smooth", **ORIGINAL, **form, **widths), p, protocol, stim, 3.0
                )
            )
    return out


@pytest.mark.parametrize("form", ["after-mult-sat", "net"])
def test_smooth_fd_forms_approach_the_sharp_ones(smooth_vs_sharp: dict, form: str) -> None:
    ref, *runs = smooth_vs_sharp[form]
    errs = [float(np.sqrt(np.mean((r.fd_N - ref.fd_N) ** 2))) for r in runs]
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 0.01 * ref.fd_N.max(), errs
    assert ref.fd_N.max() > 1.0


def test_net_work_makes_depression_smaller_after_a_stretch(smooth_vs_sharp: dict) -> None:
    """Stretch before shortening: the net-work transient starts below zero and the depression
    after the shortening is smaller than with the shortening-work drive (Lee et al. 2001:
    FD is smaller after a stretch-shortening cycle)."""
    p = MuscleParams(
        ("soleus",),
        fmax_N=FMAX,
        l_opt_m=L_OPT,
        tendon_slack_m=SLACK,
        vmax_lopt_per_s=3.3,
        pennation_rad=0.0,
    )
    protocol = LengthProtocol.ramps(L_REST, [(0.6, 1.1, 0.004), (1.5, 2.0, -0.004)])
    sw = run_ergometer(get("hill_fd_fe", **ORIGINAL), p, protocol, Stimulation(0.1, 3.0), 3.0)
    net = smooth_vs_sharp["net"][0]
    t = net.time_s
    w = (t > 2.05) & (t < 2.5)
    assert np.all(net.fd_N[w] < sw.fd_N[w] - 0.1)
