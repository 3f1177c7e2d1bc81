"""The in situ muscle ergometer: one MTU with prescribed length and stimulation.

Replays the classic isolated-muscle experiments (Herzog & Leonard 1997, 2000, 2002): the
MTU length follows a protocol (piecewise-linear ramps, or a hold-ramp-hold fitted to a
measured length trace), the stimulation is on between two times, and the plugin's force,
fibre length and FE/FD components are returned over time. :func:`run_ergometer_group` runs
several protocols on copies of the same muscle as one vectorised system (for fits that
simulate many trials per evaluation).
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from histmuscle.maths import NUMPY
from histmuscle.muscles import curves, registry
from histmuscle.muscles.base import MuscleModel, context, mtu_dynamics, static_fibre_length
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout
from histmuscle.simulate.hybrid import HybridSystem, integrate_hybrid


@dataclass(frozen=True, eq=False)
class LengthProtocol:
    """Length (m) piecewise linear through corner points, held constant outside them.

    Absolute MTU length for :func:`run_ergometer`; study code also uses it for length changes
    relative to a reference length and shifts it.
    """

    corner_times_s: np.ndarray
    corner_lengths_m: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.corner_times_s, dtype=float)
        ell = np.asarray(self.corner_lengths_m, dtype=float)
        if t.ndim != 1 or t.shape != ell.shape or t.size < 1:
            raise ValueError("corner_times_s and corner_lengths_m must be 1-D of equal length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(ell))):
            raise ValueError("length protocol contains NaN or infinite values")
        if np.any(np.diff(t) <= 0):
            raise ValueError("length protocol corner times must be strictly increasing")
        object.__setattr__(self, "corner_times_s", t)
        object.__setattr__(self, "corner_lengths_m", ell)
        # Slope of each segment; the hold after the last corner has slope 0.
        object.__setattr__(self, "_slopes", np.append(np.diff(ell) / np.diff(t), 0.0))

    @classmethod
    def ramps(
        cls, start_length_m: float, changes: list[tuple[float, float, float]]
    ) -> LengthProtocol:
        """From ``(start_s, end_s, change_m)`` ramps applied one after another."""
        times, lengths = [0.0], [start_length_m]
        for start, end, change in changes:
            times += [start, end]
            lengths += [lengths[-1], lengths[-1] + change]
        t, ell = np.array(times), np.array(lengths)
        keep = np.concatenate([[True], np.diff(t) > 0])  # drop repeated corner at t=0
        return cls(t[keep], ell[keep])

    def length(self, t: float | np.ndarray) -> np.ndarray:
        return np.interp(t, self.corner_times_s, self.corner_lengths_m)

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Lengthening velocity (m/s); right-continuous at the corners."""
        i = np.searchsorted(self.corner_times_s, t, side="right") - 1
        return np.where(i >= 0, self._slopes[np.maximum(i, 0)], 0.0)


