"""Tests of histmuscle.model.moment_arm_curves and histmuscle.peers (OpenSim's moment arms,
the moment-arm files).

(a) the curves equal central finite differences of ``mtu_lengths`` along the sweep;
(b) anatomical signs (r = -dL/dq; knee flexion negative, so a knee extensor has r > 0);
(c) agreement with OpenSim's gait2392 (opensim in a subprocess; skipped if unavailable);
(d) clear errors for missing / wrong model files and a missing opensim; file outputs.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from histmuscle.model.body import load_body
from histmuscle.model.moment_arm_curves import (
    MEAN,
    curves_by_key,
    moment_arm_curves,
    rms_differences,
)
from histmuscle.model.paths import MusclePaths, load_muscle_table, mtu_lengths
from histmuscle.peers import opensim_moment_arms as osma
from histmuscle.peers.moment_arm_report import (
    CSV_COLUMNS,
    moment_arms_to_dir,
    read_moment_arm_csv,
    write_moment_arm_csv,
)
from histmuscle.peers.opensim_moment_arms import (
    OpenSimUnavailableError,
    length_scale_from_table_file,
    opensim_coordinate_name,
    opensim_curves,
    opensim_moment_arms,
    opensim_muscle_name,
)
from histmuscle.resources import ROOT

OSIM = ROOT.parent / "shared" / "opensim-models" / "gait2392_thelen2003muscle.osim"


@pytest.fixture(scope="module")
def setup():
    body = load_body()
    table = load_muscle_table()
    paths = MusclePaths(body, table)
    rows = moment_arm_curves(body, paths, n_points=41)
    return body, table, paths, rows


def _curve(rows, group, mtu, coord, source="histmuscle"):
    return curves_by_key(rows)[(source, group, mtu, coord)]


# ------------------------------------------------------------------ (a) consistency -------
def test_curves_match_finite_differences_of_lengths(setup):
    """r = -dL/dq by central differences (h = 1e-6 rad) of the lengths, at every sweep point
    of every curve; the group mean is the mean of its members."""
    body, table, paths, rows = setup
    data = body.new_data()
    curves = curves_by_key(rows)
    h = 1e-6
    worst = 0.0
    for (_, g, mtu, coord), (angles, r) in curves.items():
        if mtu == MEAN:
            members = [curves[k][1] for k in curves if k[1] == g and k[3] == coord and k[2] != MEAN]
            np.testing.assert_allclose(r, np.mean(members, axis=0), atol=1e-15)
            continue
        i, iv = table.index(mtu), body.coordinate_index(coord)
        for a, rk in zip(angles[::5], r[::5]):
            qp, qm = body.neutral(), body.neutral()
            qp[iv], qm[iv] = a + h, a - h
            fd = -(mtu_lengths(paths, data, qp)[i] - mtu_lengths(paths, data, qm)[i]) / (2 * h)
            worst = max(worst, abs(fd - rk))
    assert worst < 2e-8, worst  # m; FD truncation + round-off ~1e-9


def test_sweep_layout_and_crossing(setup):
    """Sweeps span the URDF limits; groups appear exactly for the joints they cross."""
    body, table, _, rows = setup
    knee = body.coordinate_index("knee_r")
    a, _ = _curve(rows, "VAS", "vas_lat_r", "knee_r")
    assert a.size == 41
    assert a[0] == pytest.approx(body.model.lowerPositionLimit[knee])
    assert a[-1] == pytest.approx(body.model.upperPositionLimit[knee])
    pairs = {(r.group, r.coordinate) for r in rows}
    for p in [
        ("VAS", "knee_r"),
        ("RF", "hip_r"),
        ("RF", "knee_r"),
        ("HAM", "hip_r"),
        ("HAM", "knee_r"),
        ("GAS", "knee_r"),
        ("GAS", "ankle_r"),
        ("SOL", "ankle_r"),
        ("TA", "ankle_r"),
        ("GMAX", "hip_r"),
        ("FLXDG", "toe_r"),
    ]:
        assert p in pairs, p
    for p in [
        ("VAS", "hip_r"),
        ("VAS", "ankle_r"),
        ("SOL", "knee_r"),
        ("GMAX", "knee_r"),
        ("TA", "knee_r"),
        ("IL", "knee_r"),
    ]:
        assert p not in pairs, p
    assert all(r.coordinate.endswith("_r") and r.source == "histmuscle" for r in rows)
    sub = moment_arm_curves(
        body, MusclePaths(body, table), n_points=5, ranges={"knee": (-1, 0)}, joints=("knee",)
    )
    assert {r.coordinate for r in sub} == {"knee_r"}
    assert min(r.angle_rad for r in sub) == -1.0 and max(r.angle_rad for r in sub) == 0.0


# ------------------------------------------------------------------ (b) signs -------------
def _fraction(r: np.ndarray, sign: float) -> float:
    return float(np.mean(sign * r > 0))


def test_anatomical_signs(setup):
    """r = -dL/dq > 0 drives the coordinate positive: knee flexion is negative, so knee
    extensors have r_knee > 0 (shortening as the knee extends towards 0); ankle dorsiflexion
    is positive, so plantarflexors have r_ankle < 0; hip extensors r_hip < 0.

    Strict in a physiological range, and over >= 70 % of the URDF range: the hip sweep goes
    to 120 deg of hyperextension, beyond about 60 deg of which GMAX and RF change sign (as in
    gait2392); SOL/GAS/TA change sign beyond about 70 deg of dorsiflexion."""
    body, _, _, rows = setup
    cases = [  # group, coordinate, sign, physiological range (deg)
        ("VAS", "knee_r", +1, (-100, 10)),
        ("SOL", "ankle_r", -1, (-50, 40)),
        ("TA", "ankle_r", +1, (-50, 40)),
        ("GMAX", "hip_r", -1, (-20, 110)),
        ("GAS", "ankle_r", -1, (-50, 40)),
        ("HAM", "knee_r", -1, (-110, 10)),  # knee flexors
        ("RF", "hip_r", +1, (-30, 100)),  # hip flexor
    ]
    for g, coord, sign, (lo, hi) in cases:
        for (_src, gg, mtu, cc), (a, r) in curves_by_key(rows).items():
            if gg != g or cc != coord or mtu == "add_mag_r":
                continue  # adductor magnus: hip flexor beyond 40 deg extension (gait2392 too)
            assert _fraction(r, sign) >= 0.7, (g, mtu, coord, _fraction(r, sign))
            inside = (np.degrees(a) >= lo) & (np.degrees(a) <= hi)
            assert np.all(sign * r[inside] > 0), (g, mtu, coord)
    # a quick direct check of the meaning: extending the knee shortens the vasti
    data = body.new_data()
    table, paths = setup[1], setup[2]
    q = body.neutral()
    q[body.coordinate_index("knee_r")] = -1.0
    l_flexed = mtu_lengths(paths, data, q)[table.index("vas_lat_r")]
    q[body.coordinate_index("knee_r")] = -0.5
    assert mtu_lengths(paths, data, q)[table.index("vas_lat_r")] < l_flexed


# ------------------------------------------------------------------ mapping ---------------
def test_name_mapping_from_table():
    """Lumped MTUs map onto the gait2392 muscle whose path they use (from the CSV)."""
    table = load_muscle_table()
    src = dict(zip(table.names, table.sources))
    assert opensim_muscle_name("glut_max_r", src["glut_max_r"]) == "glut_max2_r"
    assert opensim_muscle_name("med_ham_l", src["med_ham_l"]) == "semimem_l"
    assert opensim_muscle_name("vas_lat_r", src["vas_lat_r"]) == "vas_lat_r"
    assert opensim_muscle_name("add_mag_r") == "add_mag3_r"  # fallback dict
    assert opensim_muscle_name("soleus_r") == "soleus_r"
    assert opensim_coordinate_name("knee_r") == "knee_angle_r"
    assert opensim_coordinate_name("toe_l") == "mtp_angle_l"
    assert opensim_coordinate_name("midfoot_r") is None
    assert length_scale_from_table_file() == pytest.approx(0.9)


# ------------------------------------------------------------------ (c) OpenSim -----------
@pytest.fixture(scope="module")
def with_opensim(setup):
    if not OSIM.is_file():
        pytest.skip(f"{OSIM} not available")
    rows = setup[3]
    try:
        osim_rows = opensim_curves(rows, OSIM)
    except OpenSimUnavailableError as exc:
        pytest.skip(str(exc))
    return rows + osim_rows, {
        (r.group, r.mtu, r.coordinate): r for r in rms_differences(rows + osim_rows)
    }


# RMS (m) over the URDF range, measured (n = 41): hip GMAX 4e-17 (identical paths, exact
# scaling), RF/HAM hip 0.09/0.13 mm; knee VAS mean 7.0 mm (vas_lat 8.1), RF 6.6, HAM mean 3.1
# (med_ham 6.9), GAS mean 5.6 (med_gas 6.3); ankle SOL mean 0.7 (soleus 1.4), GAS mean 1.5,
# TA mean 2.0 (tib_ant 3.9). Knee differences come from deep flexion, where gait2392's
# conditional condyle points (dropped for the quadriceps, always on for GAS/HAM) and its
# translating knee differ from the jumper's fixed centre; ankle ones from gait2392's oblique
# talocrural axis (the jumper's is +z).
BOUNDS_M = {
    ("GMAX", "hip_r"): 1e-9,
    ("HAM", "hip_r"): 5e-4,
    ("RF", "hip_r"): 5e-4,
    ("VAS", "knee_r"): 1e-2,
    ("RF", "knee_r"): 1e-2,
    ("HAM", "knee_r"): 1e-2,
    ("GAS", "knee_r"): 1e-2,
    ("SOL", "ankle_r"): 3e-3,
    ("GAS", "ankle_r"): 3e-3,
    ("TA", "ankle_r"): 5e-3,
}


@pytest.mark.parametrize("key", list(BOUNDS_M), ids=lambda k: f"{k[0]}-{k[1]}")
def test_rms_vs_opensim(with_opensim, key):
    """Every MTU and the group mean of the group below its bound over the joint's range."""
    _, rms = with_opensim
    g, coord = key
    found = [v for (gg, _, cc), v in rms.items() if gg == g and cc == coord]
    assert any(v.mtu == MEAN for v in found) and len(found) >= 2
    for v in found:
        assert v.n_points == 41
        assert v.rms_diff_m < BOUNDS_M[key], (v.mtu, coord, v.rms_diff_m)


