"""Time meshes and collocation schemes, as linear maps on node arrays.

A mesh has ``n_nodes`` nodes (interval boundaries, ``K = n_nodes - 1`` intervals) and
``degree`` points per interval after its start: ``n_points = K * degree + 1`` points carry
the NLP's variables (the nodes themselves for one-step schemes), at normalised times
:attr:`Mesh.tau` in [0, 1]. A scheme is
written once as two local matrices (``degree + 1`` points x ``degree`` equations) so that
the defects of a state block ``Z`` with rates ``D`` (rows x points) over an interval are::

    Z_loc @ Cz - h * D_loc @ Cd = 0          h = T / K (interval length, s)

* ``backward_euler`` (degree 1): ``Z1 - Z0 - h D1``;
* ``trapezoidal`` (degree 1): ``Z1 - Z0 - h (D0 + D1) / 2``;
* ``radau<d>`` (Radau IIA collocation, e.g. ``radau3``): the Lagrange polynomial through
  ``Z`` at ``0, tau_1..tau_d`` (Radau points, ``tau_d = 1``) has the rates ``D`` at the
  collocation points: ``sum_r Z_r l_r'(tau_j) = h D_j``. Order ``2d - 1`` and L-stable (the
  stiff contact and fibre modes are damped, not rung as with the trapezoidal rule), stiffly
  accurate (the interval's end is a collocation point). ``radau1`` is backward Euler.

:meth:`Mesh.defects` assembles the global sparse matrices, so the NLP's defects are two
matrix products per block whatever the scheme.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Mesh", "SCHEMES", "local_scheme", "scheme_degree"]

SCHEMES = ("backward_euler", "trapezoidal", "radau<d> (e.g. radau3)")


def scheme_degree(scheme: str) -> int:
    """Points per interval of a scheme name (ValueError naming the scheme if unknown)."""
    if scheme in ("backward_euler", "trapezoidal"):
        return 1
    m = re.fullmatch(r"radau([1-9])", str(scheme))
    if m is None:
        raise ValueError(f"unknown collocation scheme {scheme!r}; choose from {SCHEMES}")
    return int(m.group(1))


def _radau_points(degree: int) -> np.ndarray:
    return np.r_[0.0, ca.collocation_points(degree, "radau")]


def local_scheme(scheme: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tau_loc (d+1,), Cz (d+1, d), Cd (d+1, d))`` of one interval (see module docstring)."""
    d = scheme_degree(scheme)
    if scheme == "backward_euler":
        return np.array([0.0, 1.0]), np.array([[-1.0], [1.0]]), np.array([[0.0], [1.0]])
    if scheme == "trapezoidal":
        return np.array([0.0, 1.0]), np.array([[-1.0], [1.0]]), np.array([[0.5], [0.5]])
    tau = _radau_points(d)
    cz = np.array([np.polyder(_lagrange(tau, r))(tau[1:]) for r in range(d + 1)])
    cd = np.vstack([np.zeros((1, d)), np.eye(d)])
    return tau, cz, cd


def _lagrange(nodes: np.ndarray, r: int) -> np.poly1d:
    """l_r(t) = prod_{s != r} (t - nodes_s) / (nodes_r - nodes_s)."""
    others = np.delete(nodes, r)
    return np.poly1d(others, r=True) / np.prod(nodes[r] - others)


def _local_quadrature(scheme: str) -> np.ndarray:
    """Weights (d+1,) of the interval's quadrature on [0, 1] (the scheme's own rule)."""
    if scheme == "trapezoidal":
        return np.array([0.5, 0.5])
    tau, _, _ = local_scheme(scheme)
    d = len(tau) - 1
    if d == 1:
        return np.array([0.0, 1.0])
    # Radau quadrature: integrate the Lagrange basis through the collocation points
    return np.r_[0.0, [np.polyint(_lagrange(tau[1:], j))(1.0) for j in range(d)]]


