"""The run-folder format: what a simulation, an optimisation or a collocation writes into its
output folder, and what tracking, replays and comparisons read back.

- ``summary.json`` (:data:`SUMMARY`): the run's scalar results, a JSON object, with how the
  run was made under ``provenance`` (:func:`provenance`);
- ``kinematics.csv``, ``grf.csv``, ``muscles.csv`` (:data:`KINEMATICS`, :data:`GRF`,
  :data:`MUSCLES`): a header row of column names (the first ``time_s``), then one row per
  output time, every value with 9 significant digits.

Every write is atomic: the file is written beside its destination and moved into place with
:func:`os.replace`, so a reader never sees a partly written file. A whole run folder is made
atomic by :func:`staged`: the run is written into a temporary folder beside ``--out`` and
swapped into place when complete, so a folder never mixes two runs nor holds half a run.
:func:`check_out_dir` refuses an output path that cannot become a folder before any work.
:func:`read_run` reads a run folder back, checked, raising :class:`RunFolderError`.
"""

from __future__ import annotations

import csv
import fnmatch
import io
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from functools import cache
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike

SUMMARY = "summary.json"
KINEMATICS = "kinematics.csv"
GRF = "grf.csv"
MUSCLES = "muscles.csv"

RUN_LOG = "run.log"
PROJECT_FILES = (
    # every command: what it printed
    RUN_LOG,
    # simulate (and the best candidate of jump, the replay of collocate)
    SUMMARY,
    KINEMATICS,
    GRF,
    MUSCLES,
    "kinematics.mot",
    "grf.mot",
    "muscles.sto",
    "grf.png",
    "joint_angles.png",
    "com_height.png",
    "muscles.png",
    "posture.json",
    # jump
    "best_excitations.json",
    "best_posture.json",
    "checkpoint.json",
    "optimization.csv",
    # collocate
    "checkpoint.npz",
    "solution.npz",
    "replay",
    "first_order",
    # insitu, cycles, moment-arms
    "insitu_protocols.csv",
    "insitu_protocols.png",
    "insitu_rmse.csv",
    "insitu_*.png",
    "cycles.csv",
    "cycles.png",
    "moment_arms.csv",
    "moment_arms_rms.csv",
    "moment_arms.png",
    # temporary files of atomic writes
    ".*.tmp",
    "*.tmp.npz",
)
"""Names (glob patterns) of what the commands write into a run folder: :func:`staged`
replaces a folder holding only these, and refuses one holding anything else."""


class RunFolderError(ValueError):
    """A run folder or one of its files that cannot be read as asked (the message names the
    folder, the file and the line, column or field)."""


def _write_atomic(path: Path, write: Callable[[IO[str]], None]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class _Tee(io.TextIOBase):
    """Writes to ``stream`` and to ``copy``."""

    def __init__(self, stream: IO[str], copy: io.StringIO) -> None:
        self.stream, self.copy = stream, copy

    def write(self, text: str) -> int:
        self.copy.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


@contextmanager
def tee_output(*streams: str) -> Iterator[io.StringIO]:
    """Inside, what is printed to ``sys.<stream>`` (e.g. ``"stdout"``, ``"stderr"``) is still
    printed and also kept in the yielded buffer (what a command writes to its ``run.log``)."""
    copy = io.StringIO()
    saved = {name: getattr(sys, name) for name in streams}
    for name, stream in saved.items():
        setattr(sys, name, _Tee(stream, copy))
    try:
        yield copy
    finally:
        for name, stream in saved.items():
            setattr(sys, name, stream)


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
    """The columns (name -> float array) of a CSV table of the run-folder format;
    RunFolderError naming the file for an empty, ragged (e.g. cut mid-row) or non-numeric
    table."""
    try:
        with Path(path).open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise RunFolderError(f"{path}: not a text table ({exc})") from None
    if not rows:
        raise RunFolderError(f"{path} is empty")
    head = rows[0]
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(head):
            raise RunFolderError(
                f"{path}: line {line} has {len(row)} values, the header {len(head)} "
                "(a cut or damaged file?)"
            )
    try:
        body = np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(head))
    except ValueError as exc:
        raise RunFolderError(f"{path}: {exc}") from None
    return {k: body[:, i].copy() for i, k in enumerate(head)}


def write_summary(
    run_dir: str | Path,
    summary: Mapping[str, Any],
    *,
    indent: int = 2,
    final_newline: bool = True,
    default: Callable[[Any], Any] | None = None,
) -> None:
    """Write ``run_dir/summary.json`` (``indent``, ``default``: as for :func:`json.dumps`), with
    :func:`provenance` under ``provenance`` (its ``seed`` the summary's, None if it has none:
    a deterministic run)."""
    summary = {**summary, "provenance": {**provenance(), "seed": summary.get("seed")}}
    text = json.dumps(summary, indent=indent, default=default) + ("\n" if final_newline else "")
    _write_atomic(Path(run_dir) / SUMMARY, lambda fh: fh.write(text))


