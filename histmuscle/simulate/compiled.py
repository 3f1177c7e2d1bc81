"""The jumper's right-hand side compiled into one CasADi graph (engine ``"sundials"``).

Why: the Pinocchio/numpy right-hand side of :class:`~histmuscle.simulate.reference.Jumper` costs
~0.35 ms per call in Python overhead and scipy's BDF adds its own per-step overhead, which
caps the jumper at ~0.3x real time; an implicit integrator in compiled code with an analytic
sparse Jacobian is the route past that. Here the same model is
written once more *as a graph*, not as a second copy of any number or equation:

* skeleton: :class:`~histmuscle.model.symbolic_body.SymbolicBody`, generated from the
  ``pin.Model`` (tested against Pinocchio to round-off); accelerations by a sparse symbolic
  solve of ``M(q) a = tau - h(q, v)``;
* MTU paths: :meth:`SymbolicBody.mtu_lengths` (the exact path points of
  :class:`~histmuscle.model.paths.MusclePaths`), ``dL/dt`` and ``R^T F`` by forward/reverse
  automatic differentiation;
* contact: :func:`histmuscle.model.contact.element_forces` on CasADi symbols;
* muscles: the plugin through :func:`histmuscle.muscles.base.mtu_dynamics` on CasADi symbols,
  its discrete history states as parameters (constant between events);
* excitations: :func:`histmuscle.model.excitations.hann_bursts` on CasADi symbols, with the
  burst parameters as graph parameters (one graph serves every pattern);
* passive joint torques: :meth:`JointPassive.joint_torques`.

The graph's right-hand side and sparse Jacobian serve
:func:`~histmuscle.simulate.hybrid.integrate_hybrid` with ``method="CVODES"``
(:meth:`CompiledJumper.hybrid_system`), which keeps CVODES (scikit-sundae) warm across the
discrete events that leave the right-hand side continuous.

The plugin's switching functions are traced into the graph too, next to the kinematics, GRF and
COM that the watched events need: CVODES evaluates every event row in one compiled call, and a
discrete update takes its MTU kinematics from the graph (:meth:`CompiledJumper.probe`) instead
of a Pinocchio pass. Small functions are called through CasADi's function buffers
(:class:`_Buffered`), which cost a third of a plain call from Python.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
from scipy import sparse

from histmuscle.jit import jit_function
from histmuscle.maths import NUMPY, MathNamespace, casadi_namespace
from histmuscle.model.contact import pressure_moment_and_centre
from histmuscle.model.excitations import MAX_BURSTS, ExcitationPattern, hann_bursts
from histmuscle.model.jumper_model import JumperModel
from histmuscle.model.symbolic_body import SymbolicBody
from histmuscle.muscles.base import context, mtu_dynamics
from histmuscle.simulate.hybrid import Discrete, HybridSystem
from histmuscle.simulate.reference import Jumper, watched_event_values

__all__ = ["CompiledJumper", "compiled_jumper"]


class _Buffered:
    """A CasADi Function evaluated through its buffer on numpy arrays. The buffer points at
    arrays kept here, and a call copies the arguments into them and the results out: ~4 us
    around the evaluation, against ~20 us when new arrays were bound at each call (measured
    on the compiled right-hand side, whose evaluation takes ~15 us). Outputs are new arrays,
    shaped as the function's (column-major). Not thread-safe (one buffer)."""

    def __init__(self, f: ca.Function) -> None:
        if not all(f.sparsity_out(i).is_dense() for i in range(f.n_out())):
            raise ValueError(f"{f.name()}: only dense outputs are buffered")
        self._buf, self._eval = f.buffer()
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._shape = [f.size_out(i) for i in range(f.n_out())]
        self._out = [np.zeros(r * c) for r, c in self._shape]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, o in enumerate(self._out):
            self._buf.set_res(i, memoryview(o))

    def __call__(self, *args: Any) -> list[np.ndarray]:
        for i, (buf, a) in enumerate(zip(self._in, args, strict=True)):
            a = np.asarray(a, dtype=float)
            if a.size != buf.size:
                raise ValueError(f"argument {i}: {a.size} values, {buf.size} expected")
            buf[:] = a.ravel(order="F")
        self._eval()
        return [
            o.reshape(c, r).T.copy() if c > 1 else o.copy()
            for o, (r, c) in zip(self._out, self._shape)
        ]

    def state_function(self) -> Callable[..., np.ndarray]:
        """The hot path of a ``(t, y, p, *rest)`` function with one vector output: a callable
        ``(t, y, p, *rest) -> out`` (a new 1-D array) that writes the arguments straight into
        the buffer: a scalar ``t`` and 1-D ``y``, ``p``, ``rest`` of the buffer's sizes (numpy
        refuses other lengths, but broadcasts one value). ~1 us around the evaluation where
        :meth:`__call__`'s checks and reshapes take 8-20 us: the sundials engine makes
        3000-5000 right-hand-side and as many event-row calls per simulated second."""
        t_buf, y_buf, p_buf, *rest_bufs = self._in
        if self._shape[0][1] != 1:
            raise ValueError("state_function: the first output must be a column vector")
        out, evaluate = self._out[0], self._eval

        def call(t: float, y: np.ndarray, p: np.ndarray, *rest: Any) -> np.ndarray:
            t_buf[0] = t
            y_buf[:] = y
            p_buf[:] = p
            for buf, a in zip(rest_bufs, rest, strict=True):
                buf[:] = a
            evaluate()
            return out.copy()

        call.owner = self  # type: ignore[attr-defined]  # the buffer must outlive the callable
        return call


