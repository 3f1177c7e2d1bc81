"""``hill_fd``: Hill MTU + work-based, shortening-induced force depression.

McGowan et al. (2010, J Biomech 43:449) describe FD as the sum of a static part proportional
to the mechanical work the fibre did while actively shortening and a transient, exponential part
that is also a function of that work; FD lasts until the muscle is deactivated. Their equations
are not published in a form available here, so this is our own model of that description:

    W      = integral of f_active * max(-v_fibre, 0) dt        (work / (Fmax l_opt))
    dz/dt  = c_trans * dW/dt - z / tau_trans                   (transient: builds with work,
                                                                 decays exponentially)
    FD     = a * (c_static * W + z)                            (normalised by Fmax)

W and z are reset to zero when the activation falls below ``active_threshold`` (deactivation).
Scaling by the activation ``a`` makes FD act on the active (cross-bridge) force; at full
activation, as in the in situ experiments, it has no effect. The constants c_static, c_trans
and tau_trans are calibrated on Herzog & Leonard (1997) by ``studies/calibrate_force_depression.py``
and read from ``data/fd_calibration.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from histmuscle.maths import MathNamespace
from histmuscle.muscles.base import MuscleContext, MuscleModel
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.registry import register
from histmuscle.resources import DATA_DIR

CALIBRATION_FILE = DATA_DIR / "fd_calibration.json"
# Used only if the calibration file is absent (first guess: FD ~ 5 % Fmax after 4 mm of cat
# soleus shortening at ~0.1 Fmax l_opt of work; Herzog & Leonard 1997).
_UNCALIBRATED = {
    "fd_work_coefficient": 0.5,
    "fd_transient_coefficient": 0.5,
    "fd_transient_time_constant_s": 0.3,
}


def calibrated_fd_constants() -> dict[str, float]:
    """The FD constants of ``data/fd_calibration.json`` (or the first guess, if absent)."""
    if CALIBRATION_FILE.is_file():
        fitted = json.loads(CALIBRATION_FILE.read_text())["constants"]
        return {k: float(fitted[k]) for k in _UNCALIBRATED}
    return dict(_UNCALIBRATED)


@register("hill_fd")
class HillFD(MuscleModel):
    """Hill MTU + work-based shortening-induced force depression (McGowan et al. 2010 idea)."""

    history_states = ("fd_work", "fd_transient")
    option_defaults = MappingProxyType(
        {
            **calibrated_fd_constants(),
            # Activation below which the muscle counts as deactivated (history reset).
            "active_threshold": 0.05,
        }
    )
    nonnegative_options = (
        "fd_work_coefficient",
        "fd_transient_coefficient",
        "fd_transient_time_constant_s",
        "active_threshold",
    )

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        if self.options["fd_transient_time_constant_s"] <= 0:
            raise ValueError(
                f"muscle model {self.name!r}: option fd_transient_time_constant_s must be > 0"
            )

    def depression(self, m: MathNamespace, s: MuscleContext, h: Mapping) -> Any:
        """FD normalised by Fmax."""
        o = self.options
        return s.activation * (o["fd_work_coefficient"] * h["fd_work"] + h["fd_transient"])

    def history_forces(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[Any, Any]:
        return 0.0 * s.activation, self.depression(m, s, h)

    def history_rates(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> dict[str, Any]:
        o = self.options
        active = s.fibre_force - s.passive
        power = m.fmax(active, 0.0) * m.fmax(-s.fibre_velocity, 0.0)  # normalised shortening power
        # Only an active muscle accumulates depression (matches the reset on deactivation).
        power = m.where(s.activation >= o["active_threshold"], power, 0.0)
        return {
            "fd_work": power,
            "fd_transient": o["fd_transient_coefficient"] * power
            - h["fd_transient"] / o["fd_transient_time_constant_s"],
        }

    def switching_functions(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        return m.stack([s.activation - self.options["active_threshold"]])

    def update_discrete(
        self, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        inactive = s.activation < self.options["active_threshold"]
        h = dict(h)
        for key in ("fd_work", "fd_transient"):
            h[key] = np.where(inactive, 0.0, h[key])
        return h, dict(d)
