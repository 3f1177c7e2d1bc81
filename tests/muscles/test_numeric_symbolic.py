"""One source of truth: every plugin's equations give the same numbers on numpy and on CasADi.

``mtu_dynamics`` is evaluated on numpy arrays and, through a ``casadi.Function`` built from the
CasADi namespace, on CasADi symbols; the two must agree to round-off. CasADi's automatic
derivatives of the curves are checked against central finite differences of the numpy curves.
"""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.maths import NUMPY, casadi_namespace
from histmuscle.muscles import available, curves, get, mtu_dynamics
from histmuscle.muscles.base import MuscleOutputs
from histmuscle.muscles.hill_fd_fe import AFTER_STRETCH, DESCENDING, NONE, STRETCHING
from histmuscle.muscles.params import MuscleParams

ca = pytest.importorskip("casadi")

N = 27  # all 9 (phase, limb) pairs of hill_fd_fe, three times each
T = 0.7  # s
OUTPUT_FIELDS = (
    "tendon_force_N",
    "fe_N",
    "fd_N",
    "fibre_velocity_lopt_per_s",
    "active_fibre_force_N",
    "passive_fibre_force_N",
)


def _random_case(seed: int = 7):
    rng = np.random.default_rng(seed)
    p = MuscleParams(
        tuple(f"m{i}" for i in range(N)),
        fmax_N=rng.uniform(20.0, 3000.0, N),
        l_opt_m=rng.uniform(0.03, 0.12, N),
        tendon_slack_m=rng.uniform(0.05, 0.4, N),
        pennation_rad=np.r_[0.1, rng.uniform(0.0, 0.4, N - 1)],
        vmax_lopt_per_s=rng.uniform(3.0, 12.0, N),
        tau_act_s=rng.uniform(0.01, 0.02, N),
        tau_deact_s=rng.uniform(0.03, 0.07, N),
        tendon_strain=rng.uniform(0.03, 0.06, N),
        passive_strain=rng.uniform(0.4, 0.7, N),
    )
    lm = rng.uniform(0.45, 1.6, N)
    lm[0] = 0.19  # below the lower fibre-length bound (the fibre may not shorten further)
    a = rng.uniform(0.02, 1.0, N)
    cos_pen = np.sqrt(1.0 - (np.sin(p.pennation_rad) / lm) ** 2)
    # Tendon lengths giving force-velocity multipliers between 0.05 and 1.7 (near-physiological
    # fibre velocities), plus a slack tendon and a fibre below its lower length bound.
    f_fibre = a * curves.active_force_length(NUMPY, lm) * rng.uniform(
        0.05, 1.7, N
    ) + curves.passive_force_length(NUMPY, lm, p.passive_strain)
    lt = curves.tendon_length_at_force(NUMPY, f_fibre * cos_pen, p.tendon_strain)
    lt[1] = 0.99
    l_mtu = lm * p.l_opt_m * cos_pen + lt * p.tendon_slack_m
    x = {
        "t": T,
        "excitation": rng.uniform(0.0, 1.0, N),
        "l_mtu": l_mtu,
        "v_mtu": rng.uniform(-0.3, 0.3, N),
        "activation": a,
        "fibre_length": lm,
        "fd_work": rng.uniform(0.0, 0.2, N),
        "fd_transient": rng.uniform(0.0, 0.1, N),
    }
    i = np.arange(N)
    d = {
        "fe_phase": np.array([NONE, STRETCHING, AFTER_STRETCH])[i % 3],
        "fe_limb": (i // 3) % 3 * 1.0,
        # Stretches of 0 to ~0.35 l_opt so far (some beyond the 0.25 cap).
        "fe_start_length_m": l_mtu - rng.uniform(0.0, 0.35, N) * p.l_opt_m,
        "fe_stretch_end": rng.uniform(0.0, 0.25, N),
        "fe_end_time_s": rng.uniform(0.0, 1.0, N),  # some "in the future": t - t_end < 0
        "fe_amp": rng.uniform(0.0, 0.3, N),
        "fd_shortening": rng.integers(0, 2, N) * 1.0,  # the after-shortening FD gate
    }
    return p, x, d


def _numpy_eval(model, p, x, d):
    states = {k: x[k] for k in ("activation", "fibre_length", *model.history_states)}
    rates, out, _ = mtu_dynamics(
        NUMPY,
        model,
        p,
        x["t"],
        x["excitation"],
        x["l_mtu"],
        x["v_mtu"],
        states,
        {k: d[k] for k in model.discrete_states},
    )
    return rates, out


def _casadi_eval(model, p, x, d, discrete_symbolic: bool):
    """The same equations on SX symbols, wrapped in a Function and evaluated on the numbers."""
    m = casadi_namespace()
    names = ["excitation", "l_mtu", "v_mtu", "activation", "fibre_length", *model.history_states]
    sym = {k: ca.SX.sym(k, N) for k in names}
    t = ca.SX.sym("t")
    if discrete_symbolic:
        dsym = {k: ca.SX.sym(k, N) for k in model.discrete_states}
    else:  # discrete states as constants (how a collocation phase would fix them)
        dsym = {k: d[k] for k in model.discrete_states}
    states = {k: sym[k] for k in ("activation", "fibre_length", *model.history_states)}
    rates, out, _ = mtu_dynamics(
        m, model, p, t, sym["excitation"], sym["l_mtu"], sym["v_mtu"], states, dsym
    )
    rate_names = list(rates)
    inputs = [t, *(sym[k] for k in names)]
    values = [x["t"], *(x[k] for k in names)]
    if discrete_symbolic:
        inputs += [dsym[k] for k in model.discrete_states]
        values += [d[k] for k in model.discrete_states]
    outs = [rates[k] for k in rate_names] + [getattr(out, k) for k in OUTPUT_FIELDS]
    outs = [o if isinstance(o, (ca.SX, ca.DM)) else ca.SX(o) for o in outs]
    f = ca.Function("mtu", inputs, outs)
    res = [np.broadcast_to(np.array(r).ravel(), (N,)) for r in f(*values)]
    rates_ca = dict(zip(rate_names, res[: len(rate_names)], strict=True))
    out_ca = MuscleOutputs(**dict(zip(OUTPUT_FIELDS, res[len(rate_names) :], strict=True)))
    return rates_ca, out_ca


def _agree(a, b, what: str) -> None:
    a = np.broadcast_to(np.asarray(a, float), (N,))
    assert np.all(np.isfinite(a)), what
    scale = max(1.0, float(np.max(np.abs(a))))
    np.testing.assert_allclose(
        np.asarray(b, float), a, rtol=1e-12, atol=1e-12 * scale, err_msg=what
    )


# FD forms of hill_fd (and so hill_fd_fe): where FD acts, when the transient acts, what drives
# it, a saturation; c_s = 4 takes the multiplicative 1 - d to its floor in some MTUs.
FD_FORMS = {
    "fd-original": {
        "fd_action": "subtractive",
        "fd_transient_timing": "during_shortening",
        "fd_transient_drive": "shortening_work",
        "fd_saturation": 0.0,
    },
    "fd-mult": {"fd_action": "multiplicative", "fd_work_coefficient": 4.0},
    "fd-after": {"fd_transient_timing": "after_shortening"},
    "fd-net-sat": {"fd_transient_drive": "net_work", "fd_saturation": 2.0},
    "fd-mult-after-sat": {
        "fd_action": "multiplicative",
        "fd_transient_timing": "after_shortening",
        "fd_saturation": 0.5,
    },
}
_CASES = (
    [(plugin, {}, plugin) for plugin in available()]
    + [
        ("hill_fd_fe", {"fe_transient_form": "linear"}, "hill_fd_fe-linear"),
    ]
    + [
        (plugin, form, f"{plugin}-{name}")
        for plugin in ("hill_fd", "hill_fd_fe")
        for name, form in FD_FORMS.items()
    ]
)


@pytest.mark.parametrize(("plugin", "options"), [c[:2] for c in _CASES], ids=[c[2] for c in _CASES])
@pytest.mark.parametrize("discrete_symbolic", [True, False], ids=["d-sym", "d-const"])
def test_numpy_and_casadi_agree(plugin: str, options: dict, discrete_symbolic: bool) -> None:
    model = get(plugin, **options)
    p, x, d = _random_case()
    rng = np.random.default_rng(11)  # states the case does not name (another plugin's)
    for k in model.history_states:
        x.setdefault(k, rng.uniform(0.0, 0.2, N))
    for k in model.discrete_states:
        d.setdefault(k, np.zeros(N))
    if options.get("fd_transient_drive") == "net_work":  # z < 0 after lengthening work
        x["fd_transient"] = x["fd_transient"] - 0.05
    rates_np, out_np = _numpy_eval(model, p, x, d)
    rates_ca, out_ca = _casadi_eval(model, p, x, d, discrete_symbolic)
    assert set(rates_np) == set(rates_ca) == {"activation", "fibre_length", *model.history_states}
    for k in rates_np:
        _agree(rates_np[k], rates_ca[k], f"rate {k}")
    for k in OUTPUT_FIELDS:
        _agree(getattr(out_np, k), getattr(out_ca, k), f"output {k}")
    if plugin == "hill_fd_fe":
        # The case exercises every branch of Eq. 5: FE in each phase, zero where it must be.
        fe = out_np.fe_N
        assert np.all(fe[d["fe_phase"] == NONE] == 0.0)
        assert np.all(fe[d["fe_phase"] == STRETCHING] > 0.0)
        assert np.all(fe[(d["fe_phase"] == AFTER_STRETCH) & (d["fe_limb"] == DESCENDING)] > 0)
    # The fibre below its lower bound may not shorten.
    assert rates_np["fibre_length"][0] >= 0.0


def _central_difference(f, x: np.ndarray, h: float) -> np.ndarray:
    return (f(x + h) - f(x - h)) / (2.0 * h)


@pytest.mark.parametrize(
    ("curve", "lo", "hi"),
    [
        (lambda m, x: curves.force_velocity(m, x), -1.0, 1.0),
        (lambda m, x: curves.force_velocity_inverse(m, x), 0.0, 1.75),
        (lambda m, x: curves.tendon_force_length(m, x, 0.049), 0.99, 1.06),
        (lambda m, x: curves.tendon_force_length(m, x, 0.06), 0.99, 1.06),
        (lambda m, x: curves.active_force_length(m, x), 0.4, 1.8),
        (lambda m, x: curves.passive_force_length(m, x, 0.6), 0.8, 1.8),
    ],
    ids=["fv", "fv_inverse", "tendon", "tendon_e06", "active_fl", "passive"],
)
def test_casadi_derivative_matches_finite_differences(curve, lo: float, hi: float) -> None:
    m = casadi_namespace()
    xs = ca.SX.sym("x")
    dfdx = ca.Function("dfdx", [xs], [ca.jacobian(curve(m, xs), xs)])
    grid = np.linspace(lo, hi, 61)
    ad = np.array([float(dfdx(v)) for v in grid])
    fd = _central_difference(lambda v: curve(NUMPY, v), grid, 1e-6)
    scale = np.max(np.abs(ad))
    np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-7 * scale)
    assert scale > 0.1  # the curves are not flat over these ranges


def test_where_and_clip_on_casadi() -> None:
    """The namespace primitives the equations rely on, on SX and with numpy operands."""
    m = casadi_namespace()
    x = ca.SX.sym("x", 3)
    cond_const = np.array([True, False, True])
    f = ca.Function(
        "f", [x], [m.where(x > 0.5, x, -x), m.clip(x, 0.0, 1.0), m.where(cond_const, x, 2.0 * x)]
    )
    v = np.array([0.2, 0.7, 1.5])
    w, c, wc = (np.array(r).ravel() for r in f(v))
    np.testing.assert_array_equal(w, NUMPY.where(v > 0.5, v, -v))
    np.testing.assert_array_equal(c, NUMPY.clip(v, 0.0, 1.0))
    np.testing.assert_array_equal(wc, NUMPY.where(cond_const, v, 2.0 * v))
