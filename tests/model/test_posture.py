"""The standing posture's solver: its structured Jacobian against plain finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.model.body import load_body
from histmuscle.model.posture import _NP, JointPassive, _residual_jacobian, _Statics


def _column_differences(f, z: np.ndarray, h: float, central: bool) -> np.ndarray:
    f0 = f(z)
    J = np.empty((f0.size, z.size))
    for j in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (f(zp) - f(zm)) / (2 * h) if central else (f(zp) - f0) / h
    return J


@pytest.mark.parametrize("central", [True, False])
def test_the_structured_jacobian_equals_finite_differences_of_the_whole_residual(central):
    """Off equilibrium (activations spread over their range, a made-up posture): the
    activation columns from one perturbation of all groups through R^T F equal column-by-
    column differences of the whole residual (COM row included, whose activation columns
    are zero)."""
    st = _Statics(0.15, -0.2, 0.04, load_body(), JointPassive(), None)
    rng = np.random.default_rng(3)
    z = np.r_[0.93, 0.05, 0.02, -0.03, 0.01, rng.uniform(0.02, 0.9, 13)]
    got = _residual_jacobian(st, z, central=central)
    ref = _column_differences(st.residual, z, 1e-7, central)
    assert got.shape == ref.shape
    assert np.abs(ref[:, _NP:]).max() > 1.0  # the activation columns are not trivially zero
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 * np.abs(ref).max())


def test_standing_posture_does_not_depend_on_blas_threads(printed_with_blas_threads) -> None:
    """Solved with 1 or 2 BLAS threads, the posture is the same to the bit (OpenBLAS's thread
    split changes the rounding of SLSQP's and lstsq's factorisations by ~1e-12 otherwise, and
    a jump from it can take another step path)."""
    code = (
        "from histmuscle.model.posture import standing_posture as s;"
        "p=s();print([float(x).hex() for x in [*p.q, *p.activation, *p.fibre_length]])"
    )
    out = printed_with_blas_threads(code)
    assert out["1"] and out["1"] == out["2"]
