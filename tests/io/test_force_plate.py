"""Force-plate analysis against the simulator's own centre of mass (impulse-momentum), the
flight of a ballistic COM, and bad force records."""

from __future__ import annotations

import numpy as np
import pytest

from histmuscle.io.force_plate import (
    ForcePlateError,
    G,
    GrfTarget,
    body_weight_N,
    com_motion,
    embedded_human_target,
    read_vertical_force,
)
from histmuscle.simulate.jumper import simulate_jump


@pytest.fixture(scope="module")
def jump():
    """The default hill jump through take-off and its apex."""
    traj = simulate_jump("hill", None, 1.0)
    assert traj.takeoff_time_s is not None and traj.apex_time_s is not None
    return traj


def _record(traj, quiet_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The run's vertical GRF as a force plate would record it: ``quiet_s`` of standing at
    the run's starting load before it, 2 ms samples."""
    t0 = np.arange(0.0, quiet_s, 0.002)
    f = traj.grf_N[:, 1]
    return np.concatenate([t0, quiet_s + traj.time_s]), np.concatenate([np.full(t0.size, f[0]), f])


def test_com_from_the_grf_is_the_simulated_com(jump):
    """Impulse-momentum: (F - W)/m integrated twice from rest gives the simulator's COM to
    within 1 mm over the whole stance, and its velocity to 1 cm/s."""
    weight = jump.body_mass_kg * G
    stance = jump.time_s <= jump.takeoff_time_s
    t = jump.time_s[stance]
    vel, height = com_motion(t, jump.grf_N[stance, 1] / weight)
    com = jump.com_m[stance, 1] - jump.com_m[0, 1]
    assert np.max(np.abs(height - com)) < 1e-3
    assert np.max(np.abs(vel - jump.com_velocity_m_per_s[stance, 1])) < 0.01
    assert np.ptp(com) > 0.1  # a real countermovement, not a trivial check


def test_flight_height_is_the_ballistic_rise_after_take_off(jump):
    """jump_height_m (v_takeoff^2 / 2g) equals the COM's rise from take-off to the apex of
    the simulated flight, where only gravity acts on the COM."""
    s = jump.summary()
    k_to = np.searchsorted(jump.time_s, jump.takeoff_time_s)
    k_apex = np.argmin(np.abs(jump.time_s - jump.apex_time_s))
    rise = jump.com_m[k_apex, 1] - np.interp(jump.takeoff_time_s, jump.time_s, jump.com_m[:, 1])
    assert s["jump_height_method"] == "takeoff_velocity"
    assert s["jump_height_m"] == pytest.approx(rise, abs=1e-3)
    assert s["jump_height_m"] > 0.05
    # the apex rise above standing also counts the push-off extension
    assert s["com_apex_rise_m"] > s["jump_height_m"] + 0.03
    assert 0 < k_to < k_apex


def test_a_run_without_take_off_has_zero_jump_height(jump):
    short = simulate_jump("hill", None, 0.2)
    s = short.summary()
    assert s["takeoff_time_s"] is None
    assert s["jump_height_m"] == 0.0 and s["jump_height_method"] == "no_takeoff"
    assert s["com_apex_rise_m"] is None


def test_a_target_from_a_recorded_run_gives_the_run_back(jump, tmp_path):
    """The run written as a force record (CSV, and OpenSim .mot): the target's body mass,
    take-off velocity and COM are the simulator's."""
    t, f = _record(jump)
    path = tmp_path / "run.csv"
    np.savetxt(path, np.column_stack([t, f]), delimiter=",", header="time_s,fz_N", comments="")
    target = GrfTarget.from_force_record(path)
    assert target.body_mass_kg == pytest.approx(jump.body_mass_kg, rel=1e-3)
    assert target.takeoff_velocity_m_per_s == pytest.approx(jump.takeoff_velocity(), abs=0.02)
    assert target.flight_height_m == pytest.approx(jump.summary()["jump_height_m"], rel=0.03)
    assert target.com_lowering_m == pytest.approx(jump.summary()["com_lowering_m"], abs=2e-3)
    # the same through the embedded format and its writer
    target.to_csv(tmp_path / "target.csv", n_points=200, citation="test")
    again = GrfTarget.from_csv(tmp_path / "target.csv")
    assert again.time_s.size == 200
    assert again.takeoff_velocity_m_per_s == pytest.approx(
        target.takeoff_velocity_m_per_s, abs=0.01
    )


def test_scaled_target_has_k_times_the_com_motion():
    target = embedded_human_target()
    k = 0.7
    scaled = target.scaled(k)
    vel, height = com_motion(scaled.time_s, scaled.grf_bw)  # from this file's own samples
    on = np.searchsorted(scaled.time_s, 0.0)
    assert np.max(np.abs((height - height[on]) - scaled.com_height_m)) < 5e-3
    assert scaled.takeoff_velocity_m_per_s == pytest.approx(k * target.takeoff_velocity_m_per_s)
    assert scaled.flight_height_m == pytest.approx(k * k * target.flight_height_m)
    assert scaled.grf_bw.min() == pytest.approx(1 + k * (target.grf_bw.min() - 1))
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="scale"):
            target.scaled(bad)


