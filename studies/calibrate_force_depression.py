"""Calibrate and cross-validate the force-depression law of ``hill_fd`` (McGowan et al. 2010).

Data: Herzog & Leonard (1997) J Biomech 30:865, Fig. 1A, cat soleus, digitised
(``../shared/data/herzog_leonard_1997/``): 4 mm of active shortening (+4 -> 0 mm) at five
speeds (c01..c05: ~2.6, 5, 9.5, 15, 23 mm/s), and 4 mm of active stretch (-4 -> 0 mm) at the
same speeds (c06..c10), all ending at the same length; the slower the shortening, the more work
and the lower the final force. The isometric reference at 0 mm was not recorded with these
curves; it lies between the two groups. So Fmax of that cat (which sets the reference) and the
FD constants (``fd_work_coefficient``, ``fd_transient_coefficient``,
``fd_transient_time_constant_s`` and, for the saturating forms, ``fd_saturation``) are fitted
jointly, by least squares on the digitised samples from the start of the ramp on: shortening
curves with ``hill_fd``, stretch curves with ``hill_fd_fe`` (whose FE after a stretch ending
near l_opt is the paper's small 1-3 % of F: these curves pin the reference force). Geometry
from ``data/cat_soleus_fitted.json``.

FD forms (:data:`FORMS`; ``hill_fd``'s options ``fd_action``, ``fd_transient_timing`` and
``fd_saturation``): ``sub`` is the original law (FD = a (c_s W + z) subtracted from the
contractile force, transient acting during the shortening); ``mult`` depresses the cross-bridge
force, a f_L f_V (1 - d); ``after`` applies the transient only once the MTU stops shortening;
``partial`` a fitted fraction of it while shortening and all of it after;
``sat`` fits a saturation d / (1 + s d); ``net`` drives the transient by the net work
(shortening minus lengthening work).

    python studies/calibrate_force_depression.py DIR_1997 [--form NAME] [--out data]
        fits one form on all ten curves, writes OUT/fd_calibration.json (and a figure with
        --figure-dir)
    python studies/calibrate_force_depression.py DIR_1997 --cross-validate --out OUT
        every form, fitted on three of the five speeds (their shortening and stretch curves)
        and predicting the two held-out speeds' curves, for all ten such splits, plus its fit
        on all ten curves; writes OUT/fd_crossval.csv (form, held_out_curve, phase, rmse_N,
        bias_N), OUT/fd_crossval_splits.csv (the same per split), OUT/fd_crossval_summary.csv
        and OUT/fd_calibration.json for the form with the lowest mean held-out RMSE (copy it
        to data/ to make it the plugins' default). Fits run on --workers processes (2); each
        finished fit is kept in OUT/fits/ and reused by a later run with the same inputs.

Every fit starts from the same point (:data:`PARAMETERS`) and is deterministic: the same inputs
give the same outputs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: one BLAS thread per process

import argparse  # noqa: E402
import hashlib  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from histmuscle.experiments.insitu import InSituMuscle, rmse, write_csv  # noqa: E402
from histmuscle.io.traces import read_digitized_blocks  # noqa: E402
from histmuscle.muscles import registry  # noqa: E402
from histmuscle.muscles.fd_laws import CALIBRATION_FILE  # noqa: E402
from histmuscle.simulate.ergometer import (  # noqa: E402
    LengthProtocol,
    Stimulation,
    run_ergometer_group,
)

SHORTENING = ("c01", "c02", "c03", "c04", "c05")
STRETCH = ("c06", "c07", "c08", "c09", "c10")
STIM_ON_S = 0.3  # force rises from the passive level here (README of the data set)
DATA_FILES = ("fig_HerzogLeonard1997Fig1A_forces.csv", "fig_HerzogLeonard1997Fig1A_length.csv")
PHASES = ("ramp", "after")

# name: (fd_action, fd_transient_timing, fd_transient_drive, saturation fitted)
_SUB, _MULT, _DURING, _AFTER = (
    "subtractive",
    "multiplicative",
    "during_shortening",
    "after_shortening",
)
_FORM_TABLE = {
    "sub": (_SUB, _DURING, "shortening_work", False, False),
    "sub_sat": (_SUB, _DURING, "shortening_work", True, False),
    "sub_after": (_SUB, _AFTER, "shortening_work", False, False),
    "sub_after_sat": (_SUB, _AFTER, "shortening_work", True, False),
    "sub_partial": (_SUB, _AFTER, "shortening_work", False, True),
    "sub_net": (_SUB, _DURING, "net_work", False, False),
    "mult": (_MULT, _DURING, "shortening_work", False, False),
    "mult_sat": (_MULT, _DURING, "shortening_work", True, False),
    "mult_after": (_MULT, _AFTER, "shortening_work", False, False),
    "mult_after_sat": (_MULT, _AFTER, "shortening_work", True, False),
    "mult_partial": (_MULT, _AFTER, "shortening_work", False, True),
    "mult_net": (_MULT, _DURING, "net_work", False, False),
}
FORMS = {
    name: {
        "fd_action": action,
        "fd_transient_timing": timing,
        "fd_transient_drive": drive,
        "fit_saturation": sat,
        "fit_fraction": fraction,
    }
    for name, (action, timing, drive, sat, fraction) in _FORM_TABLE.items()
}
"""The FD forms compared: hill_fd's form options, and whether ``fd_saturation`` and
``fd_transient_shortening_fraction`` (the ``partial`` forms: that fraction of the transient
acts while the MTU shortens, all of it after) are fitted (else 0)."""

# Fitted parameter: (start, lower bound, upper bound, scale). The same start for every form
# and split (Fmax near the measured forces, FD constants of the uncalibrated first guess).
PARAMETERS = {
    "fmax_N": (45.0, 10.0, 100.0, 10.0),
    "fd_work_coefficient": (0.5, 0.0, 20.0, 0.2),
    "fd_transient_coefficient": (0.5, 0.0, 50.0, 0.2),
    "fd_transient_time_constant_s": (0.3, 0.02, 5.0, 0.2),
    "fd_saturation": (0.5, 0.0, 100.0, 1.0),
    "fd_transient_shortening_fraction": (0.5, 0.0, 1.0, 0.2),
}
# Relative tolerances of the least-squares fit (cost and step; the digitised forces are good to
# ~0.1 N in ~35 N, so 1e-6 is far below what the data resolve).
FIT_TOL = 1e-6
FIT_VERSION = 1  # bump when the fit itself changes: cached fits of another version are redone


def form_options(form: str) -> dict[str, object]:
    """hill_fd's form options of ``form``."""
    f = FORMS[form]
    return {k: f[k] for k in ("fd_action", "fd_transient_timing", "fd_transient_drive")}


