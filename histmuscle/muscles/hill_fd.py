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
from ``data/fd_calibration.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from histmuscle.maths import MathNamespace
from histmuscle.muscles.base import MuscleContext, MuscleModel
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.registry import register
from histmuscle.resources import DATA_DIR

CALIBRATION_FILE = DATA_DIR / "fd_calibration.json"
FD_FORM_CHOICES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "fd_action": ("subtractive", "multiplicative"),
        "fd_transient_timing": ("during_shortening", "after_shortening"),
        "fd_transient_drive": ("shortening_work", "net_work"),
    }
)
"""The FD form options and their choices (the first of each is the original law)."""
FD_CONSTANT_KEYS = (
    "fd_work_coefficient",
    "fd_transient_coefficient",
    "fd_transient_time_constant_s",
    "fd_saturation",
    "fd_transient_shortening_fraction",
)
# The original form; used for whatever the calibration file does not state.
_ORIGINAL_FORM = {k: v[0] for k, v in FD_FORM_CHOICES.items()}
# Used only if the calibration file is absent (first guess: FD ~ 5 % Fmax after 4 mm of cat
# soleus shortening at ~0.1 Fmax l_opt of work; Herzog & Leonard 1997).
_UNCALIBRATED = {
    "fd_work_coefficient": 0.5,
    "fd_transient_coefficient": 0.5,
    "fd_transient_time_constant_s": 0.3,
    "fd_saturation": 0.0,
    "fd_transient_shortening_fraction": 0.0,
}
MIN_CROSSBRIDGE_FACTOR = 0.05
"""Lower bound on 1 - d_eff of the multiplicative form (FD removes at most 95 % of the
cross-bridge force; so a f_L f_V (1 - d_eff) can be inverted for f_V)."""


def calibrated_fd_options() -> dict[str, Any]:
    """FD form and constants of ``data/fd_calibration.json`` (the first guess and the original
    form for what it does not give, e.g. no file)."""
    out: dict[str, Any] = {**_ORIGINAL_FORM, **_UNCALIBRATED}
    if CALIBRATION_FILE.is_file():
        cal = json.loads(CALIBRATION_FILE.read_text())
        out.update({k: str(v) for k, v in cal.get("form", {}).items() if k in FD_FORM_CHOICES})
        fitted = cal["constants"]
        out.update({k: float(fitted[k]) for k in FD_CONSTANT_KEYS if k in fitted})
    return out


@register("hill_fd")
class HillFD(MuscleModel):
    """Hill MTU + work-based shortening-induced force depression (McGowan et al. 2010 idea)."""

    history_states = ("fd_work", "fd_transient")
    option_defaults = MappingProxyType(
        {
            **calibrated_fd_options(),
            # Activation below which the muscle counts as deactivated (history reset).
            "active_threshold": 0.05,
            # Dead band of "isometric" MTU velocity, l_opt per s (ours).
            "velocity_tolerance_lopt_per_s": 0.01,
        }
    )
    nonnegative_options = (
        "fd_work_coefficient",
        "fd_transient_coefficient",
        "fd_transient_time_constant_s",
        "fd_saturation",
        "fd_transient_shortening_fraction",
        "active_threshold",
        "velocity_tolerance_lopt_per_s",
    )
    option_choices = FD_FORM_CHOICES
    option_ranges = MappingProxyType(
        {
            "active_threshold": (
                0.0,
                1.0,
                "an activation: at 1 or above the muscle never counts as active",
            ),
        }
    )
    # The "after_shortening" gate as a discrete state switched at events (False: the plugin
    # gates smoothly, see transient_gate).
    fd_gate_is_discrete: ClassVar[bool] = True

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        if self.options["fd_transient_time_constant_s"] <= 0:
            raise ValueError(
                f"muscle model {self.name!r}: option fd_transient_time_constant_s must be > 0"
            )
        if self.options["fd_transient_shortening_fraction"] > 1.0:
            raise ValueError(
                f"muscle model {self.name!r}: option fd_transient_shortening_fraction must be "
                f"in [0, 1], got {self.options['fd_transient_shortening_fraction']}"
            )
        if self.fd_gate_is_discrete and self.fd_gated:
            self.discrete_states = (*type(self).discrete_states, "fd_shortening")

    @property
    def fd_gated(self) -> bool:
        """True if the transient acts only while the MTU is not shortening."""
        return self.options["fd_transient_timing"] == "after_shortening"

    # --- the equations (numpy or CasADi) -------------------------------------------------
    def transient_gate(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, d: Mapping
    ) -> Any:
        """g of the ``after_shortening`` timing: 0 while the MTU shortens, else 1."""
        return 1.0 - d["fd_shortening"]

    def fd_positive(self, m: MathNamespace, x: Any) -> Any:
        """max(x, 0) (the net-work transient's contribution)."""
        return m.fmax(x, 0.0)

    def depression_level(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """d_eff: the depression per unit activation (normalised by Fmax)."""
        o = self.options
        z = h["fd_transient"]
        if o["fd_transient_drive"] == "net_work":
            z = self.fd_positive(m, z)
        if self.fd_gated:
            f = o["fd_transient_shortening_fraction"]
            z = (f + (1.0 - f) * self.transient_gate(m, p, s, d)) * z
        level = o["fd_work_coefficient"] * h["fd_work"] + z
        if o["fd_saturation"] > 0.0:
            level = level / (1.0 + o["fd_saturation"] * level)
        return level

    def depression(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        """The FD subtracted from the contractile force, normalised by Fmax (0 for the
        multiplicative form, whose depression is :meth:`crossbridge_factor`)."""
        if self.options["fd_action"] != "subtractive":
            return 0.0 * s.activation
        return s.activation * self.depression_level(m, p, s, h, d)

    def crossbridge_factor(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        if self.options["fd_action"] != "multiplicative":
            return 1.0
        return m.fmax(1.0 - self.depression_level(m, p, s, h, d), MIN_CROSSBRIDGE_FACTOR)

    def fd_rates(self, work_power: Any, drive: Any, transient: Any) -> dict[str, Any]:
        """dW/dt and dz/dt from the shortening power and the transient's drive P_z (both
        normalised, gated by activation)."""
        o = self.options
        return {
            "fd_work": work_power,
            "fd_transient": o["fd_transient_coefficient"] * drive
            - transient / o["fd_transient_time_constant_s"],
        }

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
        return self.fd_rates(power, drive, h["fd_transient"])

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