def test_the_embedded_human_target_is_the_measured_jump():
    """The README of the measured data gives 0.321 m and 2.51 m/s (jumpmetrics)."""
    target = embedded_human_target()
    assert target.takeoff_velocity_m_per_s == pytest.approx(2.51, abs=0.02)
    assert target.flight_height_m == pytest.approx(0.321, abs=0.005)
    assert target.time_s.size <= 200
    assert target.grf_bw.max() == pytest.approx(2.67, abs=0.03)


def _write(path, text: str):
    path.write_text(text)
    return path


def _good_rows(n: int = 400) -> list[str]:
    return [f"{i / 1000:.3f},{700.0:.1f}" for i in range(n)]


@pytest.mark.parametrize(
    "content, message",
    [
        ("time_s,foo\n" + "\n".join(_good_rows()), "no vertical force column"),
        ("a,fz_N\n" + "\n".join(_good_rows()), "no time column"),
        ("", "empty file"),
        ("time_s,fz_N\n0,700\n0.001,700\n", "2 samples"),
        ("time_s,fz_N\n" + "\n".join(_good_rows() + ["0.1,700"]), "does not increase"),
        ("time_s,fz_N\n" + "\n".join(_good_rows()[:5] + ["0.005,nan"] + _good_rows()[6:]), "NaN"),
        ("time_s,fz_N\n" + "\n".join(_good_rows()[:5] + ["0.005,abc"]), "not a number"),
    ],
)
def test_bad_force_records_are_refused_with_the_file_and_problem(tmp_path, content, message):
    path = _write(tmp_path / "bad.csv", content)
    with pytest.raises(ForcePlateError, match=message) as err:
        read_vertical_force(path)
    assert "bad.csv" in str(err.value)


def test_body_weight_needs_quiet_standing(tmp_path):
    t = np.arange(0.0, 1.0, 0.001)
    with pytest.raises(ForcePlateError, match="body weight cannot be estimated"):
        body_weight_N(t, 700.0 + 100.0 * np.sin(20 * t), "moving.csv")
    with pytest.raises(ForcePlateError, match="body weight cannot be estimated"):
        body_weight_N(t, np.zeros_like(t), "empty_plate.csv")
    assert body_weight_N(t, np.full_like(t, 700.0)) == pytest.approx(700.0)
    # a record that stands still and never jumps
    path = tmp_path / "standing.csv"
    np.savetxt(
        path,
        np.column_stack([t, np.full_like(t, 700.0)]),
        delimiter=",",
        header="time_s,fz_N",
        comments="",
    )
    with pytest.raises(ForcePlateError, match="no take-off"):
        GrfTarget.from_force_record(path)
    with pytest.raises(FileNotFoundError, match="not found"):
        read_vertical_force(tmp_path / "missing.csv")


def test_an_opensim_grf_file_is_read_as_the_sum_of_its_plates(jump, tmp_path):
    from histmuscle.io.opensim_files import write_grf_mot

    jump.write_opensim(tmp_path)
    t, f = read_vertical_force(tmp_path / "grf.mot")
    np.testing.assert_allclose(f, jump.grf_N[:, 1], rtol=1e-6, atol=1e-3)
    empty = tmp_path / "no_vy.mot"
    n = 20
    write_grf_mot(
        empty,
        np.arange(n) * 0.01,
        np.zeros((1, n, 3)),
        np.zeros((1, n, 3)),
        np.zeros((1, n, 3)),
        ("plate",),
        name="grf",
    )
    text = empty.read_text().replace("force_vy", "force_qq")
    empty.write_text(text)
    with pytest.raises(ForcePlateError, match="force_vy"):
        read_vertical_force(empty)
