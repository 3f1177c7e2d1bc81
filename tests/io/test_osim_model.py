"""The ``.osim`` writer: a small model written and read back; bad records refused before
anything is written."""

from __future__ import annotations

import dataclasses

import pytest

from histmuscle.io.osim import OsimBody, OsimCoordinate, read_osim_model, read_osim_muscles
from histmuscle.io.osim_model import (
    OsimJointSpec,
    OsimMuscleSpec,
    OsimPointSpec,
    write_osim_model,
)

BODIES = [
    OsimBody("pelvis", 10.0, (0.0, 0.1, 0.0), (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)),
    OsimBody("femur", 5.0, (0.0, -0.2, 0.0), (0.1, 0.01, 0.1, 0.0, 0.0, 0.0)),
]
JOINTS = [
    OsimJointSpec(
        "root",
        "planar",
        "ground",
        "pelvis",
        (
            OsimCoordinate("rz", (-3.0, 3.0)),
            OsimCoordinate("tx", (-5.0, 5.0)),
            OsimCoordinate("ty", (-5.0, 5.0)),
        ),
    ),
    OsimJointSpec(
        "hip",
        "pin",
        "pelvis",
        "femur",
        (OsimCoordinate("hip", (-2.0, 2.0)),),
        (0.0, -0.1, 0.08),
    ),
]
MUSCLE = OsimMuscleSpec(
    "m",
    1000.0,
    0.1,
    0.2,
    0.1,
    10.0,
    0.011,
    0.068,
    0.049,
    0.6,
    (
        OsimPointSpec("pelvis", (0.0, 0.0, 0.05)),
        OsimPointSpec(
            "femur", (0.02, -0.3, 0.0), "hip", (-1.0, 0.0, 1.0), (0.0, 0.01, 0.02), (-0.3,) * 3
        ),
    ),
    "G",
)


def test_round_trip_through_the_reader(tmp_path):
    path = write_osim_model(tmp_path / "m.osim", BODIES, JOINTS, [MUSCLE], name="tiny")
    table = read_osim_muscles(path)
    assert table.model_name == "tiny" and table.names == ("m",)
    m = table["m"]
    assert (m.max_isometric_force, m.optimal_fiber_length, m.tendon_slack_length) == (
        1000.0,
        0.1,
        0.2,
    )
    assert [(p.body, p.location) for p in m.path_points] == [("pelvis", (0.0, 0.0, 0.05))]
    assert [u.kind for u in m.unsupported] == ["MovingPathPoint"]
    model = read_osim_model(path)  # the reader gives back the records the writer took
    assert list(model.bodies.values()) == BODIES
    assert [model.joints[j.name].coordinates for j in JOINTS] == [j.coordinates for j in JOINTS]


def _muscle_with(**changes):
    return dataclasses.replace(MUSCLE, **changes)


@pytest.mark.parametrize(
    "bodies, joints, muscles, match",
    [
        (BODIES, [JOINTS[0]], [], "not connected to ground"),
        (BODIES, [JOINTS[0], dataclasses.replace(JOINTS[1], parent="tibia")], [], "unknown parent"),
        (
            BODIES,
            [JOINTS[0], dataclasses.replace(JOINTS[1], coordinates=(JOINTS[0].coordinates[0],))],
            [],
            "used twice",
        ),
        (BODIES, [dataclasses.replace(JOINTS[0], kind="ball"), JOINTS[1]], [], "kind"),
        (BODIES, JOINTS, [_muscle_with(fmax_N=0.0)], "fmax_N must be positive"),
        (BODIES, JOINTS, [_muscle_with(points=MUSCLE.points[:1])], "at least 2 path points"),
        (
            BODIES,
            JOINTS,
            [
                _muscle_with(
                    points=(
                        MUSCLE.points[0],
                        dataclasses.replace(MUSCLE.points[1], coordinate="knee"),
                    )
                )
            ],
            "unknown coordinate",
        ),
        (
            BODIES,
            JOINTS,
            [_muscle_with(points=(MUSCLE.points[0], OsimPointSpec("tibia", (0.0, 0.0, 0.0))))],
            "unknown body",
        ),
    ],
)
def test_bad_records_write_nothing(tmp_path, bodies, joints, muscles, match):
    path = tmp_path / "bad.osim"
    with pytest.raises(ValueError, match=match):
        write_osim_model(path, bodies, joints, muscles)
    assert not path.exists()


def test_extension_and_muscle_class_are_checked(tmp_path):
    with pytest.raises(ValueError, match="extension .osim"):
        write_osim_model(tmp_path / "m.xml", BODIES, JOINTS)
    with pytest.raises(ValueError, match="muscle class"):
        write_osim_model(tmp_path / "m.osim", BODIES, JOINTS, [MUSCLE], muscle_class="Hill")
    assert list(tmp_path.iterdir()) == []
