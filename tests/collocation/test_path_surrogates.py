"""Polynomial MTU-length surrogates against the exact paths of histmuscle.model.paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from histmuscle.collocation.path_surrogates import (
    LENGTH_TOL_M,
    MOMENT_ARM_TOL_M,
    PathSurrogates,
    default_cache_dir,
    fit_path_surrogates,
    fit_ranges,
)
from histmuscle.model.body import Body, load_body
from histmuscle.model.paths import MusclePaths, load_muscle_table, moment_arms, mtu_lengths


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):
    body = load_body()
    table = load_muscle_table()
    paths = MusclePaths(body, table)
    cache = tmp_path_factory.mktemp("surrogates") / "paths.npz"
    sur = fit_path_surrogates(body, table, paths, seed=0, cache_path=cache)
    return body, table, paths, sur, cache


def uniform_postures(body: Body, n: int, seed: int) -> np.ndarray:
    """Independent uniform random postures inside the fit box (root at a random pose)."""
    rng = np.random.default_rng(seed)
    box = fit_ranges(body)
    q = rng.uniform(box[:, 0], box[:, 1], size=(n, body.nq))
    q[:, :3] = rng.uniform(-1.0, 1.0, size=(n, 3))
    return q


def test_accuracy_on_independent_sample(setup) -> None:
    body, table, paths, sur, _ = setup
    q = uniform_postures(body, 1200, seed=2024)
    e_len, e_arm = sur.errors_against(paths, q)
    worst_l, worst_r = int(np.argmax(e_len)), int(np.argmax(e_arm))
    print(
        f"\nmax length error {e_len.max() * 1e3:.4f} mm ({table.names[worst_l]}), "
        f"max moment-arm error {e_arm.max() * 1e3:.4f} mm ({table.names[worst_r]}); "
        f"fit validation {sur.max_errors()}; degrees {sorted(set(sur.degrees().values()))}"
    )
    bad = [
        (n, el, er)
        for n, el, er in zip(table.names, e_len, e_arm, strict=True)
        if el >= LENGTH_TOL_M or er >= MOMENT_ARM_TOL_M
    ]
    assert not bad, bad
    assert sur.max_errors()["length_m"] < LENGTH_TOL_M
    assert sur.max_errors()["moment_arm_m"] < MOMENT_ARM_TOL_M


def test_crossings(setup) -> None:
    body, table, _, sur, _ = setup
    crossed = sur.crossed_coordinates()
    names = body.coordinate_names

    def coords(mtu: str) -> set[str]:
        return {names[j] for j in crossed[mtu]}

    assert coords("soleus_r") == {"ankle_r"}
    assert coords("rect_fem_l") == {"hip_l", "knee_l"}
    assert coords("med_gas_r") == {"knee_r", "ankle_r"}
    assert coords("flex_dig_r") == {"ankle_r", "midfoot_r", "toe_r"}
    assert all(not ({"trunk_tx", "trunk_ty", "trunk_rz"} & coords(n)) for n in table.names)


def test_casadi_matches_numpy_and_its_own_derivative(setup) -> None:
    import casadi as ca

    body, _, _, sur, _ = setup
    f = sur.casadi_function()
    q_sym = ca.SX.sym("q", body.nq)
    L_sym, R_sym = f(q_sym)
    jac = ca.Function("dL", [q_sym], [ca.jacobian(L_sym, q_sym)])
    for q in uniform_postures(body, 5, seed=9):
        L_np, R_np = sur.lengths_and_moment_arms(q)
        L_ca, R_ca = f(q)
        assert np.allclose(np.array(L_ca).ravel(), L_np, rtol=0, atol=1e-12)
        assert np.allclose(np.array(R_ca), R_np, rtol=0, atol=1e-12)
        # moment arms are exactly -dL/dq of the surrogate
        assert np.allclose(-np.array(jac(q)), R_np, rtol=0, atol=1e-10)
    # batch numpy evaluation agrees with single postures
    qs = uniform_postures(body, 4, seed=10)
    L_batch = sur.lengths(qs)
    assert np.allclose(L_batch[2], sur.lengths(qs[2]), rtol=0, atol=1e-15)
    rate = sur.casadi_length_rate_function()
    v = np.linspace(-1.0, 1.0, body.nv)
    assert np.allclose(np.array(rate(qs[0], v)[1]).ravel(), -sur.moment_arms(qs[0]) @ v)


def test_neutral_posture_close_to_exact(setup) -> None:
    body, _, paths, sur, _ = setup
    data = body.new_data()
    q = body.neutral()
    assert np.max(np.abs(sur.lengths(q) - mtu_lengths(paths, data, q))) < LENGTH_TOL_M
    assert np.max(np.abs(sur.moment_arms(q) - moment_arms(paths, data, q))) < MOMENT_ARM_TOL_M


def test_cache_roundtrip(setup, tmp_path: Path) -> None:
    body, table, paths, sur, cache = setup
    assert cache.is_file()
    again = fit_path_surrogates(body, table, paths, seed=0, cache_path=cache)
    assert again.key == sur.key
    for a, b in zip(again.polys, sur.polys, strict=True):
        assert np.array_equal(a.coefficients, b.coefficients)
        assert np.array_equal(a.exponents, b.exponents)
    copy = PathSurrogates.load(sur.save(tmp_path / "copy.npz"))
    q = uniform_postures(body, 3, seed=5)
    assert np.array_equal(copy.lengths(q), sur.lengths(q))
    repo = Path(__file__).resolve().parents[2]
    assert repo not in default_cache_dir().resolve().parents