@dataclass(frozen=True)
class Mesh:
    """``n_nodes`` uniform nodes on [0, 1]; ``degree`` points per interval."""

    n_nodes: int
    degree: int = 1

    def __post_init__(self) -> None:
        if self.degree < 1 or self.n_nodes < 2:
            raise ValueError(
                f"a mesh needs at least 2 nodes and degree >= 1, got "
                f"{self.n_nodes} nodes, degree {self.degree}"
            )

    @classmethod
    def for_schemes(cls, n_nodes: int, *schemes: str) -> Mesh:
        """The mesh the schemes share (they must have the same degree)."""
        degrees = {scheme_degree(s) for s in schemes}
        if len(degrees) != 1:
            raise ValueError(
                f"schemes {schemes} mix degrees {sorted(degrees)}; use one "
                "Radau degree for every block, or only one-step schemes"
            )
        return cls(int(n_nodes), degrees.pop())

    @classmethod
    def from_points(cls, n_points: int, degree: int) -> Mesh:
        """The mesh with ``n_points`` points (ValueError unless 1 + K * degree)."""
        if n_points < 2 or (n_points - 1) % degree:
            raise ValueError(
                f"{n_points} points do not make a mesh of degree {degree} "
                f"(1 + K * {degree} points needed)"
            )
        return cls((n_points - 1) // degree + 1, degree)

    @property
    def n_intervals(self) -> int:
        return self.n_nodes - 1

    @property
    def n_points(self) -> int:
        return self.n_intervals * self.degree + 1

    @cached_property
    def tau(self) -> np.ndarray:
        """Normalised point times (n_points,), 0 ... 1."""
        if self.degree == 1:
            return np.linspace(0.0, 1.0, self.n_points)
        loc = _radau_points(self.degree)[1:]
        K = self.n_intervals
        return np.r_[0.0, ((np.arange(K)[:, None] + loc[None, :]) / K).ravel()]

    @cached_property
    def control_tau(self) -> np.ndarray:
        """Normalised times (n_points,) at which to sample a continuous excitation for this
        mesh: the points themselves for degree 1; on a Radau mesh, where the excitation is
        held over each interval, the middle of the point's interval (t = 0: the first)."""
        if self.degree == 1:
            return self.tau
        K, d = self.n_intervals, self.degree
        k = np.maximum(np.arange(self.n_points) - 1, 0) // d
        return (k + 0.5) / K

    def interval_columns(self, k: int) -> np.ndarray:
        """Point indices of interval ``k`` (its start and its ``degree`` points)."""
        return np.arange(k * self.degree, (k + 1) * self.degree + 1)

    def _assemble(self, local: np.ndarray) -> ca.DM:
        d, K = self.degree, self.n_intervals
        big = np.zeros((self.n_points, K * d))
        for k in range(K):
            big[k * d : (k + 1) * d + 1, k * d : (k + 1) * d] += local
        return ca.sparsify(ca.DM(big))

    def defects(self, Z: Any, D: Any, h: Any, scheme: str) -> Any:
        """Defects (rows, K * degree) of a block ``Z`` with rates ``D`` (rows, n_points)."""
        if scheme_degree(scheme) != self.degree:
            raise ValueError(f"scheme {scheme!r} does not fit a mesh of degree {self.degree}")
        _, cz, cd = local_scheme(scheme)
        return ca.mtimes(Z, self._assemble(cz)) - h * ca.mtimes(D, self._assemble(cd))

    def quadrature(self, scheme: str) -> np.ndarray:
        """Weights (n_points,) of the integral over [0, 1] of a function sampled at the
        points (the scheme's own rule; multiply by the duration)."""
        loc = _local_quadrature(scheme)
        w = np.zeros(self.n_points)
        for k in range(self.n_intervals):
            w[self.interval_columns(k)] += loc
        return w / self.n_intervals

    def hold(self, values: np.ndarray, tie_start: bool = True) -> np.ndarray:
        """Columns of ``values`` (rows, n_points) made equal as :meth:`hold_pairs` says: held
        at each interval's end value within the interval (a Radau mesh's piecewise-constant
        control) and, with ``tie_start``, at t = 0 the first interval's value."""
        out = np.array(values, float, copy=True)
        for i, j in self.hold_pairs(tie_start):
            out[:, i] = out[:, j]
        return out

    def hold_pairs(self, tie_start: bool = True) -> list[tuple[int, int]]:
        """(point, interval-end point) pairs of equal control: the points inside each
        interval (degree > 1) and, with ``tie_start``, the point at t = 0 (for schemes that do
        not use the rate at an interval's start -- backward Euler, Radau -- the control there
        acts on nothing and would be a free variable of the NLP)."""
        d = self.degree
        pairs = [(0, d)] if tie_start else []
        for k in range(self.n_intervals):
            pairs += [(int(c), (k + 1) * d) for c in self.interval_columns(k)[1:-1]]
        return pairs
