"""``hill_fd_fe_smooth``: a differentiable ``hill_fd_fe`` for direct collocation.

The equations are those of :mod:`hill_fd_fe` (McGowan, Neptune & Herzog 2013, Eqs. 1-6) and
:mod:`hill_fd` (work-based force depression), with the same option constants and
the same laws (Eqs. 1a-1c and 4 from :mod:`history_laws`, FD from :mod:`fd_laws`).
What changes is how the history is carried: there are no discrete states and no events
(:meth:`switching_functions` returns None);
every switch of Eq. 5 is a smooth function with a width option, and the history is four ODE
states. So CasADi + IPOPT can differentiate the whole model, and the forward simulator runs
it as an ordinary (stiff) ODE.

Units: lengths normalised by l_opt, velocities in l_opt/s, forces normalised by Fmax, time s.

History states (all >= 0 by construction, but z with the ``net_work`` drive; zero before any
activity):

- ``fd_work`` W and ``fd_transient`` z: as in :mod:`hill_fd` (the same rate and depression
  functions, :func:`fd_laws.fd_rates` and :func:`fd_laws.depression_level`, and the same FD form
  options), dW/dt = P, dz/dt = c_trans P_z - z / tau_trans, with the shortening power
  P = f_act^+ v_sh^+ gated smoothly by the activation switch instead of
  ``where(a >= threshold)`` (and P_z = P, or P minus the lengthening power f_act^+ v_len^+ for
  ``net_work``, whose max(z, 0) is the smooth positive part below). The ``after_shortening``
  gate is 1 - S_sh (the smooth MTU-shortening switch below) instead of a discrete state.
- ``fe_stretch`` dL (l_opt): MTU length gained during the current active stretch,
  d dL/dt = S_act S_len v^+ - R dL. It grows with the lengthening velocity while the muscle is
  active and lengthening, is held while isometric, and decays toward 0 with the fast time
  constant ``smooth_reset_time_constant_s`` (5 ms) while the MTU shortens or the muscle is
  inactive: "FE is abolished as soon as shortening starts" (Eq. 5) and the history is reset
  on deactivation, both within ~3 time constants. The 25 % cap (Hisey et al. 2009) is applied
  to the state by a smooth min: dL_eff = smin(dL, 0.25).
- ``fe_transient_factor`` y (dimensionless): FE_trans = A y with A = FE_dyn - FE_res =
  (dyn_factor - 1) FE_res(dL_eff, L). While stretching, y relaxes to 1 with
  ``smooth_phase_time_constant_s``, so FE = FE_res (1 + (dyn - 1) y) = FE_dyn (Eq. 2); while
  isometric after the stretch, dy/dt = k(dL) y, i.e. y = exp(k t) and FE_trans = A exp(k t)
  (Eqs. 3-4, the ``exponential`` form), or dy/dt = k g(y) with g(y) = y / sqrt(y^2 + w^2) a
  smooth sign, i.e. y = max(1 + k t, 0) (the ``linear`` form: g is the smooth "FE_trans >= 0").
  y is thus the phase state (1 = stretching/just stretched, decaying = after the stretch,
  0 = none) and the time since the stretch end in one: tracking a constant target (1) has no
  lag, unlike tracking A(t) itself, and A needs no frozen copy because dL is held while
  isometric. (A uses the current fibre length L, not the one at the stretch end; they differ
  only on the plateau/ascending limb, where A is 3 % / 1 % of the current Hill force anyway.)

Smooth functions and why each was chosen (default widths in brackets):

- Velocity switches (``smooth_velocity_width_lopt_per_s`` [0.001 l_opt/s]):
  S_len = M(v) step(v - tol), S_sh = M(v) step(-v - tol), centred on the edges of hill_fd_fe's
  dead band tol = ``velocity_tolerance_lopt_per_s`` (0.01), times M(v) = v^2 / (v^2 + w^2).
  Without M the tanh tails leak e^(-2 tol / w) at v = 0: times 1/tau_reset, that would bleed
  the residual FE away during a long isometric hold once w > ~tol / 5 (and make y relax
  toward 1 while isometric). M is exactly 0 at v = 0 and ~1 beyond a few w, so an exactly
  isometric MTU is exactly "isometric" (S_len = S_sh = 0) at any width. The width must stay
  well below the slowest ramp (3 mm/s = 0.083 l_opt/s for the cat soleus).
- Positive parts x^+ (velocity or force): x^2 step(x, w) / sqrt(x^2 + w^2): C-infinity,
  exactly 0 at x = 0 (no work or stretch is accumulated while exactly isometric, unlike
  ``smooth_max0`` which is w/2 there), >= 0 everywhere (so W, z and dL cannot go negative),
  and x - x^+ = O(w^2 / x) for x >> w.
- Activation switch (``smooth_activation_width`` [0.005]): S_act = step(a - a_thr), a_thr =
  ``active_threshold`` (0.05). The reset on deactivation becomes a relaxation of all history
  states to 0 at rate (1 - S_act) / tau_reset: no reset event is needed.
- Reset / abolition (``smooth_reset_time_constant_s`` [5 ms]): R = (1 - S_act (1 - S_sh)) /
  tau_reset for dL and y; (1 - S_act) / tau_reset for W and z (FD survives shortening, not
  deactivation). 5 ms is short against the 4-27 mm/s ramps (>= 110 ms) yet keeps the ODE
  only mildly stiff for LSODA / BDF and for collocation meshes of a few ms.
- Stretch cap and limb selection (``smooth_length_width`` [0.005 l_opt]): dL_eff =
  smin(dL, 0.25); limb weights S_desc = step(L - 1), S_plat = step(L - 0.85) (the same width
  as hill_fd_fe's limb hysteresis, which a smooth model cannot have). The smooth min is
  smin(x, c) = x - [max0_w(x - c) - max0_w(-c)] with max0_w the namespace's ``smooth_max0``:
  within w/2 of min(x, c), monotone, and exactly 0 at x = 0 (so dL = 0 gives FE = 0).
- min(Eq. 1a, 3 % / 1 % of the Hill force) (``smooth_force_width`` [0.001 Fmax]): the same
  smooth min, on the force scale: FE_res = S_desc P + (1 - S_desc)(S_plat smin(P, 0.03 F) +
  (1 - S_plat) smin(P, 0.01 F)); a blend of the three limbs' residuals, never of the caps
  (blending an "infinite" cap would leak it into the other limbs).
- Linear-form floor (``smooth_transient_width`` [0.01, fraction of A]): g(y) above.

As in hill_fd_fe, FE and FD are multiplied by the activation.

Sharp limit: as every width and fast time constant -> 0 the model approaches hill_fd_fe
(``tests/muscles/test_smooth_plugin.py``: force RMSE on the nine Herzog & Leonard 2002 ramps
and a stretch-shorten cycle falls with the width, <= 0.16 N at the defaults). Two differences
remain at any width, both from hill_fd_fe's limb switch: its hysteresis (+-0.005 l_opt at
L = 1 and 0.85), and its FE jump at L = 1 (~4 N for the cat soleus), whose fibre recoil it
counts as FD work (an RMSE floor ~0.1 N on the 9 mm stretches).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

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
    fd_rates,
    subtracted_depression,
)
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

# Options of hill_fd_fe that have no meaning here (limb hysteresis cannot be smooth).
_DROPPED = ("fe_limb_hysteresis",)
SMOOTHING_DEFAULTS: Mapping[str, float] = MappingProxyType(
    {
        "smooth_velocity_width_lopt_per_s": 0.001,
        "smooth_length_width": 0.005,
        "smooth_force_width": 0.001,
        "smooth_activation_width": 0.005,
        "smooth_transient_width": 0.01,
        "smooth_reset_time_constant_s": 0.005,
        "smooth_phase_time_constant_s": 0.005,
    }
)
"""The width / time-constant options and their defaults (all must be > 0)."""


def positive_part(m: MathNamespace, x: Any, width: Any) -> Any:
    """C-infinity max(x, 0): ``x^2 step(x, w) / sqrt(x^2 + w^2)``; >= 0, exactly 0 at x = 0."""
    return x * x * m.smooth_step(x, width) / m.sqrt(x * x + width * width)


def smooth_min(m: MathNamespace, x: Any, cap: Any, width: Any) -> Any:
    """C-infinity min(x, cap) for x >= 0, cap >= 0: within width/2 of it, exactly 0 at x = 0."""
    return x - (m.smooth_max0(x - cap, width) - m.smooth_max0(-cap, width))


@register("hill_fd_fe_smooth")
class HillFDFESmooth(MuscleModel):
    """Smooth hill_fd_fe for direct collocation: FE/FD history as ODE states, no events."""

    history_states = ("fd_work", "fd_transient", "fe_stretch", "fe_transient_factor")
    option_defaults = MappingProxyType(
        {
            **FD_OPTION_DEFAULTS,
            **{k: v for k, v in FE_OPTION_DEFAULTS.items() if k not in _DROPPED},
            **SMOOTHING_DEFAULTS,
        }
    )
    nonnegative_options = (
        FD_NONNEGATIVE_OPTIONS
        + tuple(k for k in FE_NONNEGATIVE_OPTIONS if k not in _DROPPED)
        + tuple(SMOOTHING_DEFAULTS)
    )
    option_choices = MappingProxyType({**FD_FORM_CHOICES, **FE_OPTION_CHOICES})
    option_ranges = MappingProxyType(
        {**FD_OPTION_RANGES, **{k: v for k, v in FE_OPTION_RANGES.items() if k not in _DROPPED}}
    )

    collocation = True
    smoothing_widths = tuple(SMOOTHING_DEFAULTS)

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        check_fd_options(self.name, self.options)
        zero = [k for k in SMOOTHING_DEFAULTS if self.options[k] <= 0]
        if zero:
            raise ValueError(
                f"muscle model {self.name!r}: option(s) {zero} must be > 0 "
                "(use hill_fd_fe for the sharp model)"
            )

    # --- smooth switches -----------------------------------------------------------------
    def switches(self, m: MathNamespace, p: MuscleParams, s: MuscleContext) -> dict[str, Any]:
        """Smooth indicators in [0, 1]: active, MTU lengthening, MTU shortening."""
        o = self.options
        wv, tol = o["smooth_velocity_width_lopt_per_s"], o["velocity_tolerance_lopt_per_s"]
        v = s.v_mtu_m_per_s / m.const(p.l_opt_m)
        # v^2 / (v^2 + w^2): exactly 0 at v = 0, so an exactly isometric MTU leaks nothing
        # through the tanh tails (which are e^(-2 tol / w) at v = 0).
        moving = v * v / (v * v + wv * wv)
        return {
            "v": v,
            "active": m.smooth_step(
                s.activation - o["active_threshold"], o["smooth_activation_width"]
            ),
            "lengthening": moving * m.smooth_step(v - tol, wv),
            "shortening": moving * m.smooth_step(-v - tol, wv),
        }

    def transient_gate(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, d: Mapping
    ) -> Any:
        """1 - S_sh: the smooth "MTU not shortening" of the after-shortening FD timing."""
        return 1.0 - self.switches(m, p, s)["shortening"]

    def depression_level(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping
    ) -> Any:
        """d_eff (hill_fd's law) with the smooth after-shortening gate and the smooth positive
        part (width ``smooth_force_width``) for the net-work max(z, 0)."""
        return depression_level(
            self.options,
            m,
            h["fd_work"],
            h["fd_transient"],
            lambda: self.transient_gate(m, p, s, {}),
            lambda z: positive_part(m, z, self.options["smooth_force_width"]),
        )

    def crossbridge_factor(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> Any:
        return crossbridge_factor(self.options, m, lambda: self.depression_level(m, p, s, h))

    def capped_stretch(self, m: MathNamespace, h: Mapping) -> Any:
        """dL_eff = smin(dL, fe_max_stretch) (l_opt)."""
        o = self.options
        return smooth_min(m, h["fe_stretch"], o["fe_max_stretch"], o["smooth_length_width"])

    def smooth_residual(self, m: MathNamespace, s: MuscleContext, dl: Any) -> Any:
        """FE_res per unit activation (Eqs. 1a-1c) with smooth limb weights and smooth mins."""
        o = self.options
        # Eq. 1a, >= 0 as on hill_fd_fe's descending limb.
        poly = m.fmax(residual_polynomial(o, dl), 0.0)
        wl, wf = o["smooth_length_width"], o["smooth_force_width"]
        plateau_cap, ascending_cap = residual_caps(o, s.active_fl)
        plateau = smooth_min(m, poly, plateau_cap, wf)
        ascending = smooth_min(m, poly, ascending_cap, wf)
        s_desc = m.smooth_step(s.fibre_length - 1.0, wl)
        s_plat = m.smooth_step(s.fibre_length - o["fe_ascending_limit"], wl)
        return s_desc * poly + (1.0 - s_desc) * (s_plat * plateau + (1.0 - s_plat) * ascending)

    # --- plugin interface ----------------------------------------------------------------
    def enhancement_smooth(self, m: MathNamespace, s: MuscleContext, h: Mapping) -> Any:
        """FE_total normalised by Fmax: a FE_res (1 + (dyn - 1) y) (Eqs. 2, 3, 5)."""
        res = self.smooth_residual(m, s, self.capped_stretch(m, h))
        dyn = self.options["fe_dyn_factor"]
        return s.activation * res * (1.0 + (dyn - 1.0) * h["fe_transient_factor"])

    def history_forces(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> tuple[Any, Any]:
        fd = subtracted_depression(
            self.options, s.activation, lambda: self.depression_level(m, p, s, h)
        )
        return self.enhancement_smooth(m, s, h), fd

    def history_rates(
        self, m: MathNamespace, p: MuscleParams, s: MuscleContext, h: Mapping, d: Mapping
    ) -> dict[str, Any]:
        o = self.options
        sw = self.switches(m, p, s)
        act = sw["active"]
        wv, tau = o["smooth_velocity_width_lopt_per_s"], o["smooth_reset_time_constant_s"]
        # FD (hill_fd's law), shortening power gated smoothly by the activation switch.
        active_force = s.fibre_force - s.passive
        force = positive_part(m, active_force, o["smooth_force_width"])
        power = act * force * positive_part(m, -s.fibre_velocity, wv)
        drive = power
        if o["fd_transient_drive"] == "net_work":
            drive = power - act * force * positive_part(m, s.fibre_velocity, wv)
        fd = fd_rates(o, power, drive, h["fd_transient"])
        fd_reset = (1.0 - act) / tau
        # FE history: stretch length and transient factor.
        stretching = act * sw["lengthening"]
        isometric = act * (1.0 - sw["lengthening"] - sw["shortening"])  # >= 0
        fe_reset = (1.0 - act * (1.0 - sw["shortening"])) / tau
        y = h["fe_transient_factor"]
        k = transient_rate(o, self.capped_stretch(m, h))
        if o["fe_transient_form"] == "exponential":
            decay = k * y
        else:
            wy = o["smooth_transient_width"]
            decay = k * y / m.sqrt(y * y + wy * wy)
        return {
            "fd_work": fd["fd_work"] - fd_reset * h["fd_work"],
            "fd_transient": fd["fd_transient"] - fd_reset * h["fd_transient"],
            "fe_stretch": stretching * positive_part(m, sw["v"], wv) - fe_reset * h["fe_stretch"],
            "fe_transient_factor": stretching * (1.0 - y) / o["smooth_phase_time_constant_s"]
            + isometric * decay
            - fe_reset * y,
        }

    # No discrete states: the deactivation reset is the smooth relaxation in history_rates.
