"""Fit the in situ cat soleus to the isometric and passive trials of Herzog & Leonard (2002).

In these traces (McGowan et al. 2013, Fig. 2) 0 mm is not l_opt (the isometric force at +9 mm is
~0.84x that at 0 mm, flatter than the force-length curve allows if 0 mm were l_opt), the
passive force at +9 mm is ~6 N (stiffer than the default passive curve), and force rises
slowly for 1-2 s after stimulation onset. Fitted on the trials that contain NO active stretch
(so the stretch trials, which the RMSE table scores, stay out of the fit):

    Fmax, rest_fibre_length (normalised fibre length at 0 mm), passive_strain (fibre strain at
    1 Fmax of the DeGroote passive curve) and tau_act_s (activation time constant)

with the ``hill`` plugin, by least squares on the isometric traces at 0 mm and +9 mm (while
stimulated) and the passive stretches. l_opt, tendon slack and vmax stay the paper's.

    python studies/fit_cat_soleus.py ../shared/data/herzog_leonard_2002 [--out data]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from histmuscle.experiments.insitu import InSituMuscle, rmse, simulate_trial
from histmuscle.io.traces import Trial, read_trace
from histmuscle.simulate.ergometer import Stimulation, fit_ramp_protocol

FILES = {
    3: "dataHerzogLeonard2002Figure6and7A.csv",
    9: "dataHerzogLeonard2002Figure7B.csv",
    27: "dataHerzogLeonard2002Figure7C.csv",
}
STIM_OFF = {3: 9.9, 9: 8.3, 27: 7.5}
# (speed, column number, kind): isometric at 0 mm / +9 mm, passive stretch 0 -> 9 mm.
TRIALS = [
    (3, 43, "iso"),
    (3, 44, "iso"),
    (9, 52, "iso"),
    (27, 59, "iso"),
    (27, 60, "iso"),
    (3, 49, "passive"),
    (9, 58, "passive"),
    (27, 66, "passive"),
]
SAMPLE_DT_S = 0.05
PAPER_FMAX_N = 28.6  # McGowan et al. 2013: the Fmax its force-enhancement fit is relative to


def trial(speed: int, col: int, kind: str) -> Trial:
    return Trial(
        f"F{col}",
        FILES[speed],
        "Time (s)",
        f"L{col} (mm)",
        f"F{col} (N)",
        1.0,
        STIM_OFF[speed],
        kind,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("traces_dir", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    args = ap.parse_args()
    base = InSituMuscle.from_json()
    data = []
    for speed, col, kind in TRIALS:
        t = trial(speed, col, kind)
        tr = read_trace(t, args.traces_dir)
        protocol = fit_ramp_protocol(tr.time_s, tr.length_m)
        end = t.stim_off_s if kind == "iso" else float(tr.time_s[-1]) - 0.05
        start = t.stim_on_s if kind == "iso" else 0.0
        ts = np.arange(start + 0.02, end - 0.1, SAMPLE_DT_S)
        data.append((t, protocol, ts, np.interp(ts, tr.time_s, tr.force_N)))

    def muscle_of(x: np.ndarray) -> InSituMuscle:
        p = base.params.replace(fmax_N=x[0], passive_strain=x[2], tau_act_s=x[3])
        # FE stays normalised by the paper's 28.6 N, the force its Eq. 1a was fitted with.
        return InSituMuscle(p, x[1], fe_normalising_force_N=PAPER_FMAX_N)

    def residuals(x: np.ndarray) -> np.ndarray:
        m = muscle_of(x)
        res = []
        for t, protocol, ts, f in data:
            # passive trials: no stimulation (Stimulation needs on < off: put it after the end)
            stim = (
                Stimulation(t.stim_on_s, t.stim_off_s)
                if t.role == "iso"
                else Stimulation(1e3, 1e3 + 1)
            )
            r = simulate_trial("hill", m, protocol, stim, float(ts[-1]) + 0.01)
            res.append(np.interp(ts, r.time_s, r.force_N) - f)
        return np.concatenate(res)

    t0 = time.perf_counter()
    x0 = np.array([25.0, 0.92, 0.45, 0.1])
    fit = least_squares(
        residuals,
        x0,
        bounds=([5, 0.6, 0.05, 0.005], [80, 1.3, 1.5, 2.0]),
        x_scale=[5, 0.05, 0.1, 0.05],
        diff_step=1e-3,
    )
    m = muscle_of(fit.x)
    per_trial = {}
    k = 0
    for t, _, ts, _ in data:
        n = ts.size
        per_trial[t.trial] = rmse(fit.fun[k : k + n], 0.0)
        k += n
    note = (
        "Fitted by studies/fit_cat_soleus.py on the isometric (0 mm: F43, F59; +9 mm: "
        "F44, F52, F60) and passive (F49, F58, F66) trials of Herzog & Leonard (2002) J Exp "
        "Biol 205:1275 (no stretch trial is used); l_opt, tendon slack and vmax from "
        "McGowan et al. (2013)."
    )
    args.out.mkdir(parents=True, exist_ok=True)
    m.to_json(
        args.out / "cat_soleus_fitted.json",
        _source=note,
        _fit_rmse_N=float(np.sqrt(np.mean(fit.fun**2))),
        _fit_rmse_per_trial_N=per_trial,
        _fit_wall_time_s=time.perf_counter() - t0,
    )
    total = np.sqrt(np.mean(fit.fun**2))
    print(
        f"Fmax {fit.x[0]:.2f} N, rest fibre length {fit.x[1]:.3f} l_opt, passive strain "
        f"{fit.x[2]:.3f}, tau_act {fit.x[3] * 1e3:.0f} ms; RMSE {total:.2f} N"
    )
    for name, e in per_trial.items():
        print(f"  {name}: {e:.2f} N")


if __name__ == "__main__":
    main()
