"""Moment arms of gait2392 muscles computed by OpenSim 4.x (run in a subprocess).

``opensim`` and ``casadi`` cannot share one Python process, so OpenSim is never imported here:
:func:`opensim_moment_arms` starts ``python -c <script>`` with the requests as JSON on stdin
and reads the answer as JSON from stdout.

For each request (OpenSim muscle name, OpenSim coordinate name, angles in rad) the script
loads the model, unlocks every coordinate, puts every coordinate at its default value (0 rad
for all joint angles of gait2392), then for each angle sets the requested coordinate,
realises the position stage and calls ``Muscle.computeMomentArm(state, coordinate)``. OpenSim's
moment arm has the same sign convention as :func:`histmuscle.model.paths.moment_arms`:
``r = -dL/dq`` (m), positive when tension drives the coordinate in its positive direction.

Names: a jumper MTU maps onto the gait2392 muscle whose path it uses. That name is read from
the ``source`` column of ``data/jumper_muscles.csv`` (its first token, e.g.
``glut_max2_r + 1 glut_max1_r Fmax; ...`` -> ``glut_max2_r``); if a table has no usable source
:data:`FALLBACK_OPENSIM_MUSCLE` gives it. Jumper coordinates map onto gait2392 coordinates by
:data:`OPENSIM_COORDINATE` (``midfoot`` has no counterpart: gait2392's calcaneus is rigid and
its subtalar axis is not sagittal).

Lengths: the jumper is gait2392 scaled by ``lengths x s`` (header of the muscle CSV,
s = 1.62 m / 1.80 m). A uniform geometric scaling multiplies every moment arm by ``s`` and
leaves angles unchanged, so comparisons multiply OpenSim's moment arms by
:func:`length_scale_from_table_file` (argument ``length_scale``).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histmuscle.model.moment_arm_curves import MEAN, MomentArmRow, curves_by_key
from histmuscle.model.paths import load_muscle_table
from histmuscle.peers.runner import run_python_json
from histmuscle.resources import data_file

__all__ = [
    "FALLBACK_OPENSIM_MUSCLE",
    "OPENSIM_COORDINATE",
    "DEFAULT_LENGTH_SCALE",
    "OpenSimRequest",
    "OpenSimUnavailableError",
    "check_osim_file",
    "length_scale_from_table_file",
    "opensim_coordinate_name",
    "opensim_muscle_name",
    "opensim_curves",
    "opensim_moment_arms",
]

OPENSIM_COORDINATE: dict[str, str] = {
    "hip": "hip_flexion",
    "knee": "knee_angle",
    "ankle": "ankle_angle",
    "toe": "mtp_angle",
}
"""Jumper joint (without side suffix) -> gait2392 coordinate (without side suffix)."""

FALLBACK_OPENSIM_MUSCLE: dict[str, str] = {
    "glut_max": "glut_max2",
    "add_mag": "add_mag3",
    "glut_med_ant": "glut_med1",
    "glut_med_post": "glut_med3",
    "med_ham": "semimem",
}
"""Lumped jumper MTU (without side suffix) -> gait2392 muscle whose path it uses; used only
when the muscle table has no ``source`` column. Every other MTU keeps its own name."""

DEFAULT_LENGTH_SCALE = 1.62 / 1.80
"""Jumper/gait2392 length ratio (subject height 1.62 m over gait2392's 1.80 m), used when the
muscle CSV header does not state ``lengths x ...``."""

_SIDE = re.compile(r"_(r|l)$")
_MUSCLE_TOKEN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*_(r|l)$")
_SCALE = re.compile(r"lengths\s*x\s*([0-9]*\.?[0-9]+)")


class OpenSimUnavailableError(RuntimeError):
    """``import opensim`` failed in the subprocess (not installed or broken)."""


@dataclass(frozen=True)
class OpenSimRequest:
    """Moment arms of OpenSim ``muscle`` about OpenSim ``coordinate`` at ``angles_rad``.

    ``group``, ``mtu`` and ``label`` (the jumper names of group, MTU and coordinate) only label
    the returned rows; they default to the OpenSim names.
    """

    muscle: str
    coordinate: str
    angles_rad: tuple[float, ...]
    group: str = ""
    mtu: str = ""
    label: str = ""


def check_osim_file(osim_path: str | Path) -> Path:
    """``osim_path`` as a Path; FileNotFoundError if missing, ValueError if not an .osim file."""
    path = Path(osim_path)
    if not path.is_file():
        raise FileNotFoundError(f"OpenSim model file not found: {path}")
    if path.suffix.lower() != ".osim":
        raise ValueError(f"not an OpenSim model (.osim) file: {path}")
    with path.open("rb") as fh:
        head = fh.read(4096).lstrip()
    if not head.startswith(b"<") or b"OpenSimDocument" not in head:
        raise ValueError(f"{path} is not an OpenSim XML document (no <OpenSimDocument> root)")
    return path


def length_scale_from_table_file(path: str | Path | None = None) -> float:
    """Length scale jumper/gait2392 from the ``lengths x S`` header of the muscle CSV.

    Default file ``data/jumper_muscles.csv``; :data:`DEFAULT_LENGTH_SCALE` if the header does
    not state it.
    """
    path = Path(path) if path is not None else data_file("jumper_muscles.csv")
    with path.open() as fh:
        for line in fh:
            if not line.lstrip().startswith("#"):
                break
            m = _SCALE.search(line)
            if m:
                return float(m.group(1))
    return DEFAULT_LENGTH_SCALE


def opensim_muscle_name(mtu: str, source: str = "") -> str:
    """gait2392 muscle whose path jumper MTU ``mtu`` uses.

    ``source`` is the MTU's ``source`` entry of the muscle table; its first token names the
    path muscle. Without a usable source, :data:`FALLBACK_OPENSIM_MUSCLE` (else ``mtu``).
    """
    token = source.strip().split()[0].rstrip(";,") if source.strip() else ""
    if _MUSCLE_TOKEN.match(token):
        return token
    m = _SIDE.search(mtu)
    if m is None:
        return FALLBACK_OPENSIM_MUSCLE.get(mtu, mtu)
    base = mtu[: m.start()]
    return f"{FALLBACK_OPENSIM_MUSCLE.get(base, base)}_{m.group(1)}"


def opensim_coordinate_name(coordinate: str) -> str | None:
    """gait2392 coordinate of jumper coordinate ``coordinate`` (e.g. ``knee_r`` ->
    ``knee_angle_r``); None if it has no counterpart (``midfoot_*``)."""
    m = _SIDE.search(coordinate)
    if m is None:
        return OPENSIM_COORDINATE.get(coordinate)
    base = OPENSIM_COORDINATE.get(coordinate[: m.start()])
    return None if base is None else f"{base}_{m.group(1)}"


_SCRIPT = r"""
import json, sys
try:
    import opensim as osim
except Exception as exc:  # noqa: BLE001
    print("JSON" + json.dumps({"import_error": f"{type(exc).__name__}: {exc}"}))
    sys.exit(0)
job = json.load(sys.stdin)
model = osim.Model(job["osim"])
state = model.initSystem()
cs = model.getCoordinateSet()
muscles = model.getMuscles()
mnames = {muscles.get(i).getName() for i in range(muscles.getSize())}
cnames = {cs.get(i).getName() for i in range(cs.getSize())}
bad_m = sorted({r["muscle"] for r in job["requests"]} - mnames)
bad_c = sorted({r["coordinate"] for r in job["requests"]} - cnames)
if bad_m or bad_c:
    print("JSON" + json.dumps({"error": f"not in the model: muscles {bad_m}, coordinates {bad_c}"}))
    sys.exit(0)
for i in range(cs.getSize()):
    cs.get(i).setLocked(state, False)
def reset():
    for i in range(cs.getSize()):
        c = cs.get(i)
        c.setValue(state, c.getDefaultValue(), False)
out = []
for r in job["requests"]:
    reset()
    coord = cs.get(r["coordinate"])
    mus = muscles.get(r["muscle"])
    vals = []
    for a in r["angles"]:
        coord.setValue(state, float(a), False)
        model.realizePosition(state)
        vals.append(mus.computeMomentArm(state, coord))
    out.append(vals)
print("JSON" + json.dumps({"moment_arms": out, "version": osim.GetVersion()}))
"""


def _run(payload: dict, timeout_s: float) -> dict:
    try:
        result = run_python_json(_SCRIPT, stdin=json.dumps(payload), timeout_s=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"OpenSim subprocess timed out after {timeout_s} s") from exc
    if "import_error" in result:
        raise OpenSimUnavailableError(
            f"opensim is not importable by {sys.executable}: {result['import_error']}"
        )
    if "error" in result:
        raise KeyError(result["error"])
    return result


def opensim_moment_arms(
    osim_path: str | Path,
    requests: Iterable[OpenSimRequest | tuple[str, str, Sequence[float]]],
    length_scale: float = 1.0,
    timeout_s: float = 300.0,
) -> list[MomentArmRow]:
    """OpenSim moment arms, as rows of :class:`~histmuscle.model.moment_arm_curves.MomentArmRow`.

    ``requests``: :class:`OpenSimRequest` or plain ``(muscle, coordinate, angles_rad)``
    tuples (OpenSim names). Each row has ``source='opensim'`` and
    ``moment_arm_m = length_scale x`` OpenSim's moment arm (m; ``length_scale`` = 1 gives
    OpenSim's own values). Errors: FileNotFoundError / ValueError for a missing or non-.osim
    file, :class:`OpenSimUnavailableError` if opensim cannot be imported, KeyError for a
    muscle or coordinate absent from the model, RuntimeError if OpenSim fails.
    """
    path = check_osim_file(osim_path)
    reqs = [
        r
        if isinstance(r, OpenSimRequest)
        else OpenSimRequest(r[0], r[1], tuple(float(a) for a in r[2]))
        for r in requests
    ]
    if not reqs:
        return []
    payload = {
        "osim": str(path.resolve()),
        "requests": [
            {
                "muscle": r.muscle,
                "coordinate": r.coordinate,
                "angles": [float(a) for a in r.angles_rad],
            }
            for r in reqs
        ],
    }
    result = _run(payload, timeout_s)
    rows: list[MomentArmRow] = []
    for r, vals in zip(reqs, result["moment_arms"], strict=True):
        for a, v in zip(r.angles_rad, vals, strict=True):
            rows.append(
                MomentArmRow(
                    r.group or r.muscle,
                    r.mtu or r.muscle,
                    r.label or r.coordinate,
                    float(a),
                    float(v) * length_scale,
                    "opensim",
                )
            )
    return rows


def opensim_curves(
    rows: Sequence[MomentArmRow],
    osim_path: str | Path,
    table_file: str | Path | None = None,
    length_scale: float | None = None,
) -> list[MomentArmRow]:
    """OpenSim's curves for the histmuscle MTU curves in ``rows`` (same angles), plus means.

    MTU -> gait2392 muscle from the muscle table's ``source`` column (see
    :func:`opensim_muscle_name`); coordinates without a
    gait2392 counterpart (midfoot) are skipped. OpenSim moment arms are multiplied by
    ``length_scale`` (default: the ``lengths x`` header of ``table_file``, the jumper's 0.9),
    m. Group means are over the same MTUs as the histmuscle means.
    """
    table = load_muscle_table(table_file) if table_file is not None else load_muscle_table()
    if length_scale is None:
        length_scale = length_scale_from_table_file(table_file)
    source_of = dict(zip(table.names, table.sources or [""] * table.n))
    reqs = []
    for (src, g, mtu, coord), (angles, _) in curves_by_key(rows).items():
        osim_coord = opensim_coordinate_name(coord)
        if src != "histmuscle" or mtu == MEAN or osim_coord is None:
            continue
        reqs.append(
            OpenSimRequest(
                opensim_muscle_name(mtu, source_of.get(mtu, "")),
                osim_coord,
                tuple(angles.tolist()),
                g,
                mtu,
                coord,
            )
        )
    out = opensim_moment_arms(osim_path, reqs, length_scale=length_scale)
    per_mtu = curves_by_key(out)
    means: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
    angles_of: dict[tuple[str, str], np.ndarray] = {}
    for (_, g, _, coord), (angles, r) in per_mtu.items():
        means[(g, coord)].append(r)
        angles_of[(g, coord)] = angles
    for (g, coord), curves in means.items():
        mean = np.mean(curves, axis=0)
        out.extend(
            MomentArmRow(g, MEAN, coord, float(a), float(v), "opensim")
            for a, v in zip(angles_of[(g, coord)], mean)
        )
    return out
