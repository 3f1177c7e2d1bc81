"""Play a motion file through an OpenSim model in OpenSim 4.6 (in a subprocess).

:func:`play_motion` loads a ``.osim`` model (``opensim.Model``, ``initSystem``), reads a
``.mot``/``.sto`` motion as an ``opensim.TimeSeriesTable``, and for every row sets each
column's coordinate (rotations converted from degrees when the file says
``inDegrees=yes``, as OpenSim's GUI does) and realizes the position stage. It reports
the whole-body COM (``calcMassCenterPosition``) and every muscle's path length per row.
OpenSim runs in a fresh interpreter (see :mod:`histmuscle.peers.runner`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from histmuscle.peers.runner import opensim_available, run_python_json

__all__ = ["opensim_available", "play_motion"]

_SCRIPT = r"""
import json, math, sys
import opensim as osim
osim.Logger.setLevelString("error")
cfg = json.loads(sys.stdin.read())
model = osim.Model(cfg["osim"])
state = model.initSystem()
coords = model.getCoordinateSet()
coord_names = [coords.get(i).getName() for i in range(coords.getSize())]
muscles = model.getMuscles()
muscle_names = [muscles.get(i).getName() for i in range(muscles.getSize())]
table = osim.TimeSeriesTable(cfg["mot"])
labels = list(table.getColumnLabels())
in_degrees = (
    table.hasTableMetaDataKey("inDegrees")
    and table.getTableMetaDataAsString("inDegrees").strip().lower() == "yes"
)
unknown = [c for c in labels if c not in coord_names]
known = [c for c in labels if c in coord_names]
rotational = {
    c: coords.get(c).getMotionType() == osim.Coordinate.Rotational for c in known
}
columns = {c: table.getDependentColumn(c).to_numpy() for c in known}
times = list(table.getIndependentColumn())
com, lengths = [], []
for k in range(len(times)):
    for c in known:
        value = float(columns[c][k])
        if in_degrees and rotational[c]:
            value = math.radians(value)
        coords.get(c).setValue(state, value, False)
    model.realizePosition(state)
    com.append(list(model.calcMassCenterPosition(state).to_numpy()))
    lengths.append([muscles.get(i).getLength(state) for i in range(muscles.getSize())])
print("JSON" + json.dumps({
    "coordinates": coord_names,
    "columns": labels,
    "unknown_columns": unknown,
    "in_degrees": bool(in_degrees),
    "time_s": times,
    "com_m": com,
    "total_mass_kg": model.getTotalMass(state),
    "n_bodies": model.getNumBodies(),
    "muscle_names": muscle_names,
    "mtu_lengths_m": lengths,
}))
"""


def play_motion(osim_path: str | Path, mot_path: str | Path, timeout_s: float = 600) -> dict:
    """Play ``mot_path`` through the model ``osim_path`` in OpenSim; returns a dict with
    ``coordinates`` (model), ``columns`` (file, without time), ``unknown_columns`` (file
    columns that are no coordinate of the model, left unplayed), ``in_degrees``,
    ``time_s`` (n,), ``com_m`` (n, 3) whole-body COM in ground, ``total_mass_kg``,
    ``n_bodies``, ``muscle_names`` and ``mtu_lengths_m`` (n, n_muscles).

    RuntimeError with OpenSim's message if the model does not load or a frame fails.
    """
    cfg = {"osim": str(Path(osim_path).resolve()), "mot": str(Path(mot_path).resolve())}
    out = run_python_json(_SCRIPT, stdin=json.dumps(cfg), timeout_s=timeout_s)
    for key in ("time_s", "com_m", "mtu_lengths_m"):
        out[key] = np.asarray(out[key], dtype=float)
    return out