def fit_ramp_protocol(
    time_s: np.ndarray, length_m: np.ndarray, min_change_m: float = 5e-4
) -> LengthProtocol:
    """Best least-squares hold-ramp-hold through a measured length trace.

    Measured in situ lengths are noisy (±0.05 mm at 100 Hz in Herzog & Leonard 2002, i.e.
    ±5 mm/s when differentiated: more than the slowest ramp), while the protocol itself is
    hold-ramp-hold; so the trace is represented by the hold-ramp-hold that fits it best.
    A trace that changes by less than ``min_change_m`` is treated as isometric.
    """
    t = np.asarray(time_s, dtype=float)
    ell = np.asarray(length_m, dtype=float)
    ok = np.isfinite(t) & np.isfinite(ell)
    t, ell = t[ok], ell[ok]
    if t.size < 10:
        raise ValueError("length trace has fewer than 10 finite samples")
    n_edge = max(3, t.size // 20)
    l_a, l_b = np.median(ell[:n_edge]), np.median(ell[-n_edge:])
    if abs(l_b - l_a) < min_change_m:
        mean = float(np.mean(ell))
        return LengthProtocol(np.array([t[0]]), np.array([mean]))
    frac = (ell - l_a) / (l_b - l_a)
    t1 = t[np.argmax(frac > 0.1)]
    t2 = t[np.argmax(frac > 0.9)]
    dur = max((t2 - t1) / 0.8, 1e-3)
    x0 = np.array([t1 - 0.1 * dur, t1 - 0.1 * dur + dur, l_a, l_b])

    def model(x: np.ndarray) -> np.ndarray:
        a, b = min(x[0], x[1] - 1e-4), x[1]
        return np.interp(t, [a, b], [x[2], x[3]])

    fit = least_squares(lambda x: model(x) - ell, x0, x_scale=[dur, dur, 1e-3, 1e-3])
    a, b, la, lb = fit.x
    return LengthProtocol(np.array([a, b]), np.array([la, lb]))


@dataclass(frozen=True)
class Stimulation:
    """Excitation ``level`` between ``on_s`` and ``off_s``, ``baseline`` otherwise."""

    on_s: float
    off_s: float
    level: float = 1.0
    baseline: float = 0.01

    def __post_init__(self) -> None:
        for k in ("on_s", "off_s", "level", "baseline"):
            if not np.isfinite(getattr(self, k)):
                raise ValueError(f"stimulation {k} must be finite")
        if self.off_s <= self.on_s:
            raise ValueError(f"stimulation off_s ({self.off_s}) must be after on_s ({self.on_s})")
        if not (0 <= self.baseline <= self.level <= 1):
            raise ValueError("stimulation needs 0 <= baseline <= level <= 1")

    def excitation(self, t: float) -> float:
        return self.level if self.on_s <= t < self.off_s else self.baseline


@dataclass
class ErgometerResult:
    """Time series of one ergometer run (SI units; forces in N)."""

    muscle_model: str
    time_s: np.ndarray
    l_mtu_m: np.ndarray
    l_fibre_m: np.ndarray
    force_N: np.ndarray
    fe_N: np.ndarray
    fd_N: np.ndarray
    activation: np.ndarray
    fibre_velocity_m_per_s: np.ndarray
    n_rhs: int = 0
    n_events: int = 0

    COLUMNS = (
        "time_s",
        "l_mtu_m",
        "l_fibre_m",
        "force_N",
        "fe_N",
        "fd_N",
        "activation",
        "fibre_velocity_m_per_s",
    )

    def to_csv(self, path: str | Path) -> None:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.COLUMNS)
            for row in zip(*(getattr(self, c) for c in self.COLUMNS)):
                w.writerow([f"{v:.9g}" for v in row])


def run_ergometer(
    model: MuscleModel | str,
    params: MuscleParams,
    protocol: LengthProtocol,
    stimulation: Stimulation,
    t_end_s: float,
    dt_out_s: float = 0.01,
    t_start_s: float = 0.0,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    method: str = "LSODA",
) -> ErgometerResult:
    """Simulate one MTU (``params.n == 1``) driven by ``protocol`` and ``stimulation``.

    The fibre starts in static equilibrium at the baseline activation. History states are
    integrated with the rest; discrete history changes are located as events.
    """
    model = _checked(model, params, [protocol])
    if not (np.isfinite(t_end_s) and t_end_s > t_start_s):
        raise ValueError(f"t_end_s ({t_end_s}) must be finite and after t_start_s ({t_start_s})")
    m = NUMPY
    layout = MuscleStateLayout.of(model, 1)
    t_eval = np.arange(t_start_s, t_end_s + 0.5 * dt_out_s, dt_out_s)
    t_eval[-1] = min(t_eval[-1], t_end_s)

    def dynamics(t: float, y: np.ndarray, d: dict):
        u = stimulation.excitation(t)
        return mtu_dynamics(
            m, model, params, t, u, protocol.length(t), protocol.velocity(t), layout.unpack(y), d
        )

    def rhs(t: float, y: np.ndarray, d: dict) -> np.ndarray:
        return layout.pack(dynamics(t, y, d)[0])

    def kinematics(t: float) -> tuple[np.ndarray, np.ndarray]:
        return protocol.length(t), protocol.velocity(t)

    switching, update = _discrete(model, params, layout, kinematics)
    a0 = np.array([stimulation.baseline])
    tstops = [*protocol.corner_times_s, stimulation.on_s, stimulation.off_s]
    sol = integrate_hybrid(
        HybridSystem(rhs, switching, update),
        _initial_state(model, params, layout, protocol.length(t_start_s), a0),
        model.initial_discrete(1),
        t_eval,
        tstops,
        method=method,
        rtol=rtol,
        atol=atol,
    )
    cols = {k: np.empty(t_eval.size) for k in ErgometerResult.COLUMNS[1:]}
    for i, (t, y, d) in enumerate(zip(sol.t, sol.y, sol.discrete)):
        rates, out, s = dynamics(t, y, d)
        cols["l_mtu_m"][i] = protocol.length(t)
        cols["l_fibre_m"][i] = s.fibre_length[0] * params.l_opt_m[0]
        cols["force_N"][i] = out.tendon_force_N[0]
        cols["fe_N"][i] = out.fe_N[0]
        cols["fd_N"][i] = out.fd_N[0]
        cols["activation"][i] = s.activation[0]
        cols["fibre_velocity_m_per_s"][i] = out.fibre_velocity_lopt_per_s[0] * params.l_opt_m[0]
    return _within_fibre_domain(
        ErgometerResult(model.name, sol.t, n_rhs=sol.n_rhs, n_events=sol.n_events, **cols), params
    )


