"""Vertical ground reaction force of a jump, as a force plate records it.

Reading (a CSV of time and vertical force, or an OpenSim ``.mot``/``.sto`` GRF file), body
weight, movement onset and take-off, and the centre-of-mass motion by the force-plate
convention: the net force (F - W) / m integrated from rest gives the vertical COM velocity,
integrated once more its height above standing; jump height is the rise after take-off,
v_takeoff^2 / 2g (e.g. Linthorne 2001, Am J Phys 69:1198; the convention of force-plate
software and of the CMJ literature). Forces are handled in body weights (BW) once the body
weight is known; times in s.

A :class:`GrfTarget` is such a jump cut to its contact phase, aligned at movement onset
(t = 0), with its deviation from body weight optionally scaled (``scaled(k)``: F* = 1 + k (F -
1), whose COM motion is k times the original's): the experimental target of a tracking
control. One is embedded (``data/human_cmj_target.csv``, :func:`embedded_human_target`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.integrate import cumulative_trapezoid

G = 9.81  # m/s^2
QUIET_WINDOW_S = 0.3  # the body weight is the mean force over the record's first 0.3 s
# Quiet standing varies by ~0.3 % BW on a force plate; beyond this the first 0.3 s is not
# standing still and the body weight cannot be read from it.
QUIET_MAX_RELATIVE_SD = 0.02
ONSET_BAND_BW = 0.05  # movement onset: the force leaves body weight by more than 5 % ...
ONSET_HOLD_S = 0.05  # ... and stays out of the band this long (a crossing of 1 BW is brief)
FLIGHT_BW = 0.02  # airborne below 2 % of body weight (unloaded plates read ~0.3 % here)
_TIME_COLUMNS = ("time_s", "time", "t")
_FORCE_COLUMNS = ("fz_N", "fz", "fy_N", "fy", "force_N", "vertical_force_N", "grf_N")
EMBEDDED_TARGET = "human_cmj_target.csv"


class ForcePlateError(ValueError):
    """A force record that cannot be used, naming the file and the problem."""

    def __init__(self, source: str | Path, problem: str) -> None:
        super().__init__(f"{source}: {problem}")


def read_vertical_force(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(time_s, vertical force N) of a force record.

    CSV: a header row with a time column (one of ``time_s``, ``time``, ``t``) and a vertical
    force column (``fz_N``, ``fz``, ``fy_N``, ``fy``, ``force_N``, ``vertical_force_N``,
    ``grf_N``); lines starting with ``#`` are comments. OpenSim ``.mot``/``.sto``: ``time``
    and the sum of every ``*force_vy`` column (all plates, y up). Raises FileNotFoundError,
    or :class:`ForcePlateError` for a missing column, a non-numeric or non-finite value,
    fewer than 10 samples or a time that does not increase.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"force record {path} not found")
    if path.suffix.lower() in (".mot", ".sto"):
        from histmuscle.io.opensim_files import read_table

        _, cols = read_table(path)
        fy = [v for k, v in cols.items() if k.endswith("force_vy")]
        if not fy:
            raise ForcePlateError(path, "no '*force_vy' column (vertical GRF) in the file")
        t, f = cols["time"], np.sum(fy, axis=0)
    else:
        t, f = _read_csv(path)
    _check_samples(path, t, f)
    return t, f


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ForcePlateError(path, "empty file (expected a header row and data rows)")
    header = [h.strip() for h in rows[0]]
    time_col = next((header.index(c) for c in _TIME_COLUMNS if c in header), None)
    force_col = next((header.index(c) for c in _FORCE_COLUMNS if c in header), None)
    if time_col is None or force_col is None:
        missing = "time" if time_col is None else "vertical force"
        names = _TIME_COLUMNS if time_col is None else _FORCE_COLUMNS
        raise ForcePlateError(
            path, f"no {missing} column: the header has {header}, expected one of {list(names)}"
        )
    t, f = [], []
    for line, row in enumerate(rows[1:], start=2):
        try:
            t.append(float(row[time_col]))
            f.append(float(row[force_col]))
        except (ValueError, IndexError):
            raise ForcePlateError(
                path, f"data row {line}: not a number in the time or force column ({row})"
            ) from None
    return np.array(t), np.array(f)


def _check_samples(source: str | Path, t: np.ndarray, f: np.ndarray) -> None:
    if t.size < 10:
        raise ForcePlateError(source, f"{t.size} samples; a jump needs at least 10")
    for name, x in (("time", t), ("force", f)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise ForcePlateError(
                source,
                f"{name} is NaN or infinite at sample {bad[0] + 1} ({bad.size} such samples)",
            )
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0])
        raise ForcePlateError(
            source, f"time does not increase at sample {i + 2} ({t[i]} s -> {t[i + 1]} s)"
        )


def body_weight_N(
    time_s: np.ndarray, force_N: np.ndarray, source: str | Path = "force record"
) -> float:
    """Mean force over the first :data:`QUIET_WINDOW_S` of quiet standing (N). Raises
    :class:`ForcePlateError` if that window is shorter than 10 samples, its mean is not
    positive, or it varies by more than 2 % of its mean (not quiet standing)."""
    quiet = force_N[time_s - time_s[0] <= QUIET_WINDOW_S]
    if quiet.size < 10:
        raise ForcePlateError(
            source,
            f"only {quiet.size} samples in the first {QUIET_WINDOW_S} s: "
            "the body weight cannot be estimated",
        )
    mean, sd = float(np.mean(quiet)), float(np.std(quiet))
    if not mean > 0.0:
        raise ForcePlateError(
            source,
            f"mean force over the first {QUIET_WINDOW_S} s is {mean:.4g} N:"
            " the body weight cannot be estimated (no one standing?)",
        )
    if sd > QUIET_MAX_RELATIVE_SD * mean:
        raise ForcePlateError(
            source,
            f"the force varies by {100 * sd / mean:.1f} % of its mean "
            f"over the first {QUIET_WINDOW_S} s (quiet standing varies by "
            f"< {100 * QUIET_MAX_RELATIVE_SD:g} %): the body weight "
            "cannot be estimated",
        )
    return mean


def takeoff_index(force_bw: np.ndarray, start: int = 0) -> int | None:
    """First sample from ``start`` on below :data:`FLIGHT_BW` (None: never airborne)."""
    air = np.flatnonzero(force_bw[start:] < FLIGHT_BW)
    return int(start + air[0]) if air.size else None


def movement_onset_index(
    time_s: np.ndarray, force_bw: np.ndarray, end: int | None = None
) -> int | None:
    """First sample (before ``end``) where the force leaves body weight by more than
    :data:`ONSET_BAND_BW` and stays out of that band for :data:`ONSET_HOLD_S` (None: the
    force never does)."""
    end = force_bw.size if end is None else end
    out = np.abs(force_bw[:end] - 1.0) > ONSET_BAND_BW
    for i in np.flatnonzero(out):
        hold = (time_s[:end] >= time_s[i]) & (time_s[:end] <= time_s[i] + ONSET_HOLD_S)
        if np.all(out[hold]) and time_s[i] + ONSET_HOLD_S <= time_s[end - 1]:
            return int(i)
    return None


def com_motion(time_s: np.ndarray, force_bw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertical COM velocity m/s, COM height above the start m) from rest at the first
    sample: a = (F/W - 1) g integrated twice (trapezoidal rule)."""
    acc = (np.asarray(force_bw) - 1.0) * G
    vel = cumulative_trapezoid(acc, time_s, initial=0.0)
    return vel, cumulative_trapezoid(vel, time_s, initial=0.0)


