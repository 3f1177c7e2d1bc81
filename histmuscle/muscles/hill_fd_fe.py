"""``hill_fd_fe``: Hill MTU + force depression + stretch-induced force enhancement.

McGowan, Neptune & Herzog (2013), Eqs. 1-6, with the force depression of :mod:`hill_fd`.
Forces are normalised by Fmax, lengths by l_opt (the paper's rest length L0):

- dL: MTU length gained during the current active stretch / L0, held at 0.25 (Hisey et al.
  2009). The stretch is measured on the MTU, as the experiments report it.
- FE_res = min(a dL^2 + b dL + c, cap(L)), with cap = inf for L > 1 (Eq. 1a), 0.03 F for
  0.85 < L <= 1 (Eq. 1b), 0.01 F below (Eq. 1c); L the normalised fibre length and F the
  isometric Hill force a f_L. The limb is set from L when a stretch starts, and then changes
  only once L is 0.005 past a boundary (hysteresis; the paper's discontinuity otherwise traps
  the fibre at L = 1). The min() is
  the paper's "FE_res grows along Eq. 1a until it reaches the 3 % or 1 % target".
- FE_dyn = 2.0 FE_res (Eq. 2) while the active MTU lengthens.
- FE_trans = A exp(k t) (default) or max(A (1 + k t), 0) (option ``fe_transient_form``), with
  A = FE_dyn - FE_res and dL at the end of the stretch, t the time since then and
  k = 9.61 dL^2 - 5.44 dL per s (Eq. 4). The paper's Eq. 3 is missing from its text; the
  exponential form with Eq. 4's k fits the Herzog & Leonard (2002) traces.
- FE_total (Eq. 5) = FE_dyn while lengthening, FE_res + FE_trans while isometric after a
  stretch, 0 while shortening, before any active stretch, and after deactivation.
  "Lengthening/isometric/shortening" uses the MTU velocity with a dead band of
  ``velocity_tolerance_lopt_per_s`` (a measured or simulated length is never exactly constant).

The phase (none / stretching / after a stretch) and the quantities frozen at its changes are
discrete states, updated by the integrator at the sign changes of :meth:`switching_functions`.
FE scales with the activation like FD (see :mod:`hill_fd`); at full activation it is Eqs. 1-6.
The equations shared with :mod:`hill_fd_fe_smooth` are in :mod:`history_laws`.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.muscles.base import MuscleContext
from histmuscle.muscles.hill_fd import HillFD
from histmuscle.muscles.history_laws import (
    FE_NONNEGATIVE_OPTIONS,
    FE_OPTION_CHOICES,
    FE_OPTION_DEFAULTS,
    FE_OPTION_RANGES,
    residual_caps,
    residual_polynomial,
    transient_rate,
)
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.registry import register

NONE, STRETCHING, AFTER_STRETCH = 0.0, 1.0, 2.0  # fe_phase
ASCENDING, PLATEAU, DESCENDING = 0.0, 1.0, 2.0  # fe_limb: L < 0.85, 0.85 < L < 1, L > 1
_NO_CAP = 1e9


@register("hill_fd_fe")
class HillFDFE(HillFD):
    """Hill MTU + force depression + stretch-induced force enhancement (McGowan et al. 2013)."""

    discrete_states = (
        "fe_phase",
        "fe_limb",
        "fe_start_length_m",
        "fe_stretch_end",
        "fe_end_time_s",
        "fe_amp",
    )
    option_defaults = MappingProxyType({**HillFD.option_defaults, **FE_OPTION_DEFAULTS})
    nonnegative_options = HillFD.nonnegative_options + FE_NONNEGATIVE_OPTIONS
    option_choices = MappingProxyType({**HillFD.option_choices, **FE_OPTION_CHOICES})
    option_ranges = MappingProxyType({**HillFD.option_ranges, **FE_OPTION_RANGES})

    # --- the equations (numpy or CasADi) -------------------------------------------------
    def stretch(self, m: MathNamespace, p: MuscleParams, s: MuscleContext, d: Mapping) -> Any:
        """dL: normalised active stretch so far (while stretching) or at its end (after)."""
        now = (s.l_mtu_m - d["fe_start_length_m"]) / m.const(p.l_opt_m)
        now = m.clip(now, 0.0, self.options["fe_max_stretch"])
        return m.where(d["fe_phase"] == STRETCHING, now, d["fe_stretch_end"])

    def residual(self, m: MathNamespace, s: MuscleContext, d: Mapping, dl: Any) -> Any:
        """FE_res per unit activation, Eqs. 1a-1c (the limb is the discrete state fe_limb)."""
        plateau, ascending = residual_caps(self.options, s.active_fl)
        limb = d["fe_limb"]
        cap = m.where(limb == DESCENDING, _NO_CAP, m.where(limb == PLATEAU, plateau, ascending))
        return m.fmax(m.fmin(residual_polynomial(self.options, dl), cap), 0.0)

    def transient(self, m: MathNamespace, s: MuscleContext, d: Mapping) -> Any:
        """FE_trans per unit activation (Eqs. 3-4)."""
        o = self.options
        k = transient_rate(o, d["fe_stretch_end"])
        t = m.fmax(s.t - d["fe_end_time_s"], 0.0)
        if o["fe_transient_form"] == "exponential":
            return d["fe_amp"] * m.exp(k * t)
        return m.fmax(d["fe_amp"] * (1.0 + k * t), 0.0)

    def enhancement(self, m: MathNamespace, p: MuscleParams, s: MuscleContext, d: Mapping) -> Any:
        """FE_total normalised by Fmax (Eq. 5, scaled by activation)."""
        res = self.residual(m, s, d, self.stretch(m, p, s, d))
        phase = d["fe_phase"]
        per_activation = m.where(
            phase == STRETCHING,
            self.options["fe_dyn_factor"] * res,
            m.where(phase == AFTER_STRETCH, res + self.transient(m, s, d), 0.0),
        )
        return s.activation * per_activation

    def history_forces(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[Any, Any]:
        return self.enhancement(m, p, s, d), self.depression(m, p, s, h, d)

    # --- discrete events ----------------------------------------------------------------
    def switching_functions(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        # Rows that cannot change anything are held at a constant sign: the velocity rows of
        # an inactive muscle (it stays in phase NONE whatever it does; when it activates the
        # activation row crosses at the same time), the shortening row and the limb rows before
        # a stretch (the limb is set when a stretch starts). Without the holds, 284 of the
        # default jump's 337 crossings changed nothing or only an unused limb.
        o = self.options
        tol = o["velocity_tolerance_lopt_per_s"] * m.const(p.l_opt_m)
        v, lm, hy = s.v_mtu_m_per_s, s.fibre_length, o["fe_limb_hysteresis"]
        active = s.activation - o["active_threshold"]
        tracked = d["fe_phase"] != NONE
        edges = (1.0 + hy, 1.0 - hy, o["fe_ascending_limit"] + hy, o["fe_ascending_limit"] - hy)
        return m.stack(
            [
                m.where(active >= 0.0, v - tol, -1.0),
                m.where(tracked, v + tol, 1.0),
                active,
                *(m.where(tracked, lm - e, 1.0) for e in edges),
                *self.fd_gate_rows(m, p, s),
            ]
        )

    def update_discrete(
        self, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        h, d = super().update_discrete(p, s, h, d)
        o = self.options
        tol = o["velocity_tolerance_lopt_per_s"] * p.l_opt_m
        phase = d["fe_phase"]
        v = np.broadcast_to(s.v_mtu_m_per_s, phase.shape)
        active = s.activation >= o["active_threshold"]
        new = np.where(
            ~active | (v < -tol),
            NONE,
            np.where(v > tol, STRETCHING, np.where(phase != NONE, AFTER_STRETCH, NONE)),
        )
        d = {k: np.array(val, dtype=float, copy=True) for k, val in d.items()}
        starts = (new == STRETCHING) & (phase == NONE)
        # The limb of Eqs. 1a-1c: at a stretch's start from the fibre length, then with the
        # hysteresis; before a stretch it is not used (held at ASCENDING).
        lm = np.broadcast_to(s.fibre_length, phase.shape)
        limb = np.where(
            starts,
            self._limb(lm, d["fe_limb"], 0.0),
            self._limb(lm, d["fe_limb"], o["fe_limb_hysteresis"]),
        )
        d["fe_limb"] = np.where(new == NONE, ASCENDING, limb)
        d["fe_start_length_m"] = np.where(starts, s.l_mtu_m, d["fe_start_length_m"])
        ends = (new == AFTER_STRETCH) & (phase == STRETCHING)
        if ends.any():
            dl = self.stretch(NUMPY, p, s, d)
            res = self.residual(NUMPY, s, d, dl)
            d["fe_stretch_end"] = np.where(ends, dl, d["fe_stretch_end"])
            d["fe_end_time_s"] = np.where(ends, s.t, d["fe_end_time_s"])
            d["fe_amp"] = np.where(ends, (o["fe_dyn_factor"] - 1.0) * res, d["fe_amp"])
        d["fe_phase"] = new
        return h, d

    def dynamics_discrete(self, d: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        # What enhancement() reads per phase: nothing but the phase before a stretch (FE = 0),
        # limb and start length while stretching, limb and the frozen end values after it.
        # Limb changes of a muscle that is not enhanced then need no solver restart.
        phase = np.asarray(d["fe_phase"])
        out = {k: np.array(v, dtype=float, copy=True) for k, v in d.items()}
        out["fe_limb"][phase == NONE] = 0.0
        out["fe_start_length_m"][phase != STRETCHING] = 0.0
        after = phase == AFTER_STRETCH
        for k in ("fe_stretch_end", "fe_end_time_s", "fe_amp"):
            out[k][~after] = 0.0
        return out

    def _limb(self, lm: np.ndarray, old: np.ndarray, hy: float) -> np.ndarray:
        """Limb of the force-length curve, changed only past +-``hy`` of a boundary."""
        low = self.options["fe_ascending_limit"]
        up = np.where(lm > 1.0 + hy, DESCENDING, np.where(lm > low + hy, PLATEAU, ASCENDING))
        down = np.where(lm < low - hy, ASCENDING, np.where(lm < 1.0 - hy, PLATEAU, DESCENDING))
        return np.maximum(np.minimum(old, down), up)
