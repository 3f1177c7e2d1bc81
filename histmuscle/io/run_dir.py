"""The run-folder format: what a simulation, an optimisation or a collocation writes into its
output folder, and what tracking, replays and comparisons read back.

- ``summary.json`` (:data:`SUMMARY`): the run's scalar results, a JSON object;
- ``kinematics.csv``, ``grf.csv``, ``muscles.csv`` (:data:`KINEMATICS`, :data:`GRF`,
  :data:`MUSCLES`): a header row of column names (the first ``time_s``), then one row per
  output time, every value with 9 significant digits.

Every write is atomic: the file is written beside its destination and moved into place with
:func:`os.replace`, so a reader never sees a partly written file.
"""

from __future__ import annotations

import csv
import json
import os
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike

SUMMARY = "summary.json"
KINEMATICS = "kinematics.csv"
GRF = "grf.csv"
MUSCLES = "muscles.csv"


def _write_atomic(path: Path, write: Callable[[IO[str]], None]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    _write_atomic(Path(path), lambda fh: fh.write(text))


def write_columns(path: str | Path, columns: Mapping[str, ArrayLike]) -> None:
    """Write equal-length columns (name -> values) as a CSV table of the run-folder format."""
    names = list(columns)

    def write(fh: IO[str]) -> None:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(np.asarray(columns[k], dtype=float).ravel() for k in names), strict=True):
            w.writerow([f"{float(x):.9g}" for x in row])

    _write_atomic(Path(path), write)


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """The columns (name -> float array) of a CSV table of the run-folder format; ValueError
    naming the file for an empty, ragged (e.g. cut mid-row) or non-numeric table."""
    with Path(path).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path} is empty")
    head = rows[0]
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(head):
            raise ValueError(
                f"{path}: line {line} has {len(row)} values, the header {len(head)} "
                "(a cut or damaged file?)"
            )
    try:
        body = np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(head))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return {k: body[:, i].copy() for i, k in enumerate(head)}


def write_summary(
    run_dir: str | Path,
    summary: Mapping[str, Any],
    *,
    indent: int = 2,
    final_newline: bool = True,
    default: Callable[[Any], Any] | None = None,
) -> None:
    """Write ``run_dir/summary.json`` (``indent``, ``default``: as for :func:`json.dumps`)."""
    text = json.dumps(summary, indent=indent, default=default) + ("\n" if final_newline else "")
    _write_atomic(Path(run_dir) / SUMMARY, lambda fh: fh.write(text))


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    """The content of ``run_dir/summary.json``."""
    return json.loads((Path(run_dir) / SUMMARY).read_text(encoding="utf-8"))
