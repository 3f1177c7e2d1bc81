"""Direct collocation of the jumper (CasADi + IPOPT) on the forward simulator's model.

Pieces, in the order they build on each other:

* :class:`CollocationModel`: the symbolic model -- :class:`SymbolicBody` (inverse dynamics,
  COM, contact with the force law of :mod:`histmuscle.model.contact`), the polynomial path
  surrogates (lengths, ``dL/dt = -R v``, moment arms ``R``), the muscle plugin evaluated by
  :func:`histmuscle.muscles.base.mtu_dynamics` on CasADi symbols, and the joint passive torques
  of :class:`histmuscle.model.posture.JointPassive` (its documented formula, evaluated on
  CasADi symbols with the parameters from ``JointPassive.arrays``; the numpy version lives in
  ``JointPassive.torques`` / ``Jumper.passive_torques``).
* Node dynamics (implicit skeleton, explicit muscles)::

      res = rnea(q, v, a) - R(q)^T F - J_c^T f_c - tau_passive      (nv,)   N, N m
      xdot = muscle state rates (name-major layout of MuscleStateLayout)

  :meth:`CollocationModel.core_function` takes the MTU kinematics ``L, Ldot, R`` as inputs
  (so it can be checked against the simulator with the exact paths);
  :meth:`CollocationModel.node_function` closes it with the surrogates.
* :func:`build_standing` / :func:`build_jump`: trapezoidal collocation NLPs (``q, v, a``,
  muscle states and the 13 group excitations at every node; both legs share a group's
  excitation as in :class:`histmuscle.model.excitations.ExcitationPattern`).
* :func:`solve`: IPOPT (MUMPS) and the unpacked solution.

Status (measured 2026-12-12, 2 cores): node dynamics equal the simulator's to round-off;
quiet standing (20 nodes, 0.3 s) ends Solve_Succeeded in 178 iterations (~50 s solve
+ ~20 s NLP build); the 50-node jump with ``limited-memory`` improves on its warm start
(0.147 m against 0.129 m) but stops at the iteration limit (1500 iterations, ~200 s)
with primal infeasibility ~1e-2; the exact Hessian does not converge from either the
simulation warm start or the L-BFGS point (large inertia regularisation).

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from histmuscle.collocation.path_surrogates import PathSurrogates, fit_path_surrogates
from histmuscle.collocation.symbolic_body import SymbolicBody
from histmuscle.maths import casadi_namespace
from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import ContactModel, ContactParams, ContactPointTable
from histmuscle.model.excitations import GROUPS
from histmuscle.model.paths import MusclePaths, MuscleTable, load_muscle_table
from histmuscle.model.posture import JointPassive
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel, mtu_dynamics
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.resources import data_file

__all__ = [
    "CollocationModel",
    "NLP",
    "Solution",
    "build_jump",
    "build_standing",
    "solve",
    "G",
]

G = 9.81
MIN_EXCITATION = 0.01
_RES_SCALE = 0.01  # dynamics residuals (N, N m) are imposed as res * _RES_SCALE = 0


class CollocationModel:
    """The symbolic jumper (see the module docstring). Build once (~5 s incl. surrogates)."""

    def __init__(
        self,
        muscle_model: str | MuscleModel = "hill",
        body: Body | None = None,
        table: MuscleTable | None = None,
        surrogates: PathSurrogates | None = None,
        contact_params: ContactParams | None = None,
        passive: JointPassive | None = None,
    ) -> None:
        t0 = time.perf_counter()
        self.plugin = registry.get(muscle_model) if isinstance(muscle_model, str) \
            else muscle_model
        self.body = body if body is not None else load_body()
        self.table = table if table is not None else load_muscle_table()
        t = self.table
        # as histmuscle.simulate.jumper.Jumper builds them
        self.params = MuscleParams(t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m,
                                   t.pennation_rad, t.vmax_lopt_per_s)
        self.n_mtu = t.n
        self.layout = MuscleStateLayout.of(self.plugin, self.n_mtu)
        self.nx = self.layout.size
        self.nq = self.body.nq
        self.nv = self.body.nv
        self.cm = ContactModel(
            self.body.model, ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params if contact_params is not None else ContactParams.from_json(
                data_file("contact_default.json")))
        self.passive = passive if passive is not None else JointPassive()
        self.sb = SymbolicBody(self.body)
        self.contact = self.sb.contact_functions(self.cm)
        if surrogates is None:
            surrogates = fit_path_surrogates(self.body, t, MusclePaths(self.body, t), seed=0)
        self.surrogates = surrogates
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

    # -- pieces -----------------------------------------------------------------------------
    def passive_torques(self, q: Any, v: Any) -> ca.SX:
        """JointPassive's formula on CasADi symbols (nv,), N m (zero on the base)."""
        idx, lo, hi, ks, c = self.passive.arrays(self.body)
        s = self.passive.limit_sharpness_per_rad
        k = self.passive.limit_torque_Nm
        tau = [ca.SX(0.0) for _ in range(self.nv)]
        for n, i in enumerate(idx):
            qi, vi = q[int(i)], v[int(i)]
            tau[int(i)] = (k * (ca.exp(-s * (qi - lo[n])) - ca.exp(s * (qi - hi[n])))
                           - ks[n] * qi - c[n] * vi)
        return ca.vertcat(*tau)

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
            states = {k: x[i * n:(i + 1) * n] for i, k in enumerate(self.layout.names)}
            rates, out, _ = mtu_dynamics(casadi_namespace(), self.plugin, self.params, 0.0, u,
                                         L, Ld, states, {})
            F = out.tendon_force_N
            res, grf = self._skeleton_residual(q, v, a, R, F)
            xdot = ca.vertcat(*[rates[k] for k in self.layout.names])
            self._core = ca.Function(
                "node_core", [q, v, a, x, u, L, Ld, R], [res, xdot, F, grf],
                ["q", "v", "a", "x", "u", "L", "Ldot", "R"], ["res", "xdot", "F", "grf"])
        return self._core

    def node_function(self) -> ca.Function:
        """``(q, v, a, x, u) -> (res, xdot, F, grf)`` with the path surrogates (SX)."""
        if self._node is None:
            q, v, a = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv), ca.SX.sym("a", self.nv)
            x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.n_mtu)
            L, R = self.surrogates.casadi_function()(q)
            Ld = -ca.mtimes(R, v)
            outs = self.core_function()(q, v, a, x, u, L, Ld, R)
            self._node = ca.Function("node", [q, v, a, x, u], list(outs),
                                     ["q", "v", "a", "x", "u"], ["res", "xdot", "F", "grf"])
        return self._node

    def _skeleton_residual(self, q, v, a, R, F) -> tuple:
        """Implicit skeleton dynamics ``rnea(q, v, a) - (R^T F + J_c^T f_c + tau_passive)``
        and the summed ground reaction (fx, fy), N."""
        fc, tau_c = self.contact.forces(q, v)
        tau = ca.mtimes(R.T, F) + tau_c + self.passive_torques(q, v)
        grf = ca.vertcat(ca.sum1(fc[:, 0]), ca.sum1(fc[:, 1]))
        return self.sb.rnea(q, v, a) - tau, grf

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
            L, R = self.surrogates.casadi_function()(q)
            Ld = -ca.mtimes(R, v)
            states = {k: x[i * n:(i + 1) * n] for i, k in enumerate(self.layout.names)}
            p = self.params
            act, lm = states["activation"], states["fibre_length"]
            s = context(m, p, 0.0, L, Ld, act, lm)
            vmax = m.const(p.vmax_lopt_per_s)
            s.fibre_velocity = vm * vmax
            eq = fibre_equilibrium_residual(m, self.plugin, p, s, states, {}, vm)
            rates = {"activation": activation_rate(m, p, u, act),
                     "fibre_length": vm * vmax,
                     **self.plugin.history_rates(m, p, s, states, {})}
            F = s.fibre_force * s.cos_pennation * m.const(p.fmax_N)
            res, grf = self._skeleton_residual(q, v, a, R, F)
            xdot = ca.vertcat(*[rates[k] for k in self.layout.names])
            self._implicit = ca.Function(
                "node_implicit", [q, v, a, x, u, vm], [res, xdot, eq, F, grf],
                ["q", "v", "a", "x", "u", "vm"], ["res", "xdot", "eq", "F", "grf"])
        return self._implicit

    def com_function(self) -> ca.Function:
        """``(q, v) -> (com (3,), vcom (3,))``."""
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        return ca.Function("com", [q, v], [self.sb.center_of_mass(q),
                                           self.sb.center_of_mass_velocity(q, v)])


