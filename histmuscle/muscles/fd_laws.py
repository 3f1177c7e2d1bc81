"""The force-depression law of :mod:`hill_fd`, written once for numpy or CasADi values, that
both FD plugins (``hill_fd`` and its extension ``hill_fd_fe``, and ``hill_fd_fe_smooth``)
evaluate: its options and their calibration, the depression level, where it acts and the
rates of its two states. Forces are normalised by Fmax, work by Fmax l_opt; ``o`` is a
plugin's options (:data:`FD_OPTION_DEFAULTS`). The plugins differ only in how they gate: with
a discrete state or events (``hill_fd``) or with smooth switches (``hill_fd_fe_smooth``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

from histmuscle.maths import MathNamespace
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


FD_OPTION_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        **calibrated_fd_options(),
        # Activation below which the muscle counts as deactivated (history reset).
        "active_threshold": 0.05,
        # Dead band of "isometric" MTU velocity, l_opt per s (ours).
        "velocity_tolerance_lopt_per_s": 0.01,
    }
)
"""The FD options and their defaults."""
FD_NONNEGATIVE_OPTIONS = (*FD_CONSTANT_KEYS, "active_threshold", "velocity_tolerance_lopt_per_s")
FD_OPTION_RANGES: Mapping[str, tuple[float, float, str]] = MappingProxyType(
    {
        "active_threshold": (
            0.0,
            1.0,
            "an activation: at 1 or above the muscle never counts as active",
        )
    }
)


def check_fd_options(name: str, o: Mapping[str, Any]) -> None:
    """ValueError naming plugin ``name`` if its FD constants cannot make the law."""
    if o["fd_transient_time_constant_s"] <= 0:
        raise ValueError(f"muscle model {name!r}: option fd_transient_time_constant_s must be > 0")
    if o["fd_transient_shortening_fraction"] > 1.0:
        raise ValueError(
            f"muscle model {name!r}: option fd_transient_shortening_fraction must be "
            f"in [0, 1], got {o['fd_transient_shortening_fraction']}"
        )


def fd_gated(o: Mapping[str, Any]) -> bool:
    """True if the transient acts only while the MTU is not shortening."""
    return o["fd_transient_timing"] == "after_shortening"


def depression_level(
    o: Mapping[str, Any],
    m: MathNamespace,
    work: Any,
    transient: Any,
    gate: Callable[[], Any],
    positive: Callable[[Any], Any],
) -> Any:
    """d_eff, the depression per unit activation, from the work W and the transient z;
    ``gate()``: g of the ``after_shortening`` timing (called only with it), ``positive``: the
    max(z, 0) of the ``net_work`` drive."""
    z = transient
    if o["fd_transient_drive"] == "net_work":
        z = positive(z)
    if fd_gated(o):
        f = o["fd_transient_shortening_fraction"]
        z = (f + (1.0 - f) * gate()) * z
    level = o["fd_work_coefficient"] * work + z
    if o["fd_saturation"] > 0.0:
        level = level / (1.0 + o["fd_saturation"] * level)
    return level


def subtracted_depression(o: Mapping[str, Any], activation: Any, level: Callable[[], Any]) -> Any:
    """The FD subtracted from the contractile force, a d_eff (``level()``: d_eff, evaluated
    only if used); 0 for the multiplicative form, whose depression is
    :func:`crossbridge_factor`."""
    if o["fd_action"] != "subtractive":
        return 0.0 * activation
    return activation * level()


def crossbridge_factor(o: Mapping[str, Any], m: MathNamespace, level: Callable[[], Any]) -> Any:
    """1 - d_eff (at least :data:`MIN_CROSSBRIDGE_FACTOR`) of the multiplicative form, else 1
    (``level()``: d_eff, evaluated only if used)."""
    if o["fd_action"] != "multiplicative":
        return 1.0
    return m.fmax(1.0 - level(), MIN_CROSSBRIDGE_FACTOR)


def fd_rates(o: Mapping[str, Any], work_power: Any, drive: Any, transient: Any) -> dict[str, Any]:
    """dW/dt and dz/dt from the shortening power and the transient's drive P_z (both
    normalised, gated by activation)."""
    return {
        "fd_work": work_power,
        "fd_transient": o["fd_transient_coefficient"] * drive
        - transient / o["fd_transient_time_constant_s"],
    }