def parameter_names(form: str) -> tuple[str, ...]:
    optional = {
        "fd_saturation": "fit_saturation",
        "fd_transient_shortening_fraction": "fit_fraction",
    }
    names = tuple(k for k in PARAMETERS if k not in optional)
    return names + tuple(k for k, flag in optional.items() if FORMS[form][flag])


def load(data_dir: Path) -> dict[str, tuple[LengthProtocol, np.ndarray]]:
    forces = read_digitized_blocks(data_dir / DATA_FILES[0])
    lengths = read_digitized_blocks(data_dir / DATA_FILES[1])
    lengths = {("c10" if k == "c010" else k): v for k, v in lengths.items()}
    out = {}
    for name in SHORTENING + STRETCH:
        corners = lengths[name]
        t = np.maximum(corners[:, 0], 0.0)
        t[0] = 0.0
        out[name] = (LengthProtocol(t, corners[:, 1] * 1e-3), forces[name])
    return out


def data_digest(data_dir: Path) -> str:
    h = hashlib.sha256()
    for name in DATA_FILES:
        h.update((data_dir / name).read_bytes())
    return h.hexdigest()


def simulate(
    curves: dict,
    names: tuple[str, ...],
    muscle: InSituMuscle,
    t_end: float,
    options: dict,
    plugins: dict | None = None,
) -> dict:
    """Ergometer runs of the curves ``names`` (name -> ErgometerResult), the curves of one
    plugin as one vectorised system (:func:`run_ergometer_group`). ``plugins``: curve ->
    plugin (default: :func:`plugin_for`); ``hill`` gets no FD options."""
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault((plugins or {}).get(name, plugin_for(name)), []).append(name)
    out = {}
    for plugin, group in groups.items():
        protocols = [
            LengthProtocol(
                curves[k][0].corner_times_s, curves[k][0].corner_lengths_m + muscle.zero_length_m
            )
            for k in group
        ]
        model = registry.get(plugin, **(options if plugin != "hill" else {}))
        runs = run_ergometer_group(
            model, muscle.params, protocols, Stimulation(STIM_ON_S, t_end + 1.0), t_end
        )
        out.update(zip(group, runs))
    return out


