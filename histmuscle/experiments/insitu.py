"""In situ experiments of McGowan et al. (2013) Figs. 2 and 3, on the ergometer.

- :func:`run_manifest`: each test trial of a manifest driven by its own measured length trace,
  compared with its measured force (RMSE in two windows).
- :func:`run_protocols`: the nine Herzog & Leonard (2002) stretches as ideal ramps, compared
  with the published steady-state values (works without the traces).
- :func:`run_cycles`: stretch-shorten and shorten-stretch cycles (Fig. 3).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from pathlib import Path

import numpy as np

from histmuscle.io.jsonfile import read_json
from histmuscle.io.traces import Trace, Trial, read_manifest, read_trace
from histmuscle.muscles import registry
from histmuscle.muscles.params import MuscleParams
from histmuscle.resources import data_file
from histmuscle.simulate.ergometer import (
    ErgometerResult,
    LengthProtocol,
    Stimulation,
    fit_ramp_protocol,
    run_ergometer,
)

DEFAULT_PLUGINS = ("hill", "hill_fd", "hill_fd_fe")
# Steady-state force: mean over this long a window ending just before stimulation off (s).
STEADY_WINDOW_S = 0.5


@dataclass(frozen=True)
class InSituMuscle:
    """The isolated muscle: its parameters and the MTU length at the experiments' 0 mm."""

    params: MuscleParams
    rest_fibre_length: float = 1.0
    # Force (N) by which force enhancement is normalised (Eq. 1a); None = the muscle's Fmax.
    fe_normalising_force_N: float | None = None

    def plugin_options(self, plugin: str) -> dict[str, float]:
        """Options this muscle implies for ``plugin`` (the FE normalisation, if it has one)."""
        if self.fe_normalising_force_N is None:
            return {}
        if "fe_force_ratio" not in registry.get_class(plugin).option_defaults:
            return {}
        return {"fe_force_ratio": self.fe_normalising_force_N / float(self.params.fmax_N[0])}

    @classmethod
    def from_json(cls, path: str | Path | None = None) -> InSituMuscle:
        """Read a muscle JSON; default ``data/cat_soleus_fitted.json`` (the paper's cat soleus
        with Fmax, rest length, passive stiffness and activation time fitted to the isometric
        and passive trials by ``studies/fit_cat_soleus.py``); ``data/cat_soleus.json`` holds
        the paper's own values."""
        path = Path(path) if path else data_file("cat_soleus_fitted.json")
        cfg = read_json(path, "muscle file")
        if not isinstance(cfg, dict):
            raise ValueError(f"muscle file {path} must hold a JSON object of parameters")
        required = ("fmax_N", "l_opt_m", "tendon_slack_m")
        missing = [k for k in required if k not in cfg]
        if missing:
            raise ValueError(f"{path}: missing muscle parameter(s) {missing}")
        optional = [f.name for f in dataclass_fields(MuscleParams) if f.name != "names"]
        name = cfg.get("name", "muscle")
        if not isinstance(name, str):
            raise ValueError(f"{path}: name must be a string, got {name!r}")
        numeric = [k for k in (*optional, "rest_fibre_length") if k in cfg]
        if cfg.get("fe_normalising_force_N") is not None:  # null: normalise by Fmax
            numeric.append("fe_normalising_force_N")
        for key in numeric:
            value = cfg[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{path}: muscle {name!r}: {key} must be a number, got {value!r}")
        try:
            params = MuscleParams((name,), **{k: cfg[k] for k in optional if k in cfg})
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        rest = float(cfg.get("rest_fibre_length", 1.0))
        if not (0.3 < rest < 1.8):
            raise ValueError(f"{path}: rest_fibre_length {rest} outside (0.3, 1.8)")
        fe_force = cfg.get("fe_normalising_force_N")
        if fe_force is not None and not (np.isfinite(fe_force) and fe_force > 0):
            raise ValueError(f"{path}: fe_normalising_force_N must be positive, got {fe_force}")
        return cls(params, rest, None if fe_force is None else float(fe_force))

    @property
    def zero_length_m(self) -> float:
        """MTU length at 0 mm: fibre at ``rest_fibre_length`` l_opt, tendon at slack length."""
        p = self.params
        along = np.sqrt((self.rest_fibre_length * p.l_opt_m[0]) ** 2 - p.fibre_width_m[0] ** 2)
        return float(along + p.tendon_slack_m[0])

    def with_fmax(self, fmax_N: float) -> InSituMuscle:
        return InSituMuscle(
            self.params.replace(fmax_N=fmax_N), self.rest_fibre_length, self.fe_normalising_force_N
        )

    def to_json(self, path: str | Path, **extra: object) -> None:
        p = self.params
        cfg = {
            **extra,
            "name": p.names[0],
            "rest_fibre_length": self.rest_fibre_length,
            "fe_normalising_force_N": self.fe_normalising_force_N,
        }
        for f in dataclass_fields(MuscleParams):
            if f.name != "names":
                cfg[f.name] = float(getattr(p, f.name)[0])
        Path(path).write_text(json.dumps(cfg, indent=2) + "\n")


def steady_force(time_s: np.ndarray, force_N: np.ndarray, stim_off_s: float) -> float:
    """Mean force over the :data:`STEADY_WINDOW_S` before stimulation off."""
    w = (time_s >= stim_off_s - STEADY_WINDOW_S - 0.05) & (time_s < stim_off_s - 0.05)
    if not w.any():
        raise ValueError(f"no samples in the steady window before {stim_off_s} s")
    return float(np.mean(force_N[w]))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def simulate_trial(
    plugin: str,
    muscle: InSituMuscle,
    protocol: LengthProtocol,
    stim: Stimulation,
    t_end: float,
    **options: object,
) -> ErgometerResult:
    """Run ``plugin`` on ``muscle`` with ``protocol`` given as length change from 0 mm (m)."""
    shifted = LengthProtocol(
        protocol.corner_times_s, protocol.corner_lengths_m + muscle.zero_length_m
    )
    model = registry.get(plugin, **{**muscle.plugin_options(plugin), **options})
    return run_ergometer(model, muscle.params, shifted, stim, t_end)


def scale_fmax_to(
    plugin: str,
    muscle: InSituMuscle,
    protocol: LengthProtocol,
    stim: Stimulation,
    target_N: float,
    iterations: int = 3,
) -> InSituMuscle:
    """Scale Fmax so that the simulated steady force under ``protocol`` equals ``target_N``."""
    for _ in range(iterations):
        r = simulate_trial(plugin, muscle, protocol, stim, stim.off_s)
        sim = steady_force(r.time_s, r.force_N, stim.off_s)
        muscle = muscle.with_fmax(float(muscle.params.fmax_N[0]) * target_N / sim)
    return muscle


@dataclass
class TrialResult:
    plugin: str
    trial: Trial
    measured: Trace
    simulated: ErgometerResult
    ramp_start_s: float
    fmax_N: float

    def window(self, name: str) -> np.ndarray:
        t = self.measured.time_s
        start = self.trial.stim_on_s if name == "stimulated" else self.ramp_start_s
        return (t >= start) & (t <= self.trial.stim_off_s)

    def rmse(self, window: str) -> float:
        sim = np.interp(self.measured.time_s, self.simulated.time_s, self.simulated.force_N)
        w = self.window(window)
        return rmse(sim[w], self.measured.force_N[w])


def run_manifest(
    manifest: str | Path,
    traces_dir: str | Path,
    plugins: tuple[str, ...] = DEFAULT_PLUGINS,
    scale_to_reference: bool = False,
    muscle: InSituMuscle | None = None,
) -> list[TrialResult]:
    """Simulate every ``test`` trial of the manifest with each plugin, driven by its trace.

    Every trace is read and checked before the first simulation: ValueError naming the
    manifest if it has no ``test`` trial, and the trial if its stimulation window holds
    fewer than 10 of its trace's samples."""
    muscle = muscle or InSituMuscle.from_json()
    trials = read_manifest(manifest)
    for name in plugins:
        registry.get_class(name)  # fail early on an unknown plugin
    if not any(t.role == "test" for t in trials):
        raise ValueError(
            f"manifest {manifest} has no trial with role 'test' (the trials compared with "
            "the simulations); roles are " + ", ".join(sorted({t.role for t in trials}))
        )
    traces = {t.trial: read_trace(t, traces_dir) for t in trials}
    for t in trials:
        if t.role == "passive":
            continue
        time_s = traces[t.trial].time_s
        inside = np.count_nonzero((time_s >= t.stim_on_s) & (time_s <= t.stim_off_s))
        if inside < 10:
            raise ValueError(
                f"manifest {manifest}: trial {t.trial!r}: its stimulation window "
                f"{t.stim_on_s:g}-{t.stim_off_s:g} s holds {inside} samples of its trace "
                f"({t.file}: {time_s[0]:g}-{time_s[-1]:g} s); it must lie within the trace"
            )
    results = []
    for file in dict.fromkeys(t.file for t in trials):
        group = [t for t in trials if t.file == file]
        refs = [t for t in group if t.role == "reference"]
        if scale_to_reference and len(refs) != 1:
            raise ValueError(
                f"--scale-to-reference needs one reference trial in {file}, found {len(refs)}"
            )
        for plugin in plugins:
            m = muscle
            if scale_to_reference:
                ref = refs[0]
                tr = traces[ref.trial]
                target = steady_force(tr.time_s, tr.force_N, ref.stim_off_s)
                m = scale_fmax_to(
                    plugin,
                    muscle,
                    fit_ramp_protocol(tr.time_s, tr.length_m),
                    Stimulation(ref.stim_on_s, ref.stim_off_s),
                    target,
                )
            for t in (t for t in group if t.role == "test"):
                tr = traces[t.trial]
                protocol = fit_ramp_protocol(tr.time_s, tr.length_m)
                stim = Stimulation(t.stim_on_s, t.stim_off_s)
                t_end = min(float(tr.time_s[-1]), t.stim_off_s + 1.0)
                try:
                    sim = simulate_trial(plugin, m, protocol, stim, t_end)
                except ValueError as exc:
                    raise ValueError(f"trial {t.trial!r} ({t.file}), {plugin}: {exc}") from None
                results.append(
                    TrialResult(
                        plugin,
                        t,
                        tr,
                        sim,
                        float(protocol.corner_times_s[0]),
                        float(m.params.fmax_N[0]),
                    )
                )
    return results


def write_rmse_table(results: list[TrialResult], path: str | Path) -> list[dict]:
    """``plugin,trial,window,rmse_N`` rows (one per plugin, test trial and window)."""
    rows = [
        {"plugin": r.plugin, "trial": r.trial.trial, "window": w, "rmse_N": r.rmse(w)}
        for r in results
        for w in ("stimulated", "from_stretch")
    ]
    _write_csv(path, rows, ("plugin", "trial", "window", "rmse_N"))
    return rows


def mean_rmse(rows: list[dict]) -> list[dict]:
    """Mean RMSE per plugin and window over the trials of :func:`write_rmse_table`."""
    keys = list(dict.fromkeys((r["plugin"], r["window"]) for r in rows))
    return [
        {
            "plugin": p,
            "window": w,
            "mean_rmse_N": float(
                np.mean([r["rmse_N"] for r in rows if r["plugin"] == p and r["window"] == w])
            ),
        }
        for p, w in keys
    ]


def plot_trials(results: list[TrialResult], out_dir: str | Path) -> list[Path]:
    """One PNG per trace file (speed), like the paper's Fig. 2: simulated vs measured force."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    plugins = list(dict.fromkeys(r.plugin for r in results))
    for file in dict.fromkeys(r.trial.file for r in results):
        group = [r for r in results if r.trial.file == file]
        fig, axes = plt.subplots(
            1, len(plugins), figsize=(4.2 * len(plugins), 3.6), sharey=True, squeeze=False
        )
        for ax, plugin in zip(axes[0], plugins):
            for k, r in enumerate(x for x in group if x.plugin == plugin):
                c = f"C{k}"
                ax.plot(r.measured.time_s, r.measured.force_N, color=c, alpha=0.45, lw=1)
                ax.plot(
                    r.simulated.time_s,
                    r.simulated.force_N,
                    color=c,
                    lw=1.6,
                    label=f"{r.trial.trial} ({r.rmse('from_stretch'):.2f} N)",
                )
            ax.set_title(plugin)
            ax.set_xlabel("time (s)")
            ax.legend(fontsize=7, title="sim (RMSE from stretch)", title_fontsize=7)
        axes[0][0].set_ylabel("force (N); faint = measured")
        fig.tight_layout()
        path = Path(out_dir) / f"insitu_{Path(file).stem}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def run_protocols(
    plugins: tuple[str, ...] = DEFAULT_PLUGINS, muscle: InSituMuscle | None = None
) -> list[dict]:
    """The nine stretches as ideal ramps (no traces needed), against the published values.

    Returns rows ``plugin,speed_mm_per_s,stretch_mm,quantity,simulated_N,published_N``
    for the isometric reference at +9 mm and the steady force enhancement.
    """
    muscle = muscle or InSituMuscle.from_json()
    with open(data_file("herzog_leonard_2002_summary.csv"), newline="") as fh:
        published = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    rows = []
    for plugin in plugins:
        refs: dict[float, float] = {}
        for p in published:
            speed, stretch = float(p["speed_mm_per_s"]), float(p["stretch_mm"])
            end, off = float(p["ramp_end_s"]), float(p["stim_off_s"])
            stim = Stimulation(1.0, off)
            if speed not in refs:
                iso = LengthProtocol(np.array([0.0]), np.array([9e-3]))
                r = simulate_trial(plugin, muscle, iso, stim, off)
                refs[speed] = steady_force(r.time_s, r.force_N, off)
                rows.append(_row(plugin, speed, 9.0, "iso_ref_N", refs[speed], p["iso_ref_N"]))
            start = end - stretch / speed
            ramp = LengthProtocol(np.array([start, end]), np.array([9.0 - stretch, 9.0]) * 1e-3)
            r = simulate_trial(plugin, muscle, ramp, stim, off)
            fe = steady_force(r.time_s, r.force_N, off) - refs[speed]
            rows.append(_row(plugin, speed, stretch, "fe_N", fe, p["fe_N"]))
    return rows


def plot_protocols(rows: list[dict], path: str | Path) -> Path:
    """Simulated vs published steady force enhancement per speed and stretch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fe = [r for r in rows if r["quantity"] == "fe_N"]
    speeds = sorted({r["speed_mm_per_s"] for r in fe})
    fig, axes = plt.subplots(1, len(speeds), figsize=(3.6 * len(speeds), 3.4), sharey=True)
    for ax, speed in zip(np.atleast_1d(axes), speeds):
        pub = [r for r in fe if r["speed_mm_per_s"] == speed and r["plugin"] == fe[0]["plugin"]]
        ax.plot(
            [r["stretch_mm"] for r in pub],
            [r["published_N"] for r in pub],
            "ko",
            label="Herzog & Leonard 2002",
        )
        for k, plugin in enumerate(dict.fromkeys(r["plugin"] for r in fe)):
            sim = [r for r in fe if r["speed_mm_per_s"] == speed and r["plugin"] == plugin]
            ax.plot(
                [r["stretch_mm"] for r in sim],
                [r["simulated_N"] for r in sim],
                "-s",
                color=f"C{k}",
                label=plugin,
            )
        ax.set_title(f"{speed:g} mm/s")
        ax.set_xlabel("stretch (mm)")
    np.atleast_1d(axes)[0].set_ylabel("steady force enhancement (N)")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _row(plugin: str, speed: float, stretch: float, quantity: str, sim: float, pub: str) -> dict:
    return {
        "plugin": plugin,
        "speed_mm_per_s": speed,
        "stretch_mm": stretch,
        "quantity": quantity,
        "simulated_N": sim,
        "published_N": float(pub),
    }


CYCLES = {
    # (cycle, preceding_mm): corner lengths (mm, relative to optimal length) of the two ramps.
    ("stretch_shorten", 0): (4.0, 4.0, 0.0),
    ("stretch_shorten", 2): (2.0, 4.0, 0.0),
    ("stretch_shorten", 4): (0.0, 4.0, 0.0),
    ("shorten_stretch", 0): (-4.0, -4.0, 0.0),
    ("shorten_stretch", 2): (-2.0, -4.0, 0.0),
    ("shorten_stretch", 4): (0.0, -4.0, 0.0),
}


def cycle_protocol(cycle: str, preceding_mm: int) -> LengthProtocol:
    """Herzog & Leonard (2000) / Lee et al. (2001) cycle: length changes at 4 mm/s from 1.5 s,
    ending at optimal length (0 mm). Lengths in m relative to 0 mm."""
    speed_mm_per_s, start_s = 4.0, 1.5
    try:
        a, b, c = CYCLES[(cycle, preceding_mm)]
    except KeyError:
        raise ValueError(
            f"unknown cycle {cycle!r} with {preceding_mm} mm; known: {sorted(CYCLES)}"
        ) from None
    t1 = start_s + abs(b - a) / speed_mm_per_s
    t2 = t1 + abs(c - b) / speed_mm_per_s
    times, lengths = [start_s, t1, t2], [a, b, c]
    if t1 == start_s:
        times, lengths = [start_s, t2], [a, c]
    return LengthProtocol(np.array(times), np.array(lengths) * 1e-3)


def run_cycles(
    plugins: tuple[str, ...] = DEFAULT_PLUGINS,
    muscle: InSituMuscle | None = None,
    stim: Stimulation | None = None,
) -> tuple[list[dict], dict]:
    """Final (steady) force after each cycle; also returns the time series for plotting.

    Stimulation defaults to 0.5-6.0 s; the length changes start at 1.5 s."""
    muscle = muscle or InSituMuscle.from_json()
    stim = stim or Stimulation(0.5, 6.0)
    rows, series = [], {}
    for plugin in plugins:
        for cycle, pre in CYCLES:
            r = simulate_trial(plugin, muscle, cycle_protocol(cycle, pre), stim, stim.off_s + 0.5)
            series[(plugin, cycle, pre)] = r
            rows.append(
                {
                    "plugin": plugin,
                    "cycle": cycle,
                    "preceding_mm": pre,
                    "final_force_N": steady_force(r.time_s, r.force_N, stim.off_s),
                }
            )
    return rows, series


def plot_cycles(series: dict, path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plugins = list(dict.fromkeys(k[0] for k in series))
    history, plain = plugins[-1], plugins[0]  # solid: last plugin; dotted: first, 0 mm only
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for j, cycle in enumerate(("stretch_shorten", "shorten_stretch")):
        for (plugin, c, pre), r in series.items():
            if c != cycle or plugin not in (history, plain) or (plugin == plain and pre):
                continue
            ls = "-" if plugin == history else ":"
            label = f"{plugin}, {pre} mm before"
            axes[0][j].plot(r.time_s, r.force_N, ls, color=f"C{pre // 2}", label=label)
            axes[1][j].plot(r.time_s, (r.l_mtu_m - r.l_mtu_m[-1]) * 1e3, color=f"C{pre // 2}")
        axes[0][j].set_title(cycle.replace("_", "-"))
        axes[0][j].legend(fontsize=7)
        axes[1][j].set_xlabel("time (s)")
    axes[0][0].set_ylabel("force (N)")
    axes[1][0].set_ylabel("length change (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _write_csv(path: str | Path, rows: list[dict], columns: tuple[str, ...]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


write_csv = _write_csv
