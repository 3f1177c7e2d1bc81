"""The reference evaluator of the whole-body jumper (numpy and Pinocchio): 13-DOF planar
skeleton, 50 MTUs, foot-ground contact, as a :class:`~histmuscle.model.jumper_model.JumperModel`
holds them.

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
from typing import Any

import numpy as np
import pinocchio as pin
from scipy import sparse

from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.model.contact import contact_dynamics
from histmuscle.model.excitations import ExcitationPattern
from histmuscle.model.jumper_model import JumperModel
from histmuscle.model.paths import (
    moment_arms,
    mtu_lengths_and_velocities,
    path_generalized_forces,
    path_kinematics,
)
from histmuscle.muscles.base import MuscleModel, context, mtu_dynamics, static_fibre_length

__all__ = ["Jumper", "Probe", "watched_event_values"]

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
    """The reference evaluator of a :class:`~histmuscle.model.jumper_model.JumperModel`: its
    right-hand side, Jacobian, discrete updates and watched events with numpy and Pinocchio.

    Args:
        model: the jumper, or a muscle model (registry name or plugin instance) to build one
            from with ``build_options`` (:meth:`JumperModel.build`: ``body``, ``table``,
            ``contact_params``, ``passive``, ``muscles_on``, ``contact_on``, ``gravity_on``,
            ``passive_on``).
        excitation: callable ``u(t) -> (n_mtu,)`` excitations in [0, 1]; or an
            :class:`ExcitationPattern` (both legs share a group's column via
            :meth:`JumperModel.excitation_columns`); None: no excitation.

    Like ``pin.Data``, it is the evaluation state (Pinocchio workspace, caches, the counters
    ``n_rhs`` and ``n_jac``, the excitation): one instance per thread. Jumpers that share a
    model share its compiled graph (:func:`histmuscle.simulate.compiled.compiled_jumper`).
    """

    def __init__(
        self,
        model: JumperModel | str | MuscleModel,
        excitation: ExcitationPattern | Callable[[float], np.ndarray] | None = None,
        **build_options: Any,
    ) -> None:
        if not isinstance(model, JumperModel):
            model = JumperModel.build(model, **build_options)
        elif build_options:
            raise TypeError(f"options {sorted(build_options)} apply when building a model")
        self.model = model
        self.data = model.pin_model.createData()
        self.set_excitation(excitation)
        self.n_rhs = 0
        self.n_jac = 0
        self._watched_cache: tuple[np.ndarray, tuple[float, float, float]] | None = None

    # -- excitations -------------------------------------------------------------------------
    def set_excitation(
        self, excitation: ExcitationPattern | Callable[[float], np.ndarray] | None
    ) -> None:
        """Use ``excitation`` (pattern or per-MTU callable; None = zero pattern)."""
        if excitation is None:
            excitation = ExcitationPattern.zeros()
        self._u_cache: tuple[float, np.ndarray] | None = None
        if isinstance(excitation, ExcitationPattern):
            idx = self.model.excitation_columns(excitation)  # pattern column of each MTU
            pattern = excitation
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
        return self.pattern is not None and self.model.all_forces_on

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
        jm = self.model
        return jm.passive.torques(jm.body, q, v, arrays=jm.passive_arrays)  # arrays once: hot path

    # -- the right-hand side ------------------------------------------------------------------
    def evaluate(self, t: float, y: np.ndarray, d: dict, full: bool = False) -> dict[str, Any]:
        """Everything at ``(t, y)``: ``ydot`` and, with ``full``, forces for the results."""
        jm = self.model
        nq, nv = jm.nq, jm.nv
        q, v = y[:nq], y[nq : nq + nv]
        x = jm.layout.unpack(y[nq + nv :])
        model, data = jm.pin_model, self.data
        # One kinematics pass: joint placements and world Jacobians serve contact and paths.
        if jm.contact_on:
            cs = contact_dynamics(jm.contact, model, data, q, v)  # computeJointJacobians first
            tau = cs.generalized.copy()
        else:
            cs = None
            pin.computeJointJacobians(model, data, q)
            tau = np.zeros(nv)
        kin = path_kinematics(jm.paths, data, q, v)
        L, Ld = kin.L, kin.Ld
        u = self._excitation_at(t)
        rates, out, ctx = mtu_dynamics(NUMPY, jm.plugin, jm.params, t, u, L, Ld, x, d)
        if jm.muscles_on:
            tau += path_generalized_forces(jm.paths, data, kin, np.asarray(out.tendon_force_N))
        if jm.passive_on:
            tau += self.passive_torques(q, v)
        a = pin.aba(model, data, q, v, tau)
        ydot = np.empty_like(y)
        ydot[:nq] = v
        ydot[nq : nq + nv] = a
        ydot[nq + nv :] = jm.layout.pack(rates)
        res: dict[str, Any] = {"ydot": ydot}
        if full:
            res.update(q=q, v=v, a=np.array(a), excitation=u, outputs=out, ctx=ctx, contact=cs)
            res.update(tau=tau, L=L, Ld=Ld)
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
        jm = self.model
        self.n_jac += 1
        nq, nv, n = jm.nq, jm.nv, jm.n_mtu
        nb = nq + nv
        f0 = self.evaluate(t, y, d)["ydot"]
        cols = np.empty((jm.n_y, nb))
        for j in range(nb):
            h = 1e-7 * max(1.0, abs(y[j]))
            yp = y.copy()
            yp[j] += h
            cols[:, j] = (self.evaluate(t, yp, d)["ydot"] - f0) / h
        # muscle block: fixed kinematics
        q, v = y[:nq], y[nq:nb]
        L, Ld = mtu_lengths_and_velocities(jm.paths, self.data, q, v)
        u = np.clip(self.excitation(t), 0.0, 1.0)
        x0 = jm.layout.unpack(y[nb:])
        r0, o0, _ = mtu_dynamics(NUMPY, jm.plugin, jm.params, t, u, L, Ld, x0, d)
        r0p = jm.layout.pack(r0)
        F0 = np.asarray(o0.tendon_force_N)
        names = jm.layout.names
        k = len(names)
        diag_blocks = np.zeros((k, k, n))  # [row type, col type, muscle]
        dF_dlm = np.zeros(n)
        for ci, name in enumerate(names):
            xs = {kk: vv.copy() for kk, vv in x0.items()}
            h = 1e-7 * np.maximum(1.0, np.abs(xs[name]))
            xs[name] = xs[name] + h
            rp, op, _ = mtu_dynamics(NUMPY, jm.plugin, jm.params, t, u, L, Ld, xs, d)
            dr = (jm.layout.pack(rp) - r0p).reshape(k, n) / h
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
        if jm.muscles_on:
            R = moment_arms(jm.paths, self.data, q)  # (n, nv)
            M = pin.crba(jm.pin_model, self.data, q)
            M = np.triu(M) + np.triu(M, 1).T
            block = np.linalg.solve(M, R.T * dF_dlm[None, :])  # (nv, n)
            li = names.index("fibre_length")
            rr, cc = np.nonzero(block)
            rows.append(nq + rr)
            colsi.append(nb + li * n + cc)
            vals.append(block[rr, cc])
        J = sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(colsi))),
            shape=(jm.n_y, jm.n_y),
        )
        return J.tocsc()

    # -- discrete history ------------------------------------------------------------------------
    def _context(self, t: float, y: np.ndarray, probe: Probe | None = None) -> tuple:
        jm = self.model
        nq, nv = jm.nq, jm.nv
        q, v = y[:nq], y[nq : nq + nv]
        if probe is not None:  # an engine's MTU kinematics (Pinocchio's to round-off)
            L, Ld = probe(y)[:2]
        else:
            pin.computeJointJacobians(jm.pin_model, self.data, q)
            kin = path_kinematics(jm.paths, self.data, q, v)
            L, Ld = kin.L, kin.Ld
        x = jm.layout.unpack(y[nq + nv :])
        s = context(NUMPY, jm.params, t, L, Ld, x["activation"], x["fibre_length"])
        return s, x

    def switching(
        self, t: float, y: np.ndarray, d: dict, probe: Probe | None = None
    ) -> np.ndarray | None:
        """Switching functions of the plugin's discrete history (flat) or None. ``probe``:
        MTU kinematics from an engine (:data:`Probe`) instead of Pinocchio."""
        jm = self.model
        if (
            not jm.plugin.discrete_states
            and type(jm.plugin).switching_functions is MuscleModel.switching_functions
        ):
            return None
        s, x = self._context(t, y, probe)
        g = jm.plugin.switching_functions(NUMPY, jm.params, s, x, d)
        return None if g is None else np.asarray(g).ravel()

    def update(
        self, t: float, y: np.ndarray, d: dict, probe: Probe | None = None
    ) -> tuple[np.ndarray, dict]:
        """Discrete update of the plugin at ``(t, y)``: new (y, d) (``probe``: as in
        :meth:`switching`)."""
        jm = self.model
        s, x = self._context(t, y, probe)
        h, d2 = jm.plugin.update_discrete(jm.params, s, {k: v.copy() for k, v in x.items()}, d)
        y2 = y.copy()
        y2[jm.nq + jm.nv :] = jm.layout.pack(h)
        return y2, d2

    def same_dynamics(self, d1: dict, d2: dict) -> bool:
        """True if the right-hand side is the same under discrete states ``d1`` and ``d2``
        (the plugin's :meth:`~histmuscle.muscles.base.MuscleModel.dynamics_discrete` views
        agree): an update between them needs no solver restart."""
        v1, v2 = self.model.plugin.dynamics_discrete(d1), self.model.plugin.dynamics_discrete(d2)
        return v1.keys() == v2.keys() and all(np.array_equal(v1[k], v2[k]) for k in v1)

    # -- events ----------------------------------------------------------------------------------
    def com(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (3,) m and its velocity (3,) m/s at state ``y``."""
        jm = self.model
        com = pin.centerOfMass(jm.pin_model, self.data, y[: jm.nq], y[jm.nq : jm.nq + jm.nv])
        return np.array(com), np.array(self.data.vcom[0])

    def _watched(self, y: np.ndarray) -> tuple[float, float, float]:
        """Total vertical GRF (N), COM height (m) and vertical COM velocity (m/s) at ``y``; the
        last result is cached (every watched event asks for the same state)."""
        c = self._watched_cache
        if c is not None and np.array_equal(c[0], y):
            return c[1]
        jm = self.model
        q, v = y[: jm.nq], y[jm.nq : jm.nq + jm.nv]
        cs = contact_dynamics(jm.contact, jm.pin_model, self.data, q, v)
        com, vcom = self.com(y)
        out = (float(cs.forces[:, 1].sum()), float(com[1]), float(vcom[1]))
        self._watched_cache = (np.array(y, dtype=float, copy=True), out)
        return out

    def events(
        self, stop_at_apex: bool, probe: Probe | None = None, collapse_below_m: float | None = None
    ) -> list[Callable[[float, np.ndarray, dict], float]]:
        """[take-off, apex(, collapse)] watched event functions for
        :func:`~histmuscle.simulate.hybrid.integrate_hybrid` (``probe``: GRF and COM from an
        engine, :data:`Probe`). ``collapse_below_m``: a terminal event when the COM falls
        below this height (m): a candidate that collapses stops there instead of grinding
        through the impact on its joint limits."""
        watched = self._watched if probe is None else (lambda y: probe(y)[2:])
        floor = -np.inf if collapse_below_m is None else float(collapse_below_m)

        def row(i: int, terminal: bool) -> Callable[[float, np.ndarray, dict], float]:
            def g(t: float, y: np.ndarray, d: dict) -> float:
                grf, com_y, vcom_y = watched(y)
                return float(watched_event_values(NUMPY, grf, com_y, vcom_y, floor)[i])

            g.direction, g.terminal = -1, terminal  # type: ignore[attr-defined]
            return g

        rows = [row(0, False), row(1, stop_at_apex), row(2, True)]
        return rows if collapse_below_m is not None else rows[:2]

    # -- initial state -------------------------------------------------------------------------
    def initial_state(
        self, q0: np.ndarray, v0: np.ndarray | None = None, activation: np.ndarray | None = None
    ) -> tuple[np.ndarray, dict]:
        """State with fibres in static equilibrium at ``activation`` (default: u(0))."""
        jm = self.model
        v0 = np.zeros(jm.nv) if v0 is None else np.asarray(v0, float)
        a0 = (
            np.clip(self.excitation(0.0), 0.0, 1.0)
            if activation is None
            else np.asarray(activation, float)
        )
        L, _ = mtu_lengths_and_velocities(jm.paths, self.data, q0, v0)
        lm = static_fibre_length(jm.params, L, a0)
        x = {"activation": a0, "fibre_length": lm, **jm.plugin.initial_history(jm.n_mtu)}
        y0 = np.concatenate([q0, v0, jm.layout.pack(x)])
        return y0, jm.plugin.initial_discrete(jm.n_mtu)