def _checked(
    model: MuscleModel | str, params: MuscleParams, protocols: Sequence[LengthProtocol]
) -> MuscleModel:
    """The plugin ``model`` names, after checking that ``params`` is one MTU and that the
    ``protocols`` keep the fibre in the curves' domain."""
    model = registry.get(model) if isinstance(model, str) else model
    if params.n != 1:
        raise ValueError(f"the ergometer drives one MTU; got {params.n}")
    if any(np.any(q.corner_lengths_m <= 0) for q in protocols):
        raise ValueError("the ergometer needs positive MTU lengths (m) in the protocol")
    for q in protocols:
        _check_protocol_length(params, q)
    return model


def _discrete(
    model: MuscleModel,
    params: MuscleParams,
    layout: MuscleStateLayout,
    kinematics: Callable[[float], tuple[np.ndarray, np.ndarray]],
) -> tuple[Callable, Callable]:
    """``switching(t, y, d)`` and ``update(t, y, d)`` of :class:`HybridSystem` for MTUs whose
    lengths and lengthening velocities are ``kinematics(t)``."""

    def ctx(t: float, y: np.ndarray) -> tuple:
        x = layout.unpack(y)
        ell, v = kinematics(t)
        return context(NUMPY, params, t, ell, v, x["activation"], x["fibre_length"]), x

    def switching(t: float, y: np.ndarray, d: dict) -> np.ndarray | None:
        s, x = ctx(t, y)
        g = model.switching_functions(NUMPY, params, s, x, d)
        return None if g is None else np.asarray(g).ravel()

    def update(t: float, y: np.ndarray, d: dict) -> tuple[np.ndarray, dict]:
        s, x = ctx(t, y)
        h, d = model.update_discrete(params, s, {k: v.copy() for k, v in x.items()}, d)
        return layout.pack(h), d

    return switching, update


def _initial_state(
    model: MuscleModel, params: MuscleParams, layout: MuscleStateLayout, l0: Any, a0: np.ndarray
) -> np.ndarray:
    """Muscle states at MTU lengths ``l0`` and activations ``a0``, fibres in static
    equilibrium."""
    lm = static_fibre_length(params, l0, a0)
    return layout.pack({"activation": a0, "fibre_length": lm, **model.initial_history(params.n)})


