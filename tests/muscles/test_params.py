"""MuscleParams: validation (naming parameter and muscle), broadcasting, shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histmuscle.muscles.params import MuscleParams

NAMES = ("soleus", "vastus")
GOOD = dict(fmax_N=[28.6, 3000.0], l_opt_m=[0.036, 0.09], tendon_slack_m=[0.074, 0.15])


def _with(field: str, bad_value: float) -> dict:
    """GOOD with ``field`` of the second muscle (vastus) set to ``bad_value``."""
    kwargs = {k: list(v) for k, v in GOOD.items()}
    base = kwargs.get(field, [0.1, 0.1])
    kwargs[field] = [base[0], bad_value]
    return kwargs


@pytest.mark.parametrize(
    "field",
    [
        "fmax_N",
        "l_opt_m",
        "tendon_slack_m",
        "tau_act_s",
        "tau_deact_s",
        "vmax_lopt_per_s",
        "tendon_strain",
        "passive_strain",
    ],
)
@pytest.mark.parametrize("bad", [-1.0, 0.0, math.nan, math.inf])
def test_positive_parameters_rejected(field: str, bad: float) -> None:
    with pytest.raises(ValueError) as err:
        MuscleParams(NAMES, **_with(field, bad))
    msg = str(err.value)
    assert field in msg and "vastus" in msg and "soleus" not in msg, msg


@pytest.mark.parametrize("bad", [-0.01, math.pi / 2, 2.0, math.nan])
def test_pennation_outside_range_rejected(bad: float) -> None:
    with pytest.raises(ValueError) as err:
        MuscleParams(NAMES, **GOOD, pennation_rad=[0.1, bad])
    msg = str(err.value)
    assert "pennation_rad" in msg and "vastus" in msg, msg


@pytest.mark.parametrize("ok", [0.0, 0.5, math.pi / 2 - 1e-9])
def test_pennation_inside_range_accepted(ok: float) -> None:
    p = MuscleParams(NAMES, **GOOD, pennation_rad=ok)
    np.testing.assert_array_equal(p.pennation_rad, [ok, ok])
    np.testing.assert_allclose(p.fibre_width_m, np.array(GOOD["l_opt_m"]) * math.sin(ok))


def test_scalars_broadcast() -> None:
    p = MuscleParams(
        ("a", "b", "c"), fmax_N=100.0, l_opt_m=0.1, tendon_slack_m=[0.2, 0.3, 0.4], tau_act_s=0.02
    )
    assert p.n == 3
    for name in (
        "fmax_N",
        "l_opt_m",
        "tendon_slack_m",
        "pennation_rad",
        "vmax_lopt_per_s",
        "tau_act_s",
        "tau_deact_s",
        "tendon_strain",
        "passive_strain",
    ):
        arr = getattr(p, name)
        assert isinstance(arr, np.ndarray) and arr.shape == (3,) and arr.dtype == float, name
        assert not arr.flags.writeable, name
    np.testing.assert_array_equal(p.fmax_N, [100.0] * 3)
    np.testing.assert_array_equal(p.tendon_slack_m, [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(p.tau_act_s, [0.02] * 3)
    # A single name given as a string is one muscle, not one per character.
    single = MuscleParams("soleus", fmax_N=28.6, l_opt_m=0.036, tendon_slack_m=0.074)
    assert single.names == ("soleus",) and single.fmax_N.shape == (1,)


def test_inputs_are_copied() -> None:
    fmax = np.array([28.6, 3000.0])
    p = MuscleParams(
        NAMES, fmax_N=fmax, l_opt_m=GOOD["l_opt_m"], tendon_slack_m=GOOD["tendon_slack_m"]
    )
    fmax[0] = -5.0  # mutating the caller's array must not change (or invalidate) the params
    assert p.fmax_N[0] == 28.6


@pytest.mark.parametrize("bad_shape", [[1.0, 2.0, 3.0], [1.0], [[1.0, 2.0]]])
def test_shape_mismatch(bad_shape: list) -> None:
    with pytest.raises(ValueError) as err:
        MuscleParams(NAMES, **{**GOOD, "fmax_N": bad_shape})
    assert "fmax_N" in str(err.value) and "(2,)" in str(err.value)


def test_names_and_non_numeric() -> None:
    with pytest.raises(ValueError, match="duplicate"):
        MuscleParams(("a", "a"), fmax_N=1.0, l_opt_m=0.1, tendon_slack_m=0.2)
    with pytest.raises(ValueError):
        MuscleParams((), fmax_N=1.0, l_opt_m=0.1, tendon_slack_m=0.2)
    with pytest.raises(ValueError, match="l_opt_m"):
        MuscleParams(("a",), fmax_N=1.0, l_opt_m="long", tendon_slack_m=0.2)


def test_replace_revalidates_and_index() -> None:
    p = MuscleParams(NAMES, **GOOD)
    q = p.replace(tau_act_s=0.02)
    np.testing.assert_array_equal(q.tau_act_s, [0.02, 0.02])
    np.testing.assert_array_equal(q.fmax_N, p.fmax_N)
    with pytest.raises(ValueError, match="l_opt_m"):
        p.replace(l_opt_m=-1.0)
    assert p.index("vastus") == 1
    with pytest.raises(KeyError, match="soleus"):
        p.index("gastrocnemius")
