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
    kind = np.repeat(cm.layout.names, n)  # the state of every row of x
    hist = ~np.isin(kind, ("activation", "fibre_length"))
    xs, xd = np.where(hist, 0.01, 1.0), np.ones(cm.nx)
    xd[kind == "activation"] = 1.0 / np.asarray(cm.params.tau_act_s, float) * np.ones(n)
    xd[kind == "fibre_length"] = np.asarray(cm.params.vmax_lopt_per_s, float) * 0.5
    v, a = np.ones(cm.nv), np.full(cm.nv, 10.0)
    if guess is not None:
        v = np.maximum(np.max(np.abs(guess["v"]), axis=1), 1.0)
        a = np.maximum(np.max(np.abs(guess["a"]), axis=1), 10.0)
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
            n_w, n_p, n_g = (int(self.problem[k].numel()) for k in ("x", "p", "g"))
            cache[key] = structured_derivatives(
                point, index, outer, n_w, n_p, n_g, scale, jit, hessian_shift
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


def _block_rows(cm: CollocationModel) -> list[int]:
    """Rows of the blocks ``q, v, a, x, u, vm`` (:data:`_BLOCKS`) at one point."""
    return [cm.nq, cm.nv, cm.nv, cm.nx, cm.n_groups, cm.n_mtu]


def _variables(
    cm: CollocationModel, N: int, free_time: bool, scaling: Scaling | None = None
) -> tuple:
    """Decision variables (SX: the NLP graph is built scalar, no expand step).

    Returns ``w_tilde`` (the scaled NLP vector), the SI expressions ``T, Q, V, A, X, U, VM``
    and ``unpack: w_tilde -> SI``.
    """
    Tt = ca.SX.sym("T", 1 if free_time else 0)
    Zt = [ca.SX.sym(k.upper(), r, N) for k, r in zip(_BLOCKS, _block_rows(cm), strict=True)]
    w = ca.vertcat(Tt, *(ca.vec(Z) for Z in Zt))
    si = [Tt, *Zt]
    if scaling is not None:
        si = [Tt * scaling.T] + [
            Z * ca.repmat(ca.DM(np.asarray(getattr(scaling, k), float)), 1, N)
            for k, Z in zip(_BLOCKS, Zt, strict=True)
        ]
    return w, *si, ca.Function("unpack", [w], si)


def _stack(T0, Q0, V0, A0, X0, U0, VM0) -> np.ndarray:
    return np.concatenate(
        [np.atleast_1d(np.asarray(T0, float)).ravel()]
        + [np.asarray(z, float).ravel(order="F") for z in (Q0, V0, A0, X0, U0, VM0)]
    )


def _state_bounds(cm: CollocationModel, N: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(lower, upper) bounds (rows x ``N`` points) of every block of :data:`_BLOCKS`."""
    # activation: safeguards only: the dynamics keep a in [0.01, 1] for u in [0.01, 1], but a
    # Radau polynomial's interior values overshoot where h >> the time constant
    ranges = {"activation": (0.0, ACTIVATION_MAX), "fibre_length": (0.2, 1.8)}
    x = [ranges.get(k, (-np.inf, np.inf)) for k in cm.layout.names]
    q = np.where(np.arange(cm.nq) < 2, 2.0, np.pi)
    per_row = {
        "q": (-q, q),
        "v": (np.full(cm.nv, -50.0), np.full(cm.nv, 50.0)),
        "a": (np.full(cm.nv, -1e5), np.full(cm.nv, 1e5)),
        "x": tuple(np.repeat([r[j] for r in x], cm.n_mtu) for j in (0, 1)),
        "u": (np.full(cm.n_groups, MIN_EXCITATION), np.ones(cm.n_groups)),
        "vm": (np.full(cm.n_mtu, -1.0), np.ones(cm.n_mtu)),
    }
    return {k: tuple(np.tile(r[:, None], (1, N)) for r in lu) for k, lu in per_row.items()}


def _fix_start(b: dict, block: str, value: Any, rows: Any = slice(None)) -> None:
    """Fix ``rows`` of a block of bounds ``b`` (:func:`_state_bounds`) at the first point."""
    b[block][0][rows, 0] = b[block][1][rows, 0] = value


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


def _point_function(
    cm: CollocationModel, N: int, free_time: bool, scaling: Scaling | None = None
) -> tuple[ca.Function, np.ndarray, np.ndarray]:
    """The NLP's nonlinear functions at one point and where each point's variables are.

    Returns ``point``: a point's SI variables ``[q, v, a, x, u, vm]`` -> ``[res, xdot, eq, F,
    grf, com, vcom]`` (:meth:`~histmuscle.collocation.model.CollocationModel.implicit_node_function`
    with the group excitations, and
    :meth:`~histmuscle.collocation.model.CollocationModel.com_function`; SI), ``index`` (nz,
    N): the positions of point k's variables in ``w`` (layout of :func:`_variables`), and
    ``scale`` (nz,): SI = scale * w (ones without ``scaling``).
    """
    rows = _block_rows(cm)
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
        [off + np.arange(r)[:, None] + r * np.arange(N)[None, :] for off, r in zip(offsets, rows)]
    )
    if scaling is None:
        return point, index, np.ones(sum(rows))
    blocks = zip(_BLOCKS, rows, strict=True)
    scale = np.concatenate([np.asarray(getattr(scaling, k), float) * np.ones(r) for k, r in blocks])
    return point, index, scale


class _Transcription:
    """What both NLPs are built on: the variables (:func:`_variables`; the duration ``T`` is a
    variable with ``duration_s`` None), the point function's outputs ``Y`` at every point (its
    rows ``F, GRF, C, VC`` here) and the dynamics constraints ``g``: node residuals, fibre
    force balances, defects (``h``: interval length) and, on a Radau mesh, the
    piecewise-constant excitations, scaled. The NLP is ``outer(w, Y, p)`` with ``Y`` the
    point function at every point: one source for the NLP and its structured Hessian
    (:mod:`histmuscle.collocation.hessian`)."""

    def __init__(
        self,
        cm: CollocationModel,
        mesh: Mesh,
        scaling: Scaling | None,
        duration_s: float | None,
        scheme: Any,
        muscle_scheme: str | None,
    ) -> None:
        N, self.free = mesh.n_points, duration_s is None
        self.cm, self.mesh, self.scaling, self.schemes = cm, mesh, scaling, (scheme, muscle_scheme)
        self.w, self.T, self.Q, self.V, self.A, X, self.U, _, self.unpack = _variables(
            cm, N, self.free, scaling
        )
        self.point, self.index, self.scale = _point_function(cm, N, self.free, scaling)
        self.Y = ca.SX.sym("Y", self.point.size1_out(0), N)
        cut = np.cumsum([0, cm.nv, cm.nx, cm.n_mtu, cm.n_mtu, 2, 3, 3])
        RES, XD, EQ, self.F, self.GRF, self.C, self.VC = (
            self.Y[i:j, :] for i, j in zip(cut[:-1], cut[1:])
        )
        Z = ca.reshape(self.w[self.index.ravel(order="F").tolist()], *self.index.shape)
        self.Yw = self.point.map(N)(Z * ca.repmat(ca.DM(self.scale), 1, N))

        def div(Z: Any, s: np.ndarray | None) -> Any:
            return Z if s is None else Z / ca.repmat(ca.DM(np.asarray(s, float)), 1, Z.shape[1])

        def defect_scale(rate: str, value: str) -> np.ndarray | None:
            if scaling is None:
                return None
            return np.minimum(scaling.h * getattr(scaling, rate), getattr(scaling, value))

        rs = np.full(cm.nv, 1.0 / _RES_SCALE) if scaling is None else scaling.res
        h = (self.T if self.free else duration_s) / mesh.n_intervals
        sq, sv, sx = block_schemes(scheme, muscle_scheme)
        self.g = [ca.vec(div(RES, rs)), ca.vec(EQ)]
        for Zb, D, sch, rate, value in (
            (self.Q, self.V, sq, "v", "q"),
            (self.V, self.A, sv, "a", "v"),
            (X, XD, sx, "xdot", "x"),
        ):
            self.g.append(ca.vec(div(mesh.defects(Zb, D, h, sch), defect_scale(rate, value))))
        pairs = mesh.hold_pairs(start_rate_unused(sx))
        if pairs:
            i, j = (list(z) for z in zip(*pairs, strict=True))
            self.g.append(ca.vec(self.U[:, i] - self.U[:, j]))

    def integral(self, duration: Any, f: Any) -> Any:
        """Integral over the stance of ``f`` (1, n_points) by the muscle scheme's quadrature."""
        w = self.mesh.quadrature(block_schemes(*self.schemes)[2])
        return duration * ca.mtimes(f, ca.DM(w))

    def at_points(self, name: str, exprs: list) -> list:
        """Expressions of ``(w, Y)`` as expressions of ``w``."""
        return ca.Function(name, [self.w, self.Y], exprs)(self.w, self.Yw)

    def nlp(
        self,
        J: Any,
        g: list,
        p: Any,
        b: dict,
        T_bounds: tuple,
        guess: dict,
        info: dict,
        lbg: np.ndarray | None = None,
        ubg: np.ndarray | None = None,
    ) -> NLP:
        """The NLP of objective ``J``, constraints ``g`` in [lbg, ubg] (default 0; of ``(w, Y,
        p)``, ``p`` the parameter), bounds ``b`` (:func:`_state_bounds`) and ``T_bounds``, from
        ``guess``."""
        N = self.mesh.n_points
        lbw, ubw = (_stack(T_bounds[j], *(b[k][j] for k in _BLOCKS)) for j in (0, 1))
        sw = np.ones_like(lbw) if self.scaling is None else self.scaling.vector(N, self.free)
        outer = ca.Function("outer", [self.w, self.Y, p], [J, ca.vertcat(*g)])
        J, gg = outer(self.w, self.Yw, p)
        info |= {"scheme": self.schemes[0], "muscle_scheme": self.schemes[1], "tau": self.mesh.tau}
        info["structure"] = (self.point, self.index, self.scale, outer)
        zero = np.zeros(gg.numel())
        lbg, ubg = (zero if z is None else z for z in (lbg, ubg))
        bounds = (lbw / sw, ubw / sw, lbg, ubg, np.zeros_like(lbw))
        problem = {"x": self.w, "f": J, "g": gg, "p": p}
        nlp = NLP(self.cm, N, problem, *bounds, self.unpack, self.free, info, sw, self.scaling)
        nlp.w0 = nlp.pack(guess)
        return nlp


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
    scaling = default_scaling(cm, N, duration_s, n_intervals=mesh.n_intervals) if scaled else None
    t = _Transcription(cm, mesh, scaling, duration_s, scheme, muscle_scheme)
    wg, wq = ca.DM(cm.group_mtu_counts), ca.DM(cm.coordinate_multiplicity)
    J = t.integral(
        duration_s,
        ca.mtimes(wg.T, t.U**2)
        + accel_weight * ca.mtimes(wq.T, t.A**2)
        + velocity_weight * ca.mtimes(wq.T, t.V**2),
    )
    b = _state_bounds(cm, N)
    _fix_start(b, "q", posture.q)
    _fix_start(b, "v", 0.0)
    guess, info = standing_guess(cm, posture, N), {"duration_s": duration_s, "posture": posture}
    return t.nlp(J, t.g, ca.SX.sym("p", 0), b, (np.zeros(0),) * 2, guess, info)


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
    t = _Transcription(cm, mesh, scaling, None, scheme, muscle_scheme)
    T, Q, A, U, F, GRF, C, VC = t.T, t.Q, t.A, t.U, t.F, t.GRF, t.C, t.VC
    y0 = float(posture.com_y_m)
    if countermovement_node is None:
        countermovement_node = int(np.argmin(guess["com_y"])) if "com_y" in guess else N // 2
    vy = VC[1, N - 1]
    # vy^2 (not max(vy, 0)^2): v_y(T) >= 0 is a constraint of the predictive problem
    height = C[1, N - 1] + vy**2 / (2 * G) - y0
    # sums over MTUs and coordinates count every MTU and coordinate of the full body (the
    # symmetric model's leg coordinates twice)
    wg, wq = ca.DM(cm.group_mtu_counts), ca.DM(cm.coordinate_multiplicity)
    regularisation = t.integral(
        T, effort_weight * ca.mtimes(wg.T, U**2) + accel_weight * ca.mtimes(wq.T, A**2)
    )
    if grf_rate_weight:
        # integral of the squared GRF rate (BW/s)^2 dt between consecutive points
        dgrf = (GRF[:, 1:] - GRF[:, :-1]) / (cm.mass_kg * G)
        dtau = ca.DM(np.diff(mesh.tau)).T
        regularisation = regularisation + grf_rate_weight * ca.sum2(ca.sum1(dgrf**2) / dtau) / T
    n_dyn = int(ca.vertcat(*t.g).numel())
    constraints = [(ca.vertcat(*t.g), np.zeros(n_dyn), np.zeros(n_dyn))]  # (g, lower, upper)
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
    if not (predictive or track is not None):
        raise ValueError("build_jump: predictive=False needs a tracking reference")
    if predictive:
        J = (-height if objective == "com_apex_rise" else -(vy**2) / (2 * G)) + regularisation
        if track is not None:
            J = J + beta * tracking_cost
        constraints.append((C[1, countermovement_node] - (y0 - countermovement_m), -np.inf, 0.0))
    else:
        J = tracking_cost + regularisation
    if predictive or takeoff_grf_N is not None:  # the stance ends at take-off
        constraints.append((vy, 0.0, np.inf))
    if takeoff_grf_N is not None:
        constraints.append((GRF[1, N - 1], -np.inf, float(takeoff_grf_N)))
    b = _state_bounds(cm, N)
    if not MIN_EXCITATION < max_excitation <= 1.0:
        raise ValueError(f"max_excitation must be in ({MIN_EXCITATION}, 1], got {max_excitation}")
    b["u"][1][:] = max_excitation
    if trunk_pitch_bounds_rad is not None:
        rz = cm.body.coordinate_names.index("trunk_rz")
        b["q"][0][rz] = posture.q[rz] + trunk_pitch_bounds_rad[0]
        b["q"][1][rz] = posture.q[rz] + trunk_pitch_bounds_rad[1]
    _fix_start(b, "q", posture.q)
    _fix_start(b, "v", 0.0)
    # start as the forward simulator does: fibres in static equilibrium (vm = 0; the fibre
    # lengths follow from the force balance) and no history yet
    _fix_start(b, "vm", 0.0)
    na = cm.n_mtu
    start = {"activation": np.maximum(posture.activation, MIN_EXCITATION)}
    for k, val in {**start, **cm.plugin.initial_history(na)}.items():
        i = cm.layout.names.index(k)
        _fix_start(b, "x", val, slice(i * na, (i + 1) * na))
    outs = t.at_points("outer_outputs", [height, C, VC, F, GRF, tracking_cost])
    info = {
        "posture": posture,
        "countermovement_node": countermovement_node,
        "standing_com_y_m": y0,
        "n_dynamics_constraints": n_dyn,
        "outputs": ca.Function("outputs", [t.w], outs[:5]),
        "tracking_cost": (
            None if track is None else ca.Function("tracking_cost", [t.w], [outs[5]])
        ),
    }
    T_range = (np.array([T_bounds[0]]), np.array([T_bounds[1]]))
    gl, lb, ub = zip(*constraints, strict=True)
    lbg, ubg = (np.concatenate([np.atleast_1d(z) for z in bound]) for bound in (lb, ub))
    return t.nlp(J, list(gl), beta, b, T_range, guess, info, lbg, ubg)
