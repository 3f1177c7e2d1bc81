"""The whole-body jumper: 13-DOF planar skeleton, 50 MTUs, foot-ground contact.

State vector ``y = [q (13), v (13), muscle states (name-major, see MuscleStateLayout)]``.
The right-hand side does, at ``(t, y)``:

1. kinematics -> MTU lengths and lengthening velocities (:mod:`histmuscle.model.paths`);
2. muscle dynamics of the chosen plugin, vectorised over all MTUs
   (:func:`histmuscle.muscles.base.mtu_dynamics`);
3. generalised forces: muscles (``R^T F``, mapped through the joint Jacobians), contact
   (:func:`histmuscle.model.contact.contact_dynamics`), and passive joint torques
   (:class:`JointPassive`: exponential soft limits, a little viscous damping, arch and toe
   springs);
4. ``pin.aba`` for the accelerations.

Integration is stiff (BDF by default, with the structured Jacobian of :meth:`Jumper.jacobian`:
finite differences over the 26 q/v columns, and each muscle-state type perturbed in all muscles
at once because muscles are independent; REFERENCE section 7). Discrete history states of
``hill_fd_fe`` go through :func:`histmuscle.simulate.hybrid.integrate_hybrid`'s
switching/update. Watched events: take-off (total vertical GRF falls below a threshold) and
apex (vertical COM velocity crosses zero while airborne; terminal by default).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from scipy import sparse

from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import (
    ContactModel,
    ContactParams,
    ContactPointTable,
    contact_dynamics,
)
from histmuscle.model.excitations import GROUPS, ExcitationPattern
from histmuscle.model.paths import (
    MusclePaths,
    MuscleTable,
    PathKinematics,
    load_muscle_table,
    moment_arms,
    mtu_lengths_and_velocities,
    path_generalized_forces,
    path_kinematics,
)
from histmuscle.model.posture import JointPassive
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel, context, mtu_dynamics, static_fibre_length
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.resources import DATA_DIR, data_file
from histmuscle.simulate.hybrid import HybridSystem, integrate_hybrid

__all__ = [
    "DEFAULT_EXCITATIONS",
    "ENGINES",
    "JointPassive",
    "auto_engine",
    "Jumper",
    "Trajectory",
    "build_jumper",
    "simulate_jump",
    "simulate_to_dir",
]

DEFAULT_EXCITATIONS = DATA_DIR / "default_excitations.json"
ENGINES = ("cvodes", "sundials", "pinocchio")
# Default relative tolerances; absolute: a tenth, the same for every state (CasADi's CVODES
# takes one value anyway). sundials at 1e-5: over the 3 default jumps' full second (push-off,
# flight, landing impact) and 12 seeded optimiser-like candidates (the embedded control
# + N(0, 0.1 x range); most stumble or fall, fibres at vmax and their length bound), COM
# against CVODES at rtol 1e-9, order <= 3 (bench/README.md):
#   rtol 3e-5, velocities' atol 10x: worst 8.5 mm (hill_fd's landing), 5 of 15 > 1 mm,
#                                   71k right-hand sides in all;
#   rtol 3e-5, uniform atol:        worst 6.8 mm (a candidate), 3 > 1 mm, 85k;
#   rtol 1e-5, uniform atol:        worst 0.38 mm, median 0.016 mm, none > 1 mm, 134k.
# (At 1e-4 two of the candidates were 23 and 53 mm off; BDF order 2 at 3e-5: worst 2.3 mm.)
_DEFAULT_RTOL = {"cvodes": 1e-4, "sundials": 1e-5, "pinocchio": 1e-5}
_NQ = 13
# Crossings this close after an event are handled with it (fast_events): the legs of a
# symmetric jump cross within rounding of each other. Far below what the integrators resolve.
_COALESCE_S = 1e-8
_TAKEOFF_FORCE_N = 1.0  # total vertical GRF below which the body counts as airborne


def watched_event_values(m: MathNamespace, grf_y_N: Any, com_y_m: Any, vcom_y_m_per_s: Any,
                         floor_m: Any) -> list[Any]:
    """The watched event functions at a state, for numpy (:meth:`Jumper.events`) and the
    compiled graph (:meth:`CompiledJumper.roots_function`): take-off (the vertical GRF falls
    to ``_TAKEOFF_FORCE_N``), apex (the airborne COM stops rising) and collapse (the COM
    falls to ``floor_m``), each crossing zero downwards."""
    return [grf_y_N - _TAKEOFF_FORCE_N,
            m.where(grf_y_N >= _TAKEOFF_FORCE_N, 1.0, vcom_y_m_per_s),
            com_y_m - floor_m]


# ---------------------------------------------------------------------------------------------
# the simulator
# ---------------------------------------------------------------------------------------------


class Jumper:
    """Set-up of one whole-body simulation: body, paths, contact, muscles (model, not state).

    Args:
        muscle_model: registry name or plugin instance (``hill``, ``hill_fd``, ``hill_fd_fe``).
        excitation: callable ``u(t) -> (n_mtu,)`` excitations in [0, 1]; or an
            :class:`ExcitationPattern` (both legs share a group's column via
            :meth:`ExcitationPattern.columns`).
        muscles_on / contact_on / gravity_on / passive_on: switch force sources off (tests).

    Like ``pin.Data``, one instance per thread.
    """

    def __init__(
        self,
        muscle_model: str | MuscleModel,
        excitation: ExcitationPattern | Callable[[float], np.ndarray] | None = None,
        body: Body | None = None,
        table: MuscleTable | None = None,
        contact_params: ContactParams | None = None,
        passive: JointPassive | None = None,
        muscles_on: bool = True,
        contact_on: bool = True,
        gravity_on: bool = True,
        passive_on: bool = True,
    ) -> None:
        self.plugin = registry.get(muscle_model) if isinstance(muscle_model, str) else muscle_model
        self.body = body if body is not None else _default_body()
        self.model = self.body.model
        self.data = self.body.new_data()
        if not gravity_on:
            self.model = self.model.copy()
            self.model.gravity.linear = np.zeros(3)
            self.data = self.model.createData()
        self.nq, self.nv = self.model.nq, self.model.nv
        self.table = table if table is not None else load_muscle_table()
        self.paths = MusclePaths(self.body, self.table)
        t = self.table
        self.params = MuscleParams(t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m,
                                   t.pennation_rad, t.vmax_lopt_per_s)
        self.n_mtu = t.n
        self.layout = MuscleStateLayout.of(self.plugin, self.n_mtu)
        self.n_y = self.nq + self.nv + self.layout.size
        self.cm = ContactModel(
            self.model, ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params if contact_params is not None else ContactParams.from_json(
                data_file("contact_default.json")))
        self.passive = passive if passive is not None else JointPassive()
        self._pj = self.passive.arrays(self.body)
        self.muscles_on, self.contact_on, self.passive_on = muscles_on, contact_on, passive_on
        self.mass_kg = float(sum(i.mass for i in self.model.inertias))
        self._compiled: Any = None
        self.set_excitation(excitation)
        self._setup_force_map()
        self.n_rhs = 0
        self.n_jac = 0
        self._grf_cache: tuple[np.ndarray, float] | None = None
        self._com_cache: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None

    # -- excitations -------------------------------------------------------------------------
    def set_excitation(
        self, excitation: ExcitationPattern | Callable[[float], np.ndarray] | None
    ) -> None:
        """Use ``excitation`` (pattern or per-MTU callable; None = zero pattern)."""
        if excitation is None:
            excitation = ExcitationPattern.zeros()
        self._u_cache: tuple[float, np.ndarray] | None = None
        if isinstance(excitation, ExcitationPattern):
            cols = {s: excitation.columns(s) for s in set(self.table.sides)}
            gi = {g: i for i, g in enumerate(GROUPS)}
            idx = np.array([cols[s][gi[g]] for g, s in zip(self.table.groups, self.table.sides,
                                                            strict=True)], dtype=np.intp)
            pattern = excitation
            if self._compiled is not None and not self._compiled.accepts_layout(
                    len(pattern.groups), idx):
                self._compiled = None  # built for another group layout
            self._pattern_columns = idx  # pattern column of each MTU
            self.excitation: Callable[[float], np.ndarray] = (
                lambda t: pattern.evaluate(float(t))[idx])
            self.pattern: ExcitationPattern | None = pattern
        else:
            self.excitation = excitation
            self.pattern = None

    @property
    def compilable(self) -> bool:
        """True if the compiled engine applies (a burst pattern, all force sources on)."""
        return self.pattern is not None and self.contact_on and self.muscles_on and \
            self.passive_on and self.model.gravity.linear[1] != 0.0

    def compiled(self, jit: bool | None = None) -> Any:
        """The :class:`~histmuscle.simulate.compiled.CompiledJumper` of this set-up (built on
        first use and kept; :meth:`set_excitation` drops it for another group layout;
        ``jit`` True/False rebuilds it if it was built the other way)."""
        from histmuscle.simulate.compiled import CompiledJumper

        if self._compiled is None or (jit is not None and self._compiled.jit != jit):
            self._compiled = CompiledJumper(self, jit=bool(jit))
        return self._compiled

    # -- force mapping (muscle point forces -> generalised forces) ----------------------------
    def _setup_force_map(self) -> None:
        m = self.model
        # subtree incidence: T[a, b] = 1 if joint b is in the subtree of joint a
        nj = m.njoints
        T = np.zeros((nj, nj))
        for b in range(nj):
            a = b
            while True:
                T[a, b] = 1.0
                if a == 0:
                    break
                a = m.parents[a]
        self._joint_of_dof = np.empty(m.nv, dtype=np.intp)
        for j in range(1, nj):
            iv, n = m.joints[j].idx_v, m.joints[j].nv
            self._joint_of_dof[iv:iv + n] = j
        # rows of T for each dof, restricted to the joints that carry path points
        self._T_dof = T[self._joint_of_dof][:, self.paths._joints]  # (nv, n_path_joints)
        P = self.paths
        n_seg = P._seg_a.size
        self._seg_to_pt = np.zeros((P.n_points, n_seg))  # point force = sum of +-u F
        self._seg_to_pt[P._seg_a, np.arange(n_seg)] = 1.0
        self._seg_to_pt[P._seg_b, np.arange(n_seg)] = -1.0
        self._pt_to_joint = np.zeros((len(P._joints), P.n_points))
        self._pt_to_joint[P._pt_slot, np.arange(P.n_points)] = 1.0

    def muscle_generalized_forces(
        self, q: np.ndarray, force_N: np.ndarray, kin: PathKinematics | None = None
    ) -> np.ndarray:
        """``R(q)^T F`` (nv,), N m / N, for MTU tensions ``force_N`` (n_mtu,).

        Requires forward kinematics and ``pin.computeJointJacobians`` at ``q`` in ``self.data``
        (done by the RHS). Point forces along the path segments are reduced to wrenches about
        the world origin per joint, summed over subtrees and projected on the joints' world
        motion subspaces (``data.J``); equal to ``moment_arms(...).T @ F`` (tested). With
        ``kin`` (:func:`path_kinematics` at the same ``q``) the path geometry is reused.
        """
        if kin is not None:
            return path_generalized_forces(self.paths, self.data, kin, force_N)
        # Uses the path set-up arrays of MusclePaths (same package) to avoid building R.
        from histmuscle.model import paths as _p

        P = self.paths
        pts, _r, rot, dp = _p._world_points(P, self.data, q)
        _, u = _p._segments(P, pts)
        fseg = u * force_N[P._seg_muscle][:, None]  # tension pulls a towards b
        f = self._seg_to_pt @ fseg
        wr = np.empty((P.n_points, 6))
        wr[:, :3] = f
        wr[:, 3] = pts[:, 1] * f[:, 2] - pts[:, 2] * f[:, 1]
        wr[:, 4] = pts[:, 2] * f[:, 0] - pts[:, 0] * f[:, 2]
        wr[:, 5] = pts[:, 0] * f[:, 1] - pts[:, 1] * f[:, 0]
        W = self._pt_to_joint @ wr
        W_dof = self._T_dof @ W  # (nv, 6) subtree wrench seen by each dof
        tau = np.einsum("kv,vk->v", self.data.J, W_dof)
        if dp is not None:
            mi = P._mov_idx
            tau_mov = np.einsum("ki,ki->k", np.einsum("kij,kj->ki", rot[P._pt_slot[mi]], dp),
                                f[mi])
            np.add.at(tau, P._mov_v, tau_mov)
        return tau

    def _excitation_at(self, t: float) -> np.ndarray:
        """Clipped excitations at ``t``, cached for repeated calls at the same time."""
        c = self._u_cache
        if c is not None and c[0] == t:
            return c[1]
        u = np.clip(self.excitation(t), 0.0, 1.0)
        u.setflags(write=False)
        self._u_cache = (t, u)
        return u

    # -- passive torques ----------------------------------------------------------------------
    def passive_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Soft joint limits, springs and damping (nv,), N m (see :class:`JointPassive`)."""
        return self.passive.torques(self.body, q, v, arrays=self._pj)  # arrays once: hot path

    # -- the right-hand side ------------------------------------------------------------------
    def evaluate(self, t: float, y: np.ndarray, d: dict, full: bool = False) -> dict[str, Any]:
        """Everything at ``(t, y)``: ``ydot`` and, with ``full``, forces for the results."""
        nq, nv = self.nq, self.nv
        q, v = y[:nq], y[nq:nq + nv]
        x = self.layout.unpack(y[nq + nv:])
        model, data = self.model, self.data
        # One kinematics pass: joint placements and world Jacobians serve contact and paths.
        if self.contact_on:
            cs = contact_dynamics(self.cm, model, data, q, v)  # computeJointJacobians first
            tau = cs.generalized.copy()
        else:
            cs = None
            pin.computeJointJacobians(model, data, q)
            tau = np.zeros(nv)
        kin = path_kinematics(self.paths, data, q, v)
        L, Ld = kin.L, kin.Ld
        u = self._excitation_at(t)
        rates, out, ctx = mtu_dynamics(NUMPY, self.plugin, self.params, t, u, L, Ld, x, d)
        if self.muscles_on:
            tau += path_generalized_forces(self.paths, data, kin, np.asarray(out.tendon_force_N))
        if self.passive_on:
            tau += self.passive_torques(q, v)
        a = pin.aba(model, data, q, v, tau)
        ydot = np.empty_like(y)
        ydot[:nq] = v
        ydot[nq:nq + nv] = a
        ydot[nq + nv:] = self.layout.pack(rates)
        res: dict[str, Any] = {"ydot": ydot}
        if full:
            res.update(q=q, v=v, a=np.array(a), excitation=u, outputs=out, ctx=ctx,
                       contact=cs, tau=tau, L=L, Ld=Ld)
        return res

    def rhs(self, t: float, y: np.ndarray, d: dict) -> np.ndarray:
        """dy/dt at ``(t, y)`` with discrete history ``d``."""
        self.n_rhs += 1
        return self.evaluate(t, y, d)["ydot"]

    # -- structured Jacobian ------------------------------------------------------------------
    def jacobian(self, t: float, y: np.ndarray, d: dict) -> sparse.csc_matrix:
        """d(ydot)/dy: FD over q/v columns, muscle-state types perturbed all muscles at once.

        Muscles are independent, so a state of muscle i affects only muscle i's rates; the
        skeleton sees fibre lengths only through the tendon force, mapped analytically as
        ``M^-1 R^T diag(dF/dl_M)``. Activation does not enter the tendon force. Returned sparse
        (CSC) so that BDF factorises it with SuperLU.
        """
        self.n_jac += 1
        nq, nv, n = self.nq, self.nv, self.n_mtu
        nb = nq + nv
        f0 = self.evaluate(t, y, d)["ydot"]
        cols = np.empty((self.n_y, nb))
        for j in range(nb):
            h = 1e-7 * max(1.0, abs(y[j]))
            yp = y.copy()
            yp[j] += h
            cols[:, j] = (self.evaluate(t, yp, d)["ydot"] - f0) / h
        # muscle block: fixed kinematics
        q, v = y[:nq], y[nq:nb]
        L, Ld = mtu_lengths_and_velocities(self.paths, self.data, q, v)
        u = np.clip(self.excitation(t), 0.0, 1.0)
        x0 = self.layout.unpack(y[nb:])
        r0, o0, _ = mtu_dynamics(NUMPY, self.plugin, self.params, t, u, L, Ld, x0, d)
        r0p = self.layout.pack(r0)
        F0 = np.asarray(o0.tendon_force_N)
        names = self.layout.names
        k = len(names)
        diag_blocks = np.zeros((k, k, n))  # [row type, col type, muscle]
        dF_dlm = np.zeros(n)
        for ci, name in enumerate(names):
            xs = {kk: vv.copy() for kk, vv in x0.items()}
            h = 1e-7 * np.maximum(1.0, np.abs(xs[name]))
            xs[name] = xs[name] + h
            rp, op, _ = mtu_dynamics(NUMPY, self.plugin, self.params, t, u, L, Ld, xs, d)
            dr = (self.layout.pack(rp) - r0p).reshape(k, n) / h
            diag_blocks[:, ci, :] = dr
            if name == "fibre_length":
                dF_dlm = (np.asarray(op.tendon_force_N) - F0) / h
        rows, colsi, vals = [], [], []
        # dense q/v columns
        rr, cc = np.nonzero(cols)
        rows.append(rr)
        colsi.append(cc)
        vals.append(cols[rr, cc])
        idx = np.arange(n)
        for ri in range(k):
            for ci in range(k):
                dv = diag_blocks[ri, ci]
                nz = dv != 0.0
                rows.append(nb + ri * n + idx[nz])
                colsi.append(nb + ci * n + idx[nz])
                vals.append(dv[nz])
        if self.muscles_on:
            R = moment_arms(self.paths, self.data, q)  # (n, nv)
            M = pin.crba(self.model, self.data, q)
            M = np.triu(M) + np.triu(M, 1).T
            block = np.linalg.solve(M, R.T * dF_dlm[None, :])  # (nv, n)
            li = names.index("fibre_length")
            rr, cc = np.nonzero(block)
            rows.append(nq + rr)
            colsi.append(nb + li * n + cc)
            vals.append(block[rr, cc])
        J = sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(colsi))),
            shape=(self.n_y, self.n_y))
        return J.tocsc()

    # -- discrete history ------------------------------------------------------------------------
    def _context(self, t: float, y: np.ndarray, fast: bool = False) -> tuple:
        nq, nv = self.nq, self.nv
        q, v = y[:nq], y[nq:nq + nv]
        if fast:  # the compiled graph's MTU kinematics (equal to Pinocchio's to round-off)
            L, Ld = self.compiled().probe(y)[:2]
        else:
            pin.computeJointJacobians(self.model, self.data, q)
            kin = path_kinematics(self.paths, self.data, q, v)
            L, Ld = kin.L, kin.Ld
        x = self.layout.unpack(y[nq + nv:])
        s = context(NUMPY, self.params, t, L, Ld, x["activation"], x["fibre_length"])
        return s, x

    def switching(self, t: float, y: np.ndarray, d: dict, fast: bool = False
                  ) -> np.ndarray | None:
        """Switching functions of the plugin's discrete history (flat) or None. ``fast``:
        kinematics from the compiled graph (:meth:`compiled`) instead of Pinocchio."""
        if not self.plugin.discrete_states and type(self.plugin).switching_functions is \
                MuscleModel.switching_functions:
            return None
        if fast and self.compiled().has_switching:
            return self.compiled().switching(t, y, d)
        s, x = self._context(t, y, fast)
        g = self.plugin.switching_functions(NUMPY, self.params, s, x, d)
        return None if g is None else np.asarray(g).ravel()

    def update(self, t: float, y: np.ndarray, d: dict, fast: bool = False
               ) -> tuple[np.ndarray, dict]:
        """Discrete update of the plugin at ``(t, y)``: new (y, d) (``fast``: as in
        :meth:`switching`)."""
        s, x = self._context(t, y, fast)
        h, d2 = self.plugin.update_discrete(self.params, s, {k: v.copy() for k, v in x.items()},
                                            d)
        y2 = y.copy()
        y2[self.nq + self.nv:] = self.layout.pack(h)
        return y2, d2

    def same_dynamics(self, d1: dict, d2: dict) -> bool:
        """True if the right-hand side is the same under discrete states ``d1`` and ``d2``
        (the plugin's :meth:`~histmuscle.muscles.base.MuscleModel.dynamics_discrete` views
        agree): an update between them needs no solver restart."""
        v1, v2 = self.plugin.dynamics_discrete(d1), self.plugin.dynamics_discrete(d2)
        return v1.keys() == v2.keys() and all(np.array_equal(v1[k], v2[k]) for k in v1)

    # -- events ----------------------------------------------------------------------------------
    def vertical_grf(self, y: np.ndarray) -> float:
        """Total vertical ground reaction (N) at state ``y`` (the last result is cached:
        the take-off and apex events ask for the same state)."""
        c = self._grf_cache
        if c is not None and np.array_equal(c[0], y):
            return c[1]
        q, v = y[:self.nq], y[self.nq:self.nq + self.nv]
        cs = contact_dynamics(self.cm, self.model, self.data, q, v)
        f = float(cs.forces[:, 1].sum())
        self._grf_cache = (np.array(y, dtype=float, copy=True), f)
        return f

    def com(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (3,) m and its velocity (3,) m/s at state ``y`` (the last result is
        cached, as for :meth:`vertical_grf`)."""
        c = self._com_cache
        if c is not None and np.array_equal(c[0], y):
            return c[1]
        q, v = y[:self.nq], y[self.nq:self.nq + self.nv]
        com = pin.centerOfMass(self.model, self.data, q, v)
        out = (np.array(com), np.array(self.data.vcom[0]))
        self._com_cache = (np.array(y, dtype=float, copy=True), out)
        return out

    def events(self, stop_at_apex: bool, fast: bool = False,
               collapse_below_m: float | None = None,
               ) -> list[Callable[[float, np.ndarray, dict], float]]:
        """[take-off, apex(, collapse)] watched event functions for :func:`integrate_hybrid`
        (``fast``: GRF and COM from the compiled graph). ``collapse_below_m``: a terminal
        event when the COM falls below this height (m): a candidate that collapses stops
        there instead of grinding through the impact on its joint limits."""
        if fast:
            def grf(y: np.ndarray) -> float:
                return self.compiled().probe(y)[2]

            def vcom_y(y: np.ndarray) -> float:
                return self.compiled().probe(y)[4]

            def com_y(y: np.ndarray) -> float:
                return self.compiled().probe(y)[3]
        else:
            grf = self.vertical_grf

            def vcom_y(y: np.ndarray) -> float:
                return float(self.com(y)[1][1])

            def com_y(y: np.ndarray) -> float:
                return float(self.com(y)[0][1])

        floor = -np.inf if collapse_below_m is None else float(collapse_below_m)

        def row(i: int) -> Callable[[float, np.ndarray, dict], float]:
            def g(t: float, y: np.ndarray, d: dict) -> float:
                return float(watched_event_values(NUMPY, grf(y), com_y(y), vcom_y(y), floor)[i])
            return g

        takeoff, apex, collapse = row(0), row(1), row(2)
        takeoff.direction = -1  # type: ignore[attr-defined]
        apex.direction = -1  # type: ignore[attr-defined]
        apex.terminal = stop_at_apex  # type: ignore[attr-defined]
        if collapse_below_m is None:
            return [takeoff, apex]
        collapse.direction = -1  # type: ignore[attr-defined]
        collapse.terminal = True  # type: ignore[attr-defined]
        return [takeoff, apex, collapse]

    # -- initial state -------------------------------------------------------------------------
    def initial_state(
        self, q0: np.ndarray, v0: np.ndarray | None = None, activation: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict]:
        """State with fibres in static equilibrium at ``activation`` (default: u(0))."""
        v0 = np.zeros(self.nv) if v0 is None else np.asarray(v0, float)
        a0 = np.clip(self.excitation(0.0), 0.0, 1.0) if activation is None else np.asarray(
            activation, float)
        L, _ = mtu_lengths_and_velocities(self.paths, self.data, q0, v0)
        lm = static_fibre_length(self.params, L, a0)
        x = {"activation": a0, "fibre_length": lm, **self.plugin.initial_history(self.n_mtu)}
        y0 = np.concatenate([q0, v0, self.layout.pack(x)])
        return y0, self.plugin.initial_discrete(self.n_mtu)


@cache
def _default_body() -> Body:
    return load_body()


def build_jumper(muscle_model: str | MuscleModel, **kwargs: Any) -> Jumper:
    """A :class:`Jumper` (convenience alias)."""
    return Jumper(muscle_model, **kwargs)


# ---------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------

from histmuscle.simulate.results import Trajectory  # noqa: E402  (after Jumper, avoids cycle)


def auto_engine(jumper: Jumper) -> str:
    """The engine ``"auto"`` takes: sundials where the compiled graph applies (an excitation
    pattern, every force on), else pinocchio. Over 12 perturbed default jumps
    (``bench/bench_jumper.py --perturbed``, 1 s each) sundials took 0.73 / 1.20 / 2.01 s
    (median) for hill, hill_fd and hill_fd_fe against cvodes's 0.72 / 1.32 / 3.30 s: it is
    kept warm across most discrete events, where CasADi's CVODES restarts cold, and is
    accurate at its default tolerance over the whole second (cvodes's default misses 1 mm
    after hill_fd_fe's landing)."""
    return "sundials" if jumper.compilable else "pinocchio"


def simulate(
    jumper: Jumper,
    y0: np.ndarray,
    d0: dict,
    duration_s: float,
    output_dt_s: float = 0.002,
    method: str = "BDF",
    rtol: float | None = None,
    atol: float | None = None,
    stop_at_apex: bool = True,
    max_step: float = np.inf,
    use_jacobian: bool = True,
    standing_com_y_m: float | None = None,
    fast_events: bool = True,
    engine: str = "auto",
    collapse_below_m: float | None = None,
    jit: bool = False,
) -> Trajectory:
    """Integrate ``jumper`` from ``(y0, d0)`` for ``duration_s`` s and collect the results.

    ``engine``: ``"cvodes"`` integrates the right-hand side compiled into one CasADi graph with
    SUNDIALS CVODES (:mod:`histmuscle.simulate.compiled`; needs an :class:`ExcitationPattern`
    and all force sources on; ``method`` is ignored); ``"sundials"``: the same graph and its
    sparse Jacobian as callbacks of CVODES (scikit-sundae), whose own root finding stops at
    the discrete events, going on without a restart where an event leaves the right-hand side
    continuous
    (:func:`histmuscle.simulate.sundials.integrate_warm`; BDF order <= 3); ``"pinocchio"``
    evaluates it with ``pin.aba`` and numpy and integrates with scipy's ``method`` (the
    reference); ``"auto"`` (default): :func:`auto_engine`. Default tolerances
    (``_DEFAULT_RTOL``; ``atol`` a tenth): 1e-4 for cvodes, 1e-5 for sundials and pinocchio
    (centre of mass of the default jumps over their whole second, from an rtol 1e-9 run:
    sundials 0.01-0.36 mm, pinocchio 0.06-0.61 mm, cvodes 0.42-0.48 mm and 1.3 mm after
    ``hill_fd_fe``'s landing; bench/README.md).

    ``fast_events``: at discrete-history events skip crossings whose update changes nothing,
    keep the solver going across updates of discrete states the dynamics ignore
    (:meth:`Jumper.same_dynamics`), restart the solver warm (last step size and Jacobian) and
    locate crossings by regula falsi (:func:`integrate_hybrid` options), and handle crossings
    within 1e-8 s of an event with it (the only one of these that applies to sundials, whose
    own loop skips null updates and restarts only where needed); False gives the
    cold-restart/bisection reference.
    ``jit`` (cvodes): compile the graph to C first (:class:`CompiledJumper`; ~70-90 s the
    first time, then loaded from a disk cache; 1.7-2.3x faster). ``collapse_below_m``: stop
    when the COM falls below this height (see :meth:`Jumper.events`; the trajectory then
    records ``collapse_time_s`` in ``extra``).

    Raises RuntimeError naming the time and the reason when the integration fails.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be positive and finite, got {duration_s}")
    if engine not in (*ENGINES, "auto"):
        raise ValueError(f"unknown engine {engine!r}; choose from {(*ENGINES, 'auto')}")
    if engine == "auto":
        engine = auto_engine(jumper)
    compiled = engine in ("cvodes", "sundials")
    rtol = _DEFAULT_RTOL[engine] if rtol is None else float(rtol)
    atol = 0.1 * rtol if atol is None else float(atol)
    n_out = int(np.floor(duration_s / output_dt_s + 1e-9))
    t_eval = np.linspace(0.0, n_out * output_dt_s, n_out + 1)
    if t_eval[-1] < duration_s - 1e-12:
        t_eval = np.append(t_eval, duration_s)
    switching, update = jumper.switching, jumper.update
    if compiled:  # the graph (and CVODES) built before the clock starts; kept on the jumper
        c = jumper.compiled(jit)
        switching, update = partial(switching, fast=True), partial(update, fast=True)
    if engine == "cvodes":
        method = c.stepper(max_step_s=max_step)
        c.integrator(rtol, atol)
    elif engine == "sundials":
        c.jacobian_function()
        c.roots_function(0)  # built before the clock, as the Jacobian
    jac = jumper.jacobian if (use_jacobian and not compiled and method in ("BDF", "Radau")) \
        else None

    def counts() -> tuple[int, int]:
        if compiled:  # CVODES's right-hand-side and Jacobian evaluations
            st = jumper.compiled().stats
            return int(st.get("nfevals", 0)), int(st.get("n_call_jacF", 0))
        return jumper.n_rhs, jumper.n_jac

    n_rhs0, n_jac0 = counts()
    wall0 = time.perf_counter()
    try:
        with np.errstate(over="raise", invalid="raise"):
            events = jumper.events(stop_at_apex, fast=compiled,
                                   collapse_below_m=collapse_below_m)
            coalesce = _COALESCE_S if fast_events else 0.0
            if engine == "sundials":
                from histmuscle.simulate.sundials import integrate_warm

                sol = integrate_warm(c.roots_function(len(events), collapse_below_m), update,
                                     c.rhs_at, c.jacobian_at, c.jacobian_sparsity(),
                                     partial(c.parameters, pattern=jumper.pattern), y0, d0,
                                     t_eval, rtol=rtol, atol=atol,
                                     max_step=max_step, events=events, coalesce_s=coalesce)
            else:
                system = HybridSystem(jumper.rhs, switching, update, jac, jumper.same_dynamics)
                sol = integrate_hybrid(system, y0, d0, t_eval, method=method, rtol=rtol,
                                       atol=atol, max_step=max_step, events=events,
                                       skip_null_events=fast_events, warm_restart=fast_events,
                                       crossing="illinois" if fast_events else "bisection",
                                       coalesce_s=coalesce)
    except (RuntimeError, FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
        raise RuntimeError(f"jumper integration failed ({jumper.plugin.name}): {exc}") from exc
    wall = time.perf_counter() - wall0
    traj = Trajectory.from_solution(jumper, sol, standing_com_y_m=standing_com_y_m,
                                    compiled=c if compiled else None)
    traj.wall_time_s = wall
    n_rhs1, n_jac1 = counts()
    traj.n_rhs, traj.n_jac = n_rhs1 - n_rhs0, n_jac1 - n_jac0
    traj.n_steps = sol.n_steps
    traj.n_null_events = sol.n_null_events
    traj.n_restarts = sol.n_restarts
    traj.engine = engine
    if collapse_below_m is not None and len(sol.t_events) > 2 and sol.t_events[2]:
        traj.extra["collapse_time_s"] = sol.t_events[2][0]
    return traj


def _load_pattern(excitations: ExcitationPattern | str | Path | None) -> ExcitationPattern:
    if excitations is None:
        return ExcitationPattern.from_json(DEFAULT_EXCITATIONS)
    if isinstance(excitations, ExcitationPattern):
        return excitations
    return ExcitationPattern.from_json(excitations)


def simulate_jump(
    muscle_model: str | MuscleModel,
    excitations: ExcitationPattern | str | Path | None = None,
    duration_s: float = 1.5,
    *,
    output_dt_s: float = 0.002,
    method: str = "BDF",
    rtol: float | None = None,
    atol: float | None = None,
    stop_at_apex: bool = True,
    engine: str = "auto",
    jit: bool = False,
    **posture_options: Any,
) -> Trajectory:
    """Simulate a jump from the standing posture of :func:`histmuscle.model.posture.standing`.

    ``excitations``: a pattern, a JSON path, or None for ``data/default_excitations.json``.
    Initial activations are the pattern's excitations at t = 0 (the default pattern starts with
    the standing activations, so the body starts in equilibrium); fibres start in static
    equilibrium. Integration stops at ``duration_s`` or at the apex (``stop_at_apex``).
    ``muscle_model``: a registry name or a plugin instance (e.g. with options).
    Errors: unknown plugin -> the registry's ValueError; bad excitations -> the excitation
    module's errors; failed integration -> RuntimeError with the time and the reason.
    """
    from histmuscle.model.posture import standing_posture

    plugin = registry.get(muscle_model) if isinstance(muscle_model, str) else muscle_model
    pattern = _load_pattern(excitations)
    t0 = time.perf_counter()
    posture = standing_posture(**posture_options)
    jumper = Jumper(plugin, pattern)
    y0, d0 = jumper.initial_state(posture.q)
    traj = simulate(jumper, y0, d0, duration_s, output_dt_s, method, rtol, atol, stop_at_apex,
                    standing_com_y_m=posture.com_y_m, engine=engine, jit=jit)
    traj.total_wall_time_s = time.perf_counter() - t0
    return traj


def simulate_to_dir(
    muscle_model: str, excitations_path: str | None, duration_s: float, out_dir: str,
    engine: str = "auto", jit: bool = False,
) -> dict:
    """Simulate a jump and write ``summary.json``, ``grf.csv``, ``kinematics.csv``,
    ``muscles.csv`` and PNG plots into ``out_dir`` (created). Returns the summary dict."""
    traj = simulate_jump(muscle_model, excitations_path, duration_s, engine=engine, jit=jit)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj.write(out)
    return traj.summary()
