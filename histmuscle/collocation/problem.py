"""Direct collocation of the jumper (CasADi + IPOPT) on the forward simulator's model.

Pieces, in the order they build on each other:

* :class:`CollocationModel`: the symbolic model -- :class:`SymbolicBody` (inverse dynamics,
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
* :func:`build_standing` / :func:`build_jump`: collocation NLPs (``q, v, a``, muscle states,
  fibre velocities and the 13 group excitations at every mesh point; both legs share a
  group's excitation as in :class:`histmuscle.model.excitations.ExcitationPattern`). The
  defects come from :mod:`histmuscle.collocation.mesh` (one matrix form for every scheme):
  ``scheme`` for the skeleton (here :data:`SKELETON_SCHEME`, trapezoidal for dq/dt = v and
  backward Euler for dv/dt = a; or ``radau2``/``radau3`` for every state, the default of
  :func:`histmuscle.collocation.run.collocate_to_dir`), ``muscle_scheme`` for the stiff muscle
  states (backward Euler after one-step skeleton schemes). On a Radau mesh the excitations
  are held over each interval (equality constraints). Variables and constraints are scaled
  (:class:`Scaling`: ``w = scale * w_tilde``; residuals / typical torque; defects /
  ``min(h * typical rate, typical value)``); :attr:`NLP.unpack` returns SI. The NLP is
  written as ``outer(w, Y, p)`` with ``Y`` the point function (:func:`_point_function`: the
  node dynamics and COM of one point) at every point, so that :func:`solve` can hand IPOPT
  derivatives assembled from one point's (:mod:`histmuscle.collocation.hessian`).
  :class:`histmuscle.collocation.symmetric.SymmetricCollocationModel` (base and one leg) is
  a drop-in :class:`CollocationModel`.
* Warm starts: :func:`consistent_guess` integrates the NLP's own discretised equations node
  by node (KINSOL Newton per interval) for given excitations, so IPOPT starts feasible.
* :func:`solve` (IPOPT, MUMPS, structured derivatives, solver cached per NLP) and
  :func:`solve_continuation` (tracking weight ``beta`` of the warm start's kinematics/GRF
  lowered stage by stage to 0).

With the exact Hessian of the scaled NLP, a consistent warm start and a monotone barrier,
tracking problems on 50 nodes converge in about 100 iterations (``bench/bench_collocation.py``).

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import dataclasses
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from histmuscle.blas import one_thread
from histmuscle.collocation.mesh import Mesh, local_scheme, scheme_degree
from histmuscle.collocation.path_surrogates import PathSurrogates, fit_path_surrogates
from histmuscle.maths import casadi_namespace
from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import ContactModel, ContactParams, ContactPointTable
from histmuscle.model.excitations import GROUPS
from histmuscle.model.paths import MusclePaths, MuscleTable, load_muscle_table
from histmuscle.model.posture import JointPassive, StandingPosture
from histmuscle.model.symbolic_body import SymbolicBody
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel, mtu_dynamics
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.resources import data_file

if TYPE_CHECKING:
    from histmuscle.simulate.results import Trajectory

__all__ = [
    "CollocationModel",
    "NLP",
    "Solution",
    "build_jump",
    "build_standing",
    "consistent_guess",
    "default_scaling",
    "excitations_from_trajectory",
    "guess_from_trajectory",
    "guess_reference",
    "mesh_of",
    "solve",
    "solve_continuation",
    "G",
]

G = 9.81
MIN_EXCITATION = 0.01
GRF_RATE_WEIGHT = 3e-5
"""Weight (m of jump height per (body weight / s)^2 s) of the integrated squared rate of the
ground reaction in the predictive jump's objective. Without it some optima (3 of 8 at 100
radau2/radau3 nodes) leaned on impacts the mesh cannot resolve: the GRF rising and falling
at 200-300 BW/s within a few points (integral 700-1600 (BW/s)^2 s, peaks up to 4.9 BW), and
their excitations replayed in the forward simulator jumped 7-21 cm lower; resolved optima
have integrals ~105 and peak rates ~65 BW/s (at take-off). At this weight such a spike costs
2-5 cm of height, a resolved jump ~3 mm; with it no optimum of the 11 runs since had a spike."""
ACTIVATION_MAX = 1.2
_RES_SCALE = 0.01  # dynamics residuals (N, N m) are imposed as res * _RES_SCALE = 0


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
    """The symbolic jumper (see the module docstring). Build once (a few s).

    ``paths``: one of :data:`PATH_MODELS`, or fitted :class:`PathSurrogates` to use."""

    def __init__(
        self,
        muscle_model: str | MuscleModel = "hill",
        body: Body | None = None,
        table: MuscleTable | None = None,
        paths: str | PathSurrogates = "exact",
        contact_params: ContactParams | None = None,
        passive: JointPassive | None = None,
    ) -> None:
        if not isinstance(paths, PathSurrogates) and paths not in PATH_MODELS:
            raise ValueError(
                f"unknown path model {paths!r}; choose from {PATH_MODELS} or pass PathSurrogates"
            )
        t0 = time.perf_counter()
        self.plugin = registry.get(muscle_model) if isinstance(muscle_model, str) else muscle_model
        self.body = body if body is not None else load_body()
        self.table = table if table is not None else load_muscle_table()
        t = self.table
        # as histmuscle.simulate.jumper.Jumper builds them
        self.params = MuscleParams(
            t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m, t.pennation_rad, t.vmax_lopt_per_s
        )
        self.n_mtu = t.n
        self.layout = MuscleStateLayout.of(self.plugin, self.n_mtu)
        self.nx = self.layout.size
        self.nq = self.body.nq
        self.nv = self.body.nv
        self.cm = ContactModel(
            self.body.model,
            ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params
            if contact_params is not None
            else ContactParams.from_json(data_file("contact_default.json")),
        )
        self.passive = passive if passive is not None else JointPassive()
        self.sb = SymbolicBody(self.body)
        self.contact = self.sb.contact_functions(self.cm)
        q = self.sb.q_symbol
        if paths == "exact":
            self.surrogates = None
            L = self.sb.mtu_lengths(MusclePaths(self.body, t), drop_root=True)
            self.path_function = ca.Function("mtu_paths", [q], [L, -ca.jacobian(L, q)])
        else:
            self.surrogates = (
                paths
                if isinstance(paths, PathSurrogates)
                else fit_path_surrogates(self.body, t, MusclePaths(self.body, t), seed=0)
            )
            self.path_function = self.surrogates.casadi_function()
        # group excitations -> MTU excitations (both legs share a group)
        self.group_index = np.array([GROUPS.index(g) for g in t.groups], dtype=np.intp)
        self.n_groups = len(GROUPS)
        gm = np.zeros((self.n_mtu, self.n_groups))
        gm[np.arange(self.n_mtu), self.group_index] = 1.0
        self.group_matrix = gm
        self.mass_kg = self.sb.total_mass
        self._core: ca.Function | None = None
        self._node: ca.Function | None = None
        self._implicit: ca.Function | None = None
        self.build_time_s = time.perf_counter() - t0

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
            nq, nv, n = self.nq, self.nv, self.n_mtu
            q, v, a = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
            x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", n)
            L, Ld, R = ca.SX.sym("L", n), ca.SX.sym("Ldot", n), ca.SX.sym("R", n, nv)
            states = {k: x[i * n : (i + 1) * n] for i, k in enumerate(self.layout.names)}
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
            q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
            x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.n_mtu)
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
            nq, nv, n = self.nq, self.nv, self.n_mtu
            q, v, a = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv)
            x, u, vm = ca.SX.sym("x", self.nx), ca.SX.sym("u", n), ca.SX.sym("vm", n)
            L, R = self._path_kinematics(q)
            Ld = -ca.mtimes(R, v)
            states = {k: x[i * n : (i + 1) * n] for i, k in enumerate(self.layout.names)}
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
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        x, vm = ca.SX.sym("x", self.nx), ca.SX.sym("vm", n)
        L, R = self._path_kinematics(q)
        states = {k: x[i * n : (i + 1) * n] for i, k in enumerate(self.layout.names)}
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


# ---------------------------------------------------------------------------------------------
# NLPs
# ---------------------------------------------------------------------------------------------

SKELETON_SCHEME = ("trapezoidal", "backward_euler")
"""The first-order skeleton discretisation: dq/dt = v trapezoidal, dv/dt = a backward Euler
(the fully trapezoidal scheme rings on the stiff toe contact, full backward Euler is further
off). The schemes: :data:`histmuscle.collocation.mesh.SCHEMES`; Radau IIA (``radau2``) is
the accurate one (:data:`histmuscle.collocation.run.DEFAULT_SCHEME`)."""
_BLOCKS = ("q", "v", "a", "x", "u", "vm")


@dataclass
class Scaling:
    """Typical magnitudes the NLP is scaled by (SI units of each block).

    Decision variables are ``w = scale * w_tilde`` (IPOPT sees ``w_tilde``; :attr:`NLP.unpack`
    returns SI); the node residuals are divided by :attr:`res` (N for the base translations,
    N m otherwise), the fibre force balances are already normalised by Fmax, and the defect of
    a state ``z`` with rate ``zdot`` is divided by ``min(h * rate scale, scale of z)``.
    """

    T: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    u: np.ndarray
    vm: np.ndarray
    xdot: np.ndarray
    res: np.ndarray
    h: float

    def vector(self, N: int, free_time: bool) -> np.ndarray:
        """Scale of every entry of ``w`` (layout of :func:`_stack`)."""
        return _stack(
            np.array([self.T]) if free_time else np.zeros(0),
            *(np.tile(np.asarray(getattr(self, k), float)[:, None], (1, N)) for k in _BLOCKS),
        )


def default_scaling(
    cm: CollocationModel,
    N: int,
    T: float,
    guess: dict | None = None,
    n_intervals: int | None = None,
) -> Scaling:
    """Scales from a (consistent) guess where it has them, else typical values.

    q: 1 (rad, m); v, a, muscle-state rates: the largest magnitude per row over the guess
    (floors 1 rad/s, 10 rad/s^2, 1/s); muscle states: 1 for activation and fibre length, the
    guess's largest value (floor 0.01) for history states; node residuals: body weight for the
    base translations and body weight x 0.1 m for the rotations.
    """
    n = cm.n_mtu
    weight = cm.mass_kg * G
    res = np.full(cm.nv, 0.1 * weight)
    res[:2] = weight
    xs = np.ones(cm.nx)
    xd = np.ones(cm.nx)
    v = np.ones(cm.nv)
    a = np.full(cm.nv, 10.0)
    for i, k in enumerate(cm.layout.names):
        sl = slice(i * n, (i + 1) * n)
        if k == "activation":
            xd[sl] = 1.0 / np.asarray(cm.params.tau_act_s, float) * np.ones(n)
        elif k == "fibre_length":
            xd[sl] = np.asarray(cm.params.vmax_lopt_per_s, float) * 0.5
        else:
            xs[sl] = 0.01
            xd[sl] = 1.0
    if guess is not None:
        v = np.maximum(np.max(np.abs(guess["v"]), axis=1), 1.0)
        a = np.maximum(np.max(np.abs(guess["a"]), axis=1), 10.0)
        hist = np.ones(cm.nx, dtype=bool)
        for i, k in enumerate(cm.layout.names):
            if k in ("activation", "fibre_length"):
                hist[i * n : (i + 1) * n] = False
        xs[hist] = np.maximum(np.max(np.abs(guess["x"][hist]), axis=1), 0.01)
        if "xdot" in guess:
            xd = np.maximum(np.max(np.abs(guess["xdot"]), axis=1), 1.0)
    return Scaling(
        T=float(T),
        q=np.ones(cm.nq),
        v=v,
        a=a,
        x=xs,
        u=np.ones(cm.n_groups),
        vm=np.ones(n),
        xdot=xd,
        res=res,
        h=float(T) / (N - 1 if n_intervals is None else n_intervals),
    )


@dataclass
class NLP:
    """An assembled NLP: the CasADi problem, bounds, initial guess and how to unpack ``w``.

    ``w`` (``problem["x"]``, ``lbw``, ``ubw``, ``w0``) is the *scaled* vector
    ``w_tilde = w / scale_w``; ``unpack(w_tilde)`` gives SI ``(T, Q, V, A, X, U, VM)``.
    """

    model: CollocationModel
    n_points: int  # points carrying variables (the nodes for one-step schemes)
    problem: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    w0: np.ndarray
    unpack: ca.Function  # w_tilde -> (T, Q, V, A, X, U, VM), SI
    free_time: bool
    kind: str
    info: dict = field(default_factory=dict)
    scale_w: np.ndarray | None = None
    scaling: Scaling | None = None

    def pack(self, guess: dict) -> np.ndarray:
        """Scaled vector of a node guess dict (SI: ``T``, ``q, v, a, x, u, vm``), clipped to
        the bounds."""
        T0 = np.atleast_1d(guess["T"]) if self.free_time else np.zeros(0)
        w = _stack(T0, *(guess[k] for k in _BLOCKS))
        s = self.scale_w if self.scale_w is not None else np.ones_like(w)
        return np.clip(w / s, self.lbw, self.ubw)

    def derivatives(self, jit: bool = False, hessian_shift: float = 0.0) -> dict[str, ca.Function]:
        """IPOPT's Hessian of the Lagrangian, constraint Jacobian and gradient from the NLP's
        point structure (built once, seconds; ``jit``: compiled, ``hessian_shift``: added to
        the Hessian's diagonal, see
        :func:`histmuscle.collocation.hessian.structured_derivatives`)."""
        cache = self.info.setdefault("_derivatives", {})
        key = (jit, float(hessian_shift))
        if key not in cache:
            from histmuscle.collocation.hessian import structured_derivatives

            point, index, scale, outer = self.info["structure"]
            cache[key] = structured_derivatives(
                point,
                index,
                outer,
                int(self.problem["x"].numel()),
                int(self.problem["p"].numel()),
                int(self.problem["g"].numel()),
                scale,
                jit,
                hessian_shift,
            )
        return cache[key]

    def outside_bounds(self, guess: dict) -> dict[str, int]:
        """Entries of a node guess that :meth:`pack` clips, per block (``T``, ``q``, ... ``vm``):
        a warm start integrated past a bound (e.g. a slack fibre shortening below its length
        bound) is no longer consistent with the dynamics where it was clipped."""
        T0 = np.atleast_1d(guess["T"]) if self.free_time else np.zeros(0)
        parts = [T0] + [np.asarray(guess[k], float) for k in _BLOCKS]
        w = _stack(*parts)
        s = self.scale_w if self.scale_w is not None else np.ones_like(w)
        out = (w / s < self.lbw) | (w / s > self.ubw)
        sizes = np.cumsum([0] + [p.size for p in parts])
        names = ("T",) + _BLOCKS
        return {
            k: int(out[a:b].sum())
            for k, a, b in zip(names, sizes[:-1], sizes[1:], strict=True)
            if out[a:b].any()
        }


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


def _variables(
    cm: CollocationModel, N: int, free_time: bool, scaling: Scaling | None = None, sym: Any = None
):
    """Decision variables (SX by default: the NLP graph is built scalar, no expand step).

    Returns ``w_tilde`` (the scaled NLP vector), the SI expressions ``T, Q, V, A, X, U, VM``
    and ``unpack: w_tilde -> SI``.
    """
    sym = ca.SX if sym is None else sym
    Tt = sym.sym("T", 1 if free_time else 0)
    Qt = sym.sym("Q", cm.nq, N)
    Vt = sym.sym("V", cm.nv, N)
    At = sym.sym("A", cm.nv, N)
    Xt = sym.sym("X", cm.nx, N)
    Ut = sym.sym("U", cm.n_groups, N)
    VMt = sym.sym("VM", cm.n_mtu, N)
    w = ca.vertcat(Tt, ca.vec(Qt), ca.vec(Vt), ca.vec(At), ca.vec(Xt), ca.vec(Ut), ca.vec(VMt))
    if scaling is None:
        T, Q, V, A, X, U, VM = Tt, Qt, Vt, At, Xt, Ut, VMt
    else:

        def sc(Z, s):
            return Z * ca.repmat(ca.DM(np.asarray(s, float)), 1, N)

        T = Tt * scaling.T
        Q, V, A = sc(Qt, scaling.q), sc(Vt, scaling.v), sc(At, scaling.a)
        X, U, VM = sc(Xt, scaling.x), sc(Ut, scaling.u), sc(VMt, scaling.vm)
    unpack = ca.Function("unpack", [w], [T, Q, V, A, X, U, VM])
    return w, T, Q, V, A, X, U, VM, unpack


def _stack(T0, Q0, V0, A0, X0, U0, VM0) -> np.ndarray:
    return np.concatenate(
        [np.atleast_1d(np.asarray(T0, float)).ravel()]
        + [np.asarray(z, float).ravel(order="F") for z in (Q0, V0, A0, X0, U0, VM0)]
    )


def _state_bounds(cm: CollocationModel, N: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    n = cm.n_mtu
    xlo, xhi = [], []
    for k in cm.layout.names:
        if k == "activation":
            # safeguards only: the dynamics keep a in [0.01, 1] for u in [0.01, 1], but a
            # Radau polynomial's interior values overshoot where h >> the time constant
            xlo.append(np.zeros(n))
            xhi.append(np.full(n, ACTIVATION_MAX))
        elif k == "fibre_length":
            xlo.append(np.full(n, 0.2))
            xhi.append(np.full(n, 1.8))
        else:
            xlo.append(np.full(n, -np.inf))
            xhi.append(np.full(n, np.inf))
    qlo = np.full(cm.nq, -np.pi)
    qhi = np.full(cm.nq, np.pi)
    qlo[:2], qhi[:2] = -2.0, 2.0
    return {
        "q": (np.tile(qlo[:, None], (1, N)), np.tile(qhi[:, None], (1, N))),
        "v": (np.full((cm.nv, N), -50.0), np.full((cm.nv, N), 50.0)),
        "a": (np.full((cm.nv, N), -1e5), np.full((cm.nv, N), 1e5)),
        "x": (
            np.tile(np.concatenate(xlo)[:, None], (1, N)),
            np.tile(np.concatenate(xhi)[:, None], (1, N)),
        ),
        "u": (np.full((cm.n_groups, N), MIN_EXCITATION), np.ones((cm.n_groups, N))),
        "vm": (np.full((cm.n_mtu, N), -1.0), np.ones((cm.n_mtu, N))),
    }


def _block_schemes(scheme: Any, muscle_scheme: str | None) -> tuple[str, str, str]:
    """(scheme of dq/dt = v, of dv/dt = a, of the muscle states) from ``scheme`` (one name or
    a (q, v) pair) and ``muscle_scheme`` (None: backward Euler after one-step skeleton
    schemes, the skeleton's own Radau scheme otherwise); ``"first_order"`` names
    :data:`SKELETON_SCHEME`."""
    if isinstance(scheme, str) and scheme == "first_order":
        scheme = SKELETON_SCHEME
    sq, sv = (scheme, scheme) if isinstance(scheme, str) else (str(scheme[0]), str(scheme[1]))
    if muscle_scheme is None:
        muscle_scheme = sv if scheme_degree(sv) > 1 else "backward_euler"
    return sq, sv, str(muscle_scheme)


def mesh_of(n_nodes: int, scheme: Any = SKELETON_SCHEME, muscle_scheme: str | None = None) -> Mesh:
    """The :class:`~histmuscle.collocation.mesh.Mesh` of ``n_nodes`` nodes that the schemes
    share (ValueError if they differ in degree); its ``n_points`` carry the variables."""
    return Mesh.for_schemes(n_nodes, *_block_schemes(scheme, muscle_scheme))


def _start_rate_unused(scheme: str) -> bool:
    """True if the scheme's defects ignore the rate at an interval's start (then the
    excitation at t = 0 acts on nothing and is tied to the first interval's)."""
    return not np.any(local_scheme(scheme)[2][0])


def _integral(mesh: Mesh, scheme: Any, muscle_scheme: str | None, duration: Any, f: Any) -> Any:
    """Integral over the stance of ``f`` (1, n_points) by the muscle scheme's quadrature."""
    w = mesh.quadrature(_block_schemes(scheme, muscle_scheme)[2])
    return duration * ca.mtimes(f, ca.DM(w))


def _point_function(
    cm: CollocationModel, N: int, free_time: bool, scaling: Scaling | None = None
) -> tuple[ca.Function, np.ndarray, np.ndarray]:
    """The NLP's nonlinear functions at one point and where each point's variables are.

    Returns ``point``: a point's SI variables ``[q, v, a, x, u, vm]`` -> ``[res, xdot, eq, F,
    grf, com, vcom]`` (:meth:`CollocationModel.implicit_node_function` with the group
    excitations, and :meth:`CollocationModel.com_function`; SI), ``index`` (nz, N): the
    positions of point k's variables in ``w`` (layout of :func:`_variables`), and ``scale``
    (nz,): SI = scale * w (ones without ``scaling``).
    """
    rows = [cm.nq, cm.nv, cm.nv, cm.nx, cm.n_groups, cm.n_mtu]
    z = ca.SX.sym("z", sum(rows))
    cut = np.cumsum([0] + rows)
    q, v, a, x, u, vm = (z[cut[i] : cut[i + 1]] for i in range(6))
    res, xd, eq, F, grf = cm.implicit_node_function()(
        q, v, a, x, ca.mtimes(ca.DM(cm.group_matrix), u), vm
    )
    c, vc = cm.com_function()(q, v)
    point = ca.Function("point", [z], [ca.vertcat(res, xd, eq, F, grf, c, vc)])
    offsets = (1 if free_time else 0) + np.cumsum([0] + [r * N for r in rows])
    index = np.concatenate(
        [
            off + np.arange(r)[:, None] + r * np.arange(N)[None, :]
            for off, r in zip(offsets, rows, strict=False)
        ]
    )
    scale = (
        np.ones(sum(rows))
        if scaling is None
        else np.concatenate(
            [
                np.asarray(getattr(scaling, k), float) * np.ones(r)
                for k, r in zip(_BLOCKS, rows, strict=True)
            ]
        )
    )
    return point, index, scale


def _point_outputs(cm: CollocationModel, Y: Any) -> tuple:
    """``(RES, XD, EQ, F, GRF, C, VC)`` rows of the point function's outputs ``Y``."""
    rows = [cm.nv, cm.nx, cm.n_mtu, cm.n_mtu, 2, 3, 3]
    cut = np.cumsum([0] + rows)
    return tuple(Y[cut[i] : cut[i + 1], :] for i in range(len(rows)))


def _at_points(point: ca.Function, index: np.ndarray, scale: np.ndarray, w: Any) -> Any:
    """The point function at every point of ``w`` (ny, N), inlined (SX)."""
    Z = ca.reshape(w[index.ravel(order="F").tolist()], *index.shape)
    return point.map(index.shape[1])(Z * ca.repmat(ca.DM(scale), 1, index.shape[1]))


def _dynamics_constraints(
    cm: CollocationModel,
    mesh: Mesh,
    h,
    Q,
    V,
    A,
    X,
    U,
    RES,
    XD,
    EQ,
    scaling: Scaling | None = None,
    scheme: Any = SKELETON_SCHEME,
    muscle_scheme: str | None = None,
) -> list:
    """Node residuals ``RES``, fibre force balances ``EQ``, defects (``h``: interval length,
    s; ``XD`` the muscle-state rates) and, on a Radau mesh, the piecewise-constant
    excitations, scaled: a list of constraint blocks."""
    if scaling is None:
        rs = np.full(cm.nv, 1.0 / _RES_SCALE)
        dq = dv = dx = np.ones(0)
    else:
        rs = scaling.res
        dq = np.minimum(scaling.h * scaling.v, scaling.q)
        dv = np.minimum(scaling.h * scaling.a, scaling.v)
        dx = np.minimum(scaling.h * scaling.xdot, scaling.x)

    def div(Z, s):
        if s.size == 0:
            return Z
        return Z / ca.repmat(ca.DM(np.asarray(s, float)), 1, Z.shape[1])

    g = [ca.vec(div(RES, rs)), ca.vec(EQ)]
    sq, sv, sx = _block_schemes(scheme, muscle_scheme)
    g.append(ca.vec(div(mesh.defects(Q, V, h, sq), dq)))
    g.append(ca.vec(div(mesh.defects(V, A, h, sv), dv)))
    g.append(ca.vec(div(mesh.defects(X, XD, h, sx), dx)))
    pairs = mesh.hold_pairs(_start_rate_unused(sx))
    if pairs:
        i, j = (list(z) for z in zip(*pairs, strict=True))
        g.append(ca.vec(U[:, i] - U[:, j]))
    return g


def _flat_bounds(cm, N, b, T_bounds):
    lbw = _stack(T_bounds[0], *(b[k][0] for k in _BLOCKS))
    ubw = _stack(T_bounds[1], *(b[k][1] for k in _BLOCKS))
    return lbw, ubw


def standing_guess(cm: CollocationModel, posture: StandingPosture, N: int) -> dict[str, np.ndarray]:
    """Constant guess at the standing posture (q, 0, 0, activations/fibres, groups)."""
    posture = cm.reduce_posture(posture)
    x0 = {
        "activation": posture.activation,
        "fibre_length": posture.fibre_length,
        **cm.plugin.initial_history(cm.n_mtu),
    }
    xs = cm.layout.pack(x0)
    ug = np.array([posture.group_activation[g] for g in GROUPS])
    return {
        "q": np.tile(posture.q[:, None], (1, N)),
        "v": np.zeros((cm.nv, N)),
        "a": np.zeros((cm.nv, N)),
        "x": np.tile(xs[:, None], (1, N)),
        "u": np.tile(np.clip(ug, MIN_EXCITATION, 1.0)[:, None], (1, N)),
        "vm": np.zeros((cm.n_mtu, N)),
    }


def build_standing(
    cm: CollocationModel,
    n_nodes: int = 25,
    duration_s: float = 0.3,
    posture: StandingPosture | None = None,
    accel_weight: float = 1e-3,
    velocity_weight: float = 1.0,
    scheme: Any = SKELETON_SCHEME,
    muscle_scheme: str | None = None,
    scaled: bool = True,
) -> NLP:
    """Quiet standing for ``duration_s`` from the standing posture (q fixed at t = 0, v = 0).

    Objective: ``h * sum(n_g u_g^2) + h * (accel_weight sum(a^2) + velocity_weight sum(v^2))``
    over nodes (group excitations ``u_g`` weighted by their MTU count ``n_g``); the velocity
    term makes the standing quiet. Muscle states at t = 0 are free.
    """
    if posture is None:
        from histmuscle.model.posture import standing_posture

        posture = standing_posture()
    posture = cm.reduce_posture(posture)
    mesh = mesh_of(n_nodes, scheme, muscle_scheme)
    N = mesh.n_points
    h = duration_s / mesh.n_intervals
    guess = standing_guess(cm, posture, N)
    scaling = default_scaling(cm, N, duration_s, n_intervals=mesh.n_intervals) if scaled else None
    w, T, Q, V, A, X, U, VM, unpack = _variables(cm, N, False, scaling)
    point, index, scale = _point_function(cm, N, False, scaling)
    Y = ca.SX.sym("Y", point.size1_out(0), N)
    RES, XD, EQ = _point_outputs(cm, Y)[:3]
    g = _dynamics_constraints(
        cm, mesh, h, Q, V, A, X, U, RES, XD, EQ, scaling, scheme, muscle_scheme
    )
    wg, wq = ca.DM(cm.group_mtu_counts), ca.DM(cm.coordinate_multiplicity)
    J = _integral(
        mesh,
        scheme,
        muscle_scheme,
        duration_s,
        ca.mtimes(wg.T, U**2)
        + accel_weight * ca.mtimes(wq.T, A**2)
        + velocity_weight * ca.mtimes(wq.T, V**2),
    )
    b = _state_bounds(cm, N)
    b["q"][0][:, 0] = b["q"][1][:, 0] = posture.q
    b["v"][0][:, 0] = b["v"][1][:, 0] = 0.0
    lbw, ubw = _flat_bounds(cm, N, b, (np.zeros(0), np.zeros(0)))
    sw = scaling.vector(N, False) if scaling is not None else np.ones_like(lbw)
    p = ca.SX.sym("p", 0)
    outer = ca.Function("outer", [w, Y, p], [J, ca.vertcat(*g)])
    J, gg = outer(w, _at_points(point, index, scale, w), p)
    nlp = NLP(
        cm,
        N,
        {"x": w, "f": J, "g": gg, "p": p},
        lbw / sw,
        ubw / sw,
        np.zeros(gg.numel()),
        np.zeros(gg.numel()),
        np.zeros_like(lbw),
        unpack,
        False,
        "standing",
        {
            "duration_s": duration_s,
            "posture": posture,
            "scheme": scheme,
            "muscle_scheme": muscle_scheme,
            "tau": mesh.tau,
            "structure": (point, index, scale, outer),
        },
        sw,
        scaling,
    )
    nlp.w0 = nlp.pack(guess)
    return nlp


OBJECTIVES = ("flight_height", "com_apex_rise")
"""The predictive problem's objectives (:func:`build_jump`)."""


def build_jump(
    cm: CollocationModel,
    n_nodes: int = 50,
    guess: dict | None = None,
    posture: StandingPosture | None = None,
    countermovement_m: float = 0.1,
    countermovement_node: int | None = None,
    T_bounds: tuple = (0.3, 1.2),
    effort_weight: float = 1e-2,
    accel_weight: float = 1e-8,
    grf_rate_weight: float = GRF_RATE_WEIGHT,
    takeoff_grf_N: float | None = None,
    scheme: Any = SKELETON_SCHEME,
    muscle_scheme: str | None = None,
    scaled: bool = True,
    track: dict | None = None,
    track_weights: dict | None = None,
    predictive: bool | None = None,
    max_excitation: float = 1.0,
    trunk_pitch_bounds_rad: tuple[float, float] | None = None,
    objective: str = "flight_height",
) -> NLP:
    """Stance phase of a countermovement jump with free final time.

    From quiet standing (q fixed, v = 0 and the posture's activations at t = 0; fibres static,
    vm = 0, and history states at their initial values, as the forward simulator starts),
    maximise the jump height (``objective``, by default the force-plate convention
    ``vy(T)^2 / (2 g)``, the COM's rise after take-off) (minus a small effort/acceleration
    regularisation: accelerations of the light foot
    segments reach 1e4 rad/s^2 at contact, hence the tiny default weight; and
    ``grf_rate_weight`` times the integrated squared rate of the ground reaction, in body
    weights per second, see :data:`GRF_RATE_WEIGHT`), with the COM at
    ``countermovement_node`` (default: where the guess is lowest, else N/2) at least
    ``countermovement_m`` below standing, ``v_y(T) >= 0`` and, unless ``takeoff_grf_N`` is
    None, the vertical ground reaction at T at most ``takeoff_grf_N`` (take-off, the
    simulator's threshold). ``guess``: dict with ``T`` and node arrays ``q, v, a,
    x, u, vm`` (nq x N etc.), e.g. from :func:`consistent_guess` (it also sets the scaling).

    Discretisation: ``scheme`` for the skeleton (q, v), ``muscle_scheme`` for the muscle
    states (backward Euler by default: trapezoidal rings on the stiff fibre / activation /
    history dynamics).

    Tracking mode (``track`` given): ``T`` is fixed to ``track["T"]`` and the objective is the
    mean over nodes of squared, normalised errors against the reference at the nodes:
    ``track["q"]`` (nq, N; rows with finite values are tracked: the joint angles and
    ``trunk_ty``) and ``track["grf"]`` (2, N), N (rows with finite values are tracked), and
    optionally ``track["com_rise_m"]`` and ``track["com_velocity_m_per_s"]`` (N,), the
    COM height above standing and vertical velocity (a force-plate target's,
    :class:`~histmuscle.io.force_plate.GrfTarget`); ``track_weights``: ``{"angle_rad": 0.05,
    "position_m": 0.01, "grf_bw": 0.1, "com_m": 0.02, "com_velocity_m_per_s": 0.05}`` (the
    error that costs 1), plus the regularisation (effort, accelerations, GRF rate). No
    countermovement constraint then (the reference has one); with ``takeoff_grf_N`` the
    stance ends at take-off as in the predictive problem (``v_y(T) >= 0``, vertical GRF at T
    at most it).

    ``max_excitation``: upper bound of every group's excitation (a submaximal control).
    ``objective`` of the predictive problem: ``flight_height`` (``v_y(T)^2 / 2g``, the jump
    height a force plate measures: the rise after take-off only) or ``com_apex_rise`` (the
    ballistic height above standing, ``com_y(T) + v_y(T)^2 / 2g - com_y(0)``: it counts the
    rise before take-off as much as the take-off speed, so its optima end the stance rising
    slowly on the toes: 0.13-0.18 m of flight with full activation against 0.25 m for
    ``flight_height``, 50 radau2 nodes).
    ``trunk_pitch_bounds_rad``: (lower, upper) bounds of the trunk's pitch (``trunk_rz``,
    negative = leaning forward) relative to standing (None: free).

    Both (``track`` given and ``predictive=True``): the predictive problem (free ``T``, its
    constraints) with ``beta * tracking cost`` added, ``beta`` the NLP parameter ``p``
    (``problem["p"]``, default 0, i.e. the pure predictive problem): a continuation from the
    warm start (``beta`` large) to the predictive optimum (``beta = 0``) without rebuilding
    the solver, see :func:`solve_continuation`.
    """
    if predictive is None:
        predictive = track is None
    if posture is None:
        from histmuscle.model.posture import standing_posture

        posture = standing_posture()
    posture = cm.reduce_posture(posture)
    mesh = mesh_of(n_nodes, scheme, muscle_scheme)
    N = mesh.n_points
    if guess is None:
        guess = standing_guess(cm, posture, N)
        guess["T"] = np.array([0.6])
    if track is not None and not predictive:
        T_bounds = (float(track["T"]), float(track["T"]))
    T_guess = float(np.clip(np.atleast_1d(guess["T"])[0], *T_bounds))
    scaling = (
        default_scaling(cm, N, T_guess, guess, n_intervals=mesh.n_intervals) if scaled else None
    )
    w, T, Q, V, A, X, U, VM, unpack = _variables(cm, N, True, scaling)
    # the NLP is outer(w, Y, beta) with Y = the point function at every point (one source for
    # the NLP and for its structured Hessian, see histmuscle.collocation.hessian)
    point, index, scale = _point_function(cm, N, True, scaling)
    Y = ca.SX.sym("Y", point.size1_out(0), N)
    RES, XD, EQ, F, GRF, C, VC = _point_outputs(cm, Y)
    h = T / mesh.n_intervals
    g = _dynamics_constraints(
        cm, mesh, h, Q, V, A, X, U, RES, XD, EQ, scaling, scheme, muscle_scheme
    )
    y0 = float(posture.com_y_m)
    if countermovement_node is None:
        if "com_y" in guess:
            countermovement_node = int(np.argmin(guess["com_y"]))
        else:
            countermovement_node = N // 2
    vy = VC[1, N - 1]
    # vy^2 (not max(vy, 0)^2): v_y(T) >= 0 is a constraint of the predictive problem
    height = C[1, N - 1] + vy**2 / (2 * G) - y0
    # sums over MTUs and coordinates count every MTU and coordinate of the full body (the
    # symmetric model's leg coordinates twice)
    wg, wq = ca.DM(cm.group_mtu_counts), ca.DM(cm.coordinate_multiplicity)
    regularisation = _integral(
        mesh,
        scheme,
        muscle_scheme,
        T,
        effort_weight * ca.mtimes(wg.T, U**2) + accel_weight * ca.mtimes(wq.T, A**2),
    )
    if grf_rate_weight:
        # integral of the squared GRF rate (BW/s)^2 dt between consecutive points
        dgrf = (GRF[:, 1:] - GRF[:, :-1]) / (cm.mass_kg * G)
        dtau = ca.DM(np.diff(mesh.tau)).T
        regularisation = regularisation + grf_rate_weight * ca.sum2(ca.sum1(dgrf**2) / dtau) / T
    gl = [ca.vertcat(*g)]
    n_dyn = int(gl[0].numel())
    lb: list[Any] = [np.zeros(n_dyn)]
    ub: list[Any] = [np.zeros(n_dyn)]
    tracking_cost = ca.SX(0)
    beta = ca.SX.sym("beta", 1 if (track is not None and predictive) else 0)
    if track is not None:
        tw = {
            "angle_rad": 0.05,
            "position_m": 0.01,
            "grf_bw": 0.1,
            "com_m": 0.02,
            "com_velocity_m_per_s": 0.05,
            **(track_weights or {}),
        }
        qref = np.asarray(track["q"], float)
        rows = [i for i in range(cm.nq) if np.all(np.isfinite(qref[i]))]
        sig = np.array([tw["position_m"] if i < 2 else tw["angle_rad"] for i in rows])
        sig = sig / np.sqrt(cm.coordinate_multiplicity[rows])
        eq_ = (Q[rows, :] - ca.DM(qref[rows])) / ca.repmat(ca.DM(sig), 1, N)
        weight = cm.mass_kg * G
        gref = np.asarray(track["grf"], float)
        grows = [i for i in range(2) if np.all(np.isfinite(gref[i]))]
        eg = (GRF[grows, :] - ca.DM(gref[grows])) / (tw["grf_bw"] * weight)
        tracking_cost = ca.sumsqr(eq_) + ca.sumsqr(eg)
        if "com_rise_m" in track:
            com_ref = y0 + np.asarray(track["com_rise_m"], float).reshape(1, N)
            tracking_cost = tracking_cost + ca.sumsqr((C[1, :] - ca.DM(com_ref)) / tw["com_m"])
        if "com_velocity_m_per_s" in track:
            vref = np.asarray(track["com_velocity_m_per_s"], float).reshape(1, N)
            tracking_cost = tracking_cost + ca.sumsqr(
                (VC[1, :] - ca.DM(vref)) / tw["com_velocity_m_per_s"]
            )
        tracking_cost = tracking_cost / N
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be 'com_apex_rise' or 'flight_height', got {objective!r}")
    if predictive:
        J = (-height if objective == "com_apex_rise" else -(vy**2) / (2 * G)) + regularisation
        if track is not None:
            J = J + beta * tracking_cost
        gl += [C[1, countermovement_node] - (y0 - countermovement_m), vy]
        lb += [[-np.inf], [0.0]]
        ub += [[0.0], [np.inf]]
        if takeoff_grf_N is not None:
            gl.append(GRF[1, N - 1])
            lb.append([-np.inf])
            ub.append([float(takeoff_grf_N)])
    else:
        if track is None:
            raise ValueError("build_jump: predictive=False needs a tracking reference")
        J = tracking_cost + regularisation
        if takeoff_grf_N is not None:
            gl += [vy, GRF[1, N - 1]]
            lb += [[0.0], [-np.inf]]
            ub += [[np.inf], [float(takeoff_grf_N)]]
    b = _state_bounds(cm, N)
    if not MIN_EXCITATION < max_excitation <= 1.0:
        raise ValueError(f"max_excitation must be in ({MIN_EXCITATION}, 1], got {max_excitation}")
    b["u"][1][:] = max_excitation
    if trunk_pitch_bounds_rad is not None:
        rz = cm.body.coordinate_names.index("trunk_rz")
        b["q"][0][rz] = posture.q[rz] + trunk_pitch_bounds_rad[0]
        b["q"][1][rz] = posture.q[rz] + trunk_pitch_bounds_rad[1]
    b["q"][0][:, 0] = b["q"][1][:, 0] = posture.q
    b["v"][0][:, 0] = b["v"][1][:, 0] = 0.0
    na = cm.n_mtu
    ia = cm.layout.names.index("activation")
    b["x"][0][ia * na : (ia + 1) * na, 0] = np.maximum(posture.activation, MIN_EXCITATION)
    b["x"][1][ia * na : (ia + 1) * na, 0] = np.maximum(posture.activation, MIN_EXCITATION)
    # start as the forward simulator does: fibres in static equilibrium (vm = 0; the fibre
    # lengths follow from the force balance) and no history yet
    b["vm"][0][:, 0] = b["vm"][1][:, 0] = 0.0
    h0 = cm.plugin.initial_history(na)
    for k, val in h0.items():
        i = cm.layout.names.index(k)
        b["x"][0][i * na : (i + 1) * na, 0] = b["x"][1][i * na : (i + 1) * na, 0] = val
    lbw, ubw = _flat_bounds(cm, N, b, (np.array([T_bounds[0]]), np.array([T_bounds[1]])))
    sw = scaling.vector(N, True) if scaling is not None else np.ones_like(lbw)
    outer = ca.Function("outer", [w, Y, beta], [J, ca.vertcat(*gl)])
    outputs = ca.Function("outer_outputs", [w, Y], [height, C, VC, F, GRF, tracking_cost])
    Yw = _at_points(point, index, scale, w)
    J, gg = outer(w, Yw, beta)
    outs = outputs(w, Yw)
    nlp = NLP(
        cm,
        N,
        {"x": w, "f": J, "g": gg, "p": beta},
        lbw / sw,
        ubw / sw,
        np.concatenate(lb),
        np.concatenate(ub),
        np.zeros_like(lbw),
        unpack,
        True,
        "jump" if predictive else "track",
        {
            "posture": posture,
            "countermovement_node": countermovement_node,
            "standing_com_y_m": y0,
            "scheme": scheme,
            "muscle_scheme": muscle_scheme,
            "tau": mesh.tau,
            "n_dynamics_constraints": n_dyn,
            "outputs": ca.Function("outputs", [w], outs[:5]),
            "tracking_cost": (
                None if track is None else ca.Function("tracking_cost", [w], [outs[5]])
            ),
            "structure": (point, index, scale, outer),
        },
        sw,
        scaling,
    )
    nlp.w0 = nlp.pack(guess)
    return nlp


class _IterateSink(ca.Callback):
    """IPOPT's iteration callback (CasADi ``iteration_callback``, called every iteration):
    hands every ``every``-th iterate to ``target({"w", "objective", "lam_x", "lam_g"})`` (the
    scaled variables, objective and multipliers).
    An exception there (a KeyboardInterrupt too: Python sees the signal only when it runs)
    stops IPOPT and is kept in ``error`` for :func:`solve` to re-raise; CasADi itself would
    only log it and go on."""

    def __init__(self, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self.n = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1, "lam_p": np_}
        self.target: Callable[[dict], None] | None = None
        self.every, self.count = 1, 0
        self.error: BaseException | None = None
        self.construct("iterate_sink", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.n[ca.nlpsol_out(i)], 1)

    def eval(self, arg: list) -> list:
        try:
            if self.target is not None and self.count % self.every == 0:
                d = dict(zip(ca.nlpsol_out(), arg, strict=True))
                self.target(
                    {
                        "w": np.array(d["x"]).ravel(),
                        "objective": float(d["f"]),
                        "lam_x": np.array(d["lam_x"]).ravel(),
                        "lam_g": np.array(d["lam_g"]).ravel(),
                    }
                )
            self.count += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised by solve()
            self.error = exc
            return [1]  # non-zero: stop
        return [0]


IPOPT_DUAL_WARM_START = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
"""IPOPT options to go on from a mid-solve iterate and its multipliers (:func:`solve`'s
``lam0``): no push off the bounds, and the barrier parameter where the runs here spend
their last hundreds of iterations (lg(mu) = -6)."""


@contextmanager
def _sigint_noted() -> Iterator[list]:
    """Ctrl-C during a CasADi solve only ends IPOPT (status NonIpopt_Exception_Thrown: CasADi
    catches the KeyboardInterrupt): note it, so :func:`solve` can raise it afterwards."""
    hits: list = []
    if threading.current_thread() is not threading.main_thread():
        yield hits
        return

    def handler(signum: int, frame: Any) -> None:
        hits.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield hits
    finally:
        signal.signal(signal.SIGINT, previous)


def solve(
    nlp: NLP,
    max_iter: int = 1000,
    tol: float = 1e-6,
    print_level: int = 0,
    hessian: str = "exact",
    expand: bool = True,
    extra: dict | None = None,
    w0: np.ndarray | None = None,
    p: Any = None,
    structured: bool = True,
    jit: bool = False,
    on_iterate: Callable[[dict], None] | None = None,
    on_iterate_every: int = 10,
    lam0: tuple[np.ndarray, np.ndarray] | None = None,
    hessian_shift: float = 0.0,
) -> Solution:
    """Solve with IPOPT (MUMPS). ``hessian``: ``"exact"`` or ``"limited-memory"``;
    ``structured``: the derivatives (exact Hessian, constraint Jacobian, gradient) assembled
    from one point's (:mod:`histmuscle.collocation.hessian`; the NLPs of :func:`build_jump`
    and :func:`build_standing`),
    else CasADi's symbolic derivatives of the whole graph (the same matrices; minutes to
    build at 100 nodes); ``jit``: their point functions compiled to C (cached on disk,
    :func:`histmuscle.jit.jit_cache_dir`; ~1 min to compile once per model, then point
    derivatives ~4x and IPOPT iterations 1.5-2x faster);
    ``w0`` overrides the NLP's (scaled) initial guess, e.g. a previous solution's
    ``stats["w_opt"]`` of the same NLP layout; ``p`` the NLP parameter (``beta`` of
    :func:`build_jump`, default 0). The solver is cached on the NLP per option set (building
    it costs ~30 s at 50 nodes with CasADi's derivatives, ~1 s structured). ``stats`` gets
    IPOPT's final primal and dual infeasibilities (``inf_pr``, ``inf_du``) and the largest
    unscaled constraint violation. ``on_iterate(iterate)``: called every ``on_iterate_every``
    IPOPT iterations with the current iterate (dict: scaled ``w``, ``objective``,
    multipliers ``lam_x``, ``lam_g``), e.g. to checkpoint a long solve; an exception it
    raises stops IPOPT and propagates from here, and so does Ctrl-C (a KeyboardInterrupt;
    CasADi alone would end IPOPT's solve and go on). ``lam0``: multipliers ``(lam_x, lam_g)``
    of ``w0`` (a mid-solve iterate): IPOPT then starts from them too
    (:data:`IPOPT_DUAL_WARM_START`), as if it had not stopped.
    ``hessian_shift``: a constant added to the exact Hessian's diagonal in the scaled
    variables (structured derivatives only). Where IPOPT must regularise the Hessian at nearly
    every iteration, it factorises the KKT matrix first unmodified, then with its own shift,
    raised until the inertia is right (2.7 factorisations per iteration on the smooth
    history plugin's jump); a shift at least that large makes the first factorisation the
    last. The steps are those of a damped (Levenberg-Marquardt) Newton method: IPOPT's
    convergence test uses the exact first derivatives, so it still ends at a KKT point of the
    NLP (another one where there are many), but the damped steps are shorter, and on a slow
    crawl its acceptable stop fires sooner and lower (bench/README.md).

    Termination: ``tol``, or IPOPT's "acceptable" level once the objective has changed by less
    than 1e-4 (relative) for 10 iterations: on the 100-node jump the tail past that point
    took 300 of 441 s for 0.5 % of the objective (1.7 mm of jump height)."""
    ipopt = {
        "max_iter": max_iter,
        "tol": tol,
        "print_level": print_level,
        "linear_solver": "mumps",
        "hessian_approximation": hessian,
        "mu_strategy": "adaptive",
        "acceptable_tol": 1e-3,
        "acceptable_iter": 10,
        "acceptable_obj_change_tol": 1e-4,
        "nlp_scaling_method": "gradient-based",
    }
    if on_iterate is not None and not (
        isinstance(on_iterate_every, (int, np.integer)) and on_iterate_every >= 1
    ):
        raise ValueError(
            f"on_iterate_every must be a positive whole number of iterations, "
            f"got {on_iterate_every!r}"
        )
    if extra:
        ipopt.update(extra)
    if lam0 is not None:
        ipopt.update(IPOPT_DUAL_WARM_START)
    opts: dict[str, Any] = {"expand": expand, "print_time": False, "ipopt": ipopt}
    structured = structured and "structure" in nlp.info
    if hessian_shift and not (structured and hessian == "exact"):
        raise ValueError(
            "hessian_shift applies to the structured exact Hessian only "
            f"(hessian={hessian!r}, structured={structured})"
        )
    key = repr(sorted((k, repr(v)) for k, v in ipopt.items())) + repr(
        (expand, structured, jit, hessian_shift)
    )
    cache = nlp.info.setdefault("_solvers", {})
    t0 = time.perf_counter()
    if key not in cache:
        # every solver gets the sink (idle without on_iterate): one solver per option set
        sink = _IterateSink(
            int(nlp.problem["x"].numel()),
            int(nlp.problem["g"].numel()),
            int(nlp.problem["p"].numel()) if "p" in nlp.problem else 0,
        )
        opts.update(iteration_callback=sink)
        if structured:
            d = nlp.derivatives(jit, hessian_shift)
            opts.update(d if hessian == "exact" else {k: d[k] for k in ("jac_g", "grad_f")})
            # nlpsol would still differentiate the whole graph for the final multipliers of
            # the parameters (12 s at 100 nodes); IPOPT's own bound multipliers are kept
            opts.update(no_nlp_grad=True, calc_lam_p=False)
        cache[key] = (ca.nlpsol("colloc", "ipopt", nlp.problem, opts), sink)
    solver, sink = cache[key]
    t_build = time.perf_counter() - t0
    np_ = int(nlp.problem["p"].numel()) if "p" in nlp.problem else 0
    pv = np.zeros(np_) if p is None else np.atleast_1d(np.asarray(p, float))
    sink.target, sink.every = on_iterate, int(on_iterate_every)
    sink.count, sink.error = 0, None
    duals = {} if lam0 is None else {"lam_x0": lam0[0], "lam_g0": lam0[1]}
    t1 = time.perf_counter()
    try:
        # one BLAS thread: IPOPT's path (and optimum) depends on the thread count
        with _sigint_noted() as interrupted, one_thread():
            r = solver(
                x0=nlp.w0 if w0 is None else w0,
                lbx=nlp.lbw,
                ubx=nlp.ubw,
                lbg=nlp.lbg,
                ubg=nlp.ubg,
                p=pv,
                **duals,
            )
    finally:
        sink.target = None
    if interrupted:
        raise KeyboardInterrupt("IPOPT interrupted")
    if sink.error is not None:
        raise sink.error
    t_solve = time.perf_counter() - t1
    st = solver.stats()
    T, Q, V, A, X, U, VM = (np.array(z) for z in nlp.unpack(r["x"]))
    N = nlp.n_points
    dur = float(T.ravel()[0]) if nlp.free_time else float(nlp.info["duration_s"])
    it = st.get("iterations", {})
    gv = np.array(r["g"]).ravel()
    viol = np.maximum(nlp.lbg - gv, 0.0) + np.maximum(gv - nlp.ubg, 0.0)
    stats = {
        "build_time_s": t_build,
        "return_status": st.get("return_status"),
        "w_opt": np.array(r["x"]).ravel(),
        "inf_pr": float(it["inf_pr"][-1]) if it.get("inf_pr") else float("nan"),
        "inf_du": float(it["inf_du"][-1]) if it.get("inf_du") else float("nan"),
        "max_constraint_violation": float(np.max(viol)) if viol.size else 0.0,
    }
    return Solution(
        status=str(st.get("return_status")),
        success=bool(st.get("success")),
        iterations=int(st.get("iter_count", -1)),
        solve_time_s=t_solve,
        objective=float(r["f"]),
        time_s=dur * nlp.info.get("tau", np.linspace(0.0, 1.0, N)),
        q=Q.T,
        v=V.T,
        a=A.T,
        x=X.T,
        u=U.T,
        vm=VM.T,
        stats=stats,
    )


def solve_continuation(
    nlp: NLP,
    betas: tuple = (1.0, 0.1, 0.01, 0.001, 0.0),
    *,
    resume: dict | None = None,
    on_progress: Callable[[dict], None] | None = None,
    **kwargs: Any,
) -> tuple[Solution, list[dict]]:
    """Solve ``nlp`` (built with ``track`` and ``predictive=True``) for each tracking weight
    ``beta`` in turn, each warm-started from the previous solution; the last one (``beta = 0``:
    the pure predictive problem) is returned with a log of the stages (``beta``, status,
    iterations, solve time, objective). A ``beta`` of None solves ``nlp`` without a parameter
    (a tracking NLP). ``kwargs`` go to :func:`solve`. Iterations and solve times in the
    returned solution are the totals over the logged stages (a resumed stage counts from
    its resumption).

    ``on_progress(state)``: called every ``on_iterate_every`` IPOPT iterations (a ``kwargs``
    of :func:`solve`) and after each stage with the state ``{"stage": index of the stage
    under way, "w": its current (scaled) iterate, "objective": f(w), "log": the finished
    stages, "lam": the iterate's multipliers (lam_x, lam_g), None at a stage's start}``
    (after a stage: the next index and its start). ``resume``: such a state to go on from;
    earlier stages are not solved again, and a mid-stage state resumes with its multipliers
    (``lam0`` of :func:`solve`); a state past the last stage re-solves the last one from
    its solution."""
    stage, w, log, lam = (
        (0, nlp.w0, [], None)
        if resume is None
        else (
            min(int(resume["stage"]), len(betas) - 1),
            np.asarray(resume["w"], float),
            list(resume["log"]),
            resume.get("lam"),
        )
    )
    if stage < len(log):  # past the last stage: re-solve it from its solution
        log, lam = log[:stage], None
    sol = None
    for i in range(stage, len(betas)):
        b = betas[i]
        watch = (
            None
            if on_progress is None
            else (
                lambda it, i=i: on_progress(
                    {
                        "stage": i,
                        "w": it["w"],
                        "objective": it["objective"],
                        "log": list(log),
                        "lam": (it["lam_x"], it["lam_g"]),
                    }
                )
            )
        )
        sol = solve(nlp, w0=w, p=b, on_iterate=watch, lam0=lam, **kwargs)
        lam = None
        log.append(
            {
                "beta": None if b is None else float(b),
                "status": sol.status,
                "iterations": sol.iterations,
                "solve_time_s": sol.solve_time_s,
                "objective": sol.objective,
                "build_time_s": sol.stats["build_time_s"],
            }
        )
        w = sol.stats["w_opt"]
        if on_progress is not None:
            on_progress(
                {"stage": i + 1, "w": w, "objective": sol.objective, "log": list(log), "lam": None}
            )
    assert sol is not None
    sol.iterations = int(sum(z["iterations"] for z in log))
    sol.solve_time_s = float(sum(z["solve_time_s"] for z in log))
    sol.stats["build_time_s"] = float(sum(z["build_time_s"] for z in log))
    sol.stats["stages"] = log
    return sol, log


# ---------------------------------------------------------------------------------------------
# warm starts
# ---------------------------------------------------------------------------------------------


def _trajectory_sampler(
    traj: Trajectory, n_points: int, t_end: float | None, tau: np.ndarray | None
) -> tuple[np.ndarray, Any]:
    """(times, interp): ``n_points`` times on [0, t_end] (default: take-off; normalised
    ``tau``, default uniform) and a function sampling a (n_t, k) trajectory array there."""
    t_end = float(traj.takeoff_time_s if t_end is None else t_end)
    tn = t_end * (np.linspace(0.0, 1.0, n_points) if tau is None else np.asarray(tau, float))
    ts = traj.time_s

    def interp(arr: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tn, ts, arr[:, j]) for j in range(arr.shape[1])])

    return tn, interp


