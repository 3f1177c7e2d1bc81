"""Immutable, validated musculotendon parameters (arrays over MTUs)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

# Activation time constants: SIMM / Dynamics Pipeline defaults used by the Neptune group
# (tau_act ~ 11 ms, tau_deact ~ 68 ms; literature values span 10-20 ms and 30-60 ms).
DEFAULT_TAU_ACT_S = 0.011
DEFAULT_TAU_DEACT_S = 0.068
# DeGroote-Fregly / OpenSim defaults: tendon strain 4.9 % and passive fibre strain 60 % at 1 Fmax.
DEFAULT_TENDON_STRAIN = 0.049
DEFAULT_PASSIVE_STRAIN = 0.6
# Thelen 2003 / gait2392 default maximum contraction velocity (optimal fibre lengths per second).
DEFAULT_VMAX_LOPT_PER_S = 10.0

_POSITIVE = (
    "fmax_N",
    "l_opt_m",
    "tendon_slack_m",
    "vmax_lopt_per_s",
    "tau_act_s",
    "tau_deact_s",
    "tendon_strain",
    "passive_strain",
)


@dataclass(frozen=True, eq=False)
class MuscleParams:
    """Parameters of ``n`` musculotendon units; every field is an array of length ``n``.

    Attributes are SI: forces in N, lengths in m, angles in rad, times in s; ``vmax_lopt_per_s``
    is in optimal fibre lengths per second; strains are dimensionless.
    Scalars given to the constructor are broadcast to all MTUs. Construction validates every
    value and raises ``ValueError`` naming the parameter and the muscle.
    """

    names: tuple[str, ...]
    fmax_N: np.ndarray
    l_opt_m: np.ndarray
    tendon_slack_m: np.ndarray
    pennation_rad: Any = 0.0
    vmax_lopt_per_s: Any = DEFAULT_VMAX_LOPT_PER_S
    tau_act_s: Any = DEFAULT_TAU_ACT_S
    tau_deact_s: Any = DEFAULT_TAU_DEACT_S
    tendon_strain: Any = DEFAULT_TENDON_STRAIN
    passive_strain: Any = DEFAULT_PASSIVE_STRAIN

    def __post_init__(self) -> None:
        names = (self.names,) if isinstance(self.names, str) else tuple(self.names)
        if not names:
            raise ValueError("MuscleParams needs at least one muscle name")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate muscle names in {names}")
        object.__setattr__(self, "names", names)
        n = len(names)
        for f in fields(self):
            if f.name == "names":
                continue
            raw = getattr(self, f.name)
            try:
                arr = np.array(raw, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{f.name} must be numeric, got {raw!r}") from None
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if arr.shape != (n,):
                raise ValueError(f"{f.name} has shape {arr.shape}; expected ({n},) for {n} muscles")
            for name, value in zip(names, arr):
                bad = not math.isfinite(value)
                if f.name in _POSITIVE:
                    bad = bad or value <= 0.0
                elif f.name == "pennation_rad":
                    bad = bad or not (0.0 <= value < math.pi / 2)
                if bad:
                    rule = "in [0, pi/2)" if f.name == "pennation_rad" else "positive and finite"
                    raise ValueError(f"muscle {name!r}: {f.name} must be {rule}, got {value!r}")
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)

    @property
    def n(self) -> int:
        """Number of MTUs."""
        return len(self.names)

    @property
    def fibre_width_m(self) -> np.ndarray:
        """Constant fibre 'height' l_opt sin(pennation at optimal length), in m."""
        return self.l_opt_m * np.sin(self.pennation_rad)

    def replace(self, **changes: Any) -> MuscleParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def index(self, name: str) -> int:
        """Position of muscle ``name``; a clear error if it is unknown."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown muscle {name!r}; muscles are {list(self.names)}") from None
