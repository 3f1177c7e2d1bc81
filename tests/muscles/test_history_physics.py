"""Force enhancement (FE) and depression (FD) on the in situ ergometer, against independent values.

Cat soleus (McGowan et al. 2013): Fmax 28.6 N, l_opt 36 mm, tendon slack 74 mm, vmax 3.3 l_opt/s.
Expected values are computed here from the paper's equations (Eqs. 1a, 2, 4, 5), from a brentq
solution of the static equilibrium and from a quadrature of the output time series.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from histmuscle.maths import NUMPY
from histmuscle.muscles import curves, get
from histmuscle.muscles.base import static_fibre_length
from histmuscle.muscles.params import MuscleParams
from histmuscle.simulate.ergometer import (
    ErgometerResult,
    LengthProtocol,
    Stimulation,
    run_ergometer,
)

FMAX, L_OPT, SLACK = 28.6, 0.036, 0.074
# MTU length with the fibre near l_opt under full activation (tendon at ~1 Fmax: 4.9 % strain).
L_REST = L_OPT + SLACK * 1.049
STRETCH_M, STRETCH_ON, STRETCH_OFF = 0.009, 0.5, 1.5  # 9 mm at 9 mm/s
DL = STRETCH_M / L_OPT  # 0.25: Eq. 1a's dL, at the 25 % cap exactly
FE_RES = -2.0 * DL**2 + 1.1 * DL  # Eq. 1a, a = -2, b = 1.1, c = 0: 0.15
FE_AMP = (2.0 - 1.0) * FE_RES  # A = FE_dyn - FE_res (Eq. 2)
K = 9.61 * DL**2 - 5.44 * DL  # Eq. 4, per s: -0.759


def _stretch_run(cat_soleus: MuscleParams, form: str = "exponential") -> ErgometerResult:
    protocol = LengthProtocol.ramps(L_REST, [(STRETCH_ON, STRETCH_OFF, STRETCH_M)])
    model = get("hill_fd_fe", fe_transient_form=form)
    return run_ergometer(model, cat_soleus, protocol, Stimulation(0.1, 4.0), 4.0, dt_out_s=0.01)


@pytest.fixture(scope="module")
def stretch_runs() -> dict[str, ErgometerResult]:
    p = MuscleParams(
        ("soleus",),
        fmax_N=FMAX,
        l_opt_m=L_OPT,
        tendon_slack_m=SLACK,
        vmax_lopt_per_s=3.3,
        pennation_rad=0.0,
    )
    return {form: _stretch_run(p, form) for form in ("exponential", "linear")}


def test_fe_after_stretch_follows_eqs_1a_to_4(stretch_runs: dict) -> None:
    r = stretch_runs["exponential"]
    t, a = r.time_s, r.activation
    assert np.all(r.fe_N[t < STRETCH_ON] == 0.0)  # no FE before any active stretch
    # While stretching on the descending limb: FE_dyn = 2 FE_res(dL so far) (Eqs. 1a, 2, 5).
    during = (t > STRETCH_ON) & (t < STRETCH_OFF) & (r.l_fibre_m > 1.01 * L_OPT)
    assert during.sum() > 50
    dl_now = (r.l_mtu_m[during] - L_REST) / L_OPT
    fe_dyn = 2.0 * (-2.0 * dl_now**2 + 1.1 * dl_now)
    np.testing.assert_allclose(r.fe_N[during], a[during] * FMAX * fe_dyn, rtol=1e-6)
    # After the stretch: FE_res + A exp(k (t - t_end)) (Eqs. 1a-4), k from Eq. 4.
    after = t >= STRETCH_OFF + 0.05
    expected = a[after] * FMAX * (FE_RES + FE_AMP * np.exp(K * (t[after] - STRETCH_OFF)))
    np.testing.assert_allclose(r.fe_N[after], expected, rtol=1e-6)
    assert r.l_fibre_m[after].min() > 1.1 * L_OPT  # really on the descending limb


def test_fe_linear_transient_decays_to_eq_1a(stretch_runs: dict) -> None:
    r = stretch_runs["linear"]
    t, a = r.time_s, r.activation
    after = t >= STRETCH_OFF + 0.05
    trans = FE_AMP * np.maximum(1.0 + K * (t[after] - STRETCH_OFF), 0.0)
    np.testing.assert_allclose(r.fe_N[after], a[after] * FMAX * (FE_RES + trans), rtol=1e-6)
    decayed = t > STRETCH_OFF - 1.0 / K + 0.05  # the linear transient is zero from -1/k on
    assert decayed.sum() > 50
    np.testing.assert_allclose(r.fe_N[decayed], FE_RES * FMAX, rtol=0.02)  # 4.29 N


def test_transient_forms_differ_only_after_the_stretch(stretch_runs: dict) -> None:
    exp_run, lin_run = stretch_runs["exponential"], stretch_runs["linear"]
    before = exp_run.time_s <= STRETCH_OFF
    for col in ErgometerResult.COLUMNS:
        np.testing.assert_array_equal(
            getattr(exp_run, col)[before], getattr(lin_run, col)[before], err_msg=col
        )
    i = np.searchsorted(exp_run.time_s, STRETCH_OFF + 0.5)
    # A exp(k t) - A (1 + k t) at t = 0.5 s: 0.19 N at 28.6 N Fmax.
    gap = FMAX * FE_AMP * (math.exp(0.5 * K) - (1.0 + 0.5 * K))
    assert exp_run.fe_N[i] - lin_run.fe_N[i] == pytest.approx(gap, rel=1e-3)


def test_runs_are_bitwise_reproducible(cat_soleus: MuscleParams, stretch_runs: dict) -> None:
    np.testing.assert_array_equal(cat_soleus.fmax_N, [FMAX])  # same muscle as the fixture's
    again = _stretch_run(cat_soleus)
    first = stretch_runs["exponential"]
    for col in ErgometerResult.COLUMNS:
        assert np.array_equal(getattr(first, col), getattr(again, col)), col
    assert first.n_rhs == again.n_rhs and first.n_events == again.n_events


def test_fe_zero_while_shortening_and_after_passive_stretch(cat_soleus: MuscleParams) -> None:
    protocol = LengthProtocol.ramps(
        L_REST, [(STRETCH_ON, STRETCH_OFF, STRETCH_M), (2.0, 2.4, -0.004)]
    )
    r = run_ergometer("hill_fd_fe", cat_soleus, protocol, Stimulation(0.1, 3.0), 3.0)
    t = r.time_s
    assert np.all(r.fe_N[(t > 1.0) & (t < 2.0)] > 1.0)
    # Shortening abolishes FE, and it does not come back in the hold that follows (Eq. 5).
    # (The sample at exactly t = 2.0 s, the stop time, carries the discrete state before it.)
    assert np.all(r.fe_N[t > 2.0 + 1e-9] == 0.0)
    # A stretch of the passive muscle gives no FE once the muscle is activated.
    passive = run_ergometer("hill_fd_fe", cat_soleus, protocol, Stimulation(2.6, 3.0), 3.0)
    assert np.all(passive.fe_N == 0.0)
    assert passive.activation[-1] > 0.99


def test_fd_nonnegative_zero_for_hill_and_reset(cat_soleus: MuscleParams) -> None:
    # 4 mm of active shortening at 10 mm/s, then a hold; stimulation off at 2 s.
    protocol = LengthProtocol.ramps(L_REST + 0.004, [(0.6, 1.0, -0.004)])
    stim = Stimulation(0.1, 2.0)
    r = run_ergometer("hill_fd", cat_soleus, protocol, stim, 3.0)
    hill = run_ergometer("hill", cat_soleus, protocol, stim, 3.0)
    t, a = r.time_s, r.activation
    assert np.all(r.fd_N >= 0.0)
    assert np.all(hill.fd_N == 0.0) and np.all(hill.fe_N == 0.0)
    held = (t > 1.0) & (t < 2.0)
    assert np.all(r.fd_N[held] > 0.01 * FMAX)  # FD persists while the muscle stays active
    assert np.all(r.force_N[held] < hill.force_N[held])
    # Deactivated (activation below the plugin's threshold): FD reset, not merely scaled down.
    threshold = get("hill_fd").options["active_threshold"]
    off = t > 2.0
    fd_per_activation = r.fd_N[off] / (a[off] * FMAX)
    still_on = a[off] >= threshold
    assert still_on.any() and np.all(fd_per_activation[still_on] > 0.01)
    # The reset zeroes the work; the brief shortening it causes (the FD term vanishes) adds a
    # trace of work again (~2e-4 vs ~0.05 before), since the work integral is not gated by
    # activation: allow that, but not an FD that was merely scaled down with the activation.
    assert (~still_on).sum() > 20
    assert np.all(fd_per_activation[~still_on] < 1e-3)
    assert np.all(fd_per_activation[still_on] > 50 * fd_per_activation[~still_on].max())
    assert a[-1] < 0.02


def _isometric_equilibrium_brentq(l_mtu: float, a: float) -> float:
    """Tendon force (N) of the static equilibrium, solved here (pennation 0)."""

    def residual(lm: float) -> float:
        f_t = max(float(curves.tendon_force_length(NUMPY, (l_mtu - lm * L_OPT) / SLACK)), 0.0)
        f_m = a * curves.active_force_length(NUMPY, lm) + curves.passive_force_length(NUMPY, lm)
        return f_t - float(f_m)

    lm = brentq(residual, 0.3, 2.0, xtol=1e-14)
    return FMAX * float(curves.tendon_force_length(NUMPY, (l_mtu - lm * L_OPT) / SLACK))


@pytest.mark.parametrize("extra_m", [-0.004, 0.0, 0.005])
def test_isometric_steady_state(cat_soleus: MuscleParams, extra_m: float) -> None:
    l_mtu = L_REST + extra_m
    r = run_ergometer(
        "hill", cat_soleus, LengthProtocol.ramps(l_mtu, []), Stimulation(0.1, 2.0), 1.5
    )
    a = r.activation[-1]
    lm = static_fibre_length(cat_soleus, np.array([l_mtu]), np.array([a]))[0]
    f_static = FMAX * float(curves.tendon_force(NUMPY, (l_mtu - lm * L_OPT) / SLACK))
    f_brentq = _isometric_equilibrium_brentq(l_mtu, a)
    assert f_static == pytest.approx(f_brentq, rel=1e-9)
    assert r.force_N[-1] == pytest.approx(f_brentq, rel=1e-4)
    assert r.l_fibre_m[-1] == pytest.approx(lm * L_OPT, rel=1e-4)
    assert 0.5 * FMAX < f_brentq < 1.3 * FMAX


def test_fd_work_state_is_the_shortening_work(cat_soleus: MuscleParams) -> None:
    # With no transient part FD = a * c_w * W (the subtractive form, no saturation), so the
    # output FD gives the work state W.
    c_w = 1.0
    model = get(
        "hill_fd",
        fd_work_coefficient=c_w,
        fd_transient_coefficient=0.0,
        fd_action="subtractive",
        fd_saturation=0.0,
    )
    protocol = LengthProtocol.ramps(L_REST + 0.004, [(0.4, 0.8, -0.004)])
    r = run_ergometer(model, cat_soleus, protocol, Stimulation(0.1, 2.0), 1.0, dt_out_s=2.5e-4)
    w_state = r.fd_N[-1] / (r.activation[-1] * FMAX * c_w)
    lm = r.l_fibre_m / L_OPT
    active = r.force_N / FMAX - curves.passive_force_length(NUMPY, lm)  # pennation 0
    power = np.maximum(active, 0.0) * np.maximum(-r.fibre_velocity_m_per_s / L_OPT, 0.0)
    w_quad = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(r.time_s)))
    assert w_quad > 0.05  # ~0.1 Fmax l_opt: onset (tendon stretch) plus the 4 mm ramp
    assert w_state == pytest.approx(w_quad, rel=0.02)
