"""OpenSim Storage / TimeSeriesTable text files (``.mot``, ``.sto``) without OpenSim.

File layout (what OpenSim's ``Storage`` writes, and what both ``opensim.Storage`` and
``opensim.TimeSeriesTable`` read)::

    walk_ik                 <- name line (Storage: getName())
    version=1
    nRows=101
    nColumns=4              <- includes the time column
    inDegrees=yes
    DataType=double         <- .sto written by write_sto only
    endheader
    time<TAB>hip_flexion_r<TAB>knee_angle_r<TAB>ankle_angle_r
    0<TAB>12.5<TAB>-3.25<TAB>4
    ...

Values are written with Python's shortest round-trip representation (``repr(float)``), so
reading back (here or in OpenSim, which parses with ``strtod``) is exact.

Gotchas found against OpenSim 4.6 (see also the tests):

* The reader is chosen from the file extension: only ``.mot`` and ``.sto`` (and ``.trc``,
  ``.csv``, ``.c3d`` for other data) are accepted by ``TimeSeriesTable``/``Storage``; the
  writers here refuse other extensions.
* ``TimeSeriesTable`` requires strictly increasing time (an error otherwise); ``Storage``
  does not. The writers require it.
* Non-finite values: ``TimeSeriesTable`` reads ``nan``, ``inf`` and ``-inf`` all as NaN, and
  ``Storage`` silently stops reading at the first non-finite value. The writers reject
  non-finite values unless ``allow_nan=True`` (written as ``NaN``).
* Neither OpenSim class checks ``nRows``; ``Storage`` only warns about a wrong ``nColumns``
  and accepts rows with too few values; ``TimeSeriesTable`` reads a non-numeric value as
  NaN. :func:`read_table` is stricter: each of these is an :class:`OpenSimFileError` naming
  the file and line.
* ``TimeSeriesTable`` keeps the name line as metadata ``header`` and every other
  ``key=value`` line as metadata (``nRows``, ``nColumns``, ``inDegrees``, user keys), except
  ``DataType``, which it consumes. Files written by OpenSim 4's ``STOFileAdapter`` have
  ``version=3``, no name line and no ``nRows``/``nColumns``; :func:`read_table` reads both.
* Column labels are tab-separated by ``TimeSeriesTable`` but split on whitespace by older
  readers: the writers refuse labels containing whitespace.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "OpenSimFileError",
    "grf_column_labels",
    "read_table",
    "write_grf_mot",
    "write_mot",
    "write_sto",
]

_SUFFIXES = (".mot", ".sto")
_RESERVED = ("version", "nRows", "nColumns", "inDegrees", "DataType", "endheader")


class OpenSimFileError(ValueError):
    """A malformed ``.mot``/``.sto`` file; ``path`` and (1-based) ``line`` say where."""

    def __init__(self, path: str | Path, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        where = f"{path}, line {line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _check_path(path: str | Path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in _SUFFIXES:
        raise ValueError(
            f"{path}: OpenSim picks its reader from the extension; use .mot or "
            f".sto, not {path.suffix or '(none)'!r}"
        )
    return path


def _check_name(name: str | None, path: Path) -> str:
    name = path.stem if name is None else name
    if (
        not isinstance(name, str)
        or not name.strip()
        or any(c in name for c in "=\n\r")
        or name.strip() == "endheader"
    ):
        raise ValueError(f"table name must be a non-empty single line without '=', got {name!r}")
    return name.strip()


def _check_time(time_s: object) -> np.ndarray:
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"time_s must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time_s must be finite")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"time_s must be strictly increasing (OpenSim TimeSeriesTable "
            f"requires it): t[{i}]={t[i]!r} >= t[{i + 1}]={t[i + 1]!r}"
        )
    return t


def _check_columns(
    columns: Mapping[str, object], n: int, allow_nan: bool
) -> tuple[list[str], np.ndarray]:
    if not isinstance(columns, Mapping) or not columns:
        raise ValueError("columns must be a non-empty mapping label -> 1-D array")
    labels: list[str] = []
    data = np.empty((n, len(columns)))
    for j, (label, values) in enumerate(columns.items()):
        if not isinstance(label, str) or not label or any(c.isspace() for c in label):
            raise ValueError(
                f"column label {label!r}: must be a non-empty string without whitespace"
            )
        if label.lower() == "time":
            raise ValueError("'time' is written from time_s; do not pass it in columns")
        col = np.asarray(values, dtype=float)
        if col.shape != (n,):
            raise ValueError(f"column {label!r}: shape {col.shape}, expected ({n},) like time_s")
        if not allow_nan:
            bad = np.flatnonzero(~np.isfinite(col))
            if bad.size:
                k = int(bad[0])
                raise ValueError(
                    f"column {label!r}: non-finite value {float(col[k])!r} at row {k} "
                    "(OpenSim Storage stops reading there and TimeSeriesTable turns inf into "
                    "NaN); pass allow_nan=True to write NaN anyway"
                )
        labels.append(label)
        data[:, j] = col
    return labels, data


def _fmt(x: float) -> str:
    return repr(x) if math.isfinite(x) else "NaN"


def _write(
    path: str | Path,
    time_s: Sequence[float] | np.ndarray,
    columns: Mapping[str, Sequence[float] | np.ndarray],
    name: str | None,
    in_degrees: bool,
    allow_nan: bool,
    extra_header: Sequence[str] = (),
) -> Path:
    """The Storage file of :func:`write_mot` and :func:`write_sto` (``extra_header`` lines
    after ``inDegrees``)."""
    path = _check_path(path)
    name = _check_name(name, path)
    t = _check_time(time_s)
    labels, data = _check_columns(columns, t.size, allow_nan)
    lines = [
        name,
        "version=1",
        f"nRows={t.size}",
        f"nColumns={len(labels) + 1}",
        f"inDegrees={'yes' if in_degrees else 'no'}",
        *extra_header,
        "endheader",
        "\t".join(["time", *labels]),
    ]
    for ti, row in zip(t.tolist(), data.tolist()):
        lines.append("\t".join([_fmt(ti), *map(_fmt, row)]))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def write_mot(
    path: str | Path,
    time_s: Sequence[float] | np.ndarray,
    columns: Mapping[str, Sequence[float] | np.ndarray],
    in_degrees: bool,
    name: str | None = None,
    *,
    allow_nan: bool = False,
) -> Path:
    """Write an OpenSim motion (Storage, ``version=1``) file; returns the path.

    ``time_s`` (s) strictly increasing, shape (n,); ``columns`` maps labels to (n,) arrays in
    the file's units: angles in degrees when ``in_degrees`` is true (as OpenSim's IK output),
    radians otherwise; translations in m. ``name`` (default: the file stem) is the first line.
    """
    return _write(path, time_s, columns, name, in_degrees, allow_nan)


def write_sto(
    path: str | Path,
    time_s: Sequence[float] | np.ndarray,
    columns: Mapping[str, Sequence[float] | np.ndarray],
    *,
    name: str | None = None,
    in_degrees: bool = False,
    metadata: Mapping[str, str] | None = None,
    allow_nan: bool = False,
) -> Path:
    """Write an OpenSim Storage file with ``DataType=double`` for ``opensim.TimeSeriesTable``.

    Same layout as :func:`write_mot` (``version=1`` header, read by both ``Storage`` and
    ``TimeSeriesTable``) plus ``DataType=double`` and optional ``metadata`` lines
    ``key=value`` (``TimeSeriesTable.getTableMetaDataString(key)``). Units as
    :func:`write_mot`: time in s, angles in radians unless ``in_degrees``.
    """
    header = ["DataType=double"]
    for key, value in (metadata or {}).items():
        key, value = str(key), str(value)
        if (
            not key
            or key != key.strip()
            or any(c in key for c in "=\n\r\t ")
            or "\n" in value
            or "\r" in value
        ):
            raise ValueError(
                f"metadata {key!r}={value!r}: key must be one word without '=', value a single line"
            )
        if key in _RESERVED or key == "name":
            raise ValueError(f"metadata key {key!r} is written by write_sto itself")
        header.append(f"{key}={value}")
    return _write(path, time_s, columns, name, in_degrees, allow_nan, header)


def _torque_prefix(prefix: str) -> str:
    i = prefix.rfind("force")
    if i < 0:
        return f"{prefix}_torque"
    return prefix[:i] + "torque" + prefix[i + len("force") :]


def grf_column_labels(
    prefixes: str | Sequence[str] = "ground_force",
    torque_prefixes: str | Sequence[str] | None = None,
) -> list[str]:
    """Column labels of :func:`write_grf_mot`, in file order (without ``time``).

    Per plate ``{p}_vx, _vy, _vz`` (force, N), ``{p}_px, _py, _pz`` (point, m), then per
    plate ``{tp}_x, _y, _z`` (torque, N m); ``tp`` defaults to ``p`` with ``force`` replaced
    by ``torque`` (``ground_force`` -> ``ground_torque``).
    """
    ps = [prefixes] if isinstance(prefixes, str) else list(prefixes)
    if torque_prefixes is None:
        tps = [_torque_prefix(p) for p in ps]
    else:
        tps = [torque_prefixes] if isinstance(torque_prefixes, str) else list(torque_prefixes)
    if len(tps) != len(ps):
        raise ValueError(f"{len(ps)} force prefixes but {len(tps)} torque prefixes")
    labels = [f"{p}_{q}{a}" for p in ps for q in ("v", "p") for a in "xyz"]
    labels += [f"{tp}_{a}" for tp in tps for a in "xyz"]
    if len(set(labels)) != len(labels):
        raise ValueError(f"GRF prefixes {ps} / {tps} give duplicate column labels")
    return labels


def write_grf_mot(
    path: str | Path,
    time_s: Sequence[float] | np.ndarray,
    force_N: np.ndarray,
    cop_m: np.ndarray,
    torque_Nm: np.ndarray,
    prefix: str | Sequence[str] = "ground_force",
    *,
    torque_prefix: str | Sequence[str] | None = None,
    name: str | None = None,
) -> Path:
    """Write ground reaction forces in the layout of OpenSim's ``ExternalLoads`` data files.

    ``force_N`` (N), ``cop_m`` (centre of pressure / point of application, m) and
    ``torque_Nm`` (free torque, N m) are (n, 3) arrays in the ground frame, for one plate;
    for k plates pass (k, n, 3) arrays and k prefixes (e.g. ``("ground_force",
    "1_ground_force")``). Column labels: :func:`grf_column_labels`. Written with
    ``inDegrees=no``; in an ``ExternalForce`` use ``force_identifier = {prefix}_v``,
    ``point_identifier = {prefix}_p``, ``torque_identifier = {torque_prefix}_``.
    """
    prefixes = [prefix] if isinstance(prefix, str) else list(prefix)
    arrays = []
    for label, arr in (("force_N", force_N), ("cop_m", cop_m), ("torque_Nm", torque_Nm)):
        a = np.asarray(arr, dtype=float)
        if a.ndim == 2:
            a = a[None]
        if a.ndim != 3 or a.shape[0] != len(prefixes) or a.shape[2] != 3:
            raise ValueError(
                f"{label}: shape {np.shape(arr)}, expected (n, 3) for one prefix "
                f"or (k, n, 3) for k={len(prefixes)} prefixes"
            )
        arrays.append(a)
    f, p, m = arrays
    t = np.asarray(time_s, dtype=float)
    if not (f.shape[1] == p.shape[1] == m.shape[1] == t.size):
        raise ValueError(
            f"force/cop/torque have {f.shape[1]}/{p.shape[1]}/{m.shape[1]} rows, "
            f"time_s has {t.size}"
        )
    labels = grf_column_labels(prefixes, torque_prefix)
    blocks = [b for k in range(len(prefixes)) for b in (f[k], p[k])] + [
        m[k] for k in range(len(prefixes))
    ]
    stacked = np.concatenate(blocks, axis=1)
    columns = {lab: stacked[:, j] for j, lab in enumerate(labels)}
    return write_mot(path, t, columns, in_degrees=False, name=name)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _parse_bool(value: str, path: Path, line: int, key: str) -> bool:
    low = value.strip().lower()
    if low in ("yes", "true", "1"):
        return True
    if low in ("no", "false", "0"):
        return False
    raise OpenSimFileError(path, line, f"{key}={value!r}: expected yes or no")


def read_table(
    path: str | Path, *, to_radians: Collection[str] = ()
) -> tuple[dict[str, object], dict[str, np.ndarray]]:
    """Read an OpenSim ``.mot``/``.sto`` file (OpenSim 3 ``version=1`` or 4 headers).

    Returns ``(header, columns)``. ``header`` has ``name`` (str, ``""`` if the file has no
    name line), ``version``/``nRows``/``nColumns`` (int) and ``inDegrees`` (bool) when present,
    every other ``key=value`` line as a string (e.g. ``DataType``, ``OpenSimVersion``), and
    other free header lines under ``description``. ``columns`` maps each label, ``time``
    first, to a float array (s for time; values as stored).

    ``to_radians`` names angle columns to convert from degrees to radians when the file says
    ``inDegrees=yes`` (left unchanged otherwise; the header still reports the file).

    Raises :class:`FileNotFoundError` for a missing file and :class:`OpenSimFileError` (a
    :class:`ValueError` naming the file and line) for: no ``endheader``, no labels line,
    duplicate labels, a label count different from ``nColumns``, a row with the wrong number
    of values, a non-numeric value, a row count different from ``nRows``, or a ``DataType``
    other than ``double``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: OpenSim table file not found")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise OpenSimFileError(path, None, f"not a text file ({exc})") from None
    lines = text.splitlines()

    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise OpenSimFileError(
            path, None, f"no 'endheader' line in {len(lines)} lines; not an OpenSim .mot/.sto file"
        )

    header: dict[str, object] = {"name": ""}
    key_lines: dict[str, int] = {}
    description: list[str] = []
    for i in range(end):
        raw = lines[i].strip()
        lineno = i + 1
        if not raw:
            continue
        if "=" in raw:
            key, value = (s.strip() for s in raw.split("=", 1))
            key_lines[key] = lineno
            if key in ("version", "nRows", "nColumns"):
                try:
                    header[key] = int(value)
                except ValueError:
                    raise OpenSimFileError(
                        path, lineno, f"{key}={value!r}: expected an integer"
                    ) from None
            elif key == "inDegrees":
                header[key] = _parse_bool(value, path, lineno, key)
            else:
                header[key] = value
        elif not header["name"] and not key_lines and not description:
            header["name"] = raw
        else:
            description.append(raw)
    if description:
        header["description"] = "\n".join(description)
    dtype = header.get("DataType")
    if dtype is not None and str(dtype).lower() != "double":
        raise OpenSimFileError(
            path, key_lines["DataType"], f"DataType={dtype}: only double tables are supported"
        )

    i = end + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise OpenSimFileError(path, end + 1, "no column labels line after 'endheader'")
    label_line = i + 1
    raw = lines[i].rstrip("\r\n")
    if "\t" in raw:
        labels = [s.strip() for s in raw.split("\t")]
        while labels and not labels[-1]:
            labels.pop()
    else:
        labels = raw.split()
    if any(not lab for lab in labels):
        raise OpenSimFileError(path, label_line, "empty column label")
    dup = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dup:
        raise OpenSimFileError(path, label_line, f"duplicate column labels {dup}")
    ncol = len(labels)
    if "nColumns" in header and header["nColumns"] != ncol:
        raise OpenSimFileError(
            path,
            label_line,
            f"{ncol} column labels but the header "
            f"(line {key_lines['nColumns']}) says nColumns="
            f"{header['nColumns']}",
        )

    rows: list[list[float]] = []
    for k in range(i + 1, len(lines)):
        tokens = lines[k].split()
        if not tokens:
            continue
        if len(tokens) != ncol:
            raise OpenSimFileError(
                path,
                k + 1,
                f"{len(tokens)} values, expected {ncol} (one "
                f"per column label of line {label_line})",
            )
        try:
            rows.append([float(tok) for tok in tokens])
        except ValueError:
            j = next(j for j, tok in enumerate(tokens) if not _is_float(tok))
            raise OpenSimFileError(
                path, k + 1, f"non-numeric value {tokens[j]!r} in column {labels[j]!r}"
            ) from None
    if "nRows" in header and header["nRows"] != len(rows):
        raise OpenSimFileError(
            path,
            key_lines["nRows"],
            f"header says nRows={header['nRows']} but the file has {len(rows)} data rows",
        )

    data = np.array(rows, dtype=float).reshape(len(rows), ncol)
    columns = {lab: data[:, j].copy() for j, lab in enumerate(labels)}
    unknown = [c for c in to_radians if c not in columns]
    if unknown:
        raise KeyError(f"{path}: to_radians names columns not in the file: {unknown}")
    if header.get("inDegrees") is True:
        for c in to_radians:
            columns[c] = np.deg2rad(columns[c])
    return header, columns


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True