def excitations_from_trajectory(
    cm: CollocationModel,
    traj: Trajectory,
    n_points: int,
    t_end: float | None = None,
    tau: np.ndarray | None = None,
) -> np.ndarray:
    """The (13, n_points) group excitations of a simulator :class:`Trajectory`, sampled as in
    :func:`guess_from_trajectory` (they are the same for both legs, whatever its states do)."""
    _, interp = _trajectory_sampler(traj, n_points, t_end, tau)
    return group_excitations(cm.full, interp(traj.excitation))


def guess_from_trajectory(
    cm: CollocationModel,
    traj: Trajectory,
    n_points: int,
    t_end: float | None = None,
    tau: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Node guess from a simulator :class:`Trajectory` on [0, t_end] (default: take-off):
    states sampled at ``n_points`` times (normalised ``tau``, default uniform), finite-difference
    accelerations (not consistent with the dynamics; :func:`consistent_guess` makes one that
    is)."""
    cm_red, cm = cm, cm.full  # the trajectory has every coordinate and MTU
    t_end = float(traj.takeoff_time_s if t_end is None else t_end)
    tn, interp = _trajectory_sampler(traj, n_points, t_end, tau)
    q, v = interp(traj.q), interp(traj.v)
    a = np.stack([np.gradient(v[j], tn) for j in range(cm.nv)])
    lm = interp(traj.fibre_length_m / cm.params.l_opt_m[None, :])
    act = interp(traj.activation)
    vm = (
        np.stack([np.gradient(lm[j], tn) for j in range(cm.n_mtu)])
        / cm.params.vmax_lopt_per_s[:, None]
    )
    x = {"activation": act, "fibre_length": lm}
    for k in cm.plugin.history_states:
        x[k] = np.zeros_like(act)
    X = np.concatenate([x[k] for k in cm.layout.names])
    U = excitations_from_trajectory(cm_red, traj, n_points, t_end, tau)
    return cm_red.reduce_guess(
        {
            "T": np.array([t_end]),
            "q": q,
            "v": v,
            "a": a,
            "x": X,
            "u": U,
            "vm": np.clip(vm, -1.0, 1.0),
            "com_y": interp(traj.com_m)[1],
        }
    )


def group_excitations(cm: CollocationModel, exc: np.ndarray) -> np.ndarray:
    """(n_mtu, N) MTU excitations -> (13, N) group excitations (mean over the group)."""
    cnt = np.bincount(cm.group_index, minlength=cm.n_groups)
    return np.clip((cm.group_matrix.T @ exc) / np.maximum(cnt, 1)[:, None], MIN_EXCITATION, 1.0)


def _step_residual(cm: CollocationModel, scheme: Any, muscle_scheme: str | None) -> ca.Function:
    """``(z_1..z_d, [z0; u_0..u_d; h]) -> residual`` of one collocation interval (``z = [q, v,
    a, x, vm]`` at a point, ``d`` the mesh degree) for :func:`consistent_guess`: node
    residuals at the interval's points and its defects, as in the NLP, scaled roughly."""
    nq, nv, nx, n = cm.nq, cm.nv, cm.nx, cm.n_mtu
    nz = nq + 2 * nv + nx + n
    schemes = _block_schemes(scheme, muscle_scheme)
    mesh = Mesh.for_schemes(2, *schemes)  # one interval
    d = mesh.degree
    imp = cm.implicit_node_function()
    z0, zs = ca.SX.sym("z0", nz), ca.SX.sym("z", nz * d)
    us, h = ca.SX.sym("u", n * (d + 1)), ca.SX.sym("h")
    i = np.cumsum([0, nq, nv, nv, nx, n])
    cols = [z0] + [zs[j * nz : (j + 1) * nz] for j in range(d)]
    parts = [[c[i[k] : i[k + 1]] for k in range(5)] for c in cols]  # q, v, a, x, vm per point
    outs = [imp(*p[:4], us[j * n : (j + 1) * n], p[4]) for j, p in enumerate(parts)]
    weight = cm.mass_kg * G
    res = []
    for j in range(1, d + 1):
        res += [outs[j][0] / weight, outs[j][2]]
    blocks = [(1, 0), (2, 1)]  # (rate, state) part indices: dq/dt = v, dv/dt = a
    for (ir, iz), sch in zip(blocks, schemes[:2], strict=True):
        Z = ca.horzcat(*[p[iz] for p in parts])
        D = ca.horzcat(*[p[ir] for p in parts])
        res.append(ca.vec(mesh.defects(Z, D, h, sch)) / h)
    X = ca.horzcat(*[p[3] for p in parts])
    XD = ca.horzcat(*[o[1] for o in outs])
    res.append(ca.vec(mesh.defects(X, XD, h, schemes[2])) / h)
    return ca.Function("step", [zs, ca.vertcat(z0, us, h)], [ca.vertcat(*res)])


def consistent_guess(
    cm: CollocationModel,
    u_groups: np.ndarray,
    T: float,
    posture: StandingPosture,
    scheme: Any = SKELETON_SCHEME,
    muscle_scheme: str | None = None,
) -> dict[str, np.ndarray]:
    """Warm start that satisfies the NLP's dynamics: the discretised equations integrated
    interval by interval (Newton on each) for the group excitations ``u_groups`` (13, N) at
    the mesh points on [0, T] (held within each interval on a Radau mesh, as the NLP
    requires), from the standing posture with static fibres (as the forward simulator starts).

    Where Newton fails on an interval it is retried from a start made of 2-16 substeps; if
    the full step still fails the substepped state is kept (counted in
    ``n_substepped_intervals``: the guess then has a small defect there). Returns the node
    arrays (``T, q, v, a, x, u, vm``, plus ``xdot``, ``grf`` and ``com_y``); raises
    RuntimeError naming the interval if even 16 substeps fail.
    """
    N = u_groups.shape[1]
    mesh = Mesh.from_points(N, mesh_of(2, scheme, muscle_scheme).degree)
    d = mesh.degree
    h = T / mesh.n_intervals
    nq, nv, nx, n = cm.nq, cm.nv, cm.nx, cm.n_mtu
    u_groups = mesh.hold(
        np.clip(u_groups, MIN_EXCITATION, 1.0),
        _start_rate_unused(_block_schemes(scheme, muscle_scheme)[2]),
    )
    umtu = cm.group_matrix @ u_groups
    imp = cm.implicit_node_function()
    # node 0: static fibres (vm = 0; fibre lengths from the force balance with the path
    # surrogates, starting from the posture's) and the accelerations from the node residual
    posture = cm.reduce_posture(posture)
    act0 = np.maximum(posture.activation, MIN_EXCITATION)
    q0, v0 = np.asarray(posture.q, float), np.zeros(nv)
    al = ca.SX.sym("al", nv + n)
    xs0 = {"activation": act0, "fibre_length": al[nv:], **cm.plugin.initial_history(n)}
    x0s = ca.vertcat(*[ca.DM(xs0[k]) if k != "fibre_length" else xs0[k] for k in cm.layout.names])
    r, _, eq, _, _ = imp(q0, v0, al[:nv], x0s, umtu[:, 0], np.zeros(n))
    rf0 = ca.rootfinder(
        "node0",
        "newton",
        ca.Function("f0", [al], [ca.vertcat(r, eq)]),
        {"abstol": 1e-10, "max_iter": 50},
    )
    s0 = np.array(rf0(np.concatenate([np.zeros(nv), posture.fibre_length]))).ravel()
    x0 = cm.layout.pack(
        {"activation": act0, "fibre_length": s0[nv:], **cm.plugin.initial_history(n)}
    )
    z = np.concatenate([q0, v0, s0[:nv], x0, np.zeros(n)])
    step = _step_residual(cm, scheme, muscle_scheme)
    # KINSOL's line-search Newton (plain Newton overshoots on the smooth history switches)
    # trial points of a failing step may be NaN: the step is then retried (or reported), so
    # the solvers' own per-evaluation warnings are noise (thousands of lines)
    quiet = {"show_eval_warnings": False}
    solvers = [
        ca.rootfinder(
            "step_ls",
            "kinsol",
            step,
            {
                "abstol": 1e-9,
                "max_iter": 200,
                "strategy": "linesearch",
                "disable_internal_warnings": True,
                **quiet,
            },
        ),
        ca.rootfinder("step", "newton", step, {"abstol": 1e-9, "max_iter": 100, **quiet}),
    ]

    def one_step(
        z0: np.ndarray, start: np.ndarray, u_loc: np.ndarray, hh: float
    ) -> np.ndarray | None:
        p = np.concatenate([z0, u_loc.ravel(order="F"), [hh]])
        for rf in solvers:
            try:
                z1 = np.array(rf(start, p)).ravel()
            except RuntimeError:
                continue
            if np.all(np.isfinite(z1)) and np.max(np.abs(np.array(step(z1, p)))) < 1e-6:
                return z1
        return None

    tau_loc = mesh_of(2, scheme, muscle_scheme).tau
    # excitation inside an interval (for substeps): linear between the points of a one-step
    # scheme, the held value on a Radau interval (its start point's value is not used there)
    t_u = tau_loc if d == 1 else tau_loc[1:]

    def u_sub(u_loc: np.ndarray, i: int, m: int) -> np.ndarray:
        t = (i + tau_loc) / m
        src = u_loc if d == 1 else u_loc[:, 1:]
        return np.stack([np.interp(t, t_u, row) for row in src])

    Z = [z]
    n_sub = 0
    for k in range(mesh.n_intervals):
        u_loc = umtu[:, mesh.interval_columns(k)]
        z_new = one_step(z, np.tile(z, d), u_loc, h)
        if z_new is None:
            # substeps give a start close to the full step
            for m in (2, 4, 8, 16):
                zs, ok = z, True
                for i in range(m):
                    zz = one_step(zs, np.tile(zs, d), u_sub(u_loc, i, m), h / m)
                    if zz is None:
                        ok = False
                        break
                    zs = zz[-len(z) :]
                if ok:
                    break
            else:
                raise RuntimeError(
                    f"consistent_guess: Newton failed on interval {k} "
                    f"(t = {k * h:.3f} s), even with 16 substeps"
                )
            z_new = one_step(z, np.tile(zs, d), u_loc, h)
            if z_new is None:  # keep the substepped state (small defect on this interval)
                z_new = np.tile(zs, d)
                n_sub += 1
        Z += list(z_new.reshape(d, -1))
        z = Z[-1]
    Zm = np.array(Z).T
    i = np.cumsum([0, nq, nv, nv, nx, n])
    q, v, a, X, VM = (Zm[i[k] : i[k + 1]] for k in range(5))
    outs = imp.map(N)(q, v, a, X, umtu, VM)
    com = cm.com_function().map(N)(q, v)
    return {
        "T": np.array([T]),
        "q": q,
        "v": v,
        "a": a,
        "x": X,
        "u": u_groups.copy(),
        "vm": VM,
        "xdot": np.array(outs[1]),
        "grf": np.array(outs[4]),
        "com_y": np.array(com[0])[1],
        "n_substepped_intervals": n_sub,
    }


def guess_reference(guess: dict) -> dict:
    """A tracking reference (see :func:`build_jump`) made of a consistent guess itself: its
    joint angles and hip height (``trunk_tx`` free) and GRF, for the continuation."""
    q = np.array(guess["q"], float)
    q[0] = np.nan
    return {"T": float(np.atleast_1d(guess["T"])[0]), "q": q, "grf": guess["grf"]}
