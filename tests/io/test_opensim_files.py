"""Tests of histmuscle.io.opensim_files: .mot/.sto writing and reading without OpenSim.

(a) Files written here are read by OpenSim 4.6 (``TimeSeriesTable`` and ``Storage``, in a
subprocess; skipped only if opensim is not importable there) with the same labels, row
count, values (1e-9 relative) and header fields; files written by OpenSim are read by
:func:`read_table`; (b) round trips; (c) malformed files give errors naming the line;
(d) writer input checks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from histmuscle.io.opensim_files import (
    OpenSimFileError,
    grf_column_labels,
    read_table,
    write_grf_mot,
    write_mot,
    write_sto,
)
from histmuscle.peers.runner import opensim_available, run_python_json

N = 40
TIME = np.linspace(0.0, 0.39, N) + 1.0 / 3.0  # awkward decimals on purpose
RNG = np.random.default_rng(7)
ANGLES_DEG = {
    "hip_flexion_r": 60.0 * np.sin(7 * TIME),
    "knee_angle_r": -90.0 * TIME**2,
    "ankle_angle_r": RNG.normal(0.0, 10.0, N),
}
STATES = {
    "/forceset/soleus_r/activation": RNG.uniform(0.01, 1.0, N),
    "/forceset/soleus_r/fiber_length": 1e-12 + 0.05 * RNG.uniform(size=N),
    "big": 1e8 * RNG.normal(size=N),
    "tiny": 1e-300 * np.ones(N),
}


def _grf_single() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    force = np.column_stack([10 * np.cos(TIME), 700 + 50 * np.sin(TIME), 1e-3 * TIME])
    cop = np.column_stack([0.1 * TIME, np.zeros(N), 0.08 + 0 * TIME])
    torque = np.column_stack([np.zeros(N), 2.5 * TIME, -np.ones(N)])
    return force, cop, torque


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("osfiles")
    f, p, m = _grf_single()
    out = {
        "mot": write_mot(d / "ik.mot", TIME, ANGLES_DEG, in_degrees=True, name="ik_test"),
        "sto": write_sto(d / "sto.sto", TIME, STATES, metadata={"subject": "jumper01"}),
        "grf": write_grf_mot(d / "grf.mot", TIME, f, p, m),
        "grf2": write_grf_mot(
            d / "grf2.mot",
            TIME,
            np.stack([f, 2 * f]),
            np.stack([p, -p]),
            np.stack([m, 3 * m]),
            prefix=("ground_force", "1_ground_force"),
        ),
    }
    return out


def _expected(key: str) -> dict[str, np.ndarray]:
    if key == "mot":
        return ANGLES_DEG
    if key == "sto":
        return STATES
    f, p, m = _grf_single()
    if key == "grf":
        stacked = np.hstack([f, p, m])
        labels = grf_column_labels()
    else:
        stacked = np.hstack([f, p, 2 * f, -p, m, 3 * m])
        labels = grf_column_labels(["ground_force", "1_ground_force"])
    return {lab: stacked[:, j] for j, lab in enumerate(labels)}


# --------------------------------------------------------------------------------------------
# OpenSim in a subprocess
# --------------------------------------------------------------------------------------------

_READ_SCRIPT = r"""
import json, sys
import opensim as osim
osim.Logger.setLevelString("error")
out = {}
for path in sys.argv[1:]:
    t = osim.TimeSeriesTable(path)
    labels = list(t.getColumnLabels())
    cols = {lab: list(t.getDependentColumn(lab).to_numpy()) for lab in labels}
    meta = {k: t.getTableMetaDataAsString(k) for k in t.getTableMetaDataKeys()}
    s = osim.Storage(path)
    sl = s.getColumnLabels()
    s_labels = [sl.get(i) for i in range(sl.getSize())]
    s_rows = [[s.getStateVector(i).getTime()]
              + [s.getStateVector(i).getData().get(j) for j in range(len(s_labels) - 1)]
              for i in range(s.getSize())]
    out[path] = {"labels": labels, "n": t.getNumRows(), "time": list(t.getIndependentColumn()),
                 "cols": cols, "meta": meta, "s_name": s.getName(), "s_labels": s_labels,
                 "s_deg": s.isInDegrees(), "s_rows": s_rows}
