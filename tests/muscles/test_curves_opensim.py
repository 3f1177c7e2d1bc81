"""The DeGroote-Fregly curves against OpenSim 4.6, and the static equilibrium against brentq.

OpenSim and CasADi cannot share a process (OpenSim bundles its own CasADi build), so every
OpenSim evaluation runs in a subprocess that returns JSON.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import brentq

from histmuscle.maths import NUMPY
from histmuscle.muscles import curves, get, mtu_dynamics
from histmuscle.muscles.base import static_fibre_length
from histmuscle.muscles.params import MuscleParams

L_FIBRE = np.linspace(0.3, 1.8, 200)
V_FIBRE = np.linspace(-1.0, 1.0, 200)
L_TENDON = np.linspace(0.99, 1.06, 200)
FV_VALUES = np.linspace(0.0, 1.75, 200)
F_TENDON = np.linspace(0.0, 1.5, 200)
# (passive strain, tendon strain): OpenSim's defaults, then non-default values.
STRAINS = ((0.6, 0.049), (0.4, 0.06))

_OPENSIM_SCRIPT = r"""
import json, sys
try:
    import opensim as osim
except Exception as exc:  # reported to the parent, which skips
    print(json.dumps({"import_error": repr(exc)}))
    sys.exit(0)
inp = json.loads(sys.stdin.read())
out = {"has_fv_inverse": False, "cases": []}
for e0, et in inp["strains"]:
    m = osim.DeGrooteFregly2016Muscle()
    m.set_max_isometric_force(28.6)
    m.set_optimal_fiber_length(0.036)
    m.set_tendon_slack_length(0.074)
    m.set_max_contraction_velocity(3.3)
    m.set_passive_fiber_strain_at_one_norm_force(e0)
    m.set_tendon_strain_at_one_norm_force(et)
    m.finalizeFromProperties()
    case = {
        "active": [m.calcActiveForceLengthMultiplier(x) for x in inp["l"]],
        "fv": [m.calcForceVelocityMultiplier(x) for x in inp["v"]],
        "passive": [m.calcPassiveForceMultiplier(x) for x in inp["l"]],
        "tendon": [m.calcTendonForceMultiplier(x) for x in inp["lt"]],
        "tendon_inverse": [m.calcTendonForceLengthInverseCurve(x) for x in inp["ft"]],
    }
    if hasattr(m, "calcForceVelocityInverseCurve"):
        out["has_fv_inverse"] = True
        case["fv_inverse"] = [m.calcForceVelocityInverseCurve(x) for x in inp["fv_values"]]
    out["cases"].append(case)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def opensim_curves() -> dict:
    payload = {
        "strains": STRAINS,
        "l": L_FIBRE.tolist(),
        "v": V_FIBRE.tolist(),
        "lt": L_TENDON.tolist(),
        "fv_values": FV_VALUES.tolist(),
        "ft": F_TENDON.tolist(),
    }
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", _OPENSIM_SCRIPT],
        input=json.dumps(payload),
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    if "import_error" in result:
        pytest.skip(f"opensim is not importable in a subprocess: {result['import_error']}")
    return result


