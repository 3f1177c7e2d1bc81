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
at once because muscles are independent). Discrete history states of
``hill_fd_fe`` go through :func:`histmuscle.simulate.hybrid.integrate_hybrid`'s
switching/update. Watched events: take-off (total vertical GRF falls below a threshold) and
apex (vertical COM velocity crosses zero while airborne; terminal by default).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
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
    segment_directions,
    world_points,
)
from histmuscle.model.posture import JointPassive
from histmuscle.muscles import registry
from histmuscle.muscles.base import MuscleModel, context, mtu_dynamics, static_fibre_length
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.resources import data_file

__all__ = ["Jumper", "Probe", "build_jumper", "watched_event_values"]

_TAKEOFF_FORCE_N = 1.0  # total vertical GRF below which the body counts as airborne
# What an engine's state probe returns for a state y: MTU lengths (m) and lengthening
# velocities (m/s), total vertical GRF (N), COM height (m), vertical COM velocity (m/s).
Probe = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, float, float, float]]


def watched_event_values(
    m: MathNamespace, grf_y_N: Any, com_y_m: Any, vcom_y_m_per_s: Any, floor_m: Any
) -> list[Any]:
    """The watched event functions at a state, for numpy (:meth:`Jumper.events`) and the
    compiled graph (:meth:`CompiledJumper.roots_function`): take-off (the vertical GRF falls
    to ``_TAKEOFF_FORCE_N``), apex (the airborne COM stops rising) and collapse (the COM
    falls to ``floor_m``), each crossing zero downwards."""
    return [
        grf_y_N - _TAKEOFF_FORCE_N,
        m.where(grf_y_N >= _TAKEOFF_FORCE_N, 1.0, vcom_y_m_per_s),
        com_y_m - floor_m,
    ]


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
        muscles_on: False switches the muscle forces off (tests).
        contact_on: False switches the ground contact off (tests).
        gravity_on: False switches gravity off (tests).
        passive_on: False switches the passive joint torques off (tests).

    Like ``pin.Data``, one instance per thread. ``engines``: engines built on this set-up,
    kept across runs (:func:`histmuscle.simulate.compiled.compiled_jumper`).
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
        self.params = MuscleParams(
            t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m, t.pennation_rad, t.vmax_lopt_per_s
        )
        self.n_mtu = t.n
        self.layout = MuscleStateLayout.of(self.plugin, self.n_mtu)
        self.n_y = self.nq + self.nv + self.layout.size
        self.cm = ContactModel(
            self.model,
            ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params
            if contact_params is not None
            else ContactParams.from_json(data_file("contact_default.json")),
        )
        self.passive = passive if passive is not None else JointPassive()
        self._pj = self.passive.arrays(self.body)
        self.muscles_on, self.contact_on, self.passive_on = muscles_on, contact_on, passive_on
        self.mass_kg = float(sum(i.mass for i in self.model.inertias))
        self.engines: dict[str, object] = {}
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
            idx = np.array(
                [cols[s][gi[g]] for g, s in zip(self.table.groups, self.table.sides, strict=True)],
                dtype=np.intp,
            )
            pattern = excitation
            self.pattern_columns = idx  # pattern column of each MTU
            self.excitation: Callable[[float], np.ndarray] = lambda t: pattern.evaluate(float(t))[
                idx
            ]
            self.pattern: ExcitationPattern | None = pattern
        else:
            self.excitation = excitation
            self.pattern = None

    @property
    def compilable(self) -> bool:
        """True if the compiled engine applies (a burst pattern, all force sources on)."""
        return (
            self.pattern is not None
            and self.contact_on
            and self.muscles_on
            and self.passive_on
            and self.model.gravity.linear[1] != 0.0
        )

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
            self._joint_of_dof[iv : iv + n] = j
        # rows of T for each dof, restricted to the joints that carry path points
        self._T_dof = T[self._joint_of_dof][:, self.paths.point_joints]  # (nv, n_path_joints)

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
        # Uses the path set-up arrays of MusclePaths to avoid building R.
        P = self.paths
        pts, _r, rot, dp = world_points(P, self.data, q)
        _, u = segment_directions(P, pts)
        fseg = u * force_N[P.segment_muscle][:, None]  # tension pulls a towards b
        f = P.segment_to_point @ fseg  # point force = sum of +-u F
        wr = np.empty((P.n_points, 6))
        wr[:, :3] = f
        wr[:, 3] = pts[:, 1] * f[:, 2] - pts[:, 2] * f[:, 1]
        wr[:, 4] = pts[:, 2] * f[:, 0] - pts[:, 0] * f[:, 2]
        wr[:, 5] = pts[:, 0] * f[:, 1] - pts[:, 1] * f[:, 0]
        W = P.point_to_slot @ wr
        W_dof = self._T_dof @ W  # (nv, 6) subtree wrench seen by each dof
        tau = np.einsum("kv,vk->v", self.data.J, W_dof)
        if dp is not None:
            mi = P.moving_index
            tau_mov = np.einsum(
                "ki,ki->k", np.einsum("kij,kj->ki", rot[P.point_slot[mi]], dp), f[mi]
            )
            np.add.at(tau, P.moving_v, tau_mov)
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
        q, v = y[:nq], y[nq : nq + nv]
        x = self.layout.unpack(y[nq + nv :])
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
        ydot[nq : nq + nv] = a
        ydot[nq + nv :] = self.layout.pack(rates)
        res: dict[str, Any] = {"ydot": ydot}
        if full:
            res.update(
                q=q,
                v=v,
                a=np.array(a),
                excitation=u,
                outputs=out,
                ctx=ctx,
                contact=cs,
                tau=tau,
                L=L,
                Ld=Ld,
            )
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
            shape=(self.n_y, self.n_y),
        )
        return J.tocsc()

    # -- discrete history ------------------------------------------------------------------------
    def _context(self, t: float, y: np.ndarray, probe: Probe | None = None) -> tuple:
        nq, nv = self.nq, self.nv
        q, v = y[:nq], y[nq : nq + nv]
        if probe is not None:  # an engine's MTU kinematics (Pinocchio's to round-off)
            L, Ld = probe(y)[:2]
        else:
            pin.computeJointJacobians(self.model, self.data, q)
            kin = path_kinematics(self.paths, self.data, q, v)
            L, Ld = kin.L, kin.Ld
        x = self.layout.unpack(y[nq + nv :])
        s = context(NUMPY, self.params, t, L, Ld, x["activation"], x["fibre_length"])
        return s, x

    def switching(
        self, t: float, y: np.ndarray, d: dict, probe: Probe | None = None
    ) -> np.ndarray | None:
        """Switching functions of the plugin's discrete history (flat) or None. ``probe``:
        MTU kinematics from an engine (:data:`Probe`) instead of Pinocchio."""
        if (
            not self.plugin.discrete_states
            and type(self.plugin).switching_functions is MuscleModel.switching_functions
        ):
            return None
        s, x = self._context(t, y, probe)
        g = self.plugin.switching_functions(NUMPY, self.params, s, x, d)
        return None if g is None else np.asarray(g).ravel()

    def update(
        self, t: float, y: np.ndarray, d: dict, probe: Probe | None = None
    ) -> tuple[np.ndarray, dict]:
        """Discrete update of the plugin at ``(t, y)``: new (y, d) (``probe``: as in
        :meth:`switching`)."""
        s, x = self._context(t, y, probe)
        h, d2 = self.plugin.update_discrete(self.params, s, {k: v.copy() for k, v in x.items()}, d)
        y2 = y.copy()
        y2[self.nq + self.nv :] = self.layout.pack(h)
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
        q, v = y[: self.nq], y[self.nq : self.nq + self.nv]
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
        q, v = y[: self.nq], y[self.nq : self.nq + self.nv]
        com = pin.centerOfMass(self.model, self.data, q, v)
        out = (np.array(com), np.array(self.data.vcom[0]))
        self._com_cache = (np.array(y, dtype=float, copy=True), out)
        return out

    def events(
        self,
        stop_at_apex: bool,
        probe: Probe | None = None,
        collapse_below_m: float | None = None,
    ) -> list[Callable[[float, np.ndarray, dict], float]]:
        """[take-off, apex(, collapse)] watched event functions for
        :func:`~histmuscle.simulate.hybrid.integrate_hybrid` (``probe``: GRF and COM from an
        engine, :data:`Probe`). ``collapse_below_m``: a terminal event when the COM falls
        below this height (m): a candidate that collapses stops there instead of grinding
        through the impact on its joint limits."""
        if probe is not None:

            def grf(y: np.ndarray) -> float:
                return probe(y)[2]

            def vcom_y(y: np.ndarray) -> float:
                return probe(y)[4]

            def com_y(y: np.ndarray) -> float:
                return probe(y)[3]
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
        a0 = (
            np.clip(self.excitation(0.0), 0.0, 1.0)
            if activation is None
            else np.asarray(activation, float)
        )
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
