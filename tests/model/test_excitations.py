"""Tests of histmuscle.model.excitations: analytic burst properties, clipping, round trips,
validation messages and a property test of the output range."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from histmuscle.maths import NUMPY, casadi_namespace
from histmuscle.model.excitations import (
    DEFAULT_MIN_EXCITATION,
    GROUPS,
    MAX_BURSTS,
    ExcitationPattern,
    hann_bursts,
)


def hann_burst(t, onset_s: float, offset_s: float, magnitude: float) -> np.ndarray:
    """One burst at ``t`` (s), straight from the definition in the module docstring."""
    t = np.asarray(t, dtype=float)
    if offset_s <= onset_s:
        return np.zeros_like(t)
    inside = (t >= onset_s) & (t <= offset_s)
    shape = 0.5 * magnitude * (1.0 - np.cos(2.0 * np.pi * (t - onset_s) / (offset_s - onset_s)))
    return np.where(inside, shape, 0.0)


def single(group="VAS", onset=0.1, offset=0.5, magnitude=0.8, **kw) -> ExcitationPattern:
    spec = {group: [{"onset_s": onset, "offset_s": offset, "magnitude": magnitude}]}
    return ExcitationPattern.from_dict(spec, **kw)


def col(p: ExcitationPattern, g: str) -> int:
    return p.groups.index(g)


# ---------------------------------------------------------------------------------------------
# analytic properties
# ---------------------------------------------------------------------------------------------


def test_groups_and_vector_size():
    assert len(GROUPS) == 13
    p = ExcitationPattern.zeros()
    assert p.params.reshape(-1).shape == (156,)
    assert p.params.shape == (13, MAX_BURSTS, 3)
    assert p.groups == GROUPS


def test_peak_at_centre_zero_outside():
    p = single(onset=0.1, offset=0.5, magnitude=0.8)
    j = col(p, "VAS")
    assert p.evaluate(0.3)[j] == pytest.approx(0.8, abs=1e-15)
    for t in (-1.0, 0.0, 0.1, 0.5, 0.50001, 2.0):
        assert p.evaluate(t)[j] == pytest.approx(0.0, abs=1e-15)
    others = np.delete(p.evaluate(0.3), j)
    assert np.all(others == 0.0)
    # symmetric about the centre, rising on the first half
    t = np.linspace(0.1, 0.3, 50)
    u = p.evaluate(t)[:, j]
    np.testing.assert_allclose(u, p.evaluate(0.6 - t)[:, j], atol=1e-14)
    assert np.all(np.diff(u) > 0)


def test_matches_reference_formula():
    rng = np.random.default_rng(0)
    x = np.zeros((13, 4, 3))
    x[..., 0] = rng.uniform(0, 0.5, (13, 4))
    x[..., 1] = x[..., 0] + rng.uniform(0.05, 0.3, (13, 4))
    x[..., 2] = rng.uniform(0, 0.3, (13, 4))  # sums stay below 1: no clipping
    p = ExcitationPattern.from_vector(x.reshape(-1))
    t = np.linspace(-0.1, 1.0, 777)
    expected = np.zeros((t.size, 13))
    for g in range(13):
        for k in range(4):
            expected[:, g] += hann_burst(t, *x[g, k])
    np.testing.assert_allclose(p.evaluate(t), expected, atol=1e-14)
    for i in (0, 100, 500):
        np.testing.assert_allclose(p.evaluate(t[i]), expected[i], atol=1e-14)


def test_numpy_and_casadi_bursts_agree():
    """:func:`hann_bursts` on numpy arrays and on CasADi symbols (the compiled engine's graph)
    give the same values, inside, at the edges of and outside the bursts; a group's sum of
    them is :meth:`ExcitationPattern.evaluate`."""
    import casadi as ca

    rng = np.random.default_rng(3)
    x = np.zeros((13, 4, 3))
    x[..., 0] = rng.uniform(0, 0.5, (13, 4))
    x[..., 1] = x[..., 0] + rng.uniform(0.05, 0.3, (13, 4))
    x[..., 2] = rng.uniform(0, 1.0, (13, 4))
    x[2, 3] = 0.0  # an empty slot
    p = ExcitationPattern.from_vector(x.reshape(-1))
    args = (p.slot_onset_s, p.slot_omega_rad_per_s, p.slot_half_magnitude)
    n = args[0].size
    t, onset, omega, half = (
        ca.SX.sym(k, s) for k, s in (("t", 1), ("on", n), ("om", n), ("half", n))
    )
    f = ca.Function(
        "bursts", [t, onset, omega, half], [hann_bursts(casadi_namespace(), t, onset, omega, half)]
    )
    times = np.concatenate([np.linspace(-0.1, 1.0, 301), x[..., 0].ravel(), x[..., 1].ravel()])
    for tk in times:
        bursts = hann_bursts(NUMPY, tk, *args)
        np.testing.assert_allclose(np.asarray(f(tk, *args)).ravel(), bursts, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            np.clip(bursts.reshape(13, MAX_BURSTS).sum(axis=1), 0, 1),
            p.evaluate(float(tk)),
            rtol=0,
            atol=1e-14,
        )


def test_burst_integral():
    onset, offset, mag = 0.12, 0.47, 0.65
    p = single(onset=onset, offset=offset, magnitude=mag)
    j = col(p, "VAS")
    val, _ = quad(
        lambda t: p.evaluate(t)[j],
        onset - 0.1,
        offset + 0.1,
        points=[onset, offset],
        epsabs=1e-13,
        epsrel=1e-12,
    )
    assert val == pytest.approx(mag * (offset - onset) / 2, rel=1e-10)


def test_sum_is_clipped_to_one_and_floor():
    spec = {
        "SOL": [
            {"onset_s": 0.0, "offset_s": 1.0, "magnitude": 0.9},
            {"onset_s": 0.2, "offset_s": 0.8, "magnitude": 0.9},
        ]
    }
    p = ExcitationPattern.from_dict(spec)
    j = col(p, "SOL")
    assert p.evaluate(0.5)[j] == 1.0
    t = np.linspace(0, 1, 1001)
    assert p.evaluate(t)[:, j].max() == 1.0
    raw = hann_burst(t, 0.0, 1.0, 0.9) + hann_burst(t, 0.2, 0.8, 0.9)
    np.testing.assert_allclose(p.evaluate(t)[:, j], np.minimum(raw, 1.0), atol=1e-14)
    floored = ExcitationPattern.from_dict(spec, min_excitation=DEFAULT_MIN_EXCITATION)
    u = floored.evaluate(t)
    assert u.min() == pytest.approx(0.01)
    np.testing.assert_allclose(u[:, j], np.clip(raw, 0.01, 1.0), atol=1e-14)


def test_zero_length_burst_contributes_nothing():
    p = single(onset=0.3, offset=0.3, magnitude=1.0)
    assert np.all(p.evaluate(np.array([0.29, 0.3, 0.31])) == 0.0)


def test_side_overrides():
    spec = {
        "VAS": [{"onset_s": 0.1, "offset_s": 0.5, "magnitude": 0.5}],
        "VAS_l": [{"onset_s": 0.2, "offset_s": 0.6, "magnitude": 1.0}],
    }
    p = ExcitationPattern.from_dict(spec)
    assert p.groups[:13] == GROUPS and p.groups[13:] == ("VAS_l",)
    right, left = p.columns("r"), p.columns("l")
    u = p.evaluate(0.4)
    vas = GROUPS.index("VAS")
    assert u[right[vas]] == pytest.approx(0.5 * 0.5 * (1 - np.cos(2 * np.pi * 0.75)))
    assert u[left[vas]] == pytest.approx(1.0)
    np.testing.assert_array_equal(np.delete(right, vas), np.delete(left, vas))


# ---------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------


def _example_spec():
    return {
        "VAS": [
            {"onset_s": 0.1, "offset_s": 0.4, "magnitude": 0.8},
            {"onset_s": 0.5, "offset_s": 0.7, "magnitude": 0.3},
        ],
        "GMAX": [{"onset_s": 0.0, "offset_s": 0.9, "magnitude": 1.0}],
        "SOL_r": [{"onset_s": 0.25, "offset_s": 0.45, "magnitude": 0.2}],
    }


def test_json_round_trip(tmp_path):
    p = ExcitationPattern.from_dict(_example_spec(), min_excitation=0.01)
    path = tmp_path / "exc.json"
    path.write_text(json.dumps(p.to_dict()))
    q = ExcitationPattern.from_json(path)
    assert q == p
    assert q.min_excitation == 0.01
    data = json.loads(path.read_text())
    assert data["VAS"] == _example_spec()["VAS"]
    assert data["IL"] == []
    t = np.linspace(0, 1, 101)
    np.testing.assert_array_equal(q.evaluate(t), p.evaluate(t))


def test_vector_round_trip_and_ordering():
    rng = np.random.default_rng(5)
    x = np.zeros((13, 4, 3))
    x[..., 0] = rng.uniform(0, 0.5, (13, 4))
    x[..., 1] = x[..., 0] + rng.uniform(0.0, 0.5, (13, 4))
    x[..., 2] = rng.uniform(0, 1, (13, 4))
    v = x.reshape(-1)
    p = ExcitationPattern.from_vector(v)
    np.testing.assert_array_equal(p.params.reshape(-1), v)
    # documented ordering: entry 12 g + 3 k + j
    g, k = GROUPS.index("GAS"), 2
    assert tuple(v[12 * g + 3 * k : 12 * g + 3 * k + 3]) == tuple(p.params[g, k])
    assert ExcitationPattern.from_vector(p.params.reshape(-1)) == p
    # a JSON pattern maps to the vector with zero-padded slots and back
    q = ExcitationPattern.from_dict(_example_spec(), groups=GROUPS + ("SOL_r",))
    back = ExcitationPattern.from_vector(q.params.reshape(-1), groups=q.groups)
    np.testing.assert_array_equal(
        back.evaluate(np.linspace(0, 1, 51)), q.evaluate(np.linspace(0, 1, 51))
    )


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------


def _burst(onset=0.1, offset=0.3, magnitude=0.5):
    return {"onset_s": onset, "offset_s": offset, "magnitude": magnitude}


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (
            {"VAS": [_burst(), _burst(0.5, 0.3)]},
            r"VAS burst 2: onset_s 0\.5 is after offset_s 0\.3",
        ),
        ({"RF": [_burst(magnitude=1.2)]}, r"RF burst 1: magnitude 1\.2 outside \[0, 1\]"),
        ({"TA": [_burst(magnitude=-0.1)]}, r"TA burst 1: magnitude -0\.1 outside"),
        ({"VASX": [_burst()]}, r"unknown muscle group 'VASX'"),
        ({"HAM": [_burst(onset=float("nan"))]}, r"HAM burst 1: onset_s is not finite"),
        ({"HAM": [_burst(), _burst(offset=float("inf"))]}, r"HAM burst 2: offset_s is not finite"),
        ({"GAS": [_burst(onset="0.1")]}, r"GAS burst 1: onset_s must be a number, got str"),
        ({"GAS": [_burst(magnitude=True)]}, r"GAS burst 1: magnitude must be a number"),
        ({"PR": [_burst()] * 5}, r"PR: 5 bursts given, at most 4 allowed"),
        ({"IL": {"onset_s": 0.1}}, r"IL: expected a list of bursts"),
        ({"IL": [[0.1, 0.2, 0.3]]}, r"IL burst 1: expected an object"),
        ({"EXTDG": [{"onset_s": 0.1, "offset_s": 0.2}]}, r"EXTDG burst 1: missing \['magnitude'\]"),
        ({"FLXDG": [dict(_burst(), width=1)]}, r"FLXDG burst 1: unknown key\(s\) \['width'\]"),
        ({"SOL_x": [_burst()]}, r"unknown muscle group 'SOL_x'"),
    ],
)
def test_validation_messages_name_the_entry(spec, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        ExcitationPattern.from_dict(spec)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(spec, allow_nan=True))
    with pytest.raises(ValueError, match=message):
        ExcitationPattern.from_json(path)


def test_require_all():
    with pytest.raises(ValueError, match=r"missing muscle group\(s\) \['IL'"):
        ExcitationPattern.from_dict({"VAS": [_burst()]}, require_all=True)
    full = {g: [_burst()] for g in GROUPS}
    assert ExcitationPattern.from_dict(full, require_all=True).n_bursts == (1,) * 13


def test_from_vector_validation_names_entry():
    x = np.zeros(156)
    g = GROUPS.index("VAS")
    x[12 * g + 3 * 1 : 12 * g + 3 * 1 + 3] = [0.5, 0.3, 0.2]
    with pytest.raises(
        ValueError,
        match=r"VAS burst 2: onset_s 0\.5 is after offset_s 0\.3 "
        r"\(vector entries 39\.\.41\)",
    ):
        ExcitationPattern.from_vector(x)
    with pytest.raises(ValueError, match="156 entries"):
        ExcitationPattern.from_vector(np.zeros(155))
    x = np.zeros(156)
    x[2] = 2.0
    with pytest.raises(ValueError, match=r"IL burst 1: magnitude 2\.0 outside"):
        ExcitationPattern.from_vector(x)
    with pytest.raises(ValueError, match="min_excitation"):
        ExcitationPattern.from_vector(np.zeros(156), min_excitation=1.5)


def test_pattern_is_immutable():
    p = single()
    with pytest.raises(ValueError):
        p.params[0, 0, 0] = 1.0
    with pytest.raises(AttributeError):
        p.groups = ()  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# property test
# ---------------------------------------------------------------------------------------------

_burst_st = st.tuples(st.floats(-1.0, 2.0), st.floats(0.0, 1.5), st.floats(0.0, 1.0)).map(
    lambda b: (b[0], b[0] + b[1], b[2])
)


@settings(max_examples=60, deadline=None)
@given(
    bursts=st.lists(st.lists(_burst_st, min_size=4, max_size=4), min_size=13, max_size=13),
    times=st.lists(st.floats(-3.0, 5.0), min_size=1, max_size=20),
    umin=st.sampled_from([0.0, 0.01, 0.2]),
)
def test_output_always_within_bounds(bursts, times, umin):
    p = ExcitationPattern.from_vector(np.array(bursts).reshape(-1), min_excitation=umin)
    u = p.evaluate(np.array(times))
    assert u.shape == (len(times), 13)
    assert np.all(np.isfinite(u))
    assert np.all(u >= umin) and np.all(u <= 1.0)
    np.testing.assert_allclose(p.evaluate(times[0]), u[0], rtol=0, atol=1e-14)


def test_max_excitation_caps_the_sum_and_survives_json(tmp_path):
    """The summed bursts are clipped to [min_excitation, max_excitation] (against the slow
    reference burst); the cap is written to and read from JSON; bad caps are refused."""
    spec = {
        "VAS": [
            {"onset_s": 0.0, "offset_s": 0.4, "magnitude": 0.8},
            {"onset_s": 0.1, "offset_s": 0.3, "magnitude": 0.6},
        ]
    }
    p = ExcitationPattern.from_dict(spec, max_excitation=0.9, min_excitation=0.01)
    t = np.linspace(-0.1, 0.5, 301)
    ref = hann_burst(t, 0.0, 0.4, 0.8) + hann_burst(t, 0.1, 0.3, 0.6)
    col = p.groups.index("VAS")
    np.testing.assert_allclose(p.evaluate(t)[:, col], np.clip(ref, 0.01, 0.9), atol=1e-12)
    assert ref.max() > 0.9
    (tmp_path / "capped.json").write_text(json.dumps(p.to_dict()))
    assert ExcitationPattern.from_json(tmp_path / "capped.json") == p
    for bad in (0.0, 1.5, float("nan"), 0.01):
        with pytest.raises(ValueError, match="max_excitation"):
            ExcitationPattern.from_dict(spec, max_excitation=bad, min_excitation=0.01)