# ---------------------------------------------------------------------------------------------
# NLPs
# ---------------------------------------------------------------------------------------------


@dataclass
class NLP:
    """An assembled NLP: the CasADi problem, bounds, initial guess and how to unpack ``w``."""

    model: CollocationModel
    n_nodes: int
    problem: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    w0: np.ndarray
    unpack: ca.Function  # w -> (T, Q, V, A, X, U, VM)
    free_time: bool
    kind: str
    info: dict = field(default_factory=dict)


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


def _variables(cm: CollocationModel, N: int, free_time: bool, sym: Any = None):
    """Decision variables (SX by default: the NLP graph is built scalar, no expand step)."""
    sym = ca.SX if sym is None else sym
    T = sym.sym("T", 1 if free_time else 0)
    Q = sym.sym("Q", cm.nq, N)
    V = sym.sym("V", cm.nv, N)
    A = sym.sym("A", cm.nv, N)
    X = sym.sym("X", cm.nx, N)
    U = sym.sym("U", cm.n_groups, N)
    VM = sym.sym("VM", cm.n_mtu, N)
    w = ca.vertcat(T, ca.vec(Q), ca.vec(V), ca.vec(A), ca.vec(X), ca.vec(U), ca.vec(VM))
    unpack = ca.Function("unpack", [w], [T, Q, V, A, X, U, VM])
    return w, T, Q, V, A, X, U, VM, unpack


