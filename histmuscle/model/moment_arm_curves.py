"""Moment-arm curves of the jumper's muscle groups, and their comparison with OpenSim.

For every muscle group and every joint of one leg that the group crosses (hip, knee, ankle,
midfoot, toe), :func:`moment_arm_curves` sweeps that joint over its range (the URDF limits
unless ``ranges`` says otherwise) with every other coordinate at the neutral standing posture
(all angles 0, the gait2392 reference pose) and records the moment arm ``r = -dL/dq`` (m) of
each of the group's MTUs that crosses the joint, plus their unweighted mean (``mtu='mean'``).

Signs follow gait2392 (and :func:`histmuscle.model.paths.moment_arms`): r > 0 means tension
drives the coordinate in its positive direction, i.e. hip flexor (r_hip > 0), knee extensor
(r_knee > 0, because knee flexion is negative), ankle dorsiflexor (r_ankle > 0).

:func:`moment_arms_to_dir` writes the curves (CSV + figure) and, given gait2392's ``.osim``,
OpenSim's curves for the same MTUs/angles (scaled by the jumper's length ratio, see
:mod:`histmuscle.io.opensim_moment_arms`) and their RMS differences.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from histmuscle.model.body import Body
from histmuscle.model.paths import MusclePaths, moment_arms

__all__ = [
    "JOINTS",
    "CSV_COLUMNS",
    "RMS_COLUMNS",
    "MEAN",
    "MomentArmRow",
    "RmsRow",
    "moment_arm_curves",
    "opensim_curves",
    "write_moment_arm_csv",
    "read_moment_arm_csv",
    "write_rms_csv",
    "plot_moment_arms",
    "rms_differences",
    "moment_arms_to_dir",
]

JOINTS = ("hip", "knee", "ankle", "midfoot", "toe")
"""Joints of a leg (coordinate = joint + ``_r``/``_l``), proximal to distal."""

CSV_COLUMNS = ("group", "mtu", "coordinate", "angle_rad", "moment_arm_m", "source")
RMS_COLUMNS = ("group", "mtu", "coordinate", "n_points", "rms_diff_m", "peak_abs_opensim_m",
               "rms_diff_rel_peak")
MEAN = "mean"
"""``mtu`` label of a group-mean row."""

CROSSING_TOL_M = 1e-6
"""An MTU crosses a joint if its moment arm about it exceeds this (m) somewhere in the sweep."""


@dataclass(frozen=True)
class MomentArmRow:
    """One point of a moment-arm curve: ``moment_arm_m`` (m) of ``mtu`` (or the group
    ``mean``) about ``coordinate`` at ``angle_rad`` (rad); ``source`` 'histmuscle' or
    'opensim'."""

    group: str
    mtu: str
    coordinate: str
    angle_rad: float
    moment_arm_m: float
    source: str = "histmuscle"


@dataclass(frozen=True)
class RmsRow:
    """RMS over the sweep of (histmuscle - OpenSim) moment arm, m, and relative to the peak
    |OpenSim moment arm| of that curve (dimensionless)."""

    group: str
    mtu: str
    coordinate: str
    n_points: int
    rms_diff_m: float
    peak_abs_opensim_m: float
    rms_diff_rel_peak: float


# ------------------------------------------------------------------------------------------
# Curves
# ------------------------------------------------------------------------------------------


def _sweep_range(body: Body, coordinate: str,
                 ranges: Mapping[str, tuple[float, float]] | None) -> tuple[float, float]:
    """(lo, hi) in rad: ``ranges[coordinate]`` or ``ranges[joint]`` if given, else the URDF
    limits."""
    joint = coordinate.rsplit("_", 1)[0]
    given = None
    if ranges is not None:
        given = ranges.get(coordinate, ranges.get(joint))
    if given is not None:
        lo, hi = (float(x) for x in given)
    else:
        i = body.coordinate_index(coordinate)
        lo = float(body.model.lowerPositionLimit[i])
        hi = float(body.model.upperPositionLimit[i])
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise ValueError(f"invalid sweep range for {coordinate}: ({lo}, {hi}) rad")
    return lo, hi


def moment_arm_curves(
    body: Body,
    paths: MusclePaths,
    n_points: int = 41,
    side: str = "r",
    posture: np.ndarray | None = None,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    joints: Sequence[str] = JOINTS,
) -> list[MomentArmRow]:
    """Moment-arm curves of every group of ``side`` about every joint it crosses.

    Each joint of ``joints`` is swept over ``n_points`` equally spaced angles (rad) of its
    range with the other coordinates at ``posture`` (default: the neutral configuration, all
    angles 0). Rows (``source='histmuscle'``) come group by group (table order), joint by
    joint (proximal first), per MTU then the group ``mean`` over the MTUs that cross the
    joint; moment arms in m.
    """
    if n_points < 2:
        raise ValueError("n_points must be >= 2")
    if side not in ("r", "l"):
        raise ValueError(f"side must be 'r' or 'l', got {side!r}")
    table = paths.table
    q0 = body.neutral() if posture is None else np.asarray(posture, dtype=float).copy()
    if q0.shape != (body.nq,):
        raise ValueError(f"posture must have shape ({body.nq},), got {q0.shape}")
    data = body.new_data()
    leg = [i for i, s in enumerate(table.sides) if s == side]
    sweeps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for joint in joints:
        coord = f"{joint}_{side}"
        iv = body.coordinate_index(coord)
        angles = np.linspace(*_sweep_range(body, coord, ranges), n_points)
        r = np.empty((n_points, table.n))
        for k, a in enumerate(angles):
            q = q0.copy()
            q[iv] = a
            r[k] = moment_arms(paths, data, q)[:, iv]
        sweeps[coord] = (angles, r)
    groups = list(dict.fromkeys(table.groups[i] for i in leg))
    rows: list[MomentArmRow] = []
    for g in groups:
        members = [i for i in leg if table.groups[i] == g]
        for joint in joints:
            coord = f"{joint}_{side}"
            angles, r = sweeps[coord]
            crossing = [i for i in members if np.max(np.abs(r[:, i])) > CROSSING_TOL_M]
            if not crossing:
                continue
            for i in crossing:
                rows.extend(MomentArmRow(g, table.names[i], coord, float(a), float(v))
                            for a, v in zip(angles, r[:, i]))
            mean = r[:, crossing].mean(axis=1)
            rows.extend(MomentArmRow(g, MEAN, coord, float(a), float(v))
                        for a, v in zip(angles, mean))
    return rows


def _curves(rows: Iterable[MomentArmRow]) -> dict[tuple[str, str, str, str],
                                                   tuple[np.ndarray, np.ndarray]]:
    """(source, group, mtu, coordinate) -> (angles, moment arms), sorted by angle."""
    acc: dict[tuple[str, str, str, str], list[tuple[float, float]]] = defaultdict(list)
    for r in rows:
        acc[(r.source, r.group, r.mtu, r.coordinate)].append((r.angle_rad, r.moment_arm_m))
    out = {}
    for key, pts in acc.items():
        arr = np.array(sorted(pts))
        out[key] = (arr[:, 0], arr[:, 1])
    return out


def opensim_curves(
    rows: Sequence[MomentArmRow],
    osim_path: str | Path,
    table_file: str | Path | None = None,
    length_scale: float | None = None,
) -> list[MomentArmRow]:
    """OpenSim's curves for the histmuscle MTU curves in ``rows`` (same angles), plus means.

    MTU -> gait2392 muscle from the muscle table's ``source`` column (see
    :func:`histmuscle.io.opensim_moment_arms.opensim_muscle_name`); coordinates without a
    gait2392 counterpart (midfoot) are skipped. OpenSim moment arms are multiplied by
    ``length_scale`` (default: the ``lengths x`` header of ``table_file``, the jumper's 0.9),
    m. Group means are over the same MTUs as the histmuscle means.
    """
    from histmuscle.io.opensim_moment_arms import (
        OpenSimRequest,
        length_scale_from_table_file,
        opensim_coordinate_name,
        opensim_moment_arms,
        opensim_muscle_name,
    )
    from histmuscle.model.paths import load_muscle_table

    table = load_muscle_table(table_file) if table_file is not None else load_muscle_table()
    if length_scale is None:
        length_scale = length_scale_from_table_file(table_file)
    source_of = dict(zip(table.names, table.sources or [""] * table.n))
    reqs = []
    for (src, g, mtu, coord), (angles, _) in _curves(rows).items():
        osim_coord = opensim_coordinate_name(coord)
        if src != "histmuscle" or mtu == MEAN or osim_coord is None:
            continue
        reqs.append(OpenSimRequest(opensim_muscle_name(mtu, source_of.get(mtu, "")),
                                   osim_coord, tuple(angles.tolist()), g, mtu, coord))
    out = opensim_moment_arms(osim_path, reqs, length_scale=length_scale)
    per_mtu = _curves(out)
    means: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
    angles_of: dict[tuple[str, str], np.ndarray] = {}
    for (_, g, _, coord), (angles, r) in per_mtu.items():
        means[(g, coord)].append(r)
        angles_of[(g, coord)] = angles
    for (g, coord), curves in means.items():
        mean = np.mean(curves, axis=0)
        out.extend(MomentArmRow(g, MEAN, coord, float(a), float(v), "opensim")
                   for a, v in zip(angles_of[(g, coord)], mean))
    return out


# ------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------


def write_moment_arm_csv(rows: Iterable[MomentArmRow], path: str | Path) -> Path:
    """Write ``rows`` with columns :data:`CSV_COLUMNS` (angle rad, moment arm m)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow([r.group, r.mtu, r.coordinate, f"{r.angle_rad:.10g}",
                        f"{r.moment_arm_m:.10g}", r.source])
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
        return [MomentArmRow(d["group"], d["mtu"], d["coordinate"], float(d["angle_rad"]),
                             float(d["moment_arm_m"]), d["source"]) for d in reader]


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


# ------------------------------------------------------------------------------------------
# Comparison and figure
# ------------------------------------------------------------------------------------------


def rms_differences(rows: Iterable[MomentArmRow]) -> list[RmsRow]:
    """RMS difference histmuscle - OpenSim of every curve present in both sources.

    Points are paired by angle (to 1e-9 rad); ``rms_diff_rel_peak`` = RMS / max |OpenSim|
    (NaN if that peak is 0). Order: that of the histmuscle curves.
    """
    curves = _curves(rows)
    out: list[RmsRow] = []
    for (src, g, mtu, coord), (a_h, r_h) in curves.items():
        if src != "histmuscle" or ("opensim", g, mtu, coord) not in curves:
            continue
        a_o, r_o = curves[("opensim", g, mtu, coord)]
        idx = np.searchsorted(a_o, a_h).clip(0, a_o.size - 1)
        ok = np.abs(a_o[idx] - a_h) < 1e-9
        if not np.any(ok):
            continue
        diff = r_h[ok] - r_o[idx[ok]]
        rms = float(np.sqrt(np.mean(diff**2)))
        peak = float(np.max(np.abs(r_o[idx[ok]])))
        out.append(RmsRow(g, mtu, coord, int(ok.sum()), rms, peak,
                          rms / peak if peak > 0 else float("nan")))
    return out


def plot_moment_arms(rows: Sequence[MomentArmRow], path: str | Path, ncols: int = 6) -> Path:
    """Grid of panels, one per (group, coordinate): moment arm (cm) vs angle (deg).

    One colour per MTU, the group mean in black; histmuscle solid, OpenSim dashed.
    Saved to ``path`` (format from the suffix, e.g. .png).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    curves = _curves(rows)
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
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle("Moment arms r = -dL/dq (solid: histmuscle, dashed: OpenSim gait2392 x "
                 "length scale)", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def moment_arms_to_dir(out_dir: str | Path, osim_path: str | Path | None = None,
                       n_points: int = 41) -> dict:
    """Write ``moment_arms.csv`` and ``moment_arms.png`` to ``out_dir`` (right leg), and with
    an ``.osim`` file also OpenSim's curves (in the same CSV) and ``moment_arms_rms.csv``.

    Returns a summary: ``files`` (name -> path), ``n_rows``, ``curves`` (list of
    group/coordinate), and with OpenSim ``rms_mean_m`` (group/coordinate -> RMS of the group
    mean curve, m) and ``max_rms_mean_m``. A missing/non-.osim file raises before anything is
    computed.
    """
    from histmuscle.model.body import load_body
    from histmuscle.model.paths import load_muscle_table

    if osim_path is not None:
        from histmuscle.io.opensim_moment_arms import check_osim_file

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
        summary["files"]["moment_arms_rms.csv"] = str(write_rms_csv(
            rms, out / "moment_arms_rms.csv"))
        means = {f"{r.group}/{r.coordinate}": r.rms_diff_m for r in rms if r.mtu == MEAN}
        summary["rms_mean_m"] = means
        summary["max_rms_mean_m"] = max(means.values()) if means else float("nan")
    summary["files"]["moment_arms.csv"] = str(write_moment_arm_csv(rows, out / "moment_arms.csv"))
    summary["files"]["moment_arms.png"] = str(plot_moment_arms(rows, out / "moment_arms.png"))
    summary["n_rows"] = len(rows)
    summary["osim"] = None if osim_path is None else str(osim_path)
    return summary
