"""The plugin interface and the musculotendon dynamics every plugin shares.

A plugin (:class:`MuscleModel` subclass) states its options, its extra states and its history
rule; :func:`mtu_dynamics` turns MTU length/velocity, excitation and states into state rates
and forces, the same way for every plugin and for numpy or CasADi (``m`` namespace).

States of one MTU (each an array over MTUs):

- ``activation`` (0..1) and ``fibre_length`` (normalised by l_opt): every plugin;
- continuous history states named in ``history_states`` (integrated as ODE states);
- discrete history states named in ``discrete_states`` (updated by the integrator when one of
  the plugin's ``switching_functions`` changes sign; constant in between).

Sign convention: velocities are positive when lengthening.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.muscles import curves
from histmuscle.muscles.params import MuscleParams

# Lower bound on a * f_L in the force-velocity inversion, so an inactive fibre cannot divide by 0.
_MIN_ACTIVE_FORCE = 1e-3
# Fibres with zero pennation still need a lower length bound (nothing geometric bounds them).
_MIN_FIBRE_LENGTH = 0.2
# Time constant, s, in which a fibre below that bound (an integrator's overshoot) returns to it.
_FLOOR_RETURN_S = 1e-3
# |f_V| beyond which the inverse force-velocity curve is evaluated no further (v >> vmax there).
_FV_BOUND = 10.0


@dataclass
class MuscleContext:
    """What the force law and the history rules may look at (all normalised unless named)."""

    t: Any  # time, s
    activation: Any
    fibre_length: Any  # l_M / l_opt
    l_mtu_m: Any
    v_mtu_m_per_s: Any
    cos_pennation: Any
    active_fl: Any  # active force-length multiplier
    passive: Any  # passive fibre force / Fmax
    fibre_force: Any = None  # fibre force along the fibre / Fmax (from the tendon)
    fibre_velocity: Any = None  # fibre velocity, l_opt per s (positive lengthening)


@dataclass
class MuscleOutputs:
    """Forces of the MTUs (N) and their history components along the fibre (N)."""

    tendon_force_N: Any
    fe_N: Any
    fd_N: Any
    fibre_velocity_lopt_per_s: Any
    active_fibre_force_N: Any
    passive_fibre_force_N: Any


class MuscleModel:
    """Base class of all muscle-model plugins: a Hill-type MTU without history effects.

    Subclasses set ``name``/``description`` (registered with
    :func:`histmuscle.muscles.registry.register`), declare ``option_defaults`` and their state
    names, and override :meth:`history_forces`, :meth:`history_rates` and, for discrete
    history, :meth:`switching_functions` and :meth:`update_discrete`.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    history_states: ClassVar[tuple[str, ...]] = ()
    discrete_states: ClassVar[tuple[str, ...]] = ()
    option_defaults: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    # Options that must be >= 0 (others need only be finite); string options list their choices.
    nonnegative_options: ClassVar[tuple[str, ...]] = ()
    option_choices: ClassVar[Mapping[str, tuple[str, ...]]] = MappingProxyType({})
    # Options with a range: name -> (low, high, why); the value must be in [low, high).
    option_ranges: ClassVar[Mapping[str, tuple[float, float, str]]] = MappingProxyType({})
    # True if the direct collocation (histmuscle.collocation) takes the plugin: its equations
    # are smooth and it has no discrete states. The CLI's `collocate` offers these plugins.
    collocation: ClassVar[bool] = False
    # Options that :meth:`scaled` multiplies (smoothing widths, fast time constants).
    smoothing_widths: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **options: Any) -> None:
        unknown = sorted(set(options) - set(self.option_defaults))
        if unknown:
            raise ValueError(
                f"muscle model {self.name!r}: unknown option(s) {unknown}; "
                f"options are {sorted(self.option_defaults)}"
            )
        merged = {**self.option_defaults, **options}
        for key, value in merged.items():
            if key in self.option_choices:
                if value not in self.option_choices[key]:
                    raise ValueError(
                        f"muscle model {self.name!r}: option {key}={value!r} must be one of "
                        f"{list(self.option_choices[key])}"
                    )
                continue
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(
                    f"muscle model {self.name!r}: option {key} must be a number, got {value!r}"
                ) from None
            if not math.isfinite(v) or (key in self.nonnegative_options and v < 0):
                rule = ">= 0 and finite" if key in self.nonnegative_options else "finite"
                raise ValueError(
                    f"muscle model {self.name!r}: option {key} must be {rule}, got {v}"
                )
            if key in self.option_ranges:
                low, high, why = self.option_ranges[key]
                if not low <= v < high:
                    raise ValueError(
                        f"muscle model {self.name!r}: option {key} must be in "
                        f"[{low:g}, {high:g}) ({why}), got {v:g}"
                    )
            merged[key] = v
        self.options: Mapping[str, Any] = MappingProxyType(merged)

    def scaled(self, factor: float) -> MuscleModel:
        """The same model with every option in :attr:`smoothing_widths` times ``factor``."""
        opts = dict(self.options)
        for k in self.smoothing_widths:
            opts[k] = opts[k] * factor
        return type(self)(**opts)

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.options.items() if v != self.option_defaults[k]}
        args = ", ".join(f"{k}={v!r}" for k, v in changed.items())
        return f"{type(self).__name__}({args})"

    # --- history: overridden by plugins -------------------------------------------------
    def initial_history(self, n: int) -> dict[str, np.ndarray]:
        """Continuous history states before any activity (zeros)."""
        return {k: np.zeros(n) for k in self.history_states}

    def initial_discrete(self, n: int) -> dict[str, np.ndarray]:
        """Discrete history states before any activity (zeros)."""
        return {k: np.zeros(n) for k in self.discrete_states}

    def history_forces(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[Any, Any]:
        """Force enhancement and force depression added to / subtracted from the contractile
        force, normalised by Fmax (both >= 0)."""
        return 0.0 * s.activation, 0.0 * s.activation

    def crossbridge_factor(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """Factor on the cross-bridge force a f_L f_V (in (0, 1]; a history effect that scales
        the active force instead of adding to it, e.g. force depression as a f_L f_V (1 - d)).
        The plain float 1.0 (default) means none, and :func:`mtu_dynamics` then evaluates
        exactly the equations without the factor."""
        return 1.0

    def history_rates(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> dict[str, Any]:
        """Time derivatives of the continuous history states."""
        return {}

    def switching_functions(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """``m.stack`` of k rows over the MTUs whose sign changes mark discrete events; None
        for no events. Written against ``m`` so that the compiled engine evaluates them in its
        graph. A row may depend on ``d``: one that cannot change anything in the current
        discrete state should be held at a constant sign (each crossing costs a search)."""
        return None

    def update_discrete(
        self, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """New (continuous, discrete) history after an event at time ``s.t`` (numpy only)."""
        return dict(h), dict(d)

    def dynamics_discrete(self, d: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The discrete states as the continuous dynamics see them (numpy only): entries that
        the force law ignores in the current discrete state replaced by a fixed value. Two
        discrete states with equal views give the same right-hand side, so an event between
        them needs no solver restart. Default: all entries count."""
        return dict(d)


def activation_rate(m: MathNamespace, p: MuscleParams, u: Any, a: Any) -> Any:
    """First-order activation dynamics, da/dt (1/s) (Zajac 1989; Raasch et al. 1997 form)."""
    tau_act, tau_deact = m.const(p.tau_act_s), m.const(p.tau_deact_s)
    return (u - a) * (u / tau_act + (1.0 - u) / tau_deact)


def geometry(m: MathNamespace, p: MuscleParams, l_mtu: Any, lm_norm: Any) -> tuple[Any, Any]:
    """(normalised tendon length, cos pennation) for a fibre of length lm_norm * l_opt.

    Constant-thickness pennation: l_M sin(alpha) = l_opt sin(alpha_0).
    """
    l_opt, width = m.const(p.l_opt_m), m.const(p.fibre_width_m)
    lm = lm_norm * l_opt
    along = m.sqrt(m.fmax(lm * lm - width * width, 1e-12))
    return (l_mtu - along) / m.const(p.tendon_slack_m), along / lm


def context(
    m: MathNamespace, p: MuscleParams, t: Any, l_mtu: Any, v_mtu: Any, a: Any, lm_norm: Any
) -> MuscleContext:
    """Length-dependent quantities and the fibre force from the tendon (no velocity yet)."""
    lt_norm, cos_pen = geometry(m, p, l_mtu, lm_norm)
    s = MuscleContext(
        t=t,
        activation=a,
        fibre_length=lm_norm,
        l_mtu_m=l_mtu,
        v_mtu_m_per_s=v_mtu,
        cos_pennation=cos_pen,
        active_fl=curves.active_force_length(m, lm_norm),
        passive=curves.passive_force_length(m, lm_norm, m.const(p.passive_strain)),
    )
    s.fibre_force = curves.tendon_force(m, lt_norm, m.const(p.tendon_strain)) / cos_pen
    return s


def mtu_dynamics(
    m: MathNamespace,
    model: MuscleModel,
    p: MuscleParams,
    t: Any,
    excitation: Any,
    l_mtu_m: Any,
    v_mtu_m_per_s: Any,
    states: Mapping[str, Any],
    discrete: Mapping[str, Any],
) -> tuple[dict[str, Any], MuscleOutputs, MuscleContext]:
    """State rates and forces of elastic-tendon MTUs (explicit DeGroote-Fregly formulation).

    The tendon force sets the fibre force; the force-velocity curve is inverted for the fibre
    velocity: f_T / cos(alpha) = a f_L f_V c + FE - FD + f_P (Eq. 6 of McGowan et al. 2013
    applied to the contractile force; c the plugin's :meth:`~MuscleModel.crossbridge_factor`,
    1 unless a history effect scales the cross-bridge force). Returns (rates keyed by state
    name, outputs, context). The output ``fd_N`` is the whole depression: FD plus
    a f_L f_V (1 - c) at the fibre velocity found.
    """
    a, lm = states["activation"], states["fibre_length"]
    s = context(m, p, t, l_mtu_m, v_mtu_m_per_s, a, lm)
    fe, fd = model.history_forces(m, p, s, states, discrete)
    factor = model.crossbridge_factor(m, p, s, states, discrete)
    scaled = not _is_one(factor)
    active = s.fibre_force - s.passive
    crossbridge = a * s.active_fl * factor if scaled else a * s.active_fl
    fv = (active - fe + fd) / m.fmax(crossbridge, _MIN_ACTIVE_FORCE)
    vmax = m.const(p.vmax_lopt_per_s)
    # The fibre moves at most at vmax either way: bounds the explicit formulation's velocity
    # when a * f_L collapses (deactivation under load) instead of overflowing sinh().
    v_norm = m.clip(curves.force_velocity_inverse(m, m.clip(fv, -_FV_BOUND, _FV_BOUND)), -1.0, 1.0)
    v_lopt = v_norm * vmax
    # A fibre at its lower length bound may lengthen but not shorten further, and one below it
    # returns: with a zero rate there a BDF step that overshoots the bound only extrapolates
    # the past shortening, and the error test (predictor and corrector both extrapolate)
    # passes it (a falling optimiser candidate took a hamstring fibre to -0.97 l_opt).
    v_lopt = m.where(
        lm <= _MIN_FIBRE_LENGTH, m.fmax(v_lopt, (_MIN_FIBRE_LENGTH - lm) / _FLOOR_RETURN_S), v_lopt
    )
    s.fibre_velocity = v_lopt
    rates = {
        "activation": activation_rate(m, p, excitation, a),
        "fibre_length": v_lopt,
        **model.history_rates(m, p, s, states, discrete),
    }
    fmax = m.const(p.fmax_N)
    if scaled:  # the depression of the cross-bridge force, at the fibre velocity found
        fd = _whole_depression(m, s, fd, factor, v_lopt / vmax)
    out = MuscleOutputs(
        tendon_force_N=s.fibre_force * s.cos_pennation * fmax,
        fe_N=fe * fmax,
        fd_N=fd * fmax,
        fibre_velocity_lopt_per_s=v_lopt,
        active_fibre_force_N=active * fmax,
        passive_fibre_force_N=s.passive * fmax,
    )
    return rates, out, s


def fibre_equilibrium_residual(
    m: MathNamespace,
    model: MuscleModel,
    p: MuscleParams,
    s: MuscleContext,
    states: Mapping[str, Any],
    discrete: Mapping[str, Any],
    v_norm: Any,
) -> Any:
    """Implicit form of the fibre force balance that :func:`mtu_dynamics` solves explicitly:
    a f_L f_V(v) c + FE - FD - (f_T / cos(alpha) - f_P), normalised by Fmax (c the plugin's
    cross-bridge factor); zero at the fibre velocity ``v_norm`` (in vmax l_opt / s). For direct
    collocation, where ``v_norm`` is a decision variable and this residual a constraint."""
    fe, fd = model.history_forces(m, p, s, states, discrete)
    factor = model.crossbridge_factor(m, p, s, states, discrete)
    crossbridge = s.activation * s.active_fl * curves.force_velocity(m, v_norm)
    if not _is_one(factor):
        crossbridge = crossbridge * factor
    contractile = crossbridge + fe - fd
    return contractile - (s.fibre_force - s.passive)


def depression_force(
    m: MathNamespace,
    model: MuscleModel,
    p: MuscleParams,
    s: MuscleContext,
    states: Mapping[str, Any],
    discrete: Mapping[str, Any],
    v_norm: Any,
) -> Any:
    """The whole force depression, normalised by Fmax, at the fibre velocity ``v_norm`` (in
    vmax l_opt / s): the plugin's subtracted FD plus a f_L f_V(v) (1 - c), c its cross-bridge
    factor (what :func:`mtu_dynamics` reports as ``fd_N``; for the implicit formulation, where
    the velocity is a variable)."""
    _, fd = model.history_forces(m, p, s, states, discrete)
    factor = model.crossbridge_factor(m, p, s, states, discrete)
    return fd if _is_one(factor) else _whole_depression(m, s, fd, factor, v_norm)


def _whole_depression(m: MathNamespace, s: MuscleContext, fd: Any, factor: Any, v_norm: Any) -> Any:
    return fd + s.activation * s.active_fl * curves.force_velocity(m, v_norm) * (1.0 - factor)


def _is_one(factor: Any) -> bool:
    """True for the plain number 1 (a plugin without a cross-bridge factor)."""
    return isinstance(factor, (int, float)) and factor == 1.0


def static_fibre_length(
    p: MuscleParams, l_mtu_m: np.ndarray, activation: np.ndarray, iterations: int = 60
) -> np.ndarray:
    """Normalised fibre length in static equilibrium (fibre velocity 0), by vectorised bisection.

    Solves f_T(l_T) = (a f_L + f_P) cos(alpha) for each MTU; used for initial states and as an
    independent check of the simulated isometric steady state. ``l_mtu_m`` and ``activation``
    may carry leading batch axes (shape ``(..., n)``): one bisection solves them all (its
    cost is numpy's per-call overhead, nearly independent of the size).
    """
    m = NUMPY
    shape = np.broadcast_shapes(np.shape(l_mtu_m), np.shape(activation), (p.n,))
    l_mtu = np.broadcast_to(np.asarray(l_mtu_m, float), shape)
    a = np.broadcast_to(np.asarray(activation, float), shape)
    lo = np.broadcast_to(np.maximum(_MIN_FIBRE_LENGTH, p.fibre_width_m / p.l_opt_m + 1e-9), shape)
    hi = np.full(shape, 2.0)

    def residual(lm: np.ndarray) -> np.ndarray:
        s = context(m, p, 0.0, l_mtu, 0.0, a, lm)
        return s.fibre_force - (a * s.active_fl + s.passive)  # decreasing in lm

    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        positive = residual(mid) > 0
        lo = np.where(positive, mid, lo)
        hi = np.where(positive, hi, mid)
    return 0.5 * (lo + hi)