def _stack(T0, Q0, V0, A0, X0, U0, VM0) -> np.ndarray:
    return np.concatenate([np.atleast_1d(np.asarray(T0, float)).ravel()] + [
        np.asarray(z, float).ravel(order="F") for z in (Q0, V0, A0, X0, U0, VM0)])


def _state_bounds(cm: CollocationModel, N: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    n = cm.n_mtu
    xlo, xhi = [], []
    for k in cm.layout.names:
        if k == "activation":
            xlo.append(np.full(n, MIN_EXCITATION))
            xhi.append(np.ones(n))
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
        "a": (np.full((cm.nv, N), -2000.0), np.full((cm.nv, N), 2000.0)),
        "x": (np.tile(np.concatenate(xlo)[:, None], (1, N)),
              np.tile(np.concatenate(xhi)[:, None], (1, N))),
        "u": (np.full((cm.n_groups, N), MIN_EXCITATION), np.ones((cm.n_groups, N))),
        "vm": (np.full((cm.n_mtu, N), -1.0), np.ones((cm.n_mtu, N))),
    }


def _dynamics_constraints(cm: CollocationModel, N: int, h, Q, V, A, X, U, VM):
    """Node residuals, fibre force balances and trapezoidal defects: (g list, F, GRF)."""
    node = cm.implicit_node_function().map(N)
    Umtu = ca.mtimes(ca.DM(cm.group_matrix), U)
    RES, XD, EQ, F, GRF = node(Q, V, A, X, Umtu, VM)
    g = [ca.vec(RES) * _RES_SCALE, ca.vec(EQ)]
    for Z, D in ((Q, V), (V, A), (X, XD)):
        g.append(ca.vec(Z[:, 1:] - Z[:, :-1] - 0.5 * h * (D[:, 1:] + D[:, :-1])))
    return g, F, GRF


def _flat_bounds(cm, N, b, T_bounds):
    lbw = _stack(T_bounds[0], *(b[k][0] for k in ("q", "v", "a", "x", "u", "vm")))
    ubw = _stack(T_bounds[1], *(b[k][1] for k in ("q", "v", "a", "x", "u", "vm")))
    return lbw, ubw


def standing_guess(cm: CollocationModel, posture: Any, N: int) -> dict[str, np.ndarray]:
    """Constant guess at the standing posture (q, 0, 0, activations/fibres, groups)."""
    x0 = {"activation": posture.activation, "fibre_length": posture.fibre_length,
          **cm.plugin.initial_history(cm.n_mtu)}
    xs = cm.layout.pack(x0)
    ug = np.array([posture.group_activation[g] for g in GROUPS])
    return {"q": np.tile(posture.q[:, None], (1, N)), "v": np.zeros((cm.nv, N)),
            "a": np.zeros((cm.nv, N)), "x": np.tile(xs[:, None], (1, N)),
            "u": np.tile(np.clip(ug, MIN_EXCITATION, 1.0)[:, None], (1, N)),
            "vm": np.zeros((cm.n_mtu, N))}


