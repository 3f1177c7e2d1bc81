"""Collocation schemes as matrices: exactness on polynomials, order of convergence and
stiff damping on z' = lambda z (analytic solution), and input validation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from histmuscle.collocation.mesh import Mesh, local_scheme, scheme_degree

RADAU = ("radau1", "radau2", "radau3")


@pytest.mark.parametrize("scheme", RADAU)
def test_radau_defects_vanish_on_polynomials_up_to_the_degree(scheme):
    d = scheme_degree(scheme)
    mesh = Mesh(5, d)
    T = 0.7
    t = T * mesh.tau
    for p in range(d + 1):
        Z = t[None, :] ** p
        D = p * t[None, :] ** (p - 1) if p else np.zeros_like(Z)
        err = np.array(mesh.defects(ca.DM(Z), ca.DM(D), T / mesh.n_intervals, scheme))
        assert np.max(np.abs(err)) < 1e-12, p
    # ... and not on degree d + 1 (the check can fail)
    Z = t[None, :] ** (d + 1)
    D = (d + 1) * t[None, :] ** d
    err = np.array(mesh.defects(ca.DM(Z), ca.DM(D), T / mesh.n_intervals, scheme))
    assert np.max(np.abs(err)) > 1e-6


@pytest.mark.parametrize("scheme", [*RADAU, "trapezoidal"])
def test_quadrature_is_exact_to_its_order(scheme):
    d = scheme_degree(scheme)
    mesh = Mesh(4, d)
    exact_to = 1 if scheme == "trapezoidal" else 2 * d - 2
    w = mesh.quadrature(scheme)
    assert w.sum() == pytest.approx(1.0, abs=1e-14)
    for p in range(exact_to + 1):
        assert w @ mesh.tau**p == pytest.approx(1.0 / (p + 1), abs=1e-13)


def _solve_linear(scheme: str, lam: float, n_intervals: int, T: float = 1.0) -> float:
    """z(T) of the collocation equations for z' = lam z, z(0) = 1 (one linear solve)."""
    d = scheme_degree(scheme)
    mesh = Mesh(n_intervals + 1, d)
    _, cz, cd = local_scheme(scheme)
    h = T / n_intervals
    z = 1.0
    for _ in range(n_intervals):
        # z0 * cz[0] + Z @ cz[1:] = h * lam * (z0 * cd[0] + Z @ cd[1:])
        A = (cz[1:] - h * lam * cd[1:]).T
        b = -(cz[0] - h * lam * cd[0]) * z
        z = float(np.linalg.solve(A, b)[-1])
    assert mesh.n_intervals == n_intervals
    return z


@pytest.mark.parametrize(
    "scheme,order", [("backward_euler", 1), ("trapezoidal", 2), ("radau2", 3), ("radau3", 5)]
)
def test_order_of_convergence_on_a_linear_ode(scheme, order):
    lam = -2.0
    errs = [abs(_solve_linear(scheme, lam, k) - np.exp(lam)) for k in (4, 8, 16)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > order - 0.3), rates


def test_radau_damps_stiff_modes_where_the_trapezoidal_rule_rings():
    # h * lambda = -1000: the contact and fibre modes of the jumper at a coarse mesh
    trap = _solve_linear("trapezoidal", -1e4, 10)
    assert abs(trap) > 0.5  # (1 + h lam / 2) / (1 - h lam / 2) ~ -1 per step
    for scheme in ("radau2", "radau3", "backward_euler"):
        assert abs(_solve_linear(scheme, -1e4, 10)) < 1e-6


def test_hold_makes_the_control_piecewise_constant():
    mesh = Mesh(3, 3)
    assert mesh.n_points == 7
    u = np.arange(7.0)[None, :]
    held = mesh.hold(u)
    np.testing.assert_array_equal(held, [[3, 3, 3, 3, 6, 6, 6]])
    for i, j in mesh.hold_pairs():
        assert held[0, i] == held[0, j]
    np.testing.assert_array_equal(Mesh(5).hold(u[:, :5], tie_start=False), u[:, :5])
    np.testing.assert_array_equal(Mesh(5).hold(u[:, :5]), [[1, 1, 2, 3, 4]])


def test_bad_meshes_and_schemes_are_refused_by_name():
    with pytest.raises(ValueError, match="1 \\+ K \\* 3"):
        Mesh.from_points(50, 3)
    with pytest.raises(ValueError, match="at least 2 nodes"):
        Mesh(1, 2)
    with pytest.raises(ValueError, match="radau9x"):
        scheme_degree("radau9x")
    with pytest.raises(ValueError, match="mix degrees"):
        Mesh.for_schemes(7, "radau3", "backward_euler")
    with pytest.raises(ValueError, match="does not fit"):
        Mesh(3, 3).defects(ca.DM.zeros(1, 7), ca.DM.zeros(1, 7), 0.1, "radau2")
