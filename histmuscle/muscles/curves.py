"""Normalised Hill-type muscle curves of De Groote et al. (2016), written once for numpy and CasADi.

De Groote F, Kinney AL, Rao AV, Fregly BJ (2016) "Evaluation of direct collocation optimal
control problem formulations for solving the muscle redundancy problem", Ann Biomed Eng
44:2922-2936 (supplement). Constants as implemented in OpenSim 4.6's
``DeGrooteFregly2016Muscle`` (its header documents the two changes from the paper: ``d1``/``d4``
solved so the force-velocity curve passes through (-1, 0) and (0, 1), and the tendon curve's
``c2 = 1``, ``c3 = 0.2`` so that it is zero at slack length). The tests compare every curve here
with OpenSim's at many points.

Lengths are normalised by the optimal fibre length (fibre) or the tendon slack length (tendon);
velocities by ``vmax * l_opt`` (negative = shortening); forces by Fmax.
"""

from __future__ import annotations

from typing import Any

from histmuscle.maths import MathNamespace

# Active force-length: sum of three Gaussian-like terms (b1, b2, b3, b4) each.
# De Groote et al. 2016 / OpenSim DeGrooteFregly2016Muscle (b11 adjusted so f(1) = 1).
_ACTIVE_FL_TERMS = (
    (0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465),
    (0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188),
    (0.1, 1.0, 0.353553390593274, 0.0),
)
# Force-velocity (asinh form), De Groote et al. 2016 with OpenSim's d1, d4.
FV_D1 = -0.3211346127989808
FV_D2 = -8.149
FV_D3 = -0.374
FV_D4 = 0.8825327733249912
# Passive fibre force: exponential, shape kPE = 4 and zero at l = 0.2 (De Groote et al. 2016;
# OpenSim's minimum normalised fibre length 0.2).
PASSIVE_KPE = 4.0
PASSIVE_MIN_LENGTH = 0.2
# Domain of the fibre curves, l_opt: OpenSim's DeGrooteFregly2016Muscle bounds the normalised
# fibre length to [0.2, 1.8] (m_minNormFiberLength, m_maxNormFiberLength). At 1.8 the active
# curve is 0.03 and the passive curve (strain 0.6 at 1 Fmax) 3.8 Fmax.
MAX_FIBRE_LENGTH = 1.8
# Far outside that domain, l_opt: at 2.5 the active curve is 4e-4 and the passive curve
# 400 Fmax (1.8e7 Fmax at the cat soleus's fitted strain 0.29) -- no muscle stretches so far,
# so results there are refused rather than reported.
FIBRE_LENGTH_REFUSED = 2.5
# Tendon: c1 exp(kT (l - c2)) - c3 (De Groote et al. 2016, OpenSim's c2 = 1, c3 = 0.2).
TENDON_C1 = 0.2
TENDON_C2 = 1.0
TENDON_C3 = 0.2


def active_force_length(m: MathNamespace, l_norm: Any) -> Any:
    """Active force-length multiplier (1 at l_norm = 1)."""
    total = 0.0
    for b1, b2, b3, b4 in _ACTIVE_FL_TERMS:
        total = total + b1 * m.exp(-0.5 * (l_norm - b2) ** 2 / (b3 + b4 * l_norm) ** 2)
    return total


def force_velocity(m: MathNamespace, v_norm: Any) -> Any:
    """Force-velocity multiplier; 0 at v_norm = -1 (vmax shortening), 1 isometric."""
    z = FV_D2 * v_norm + FV_D3
    return FV_D1 * m.log(z + m.sqrt(z * z + 1.0)) + FV_D4


def force_velocity_inverse(m: MathNamespace, fv: Any) -> Any:
    """Normalised fibre velocity that gives the force-velocity multiplier ``fv`` (all reals)."""
    return (m.sinh((fv - FV_D4) / FV_D1) - FV_D3) / FV_D2


def passive_force_length(m: MathNamespace, l_norm: Any, strain_at_one: Any = 0.6) -> Any:
    """Passive fibre force; ``strain_at_one`` is the fibre strain at 1 Fmax (OpenSim e0 = 0.6)."""
    offset = m.exp(PASSIVE_KPE * (PASSIVE_MIN_LENGTH - 1.0) / strain_at_one)
    return (m.exp(PASSIVE_KPE * (l_norm - 1.0) / strain_at_one) - offset) / (
        m.exp(PASSIVE_KPE) - offset
    )


def tendon_force_length(m: MathNamespace, lt_norm: Any, strain_at_one: Any = 0.049) -> Any:
    """Tendon force (negative when slack, as OpenSim's; see :func:`tendon_force`)."""
    k_t = m.log((1.0 + TENDON_C3) / TENDON_C1) / strain_at_one
    return TENDON_C1 * m.exp(k_t * (lt_norm - TENDON_C2)) - TENDON_C3


def tendon_force(m: MathNamespace, lt_norm: Any, strain_at_one: Any = 0.049) -> Any:
    """Tendon force used in the MTU: the curve, clamped at 0 (a slack tendon cannot push)."""
    return m.fmax(tendon_force_length(m, lt_norm, strain_at_one), 0.0)


def tendon_length_at_force(m: MathNamespace, f_norm: Any, strain_at_one: Any = 0.049) -> Any:
    """Inverse of :func:`tendon_force_length` (normalised tendon length at force f_norm >= 0)."""
    k_t = m.log((1.0 + TENDON_C3) / TENDON_C1) / strain_at_one
    return TENDON_C2 + m.log((f_norm + TENDON_C3) / TENDON_C1) / k_t
