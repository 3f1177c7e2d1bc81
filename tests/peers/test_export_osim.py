"""The exported jumper ``.osim`` in OpenSim 4.6: it loads, a run's ``kinematics.mot`` plays
through it, and OpenSim's COM, mass and path lengths are the simulator's."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.cli import main
from histmuscle.io.opensim_files import read_table, write_mot
from histmuscle.io.run_dir import read_columns
from histmuscle.model.body import center_of_mass, load_body
from histmuscle.model.paths import MusclePaths, load_muscle_table, mtu_lengths
from histmuscle.peers.opensim_playback import opensim_available, play_motion
from histmuscle.simulate.jumper import simulate_to_dir

pytestmark = pytest.mark.skipif(not opensim_available(), reason="opensim not importable")

LINEAR = ("trunk_tx", "trunk_ty")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short hill run and the model written by ``histmuscle export-osim``."""
    root = tmp_path_factory.mktemp("export_osim")
    simulate_to_dir("hill", None, 0.2, str(root / "run"))
    assert main(["export-osim", "--out", str(root / "jumper.osim")]) == 0
    return root


@pytest.fixture(scope="module")
def jumper():
    body = load_body()
    table = load_muscle_table()
    return body, table, MusclePaths(body, table)


def _our_lengths(jumper, q: np.ndarray) -> np.ndarray:
    body, _, paths = jumper
    data = body.new_data()
    return np.array([mtu_lengths(paths, data, qk) for qk in q])


def _opensim_lengths(result: dict, names) -> np.ndarray:
    order = [result["muscle_names"].index(n) for n in names]
    return result["mtu_lengths_m"][:, order]


def test_a_runs_kinematics_mot_plays_through_the_model(run, jumper):
    body, table, _ = jumper
    mot = run / "run" / "kinematics.mot"
    assert mot.is_file()
    result = play_motion(run / "jumper.osim", mot)

    assert result["unknown_columns"] == []
    assert result["in_degrees"]
    assert sorted(result["columns"]) == sorted(result["coordinates"])
    assert sorted(result["coordinates"]) == sorted(body.coordinate_names)
    assert result["n_bodies"] == body.model.njoints - 1
    assert result["total_mass_kg"] == pytest.approx(body.total_mass(), rel=1e-12)
    assert sorted(result["muscle_names"]) == sorted(table.names)

    kin = read_columns(run / "run" / "kinematics.csv")
    assert result["time_s"] == pytest.approx(kin["time_s"], abs=1e-12)
    com = result["com_m"]
    assert np.max(np.abs(com[:, 0] - kin["com_x_m"])) < 1e-6
    assert np.max(np.abs(com[:, 1] - kin["com_y_m"])) < 1e-6
    assert np.ptp(kin["com_y_m"]) > 5e-3  # the COM really moves in this run

    q = np.stack(
        [kin[f"{n}_m" if n in LINEAR else f"{n}_rad"] for n in body.coordinate_names], axis=1
    )
    err = _opensim_lengths(result, table.names) - _our_lengths(jumper, q)
    assert np.max(np.abs(err)) < 1e-7


@pytest.mark.parametrize("muscle_class", ["Thelen2003Muscle", "DeGrooteFregly2016Muscle"])
def test_joint_sweep_matches_com_and_moving_point_paths(tmp_path, jumper, muscle_class):
    """Every joint over its range (the knee drives the quadriceps' moving points)."""
    body, table, _ = jumper
    model_path = tmp_path / "jumper.osim"
    assert main(["export-osim", "--out", str(model_path), "--muscle-class", muscle_class]) == 0
    n = 41
    s = np.linspace(0.0, 1.0, n)
    q = np.zeros((n, body.nq))
    q[:, 0] = 0.3 * s
    q[:, 1] = 0.9 + 0.1 * s
    q[:, 2] = -0.4 + 0.8 * s
    for name in body.coordinate_names[3:]:
        i = body.coordinate_index(name)
        lo, hi = body.model.lowerPositionLimit[i], body.model.upperPositionLimit[i]
        q[:, i] = lo + (hi - lo) * (s if name.endswith("_r") else s[::-1])
    columns = {
        name: q[:, i] if name in LINEAR else np.degrees(q[:, i])
        for i, name in enumerate(body.coordinate_names)
    }
    mot = write_mot(tmp_path / "sweep.mot", s, columns, True, "sweep")
    assert read_table(mot)[0]["inDegrees"]
    result = play_motion(model_path, mot)

    assert result["unknown_columns"] == []
    data = body.new_data()
    com = np.array([center_of_mass(body, data, qk)[0] for qk in q])
    assert np.max(np.abs(result["com_m"] - com)) < 1e-9
    err = _opensim_lengths(result, table.names) - _our_lengths(jumper, q)
    assert np.max(np.abs(err)) < 1e-9
    vas = table.index("vas_med_r")
    assert np.ptp(result["mtu_lengths_m"][:, result["muscle_names"].index("vas_med_r")]) > 0.02
    assert any(p.coordinate == "knee_r" for p in table.paths[vas])
