"""In situ trial manifests and measured traces (CSV)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MANIFEST_COLUMNS = (
    "trial",
    "file",
    "time_col",
    "length_col",
    "force_col",
    "stim_on_s",
    "stim_off_s",
    "role",
)
ROLES = ("reference", "test", "passive")


@dataclass(frozen=True)
class Trial:
    """One manifest row; ``file`` is relative to the traces directory."""

    trial: str
    file: str
    time_col: str
    length_col: str
    force_col: str
    stim_on_s: float
    stim_off_s: float
    role: str


@dataclass(frozen=True, eq=False)
class Trace:
    """A measured trial: time (s), MTU length change (m) and force (N)."""

    time_s: np.ndarray
    length_m: np.ndarray
    force_N: np.ndarray


def read_manifest(path: str | Path) -> list[Trial]:
    """Trials of a manifest CSV; errors name the row and the column."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"manifest not found: {path}")
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))]
    if not rows:
        raise ValueError(f"manifest {path} has no trials")
    missing = [c for c in MANIFEST_COLUMNS if c not in rows[0]]
    if missing:
        raise ValueError(
            f"manifest {path} lacks column(s) {missing}; needs {list(MANIFEST_COLUMNS)}"
        )
    trials = []
    for i, r in enumerate(rows, start=2):
        where = f"manifest {path.name} line {i} (trial {r['trial']!r})"
        if r["role"] not in ROLES:
            raise ValueError(f"{where}: role {r['role']!r} is not one of {list(ROLES)}")
        try:
            on, off = float(r["stim_on_s"]), float(r["stim_off_s"])
        except ValueError:
            raise ValueError(f"{where}: stim_on_s/stim_off_s must be numbers") from None
        if not (math.isfinite(on) and math.isfinite(off)) or off <= on:
            raise ValueError(f"{where}: need finite stim_on_s < stim_off_s, got {on}, {off}")
        trials.append(
            Trial(
                r["trial"],
                r["file"],
                r["time_col"],
                r["length_col"],
                r["force_col"],
                on,
                off,
                r["role"],
            )
        )
    names = [t.trial for t in trials]
    if len(set(names)) != len(names):
        raise ValueError(f"manifest {path}: trial names must be unique")
    return trials


def read_trace(trial: Trial, traces_dir: str | Path) -> Trace:
    """Columns of one trial; rows without a time value are dropped (an appended second
    recording in Herzog & Leonard's 3 mm/s file has none); lengths read in mm.
    ValueError naming the file for an empty file, a missing column, fewer than 10 complete
    rows or times that go back."""
    path = Path(traces_dir) / trial.file
    if not path.is_file():
        raise FileNotFoundError(
            f"trace file {path} for trial {trial.trial!r} not found; see data/README.md for "
            "where to get the Herzog & Leonard (2002) traces"
        )
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        first = next(reader, None)
        if first is None:
            raise ValueError(f"trace file {path} for trial {trial.trial!r} is empty")
        header = [h.strip() for h in first]
        rows = list(reader)
    cols = {}
    for key in (trial.time_col, trial.length_col, trial.force_col):
        if key not in header:
            raise ValueError(
                f"{path.name}: no column {key!r} for trial {trial.trial!r}; columns are {header}"
            )
        j = header.index(key)
        cols[key] = np.array([_number(r[j]) if j < len(r) else np.nan for r in rows])
    t = cols[trial.time_col]
    keep = np.isfinite(t) & np.isfinite(cols[trial.length_col]) & np.isfinite(cols[trial.force_col])
    if keep.sum() < 10:
        raise ValueError(f"{path.name}: trial {trial.trial!r} has fewer than 10 complete rows")
    back = np.flatnonzero(np.diff(t[keep]) < 0)
    if back.size:
        k = np.flatnonzero(keep)[back[0] + 1]
        raise ValueError(
            f"{path}: time column {trial.time_col!r} goes back at line {k + 2} "
            f"({t[keep][back[0]]:g} s, then {t[k]:g} s); the rows must be in time order"
        )
    return Trace(t[keep], cols[trial.length_col][keep] * 1e-3, cols[trial.force_col][keep])


def _number(text: str) -> float:
    text = text.strip()
    try:
        return float(text) if text else math.nan
    except ValueError:
        return math.nan


def read_digitized_blocks(path: str | Path) -> dict[str, np.ndarray]:
    """Curves digitised one after another: a ``x,<name>`` header line, then ``x,y`` rows.

    Returns ``{name: array (n, 2)}`` sorted by x (digitised points are not in order).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"digitised data file not found: {path}")
    blocks: dict[str, list[tuple[float, float]]] = {}
    current = None
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        parts = line.split(",")
        if len(parts) != 2:
            raise ValueError(f"{path.name} line {i}: expected two comma-separated values")
        if parts[0].strip() == "x":
            current = parts[1].strip()
            blocks[current] = []
            continue
        if current is None:
            raise ValueError(f"{path.name} line {i}: data before the first 'x,<name>' header")
        blocks[current].append((float(parts[0]), float(parts[1])))
    return {k: np.array(sorted(v)) for k, v in blocks.items()}
