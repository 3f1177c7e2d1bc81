"""Simulation results as OpenSim files, read back by OpenSim 4.6 itself (a subprocess)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from histmuscle.peers.opensim_ergometer import opensim_available
from histmuscle.simulate.jumper import simulate_to_dir

READ = r"""
import json, sys
import opensim as osim
out = {}
for name in sys.argv[1:]:
    t = osim.TimeSeriesTable(name)
    labels = list(t.getColumnLabels())
    out[name] = {"labels": labels, "time": list(t.getIndependentColumn()),
                 "cols": {k: list(t.getDependentColumn(k).to_numpy()) for k in labels}}
print(json.dumps(out))
"""


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return {h: np.array([float(r[i]) for r in rows[1:]]) for i, h in enumerate(rows[0])}


@pytest.mark.skipif(not opensim_available(), reason="opensim not importable")
def test_opensim_reads_the_results_back(tmp_path):
    simulate_to_dir("hill", None, 0.1, str(tmp_path))
    files = [str(tmp_path / n) for n in ("kinematics.mot", "grf.mot", "muscles.sto")]
    proc = subprocess.run(
        [sys.executable, "-c", READ, *files], capture_output=True, text=True, check=True
    )
    tables = json.loads(proc.stdout.strip().splitlines()[-1])
    kin_csv, grf_csv = _csv(tmp_path / "kinematics.csv"), _csv(tmp_path / "grf.csv")
    mus_csv = _csv(tmp_path / "muscles.csv")
    kin = tables[files[0]]
    np.testing.assert_allclose(kin["time"], kin_csv["time_s"], rtol=1e-9)
    np.testing.assert_allclose(
        kin["cols"]["knee_r"], np.degrees(kin_csv["knee_r_rad"]), rtol=1e-8, atol=1e-9
    )
    np.testing.assert_allclose(kin["cols"]["trunk_ty"], kin_csv["trunk_ty_m"], rtol=1e-8)
    grf = tables[files[1]]["cols"]
    total = np.array(grf["r_ground_force_vy"]) + np.array(grf["l_ground_force_vy"])
    np.testing.assert_allclose(total, grf_csv["fy_N"], rtol=1e-7)
    weight = json.loads((tmp_path / "summary.json").read_text())["body_mass_kg"] * 9.81
    assert total[0] == pytest.approx(weight, rel=1e-3)  # standing: the feet carry the weight
    mus = tables[files[2]]["cols"]
    np.testing.assert_allclose(mus["soleus_r_force_N"], mus_csv["soleus_r_force_N"], rtol=1e-8)