def build_standing(cm: CollocationModel, n_nodes: int = 25, duration_s: float = 0.3,
                   posture: Any = None, accel_weight: float = 1e-3,
                   velocity_weight: float = 1.0) -> NLP:
    """Quiet standing for ``duration_s`` from the standing posture (q fixed at t = 0, v = 0).

    Objective: ``h * sum(n_g u_g^2) + h * (accel_weight sum(a^2) + velocity_weight sum(v^2))``
    over nodes (group excitations ``u_g`` weighted by their MTU count ``n_g``); the velocity
    term makes the standing quiet. Muscle states at t = 0 are free.
    """
    if posture is None:
        from histmuscle.model.posture import standing_posture

        posture = standing_posture()
    N = n_nodes
    h = duration_s / (N - 1)
    w, T, Q, V, A, X, U, VM, unpack = _variables(cm, N, False)
    g, _, _ = _dynamics_constraints(cm, N, h, Q, V, A, X, U, VM)
    wg = ca.DM(np.bincount(cm.group_index, minlength=cm.n_groups).astype(float))
    J = h * ca.sum2(ca.mtimes(wg.T, U ** 2)) + accel_weight * h * ca.sumsqr(A) \
        + velocity_weight * h * ca.sumsqr(V)
    b = _state_bounds(cm, N)
    b["q"][0][:, 0] = b["q"][1][:, 0] = posture.q
    b["v"][0][:, 0] = b["v"][1][:, 0] = 0.0
    lbw, ubw = _flat_bounds(cm, N, b, (np.zeros(0), np.zeros(0)))
    gg = ca.vertcat(*g)
    guess = standing_guess(cm, posture, N)
    w0 = _stack(np.zeros(0), *(guess[k] for k in ("q", "v", "a", "x", "u", "vm")))
    return NLP(cm, N, {"x": w, "f": J, "g": gg}, lbw, ubw, np.zeros(gg.numel()),
               np.zeros(gg.numel()), w0, unpack, False, "standing",
               {"duration_s": duration_s, "posture": posture})


def build_jump(cm: CollocationModel, n_nodes: int = 50, guess: dict | None = None,
               posture: Any = None, countermovement_m: float = 0.1,
               countermovement_node: int | None = None, T_bounds: tuple = (0.3, 1.2),
               effort_weight: float = 1e-3, accel_weight: float = 1e-8,
               takeoff_grf_N: float | None = None) -> NLP:
    """Stance phase of a countermovement jump with free final time.

    From quiet standing (q fixed, v = 0 and the posture's activations at t = 0; fibres free),
    maximise the ballistic height ``com_y(T) + max(vy, 0)^2 / (2 g)`` at the end of stance
    (minus a small effort/acceleration regularisation: accelerations of the light foot
    segments reach 1e4 rad/s^2 at contact, hence the tiny default weight), with the COM at
    ``countermovement_node`` (default: where the guess is lowest, else N/2) at least
    ``countermovement_m`` below standing, ``v_y(T) >= 0`` and, unless ``takeoff_grf_N`` is
    None, the vertical ground reaction at T at most ``takeoff_grf_N`` (take-off, the
    simulator's threshold). ``guess``: dict with ``T`` and node arrays ``q, v, a,
    x, u`` (nq x N etc.), e.g. from :func:`guess_from_trajectory`.
    """
    if posture is None:
        from histmuscle.model.posture import standing_posture

        posture = standing_posture()
    N = n_nodes
    w, T, Q, V, A, X, U, VM, unpack = _variables(cm, N, True)
    h = T / (N - 1)
    g, F, GRF = _dynamics_constraints(cm, N, h, Q, V, A, X, U, VM)
    com = cm.com_function().map(N)
    C, VC = com(Q, V)
    y0 = float(posture.com_y_m)
    if guess is None:
        guess = standing_guess(cm, posture, N)
        guess["T"] = np.array([0.6])
    if countermovement_node is None:
        if "com_y" in guess:
            countermovement_node = int(np.argmin(guess["com_y"]))
        else:
            countermovement_node = N // 2
    g_cm = C[1, countermovement_node] - (y0 - countermovement_m)  # <= 0
    vy = VC[1, N - 1]
    height = C[1, N - 1] + ca.fmax(vy, 0.0) ** 2 / (2 * G) - y0
    wg = ca.DM(np.bincount(cm.group_index, minlength=cm.n_groups).astype(float))
    J = -height + effort_weight * h * ca.sum2(ca.mtimes(wg.T, U ** 2)) \
        + accel_weight * h * ca.sumsqr(A)
    b = _state_bounds(cm, N)
    b["q"][0][:, 0] = b["q"][1][:, 0] = posture.q
    b["v"][0][:, 0] = b["v"][1][:, 0] = 0.0
    na = cm.n_mtu
    ia = cm.layout.names.index("activation")
    b["x"][0][ia * na:(ia + 1) * na, 0] = np.maximum(posture.activation, MIN_EXCITATION)
    b["x"][1][ia * na:(ia + 1) * na, 0] = np.maximum(posture.activation, MIN_EXCITATION)
    lbw, ubw = _flat_bounds(cm, N, b, (np.array([T_bounds[0]]), np.array([T_bounds[1]])))
    gl = [ca.vertcat(*g), g_cm, vy]
    lb = [np.zeros(sum(int(z.numel()) for z in g)), [-np.inf], [0.0]]
    ub = [np.zeros(sum(int(z.numel()) for z in g)), [0.0], [np.inf]]
    if takeoff_grf_N is not None:
        gl.append(GRF[1, N - 1])
        lb.append([-np.inf])
        ub.append([float(takeoff_grf_N)])
    gg = ca.vertcat(*gl)
    w0 = _stack(np.atleast_1d(guess["T"]), *(guess[k] for k in ("q", "v", "a", "x", "u", "vm")))
    w0 = np.clip(w0, lbw, ubw)
    return NLP(cm, N, {"x": w, "f": J, "g": gg}, lbw, ubw, np.concatenate(lb),
               np.concatenate(ub), w0, unpack, True, "jump",
               {"posture": posture, "countermovement_node": countermovement_node,
                "standing_com_y_m": y0,
                "outputs": ca.Function("outputs", [w], [height, C, VC, F, GRF])})


