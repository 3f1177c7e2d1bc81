"""Moment-arm curves of the jumper's muscle groups, and their RMS difference from OpenSim's.

For every muscle group and every joint of one leg that the group crosses (hip, knee, ankle,
midfoot, toe), :func:`moment_arm_curves` sweeps that joint over its range (the URDF limits
unless ``ranges`` says otherwise) with every other coordinate at the neutral standing posture
(all angles 0, the gait2392 reference pose) and records the moment arm ``r = -dL/dq`` (m) of
each of the group's MTUs that crosses the joint, plus their unweighted mean (``mtu='mean'``).

Signs follow gait2392 (and :func:`histmuscle.model.paths.moment_arms`): r > 0 means tension
drives the coordinate in its positive direction, i.e. hip flexor (r_hip > 0), knee extensor
(r_knee > 0, because knee flexion is negative), ankle dorsiflexor (r_ankle > 0).

:mod:`histmuscle.peers.opensim_moment_arms` computes OpenSim's curves for the same
MTUs/angles; :mod:`histmuscle.peers.moment_arm_report` writes both (CSV + figure) and their
RMS differences.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from histmuscle.model.body import Body
from histmuscle.model.paths import MusclePaths, moment_arms

__all__ = [
    "JOINTS",
    "MEAN",
    "MomentArmRow",
    "RmsRow",
    "curves_by_key",
    "moment_arm_curves",
    "rms_differences",
]

JOINTS = ("hip", "knee", "ankle", "midfoot", "toe")
"""Joints of a leg (coordinate = joint + ``_r``/``_l``), proximal to distal."""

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


def _sweep_range(
    body: Body, coordinate: str, ranges: Mapping[str, tuple[float, float]] | None
) -> tuple[float, float]:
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
                rows.extend(
                    MomentArmRow(g, table.names[i], coord, float(a), float(v))
                    for a, v in zip(angles, r[:, i])
                )
            mean = r[:, crossing].mean(axis=1)
            rows.extend(
                MomentArmRow(g, MEAN, coord, float(a), float(v)) for a, v in zip(angles, mean)
            )
    return rows


def curves_by_key(
    rows: Iterable[MomentArmRow],
) -> dict[tuple[str, str, str, str], tuple[np.ndarray, np.ndarray]]:
    """(source, group, mtu, coordinate) -> (angles, moment arms), sorted by angle."""
    acc: dict[tuple[str, str, str, str], list[tuple[float, float]]] = defaultdict(list)
    for r in rows:
        acc[(r.source, r.group, r.mtu, r.coordinate)].append((r.angle_rad, r.moment_arm_m))
    out = {}
    for key, pts in acc.items():
        arr = np.array(sorted(pts))
        out[key] = (arr[:, 0], arr[:, 1])
    return out


def rms_differences(rows: Iterable[MomentArmRow]) -> list[RmsRow]:
    """RMS difference histmuscle - OpenSim of every curve present in both sources.

    Points are paired by angle (to 1e-9 rad); ``rms_diff_rel_peak`` = RMS / max |OpenSim|
    (NaN if that peak is 0). Order: that of the histmuscle curves.
    """
    curves = curves_by_key(rows)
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
        out.append(
            RmsRow(
                g, mtu, coord, int(ok.sum()), rms, peak, rms / peak if peak > 0 else float("nan")
            )
        )
    return out