def plugin_for(curve: str) -> str:
    return "hill_fd" if curve in SHORTENING else "hill_fd_fe"


def fit_window(protocol: LengthProtocol, force: np.ndarray) -> np.ndarray:
    """Digitised samples from the start of the ramp on."""
    return force[:, 0] >= protocol.corner_times_s[1]


def phase_window(protocol: LengthProtocol, force: np.ndarray, phase: str) -> np.ndarray:
    """``ramp``: samples from the start to the end of the ramp; ``after``: after its end."""
    start, end = protocol.corner_times_s[1], protocol.corner_times_s[2]
    t = force[:, 0]
    return (t >= start) & (t <= end) if phase == "ramp" else t > end


def t_end_of(curves: dict) -> float:
    return max(float(f[-1, 0]) for _, f in curves.values())


def fit(curves: dict, form: str, names: tuple[str, ...]) -> dict:
    """Least-squares fit of Fmax and the FD constants of ``form`` on the curves ``names``."""
    base = InSituMuscle.from_json()
    t_end = t_end_of(curves)
    keys = parameter_names(form)
    fixed = {**form_options(form), "fd_saturation": 0.0}

    def residuals(x: np.ndarray) -> np.ndarray:
        muscle = base.with_fmax(x[0])
        opts = {**fixed, **dict(zip(keys[1:], x[1:]))}
        runs = simulate(curves, names, muscle, t_end, opts)
        res = []
        for name in names:
            protocol, force = curves[name]
            r = runs[name]
            w = fit_window(protocol, force)
            res.append(np.interp(force[w, 0], r.time_s, r.force_N) - force[w, 1])
        return np.concatenate(res)

    x0 = np.array([PARAMETERS[k][0] for k in keys])
    lo = [PARAMETERS[k][1] for k in keys]
    hi = [PARAMETERS[k][2] for k in keys]
    t0 = time.perf_counter()
    sol = least_squares(
        residuals,
        x0,
        bounds=(lo, hi),
        x_scale=[PARAMETERS[k][3] for k in keys],
        diff_step=1e-3,
        ftol=FIT_TOL,
        xtol=FIT_TOL,
    )
    constants = {"fd_saturation": 0.0, **dict(zip(keys[1:], map(float, sol.x[1:])))}
    return {
        "fmax_N": float(sol.x[0]),
        "constants": constants,
        "fit_rmse_N": float(np.sqrt(np.mean(sol.fun**2))),
        "nfev": int(sol.nfev),
        "status": int(sol.status),
        "wall_time_s": time.perf_counter() - t0,
    }


def evaluate(
    curves: dict, plugin_options: dict, fmax_N: float, plugins: dict | None = None
) -> dict[str, dict]:
    """Per curve: RMSE and bias (simulated - measured, N) from the ramp start, in each phase,
    and the final force. ``plugins``: curve -> plugin (default: :func:`plugin_for`)."""
    muscle = InSituMuscle.from_json().with_fmax(fmax_N)
    runs = simulate(curves, tuple(curves), muscle, t_end_of(curves), plugin_options, plugins)
    out = {}
    for name, (protocol, force) in curves.items():
        plugin = (plugins or {}).get(name, plugin_for(name))
        r = runs[name]
        sim = np.interp(force[:, 0], r.time_s, r.force_N)
        w = fit_window(protocol, force)
        row = {"rmse_from_ramp_N": rmse(sim[w], force[w, 1])}
        for phase in PHASES:
            p = phase_window(protocol, force, phase)
            row[f"rmse_{phase}_N"] = rmse(sim[p], force[p, 1])
            row[f"bias_{phase}_N"] = float(np.mean(sim[p] - force[p, 1]))
        row["final_force_sim_N"] = float(np.interp(4.15, r.time_s, r.force_N))
        row["final_force_measured_N"] = float(np.interp(4.15, force[:, 0], force[:, 1]))
        out[name] = {"plugin": plugin, **row, "_series": r}
    return out


