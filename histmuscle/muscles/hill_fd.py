"""``hill_fd``: Hill MTU + work-based, shortening-induced force depression.

McGowan et al. (2010, J Biomech 43:449) describe FD as the sum of a static part proportional
to the mechanical work the fibre did while actively shortening and a transient, exponential part
that is also a function of that work; FD lasts until the muscle is deactivated. Their equations
are not published in a form available here, so this is our own model of that description:

    W      = integral of f_active * max(-v_fibre, 0) dt        (work / (Fmax l_opt))
    dz/dt  = c_trans * P_z - z / tau_trans                     (transient: builds with work,
                                                                 decays exponentially)
    d      = c_static * W + g * z                              (depression per unit activation)
    d_eff  = d / (1 + s d)                                     (saturation; s = 0: none)

Where FD acts (option ``fd_action``):

- ``subtractive``: FD = a d_eff is subtracted from the contractile force,
  f_T / cos(alpha) - f_P = a f_L f_V + FE - FD (McGowan et al. 2013, Eq. 6 applied to FD).
- ``multiplicative``: the cross-bridge force is depressed, a f_L f_V (1 - d_eff) + FE (the
  cross-bridge-inhibition explanation of FD). The same force as ``subtractive`` in isometric
  steady state at f_L = 1 (f_V = 1); elsewhere the depression is a f_L f_V d_eff, smaller in
  shortening (f_V < 1) and off the plateau (f_L < 1), larger in lengthening (f_V > 1).
  1 - d_eff is kept >= ``MIN_CROSSBRIDGE_FACTOR`` (binding only beyond 95 % depression).

When the transient acts (option ``fd_transient_timing``): ``during_shortening`` (g = 1: z
depresses the force as soon as it builds), or ``after_shortening`` (g = 1 while the MTU is not
shortening, 0 while it shortens faster than ``velocity_tolerance_lopt_per_s``: z builds with the
work during the shortening and depresses the force only once the shortening has ended; with
``fd_transient_shortening_fraction`` f > 0, f of it acts while shortening, g = f + (1 - f) x
"not shortening"). The MTU velocity is an input, so the gate is a discrete state
``fd_shortening`` switched at located events, as the phases of ``hill_fd_fe``. What drives
it (option ``fd_transient_drive``): ``shortening_work`` (P_z = dW/dt), or ``net_work``
(P_z = shortening minus lengthening power, f_active * (-v_fibre); z may then go negative and
enters d as max(z, 0)).

W and z are reset to zero when the activation falls below ``active_threshold`` (deactivation).
Scaling by the activation ``a`` makes FD act on the active (cross-bridge) force; at full
activation, as in the in situ experiments, it has no effect. The form and the constants
c_static, c_trans, tau_trans and s are chosen and calibrated on Herzog & Leonard (1997) by
``studies/calibrate_force_depression.py`` (cross-validated over the shortening speeds) and read
from ``data/fd_calibration.json``. The equations are written once, in :mod:`fd_laws`, and
``hill_fd_fe_smooth`` evaluates the same functions with smooth gates.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from histmuscle.maths import MathNamespace
from histmuscle.muscles.base import MuscleContext, MuscleModel
from histmuscle.muscles.fd_laws import (
    FD_FORM_CHOICES,
    FD_NONNEGATIVE_OPTIONS,
    FD_OPTION_DEFAULTS,
    FD_OPTION_RANGES,
    check_fd_options,
    crossbridge_factor,
    depression_level,
    fd_gated,
    fd_rates,
    subtracted_depression,
)
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.registry import register


@register("hill_fd")
class HillFD(MuscleModel):
    """Hill MTU + work-based shortening-induced force depression (McGowan et al. 2010 idea)."""

    history_states = ("fd_work", "fd_transient")
    option_defaults = FD_OPTION_DEFAULTS
    nonnegative_options = FD_NONNEGATIVE_OPTIONS
    option_choices = FD_FORM_CHOICES
    option_ranges = FD_OPTION_RANGES

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        check_fd_options(self.name, self.options)
        if fd_gated(self.options):  # the "after_shortening" gate, switched at events
            self.discrete_states = (*type(self).discrete_states, "fd_shortening")

    # --- the equations (numpy or CasADi) -------------------------------------------------
    def transient_gate(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, d: Mapping
    ) -> Any:
        """g of the ``after_shortening`` timing: 0 while the MTU shortens, else 1."""
        return 1.0 - d["fd_shortening"]

    def depression_level(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """d_eff: the depression per unit activation (normalised by Fmax)."""
        return depression_level(
            self.options,
            m,
            h["fd_work"],
            h["fd_transient"],
            lambda: self.transient_gate(m, p, s, d),
            lambda z: m.fmax(z, 0.0),
        )

    def crossbridge_factor(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        return crossbridge_factor(self.options, m, lambda: self.depression_level(m, p, s, h, d))

    def depression(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """The FD subtracted from the contractile force, normalised by Fmax."""
        return subtracted_depression(
            self.options, s.activation, lambda: self.depression_level(m, p, s, h, d)
        )

    def history_forces(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[Any, Any]:
        return 0.0 * s.activation, self.depression(m, p, s, h, d)

    def history_rates(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> dict[str, Any]:
        o = self.options
        active = s.fibre_force - s.passive
        power = m.fmax(active, 0.0) * m.fmax(-s.fibre_velocity, 0.0)  # normalised shortening power
        # Only an active muscle accumulates depression (matches the reset on deactivation).
        on = s.activation >= o["active_threshold"]
        power = m.where(on, power, 0.0)
        drive = power
        if o["fd_transient_drive"] == "net_work":
            absorbed = m.fmax(active, 0.0) * m.fmax(s.fibre_velocity, 0.0)
            drive = power - m.where(on, absorbed, 0.0)
        return fd_rates(o, power, drive, h["fd_transient"])

    # --- discrete events ----------------------------------------------------------------
    def fd_gate_rows(self, m: MathNamespace, p: MuscleParams, s: MuscleContext) -> list[Any]:
        """Switching row of the ``fd_shortening`` gate (none without it): the MTU velocity
        crossing -tolerance, held at a constant sign while the muscle is inactive (its
        transient is then zero; the activation row crosses when it activates)."""
        if "fd_shortening" not in self.discrete_states:
            return []
        o = self.options
        tol = o["velocity_tolerance_lopt_per_s"] * m.const(p.l_opt_m)
        on = s.activation - o["active_threshold"] >= 0.0
        return [m.where(on, s.v_mtu_m_per_s + tol, 1.0)]

    def switching_functions(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        return m.stack(
            [s.activation - self.options["active_threshold"], *self.fd_gate_rows(m, p, s)]
        )

    def update_discrete(
        self, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        inactive = s.activation < self.options["active_threshold"]
        h = dict(h)
        for key in ("fd_work", "fd_transient"):
            h[key] = np.where(inactive, 0.0, h[key])
        d = dict(d)
        if "fd_shortening" in self.discrete_states:
            tol = self.options["velocity_tolerance_lopt_per_s"] * p.l_opt_m
            v = np.broadcast_to(s.v_mtu_m_per_s, np.shape(d["fd_shortening"]))
            d["fd_shortening"] = np.where(v < -tol, 1.0, 0.0)
        return h, d
