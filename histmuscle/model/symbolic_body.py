"""A symbolic (CasADi SX) planar multibody generated from a ``pin.Model``.

Nothing is typed by hand: the kinematic tree, the joint placements (``model.jointPlacements``
and the internal placements of composite joints), the joint types, the inertias
(``model.inertias``) and the frames (``model.frames``) are read from the Pinocchio model, so
the collocation solver integrates exactly the model of the forward simulator.

Planar assumption (checked, ValueError otherwise): every joint is a prismatic x/y or a
revolute z joint (alone or inside a composite joint, like the jumper's PX-PY-RZ root), and
every joint placement is a rotation about z plus a translation. Motion is then confined to
the x-y plane; z coordinates are constants. Only the in-plane parts of the inertias (mass, the
x-y centre-of-mass offset, ``I_zz`` about the centre of mass) enter the in-plane dynamics, and
the ``z`` rows of Pinocchio's results are reproduced for positions (constant ``z``) only.

The dynamics are a planar recursive Newton-Euler pass in world coordinates (gravity as a
base acceleration), so the collocation can impose ``rnea(q, v, a) = tau`` (implicit
dynamics); the mass matrix is its exact Jacobian in ``a`` and the nonlinear effects are
``rnea(q, v, 0)``. Units: SI (m, rad, kg, N, N m, s); ``q`` (nq,), ``v = dq/dt`` (nv,) since
nq = nv for the supported joints.

Typical use::

    sb = SymbolicBody(load_body())
    tau = sb.rnea(q, v, a)                       # casadi.Function (SX inside)
    cf = sb.contact_functions(contact_model)     # positions, velocities, forces, J^T f
    L = sb.mtu_lengths(muscle_paths)             # exact MTU lengths (SX of sb.q_symbol)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from histmuscle.maths import casadi_namespace
from histmuscle.model.body import Body
from histmuscle.model.contact import ContactModel, element_forces
from histmuscle.model.paths import MusclePaths

__all__ = ["SymbolicBody", "SymbolicContact", "ElementaryJoint", "planar_angle"]

_PLANAR_TOL = 1e-12
_SUPPORTED = ("JointModelPX", "JointModelPY", "JointModelRZ")


def _truncated_powers(th: ca.SX, knots: np.ndarray) -> tuple[ca.SX, list[ca.SX]]:
    """``th - knots[0]`` and ``max(th - knot, 0)^3`` at each interior knot: the basis of
    :func:`_spline_expr`, shared by every spline on these knots and ``th``."""
    return th - knots[0], [ca.fmax(th - k, 0.0) ** 3 for k in knots[1:-1]]


def _spline_expr(powers: tuple[ca.SX, list[ca.SX]], knots: np.ndarray, coef: np.ndarray) -> ca.SX:
    """The piecewise cubic of :class:`~histmuscle.model.paths.MusclePaths` (coef (4,
    n_intervals): a, b, c, d in powers of ``th - knot``; the first/last cubic extended outside
    the knots) in the truncated-power basis of :func:`_truncated_powers`: the first cubic plus
    the jump of d at each interior knot times max(th - knot, 0)^3. Exact for a C2 spline (FMM
    splines are; checked); the powers are shared by the 8 knee splines of a leg, where the
    piecewise form evaluated all 16 cubics of each spline: the MTU velocities take half the
    operations. Its rounding against the piecewise form over the knee's range: 1e-13 m,
    1e-12 m/rad (tested)."""
    h0, cubes = powers
    a, b, c, d = coef
    w = np.diff(knots)[:-1]  # each cubic continues the one before in value, slope, curvature
    ahead = np.array(
        [
            a[:-1] + w * (b[:-1] + w * (c[:-1] + w * d[:-1])),
            b[:-1] + w * (2.0 * c[:-1] + 3.0 * w * d[:-1]),
            c[:-1] + 3.0 * w * d[:-1],
        ]
    )
    if not np.allclose(ahead, [a[1:], b[1:], c[1:]], rtol=1e-9, atol=1e-12):
        raise ValueError("moving-point spline is not twice continuously differentiable")
    out = a[0] + h0 * (b[0] + h0 * (c[0] + h0 * d[0]))
    for j, cube in enumerate(cubes, start=1):
        out = out + (d[j] - d[j - 1]) * cube
    return out


def planar_angle(rotation: np.ndarray, what: str) -> float:
    """Angle (rad) of a 3x3 rotation about z; ValueError naming ``what`` if it is not one."""
    r = np.asarray(rotation, dtype=float)
    off = np.array([r[0, 2], r[1, 2], r[2, 0], r[2, 1], r[2, 2] - 1.0])
    if np.max(np.abs(off)) > _PLANAR_TOL:
        raise ValueError(f"{what}: rotation is not about z (planar model required):\n{r}")
    return float(np.arctan2(r[1, 0], r[0, 0]))


@dataclass(frozen=True)
class ElementaryJoint:
    """One 1-DOF joint of the flattened tree (composite joints are split into their parts).

    Attributes:
        kind: ``"PX"``, ``"PY"`` or ``"RZ"``.
        parent: index of the parent elementary joint, -1 for the world.
        angle_rad: rotation of the placement (in the parent's frame) about z, rad.
        translation_m: translation of the placement (in the parent's frame), (3,) m.
        iq: index of the coordinate in q and v.
        pin_joint: the Pinocchio joint whose last part this is (it carries that joint's
            inertia), or 0 for an inner part of a composite joint (massless).
    """

    kind: str
    parent: int
    angle_rad: float
    translation_m: np.ndarray
    iq: int
    pin_joint: int


def _flatten(model: pin.Model) -> tuple[list[ElementaryJoint], dict[int, int]]:
    """Elementary joints in tree order and the map Pinocchio joint id -> last part."""
    elems: list[ElementaryJoint] = []
    last: dict[int, int] = {0: -1}
    if model.nq != model.nv:
        raise ValueError(f"nq = {model.nq} != nv = {model.nv}: unsupported joint types")
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        name = model.names[jid]
        parent = last[int(model.parents[jid])]
        outer = model.jointPlacements[jid]
        if jm.shortname() == "JointModelComposite":
            comp = jm.extract()
            parts = [(comp.joints[k], comp.jointPlacements[k]) for k in range(len(comp.joints))]
            # the composite's own placement precedes its first part
            parts[0] = (parts[0][0], outer * parts[0][1])
        else:
            parts = [(jm, outer)]
        iq = int(jm.idx_q)
        for k, (part, placement) in enumerate(parts):
            kind = part.shortname()
            if kind not in _SUPPORTED:
                raise ValueError(
                    f"joint {name!r}: type {kind} is not supported by the planar symbolic "
                    f"model (supported: {', '.join(_SUPPORTED)}, and composites of them)"
                )
            angle = planar_angle(placement.rotation, f"placement of joint {name!r}")
            is_last = k == len(parts) - 1
            elems.append(
                ElementaryJoint(
                    kind=kind.removeprefix("JointModel"),
                    parent=parent,
                    angle_rad=angle,
                    translation_m=np.array(placement.translation, dtype=float),
                    iq=iq + k,
                    pin_joint=jid if is_last else 0,
                )
            )
            parent = len(elems) - 1
        last[jid] = parent
    return elems, last


def _cross2(w: ca.SX, r: tuple[ca.SX, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """(scalar angular velocity about z) x (2-D vector)."""
    return -w * r[1], w * r[0]


def _cross_z(r: tuple[ca.SX, ca.SX], f: tuple[ca.SX, ca.SX]) -> ca.SX:
    """z component of r x f for in-plane vectors."""
    return r[0] * f[1] - r[1] * f[0]


def _rot(c: ca.SX, s: ca.SX, x: float | ca.SX, y: float | ca.SX) -> tuple[ca.SX, ca.SX]:
    return c * x - s * y, s * x + c * y


@dataclass
class _Kinematics:
    """Per elementary joint: angle, cos, sin, origin (x, y), z constant; velocities etc."""

    theta: list[ca.SX] = field(default_factory=list)
    cos: list[ca.SX] = field(default_factory=list)
    sin: list[ca.SX] = field(default_factory=list)
    pos: list[tuple[ca.SX, ca.SX]] = field(default_factory=list)
    z: list[float] = field(default_factory=list)
    omega: list[ca.SX] = field(default_factory=list)
    vel: list[tuple[ca.SX, ca.SX]] = field(default_factory=list)
    alpha: list[ca.SX] = field(default_factory=list)
    acc: list[tuple[ca.SX, ca.SX]] = field(default_factory=list)
    axis: list[tuple[ca.SX, ca.SX] | None] = field(default_factory=list)


@dataclass(frozen=True)
class SymbolicContact:
    """CasADi functions of a :class:`ContactModel`'s elements (table order, world frame).

    Attributes:
        points: ``(q, v) -> (positions (n, 3) m, velocities (n, 3) m/s)``.
        forces: ``(q, v) -> (forces (n, 3) N on the body, generalised forces J^T f (nv,))``.
        generalized: ``(q, f) -> J^T f`` for given element forces ``f`` (n, 3) N.
    """

    points: ca.Function
    forces: ca.Function
    generalized: ca.Function
    n_points: int


class SymbolicBody:
    """Symbolic planar model of ``body`` (see the module docstring). Built once (~0.1 s).

    Attributes (all ``casadi.Function`` on SX graphs, callable with DM/numpy, SX or MX):
        forward_kinematics: ``q -> (angles (nj,), positions (nj, 3))`` of the Pinocchio joints
            1..njoints-1 (joint frames, world; angle about z, rad; m).
        frame_kinematics: ``q -> (angles (nf,), positions (nf, 3))`` of all ``model.frames``.
        center_of_mass: ``q -> com (3,)`` m; center_of_mass_velocity: ``(q, v) -> (3,)`` m/s.
        rnea: ``(q, v, a) -> tau`` (nv,), N or N m (inverse dynamics, gravity included).
        mass_matrix: ``q -> M`` (nv, nv); nonlinear_effects: ``(q, v) -> h`` (Coriolis,
            centrifugal and gravity); gravity_torques: ``q -> g``.
        forward_dynamics: ``(q, v, tau) -> a`` by a linear solve of ``M a = tau - h`` (MX;
            for checks and simulation; collocation should impose ``rnea = tau`` instead).
        build_time_s: wall time of the construction.
    """

    def __init__(self, body: Body) -> None:
        t0 = time.perf_counter()
        self.body = body
        model = body.model
        self.model = model
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        self.elements, self._last = _flatten(model)
        if len(self.elements) != self.nv:
            raise ValueError(f"{len(self.elements)} elementary joints for nv = {self.nv}")
        g = np.array(model.gravity.linear, dtype=float)
        if abs(g[2]) > 0.0 or np.max(np.abs(model.gravity.angular)) > 0.0:
            raise ValueError(f"gravity must lie in the x-y plane, got {model.gravity}")
        self.gravity = g
        self._masses = [float(model.inertias[j].mass) for j in range(model.njoints)]
        self._levers = [
            np.array(model.inertias[j].lever, dtype=float) for j in range(model.njoints)
        ]
        # rotational inertia about the centre of mass, z component (in-plane dynamics)
        self._izz = [float(model.inertias[j].inertia[2, 2]) for j in range(model.njoints)]
        self.total_mass = float(sum(self._masses))

        q = ca.SX.sym("q", self.nq)
        v = ca.SX.sym("v", self.nv)
        a = ca.SX.sym("a", self.nv)
        self._q, self._v = q, v
        zero = ca.SX.zeros(self.nv)
        kin = self._kinematics(q, v, a, with_gravity=True)
        tau = self._rnea_backward(kin)
        kin0 = self._kinematics(q, zero, a, with_gravity=False)
        mass = ca.jacobian(self._rnea_backward(kin0), a)
        kin_h = self._kinematics(q, v, zero, with_gravity=True)
        h = self._rnea_backward(kin_h)
        kin_g = self._kinematics(q, zero, zero, with_gravity=True)
        grav = self._rnea_backward(kin_g)

        self.rnea = ca.Function("rnea", [q, v, a], [tau], ["q", "v", "a"], ["tau"])
        self.mass_matrix = ca.Function("mass_matrix", [q], [mass], ["q"], ["M"])
        self.nonlinear_effects = ca.Function("nonlinear_effects", [q, v], [h], ["q", "v"], ["h"])
        self.gravity_torques = ca.Function("gravity_torques", [q], [grav], ["q"], ["g"])

        # joint and frame placements
        jang, jpos = [], []
        for jid in range(1, model.njoints):
            e = self._last[jid]
            jang.append(kin.theta[e])
            jpos.append(ca.horzcat(kin.pos[e][0], kin.pos[e][1], kin.z[e]))
        self.forward_kinematics = ca.Function(
            "forward_kinematics",
            [q],
            [ca.vertcat(*jang), ca.vertcat(*jpos)],
            ["q"],
            ["angles", "positions"],
        )
        self._kin = kin
        fang, fpos = [], []
        self._frame_angle: list[float | None] = []
        for fid, frame in enumerate(model.frames):
            try:
                phi: float | None = planar_angle(frame.placement.rotation, f"frame {frame.name}")
            except ValueError:
                phi = None  # a non-planar frame orientation: positions still exact
            self._frame_angle.append(phi)
            theta, p = self._frame_point(fid, np.zeros(3))
            fang.append(theta + (phi if phi is not None else np.nan))
            fpos.append(p.T)
        self.frame_kinematics = ca.Function(
            "frame_kinematics",
            [q],
            [ca.vertcat(*fang), ca.vertcat(*fpos)],
            ["q"],
            ["angles", "positions"],
        )

        # centre of mass
        com_xy = [0.0, 0.0]
        com_z = 0.0
        for e, el in enumerate(self.elements):
            j = el.pin_joint
            if j == 0 or self._masses[j] == 0.0:
                continue
            m_j, c = self._masses[j], self._levers[j]
            cx, cy = _rot(kin.cos[e], kin.sin[e], c[0], c[1])
            com_xy[0] = com_xy[0] + m_j * (kin.pos[e][0] + cx)
            com_xy[1] = com_xy[1] + m_j * (kin.pos[e][1] + cy)
            com_z += m_j * (kin.z[e] + c[2])
        com = ca.vertcat(com_xy[0], com_xy[1], com_z) / self.total_mass
        self.center_of_mass = ca.Function("center_of_mass", [q], [com], ["q"], ["com"])
        self.center_of_mass_velocity = ca.Function(
            "center_of_mass_velocity", [q, v], [ca.jtimes(com, q, v)], ["q", "v"], ["vcom"]
        )

        qm, vm, tm = ca.MX.sym("q", self.nq), ca.MX.sym("v", self.nv), ca.MX.sym("tau", self.nv)
        acc = ca.solve(self.mass_matrix(qm), tm - self.nonlinear_effects(qm, vm))
        self.forward_dynamics = ca.Function(
            "forward_dynamics", [qm, vm, tm], [acc], ["q", "v", "tau"], ["a"]
        )
        self._point_functions: dict[int, tuple[ca.Function, ca.Function]] = {}
        self.build_time_s = time.perf_counter() - t0

    # -- construction ---------------------------------------------------------------------

    def _kinematics(self, q: ca.SX, v: ca.SX, a: ca.SX, with_gravity: bool) -> _Kinematics:
        """Forward pass: placements, velocities and accelerations of every joint origin."""
        k = _Kinematics()
        g = self.gravity if with_gravity else np.zeros(3)
        for el in self.elements:
            if el.parent < 0:
                th0, c0, s0 = 0.0, 1.0, 0.0
                p0: tuple = (0.0, 0.0)
                z0 = 0.0
                w0, v0, al0 = 0.0, (0.0, 0.0), 0.0
                a0: tuple = (-g[0], -g[1])  # gravity as an upward base acceleration
            else:
                i = el.parent
                th0, c0, s0, p0, z0 = k.theta[i], k.cos[i], k.sin[i], k.pos[i], k.z[i]
                w0, v0, al0, a0 = k.omega[i], k.vel[i], k.alpha[i], k.acc[i]
            t = el.translation_m
            tx, ty = _rot(c0, s0, t[0], t[1])
            th = th0 + el.angle_rad
            qi, vi, ai = q[el.iq], v[el.iq], a[el.iq]
            axis = None
            if el.kind == "RZ":
                th = th + qi
                r = (tx, ty)
            else:
                phi = th0 + el.angle_rad
                if isinstance(phi, ca.SX):
                    ca_, sa_ = ca.cos(phi), ca.sin(phi)
                else:
                    ca_, sa_ = float(np.cos(phi)), float(np.sin(phi))
                ux, uy = (ca_, sa_) if el.kind == "PX" else (-sa_, ca_)
                axis = (ux, uy)
                r = (tx + ux * qi, ty + uy * qi)
            c, s = (ca.cos(th), ca.sin(th)) if isinstance(th, ca.SX) else (np.cos(th), np.sin(th))
            pos = (p0[0] + r[0], p0[1] + r[1])
            wr = _cross2(w0, r)
            vel = (v0[0] + wr[0], v0[1] + wr[1])
            ar = _cross2(al0, r)
            acc = (a0[0] + ar[0] - w0 * w0 * r[0], a0[1] + ar[1] - w0 * w0 * r[1])
            omega, alpha = w0, al0
            if el.kind == "RZ":
                omega = w0 + vi
                alpha = al0 + ai
            else:
                assert axis is not None
                cor = _cross2(w0, axis)
                vel = (vel[0] + axis[0] * vi, vel[1] + axis[1] * vi)
                acc = (
                    acc[0] + axis[0] * ai + 2.0 * cor[0] * vi,
                    acc[1] + axis[1] * ai + 2.0 * cor[1] * vi,
                )
            k.theta.append(th)
            k.cos.append(c)
            k.sin.append(s)
            k.pos.append(pos)
            k.z.append(float(z0 + t[2]))
            k.omega.append(omega)
            k.vel.append(vel)
            k.alpha.append(alpha)
            k.acc.append(acc)
            k.axis.append(axis)
        return k

    def _rnea_backward(self, k: _Kinematics) -> ca.SX:
        """Backward pass: body forces, accumulated to joint forces/moments, projected."""
        n = len(self.elements)
        fx: list = [0.0] * n
        fy: list = [0.0] * n
        mz: list = [0.0] * n  # moment about the joint origin
        for e, el in enumerate(self.elements):
            j = el.pin_joint
            if j == 0 or self._masses[j] == 0.0 and self._izz[j] == 0.0:
                continue
            m_j, c = self._masses[j], self._levers[j]
            rc = _rot(k.cos[e], k.sin[e], c[0], c[1])
            w = k.omega[e]
            al = k.alpha[e]
            arc = _cross2(al, rc)
            acx = k.acc[e][0] + arc[0] - w * w * rc[0]
            acy = k.acc[e][1] + arc[1] - w * w * rc[1]
            f = (m_j * acx, m_j * acy)
            fx[e] = f[0]
            fy[e] = f[1]
            mz[e] = self._izz[j] * al + _cross_z(rc, f)
        tau: list = [0.0] * n
        for e in range(n - 1, -1, -1):
            el = self.elements[e]
            if el.kind == "RZ":
                tau[el.iq] = mz[e]
            else:
                ax = k.axis[e]
                assert ax is not None
                tau[el.iq] = ax[0] * fx[e] + ax[1] * fy[e]
            p = el.parent
            if p >= 0:
                d = (k.pos[e][0] - k.pos[p][0], k.pos[e][1] - k.pos[p][1])
                mz[p] = mz[p] + mz[e] + _cross_z(d, (fx[e], fy[e]))
                fx[p] = fx[p] + fx[e]
                fy[p] = fy[p] + fy[e]
        return ca.vertcat(*tau)

    def _frame_point(self, frame_id: int, local_point: np.ndarray | ca.SX) -> tuple[Any, ca.SX]:
        """Angle of the frame's parent joint and world position (3,) of ``local_point``."""
        frame = self.model.frames[frame_id]
        j = int(frame.parentJoint)
        if isinstance(local_point, ca.SX):
            rf = frame.placement.rotation
            tf = frame.placement.translation
            pl = [tf[i] + sum(rf[i, c] * local_point[c] for c in range(3)) for i in range(3)]
        else:
            lp = frame.placement.act(np.asarray(local_point, dtype=float))
            pl = [float(x) for x in lp]
        if j == 0:
            return 0.0, ca.vertcat(*[ca.SX(x) for x in pl])
        e = self._last[j]
        k = self._kin
        x, y = _rot(k.cos[e], k.sin[e], pl[0], pl[1])
        return k.theta[e], ca.vertcat(k.pos[e][0] + x, k.pos[e][1] + y, k.z[e] + pl[2])

    # -- frames and points ------------------------------------------------------------------

    @property
    def dof_parents(self) -> list[int]:
        """Parent dof of each dof (-1 at the root): the elimination tree of the mass matrix."""
        par = [-1] * self.nv
        for el in self.elements:
            par[el.iq] = -1 if el.parent < 0 else self.elements[el.parent].iq
        return par

    def solve_mass_matrix(self, M: ca.SX, b: ca.SX) -> ca.SX:
        """``M^-1 b`` by the L^T D L factorisation with branch-induced sparsity
        (Featherstone 2008, *Rigid Body Dynamics Algorithms*, section 6.5): ``M[i, j]`` is
        non-zero only between a dof and its ancestors, so the factors have no fill-in and the
        symbolic solve costs O(n depth) instead of a dense QR's O(n^3) (whose derivatives
        dominated the compiled simulator's Jacobian). ``b`` may have several columns."""
        lam = self.dof_parents
        n = self.nv
        for i in range(n):
            if lam[i] >= i:
                raise ValueError("dofs are not ordered parents-first")
        H = [[M[i, j] for j in range(n)] for i in range(n)]
        for k in range(n - 1, -1, -1):
            i = lam[k]
            while i != -1:
                a = H[k][i] / H[k][k]
                j = i
                while j != -1:
                    H[i][j] = H[i][j] - a * H[k][j]
                    j = lam[j]
                H[k][i] = a
                i = lam[i]
        x = [b[i, :] for i in range(n)]
        for i in range(n - 1, -1, -1):  # L^T
            j = lam[i]
            while j != -1:
                x[j] = x[j] - H[i][j] * x[i]
                j = lam[j]
        x = [x[i] / H[i][i] for i in range(n)]  # D
        for i in range(n):  # L
            j = lam[i]
            while j != -1:
                x[i] = x[i] - H[i][j] * x[j]
                j = lam[j]
        return ca.vertcat(*x)

    def joint_point(self, joint_id: int, local_point: Sequence[Any]) -> ca.SX:
        """World position (3,) of a point given in the coordinates of Pinocchio joint
        ``joint_id``'s frame (numbers or SX), on the symbol ``self.q_symbol``."""
        if joint_id == 0:
            return ca.vertcat(*[ca.SX(x) for x in local_point])
        e = self._last[joint_id]
        k = self._kin
        x, y = _rot(k.cos[e], k.sin[e], local_point[0], local_point[1])
        return ca.vertcat(k.pos[e][0] + x, k.pos[e][1] + y, k.z[e] + local_point[2])

    def mtu_lengths(self, paths: MusclePaths, drop_root: bool = False) -> ca.SX:
        """MTU lengths (n_mtu,) m of ``paths`` (built on this body) as an SX expression of
        :attr:`q_symbol`: the same local path points and, for moving points, the same cubic
        splines of the joint angle as :class:`~histmuscle.model.paths.MusclePaths`; each
        length the sum of its segments' lengths (exact, not a fit).

        ``drop_root``: evaluate with the root joint's coordinates at zero (see below) so that
        the lengths do not depend on them structurally (sparser NLP derivatives). The forward
        simulator keeps them (False): its two legs' lengths are then computed by the same
        operations, bit for bit, and a symmetric jump stays symmetric to ~1e-9 (with the root
        dropped, rounding differences between the legs grew to 1e-3 rad/s by take-off)."""
        q = self.q_symbol
        local: list[list[Any]] = [list(map(float, p)) for p in paths.local_points]
        powers: dict[tuple[int, bytes], tuple[ca.SX, list[ca.SX]]] = {}
        for i, k in enumerate(paths.moving_index):
            nk = int(paths.moving_n_knots[i])
            knots = paths.moving_knots[i, :nk]
            key = (int(paths.moving_q[i]), knots.tobytes())
            if key not in powers:
                powers[key] = _truncated_powers(q[key[0]], knots)
            xy = [
                _spline_expr(powers[key], knots, paths.moving_coef[i, ax, :, : nk - 1])
                for ax in range(2)
            ]
            p = [xy[0], xy[1], float(paths.moving_z[i])]
            if not paths.moving_identity:
                rot, tr = paths.moving_rotation[i], paths.moving_translation[i]
                p = [tr[r] + sum(rot[r, c] * p[c] for c in range(3)) for r in range(3)]
            local[int(k)] = p
        world = [
            self.joint_point(paths.point_joints[paths.point_slot[k]], local[k])
            for k in range(paths.n_points)
        ]
        lengths = [ca.SX(0.0) for _ in range(paths.n_mtu)]
        for a, b, m in zip(
            paths.segment_start, paths.segment_end, paths.segment_muscle, strict=True
        ):
            d = world[int(b)] - world[int(a)]
            lengths[int(m)] = lengths[int(m)] + ca.norm_2(d)
        L = ca.vertcat(*lengths)
        # A length does not change when the whole body moves: with the one root joint (the
        # universe's only child, every path point beyond it) at zero, the same values do not
        # depend on the root's coordinates structurally either (sparser derivatives).
        model = self.model
        roots = [j for j in range(1, model.njoints) if model.parents[j] == 0]
        if (
            drop_root
            and len(roots) == 1
            and all(
                int(paths.point_joints[paths.point_slot[k]]) != 0 for k in range(paths.n_points)
            )
        ):
            jm = model.joints[roots[0]]
            L = ca.substitute(L, q[jm.idx_q : jm.idx_q + jm.nq], ca.SX.zeros(jm.nq))
        return L

    @property
    def q_symbol(self) -> ca.SX:
        """The configuration symbol (nq,) the stored kinematics are built on."""
        return self._q

    @property
    def v_symbol(self) -> ca.SX:
        """The velocity symbol (nv,) matching :attr:`q_symbol`."""
        return self._v

    def frame_index(self, frame: str | int) -> int:
        """Frame id of a name (link frames win over joints of the same name) or an id."""
        if isinstance(frame, str):
            return self.body.frame_id(frame)
        fid = int(frame)
        if not 0 <= fid < len(self.model.frames):
            raise KeyError(f"frame id {fid} out of range 0..{len(self.model.frames) - 1}")
        return fid

    def frame_point_functions(self, frame: str | int) -> tuple[ca.Function, ca.Function]:
        """``(q, p_local (3,)) -> p (3,)`` m and ``(q, v, p_local) -> dp/dt (3,)`` m/s.

        ``p_local`` is a point in the frame's own coordinates (m); built once per frame.
        """
        fid = self.frame_index(frame)
        if fid not in self._point_functions:
            lp = ca.SX.sym("p_local", 3)
            _, p = self._frame_point(fid, lp)
            pos = ca.Function(f"frame{fid}_point", [self._q, lp], [p], ["q", "p_local"], ["p"])
            vel = ca.Function(
                f"frame{fid}_point_velocity",
                [self._q, self._v, lp],
                [ca.jtimes(p, self._q, self._v)],
                ["q", "v", "p_local"],
                ["v_p"],
            )
            self._point_functions[fid] = (pos, vel)
        return self._point_functions[fid]

    def frame_position(
        self, frame: str | int, q: Any, local_point: Sequence[float] | None = None
    ) -> Any:
        """World position (3,) m of the frame origin, or of ``local_point`` (frame coords)."""
        lp = np.zeros(3) if local_point is None else np.asarray(local_point, dtype=float)
        return self.frame_point_functions(frame)[0](q, lp)

    def frame_velocity(
        self, frame: str | int, q: Any, v: Any, local_point: Sequence[float] | None = None
    ) -> Any:
        """World velocity (3,) m/s of the frame origin, or of ``local_point``."""
        lp = np.zeros(3) if local_point is None else np.asarray(local_point, dtype=float)
        return self.frame_point_functions(frame)[1](q, v, lp)

    def frame_angle(self, frame: str | int, q: Any) -> Any:
        """World orientation angle about z (rad) of a frame (planar frames only)."""
        fid = self.frame_index(frame)
        if self._frame_angle[fid] is None:
            raise ValueError(f"frame {self.model.frames[fid].name!r} is not rotated about z")
        return self.frame_kinematics(q)[0][fid]

    # -- contact ----------------------------------------------------------------------------

    def contact_functions(self, cm: ContactModel, planar_friction: bool = True) -> SymbolicContact:
        """CasADi functions of the elements of ``cm`` with the force law of ``contact.py``.

        The force law is :func:`histmuscle.model.contact.element_forces`, the same code the
        numpy simulator runs. With ``planar_friction`` (default) friction uses its exact
        one-dimensional form ``-mu f_n tanh(v_x / v_s)`` (z velocities are identically zero
        in this model), which is smooth at ``v_x = 0``; otherwise the isotropic form, whose
        derivative is undefined at zero slip.
        """
        q, v = self._q, self._v
        rows = []
        for i in range(cm.n_points):
            fid = cm.frame_ids[cm.point_frame[i]]
            rows.append(self._frame_point(fid, cm.local[i])[1].T)
        pos = ca.vertcat(*rows)  # (n, 3)
        vel = ca.reshape(ca.jtimes(ca.vec(pos), q, v), cm.n_points, 3)
        p = cm.params
        m = casadi_namespace()
        area = ca.DM(cm.area)
        depth, slip_z = p.ground_height_m - pos[:, 1], None if planar_friction else vel[:, 2]
        fn, fx, fz = element_forces(m, p, depth, -vel[:, 1], vel[:, 0], slip_z, area)
        if fz is None:
            fz = ca.SX.zeros(cm.n_points)
        forces = ca.horzcat(fx, fn, fz)
        fsym = ca.SX.sym("f", cm.n_points, 3)
        jtf = ca.jtimes(ca.vec(pos), q, ca.vec(fsym), True)
        generalized = ca.Function("contact_generalized", [q, fsym], [jtf], ["q", "f"], ["tau"])
        tau = ca.substitute(jtf, ca.vec(fsym), ca.vec(forces))
        return SymbolicContact(
            points=ca.Function(
                "contact_points", [q, v], [pos, vel], ["q", "v"], ["positions", "velocities"]
            ),
            forces=ca.Function(
                "contact_forces", [q, v], [forces, tau], ["q", "v"], ["forces", "tau"]
            ),
            generalized=generalized,
            n_points=cm.n_points,
        )