def solve(nlp: NLP, max_iter: int = 1000, tol: float = 1e-6, print_level: int = 0,
          hessian: str = "exact", expand: bool = True, extra: dict | None = None,
          w0: np.ndarray | None = None) -> Solution:
    """Solve with IPOPT (MUMPS). ``hessian``: ``"exact"`` or ``"limited-memory"``;
    ``w0`` overrides the NLP's initial guess (e.g. a previous solution's ``stats["w_opt"]``)."""
    opts = {"expand": expand, "print_time": False,
            "ipopt": {"max_iter": max_iter, "tol": tol, "print_level": print_level,
                      "linear_solver": "mumps", "hessian_approximation": hessian,
                      "mu_strategy": "adaptive", "acceptable_tol": 1e-4,
                      "acceptable_iter": 50, "nlp_scaling_method": "gradient-based"}}
    if extra:
        opts["ipopt"].update(extra)
    t0 = time.perf_counter()
    solver = ca.nlpsol("colloc", "ipopt", nlp.problem, opts)
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    r = solver(x0=nlp.w0 if w0 is None else w0, lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
    t_solve = time.perf_counter() - t1
    st = solver.stats()
    T, Q, V, A, X, U, VM = (np.array(z) for z in nlp.unpack(r["x"]))
    N = nlp.n_nodes
    dur = float(T.ravel()[0]) if nlp.free_time else float(nlp.info["duration_s"])
    stats = {"build_time_s": t_build, "return_status": st.get("return_status"),
             "w_opt": np.array(r["x"]).ravel()}
    return Solution(status=str(st.get("return_status")), success=bool(st.get("success")),
                    iterations=int(st.get("iter_count", -1)), solve_time_s=t_solve,
                    objective=float(r["f"]), time_s=np.linspace(0.0, dur, N),
                    q=Q.T, v=V.T, a=A.T, x=X.T, u=U.T, vm=VM.T, stats=stats)


def guess_from_trajectory(cm: CollocationModel, traj: Any, n_nodes: int,
                          t_end: float | None = None) -> dict[str, np.ndarray]:
    """Node guess from a simulator :class:`Trajectory` on [0, t_end] (default: take-off)."""
    t_end = float(traj.takeoff_time_s if t_end is None else t_end)
    tn = np.linspace(0.0, t_end, n_nodes)
    ts = traj.time_s

    def interp(arr: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tn, ts, arr[:, j]) for j in range(arr.shape[1])])

    q, v = interp(traj.q), interp(traj.v)
    a = np.stack([np.gradient(v[j], tn) for j in range(cm.nv)])
    lm = interp(traj.fibre_length_m / cm.params.l_opt_m[None, :])
    act = interp(traj.activation)
    vm = np.stack([np.gradient(lm[j], tn) for j in range(cm.n_mtu)]) / \
        cm.params.vmax_lopt_per_s[:, None]
    x = {"activation": act, "fibre_length": lm}
    for k in cm.plugin.history_states:
        x[k] = np.zeros_like(act)
    X = np.concatenate([x[k] for k in cm.layout.names])
    exc = interp(traj.excitation)  # MTU excitations: average per group
    cnt = np.bincount(cm.group_index, minlength=cm.n_groups)
    U = (cm.group_matrix.T @ exc) / np.maximum(cnt, 1)[:, None]
    return {"T": np.array([t_end]), "q": q, "v": v, "a": a, "x": X, "u": U,
            "vm": np.clip(vm, -1.0, 1.0),
            "com_y": interp(traj.com_m)[1]}