def _check_protocol_length(params: MuscleParams, protocol: LengthProtocol) -> None:
    """ValueError before a run whose longest MTU length would leave the fibre, beside a tendon
    at its slack length, longer than :data:`~histmuscle.muscles.curves.FIBRE_LENGTH_REFUSED`
    l_opt. A fibre above 0.2 l_opt bears passive force, so the tendon is taut and the fibre
    at most that long; far outside the curves' domain the passive force grows so steeply
    that the integration stalls (a 60 mm stretch of the cat soleus did not finish in 100 s)."""
    longest = float(np.max(protocol.corner_lengths_m))
    along = max(longest - float(params.tendon_slack_m[0]), 0.0)
    bound = float(np.hypot(along, params.fibre_width_m[0]) / params.l_opt_m[0])
    if bound > curves.FIBRE_LENGTH_REFUSED:
        raise ValueError(
            f"{params.names[0]}: the length protocol reaches an MTU length of "
            f"{longest * 1e3:.4g} mm, which stretches the fibre to up to {bound:.3g} l_opt "
            f"beside its {params.tendon_slack_m[0] * 1e3:.4g} mm tendon: far beyond the "
            f"force-length curves' domain (up to {curves.MAX_FIBRE_LENGTH} l_opt; refused "
            f"beyond {curves.FIBRE_LENGTH_REFUSED})"
        )


def _within_fibre_domain(result: ErgometerResult, params: MuscleParams) -> ErgometerResult:
    """``result``, with a warning if its fibre passed the curves' domain
    (:data:`~histmuscle.muscles.curves.MAX_FIBRE_LENGTH`); ValueError if it went far beyond
    (:data:`~histmuscle.muscles.curves.FIBRE_LENGTH_REFUSED`), where the forces mean nothing."""
    peak = float(np.max(result.l_fibre_m)) / float(params.l_opt_m[0])
    i = int(np.argmax(result.l_fibre_m))
    where = (
        f"{params.names[0]}: the fibre reaches {peak:.3g} l_opt at {result.time_s[i]:g} s "
        f"(MTU length {result.l_mtu_m[i] * 1e3:.4g} mm)"
    )
    if not np.isfinite(peak) or peak > curves.FIBRE_LENGTH_REFUSED:
        raise ValueError(
            f"{where}, far beyond the force-length curves' domain (up to "
            f"{curves.MAX_FIBRE_LENGTH} l_opt): the length protocol stretches the muscle "
            "beyond any physiological length"
        )
    if peak > curves.MAX_FIBRE_LENGTH:
        warnings.warn(
            f"{where}, beyond the force-length curves' domain (up to "
            f"{curves.MAX_FIBRE_LENGTH} l_opt); its forces are extrapolated",
            stacklevel=3,
        )
    return result


