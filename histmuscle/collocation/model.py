"""The symbolic jumper of the direct collocation (CasADi) on the forward simulator's model.

* :class:`CollocationModel`: :class:`SymbolicBody` (inverse dynamics,
  COM, contact with the force law of :mod:`histmuscle.model.contact`, the MTU path lengths of
  :class:`~histmuscle.model.paths.MusclePaths`: ``dL/dt = -R v``, moment arms ``R = -dL/dq``;
  or the polynomial path surrogates, ``paths="surrogate"``), the muscle plugin evaluated by
  :func:`histmuscle.muscles.base.mtu_dynamics` on CasADi symbols, and the joint passive torques
  of :class:`histmuscle.model.posture.JointPassive` (its documented formula, evaluated on
  CasADi symbols with the parameters from ``JointPassive.arrays``; the numpy version lives in
  ``JointPassive.torques`` / ``Jumper.passive_torques``).
* Node dynamics (implicit skeleton, explicit muscles)::

      res = rnea(q, v, a) - R(q)^T F - J_c^T f_c - tau_passive      (nv,)   N, N m
      xdot = muscle state rates (name-major layout of MuscleStateLayout)

  :meth:`CollocationModel.core_function` takes the MTU kinematics ``L, Ldot, R`` as inputs
  (so it can be checked against the simulator's path kinematics);
  :meth:`CollocationModel.node_function` closes it with the model's paths.
  :class:`histmuscle.collocation.symmetric.SymmetricCollocationModel` (base and one leg) is
  a drop-in :class:`CollocationModel`.
* :class:`Solution`: a solved NLP's node arrays (SI), as
  :func:`histmuscle.collocation.solver.solve` returns them.

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from histmuscle.collocation.path_surrogates import PathSurrogates, fit_path_surrogates
from histmuscle.maths import casadi_namespace
from histmuscle.model.excitations import GROUPS
from histmuscle.model.jumper_model import JumperModel
from histmuscle.model.posture import StandingPosture
from histmuscle.model.symbolic_body import SymbolicBody
from histmuscle.muscles.base import MuscleModel, mtu_dynamics

__all__ = ["G", "MIN_EXCITATION", "PATH_MODELS", "CollocationModel", "Solution"]

G = 9.81
MIN_EXCITATION = 0.01


PATH_MODELS = ("exact", "surrogate")
"""MTU path kinematics of :class:`CollocationModel`: ``exact``, the forward simulator's paths
(:meth:`SymbolicBody.mtu_lengths`; default), or ``surrogate``, polynomials fitted to them
(:mod:`histmuscle.collocation.path_surrogates`; moment-arm errors ~0.25 mm, 0.5 %). Why
exact: the stance is unstable, so small torque errors grow (e-folding ~0.1 s). A 90-node
radau2 optimum with the surrogates replayed in the simulator 24 mm off (hip-height RMSE);
its excitations on a 4x finer mesh drifted 31 mm from the simulator with the surrogates and
3 mm with the exact paths: the surrogates, not the discretisation, set the cross-check's
error. With the exact paths the optima replayed within 1.3-4.2 mm (90-100 nodes, 4 runs), at
~1.4x the cost of a KKT solve (2-8 % more Jacobian and Hessian nonzeros)."""


class CollocationModel:
    """The symbolic jumper (see the module docstring) of a
    :class:`~histmuscle.model.jumper_model.JumperModel`, or of one built from a muscle model
    and ``build_options`` (:meth:`JumperModel.build`). Build once (a few s).

    ``paths``: one of :data:`PATH_MODELS`, or fitted :class:`PathSurrogates` to use."""

    def __init__(
        self,
        model: JumperModel | str | MuscleModel = "hill",
        paths: str | PathSurrogates = "exact",
        **build_options: Any,
    ) -> None:
        if not isinstance(paths, PathSurrogates) and paths not in PATH_MODELS:
            raise ValueError(
                f"unknown path model {paths!r}; choose from {PATH_MODELS} or pass PathSurrogates"
            )
        if not isinstance(model, JumperModel):
            model = JumperModel.build(model, **build_options)
        elif build_options:
            raise TypeError(f"options {sorted(build_options)} apply when building a model")
        if not model.all_forces_on:
            raise ValueError("the collocation needs the full jumper (every force source on)")
        self.jumper = model
        self.plugin, self.body, self.table = model.plugin, model.body, model.table
        self.params, self.layout, self.n_mtu = model.params, model.layout, model.n_mtu
        self.cm, self.passive = model.contact, model.passive
        t = self.table
        self.nx, self.nq, self.nv = self.layout.size, self.body.nq, self.body.nv
        self.sb = SymbolicBody(self.body)
        self.contact = self.sb.contact_functions(self.cm)
        q = self.sb.q_symbol
        if paths == "exact":
            self.surrogates = None
            L = self.sb.mtu_lengths(model.paths, drop_root=True)
            self.path_function = ca.Function("mtu_paths", [q], [L, -ca.jacobian(L, q)])
        else:
            self.surrogates = (
                paths
                if isinstance(paths, PathSurrogates)
                else fit_path_surrogates(self.body, t, model.paths, seed=0)
            )
            self.path_function = self.surrogates.casadi_function()
        # group excitations -> MTU excitations (both legs share a group)
        self.group_index = np.array([GROUPS.index(g) for g in t.groups], dtype=np.intp)
        self.n_groups = len(GROUPS)
        self.group_matrix = np.eye(self.n_groups)[self.group_index]  # (n_mtu, n_groups)
        self.mass_kg = self.sb.total_mass
        self._core = self._node = self._implicit = None

    # -- coordinates: the identity here, the symmetric model's reduction in its subclass -----
    @property
    def full(self) -> CollocationModel:
        """The model with every coordinate and MTU (this one)."""
        return self

    def _full_coordinates(self, z: Any) -> Any:
        """(q, v or a) of this model -> of the full body (identity here)."""
        return z

    def _generalized(self, f: Any) -> Any:
        """Generalised forces of the full body -> this model's coordinates (identity here)."""
        return f

    def _path_kinematics(self, q: Any) -> tuple[Any, Any]:
        """MTU lengths (n_mtu,) m and moment arms (n_mtu, nv) m at ``q``
        (:attr:`path_function`)."""
        return self.path_function(q)

    @property
    def coordinate_multiplicity(self) -> np.ndarray:
        """(nq,) how many coordinates of the full body each of this model's stands for (ones
        here): the weights of sums over coordinates in the objectives."""
        return np.ones(self.nq)

    @property
    def group_mtu_counts(self) -> np.ndarray:
        """(n_groups,) MTUs of the full body per excitation group (the effort weights)."""
        return np.bincount(self.full.group_index, minlength=self.n_groups).astype(float)

    # row maps between the full body's layout and this model's (identity here; the symmetric
    # model overrides these four, everything below is written in terms of them)
    def reduce_coordinates(self, z: np.ndarray, what: str = "q") -> np.ndarray:
        """(nq_full, ...) coordinates (or rates) of the full body -> this model's rows."""
        return np.asarray(z, float)

    def reduce_mtu(self, z: np.ndarray, what: str = "MTU array") -> np.ndarray:
        """(n_mtu_full, ...) per-MTU rows -> this model's MTUs."""
        return np.asarray(z, float)

    def expand_coordinates(self, z: np.ndarray) -> np.ndarray:
        """This model's coordinate rows -> the full body's."""
        return np.asarray(z)

    def expand_mtu(self, z: np.ndarray) -> np.ndarray:
        """This model's per-MTU rows -> every MTU's (full order)."""
        return np.asarray(z)

    def reduce_x(self, x: np.ndarray) -> np.ndarray:
        """Muscle states in the full model's layout (name-major) -> this model's."""
        n, x = self.full.n_mtu, np.asarray(x, float)
        return np.concatenate(
            [
                self.reduce_mtu(x[i * n : (i + 1) * n], f"state {k}")
                for i, k in enumerate(self.layout.names)
            ]
        )

    def expand_x(self, x: np.ndarray) -> np.ndarray:
        """Muscle states in this model's layout -> the full model's."""
        n, x = self.n_mtu, np.asarray(x)
        return np.concatenate(
            [self.expand_mtu(x[i * n : (i + 1) * n]) for i in range(len(self.layout.names))]
        )

    def reduce_posture(self, posture: StandingPosture) -> StandingPosture:
        """A standing posture of the full body in this model's layout (one already in it is
        returned as is)."""
        if np.asarray(posture.q).shape[0] == self.nq:
            return posture
        return dataclasses.replace(
            posture,
            q=self.reduce_coordinates(posture.q, "posture q"),
            activation=self.reduce_mtu(posture.activation, "posture activation"),
            fibre_length=self.reduce_mtu(posture.fibre_length, "posture fibre length"),
        )

    def reduce_guess(self, guess: dict) -> dict:
        """A node guess (``q, v, a, x, vm``, ``xdot`` in the full model's layout) in this
        model's layout; other entries (``T``, group excitations ``u``, ``grf``...) are kept."""
        out = dict(guess)
        for k in ("q", "v", "a"):
            if k in guess:
                out[k] = self.reduce_coordinates(guess[k], f"guess {k}")
        for k in ("x", "xdot"):
            if k in guess:
                out[k] = self.reduce_x(guess[k])
        if "vm" in guess:
            out["vm"] = self.reduce_mtu(guess["vm"], "guess vm")
        return out

    def expand_solution(self, sol: Solution) -> Solution:
        """A solution of this model in the full model's layout (every coordinate and MTU)."""
        return dataclasses.replace(
            sol,
            q=self.expand_coordinates(sol.q.T).T,
            v=self.expand_coordinates(sol.v.T).T,
            a=self.expand_coordinates(sol.a.T).T,
            x=self.expand_x(sol.x.T).T,
            vm=self.expand_mtu(sol.vm.T).T,
        )

    # -- pieces -----------------------------------------------------------------------------
    def _symbols(self) -> tuple:
        """One node's SX symbols q, v, a, x, u (MTU excitations), vm and x's states by name."""
        n = self.n_mtu
        q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
        x, u, vm = ca.SX.sym("x", self.nx), ca.SX.sym("u", n), ca.SX.sym("vm", n)
        states = {k: x[i * n : (i + 1) * n] for i, k in enumerate(self.layout.names)}
        return q, v, a, x, u, vm, states

    def passive_torques(self, q: Any, v: Any) -> ca.SX:
        """JointPassive's formula on CasADi symbols (nv,), N m (zero on the base)."""
        return self._generalized(
            self.passive.torques(
                self.body, self._full_coordinates(q), self._full_coordinates(v), casadi_namespace()
            )
        )

    def core_function(self) -> ca.Function:
        """``(q, v, a, x, u, L, Ldot, R) -> (res, xdot, F, grf)`` (SX).

        ``x`` muscle states (layout order), ``u`` MTU excitations (n_mtu,), ``L, Ldot`` MTU
        lengths and lengthening rates (m, m/s), ``R`` moment arms (n_mtu, nv) m;
        ``res = rnea - R^T F - J_c^T f_c - tau_passive``; ``F`` tendon forces (N);
        ``grf`` total ground reaction (fx, fy), N.
        """
        if self._core is None:
            n = self.n_mtu
            q, v, a, x, u, _, states = self._symbols()
            L, Ld, R = ca.SX.sym("L", n), ca.SX.sym("Ldot", n), ca.SX.sym("R", n, self.nv)
            rates, out, _ = mtu_dynamics(
                casadi_namespace(), self.plugin, self.params, 0.0, u, L, Ld, states, {}
            )
            F = out.tendon_force_N
            res, grf = self._skeleton_residual(q, v, a, R, F)
            xdot = ca.vertcat(*[rates[k] for k in self.layout.names])
            self._core = ca.Function(
                "node_core",
                [q, v, a, x, u, L, Ld, R],
                [res, xdot, F, grf],
                ["q", "v", "a", "x", "u", "L", "Ldot", "R"],
                ["res", "xdot", "F", "grf"],
            )
        return self._core

    def node_function(self) -> ca.Function:
        """``(q, v, a, x, u) -> (res, xdot, F, grf)`` with the model's paths (SX)."""
        if self._node is None:
            q, v, a, x, u, _, _ = self._symbols()
            L, R = self._path_kinematics(q)
            Ld = -ca.mtimes(R, v)
            outs = self.core_function()(q, v, a, x, u, L, Ld, R)
            self._node = ca.Function(
                "node",
                [q, v, a, x, u],
                list(outs),
                ["q", "v", "a", "x", "u"],
                ["res", "xdot", "F", "grf"],
            )
        return self._node

    def _skeleton_residual(self, q, v, a, R, F) -> tuple:
        """Implicit skeleton dynamics ``rnea(q, v, a) - (R^T F + J_c^T f_c + tau_passive)``
        and the summed ground reaction (fx, fy), N."""
        qf, vf, af = (self._full_coordinates(z) for z in (q, v, a))
        fc, tau_c = self.contact.forces(qf, vf)
        tau = ca.mtimes(R.T, F) + self._generalized(tau_c) + self.passive_torques(q, v)
        grf = ca.vertcat(ca.sum1(fc[:, 0]), ca.sum1(fc[:, 1]))
        return self._generalized(self.sb.rnea(qf, vf, af)) - tau, grf

    def implicit_node_function(self) -> ca.Function:
        """``(q, v, a, x, u, vm) -> (res, xdot, eq, F, grf)``: implicit fibre dynamics.

        ``vm`` is the normalised fibre velocity (v / vmax, positive lengthening) as an NLP
        variable and ``eq`` the fibre force balance (normalised by Fmax) that
        :func:`mtu_dynamics` solves explicitly::

            a f_L(l_M) f_V(vm) + FE - FD - (f_T / cos(alpha) - f_P) = 0

        (De Groote et al. 2016's implicit formulation of the same equations; the explicit
        version's safeguards -- the 1e-3 floor on ``a f_L`` and the velocity clip at vmax --
        are replaced by bounds, vm in [-1, 1] and activation >= 0.01.) ``xdot`` has
        ``dl_M/dt = vm * vmax`` for the fibre length and the plugin's rates otherwise.
        """
        if self._implicit is None:
            from histmuscle.muscles.base import (
                activation_rate,
                context,
                fibre_equilibrium_residual,
            )

            m = casadi_namespace()
            q, v, a, x, u, vm, states = self._symbols()
            L, R = self._path_kinematics(q)
            Ld = -ca.mtimes(R, v)
            p = self.params
            act, lm = states["activation"], states["fibre_length"]
            s = context(m, p, 0.0, L, Ld, act, lm)
            vmax = m.const(p.vmax_lopt_per_s)
            s.fibre_velocity = vm * vmax
            eq = fibre_equilibrium_residual(m, self.plugin, p, s, states, {}, vm)
            rates = {
                "activation": activation_rate(m, p, u, act),
                "fibre_length": vm * vmax,
                **self.plugin.history_rates(m, p, s, states, {}),
            }
            F = s.fibre_force * s.cos_pennation * m.const(p.fmax_N)
            res, grf = self._skeleton_residual(q, v, a, R, F)
            xdot = ca.vertcat(*[rates[k] for k in self.layout.names])
            self._implicit = ca.Function(
                "node_implicit",
                [q, v, a, x, u, vm],
                [res, xdot, eq, F, grf],
                ["q", "v", "a", "x", "u", "vm"],
                ["res", "xdot", "eq", "F", "grf"],
            )
        return self._implicit

    def history_force_function(self) -> ca.Function:
        """``(q, v, x, vm) -> (fe_N, fd_N)``: the plugin's FE and its whole FD (N, per MTU;
        zero for plugins without history) at the fibre velocities ``vm`` (vmax l_opt / s), as
        :func:`mtu_dynamics` reports them."""
        from histmuscle.muscles.base import context, depression_force

        m = casadi_namespace()
        n = self.n_mtu
        q, v, _, x, _, vm, states = self._symbols()
        L, R = self._path_kinematics(q)
        s = context(
            m, self.params, 0.0, L, -ca.mtimes(R, v), states["activation"], states["fibre_length"]
        )
        s.fibre_velocity = vm * m.const(self.params.vmax_lopt_per_s)
        fe, _ = self.plugin.history_forces(m, self.params, s, states, {})
        fd = depression_force(m, self.plugin, self.params, s, states, {}, vm)
        fmax = m.const(self.params.fmax_N)
        return ca.Function(
            "history_forces",
            [q, v, x, vm],
            [ca.SX(fe) * fmax * ca.SX.ones(n), ca.SX(fd) * fmax * ca.SX.ones(n)],
            ["q", "v", "x", "vm"],
            ["fe_N", "fd_N"],
        )

    def com_function(self) -> ca.Function:
        """``(q, v) -> (com (3,), vcom (3,))``."""
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        qf, vf = self._full_coordinates(q), self._full_coordinates(v)
        return ca.Function(
            "com", [q, v], [self.sb.center_of_mass(qf), self.sb.center_of_mass_velocity(qf, vf)]
        )


@dataclass
class Solution:
    """Unpacked solution: node times (N,), q, v, a (N, nv), x (N, nx), u groups (N, 13)."""

    status: str
    success: bool
    iterations: int
    solve_time_s: float
    objective: float
    time_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    u: np.ndarray
    vm: np.ndarray
    stats: dict = field(default_factory=dict)