def flight_height_m(takeoff_velocity_m_per_s: float | None) -> float:
    """Jump height by the force-plate convention, v^2 / 2g of an upward take-off velocity
    (0 for no take-off or a downward one)."""
    if takeoff_velocity_m_per_s is None or not takeoff_velocity_m_per_s > 0.0:
        return 0.0
    return float(takeoff_velocity_m_per_s) ** 2 / (2.0 * G)


@dataclass(frozen=True)
class GrfTarget:
    """A jump's contact phase as a tracking target (vertical GRF in BW, COM height in m).

    ``time_s`` is 0 at movement onset (negative before it); ``com_height_m`` is the COM
    above standing implied by the GRF; ``takeoff_s`` the take-off time on that axis.
    ``scale`` is k of :meth:`scaled` (1 for the measured jump).
    """

    time_s: np.ndarray
    grf_bw: np.ndarray
    com_height_m: np.ndarray
    com_velocity_m_per_s: np.ndarray
    takeoff_s: float
    body_mass_kg: float
    source: str
    scale: float = 1.0

    @property
    def takeoff_velocity_m_per_s(self) -> float:
        return float(np.interp(self.takeoff_s, self.time_s, self.com_velocity_m_per_s))

    @property
    def flight_height_m(self) -> float:
        return flight_height_m(self.takeoff_velocity_m_per_s)

    @property
    def com_lowering_m(self) -> float:
        return float(-np.min(self.com_height_m[self.time_s <= self.takeoff_s]))

    def scaled(self, k: float) -> GrfTarget:
        """The target with its deviation from body weight scaled: F* = 1 + k (F - 1) (BW), on
        the same time axis; its COM velocity and height are k times this target's."""
        if not (isinstance(k, (int, float)) and math.isfinite(k) and 0.0 < k <= 1.0):
            raise ValueError(f"target scale k must be in (0, 1], got {k!r}")
        return replace(
            self,
            grf_bw=1.0 + k * (self.grf_bw - 1.0),
            com_height_m=k * self.com_height_m,
            com_velocity_m_per_s=k * self.com_velocity_m_per_s,
            scale=self.scale * k,
        )

    @classmethod
    def from_force_record(cls, path: str | Path) -> GrfTarget:
        """From a measured CMJ (:func:`read_vertical_force`): body weight from the first
        0.3 s, movement onset, take-off, COM motion from rest; cut to 0.2 s before onset
        through take-off. Raises :class:`ForcePlateError` (naming the file) if
        any of these cannot be found."""
        t, f = read_vertical_force(path)
        weight = body_weight_N(t, f, path)
        f_bw = f / weight
        first_air = takeoff_index(f_bw)
        if first_air is None:
            raise ForcePlateError(
                path,
                f"the force never falls below {FLIGHT_BW} BW: no "
                "take-off (not a jump, or not in body weights?)",
            )
        onset = movement_onset_index(t, f_bw, first_air)
        if onset is None:
            raise ForcePlateError(
                path,
                "no movement onset before the take-off (the force "
                f"never leaves body weight by {ONSET_BAND_BW} BW)",
            )
        vel, height = com_motion(t, f_bw)
        height = height - height[onset]  # standing height: where the movement starts
        keep = slice(int(np.searchsorted(t, t[onset] - 0.2)), first_air + 1)
        return cls(
            t[keep] - t[onset],
            f_bw[keep],
            height[keep],
            vel[keep],
            float(t[first_air] - t[onset]),
            weight / G,
            str(path),
        )

    # -- the embedded file ------------------------------------------------------------------
    def to_csv(self, path: str | Path, n_points: int = 200, citation: str = "") -> None:
        """Write the target resampled to ``n_points`` evenly spaced times (the last at
        take-off), with its provenance in ``#`` comment lines."""
        t = np.linspace(self.time_s[0], self.takeoff_s, n_points)
        cols = {
            "time_s": t,
            "vertical_grf_bw": np.interp(t, self.time_s, self.grf_bw),
            "com_height_m": np.interp(t, self.time_s, self.com_height_m),
            "com_velocity_m_per_s": np.interp(t, self.time_s, self.com_velocity_m_per_s),
        }
        with open(path, "w", newline="", encoding="utf-8") as fh:
            for line in citation.splitlines():
                fh.write(f"# {line}\n")
            fh.write(f"# body_mass_kg={self.body_mass_kg:.6g} takeoff_s={self.takeoff_s:.6g}\n")
            w = csv.writer(fh)
            w.writerow(cols)
            for row in np.column_stack(list(cols.values())):
                w.writerow([f"{x:.7g}" for x in row])

    @classmethod
    def from_csv(cls, path: str | Path) -> GrfTarget:
        """Read a file written by :meth:`to_csv`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"GRF target {path} not found")
        meta: dict[str, float] = {}
        rows = []
        with open(path, newline="", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("#"):
                    for tok in line[1:].split():
                        key, _, val = tok.partition("=")
                        if key in ("body_mass_kg", "takeoff_s"):
                            meta[key] = float(val)
                elif line.strip():
                    rows.append(line.strip().split(","))
        need = ["time_s", "vertical_grf_bw", "com_height_m", "com_velocity_m_per_s"]
        if not rows or rows[0] != need or len(meta) != 2:
            raise ForcePlateError(
                path,
                f"not a GRF target file (columns {need} and a "
                "'# body_mass_kg=... takeoff_s=...' line)",
            )
        data = np.array(rows[1:], dtype=float)
        _check_samples(path, data[:, 0], data[:, 1])
        return cls(*data.T, meta["takeoff_s"], meta["body_mass_kg"], str(path))


def embedded_human_target() -> GrfTarget:
    """The measured CMJ embedded in ``data/`` (its file says where it comes from)."""
    from histmuscle.resources import data_file

    return GrfTarget.from_csv(data_file(EMBEDDED_TARGET))
