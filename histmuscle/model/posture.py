"""Passive joint properties and the initial standing posture of the jumper.

:func:`standing_posture` finds a static, slightly flexed standing posture in equilibrium on the
contact model together with the muscle activations that hold it:

- posture unknowns (both legs alike): trunk height ``ty``, trunk pitch ``rz``, midfoot and toe
  angles and the hindfoot pitch ``p`` (``ankle = p - (rz + hip + knee)``); hip and knee
  flexion are given, ``tx = 0``;
- activation unknowns: one per muscle group (13), shared by both legs, as the excitation
  pattern shares them; bounds [0.01, 1];
- equations: the generalised forces balance, ``R^T F(a) + J_c^T f_c + tau_passive = g(q)``
  (vertical and pitch of the base, and the five joints of a leg), the COM a given distance in
  front of the ankle (so the centre of pressure is under the forefoot, not the heel, which
  the minimal-activation solution otherwise prefers), with every fibre in static
  equilibrium at its activation (:func:`histmuscle.muscles.base.static_fibre_length`);
- objective: minimal sum of squared MTU activations (SLSQP), then a minimum-norm Newton
  polish on the free variables so that the residual is at round-off level; both with the
  residual's Jacobian by finite differences, over the activations through the muscle torques
  only and all groups at once, every perturbed state's fibre equilibria in one batched
  bisection (:func:`_residual_jacobian`: 0.18-0.24 s per posture instead of 0.8-1.3 s, the
  same posture to 1e-12 rad and 1e-9 in activation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from histmuscle.blas import one_thread
from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import (
    ContactModel,
    ContactParams,
    ContactPointTable,
    contact_dynamics,
    contact_points_state,
)
from histmuscle.model.excitations import GROUPS
from histmuscle.model.paths import MusclePaths, load_muscle_table, moment_arms, mtu_lengths
from histmuscle.muscles.base import context, static_fibre_length
from histmuscle.muscles.params import MuscleParams
from histmuscle.resources import data_file

__all__ = ["JointPassive", "StandingPosture", "standing_posture", "MIN_ACTIVATION"]

_NP = 5  # posture unknowns: ty, rz, midfoot, toe, hindfoot pitch
MIN_ACTIVATION = 0.01
"""Lower bound of the standing activations (the usual excitation floor)."""
_LEG_JOINTS = ("hip", "knee", "ankle", "midfoot", "toe")

# ---------------------------------------------------------------------------------------------
# passive joint torques
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class JointPassive:
    """Passive torques of the leg joints (all joints about +z; rad, N m, s).

    Per joint (keys are joint names without the side suffix)::

        tau = k_lim (exp(-s (q - lower)) - exp(s (q - upper)))     soft limits
              - k_spring (q - rest) - c qdot                        spring, damping

    Soft limits (our choice, documented): ``k_lim = 1 N m`` at the limit, ``s = 30 /rad``, so
    the torque is negligible 0.1 rad inside the range (0.05 N m), 20 N m at 0.1 rad and 400 N m
    at 0.2 rad beyond it (exponential limit form of Riener & Edrich 1999 / Anderson & Pandy
    1999). Ranges: hip -0.35..2.09 (20 deg extension .. 120 deg flexion), knee -2.09..0 (no
    hyperextension), ankle -0.87..0.52 (50 deg plantar- .. 30 deg dorsiflexion), midfoot
    -0.35..0.35 (URDF), toe -0.52..1.05 (MTP 30 deg plantar- .. 60 deg dorsiflexion).
    Springs: the arch (midfoot, 200 N m/rad: about 0.05 rad of deflection in standing) and the
    MTP joint (toe, 30 N m/rad) stand for the plantar fascia and ligaments no MTU represents.
    Damping: 0.1 N m s/rad (hip, knee, ankle), 0.05 (midfoot, toe): "a little", for
    well-conditioned light foot segments.
    """

    lower_rad: dict[str, float] = field(
        default_factory=lambda: dict(zip(_LEG_JOINTS, (-0.35, -2.09, -0.87, -0.35, -0.52)))
    )
    upper_rad: dict[str, float] = field(
        default_factory=lambda: dict(zip(_LEG_JOINTS, (2.09, 0.0, 0.52, 0.35, 1.05)))
    )
    limit_torque_Nm: float = 1.0
    limit_sharpness_per_rad: float = 30.0
    spring_Nm_per_rad: dict[str, float] = field(
        default_factory=lambda: dict(zip(_LEG_JOINTS, (0.0, 0.0, 0.0, 200.0, 30.0)))
    )
    damping_Nms_per_rad: dict[str, float] = field(
        default_factory=lambda: dict(zip(_LEG_JOINTS, (0.1, 0.1, 0.1, 0.05, 0.05)))
    )

    def arrays(self, body: Body) -> tuple[np.ndarray, ...]:
        """(index, lower, upper, k_spring, damping) arrays over the body's leg joints."""
        idx, lo, hi, ks, c = [], [], [], [], []
        for i, name in enumerate(body.coordinate_names):
            base = name.rsplit("_", 1)[0]
            if base in self.lower_rad:
                idx.append(i)
                lo.append(self.lower_rad[base])
                hi.append(self.upper_rad[base])
                ks.append(self.spring_Nm_per_rad[base])
                c.append(self.damping_Nms_per_rad[base])
        return tuple(
            np.array(a, dtype=float if k else np.intp) for k, a in enumerate((idx, lo, hi, ks, c))
        )

    def joint_torques(
        self, m: MathNamespace, arrays: tuple[np.ndarray, ...], q_joint: Any, v_joint: Any
    ) -> Any:
        """The formula above on the leg joints ``arrays[0]`` (from :meth:`arrays`), for the
        joint angles ``q_joint`` and rates ``v_joint`` at those indices (numpy or CasADi)."""
        _, lo, hi, ks, c = arrays
        s = self.limit_sharpness_per_rad
        lim = self.limit_torque_Nm * (
            m.exp(-s * (q_joint - m.const(lo))) - m.exp(s * (q_joint - m.const(hi)))
        )
        return lim - m.const(ks) * q_joint - m.const(c) * v_joint

    def torques(
        self,
        body: Body,
        q: Any,
        v: Any,
        m: MathNamespace = NUMPY,
        arrays: tuple[np.ndarray, ...] | None = None,
    ) -> Any:
        """Passive generalised torques (nv,), N m, at ``(q, v)`` (zero on the base); numpy
        arrays, or CasADi SX symbols with ``m = casadi_namespace()``. ``arrays``:
        :meth:`arrays` of ``body``, computed once by callers on a hot path."""
        arrays = self.arrays(body) if arrays is None else arrays
        if m is NUMPY:
            idx: Any = arrays[0]
            tau = np.zeros(body.nv)
            q, v = np.asarray(q), np.asarray(v)
        else:
            import casadi as ca

            idx = [int(i) for i in arrays[0]]
            tau = ca.SX.zeros(body.nv)
        tau[idx] = self.joint_torques(m, arrays, q[idx], v[idx])
        return tau


