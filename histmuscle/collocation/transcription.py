"""Collocation NLPs of the jumper on a :class:`~histmuscle.collocation.model.CollocationModel`.

:func:`build_standing` / :func:`build_jump`: ``q, v, a``, muscle states, fibre velocities and
the 13 group excitations at every mesh point; both legs share a group's excitation as in
:class:`histmuscle.model.excitations.ExcitationPattern`. The defects come from
:mod:`histmuscle.collocation.mesh` (one matrix form for every scheme): ``scheme`` for the
skeleton (here :data:`SKELETON_SCHEME`, trapezoidal for dq/dt = v and backward Euler for
dv/dt = a; or ``radau2``/``radau3`` for every state, the default of
:func:`histmuscle.collocation.run.collocate_to_dir`), ``muscle_scheme`` for the stiff muscle
states (backward Euler after one-step skeleton schemes). On a Radau mesh the excitations are
held over each interval (equality constraints). Variables and constraints are scaled
(:class:`Scaling`: ``w = scale * w_tilde``; residuals / typical torque; defects /
``min(h * typical rate, typical value)``); :attr:`NLP.unpack` returns SI. The NLP is written
as ``outer(w, Y, p)`` with ``Y`` the point function (:func:`_point_function`: the node
dynamics and COM of one point) at every point, so that
:func:`histmuscle.collocation.solver.solve` can hand IPOPT derivatives assembled from one
point's (:mod:`histmuscle.collocation.hessian`).

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from histmuscle.collocation.mesh import Mesh, local_scheme, scheme_degree
from histmuscle.collocation.model import MIN_EXCITATION, CollocationModel, G
from histmuscle.model.excitations import GROUPS
from histmuscle.model.posture import StandingPosture

__all__ = [
    "GRF_RATE_WEIGHT",
    "NLP",
    "OBJECTIVES",
    "SKELETON_SCHEME",
    "Scaling",
    "block_schemes",
    "build_jump",
    "build_standing",
    "default_scaling",
    "mesh_of",
    "standing_guess",
    "start_rate_unused",
]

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
    info: dict = field(default_factory=dict)
    scale_w: np.ndarray | None = None
    scaling: Scaling | None = None

    def _scaled(self, guess: dict) -> tuple[np.ndarray, list[np.ndarray]]:
        """The scaled, unclipped vector of a node guess and its SI blocks (``T``, ``q``...)."""
        T0 = np.atleast_1d(guess["T"]) if self.free_time else np.zeros(0)
        parts = [T0] + [np.asarray(guess[k], float) for k in _BLOCKS]
        w = _stack(*parts)
        s = self.scale_w if self.scale_w is not None else np.ones_like(w)
        return w / s, parts

    def pack(self, guess: dict) -> np.ndarray:
        """Scaled vector of a node guess dict (SI: ``T``, ``q, v, a, x, u, vm``), clipped to
        the bounds."""
        return np.clip(self._scaled(guess)[0], self.lbw, self.ubw)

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
        w, parts = self._scaled(guess)
        out = (w < self.lbw) | (w > self.ubw)
        sizes = np.cumsum([0] + [p.size for p in parts])
        names = ("T",) + _BLOCKS
        return {
            k: int(out[a:b].sum())
            for k, a, b in zip(names, sizes[:-1], sizes[1:], strict=True)
            if out[a:b].any()
        }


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


def block_schemes(scheme: Any, muscle_scheme: str | None) -> tuple[str, str, str]:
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
    return Mesh.for_schemes(n_nodes, *block_schemes(scheme, muscle_scheme))


def start_rate_unused(scheme: str) -> bool:
    """True if the scheme's defects ignore the rate at an interval's start (then the
    excitation at t = 0 acts on nothing and is tied to the first interval's)."""
    return not np.any(local_scheme(scheme)[2][0])


def _integral(mesh: Mesh, scheme: Any, muscle_scheme: str | None, duration: Any, f: Any) -> Any:
    """Integral over the stance of ``f`` (1, n_points) by the muscle scheme's quadrature."""
    w = mesh.quadrature(block_schemes(scheme, muscle_scheme)[2])
    return duration * ca.mtimes(f, ca.DM(w))


def _point_function(
    cm: CollocationModel, N: int, free_time: bool, scaling: Scaling | None = None
) -> tuple[ca.Function, np.ndarray, np.ndarray]:
    """The NLP's nonlinear functions at one point and where each point's variables are.

    Returns ``point``: a point's SI variables ``[q, v, a, x, u, vm]`` -> ``[res, xdot, eq, F,
    grf, com, vcom]``
    (:meth:`~histmuscle.collocation.model.CollocationModel.implicit_node_function` with the
    group excitations, and
    :meth:`~histmuscle.collocation.model.CollocationModel.com_function`; SI), ``index``
    (nz, N): the positions of point k's variables in ``w`` (layout of :func:`_variables`),
    and ``scale``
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
    sq, sv, sx = block_schemes(scheme, muscle_scheme)
    g.append(ca.vec(div(mesh.defects(Q, V, h, sq), dq)))
    g.append(ca.vec(div(mesh.defects(V, A, h, sv), dv)))
    g.append(ca.vec(div(mesh.defects(X, XD, h, sx), dx)))
    pairs = mesh.hold_pairs(start_rate_unused(sx))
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


def _posture_and_mesh(
    cm: CollocationModel,
    posture: StandingPosture | None,
    n_nodes: int,
    scheme: Any,
    muscle_scheme: str | None,
) -> tuple[StandingPosture, Mesh]:
    """The start posture in the model's layout (None: the default standing posture) and the
    mesh of an NLP."""
    if posture is None:
        from histmuscle.model.posture import standing_posture

        posture = standing_posture()
    return cm.reduce_posture(posture), mesh_of(n_nodes, scheme, muscle_scheme)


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
    posture, mesh = _posture_and_mesh(cm, posture, n_nodes, scheme, muscle_scheme)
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
    x, u, vm`` (nq x N etc.), e.g. from
    :func:`~histmuscle.collocation.guess.consistent_guess` (it also sets the scaling).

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
    the solver, see :func:`~histmuscle.collocation.solver.solve_continuation`.
    """
    if predictive is None:
        predictive = track is None
    posture, mesh = _posture_and_mesh(cm, posture, n_nodes, scheme, muscle_scheme)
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