print("JSON" + json.dumps(out))
"""

_WRITE_SCRIPT = r"""
import json, sys
import opensim as osim
osim.Logger.setLevelString("error")
d = sys.argv[1]
t = osim.TimeSeriesTable()
t.setColumnLabels(osim.StdVectorString(["q1", "q2"]))
for i in range(5):
    row = osim.RowVector(2)
    row[0] = 0.1 * i + 1.0 / 3.0
    row[1] = -1e-7 * i
    t.appendRow(0.01 * i, row)
t.addTableMetaDataString("inDegrees", "yes")
osim.STOFileAdapter.write(t, d + "/by_tst.sto")
s = osim.Storage(d + "/by_tst.sto")
s.setName("from_storage")
s.printToFile(d + "/by_storage.mot", "w", "")
print("JSON" + json.dumps({"tst": d + "/by_tst.sto", "storage": d + "/by_storage.mot"}))
"""


def _run_opensim(script: str, *args: str) -> dict:
    if not opensim_available():
        pytest.skip("opensim is not importable in a subprocess")
    return run_python_json(script, *args, timeout_s=300)


@pytest.fixture(scope="module")
def opensim_read(files: dict[str, Path]) -> dict[str, dict]:
    res = _run_opensim(_READ_SCRIPT, *(str(p) for p in files.values()))
    return {key: res[str(path)] for key, path in files.items()}


@pytest.mark.parametrize("key", ["mot", "sto", "grf", "grf2"])
def test_opensim_timeseriestable_reads(key: str, opensim_read: dict[str, dict]) -> None:
    r = opensim_read[key]
    exp = _expected(key)
    assert r["labels"] == list(exp)
    assert r["n"] == N
    np.testing.assert_allclose(r["time"], TIME, rtol=1e-9, atol=0)
    for lab, values in exp.items():
        np.testing.assert_allclose(r["cols"][lab], values, rtol=1e-9, atol=0, err_msg=lab)
    assert r["meta"]["inDegrees"] == ("yes" if key == "mot" else "no")
    assert r["meta"]["nRows"] == str(N) and r["meta"]["nColumns"] == str(len(exp) + 1)
    # The name line becomes metadata "header"; DataType is consumed (not kept as metadata).
    assert r["meta"]["header"] == ("ik_test" if key == "mot" else key)
    assert "DataType" not in r["meta"]
    if key == "sto":
        assert r["meta"]["subject"] == "jumper01"


@pytest.mark.parametrize("key", ["mot", "sto", "grf", "grf2"])
def test_opensim_storage_reads(key: str, opensim_read: dict[str, dict]) -> None:
    r = opensim_read[key]
    exp = _expected(key)
    assert r["s_name"] == ("ik_test" if key == "mot" else key)
    assert r["s_labels"] == ["time", *exp]
    assert r["s_deg"] is (key == "mot")
    rows = np.array(r["s_rows"])
    assert rows.shape == (N, len(exp) + 1)
    np.testing.assert_allclose(rows[:, 0], TIME, rtol=1e-9, atol=0)
    np.testing.assert_allclose(rows[:, 1:], np.column_stack(list(exp.values())), rtol=1e-9, atol=0)


def test_read_files_written_by_opensim(tmp_path: Path) -> None:
    made = _run_opensim(_WRITE_SCRIPT, str(tmp_path))
    q1 = 0.1 * np.arange(5) + 1.0 / 3.0
    for key in ("tst", "storage"):
        header, cols = read_table(made[key])
        assert list(cols) == ["time", "q1", "q2"]
        np.testing.assert_allclose(cols["time"], 0.01 * np.arange(5), rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(cols["q1"], q1, rtol=1e-7)  # Storage prints 8 decimals
        assert header["inDegrees"] is True
    header, _ = read_table(made["tst"])
    assert header["version"] == 3 and header["DataType"] == "double" and header["name"] == ""
    assert "OpenSimVersion" in header
    header, _ = read_table(made["storage"])
    assert (header["name"], header["version"], header["nRows"], header["nColumns"]) == (
        "from_storage",
        1,
        5,
        3,
    )


# --------------------------------------------------------------------------------------------
# Round trips and layout
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["mot", "sto", "grf", "grf2"])
def test_round_trip_exact(key: str, files: dict[str, Path]) -> None:
    header, cols = read_table(files[key])
    exp = _expected(key)
    assert list(cols) == ["time", *exp]
    np.testing.assert_array_equal(cols["time"], TIME)
    for lab, values in exp.items():
        np.testing.assert_array_equal(cols[lab], values)
    assert header["version"] == 1 and header["nRows"] == N
    assert header["nColumns"] == len(exp) + 1
    assert header["inDegrees"] is (key == "mot")
    assert header["name"] == files[key].stem if key != "mot" else header["name"] == "ik_test"


def test_header_text(files: dict[str, Path]) -> None:
    head = files["mot"].read_text().splitlines()[:7]
    assert head == [
        "ik_test",
        "version=1",
        f"nRows={N}",
        "nColumns=4",
        "inDegrees=yes",
        "endheader",
        "time\thip_flexion_r\tknee_angle_r\tankle_angle_r",
    ]
    sto = files["sto"].read_text().splitlines()
    assert sto[5:8] == ["DataType=double", "subject=jumper01", "endheader"]


def test_grf_labels() -> None:
    assert grf_column_labels() == [
        "ground_force_vx",
        "ground_force_vy",
        "ground_force_vz",
        "ground_force_px",
        "ground_force_py",
        "ground_force_pz",
        "ground_torque_x",
        "ground_torque_y",
        "ground_torque_z",
    ]
    two = grf_column_labels(["ground_force", "1_ground_force"])
    assert two[6:12] == [f"1_ground_force_{q}{a}" for q in "vp" for a in "xyz"]
    assert two[-3:] == ["1_ground_torque_x", "1_ground_torque_y", "1_ground_torque_z"]
    assert grf_column_labels("calcn_r", "calcn_r_moment")[-1] == "calcn_r_moment_z"
    assert grf_column_labels("plate")[-1] == "plate_torque_z"


def test_to_radians(files: dict[str, Path]) -> None:
    _, cols = read_table(files["mot"], to_radians=["knee_angle_r"])
    np.testing.assert_allclose(cols["knee_angle_r"], np.deg2rad(ANGLES_DEG["knee_angle_r"]))
    np.testing.assert_array_equal(cols["hip_flexion_r"], ANGLES_DEG["hip_flexion_r"])
    _, cols = read_table(files["sto"], to_radians=["big"])  # inDegrees=no: unchanged
    np.testing.assert_array_equal(cols["big"], STATES["big"])
    with pytest.raises(KeyError, match="nope"):
        read_table(files["mot"], to_radians=["nope"])


def test_opensim3_style_file(tmp_path: Path) -> None:
    """Space-separated, blank lines, free description lines, no nRows/nColumns."""
    path = tmp_path / "old.mot"
    path.write_text(
        "Coordinates\nUnits are S.I. units (second, meters, Newtons, ...)\n"
        "version=1\ninDegrees=no\n\nendheader\n\ntime   q1   q2\n"
        "  0.0   1.5   -2e-3\n\n  0.5   NaN   3\n"
    )
    header, cols = read_table(path)
    assert header["name"] == "Coordinates" and header["inDegrees"] is False
    assert header["description"].startswith("Units are S.I.")
    np.testing.assert_array_equal(cols["time"], [0.0, 0.5])
    assert cols["q2"][0] == -2e-3 and math.isnan(cols["q1"][1])


def test_allow_nan(tmp_path: Path) -> None:
    q = np.array([1.0, np.nan, 3.0])
    with pytest.raises(ValueError, match="non-finite value nan at row 1"):
        write_sto(tmp_path / "nan.sto", [0, 1, 2], {"q": q})
    write_sto(tmp_path / "nan.sto", [0, 1, 2], {"q": q}, allow_nan=True)
    assert "\tNaN" in (tmp_path / "nan.sto").read_text()
    _, cols = read_table(tmp_path / "nan.sto")
    assert math.isnan(cols["q"][1]) and cols["q"][2] == 3.0


# --------------------------------------------------------------------------------------------
# Malformed files
# --------------------------------------------------------------------------------------------

GOOD = "t\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\ntime\ta\tb\n0\t1\t2\n1\t3\t4\n"


def _bad(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.sto"
    path.write_text(text)
    return path


def test_good_fixture_reads(tmp_path: Path) -> None:
    _, cols = read_table(_bad(tmp_path, GOOD))
    np.testing.assert_array_equal(cols["b"], [2.0, 4.0])


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        (GOOD.replace("endheader\n", ""), None, "no 'endheader' line"),
        (GOOD.replace("1\t3\t4", "1\t3"), 9, "2 values, expected 3"),
        (GOOD.replace("1\t3\t4", "1\t3\t4\t5"), 9, "4 values, expected 3"),
        (GOOD.replace("0\t1\t2", "0\tabc\t2"), 8, "non-numeric value 'abc' in column 'a'"),
        (GOOD.replace("nColumns=3", "nColumns=4"), 7, "3 column labels.*nColumns=4"),
        (GOOD.replace("nRows=2", "nRows=5"), 3, "nRows=5 but the file has 2 data rows"),
        (GOOD.replace("inDegrees=no", "inDegrees=maybe"), 5, "expected yes or no"),
        (GOOD.replace("nRows=2", "nRows=two"), 3, "expected an integer"),
        (GOOD.replace("time\ta\tb", "time\ta\ta"), 7, "duplicate column labels"),
        (GOOD.replace("inDegrees=no", "DataType=Vec3"), 5, "only double"),
        (GOOD.split("endheader")[0] + "endheader\n\n", 6, "no column labels line"),
    ],
)
def test_malformed_files_name_the_line(
    tmp_path: Path, text: str, line: int | None, match: str
) -> None:
    path = _bad(tmp_path, text)
    with pytest.raises(OpenSimFileError, match=match) as info:
        read_table(path)
    assert info.value.line == line
    assert str(path) in str(info.value)
    if line is not None:
        assert f"line {line}:" in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="absent.mot"):
        read_table(tmp_path / "absent.mot")


# --------------------------------------------------------------------------------------------
# Writer input checks
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(path="x.txt"), "use .mot or .sto"),
        (dict(time_s=[0.0, 0.0]), "strictly increasing"),
        (dict(time_s=[]), "non-empty 1-D"),
        (dict(columns={"a b": [1.0, 2.0]}), "without whitespace"),
        (dict(columns={"time": [1.0, 2.0]}), "'time' is written from time_s"),
        (dict(columns={"a": [1.0, 2.0, 3.0]}), r"shape \(3,\), expected \(2,\)"),
        (dict(columns={}), "non-empty mapping"),
        (dict(name="a=b"), "without '='"),
        (dict(columns={"a": [1.0, np.inf]}), "non-finite value inf at row 1"),
    ],
)
def test_write_mot_rejects(tmp_path: Path, kwargs: dict, match: str) -> None:
    args = dict(path="ok.mot", time_s=[0.0, 0.1], columns={"a": [1.0, 2.0]}, name=None)
    args.update(kwargs)
    args["path"] = tmp_path / args["path"]
    with pytest.raises(ValueError, match=match):
        write_mot(args["path"], args["time_s"], args["columns"], False, args["name"])


def test_write_sto_and_grf_reject(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="written by write_sto itself"):
        write_sto(tmp_path / "a.sto", [0.0], {"a": [1.0]}, metadata={"nRows": "3"})
    with pytest.raises(ValueError, match="key must be one word"):
        write_sto(tmp_path / "a.sto", [0.0], {"a": [1.0]}, metadata={"a=b": "3"})
    f, p, m = _grf_single()
    with pytest.raises(ValueError, match=r"cop_m: shape \(40, 2\)"):
        write_grf_mot(tmp_path / "g.mot", TIME, f, p[:, :2], m)
    with pytest.raises(ValueError, match="rows"):
        write_grf_mot(tmp_path / "g.mot", TIME[:-1], f, p, m)
    with pytest.raises(ValueError, match="k=1 prefixes"):
        write_grf_mot(
            tmp_path / "g.mot", TIME, np.stack([f, f]), np.stack([p, p]), np.stack([m, m])
        )
    with pytest.raises(ValueError, match="duplicate"):
        write_grf_mot(
            tmp_path / "g.mot",
            TIME,
            np.stack([f, f]),
            np.stack([p, p]),
            np.stack([m, m]),
            prefix=("a_force", "a_force"),
        )