@dataclass(frozen=True, eq=False)
class StandingPosture:
    """A static posture in equilibrium and the activations that hold it.

    Attributes: ``q`` (nq,) m/rad; ``activation`` (n_mtu,); ``group_activation`` {group: a};
    ``fibre_length`` (n_mtu,) normalised by l_opt; ``com_y_m`` COM height, m;
    ``residual`` the largest generalised-force imbalance, N or N m; ``vertical_grf_N``.
    """

    q: np.ndarray
    activation: np.ndarray
    group_activation: dict[str, float]
    fibre_length: np.ndarray
    com_y_m: float
    residual: float
    vertical_grf_N: float
    info: dict = field(default_factory=dict)


class _Statics:
    def __init__(
        self,
        hip: float,
        knee: float,
        com_forward: float,
        body: Body,
        passive: JointPassive,
        contact_params: ContactParams | None,
    ) -> None:
        self.body, self.model = body, body.model
        self.data = body.new_data()
        self.table = load_muscle_table()
        t = self.table
        self.paths = MusclePaths(body, t)
        self.params = MuscleParams(
            t.names, t.fmax_N, t.l_opt_m, t.tendon_slack_m, t.pennation_rad, t.vmax_lopt_per_s
        )
        self.cm = ContactModel(
            self.model,
            ContactPointTable.from_csv(data_file("jumper_contact_points.csv")),
            contact_params
            if contact_params is not None
            else ContactParams.from_json(data_file("contact_default.json")),
        )
        self.passive = passive
        self._pj = passive.arrays(body)
        self.hip, self.knee = hip, knee
        self.com_forward = com_forward
        self.ankle = body.joint_id("ankle_r")
        self.gidx = np.array([GROUPS.index(g) for g in t.groups])
        self.gcount = np.bincount(self.gidx, minlength=len(GROUPS)).astype(float)
        ci = body.coordinate_index
        self.eq = [ci("trunk_ty"), ci("trunk_rz"), *(ci(f"{j}_r") for j in _LEG_JOINTS)]

    def q_of(self, z: np.ndarray) -> np.ndarray:
        ci = self.body.coordinate_index
        q = np.zeros(self.body.nq)
        q[ci("trunk_ty")], q[ci("trunk_rz")] = z[0], z[1]
        for s in ("r", "l"):
            q[ci(f"hip_{s}")] = self.hip
            q[ci(f"knee_{s}")] = self.knee
            q[ci(f"ankle_{s}")] = -(z[1] + self.hip + self.knee) + z[4]
            q[ci(f"midfoot_{s}")] = z[2]
            q[ci(f"toe_{s}")] = z[3]
        return q

    def forces(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = self.q_of(z)
        F, lm = self.tendon_forces(mtu_lengths(self.paths, self.data, q), z[_NP:][self.gidx])
        return q, F, lm

    def tendon_forces(self, L: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tendon force (N) and normalised fibre length of each MTU in static equilibrium at
        MTU lengths ``L`` (m) and activations ``a``."""
        lm = static_fibre_length(self.params, L, a)
        s = context(NUMPY, self.params, 0.0, L, 0.0, a, lm)
        return s.fibre_force * s.cos_pennation * self.params.fmax_N, lm

    def residual_full(self, z: np.ndarray) -> np.ndarray:
        q, F, _ = self.forces(z)
        return self.torque_imbalance(q, F)

    def torque_imbalance(self, q: np.ndarray, F: np.ndarray) -> np.ndarray:
        """Generalised forces at rest in posture ``q`` with tendon forces ``F`` (N): muscles,
        contact and passive joints minus gravity (RNEA at zero velocity)."""
        v = np.zeros(self.body.nv)
        tau = moment_arms(self.paths, self.data, q).T @ F
        tau += contact_dynamics(self.cm, self.model, self.data, q, v).generalized
        tau += self.passive.torques(self.body, q, v, arrays=self._pj)
        return tau - pin.rnea(self.model, self.data, q, v, v)

    def com_offset(self, q: np.ndarray) -> float:
        """COM x minus right ankle x, m."""
        com = pin.centerOfMass(self.model, self.data, q)
        return float(com[0] - self.data.oMi[self.ankle].translation[0])

    def residual_at(self, q: np.ndarray, F: np.ndarray) -> np.ndarray:
        """The scaled equations: the equilibrium rows (per 100 N or N m) and the COM offset
        from its target (per cm)."""
        r = self.torque_imbalance(q, F)[self.eq] / 100.0
        return np.append(r, (self.com_offset(q) - self.com_forward) * 100.0)

    def residual(self, z: np.ndarray) -> np.ndarray:
        q, F, _ = self.forces(z)
        return self.residual_at(q, F)


def _residual_jacobian(
    st: _Statics, z: np.ndarray, h: float = 1e-7, central: bool = True
) -> np.ndarray:
    """d residual / dz by finite differences (central, or forward: half the cost, enough for
    SLSQP's search; the Newton polish uses central differences). Over the posture unknowns,
    of the whole residual; over the activations, through the muscle torques R^T F alone, all
    groups perturbed at once (each MTU is in one group, and an activation moves only its own
    MTUs' forces; the COM offset, contact, passive and gravity terms do not depend on it).
    Every perturbed state's fibre equilibria are solved in one batched bisection."""
    a = z[_NP:][st.gidx]
    signs = (1.0, -1.0) if central else (1.0,)
    qs = []
    for j in range(_NP):
        for sign in signs:
            zz = z.copy()
            zz[j] += sign * h
            qs.append(st.q_of(zz))
    qs.append(st.q_of(z))  # last: the point itself
    L = np.array([mtu_lengths(st.paths, st.data, q) for q in qs])
    # rows: every posture at a; then the point at a + s h for each sign
    F, _ = st.tendon_forces(
        np.vstack([L, np.repeat(L[-1:], len(signs), axis=0)]),
        np.vstack([np.broadcast_to(a, L.shape)] + [a + sign * h for sign in signs]),
    )
    n = len(qs)
    if central:
        r = [st.residual_at(q, f) for q, f in zip(qs[:-1], F, strict=False)]
        Jq = np.column_stack([(r[2 * j] - r[2 * j + 1]) / (2.0 * h) for j in range(_NP)])
        dF = (F[n] - F[n + 1]) / (2.0 * h)  # per MTU, N per unit activation
    else:
        r = [st.residual_at(q, f) for q, f in zip(qs, F, strict=False)]
        Jq = np.column_stack([(r[j] - r[-1]) / h for j in range(_NP)])
        dF = (F[n] - F[n - 1]) / h
    by_group = np.zeros((st.gidx.size, st.gcount.size))
    by_group[np.arange(st.gidx.size), st.gidx] = dF
    R = moment_arms(st.paths, st.data, qs[-1])  # (n_mtu, nv)
    Ja = np.vstack([(R.T @ by_group)[st.eq] / 100.0, np.zeros((1, st.gcount.size))])
    return np.hstack([Jq, Ja])


@lru_cache(maxsize=8)
def _solve(
    hip: float, knee: float, com_forward: float, passive: JointPassive | None
) -> StandingPosture:
    body = load_body()
    passive = passive if passive is not None else JointPassive()
    st = _Statics(hip, knee, com_forward, body, passive, None)
    ng = len(GROUPS)
    # initial height: soles 3 mm into the ground
    z0 = np.concatenate([np.zeros(_NP), np.full(ng, 0.05)])
    from scipy.optimize import brentq

    z0[1] = brentq(
        lambda rz: st.com_offset(st.q_of(np.r_[0.0, rz, z0[2:]])) - com_forward, -0.6, 0.6
    )
    q = st.q_of(z0)
    pos, _ = contact_points_state(st.cm, st.model, st.data, q, np.zeros(body.nv))
    z0[0] = -pos[:, 1].min() - 0.003
    lb = np.r_[z0[0] - 0.05, -0.6, -0.3, -0.5, -0.3, np.full(ng, MIN_ACTIVATION)]
    ub = np.r_[z0[0] + 0.05, 0.6, 0.3, 0.5, 0.3, np.ones(ng)]
    w = st.gcount

    with one_thread():  # the posture, and every jump from it, the same on any machine
        res = minimize(
            lambda z: float(np.sum(w * z[_NP:] ** 2)),
            z0,
            jac=lambda z: np.r_[np.zeros(_NP), 2 * w * z[_NP:]],
            constraints=[
                {
                    "type": "eq",
                    "fun": st.residual,
                    "jac": lambda z: _residual_jacobian(st, z, central=False),
                }
            ],
            bounds=list(zip(lb, ub, strict=True)),
            method="SLSQP",
            options={"maxiter": 300, "ftol": 1e-12},
        )
        z = np.clip(res.x, lb, ub)
        # polish: minimum-norm Newton on the variables off their bounds
        free = np.r_[np.ones(_NP, bool), z[_NP:] > MIN_ACTIVATION + 1e-6]
        for _ in range(20):
            r = st.residual(z)
            if np.max(np.abs(r)) < 1e-12:
                break
            J = _residual_jacobian(st, z)[:, free]
            z[free] -= np.linalg.lstsq(J, r, rcond=None)[0]
    r_full = st.residual_full(z)
    resid = float(np.max(np.abs(np.delete(r_full, body.coordinate_index("trunk_tx")))))
    if resid > 1e-6 or np.any(z[_NP:] < MIN_ACTIVATION - 1e-9) or np.any(z[_NP:] > 1.0):
        raise RuntimeError(f"standing posture not found (residual {resid:.3g}; {res.message})")
    q, F, lm = st.forces(z)
    com = pin.centerOfMass(st.model, st.data, q)
    cs = contact_dynamics(st.cm, st.model, st.data, q, np.zeros(body.nv))
    ga = {g: float(z[_NP + i]) for i, g in enumerate(GROUPS)}
    return StandingPosture(
        q=q,
        activation=z[_NP:][st.gidx].copy(),
        group_activation=ga,
        fibre_length=lm,
        com_y_m=float(com[1]),
        residual=resid,
        vertical_grf_N=float(cs.forces[:, 1].sum()),
        info={"slsqp": res.message, "objective": float(res.fun), "tendon_force_N": F},
    )


def standing_posture(
    hip_flexion_rad: float = 0.15,
    knee_flexion_rad: float = 0.2,
    com_forward_of_ankle_m: float = 0.04,
    passive: JointPassive | None = None,
) -> StandingPosture:
    """Static standing posture in equilibrium on the contact model, with its activations.

    ``hip_flexion_rad`` (> 0 flexes) and ``knee_flexion_rad`` (> 0 flexes; the knee coordinate
    is negative in flexion) set the posture; ``com_forward_of_ankle_m`` places the COM (and so
    the centre of pressure) in front of the ankle, as in quiet standing (~4-5 cm); the rest is
    solved (module docstring). Cached per arguments. RuntimeError if no equilibrium within
    the activation bounds is found.
    """
    return _solve(
        float(hip_flexion_rad), -float(knee_flexion_rad), float(com_forward_of_ankle_m), passive
    )