# --- cross-validation -----------------------------------------------------------------------
def splits() -> list[tuple[str, tuple[int, ...]]]:
    """(name, speeds fitted): the ten choices of three of the five speeds (0 = slowest)."""
    return [
        ("fit" + "".join(str(i + 1) for i in fit_speeds), fit_speeds)
        for fit_speeds in itertools.combinations(range(5), 3)
    ]


def curves_of(speeds: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(SHORTENING[i] for i in speeds) + tuple(STRETCH[i] for i in speeds)


def job_spec(form: str, split: str, fit_curves: tuple[str, ...], digest: str) -> dict:
    keys = parameter_names(form)
    return {
        "version": FIT_VERSION,
        "form": form,
        "form_options": form_options(form),
        "split": split,
        "fit_curves": list(fit_curves),
        "data_sha256": digest,
        "parameters": {k: list(PARAMETERS[k]) for k in keys},
        "fit_tol": FIT_TOL,
    }


def run_job(data_dir: str, out_path: str, spec: dict) -> str:
    """Fit one form on one split and evaluate it on all ten curves; the result is written to
    ``out_path`` atomically (a temporary file renamed when complete)."""
    curves = load(Path(data_dir))
    result = fit(curves, spec["form"], tuple(spec["fit_curves"]))
    opts = {**spec["form_options"], **result["constants"]}
    scores = evaluate(curves, opts, result["fmax_N"])
    result["curves"] = {
        k: {kk: vv for kk, vv in v.items() if kk != "_series"} for k, v in scores.items()
    }
    path = Path(out_path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"job": spec, "result": result}, indent=1) + "\n")
    os.replace(tmp, path)
    return out_path


def cached(path: Path, spec: dict) -> dict | None:
    """The saved result of the job ``spec`` at ``path``, or None (absent, or other inputs)."""
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return saved["result"] if saved.get("job") == spec else None