@cache
def _source_commit() -> str | None:
    """The git commit of the source tree histmuscle runs from (``+dirty`` with uncommitted
    changes), None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty else "")


def provenance() -> dict[str, Any]:
    """How a run was made: the package version, the source's git commit (None outside a
    checkout), the command line, the Python version and the UTC time of writing."""
    from histmuscle import __version__

    return {
        "histmuscle_version": __version__,
        "git_commit": _source_commit(),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else [],
        "python": platform.python_version(),
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    """The content of ``run_dir/summary.json``; RunFolderError if it is not a JSON object."""
    path = Path(run_dir) / SUMMARY
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunFolderError(f"{path}: not JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{path}: not a JSON object")
    return summary


@dataclass(frozen=True)
class RunTables:
    """A run folder's tables (column name -> values) and summary as :func:`read_run` read
    them; one not asked for is empty."""

    kinematics: dict[str, np.ndarray]
    grf: dict[str, np.ndarray]
    muscles: dict[str, np.ndarray]
    summary: dict[str, Any]


def read_run(
    folder: str | Path,
    *,
    kinematics: Sequence[str | tuple[str, ...]] | None = None,
    grf: Sequence[str | tuple[str, ...]] | None = None,
    muscles: Sequence[str | tuple[str, ...]] | None = None,
    summary: Sequence[str] | None = None,
) -> RunTables:
    """The tables and the summary of run folder ``folder``, each read if its argument is not
    None, and checked: every table read has ``time_s`` and the listed columns (a tuple: one of
    these names), at least 2 rows and the times of the others; the ``summary`` fields listed
    are positive numbers.
    RunFolderError naming the folder, the file and the line, column or field otherwise."""
    d = Path(folder)
    if not d.is_dir():
        raise RunFolderError(f"{d}: not a run folder (no such directory)")
    asked = {
        n: c for n, c in ((KINEMATICS, kinematics), (GRF, grf), (MUSCLES, muscles)) if c is not None
    }
    files = [*asked, *([] if summary is None else [SUMMARY])]
    missing = [n for n in files if not (d / n).is_file()]
    if missing:
        raise RunFolderError(
            f"{d}: not a run folder (no {' or '.join(missing)}; a run folder is what "
            "`histmuscle simulate --out DIR` writes)"
        )
    tables: dict[str, dict[str, np.ndarray]] = {}
    first = next(iter(asked), KINEMATICS)
    for name, columns in asked.items():
        table = tables[name] = read_columns(d / name)
        needed = [(c,) if isinstance(c, str) else c for c in ("time_s", *columns)]
        lost = [" or ".join(c) for c in needed if not any(n in table for n in c)]
        if lost:
            raise RunFolderError(f"{d / name}: no column {', '.join(lost)}")
        t, t0 = table["time_s"], tables[first]["time_s"]
        if len(t) < 2:
            raise RunFolderError(f"{d / name}: fewer than 2 rows")
        if t.shape != t0.shape or not np.allclose(t, t0):
            raise RunFolderError(f"{d}: {name} and {first} have different times")
    fields = {} if summary is None else read_summary(d)
    for key in summary or ():
        if not (isinstance(v := fields.get(key), (int, float)) and 0 < v < float("inf")):
            raise RunFolderError(f"{d / SUMMARY}: no positive '{key}'")
    return RunTables(*(tables.get(n, {}) for n in (KINEMATICS, GRF, MUSCLES)), fields)


def check_out_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` if it can be (or is) a run folder: not a file, not inside a file, and in a
    writable folder; otherwise ValueError naming ``option``, the path and the problem."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{option} {p}: is a file, not a folder")
    existing = p
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{option} {p}: {existing} is a file, not a folder")
    for folder in dict.fromkeys((p.parent if p.exists() else existing, existing)):
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ValueError(f"{option} {p}: folder {folder} is not writable")
    return p


def unknown_files(path: str | Path) -> list[str]:
    """Entries of folder ``path`` that no command writes (not matching :data:`PROJECT_FILES`),
    sorted; empty if ``path`` does not exist."""
    p = Path(path)
    if not p.is_dir():
        return []
    return sorted(
        e.name
        for e in p.iterdir()
        if not any(fnmatch.fnmatchcase(e.name, pat) for pat in PROJECT_FILES)
    )


def _check_replaceable(out: Path, option: str) -> None:
    check_out_dir(out, option)
    unknown = unknown_files(out)
    if unknown:
        shown = ", ".join(unknown[:5]) + (", ..." if len(unknown) > 5 else "")
        raise ValueError(
            f"{option} {out}: the folder holds files histmuscle did not write ({shown}); "
            "give a new or empty folder, or one holding only an earlier run"
        )


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's
        return True
    return True


def _clean_after_killed_runs(out: Path) -> None:
    """Remove what runs killed mid-write left beside ``out`` (their processes are gone): a
    staging folder; an earlier run moved aside for the swap goes back if ``out`` is missing."""
    pattern = re.compile(rf"\.{re.escape(out.name)}\.(\d+)\.[0-9a-f]{{32}}\.(staging|old)")
    for path in sorted(out.parent.iterdir()):
        found = pattern.fullmatch(path.name)
        if found is None or _alive(int(found.group(1))):
            continue
        if found.group(2) == "old" and not out.exists():
            os.replace(path, out)
        else:
            shutil.rmtree(path, ignore_errors=True)


@contextmanager
def staged(out: str | Path, option: str = "--out") -> Iterator[Path]:
    """Write a run folder atomically: yields a new temporary folder beside ``out``; when the
    block ends normally the temporary folder replaces ``out`` (an earlier run in it is
    removed as a whole), and when it raises (or is interrupted) the temporary folder is
    removed and ``out`` is left as it was.

    Refused with ValueError before the block runs (and again before the swap) if ``out``
    cannot be a folder (:func:`check_out_dir`) or holds files no command writes
    (:func:`unknown_files`)."""
    out = Path(out).absolute()
    _check_replaceable(out, option)
    out.parent.mkdir(parents=True, exist_ok=True)
    _clean_after_killed_runs(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex}.staging")
    tmp.mkdir()
    try:
        yield tmp
        _check_replaceable(out, option)
        if out.exists():
            old = out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex}.old")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