def _symbolic_switching(
    m: MathNamespace,
    model: JumperModel,
    t: ca.SX,
    L: ca.SX,
    Ld: ca.SX,
    states: dict[str, ca.SX],
    d_sym: dict[str, ca.SX],
) -> ca.SX | None:
    """The plugin's switching functions (flat, as :meth:`Jumper.switching` returns them) on
    the graph's symbols; None if it has none (:meth:`CompiledJumper._check_switching`
    compares the result with the numpy evaluation)."""
    s = context(m, model.params, t, L, Ld, states["activation"], states["fibre_length"])
    try:
        g = model.plugin.switching_functions(m, model.params, s, states, d_sym)
        return None if g is None else ca.vec(ca.SX(g))
    except (TypeError, ValueError, NotImplementedError, RuntimeError) as exc:
        raise TypeError(
            f"muscle model {model.plugin.name!r}: its switching_functions do not "
            "evaluate on CasADi symbols; write them against the namespace m "
            f"(m.where, m.stack, ...), not numpy: {exc}"
        ) from exc


class CompiledJumper:
    """The right-hand side of the jumper ``model`` excited by burst patterns with the group
    layout of ``pattern`` (its groups, mapped to the MTUs by
    :meth:`~histmuscle.model.jumper_model.JumperModel.excitation_columns`) as CasADi functions:
    the burst values are parameters, so one graph serves every pattern of that layout. Built
    once per model and layout (a few s; :func:`compiled_jumper` keeps it).

    Attributes:
        rhs: ``(t, y, p) -> ydot``; ``p`` = :meth:`parameters` (discrete states, bursts).
        build_time_s: wall time of the graph construction.
        jit: compile every function here (the right-hand side and its Jacobian, the probe,
            event-row and recorded-output functions) to C with the system compiler
            (``gcc -O1`` through CasADi's "shell" JIT; -O2 and -Os were no faster) instead of
            CasADi's virtual machine: the default jump's integration ~2.3x (``hill``) and
            ~2.2x (``hill_fd_fe``) faster on sundials. The first build compiles (20-40 s per
            plugin set-up); the compiled functions are kept in :func:`jit_cache_dir` and later
            processes load them in a few seconds.
        has_switching: True if the plugin has switching functions (evaluated in the graph,
            :meth:`roots_function`; checked against their numpy evaluation when built).
    """

    def __init__(self, model: JumperModel, pattern: ExcitationPattern, jit: bool = False) -> None:
        if not model.all_forces_on:
            raise ValueError(
                "the compiled engine needs the full jumper (contact, muscles, passive torques "
                "and gravity on); use engine='pinocchio'"
            )
        t0 = time.perf_counter()
        columns = model.excitation_columns(pattern)
        self.jit = bool(jit)
        m = casadi_namespace()
        sb = SymbolicBody(model.body)
        self.sb = sb
        q, v = sb.q_symbol, sb.v_symbol
        nq, nv, n = model.nq, model.nv, model.n_mtu
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", model.layout.size)
        y = ca.vertcat(q, v, x)
        # discrete history states and burst parameters
        self._d_names = tuple(model.plugin.discrete_states)
        d_sym = {k: ca.SX.sym(k, n) for k in self._d_names}
        self._n_slots = len(pattern.groups) * MAX_BURSTS
        self._n_groups = len(pattern.groups)
        onset = ca.SX.sym("onset", self._n_slots)
        omega = ca.SX.sym("omega", self._n_slots)
        half = ca.SX.sym("half", self._n_slots)
        umin, umax = ca.SX.sym("umin"), ca.SX.sym("umax")
        p = ca.vertcat(*[d_sym[k] for k in self._d_names], onset, omega, half, umin, umax)
        contrib = hann_bursts(m, t, onset, omega, half)
        u_groups = [
            ca.sum1(contrib[g * MAX_BURSTS : (g + 1) * MAX_BURSTS]) for g in range(self._n_groups)
        ]
        u_groups = [ca.fmin(ca.fmax(ug, umin), umax) for ug in u_groups]
        u = ca.vertcat(*[u_groups[int(i)] for i in columns])
        # paths, muscles, forces
        L = sb.mtu_lengths(model.paths)
        Ld = ca.jtimes(L, q, v)
        states = {k: x[i * n : (i + 1) * n] for i, k in enumerate(model.layout.names)}
        rates, out, ctx = mtu_dynamics(m, model.plugin, model.params, t, u, L, Ld, states, d_sym)
        F = out.tendon_force_N
        tau = -ca.jtimes(L, q, F, True)  # R^T F with R = -dL/dq
        cf = sb.contact_functions(model.contact)
        fc, tau_c = cf.forces(q, v)
        tau = tau + tau_c
        tau = tau + model.passive.torques(model.body, q, v, m)
        M = sb.mass_matrix(q)
        h = sb.nonlinear_effects(q, v)
        acc = sb.solve_mass_matrix(M, tau - h)
        xdot = ca.vertcat(*[rates[k] for k in model.layout.names])
        ydot = ca.vertcat(v, acc, xdot)
        self.n_y = nq + nv + model.layout.size
        self.rhs = ca.Function("jumper_rhs", [t, y, p], [ydot], ["t", "y", "p"], ["ydot"])
        # What the discrete updates and the event rows need, without a Pinocchio pass:
        # kinematics, GRF, COM and (if the plugin's switching functions trace to CasADi) the
        # switching functions.
        com = sb.center_of_mass(q)
        vcom = ca.jtimes(com, q, v)
        grf = ca.sum1(fc[:, :2]).T  # (x, y) summed over the elements
        g = _symbolic_switching(m, model, t, L, Ld, states, d_sym)
        self.has_switching = g is not None
        probe = ca.Function(
            "jumper_probe",
            [y],
            [L, Ld, grf[1], com[1], vcom[1]],
            ["y"],
            ["L", "Ldot", "grf_y", "com_y", "vcom_y"],
        )
        self.stats: dict[str, float] = {}  # right-hand-side and Jacobian evaluations
        rhs = self.rhs
        if self.jit:
            probe, rhs = jit_function(probe), jit_function(rhs)
        self._probe_fast = _Buffered(probe)
        self._rhs_call = _Buffered(rhs).state_function()
        self._jac: tuple[_Buffered, np.ndarray, np.ndarray] | None = None  # on first use
        self._jac_call: Callable[..., np.ndarray] | None = None
        # every event row at once, evaluated once per step by the sundials engine (on first use)
        floor = ca.SX.sym("floor")
        self._roots_expr = (
            [t, y, p, floor],
            ca.vertcat(
                g if g is not None else ca.SX(0, 1),
                *watched_event_values(m, grf[1], com[1], vcom[1], floor),
            ),
        )
        self._n_switching = 0 if g is None else int(g.numel())
        self._roots: _Buffered | None = None
        # what Trajectory.from_solution records at each output time, in one graph call
        # (0.14 ms per state against 0.77 ms for the numpy/Pinocchio pass; built on first use)
        pos, _ = cf.points(q, v)
        feet, cops = [], []  # rows r, l; columns x, y, z
        yg = model.contact.params.ground_height_m
        for side in ("_r", "_l"):
            sel = model.contact.indices(side).tolist()
            f = [fc[sel, k] for k in range(3)]
            total = [ca.sum1(c) for c in f]
            _, (cop_x, cop_z) = pressure_moment_and_centre(
                ca.sum1, f, [pos[sel, k] for k in range(3)], total, yg
            )
            feet.append(ca.horzcat(*total))
            cops.append(ca.horzcat(*[ca.if_else(total[1] > 0, c, 0.0) for c in (cop_x, yg, cop_z)]))
        acom = ca.jtimes(vcom, q, v) + ca.jtimes(vcom, v, acc)
        # keyed by the Trajectory's fields
        self._outputs_expr = (
            [t, y, p],
            {
                "force_N": out.tendon_force_N,
                "fe_N": out.fe_N,
                "fd_N": out.fd_N,
                "activation": ctx.activation,
                "excitation": u,
                "fibre_length_m": ctx.fibre_length * ca.DM(model.params.l_opt_m),
                "grf_N": grf,
                "grf_feet_N": ca.vertcat(*feet),
                "cop_feet_m": ca.vertcat(*cops),
                "com_m": com[:2],
                "com_velocity_m_per_s": vcom[:2],
                "com_acceleration_m_per_s2": acom[:2],
            },
        )
        self._outputs: _Buffered | None = None
        if self.has_switching:
            self._check_switching(model, pattern)
        self.build_time_s = time.perf_counter() - t0

    def _check_switching(self, j: JumperModel, pattern: ExcitationPattern) -> None:
        """ValueError unless the graph's switching functions equal the plugin's numpy ones at
        a sample state (code that traces into something else, e.g. a numpy-only branch)."""
        rng = np.random.default_rng(0)
        y = np.zeros(self.n_y)
        y[j.nq : j.nq + j.nv] = rng.normal(0.0, 0.5, j.nv)
        x = j.layout.unpack(np.full(j.layout.size, 0.01))
        x["activation"] = rng.uniform(0.0, 1.0, j.n_mtu)
        x["fibre_length"] = rng.uniform(0.6, 1.4, j.n_mtu)
        y[j.nq + j.nv :] = j.layout.pack(x)
        d = j.plugin.initial_discrete(j.n_mtu)
        L, Ld = self.probe(y)[:2]
        s = context(NUMPY, j.params, 0.1, L, Ld, x["activation"], x["fibre_length"])
        ref = np.asarray(
            j.plugin.switching_functions(NUMPY, j.params, s, x, d), dtype=float
        ).ravel()
        got = self.roots_function(0)(0.1, y, self.parameters(d, pattern))
        if got.shape != ref.shape or not np.allclose(got, ref, rtol=1e-12, atol=1e-12):
            raise ValueError(
                f"muscle model {j.plugin.name!r}: its switching functions give "
                "other values on CasADi symbols than on numpy arrays; write them "
                "against the namespace m only"
            )

    # -- the right-hand side and its Jacobian as callbacks (engine "sundials") -------------
    def jacobian_function(self) -> tuple[_Buffered, np.ndarray, np.ndarray]:
        """d(dy/dt)/dy of :attr:`rhs` as (nonzeros function, CSC row indices, CSC column
        pointers); built, and with :attr:`jit` compiled, on first use."""
        if self._jac is None:
            t_, y_, p_ = self.rhs.sx_in()
            J = ca.jacobian(self.rhs(t_, y_, p_), y_)
            colind, rows = J.sparsity().get_ccs()  # CasADi's nonzeros are in CSC order
            f = ca.Function("jumper_jacobian", [t_, y_, p_], [ca.vertcat(*J.nonzeros())])
            self._jac = (
                _Buffered(jit_function(f) if self.jit else f),
                np.array(rows),
                np.array(colind),
            )
        return self._jac

    def roots_function(
        self, n_watched: int, collapse_below_m: float | None = None
    ) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
        """``(t, y, p) -> rows``: the plugin's switching functions (as :meth:`Jumper.switching`) and
        then the first ``n_watched`` of take-off, apex and collapse below ``collapse_below_m``
        (:func:`~histmuscle.simulate.reference.watched_event_values`, the rows of
        :meth:`Jumper.events`), in one graph call without caches: the sundials engine's
        CVODES evaluates every row at each step end and root-finding iterate, rarely twice
        for one state.
        Built (and compiled) on first use."""
        if self._roots is None:
            args, rows = self._roots_expr
            f = ca.Function("jumper_roots", args, [rows])
            self._roots = _Buffered(jit_function(f) if self.jit else f)
        n = self._n_switching + int(n_watched)
        floor = -np.inf if collapse_below_m is None else float(collapse_below_m)
        fn = self._roots.state_function()

        def roots(t: float, y: np.ndarray, p: np.ndarray) -> np.ndarray:
            return fn(t, y, p, floor)[:n]

        return roots

    def outputs_at(self, t: float, y: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """What :meth:`Trajectory.from_solution` records at ``(t, y)`` under parameters ``p``:
        tendon force, FE and FD (N), activation, excitation and fibre length (m) per MTU;
        summed GRF (x, y), each foot's force (r, l: x, y, z) and centre of pressure (0
        where the foot carries no load), COM position, velocity and acceleration (x, y)."""
        args, outs = self._outputs_expr
        if self._outputs is None:
            f = ca.Function("jumper_outputs", args, list(outs.values()))
            self._outputs = _Buffered(jit_function(f) if self.jit else f)
        return dict(zip(outs, self._outputs(t, y, p), strict=True))

    def rhs_at(self, t: float, y: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dy/dt at ``(t, y)`` for parameters ``p`` (:meth:`parameters`); counted as
        ``nfevals``."""
        self.stats["nfevals"] = self.stats.get("nfevals", 0) + 1
        return self._rhs_call(t, y, p)

    def jacobian_at(self, t: float, y: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The nonzeros of d(dy/dt)/dy (CSC order of :meth:`jacobian_sparsity`); counted as
        ``n_call_jacF``."""
        self.stats["n_call_jacF"] = self.stats.get("n_call_jacF", 0) + 1
        if self._jac_call is None:
            self._jac_call = self.jacobian_function()[0].state_function()
        return self._jac_call(t, y, p)

    def jacobian_sparsity(self) -> sparse.csc_matrix:
        """The Jacobian's pattern (ones)."""
        _, rows, colind = self.jacobian_function()
        return sparse.csc_matrix((np.ones(rows.size), rows, colind), shape=(self.n_y, self.n_y))

    def discrete_vector(self, d: dict[str, np.ndarray]) -> np.ndarray:
        """The discrete states ``d`` as the graph's parameter block."""
        if not self._d_names:
            return np.zeros(0)
        return np.concatenate([np.asarray(d[k], dtype=float).ravel() for k in self._d_names])

    def probe(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """MTU lengths (m), lengthening rates (m/s), total vertical GRF (N), COM height (m)
        and vertical COM velocity (m/s) at state ``y``."""
        L, Ld, fy, cy, vy = self._probe_fast(y)
        return L, Ld, float(fy[0]), float(cy[0]), float(vy[0])

    def parameters(self, d: dict[str, np.ndarray], pattern: ExcitationPattern) -> np.ndarray:
        """The parameter vector ``p`` for discrete states ``d`` and the burst ``pattern``."""
        if len(pattern.groups) != self._n_groups:
            raise ValueError(
                f"pattern has {len(pattern.groups)} groups; this compiled "
                f"jumper was built for {self._n_groups}"
            )
        parts = [
            self.discrete_vector(d),
            pattern.slot_onset_s,  # type: ignore[attr-defined]
            pattern.slot_omega_rad_per_s,  # type: ignore[attr-defined]
            pattern.slot_half_magnitude,  # type: ignore[attr-defined]
            [pattern.min_excitation, pattern.max_excitation],
        ]
        return np.concatenate(parts)

    def hybrid_system(
        self, j: Jumper, n_watched: int, collapse_below_m: float | None = None
    ) -> HybridSystem:
        """The jumper ``j`` (its model this graph's, its pattern of this graph's layout) on the
        graph as a :class:`~histmuscle.simulate.hybrid.HybridSystem` (for
        ``method="CVODES"``): right-hand side, Jacobian nonzeros (:meth:`jacobian_sparsity`),
        switching functions and event rows (:meth:`roots_function`) under the parameters of
        ``j``'s pattern and the discrete states ``d``, computed once per discrete state (for
        the last ``d`` object seen); ``j``'s discrete updates, with the graph's MTU
        kinematics."""
        rows = self.roots_function(n_watched, collapse_below_m)
        n_sw = self._n_switching
        last: list[Any] = [None, None]  # the last discrete state and its parameters

        def params(d: Discrete) -> np.ndarray:
            last[:] = [d, self.parameters(d, j.pattern)]
            return last[1]

        def rhs(t: float, y: np.ndarray, d: Discrete) -> np.ndarray:
            return self.rhs_at(t, y, last[1] if d is last[0] else params(d))

        def jac(t: float, y: np.ndarray, d: Discrete) -> np.ndarray:
            return self.jacobian_at(t, y, last[1] if d is last[0] else params(d))

        def event_rows(t: float, y: np.ndarray, d: Discrete) -> np.ndarray:
            return rows(t, y, last[1] if d is last[0] else params(d))

        def switching(t: float, y: np.ndarray, d: Discrete) -> np.ndarray:
            return event_rows(t, y, d)[:n_sw]

        def update(t: float, y: np.ndarray, d: Discrete) -> tuple[np.ndarray, Discrete]:
            return j.update(t, y, d, probe=self.probe)

        return HybridSystem(
            rhs, switching, update, jac, j.same_dynamics, event_rows, self.jacobian_sparsity()
        )


# The graphs built for each model, by excitation layout and JIT; weak: a model no longer used
# drops its graphs (which keep no reference to it).
_GRAPHS: weakref.WeakKeyDictionary[JumperModel, dict[tuple, CompiledJumper]] = (
    weakref.WeakKeyDictionary()
)


def compiled_jumper(
    model: JumperModel, pattern: ExcitationPattern, jit: bool = False
) -> CompiledJumper:
    """The :class:`CompiledJumper` of ``model`` for ``pattern``'s group layout, built on first
    use and kept while ``model`` lives (one per layout and ``jit``)."""
    graphs = _GRAPHS.setdefault(model, {})
    columns = model.excitation_columns(pattern)
    key = (len(pattern.groups), tuple(int(i) for i in columns), bool(jit))
    if key not in graphs:
        graphs[key] = CompiledJumper(model, pattern, jit=bool(jit))
    return graphs[key]
