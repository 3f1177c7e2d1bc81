"""Moment-arm files: the curves of :mod:`histmuscle.model.moment_arm_curves` (and OpenSim's,
:mod:`histmuscle.peers.opensim_moment_arms`) as CSV, their RMS differences, a figure, and
:func:`moment_arms_to_dir` writing them all."""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from histmuscle.model.body import load_body
from histmuscle.model.moment_arm_curves import (
    MEAN,
    MomentArmRow,
    RmsRow,
    curves_by_key,
    moment_arm_curves,
    rms_differences,
)
from histmuscle.model.paths import MusclePaths, load_muscle_table
from histmuscle.peers.opensim_moment_arms import check_osim_file, opensim_curves

__all__ = [
    "CSV_COLUMNS",
    "RMS_COLUMNS",
    "moment_arms_to_dir",
    "plot_moment_arms",
    "read_moment_arm_csv",
    "write_moment_arm_csv",
    "write_rms_csv",
]

CSV_COLUMNS = ("group", "mtu", "coordinate", "angle_rad", "moment_arm_m", "source")
RMS_COLUMNS = (
    "group",
    "mtu",
    "coordinate",
    "n_points",
    "rms_diff_m",
    "peak_abs_opensim_m",
    "rms_diff_rel_peak",
)


def write_moment_arm_csv(rows: Iterable[MomentArmRow], path: str | Path) -> Path:
    """Write ``rows`` with columns :data:`CSV_COLUMNS` (angle rad, moment arm m)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow(
                [
                    r.group,
                    r.mtu,
                    r.coordinate,
                    f"{r.angle_rad:.10g}",
                    f"{r.moment_arm_m:.10g}",
                    r.source,
                ]
            )
    return path


def read_moment_arm_csv(path: str | Path) -> list[MomentArmRow]:
    """Rows written by :func:`write_moment_arm_csv`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"moment-arm CSV not found: {path}")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != CSV_COLUMNS:
            raise ValueError(f"{path}: expected columns {CSV_COLUMNS}, got {reader.fieldnames}")
        return [
            MomentArmRow(
                d["group"],
                d["mtu"],
                d["coordinate"],
                float(d["angle_rad"]),
                float(d["moment_arm_m"]),
                d["source"],
            )
            for d in reader
        ]


def write_rms_csv(rows: Iterable[RmsRow], path: str | Path) -> Path:
    """Write :func:`rms_differences` rows with columns :data:`RMS_COLUMNS`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RMS_COLUMNS)
        w.writeheader()
        for r in rows:
            d = asdict(r)
            for k in ("rms_diff_m", "peak_abs_opensim_m", "rms_diff_rel_peak"):
                d[k] = f"{d[k]:.6g}"
            w.writerow(d)
    return path


def plot_moment_arms(rows: Sequence[MomentArmRow], path: str | Path, ncols: int = 6) -> Path:
    """Grid of panels, one per (group, coordinate): moment arm (cm) vs angle (deg).

    One colour per MTU, the group mean in black; histmuscle solid, OpenSim dashed.
    Saved to ``path`` (format from the suffix, e.g. .png).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    curves = curves_by_key(rows)
    panels = list(dict.fromkeys((g, c) for (_, g, _, c) in curves))
    if not panels:
        raise ValueError("no moment-arm rows to plot")
    ncols = max(1, min(ncols, len(panels)))
    nrows = -(-len(panels) // ncols)
    fig = Figure(figsize=(2.8 * ncols, 2.3 * nrows), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    colours = [f"C{k}" for k in range(10)]
    for ax, (g, c) in zip(axes.flat, panels):
        mtus = list(dict.fromkeys(m for (_, gg, m, cc) in curves if gg == g and cc == c))
        for k, m in enumerate(mtus):
            col, lw = ("k", 1.8) if m == MEAN else (colours[k % 10], 1.0)
            for src, ls in (("histmuscle", "-"), ("opensim", "--")):
                key = (src, g, m, c)
                if key in curves:
                    a, r = curves[key]
                    label = m if src == "histmuscle" else None
                    ax.plot(np.degrees(a), 100.0 * r, ls, color=col, lw=lw, label=label)
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.set_title(f"{g}: {c}", fontsize=9)
        ax.set_xlabel("angle (deg)", fontsize=8)
        ax.set_ylabel("moment arm (cm)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, frameon=False)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(
        "Moment arms r = -dL/dq (solid: histmuscle, dashed: OpenSim gait2392 x length scale)",
        fontsize=10,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def moment_arms_to_dir(
    out_dir: str | Path, osim_path: str | Path | None = None, n_points: int = 41
) -> dict:
    """Write ``moment_arms.csv`` and ``moment_arms.png`` to ``out_dir`` (right leg), and with
    an ``.osim`` file also OpenSim's curves (in the same CSV) and ``moment_arms_rms.csv``.

    Returns a summary: ``files`` (name -> path), ``n_rows``, ``curves`` (list of
    group/coordinate), and with OpenSim ``rms_mean_m`` (group/coordinate -> RMS of the group
    mean curve, m) and ``max_rms_mean_m``. A missing/non-.osim file raises before anything is
    computed.
    """
    if osim_path is not None:
        check_osim_file(osim_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    body = load_body()
    paths = MusclePaths(body, load_muscle_table())
    rows = moment_arm_curves(body, paths, n_points=n_points)
    summary: dict = {"files": {}, "curves": sorted({f"{r.group}/{r.coordinate}" for r in rows})}
    rms: list[RmsRow] = []
    if osim_path is not None:
        rows = rows + opensim_curves(rows, osim_path)
        rms = rms_differences(rows)
        summary["files"]["moment_arms_rms.csv"] = str(
            write_rms_csv(rms, out / "moment_arms_rms.csv")
        )
        means = {f"{r.group}/{r.coordinate}": r.rms_diff_m for r in rms if r.mtu == MEAN}
        summary["rms_mean_m"] = means
        summary["max_rms_mean_m"] = max(means.values()) if means else float("nan")
    summary["files"]["moment_arms.csv"] = str(write_moment_arm_csv(rows, out / "moment_arms.csv"))
    summary["files"]["moment_arms.png"] = str(plot_moment_arms(rows, out / "moment_arms.png"))
    summary["n_rows"] = len(rows)
    summary["osim"] = None if osim_path is None else str(osim_path)
    return summary