def test_opensim_close_in_mid_range(with_opensim):
    """Away from deep knee flexion (knee >= -65 deg, where the conditional via points of
    gait2392 and the jumper agree) the knee curves agree within 5 mm at every angle; the
    soleus within 2.5 mm over the whole +-90 deg ankle sweep."""
    rows, _ = with_opensim
    for g, mtu in [("VAS", MEAN), ("RF", "rect_fem_r"), ("HAM", MEAN), ("GAS", MEAN)]:
        a, h = _curve(rows, g, mtu, "knee_r")
        _, o = _curve(rows, g, mtu, "knee_r", "opensim")
        keep = np.degrees(a) >= -65
        assert np.max(np.abs(h - o)[keep]) < 5e-3, (g, np.max(np.abs(h - o)[keep]))
    a, h = _curve(rows, "SOL", "soleus_r", "ankle_r")
    _, o = _curve(rows, "SOL", "soleus_r", "ankle_r", "opensim")
    assert np.max(np.abs(h - o)) < 2.5e-3


def test_opensim_raw_values_and_tuples():
    """Plain (muscle, coordinate, angles) requests; length_scale = 1 gives OpenSim's own."""
    if not OSIM.is_file():
        pytest.skip(f"{OSIM} not available")
    try:
        raw = opensim_moment_arms(OSIM, [("glut_max2_r", "hip_flexion_r", [0.0, 0.5])])
        half = opensim_moment_arms(
            OSIM, [("glut_max2_r", "hip_flexion_r", [0.0, 0.5])], length_scale=0.5
        )
    except OpenSimUnavailableError as exc:
        pytest.skip(str(exc))
    assert [r.source for r in raw] == ["opensim", "opensim"]
    assert raw[0].mtu == "glut_max2_r" and raw[0].coordinate == "hip_flexion_r"
    assert raw[0].moment_arm_m < 0  # hip extensor
    assert half[1].moment_arm_m == pytest.approx(0.5 * raw[1].moment_arm_m)
    with pytest.raises(KeyError, match="no_such_muscle"):
        opensim_moment_arms(OSIM, [("no_such_muscle", "hip_flexion_r", [0.0])])