def run_ergometer_group(
    model: MuscleModel | str,
    params: MuscleParams,
    protocols: Sequence[LengthProtocol],
    stimulation: Stimulation,
    t_end_s: float,
    dt_out_s: float = 0.01,
    rtol: float = 1e-7,
    atol: float = 1e-9,
) -> list[ErgometerResult]:
    """:func:`run_ergometer` of one muscle (``params.n == 1``) under each of ``protocols``, as
    one system of ``len(protocols)`` independent MTUs: one integration (LSODA, with a Jacobian
    by finite differences that perturbs each state of all MTUs at once, exact for independent
    MTUs) instead of one per protocol, ~3x faster for five protocols. The same equations; the
    results differ from separate runs only by the integration error (a shared step size and
    the restarts of every protocol's corners and events). Starts at t = 0."""
    model = _checked(model, params, protocols)
    n = len(protocols)
    if n < 1:
        raise ValueError("run_ergometer_group needs at least one protocol")
    if not (np.isfinite(t_end_s) and t_end_s > 0.0):
        raise ValueError(f"t_end_s ({t_end_s}) must be finite and > 0")
    p = MuscleParams(
        tuple(f"{params.names[0]}_{i}" for i in range(n)),
        **{
            f.name: np.repeat(getattr(params, f.name), n)
            for f in fields(params)
            if f.name != "names"
        },
    )
    m = NUMPY
    layout = MuscleStateLayout.of(model, n)
    t_eval = np.arange(0.0, t_end_s + 0.5 * dt_out_s, dt_out_s)
    t_eval[-1] = min(t_eval[-1], t_end_s)

    # The protocols' corners padded to the longest (the last corner held): lengths and
    # velocities of all protocols at once, as LengthProtocol.length / .velocity give them.
    k_max = max(q.corner_times_s.size for q in protocols)
    corners_t = np.full((n, k_max), np.inf)
    corners_l = np.empty((n, k_max))
    for i, q in enumerate(protocols):
        corners_t[i, : q.corner_times_s.size] = q.corner_times_s
        corners_l[i] = q.corner_lengths_m[-1]
        corners_l[i, : q.corner_lengths_m.size] = q.corner_lengths_m
    slopes = np.zeros((n, k_max))
    with np.errstate(invalid="ignore"):  # inf - inf of the padding: slope 0 there
        seg = np.diff(corners_l, axis=1) / np.diff(corners_t, axis=1)
    slopes[:, :-1] = np.where(np.isfinite(seg), seg, 0.0)
    rows_n = np.arange(n)

    def kinematics(t: float) -> tuple[np.ndarray, np.ndarray]:
        i = (t >= corners_t).sum(axis=1) - 1
        before = i < 0
        i = np.maximum(i, 0)
        slope = np.where(before, 0.0, slopes[rows_n, i])
        ell = np.where(
            before, corners_l[:, 0], corners_l[rows_n, i] + slope * (t - corners_t[rows_n, i])
        )
        return ell, slope

    def rhs(t: float, y: np.ndarray, d: dict) -> np.ndarray:
        ell, v = kinematics(t)
        u = stimulation.excitation(t)
        return layout.pack(mtu_dynamics(m, model, p, t, u, ell, v, layout.unpack(y), d)[0])

    k, rows = len(layout.names), np.arange(n)

    def jac(t: float, y: np.ndarray, d: dict) -> np.ndarray:
        f0 = rhs(t, y, d)
        out = np.zeros((y.size, y.size))
        for j in range(k):
            cols = slice(j * n, (j + 1) * n)
            step = 1e-7 * np.maximum(np.abs(y[cols]), 1e-2)
            y2 = y.copy()
            y2[cols] += step
            df = (rhs(t, y2, d) - f0).reshape(k, n) / step
            for i in range(k):
                out[i * n + rows, j * n + rows] = df[i]
        return out

    switching, update = _discrete(model, p, layout, kinematics)
    a0 = np.full(n, stimulation.baseline)
    tstops = sorted(
        {float(c) for q in protocols for c in q.corner_times_s}
        | {stimulation.on_s, stimulation.off_s}
    )
    sol = integrate_hybrid(
        HybridSystem(rhs, switching, update, jac=jac),
        _initial_state(model, p, layout, kinematics(0.0)[0], a0),
        model.initial_discrete(n),
        t_eval,
        tstops,
        method="LSODA",
        rtol=rtol,
        atol=atol,
    )
    # Outputs at all output times in one call: every equation is elementwise, so states of
    # shape (times, n) broadcast against the parameters of shape (n,).
    t_col = sol.t[:, None]
    ell = np.array([kinematics(t)[0] for t in sol.t])
    vel = np.array([kinematics(t)[1] for t in sol.t])
    u = np.array([stimulation.excitation(t) for t in sol.t])[:, None]
    x = {name: sol.y[:, i * n : (i + 1) * n] for i, name in enumerate(layout.names)}
    d = {key: np.array([dd[key] for dd in sol.discrete]) for key in model.discrete_states}
    _, out, s = mtu_dynamics(m, model, p, t_col, u, ell, vel, x, d)
    shape = (sol.t.size, n)
    cols = {
        "l_mtu_m": ell,
        "l_fibre_m": x["fibre_length"] * p.l_opt_m,
        "force_N": out.tendon_force_N,
        "fe_N": out.fe_N,
        "fd_N": out.fd_N,
        "activation": x["activation"],
        "fibre_velocity_m_per_s": out.fibre_velocity_lopt_per_s * p.l_opt_m,
    }
    cols = {key: np.broadcast_to(val, shape) for key, val in cols.items()}
    return [
        _within_fibre_domain(
            ErgometerResult(
                model.name,
                sol.t,
                n_rhs=sol.n_rhs,
                n_events=sol.n_events,
                **{key: np.array(val[:, i]) for key, val in cols.items()},
            ),
            params,
        )
        for i in range(n)
    ]