def _close(ours: np.ndarray, theirs: list[float]) -> None:
    # Relative 1e-6; an absolute floor for values near 0 (e.g. the slack-tendon zero crossing).
    np.testing.assert_allclose(ours, np.asarray(theirs), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("case", range(len(STRAINS)), ids=[f"e0={a},eT={b}" for a, b in STRAINS])
def test_curves_match_opensim(opensim_curves: dict, case: int) -> None:
    e0, et = STRAINS[case]
    osim = opensim_curves["cases"][case]
    _close(curves.active_force_length(NUMPY, L_FIBRE), osim["active"])
    _close(curves.force_velocity(NUMPY, V_FIBRE), osim["fv"])
    _close(curves.passive_force_length(NUMPY, L_FIBRE, e0), osim["passive"])
    _close(curves.tendon_force_length(NUMPY, L_TENDON, et), osim["tendon"])
    _close(curves.tendon_length_at_force(NUMPY, F_TENDON, et), osim["tendon_inverse"])


def test_reference_values_from_opensim(opensim_curves: dict) -> None:
    """Guard against the grids silently missing the interesting region: OpenSim 4.6's values."""
    l_ref = np.array([0.5, 0.7, 0.9, 1.0, 1.1, 1.3, 1.5])
    np.testing.assert_allclose(
        curves.active_force_length(NUMPY, l_ref),
        [0.054, 0.684, 0.937, 1.0, 0.953, 0.581, 0.226],
        atol=6e-4,
    )
    np.testing.assert_allclose(
        curves.force_velocity(NUMPY, np.array([-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0])),
        [0.0, 0.234, 0.471, 1.0, 1.401, 1.588, 1.794],
        atol=6e-4,
    )


def test_force_velocity_inverse(opensim_curves: dict) -> None:
    ours = curves.force_velocity_inverse(NUMPY, FV_VALUES)
    if opensim_curves["has_fv_inverse"]:
        for case in opensim_curves["cases"]:
            _close(ours, case["fv_inverse"])
    # Independently of OpenSim: a root-finding inversion of the forward curve.
    for fv, v in zip(FV_VALUES, ours, strict=True):
        root = brentq(
            lambda x, fv=fv: curves.force_velocity(NUMPY, x) - fv, -3.0, 3.0, xtol=1e-14, rtol=1e-14
        )
        assert v == pytest.approx(root, rel=1e-9, abs=1e-12)


# --- static equilibrium ------------------------------------------------------------------


def _equilibrium_residual(lm_norm: float, p: MuscleParams, i: int, l_mtu: float, a: float) -> float:
    """f_T(l_T) - (a f_L + f_P) cos(alpha), with the geometry written out here."""
    l_opt, slack = p.l_opt_m[i], p.tendon_slack_m[i]
    lm = lm_norm * l_opt
    sin_a = l_opt * math.sin(p.pennation_rad[i]) / lm
    cos_a = math.sqrt(1.0 - sin_a**2)
    lt_norm = (l_mtu - lm * cos_a) / slack
    f_t = max(float(curves.tendon_force_length(NUMPY, lt_norm, p.tendon_strain[i])), 0.0)
    f_l = float(curves.active_force_length(NUMPY, lm_norm))
    f_p = float(curves.passive_force_length(NUMPY, lm_norm, p.passive_strain[i]))
    return f_t - (a * f_l + f_p) * cos_a


@pytest.mark.parametrize("pennation", [0.0, 0.3])
def test_static_fibre_length_matches_brentq(pennation: float) -> None:
    names = tuple(f"m{i}" for i in range(6))
    p = MuscleParams(
        names,
        fmax_N=28.6,
        l_opt_m=0.036,
        tendon_slack_m=0.074,
        vmax_lopt_per_s=3.3,
        pennation_rad=pennation,
    )
    # MTU lengths from a slack tendon to a fibre on the descending limb, various activations.
    cos0 = math.cos(pennation)
    l_mtu = 0.074 * 1.03 + 0.036 * cos0 * np.array([0.7, 0.85, 1.0, 1.1, 1.25, 1.4])
    a = np.array([1.0, 0.5, 1.0, 0.2, 1.0, 0.01])
    lm = static_fibre_length(p, l_mtu, a)
    lo = max(0.2, math.sin(pennation) + 1e-6)
    for i in range(p.n):
        root = brentq(_equilibrium_residual, lo, 2.0, args=(p, i, l_mtu[i], a[i]), xtol=1e-14)
        assert lm[i] == pytest.approx(root, abs=1e-9), names[i]
    # batched (leading axes): each row as solved alone, to the bit
    rows = np.stack([l_mtu, l_mtu * 1.01, l_mtu * 0.99])
    batched = static_fibre_length(p, rows, a)
    assert batched.shape == rows.shape
    for k in range(3):
        np.testing.assert_array_equal(batched[k], static_fibre_length(p, rows[k], a))
    # The dynamics at that fibre length: zero fibre velocity (f_V = 1) for the Hill plugin,
    # and the tendon force equals the fibre-side force computed by hand.
    states = {"activation": a, "fibre_length": lm}
    rates, out, _ = mtu_dynamics(NUMPY, get("hill"), p, 0.0, a, l_mtu, 0.0 * l_mtu, states, {})
    active = a > 0.1  # an inactive fibre's velocity is not determined by the force (f_V * 1e-3)
    np.testing.assert_allclose(rates["fibre_length"][active], 0.0, atol=1e-6)
    sin_a = np.sin(pennation) / lm
    cos_a = np.sqrt(1.0 - sin_a**2)
    f_fibre = a * curves.active_force_length(NUMPY, lm) + curves.passive_force_length(NUMPY, lm)
    np.testing.assert_allclose(out.tendon_force_N, 28.6 * f_fibre * cos_a, rtol=1e-7, atol=1e-9)
