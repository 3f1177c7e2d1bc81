"""The force-enhancement equations of McGowan, Neptune & Herzog (2013) that both FE plugins use.

:mod:`hill_fd_fe` (discrete phases, events) and :mod:`hill_fd_fe_smooth` (ODE states, smooth
switches) carry the history differently but evaluate the same laws, written here once for
numpy or CasADi values. Forces are normalised by Fmax, lengths by l_opt (the paper's L0), dL is
the normalised active stretch and ``o`` a plugin's options (:data:`FE_OPTION_DEFAULTS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

FE_OPTION_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        # Eq. 1a, mean of the 3, 9 and 27 mm/s fits (McGowan et al. 2013).
        "fe_res_a": -2.00,
        "fe_res_b": 1.10,
        "fe_res_c": 0.00,
        # Eqs. 1b, 1c: fractions of the Hill force on the plateau / ascending limb and the
        # limb boundary (Lee et al. 2001; Hisey et al. 2009).
        "fe_plateau_fraction": 0.03,
        "fe_ascending_fraction": 0.01,
        "fe_ascending_limit": 0.85,
        # Eq. 2.
        "fe_dyn_factor": 2.0,
        # Force that Eq. 1a's FE is normalised by, as a multiple of this muscle's Fmax
        # (1 = its own Fmax; the in situ fit uses the paper's 28.6 N / fitted Fmax).
        "fe_force_ratio": 1.0,
        # Eq. 4, per s.
        "fe_k_a": 9.61,
        "fe_k_b": -5.44,
        "fe_k_c": 0.0,
        # Stretch beyond 25 % of L0 adds no FE (Hisey et al. 2009).
        "fe_max_stretch": 0.25,
        "fe_transient_form": "exponential",
        # Hysteresis of the limb (Eq. 1a/1b/1c) switch, in l_opt (ours): without it the
        # FE jump at L = 1 holds the fibre in a sliding mode there and stalls the solver.
        "fe_limb_hysteresis": 0.005,
    }
)
"""The FE options and their defaults."""
FE_NONNEGATIVE_OPTIONS = (
    "fe_plateau_fraction",
    "fe_ascending_fraction",
    "fe_ascending_limit",
    "fe_dyn_factor",
    "fe_force_ratio",
    "fe_max_stretch",
    "fe_limb_hysteresis",
)
FE_OPTION_RANGES: Mapping[str, tuple[float, float, str]] = MappingProxyType(
    {
        "fe_ascending_limit": (
            0.2,
            1.0,
            "a fibre length, l_opt, below the plateau at 1 and above the shortest fibre 0.2",
        ),
        # the limb changes grow as 1 / hysteresis (in situ stretch-shorten cycle with 4 mm: 5
        # events at 5e-3, 29 at 1e-5, 255 at 1e-6)
        "fe_limb_hysteresis": (
            1e-6,
            0.05,
            "l_opt; at 0 the FE force's jump at L = 1 holds the fibre in a sliding mode whose "
            "switching never ends",
        ),
    }
)
"""FE options with a range (see :attr:`MuscleModel.option_ranges`)."""
FE_OPTION_CHOICES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"fe_transient_form": ("exponential", "linear")}
)


def residual_polynomial(o: Mapping[str, Any], dl: Any) -> Any:
    """Eq. 1a: FE_res per unit activation on the descending limb (no cap)."""
    return o["fe_force_ratio"] * (o["fe_res_a"] * dl * dl + o["fe_res_b"] * dl + o["fe_res_c"])


def residual_caps(o: Mapping[str, Any], active_fl: Any) -> tuple[Any, Any]:
    """Eqs. 1b, 1c: the caps of FE_res on the plateau and on the ascending limb, fractions of
    the isometric Hill force per unit activation (the active force-length multiplier)."""
    return o["fe_plateau_fraction"] * active_fl, o["fe_ascending_fraction"] * active_fl


def transient_rate(o: Mapping[str, Any], dl: Any) -> Any:
    """Eq. 4: k of the transient FE_trans = A exp(k t), per s, from dL at the stretch's end."""
    return o["fe_k_a"] * dl * dl + o["fe_k_b"] * dl + o["fe_k_c"]