# ------------------------------------------------------------------ (d) errors, files -----
def test_missing_or_bad_osim_file(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="not found"):
        opensim_moment_arms(tmp_path / "absent.osim", [("soleus_r", "ankle_angle_r", [0.0])])
    txt = tmp_path / "model.txt"
    txt.write_text("<OpenSimDocument/>")
    with pytest.raises(ValueError, match=r"\.osim"):
        opensim_moment_arms(txt, [("soleus_r", "ankle_angle_r", [0.0])])
    fake = tmp_path / "fake.osim"
    fake.write_text("not xml at all")
    with pytest.raises(ValueError, match="OpenSimDocument"):
        opensim_moment_arms(fake, [])
    out = tmp_path / "out"
    with pytest.raises(FileNotFoundError):
        moment_arms_to_dir(out, tmp_path / "absent.osim")
    assert not out.exists()  # nothing written before the check


def test_opensim_not_importable(monkeypatch, tmp_path: Path):
    """The import failure inside the subprocess becomes OpenSimUnavailableError."""
    fake = tmp_path / "m.osim"
    fake.write_text('<?xml version="1.0"?>\n<OpenSimDocument Version="40000"/>')
    monkeypatch.setattr(
        osma,
        "_SCRIPT",
        osma._SCRIPT.replace("import opensim as osim", "import opensim_missing_module_xyz as osim"),
    )
    with pytest.raises(OpenSimUnavailableError, match="not importable"):
        opensim_moment_arms(fake, [("soleus_r", "ankle_angle_r", [0.0])])


