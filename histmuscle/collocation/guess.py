"""Warm starts of the collocation NLPs.

:func:`consistent_guess` integrates the NLP's own discretised equations node by node
(KINSOL Newton per interval) for given excitations, so IPOPT starts feasible;
:func:`guess_from_trajectory` and :func:`excitations_from_trajectory` sample a forward
simulation; :func:`guess_reference` makes a tracking reference of a guess.

Importing this module imports CasADi (never import OpenSim in the same process).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from histmuscle.collocation.mesh import Mesh
from histmuscle.collocation.model import MIN_EXCITATION, CollocationModel, G
from histmuscle.collocation.transcription import (
    SKELETON_SCHEME,
    block_schemes,
    mesh_of,
    start_rate_unused,
)
from histmuscle.model.posture import StandingPosture

if TYPE_CHECKING:
    from histmuscle.simulate.results import Trajectory


__all__ = [
    "consistent_guess",
    "excitations_from_trajectory",
    "group_excitations",
    "guess_from_trajectory",
    "guess_reference",
]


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
    x.update((k, np.zeros_like(act)) for k in cm.plugin.history_states)
    X = np.concatenate([x[k] for k in cm.layout.names])
    U = excitations_from_trajectory(cm_red, traj, n_points, t_end, tau)
    vm, com_y = np.clip(vm, -1.0, 1.0), interp(traj.com_m)[1]
    guess = {"T": np.array([t_end]), "q": q, "v": v, "a": a, "x": X, "u": U, "vm": vm}
    return cm_red.reduce_guess({**guess, "com_y": com_y})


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
    schemes = block_schemes(scheme, muscle_scheme)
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
        start_rate_unused(block_schemes(scheme, muscle_scheme)[2]),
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
    quiet = {"show_eval_warnings": False, "abstol": 1e-9}
    kinsol = {"max_iter": 200, "strategy": "linesearch", "disable_internal_warnings": True}
    solvers = [
        ca.rootfinder("step_ls", "kinsol", step, {**kinsol, **quiet}),
        ca.rootfinder("step", "newton", step, {"max_iter": 100, **quiet}),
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
    """A tracking reference (see :func:`~histmuscle.collocation.transcription.build_jump`)
    made of a consistent guess itself: its joint angles and hip height (``trunk_tx`` free)
    and GRF, for the continuation."""
    q = np.array(guess["q"], float)
    q[0] = np.nan
    return {"T": float(np.atleast_1d(guess["T"])[0]), "q": q, "grf": guess["grf"]}
