"""The warm hybrid integrator of the sundials engine on a system with a known solution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from histmuscle.simulate.sundials import integrate_warm

T_CROSS = np.log(2.0)  # y = exp(-t) reaches 0.5


def _switched_decay(dc: float, rtol: float = 1e-6, atol: float = 1e-9):
    """y' = -y + c, c = 0 until y falls to 0.5 (at ln 2), then c = ``dc`` (latched): the
    right-hand side jumps by ``dc`` at the event. Returns (solution, t, exact y)."""
    t = np.linspace(0.0, 2.0, 201)
    sol = integrate_warm(
        roots=lambda tt, y, p: np.array([y[0] - 0.5]),
        update=lambda tt, y, d: (y, {"on": np.array([1.0 if (y[0] < 0.5 or d["on"][0])
                                                     else 0.0])}),
        rhs=lambda tt, y, p: np.array([-y[0] + p[0]]),
        jac=lambda tt, y, p: np.array([-1.0]),
        sparsity=sparse.csc_matrix(np.ones((1, 1))),
        params=lambda d: np.array([dc * d["on"][0]]),
        y0=np.array([1.0]), d0={"on": np.array([0.0])}, t_eval=t, rtol=rtol, atol=atol)
    after = t > T_CROSS
    exact = np.where(after, dc + (0.5 - dc) * np.exp(-(t - T_CROSS)), np.exp(-t))
    return sol, t, exact


@pytest.mark.parametrize("dc, restarts", [(1e-7, 1), (0.3, 2)])
def test_a_jump_the_error_test_absorbs_steps_on_and_a_large_one_restarts(dc, restarts):
    """A right-hand-side jump of 1e-7 (h df ~1e-3 in the error norm) is integrated through
    warm; one of 0.3 restarts CVODES. Both follow the exact piecewise exponential."""
    sol, t, exact = _switched_decay(dc)
    assert sol.n_events == 1
    assert abs(sol.event_times[0] - T_CROSS) < 1e-5  # y's own error over |y'| = 0.5
    assert sol.n_restarts == restarts
    err = np.abs(sol.y[:, 0] - exact)
    assert err.max() < 2e-5, f"largest error {err.max():.2e}"