def test_csv_round_trip_and_outputs(setup, tmp_path: Path):
    rows = setup[3]
    p = write_moment_arm_csv(rows, tmp_path / "ma.csv")
    with p.open() as fh:
        assert tuple(next(csv.reader(fh))) == CSV_COLUMNS
    back = read_moment_arm_csv(p)
    assert len(back) == len(rows)
    np.testing.assert_allclose(
        [r.moment_arm_m for r in back], [r.moment_arm_m for r in rows], rtol=1e-9, atol=1e-15
    )
    summary = moment_arms_to_dir(tmp_path / "out")
    files = sorted(x.name for x in (tmp_path / "out").iterdir())
    assert files == ["moment_arms.csv", "moment_arms.png"]
    assert summary["n_rows"] == len(rows) and "rms_mean_m" not in summary
    assert (tmp_path / "out" / "moment_arms.png").stat().st_size > 10_000


def test_to_dir_with_opensim(tmp_path: Path):
    if not OSIM.is_file():
        pytest.skip(f"{OSIM} not available")
    try:
        summary = moment_arms_to_dir(tmp_path, OSIM, n_points=9)
    except OpenSimUnavailableError as exc:
        pytest.skip(str(exc))
    assert (tmp_path / "moment_arms_rms.csv").is_file()
    sources = {r.source for r in read_moment_arm_csv(tmp_path / "moment_arms.csv")}
    assert sources == {"histmuscle", "opensim"}
    assert summary["rms_mean_m"]["GMAX/hip_r"] < 1e-9
    assert "TA/midfoot_r" not in summary["rms_mean_m"]  # no gait2392 counterpart
