"""The math namespace: numpy and CasADi give the same values for every function."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.maths import NUMPY, casadi_namespace

X = np.array([-7.0, -np.pi, -1.3, -0.2, 0.0, 0.4, 1.0, 2.0 * np.pi, 11.0])


@pytest.mark.parametrize("name", ["cos", "exp", "sinh", "asinh", "tanh", "fabs"])
def test_unary_functions_agree(name: str) -> None:
    import casadi as ca

    x = ca.SX.sym("x", X.size)
    f = ca.Function(name, [x], [getattr(casadi_namespace(), name)(x)])
    np.testing.assert_allclose(
        np.asarray(f(X)).ravel(), getattr(NUMPY, name)(X), rtol=1e-14, atol=1e-15
    )


def test_cos_values() -> None:
    np.testing.assert_allclose(
        NUMPY.cos(np.array([0.0, np.pi / 3, np.pi])), [1.0, 0.5, -1.0], atol=1e-15
    )
    assert NUMPY.cos(2.0 * np.pi) == 1.0  # a burst phase clipped at 2 pi gives exactly 0