def cross_validate(data_dir: Path, out: Path, forms: list[str], workers: int) -> dict:
    digest = data_digest(data_dir)
    fits_dir = out / "fits"
    fits_dir.mkdir(parents=True, exist_ok=True)
    jobs = {(form, "all"): job_spec(form, "all", SHORTENING + STRETCH, digest) for form in forms}
    for form in forms:
        for split, speeds in splits():
            jobs[(form, split)] = job_spec(form, split, curves_of(speeds), digest)
    paths = {key: fits_dir / f"{key[0]}__{key[1]}.json" for key in jobs}
    todo = [key for key in jobs if cached(paths[key], jobs[key]) is None]
    print(
        f"{len(jobs)} fits, {len(jobs) - len(todo)} already done, {len(todo)} to run on "
        f"{workers} process(es)",
        flush=True,
    )
    t0 = time.perf_counter()
    if todo:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {
                key: pool.submit(run_job, str(data_dir), str(paths[key]), jobs[key]) for key in todo
            }
            for n, key in enumerate(todo, 1):
                futures[key].result()
                print(
                    f"  [{n}/{len(todo)}] {key[0]} {key[1]} ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    results = {key: cached(paths[key], jobs[key]) for key in jobs}
    return {"results": results, "wall_time_s": time.perf_counter() - t0, "n_run": len(todo)}


def crossval_tables(results: dict, forms: list[str]) -> tuple[list, list, list]:
    """(rows per form/curve/phase, rows per split too, summary rows per form)."""
    per_split, rows, summary = [], [], []
    for form in forms:
        pooled: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for split, speeds in splits():
            res = results[(form, split)]
            held = [c for c in SHORTENING + STRETCH if c not in curves_of(speeds)]
            for curve in held:
                for phase in PHASES:
                    c = res["curves"][curve]
                    e, b = c[f"rmse_{phase}_N"], c[f"bias_{phase}_N"]
                    per_split.append(
                        {
                            "form": form,
                            "split": split,
                            "held_out_curve": curve,
                            "phase": phase,
                            "rmse_N": e,
                            "bias_N": b,
                        }
                    )
                    pooled.setdefault((curve, phase), []).append((e, b))
        for curve in SHORTENING + STRETCH:
            for phase in PHASES:
                eb = np.array(pooled[(curve, phase)])  # 4 splits hold each curve out
                rows.append(
                    {
                        "form": form,
                        "held_out_curve": curve,
                        "phase": phase,
                        # each split predicts the same samples: the pooled RMSE
                        "rmse_N": float(np.sqrt(np.mean(eb[:, 0] ** 2))),
                        "bias_N": float(np.mean(eb[:, 1])),
                    }
                )
        mine = [r for r in rows if r["form"] == form]
        full = results[(form, "all")]
        row = {"form": form}
        for phase in PHASES:
            row[f"mean_rmse_{phase}_N"] = float(
                np.mean([r["rmse_N"] for r in mine if r["phase"] == phase])
            )
        row["mean_rmse_N"] = float(np.mean([r["rmse_N"] for r in mine]))
        row["mean_rmse_shortening_N"] = float(
            np.mean([r["rmse_N"] for r in mine if r["held_out_curve"] in SHORTENING])
        )
        for curve in SHORTENING + STRETCH:
            row[f"bias_ramp_{curve}_N"] = next(
                r["bias_N"] for r in mine if r["phase"] == "ramp" and r["held_out_curve"] == curve
            )
        row["all_fit_rmse_N"] = full["fit_rmse_N"]
        row["all_fit_bias_ramp_c05_N"] = full["curves"]["c05"]["bias_ramp_N"]
        summary.append(row)
    return rows, per_split, summary


def print_summary(summary: list[dict]) -> None:
    print(
        "mean held-out RMSE (N): during the ramp, after it, both, both on the shortening "
        "curves only; held-out in-ramp bias (N, simulated - measured) per curve; the fit on "
        "all ten curves: its RMSE and in-ramp bias on c05"
    )
    print(
        f"{'form':15s} {'ramp':>6s} {'after':>6s} {'mean':>6s} {'short':>6s} | "
        f"{'c01..c05':^29s} | {'c06..c10':^29s} | all ten"
    )
    for r in summary:
        b1 = " ".join(f"{r[f'bias_ramp_{c}_N']:+5.2f}" for c in SHORTENING)
        b2 = " ".join(f"{r[f'bias_ramp_{c}_N']:+5.2f}" for c in STRETCH)
        print(
            f"{r['form']:15s} {r['mean_rmse_ramp_N']:6.3f} {r['mean_rmse_after_N']:6.3f} "
            f"{r['mean_rmse_N']:6.3f} {r['mean_rmse_shortening_N']:6.3f} | {b1} | {b2} | "
            f"{r['all_fit_rmse_N']:.3f} {r['all_fit_bias_ramp_c05_N']:+.2f}"
        )


# --- the calibration file -------------------------------------------------------------------
def calibration(
    curves: dict, form: str, result: dict, wall_time_s: float, cross_validation: dict | None = None
) -> tuple[dict, dict]:
    """The ``fd_calibration.json`` content of a fit on all ten curves, and the series."""
    opts = {**form_options(form), **result["constants"]}
    report: dict[str, dict] = {}
    series = {}
    for plugin in ("hill", "hill_fd", "hill_fd_fe"):
        scores = evaluate(curves, opts, result["fmax_N"], dict.fromkeys(curves, plugin))
        for name, row in scores.items():
            series[(plugin, name)] = row.pop("_series")
            row.pop("plugin")
            report.setdefault(plugin, {})[name] = row
    out = {
        "_source": "Herzog W, Leonard TR (1997) J Biomech 30:865-872, Fig. 1A (cat soleus), "
        "digitised in mjhmilla/Millard2023VexatMuscle; fitted by "
        "studies/calibrate_force_depression.py (least squares over all ten curves from the "
        "start of the ramp: shortening with hill_fd, stretch with hill_fd_fe).",
        "form_name": form,
        "form": form_options(form),
        "constants": result["constants"],
        "fitted_fmax_N": result["fmax_N"],
        "geometry": "data/cat_soleus_fitted.json (l_opt 36 mm, tendon slack 74 mm)",
        "fit_rmse_N": result["fit_rmse_N"],
        "fit_wall_time_s": wall_time_s,
    }
    if cross_validation is not None:
        out["cross_validation"] = cross_validation
    out["per_curve"] = report
    return out, series


def default_form() -> str:
    """The form recorded in ``data/fd_calibration.json`` (``sub`` if none)."""
    if CALIBRATION_FILE.is_file():
        return str(json.loads(CALIBRATION_FILE.read_text()).get("form_name", "sub"))
    return "sub"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_dir", type=Path, help="folder with the Herzog & Leonard 1997 CSVs")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "data")
    ap.add_argument(
        "--form",
        choices=sorted(FORMS),
        help="form to fit on all ten curves (default: the one in data/fd_calibration.json)",
    )
    ap.add_argument(
        "--cross-validate",
        action="store_true",
        help="cross-validate every form over the speeds and choose the best",
    )
    ap.add_argument(
        "--forms",
        nargs="+",
        choices=list(FORMS),
        default=list(FORMS),
        help="forms to cross-validate (default: all)",
    )
    ap.add_argument("--workers", type=int, default=2, help="processes for the fits (2)")
    ap.add_argument("--figure-dir", type=Path)
    args = ap.parse_args()
    if args.workers < 1:
        ap.error("--workers must be >= 1")
    curves = load(args.data_dir)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.cross_validate:
        forms = list(dict.fromkeys(args.forms))
        cv = cross_validate(args.data_dir, args.out, forms, args.workers)
        rows, per_split, summary = crossval_tables(cv["results"], forms)
        write_csv(
            args.out / "fd_crossval.csv",
            rows,
            ("form", "held_out_curve", "phase", "rmse_N", "bias_N"),
        )
        write_csv(
            args.out / "fd_crossval_splits.csv",
            per_split,
            ("form", "split", "held_out_curve", "phase", "rmse_N", "bias_N"),
        )
        write_csv(args.out / "fd_crossval_summary.csv", summary, tuple(summary[0]))
        print_summary(summary)
        best = min(summary, key=lambda r: r["mean_rmse_N"])
        form = best["form"]
        bias = best["all_fit_bias_ramp_c05_N"]
        print(
            f"\nlowest mean held-out RMSE: {form} ({best['mean_rmse_N']:.3f} N); its fit on "
            f"all ten curves has an in-ramp bias of {bias:+.2f} N on c05 "
            f"({'within' if abs(bias) <= 1.0 else 'NOT within'} +-1 N)"
        )
        print(f"cross-validation: {cv['n_run']} fits run in {cv['wall_time_s']:.0f} s wall")
        cv_block = {
            "method": "fit on 3 of the 5 speeds (shortening and stretch curves), predict the "
            "other 2; all 10 splits; RMSE/bias of the held-out curves during the ramp and "
            "after it (studies/calibrate_force_depression.py --cross-validate)",
            "chosen": "lowest mean held-out RMSE",
            "mean_heldout_rmse_N": {
                r["form"]: {**{p: r[f"mean_rmse_{p}_N"] for p in PHASES}, "both": r["mean_rmse_N"]}
                for r in summary
            },
            "heldout_bias_ramp_c05_N": {r["form"]: r["bias_ramp_c05_N"] for r in summary},
        }
        full = cv["results"][(form, "all")]
        result, series = calibration(curves, form, full, full["wall_time_s"], cv_block)
    else:
        form = args.form or default_form()
        full = fit(curves, form, SHORTENING + STRETCH)
        result, series = calibration(curves, form, full, full["wall_time_s"])
    (args.out / "fd_calibration.json").write_text(json.dumps(result, indent=2) + "\n")
    print(
        json.dumps(
            {k: result[k] for k in ("form_name", "constants", "fitted_fmax_N", "fit_rmse_N")},
            indent=2,
        )
    )
    for plugin, report in result["per_curve"].items():
        for name, row in report.items():
            print(
                f"{plugin:11s} {name}: rmse {row['rmse_from_ramp_N']:.2f} N (ramp "
                f"{row['rmse_ramp_N']:.2f}, bias {row['bias_ramp_N']:+.2f}; after "
                f"{row['rmse_after_N']:.2f}), final {row['final_force_sim_N']:.2f} "
                f"(measured {row['final_force_measured_N']:.2f})"
            )
    if args.figure_dir:
        plot(curves, series, args.figure_dir / "fd_calibration.png", form)


def plot(curves: dict, series: dict, path: Path, form: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, names, plugin in ((axes[0], SHORTENING, "hill_fd"), (axes[1], STRETCH, "hill_fd_fe")):
        for k, name in enumerate(names):
            _, force = curves[name]
            ax.plot(force[:, 0], force[:, 1], "o", ms=3, color=f"C{k}", alpha=0.6)
            r = series[(plugin, name)]
            ax.plot(r.time_s, r.force_N, color=f"C{k}", label=name)
        ax.set_title(f"{plugin} ({form}): Herzog & Leonard 1997 (dots)")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("force (N)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
