"""Tests of histmuscle.io.osim: reading .osim models without OpenSim.

(a) Small models written here (OpenSim 4 and 3 layouts) parse back to exactly what was
written, with conditional/moving points reported, defaults and ``<defaults>`` honoured;
(b) clear errors for missing / malformed / incomplete files; (c) bodies, joints (offset
frames, coordinates, spline transforms), conditional and moving points of a small model, and
errors naming the element; (d) McGowan groups; (e) gait2392 (if ``../shared/opensim-models``
exists): 92 muscles, cross-checked against OpenSim itself in a subprocess (skipped only if
opensim is not importable there).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from histmuscle.io.osim import (
    MCGOWAN_GROUPS,
    OPENSIM_MUSCLE_DEFAULTS,
    OsimBody,
    OsimConditionalPoint,
    OsimCoordinate,
    OsimError,
    OsimFrame,
    OsimFunction,
    OsimModel,
    OsimMovingPoint,
    OsimMuscleTable,
    OsimPathPoint,
    group_muscles,
    read_osim_model,
    read_osim_muscles,
)
from histmuscle.peers.runner import opensim_available, run_python_json

ROOT = Path(__file__).resolve().parents[2]
GAIT2392 = ROOT.parent / "shared" / "opensim-models" / "gait2392_thelen2003muscle.osim"
MILLARD2392 = ROOT.parent / "shared" / "opensim-models" / "gait2392_millard2012muscle.osim"

# --------------------------------------------------------------------------------------------
# Synthetic models
# --------------------------------------------------------------------------------------------

# What the OpenSim 4 test model holds (the XML is generated from this).
MUSCLES_4 = [
    dict(
        name="vasti_r",
        type="Thelen2003Muscle",
        fmax=5127.25,
        lopt=0.0899,
        lts=0.1253,
        penn=0.0524,
        vmax=10.5,
        applies="true",
        points=[
            ("PathPoint", "vasti_r-P1", "/bodyset/femur_r", (0.029, -0.192, 0.031)),
            ("ConditionalPathPoint", "vasti_r-P2", "/bodyset/femur_r", (0.0335, -0.2084, 0.0285)),
            ("PathPoint", "vasti_r-P3", "/bodyset/tibia_r", (0.0343, 0.0403, 0.0055)),
        ],
    ),
    dict(
        name="rf_r",
        type="Millard2012EquilibriumMuscle",
        fmax=1169.0,
        lopt=0.114,
        lts=0.31,
        penn=0.08726646,
        vmax=12.0,
        applies="false",
        points=[
            ("PathPoint", "rf_r-P1", "/bodyset/pelvis", (-0.0295, -0.0311, 0.0968)),
            ("MovingPathPoint", "rf_r-P2", "/bodyset/tibia_r", None),
        ],
    ),
    # max_contraction_velocity left out: OpenSim's default applies.
    dict(
        name="sol_r",
        type="DeGrooteFregly2016Muscle",
        fmax=3549.0,
        lopt=0.05,
        lts=0.25,
        penn=0.43633231,
        vmax=None,
        applies=None,
        points=[
            ("PathPoint", "sol_r-P1", "/bodyset/tibia_r", (-0.0024, -0.1533, 0.0071)),
            ("PathPoint", "sol_r-P2", "/bodyset/calcn_r", (0.0, 0.031, -0.0053)),
            ("PathPoint", "sol_r-P3", "../bodyset/calcn_r", (1e-17, -2.5e3, 3.0)),
        ],
    ),
]


def _point_xml_4(kind: str, name: str, frame: str, loc: tuple[float, ...] | None) -> str:
    body = f"<socket_parent_frame>{frame}</socket_parent_frame>"
    if loc is not None:
        body += f"<location> {' '.join(repr(v) for v in loc)} </location>"
    if kind == "ConditionalPathPoint":
        body += (
            "<socket_coordinate>/jointset/knee_r/knee_angle_r</socket_coordinate>"
            "<range>-2.0944 -1.5</range>"
        )
    if kind == "MovingPathPoint":
        for axis in "xyz":
            body += (
                f"<socket_{axis}_coordinate>/jointset/knee_r/knee_angle_r"
                f"</socket_{axis}_coordinate><{axis}_location><SimmSpline>"
                f"<x>-2 0 1</x><y>0.01 0.02 0.03</y></SimmSpline></{axis}_location>"
            )
    return f'<{kind} name="{name}"><!-- a comment -->{body}</{kind}>'


def _muscle_xml_4(m: dict) -> str:
    pts = "".join(_point_xml_4(*p) for p in m["points"])
    props = ""
    if m["applies"] is not None:
        props += f"<appliesForce>{m['applies']}</appliesForce>"
    props += (
        f"<GeometryPath name='geometrypath'><PathPointSet><objects>{pts}</objects>"
        f"<groups /></PathPointSet><PathWrapSet><objects /><groups /></PathWrapSet>"
        f"</GeometryPath><optimal_force>1</optimal_force>"
        f"<max_isometric_force>{m['fmax']!r}</max_isometric_force>"
        f"<optimal_fiber_length>{m['lopt']!r}</optimal_fiber_length>"
        f"<tendon_slack_length>\n  {m['lts']!r}\n</tendon_slack_length>"
        f"<pennation_angle_at_optimal>{m['penn']!r}</pennation_angle_at_optimal>"
    )
    if m["vmax"] is not None:
        props += f"<max_contraction_velocity>{m['vmax']!r}</max_contraction_velocity>"
    return f'<{m["type"]} name="{m["name"]}">{props}</{m["type"]}>'


def _model_4(muscles_xml: str, extra_forces: str = "") -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        '<OpenSimDocument Version="40000">\n<Model name="tiny4">\n'
        "<BodySet><objects /></BodySet>\n"
        '<ForceSet name="forceset">\n<objects>\n'
        '<CoordinateActuator name="hip_motor"><coordinate>hip_flexion_r</coordinate>'
        "<optimal_force>100</optimal_force></CoordinateActuator>\n"
        f"{muscles_xml}\n{extra_forces}\n"
        "</objects>\n<groups />\n</ForceSet>\n</Model>\n</OpenSimDocument>\n"
    )


# OpenSim 3.x layout: <body>, <isDisabled>, 3.x conditional point, <defaults> section that
# supplies the missing tendon slack length of one muscle.
MODEL_3 = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="30000">
  <Model name="tiny3">
    <defaults>
      <Thelen2003Muscle name="default">
        <max_isometric_force>999</max_isometric_force>
        <tendon_slack_length>0.321</tendon_slack_length>
      </Thelen2003Muscle>
    </defaults>
    <ForceSet name="forceset">
      <objects>
        <Thelen2003Muscle name="semimem_r">
          <isDisabled>false</isDisabled>
          <GeometryPath>
            <PathPointSet>
              <objects>
                <PathPoint name="semimem_r-P1">
                  <location> -0.05 -0.1 0.07 </location>
                  <body>pelvis</body>
                </PathPoint>
                <ConditionalPathPoint name="semimem_r-P2">
                  <location> -0.03 -0.035 -0.019 </location>
                  <body>tibia_r</body>
                  <coordinate>knee_angle_r</coordinate>
                  <range> -0.5585 0.1745 </range>
                </ConditionalPathPoint>
                <PathPoint name="semimem_r-P3">
                  <location> -0.027 -0.048 -0.02 </location>
                  <body>tibia_r</body>
                </PathPoint>
              </objects>
            </PathPointSet>
          </GeometryPath>
          <max_isometric_force>1288</max_isometric_force>
          <optimal_fiber_length>0.08</optimal_fiber_length>
          <pennation_angle_at_optimal>0.2618</pennation_angle_at_optimal>
          <max_contraction_velocity>10</max_contraction_velocity>
        </Thelen2003Muscle>
        <Schutte1993Muscle_Deprecated name="old_r">
          <isDisabled>true</isDisabled>
          <GeometryPath><PathPointSet><objects>
            <PathPoint name="a"><location>1 2 3</location><body>femur_r</body></PathPoint>
            <PathPoint name="b"><location>4 5 6</location><body>tibia_r</body></PathPoint>
          </objects></PathPointSet></GeometryPath>
          <max_isometric_force>500</max_isometric_force>
          <optimal_fiber_length>0.1</optimal_fiber_length>
          <tendon_slack_length>0.2</tendon_slack_length>
          <pennation_angle>0.1</pennation_angle>
          <max_contraction_velocity>8</max_contraction_velocity>
        </Schutte1993Muscle_Deprecated>
      </objects>
    </ForceSet>
  </Model>
</OpenSimDocument>
"""

# An OpenSim nested-class tag (invalid as an XML name) that real models contain.
HUNT_CROSSLEY = (
    '<HuntCrossleyForce name="foot_r"><HuntCrossleyForce::ContactParametersSet>'
    "<objects><HuntCrossleyForce::ContactParameters><stiffness>1e7</stiffness>"
    "</HuntCrossleyForce::ContactParameters></objects>"
    "</HuntCrossleyForce::ContactParametersSet></HuntCrossleyForce>"
)


@pytest.fixture
def osim4(tmp_path: Path) -> Path:
    path = tmp_path / "tiny4.osim"
    path.write_text(
        _model_4("\n".join(_muscle_xml_4(m) for m in MUSCLES_4), HUNT_CROSSLEY), encoding="utf-8"
    )
    return path


@pytest.fixture
def osim3(tmp_path: Path) -> Path:
    path = tmp_path / "tiny3.osim"
    path.write_text(MODEL_3, encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# (a) parsed values == written values
# --------------------------------------------------------------------------------------------


def test_opensim4_values_match_written(osim4: Path) -> None:
    table = read_osim_muscles(osim4)
    assert isinstance(table, OsimMuscleTable)
    assert table.names == tuple(m["name"] for m in MUSCLES_4)  # actuator / contact skipped
    assert table.model_name == "tiny4" and table.document_version == 40000
    assert table.source == str(osim4)
    for spec in MUSCLES_4:
        m = table[spec["name"]]
        assert m.type == spec["type"]
        assert m.max_isometric_force == spec["fmax"]
        assert m.optimal_fiber_length == spec["lopt"]
        assert m.tendon_slack_length == spec["lts"]
        assert m.pennation_angle_at_optimal == spec["penn"]
        expected_v = spec["vmax"] if spec["vmax"] is not None else 10.0
        assert m.max_contraction_velocity == expected_v
        assert m.defaulted == (() if spec["vmax"] is not None else ("max_contraction_velocity",))
        assert m.applies_force is (spec["applies"] != "false")
        fixed = [(i, p) for i, p in enumerate(spec["points"]) if p[0] == "PathPoint"]
        assert len(m.path_points) == len(fixed)
        for got, (index, (_, name, frame, loc)) in zip(m.path_points, fixed):
            assert got.index == index and got.name == name and got.frame == frame
            assert got.location == loc
            assert got.body == frame.rsplit("/", 1)[-1]
        others = [(i, p) for i, p in enumerate(spec["points"]) if p[0] != "PathPoint"]
        assert [(u.index, u.kind, u.name, u.frame) for u in m.unsupported] == [
            (i, p[0], p[1], p[2]) for i, p in others
        ]


def test_unsupported_points_reported(osim4: Path) -> None:
    table = read_osim_muscles(osim4)
    assert [(u.muscle, u.kind) for u in table.unsupported] == [
        ("vasti_r", "ConditionalPathPoint"),
        ("rf_r", "MovingPathPoint"),
    ]
    cond, moving = table.unsupported
    assert "knee_angle_r" in cond.detail and "-2.0944" in cond.detail and "-1.5" in cond.detail
    assert "x = f(" in moving.detail and "z = f(" in moving.detail
    assert table["vasti_r"].warnings == (cond.message,)
    assert "vasti_r-P2" in cond.message and "ConditionalPathPoint" in cond.message
    assert table["sol_r"].warnings == ()
    assert len(table.warnings) == 2


def test_strict_raises_on_unsupported(osim4: Path) -> None:
    with pytest.raises(OsimError, match=r"tiny4\.osim.*vasti_r.*ConditionalPathPoint"):
        read_osim_muscles(osim4, strict=True)


def test_opensim3_layout(osim3: Path) -> None:
    table = read_osim_muscles(osim3)
    assert table.document_version == 30000 and table.names == ("semimem_r", "old_r")
    m = table["semimem_r"]
    assert (
        m.max_isometric_force,
        m.optimal_fiber_length,
        m.pennation_angle_at_optimal,
        m.max_contraction_velocity,
    ) == (1288.0, 0.08, 0.2618, 10.0)
    assert m.tendon_slack_length == 0.321  # from <defaults>, not the class default
    assert m.defaulted == ("tendon_slack_length",)
    assert m.applies_force is True
    assert [(p.name, p.body, p.frame, p.location, p.index) for p in m.path_points] == [
        ("semimem_r-P1", "pelvis", "pelvis", (-0.05, -0.1, 0.07), 0),
        ("semimem_r-P3", "tibia_r", "tibia_r", (-0.027, -0.048, -0.02), 2),
    ]
    (u,) = m.unsupported
    assert (u.kind, u.body, u.index) == ("ConditionalPathPoint", "tibia_r", 1)
    assert "coordinate knee_angle_r" in u.detail and "-0.5585" in u.detail
    old = table["old_r"]  # generic muscle class, old 'pennation_angle' spelling, disabled
    assert old.type == "Schutte1993Muscle_Deprecated" and old.applies_force is False
    assert old.pennation_angle_at_optimal == 0.1 and old.max_contraction_velocity == 8.0
    assert old.bodies == ("femur_r", "tibia_r") and old.defaulted == ()


def test_class_defaults_when_everything_missing(tmp_path: Path) -> None:
    path = tmp_path / "bare.osim"
    path.write_text(
        _model_4(
            '<RigidTendonMuscle name="m"><GeometryPath><PathPointSet>'
            "<objects /></PathPointSet></GeometryPath></RigidTendonMuscle>"
        )
    )
    (m,) = read_osim_muscles(path).muscles
    assert m.path_points == () and m.unsupported == ()
    assert set(m.defaulted) == set(OPENSIM_MUSCLE_DEFAULTS)
    assert m.max_isometric_force == 1000.0 and m.tendon_slack_length == 0.2


# --------------------------------------------------------------------------------------------
# (b) errors
# --------------------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nowhere.osim"):
        read_osim_muscles(tmp_path / "nowhere.osim")


def test_not_xml(tmp_path: Path) -> None:
    bad = tmp_path / "broken.osim"
    bad.write_text("<OpenSimDocument><Model name='x'><ForceSet></Model>")
    with pytest.raises(OsimError, match=r"broken\.osim: not a valid XML file \(line 1"):
        read_osim_muscles(bad)
    txt = tmp_path / "text.osim"
    txt.write_text("time\tq\n0\t1\n")
    with pytest.raises(OsimError, match="text.osim"):
        read_osim_muscles(txt)


def test_no_forceset_or_model(tmp_path: Path) -> None:
    nofs = tmp_path / "nofs.osim"
    nofs.write_text(
        '<OpenSimDocument Version="40000"><Model name="m"><BodySet/></Model></OpenSimDocument>'
    )
    with pytest.raises(OsimError, match=r"nofs\.osim: model 'm' has no <ForceSet>"):
        read_osim_muscles(nofs)
    nomodel = tmp_path / "nomodel.osim"
    nomodel.write_text("<OpenSimDocument><Other/></OpenSimDocument>")
    with pytest.raises(OsimError, match=r"nomodel\.osim: not an OpenSim model"):
        read_osim_muscles(nomodel)


def test_bad_values_named(tmp_path: Path) -> None:
    spec = dict(MUSCLES_4[2], fmax="lots")
    path = tmp_path / "badnum.osim"
    path.write_text(_model_4(_muscle_xml_4(spec)))
    with pytest.raises(OsimError, match=r"badnum\.osim: muscle 'sol_r'.*max_isometric_force"):
        read_osim_muscles(path)
    spec = dict(MUSCLES_4[2], points=[("PathPoint", "p", "/bodyset/a", (1.0, 2.0))])
    path.write_text(_model_4(_muscle_xml_4(spec)))
    with pytest.raises(OsimError, match=r"path point 'p'.*expected 3 numbers"):
        read_osim_muscles(path)


def test_forceset_file_reference(tmp_path: Path) -> None:
    (tmp_path / "forces.xml").write_text(
        f"<OpenSimDocument><ForceSet><objects>{_muscle_xml_4(MUSCLES_4[2])}</objects>"
        "</ForceSet></OpenSimDocument>"
    )
    model = tmp_path / "ref.osim"
    model.write_text(
        '<OpenSimDocument><Model name="r"><ForceSet file="forces.xml"/></Model></OpenSimDocument>'
    )
    assert read_osim_muscles(model).names == ("sol_r",)
    (tmp_path / "forces.xml").unlink()
    with pytest.raises(OsimError, match=r"ref\.osim.*forces\.xml"):
        read_osim_muscles(model)


# --------------------------------------------------------------------------------------------
# (c) bodies, joints, conditional and moving points
# --------------------------------------------------------------------------------------------

# Two bodies; a CustomJoint between offset frames with a spline translation; a PinJoint on
# the bodies directly; a muscle with a fixed, a conditional and a moving point.
MODEL_FULL = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<Model name="leg">
  <Ground name="ground" />
  <BodySet><objects>
    <Body name="femur_r">
      <mass>9.3</mass><mass_center>0 -0.17 0</mass_center>
      <inertia>0.13 0.034 0.13 0 0 0.001</inertia>
    </Body>
    <Body name="tibia_r">
      <mass>3.7</mass><mass_center>0 -0.18 0</mass_center>
      <inertia>0.05 0.005 0.05 0 0 0</inertia>
    </Body>
  </objects></BodySet>
  <JointSet><objects>
    <CustomJoint name="knee_r">
      <socket_parent_frame>femur_r_offset</socket_parent_frame>
      <socket_child_frame>tibia_r_offset</socket_child_frame>
      <coordinates>
        <Coordinate name="knee_angle_r">
          <default_value>-0.1</default_value><range>-2.0944 0.1745</range>
        </Coordinate>
      </coordinates>
      <frames>
        <PhysicalOffsetFrame name="femur_r_offset">
          <socket_parent>/bodyset/femur_r</socket_parent>
          <translation>0 -0.4 0.01</translation><orientation>0 0 0.1</orientation>
        </PhysicalOffsetFrame>
        <PhysicalOffsetFrame name="tibia_r_offset">
          <socket_parent>/bodyset/tibia_r</socket_parent>
          <translation>0 0 0</translation><orientation>0 0 0</orientation>
        </PhysicalOffsetFrame>
      </frames>
      <SpatialTransform>
        <TransformAxis name="rotation1">
          <coordinates>knee_angle_r</coordinates><axis>0 0 1</axis>
          <!-- a comment -->
          <LinearFunction name="function"><coefficients> 1 0</coefficients></LinearFunction>
        </TransformAxis>
        <TransformAxis name="translation1">
          <coordinates>knee_angle_r</coordinates><axis>1 0 0</axis>
          <SimmSpline name="function"><x> -2 -1 0</x><y> -0.003 0.004 -0.005</y></SimmSpline>
        </TransformAxis>
        <TransformAxis name="translation3">
          <coordinates></coordinates><axis>0 0 1</axis>
          <Constant name="function"><value>0.25</value></Constant>
        </TransformAxis>
      </SpatialTransform>
    </CustomJoint>
    <PinJoint name="ankle_r">
      <socket_parent_frame>/bodyset/tibia_r</socket_parent_frame>
      <socket_child_frame>/bodyset/femur_r</socket_child_frame>
      <coordinates><Coordinate name="ankle_angle_r"><range>-1 1</range></Coordinate></coordinates>
    </PinJoint>
  </objects></JointSet>
  <ForceSet><objects>
    <Thelen2003Muscle name="vas_r">
      <GeometryPath><PathPointSet><objects>
        <PathPoint name="vas_r-P1">
          <socket_parent_frame>/bodyset/femur_r</socket_parent_frame>
          <location>0.03 -0.19 0.03</location>
        </PathPoint>
        <ConditionalPathPoint name="vas_r-P2">
          <socket_parent_frame>/bodyset/femur_r</socket_parent_frame>
          <location>0.034 -0.4 0.006</location>
          <socket_coordinate>/jointset/knee_r/knee_angle_r</socket_coordinate>
          <range>-2.6 -1.4</range>
        </ConditionalPathPoint>
        <MovingPathPoint name="vas_r-P3">
          <socket_parent_frame>/bodyset/tibia_r</socket_parent_frame>
          <socket_x_coordinate>/jointset/knee_r/knee_angle_r</socket_x_coordinate>
          <socket_y_coordinate>/jointset/knee_r/knee_angle_r</socket_y_coordinate>
          <socket_z_coordinate>/jointset/knee_r/knee_angle_r</socket_z_coordinate>
          <x_location><SimmSpline><x>-2 0</x><y>0.01 0.06</y></SimmSpline></x_location>
          <y_location><SimmSpline><x>-2 0</x><y>0.02 0.025</y></SimmSpline></y_location>
          <z_location><Constant><value>0.0014</value></Constant></z_location>
        </MovingPathPoint>
      </objects></PathPointSet></GeometryPath>
      <max_isometric_force>1000</max_isometric_force>
    </Thelen2003Muscle>
  </objects></ForceSet>
</Model>
</OpenSimDocument>
"""


def test_model_bodies_and_joints(tmp_path: Path) -> None:
    path = tmp_path / "leg.osim"
    path.write_text(MODEL_FULL)
    model = read_osim_model(path)
    assert isinstance(model, OsimModel) and model.muscles.model_name == "leg"
    assert list(model.bodies) == ["femur_r", "tibia_r"]
    assert model.bodies["femur_r"] == OsimBody(
        "femur_r", 9.3, (0.0, -0.17, 0.0), (0.13, 0.034, 0.13, 0.0, 0.0, 0.001)
    )
    knee = model.joints["knee_r"]
    assert knee.type == "CustomJoint"
    assert knee.parent == OsimFrame("femur_r_offset", "femur_r", (0.0, -0.4, 0.01), (0, 0, 0.1))
    assert knee.child.body == "tibia_r" and knee.child.translation == (0.0, 0.0, 0.0)
    assert knee.coordinate("knee_angle_r") == OsimCoordinate(
        "knee_angle_r", (-2.0944, 0.1745), -0.1
    )
    spline = knee.transform_axis("translation1")
    assert spline.coordinates == ("knee_angle_r",) and spline.axis == (1.0, 0.0, 0.0)
    assert spline.function == OsimFunction(
        "SimmSpline", x=(-2.0, -1.0, 0.0), y=(-0.003, 0.004, -0.005)
    )
    assert knee.transform_axis("rotation1").function == OsimFunction(
        "LinearFunction", coefficients=(1.0, 0.0)
    )
    constant = knee.transform_axis("translation3")
    assert constant.coordinates == () and constant.function == OsimFunction(
        "Constant", coefficients=(0.25,)
    )
    with pytest.raises(KeyError, match="knee_r.*rotation2"):
        knee.transform_axis("rotation2")
    ankle = model.joints["ankle_r"]  # frames named by body paths: no offset
    assert ankle.parent == OsimFrame("tibia_r", "tibia_r") and ankle.transform_axes == ()
    assert ankle.coordinate("ankle_angle_r").default_value == 0.0
    assert model.muscles.names == ("vas_r",)


def test_conditional_and_moving_points(tmp_path: Path, osim3: Path) -> None:
    path = tmp_path / "leg.osim"
    path.write_text(MODEL_FULL)
    m = read_osim_model(path).muscles["vas_r"]
    assert m == read_osim_muscles(path)["vas_r"]
    assert [u.kind for u in m.unsupported] == ["ConditionalPathPoint", "MovingPathPoint"]
    assert [type(p) for p in m.points] == [
        OsimPathPoint,
        OsimConditionalPoint,
        OsimMovingPoint,
    ]
    assert m.conditional_points == (
        OsimConditionalPoint(
            "vas_r-P2",
            "femur_r",
            "/bodyset/femur_r",
            (0.034, -0.4, 0.006),
            1,
            "knee_angle_r",
            (-2.6, -1.4),
        ),
    )
    (moving,) = m.moving_points
    assert (moving.name, moving.body, moving.index) == ("vas_r-P3", "tibia_r", 2)
    assert (moving.x_coordinate, moving.y_coordinate, moving.z_coordinate) == (
        ("knee_angle_r",) * 3
    )
    assert moving.x_location == OsimFunction("SimmSpline", x=(-2.0, 0.0), y=(0.01, 0.06))
    assert moving.y_location.y == (0.02, 0.025)
    assert moving.z_location == OsimFunction("Constant", coefficients=(0.0014,))
    # OpenSim 3.x layout: <body>, <coordinate>
    (cond,) = read_osim_muscles(osim3)["semimem_r"].conditional_points
    assert (cond.body, cond.coordinate, cond.range) == (
        "tibia_r",
        "knee_angle_r",
        (-0.5585, 0.1745),
    )


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("<mass>9.3</mass>", "", r"leg\.osim: body 'femur_r': no <mass>"),
        (
            "<inertia>0.13 0.034 0.13 0 0 0.001</inertia>",
            "<inertia>0.13 0.034 0.13</inertia>",
            r"body 'femur_r', <inertia>: expected 6 numbers",
        ),
        (
            "<y> -0.003 0.004 -0.005</y>",
            "<y> -0.003 0.004</y>",
            r"joint 'knee_r' \(CustomJoint\), transform axis 'translation1', <SimmSpline>, "
            r"<y>: expected 3 numbers",
        ),
        (
            "<range>-1 1</range>",
            "<range>-1 one</range>",
            r"joint 'ankle_r' \(PinJoint\), coordinate 'ankle_angle_r', <range>: non-numeric",
        ),
        (
            "<range>-2.6 -1.4</range>",
            "",
            r"muscle 'vas_r' \(Thelen2003Muscle\), path point 'vas_r-P2' "
            r"\(ConditionalPathPoint\): no <range>",
        ),
        (
            "<y_location><SimmSpline><x>-2 0</x><y>0.02 0.025</y></SimmSpline></y_location>",
            "<y_location />",
            r"path point 'vas_r-P3' \(MovingPathPoint\): no function in <y_location>",
        ),
        (
            "<socket_child_frame>tibia_r_offset</socket_child_frame>",
            "",
            r"joint 'knee_r' \(CustomJoint\): no <socket_child_frame>",
        ),
    ],
    ids=["mass", "inertia", "spline", "range", "conditional", "moving", "child_frame"],
)
def test_model_errors_name_the_element(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in MODEL_FULL
    path = tmp_path / "leg.osim"
    path.write_text(MODEL_FULL.replace(old, new))
    with pytest.raises(OsimError, match=message):
        read_osim_model(path)


def test_model_needs_opensim4_jointset(osim3: Path) -> None:
    with pytest.raises(OsimError, match=r"tiny3\.osim: model 'tiny3' has no <BodySet>"):
        read_osim_model(osim3)
    path = osim3.with_name("nojoints.osim")
    path.write_text(
        MODEL_FULL.replace("<JointSet><objects>", "<X><objects>").replace(
            "</objects></JointSet>", "</objects></X>"
        )
    )
    with pytest.raises(
        OsimError, match=r"nojoints\.osim: model 'leg' has no <JointSet> \(OpenSim 3"
    ):
        read_osim_model(path)


# --------------------------------------------------------------------------------------------
# (d) groups
# --------------------------------------------------------------------------------------------


def _named_table(tmp_path: Path, names: list[str]) -> OsimMuscleTable:
    xml = "".join(
        f'<Thelen2003Muscle name="{n}"><max_isometric_force>{i + 1}'
        "</max_isometric_force></Thelen2003Muscle>"
        for i, n in enumerate(names)
    )
    path = tmp_path / "named.osim"
    path.write_text(_model_4(xml))
    return read_osim_muscles(path)


def test_mcgowan_groups_definition() -> None:
    assert list(MCGOWAN_GROUPS) == [
        "IL",
        "GMAX",
        "GMED",
        "VAS",
        "RF",
        "HAM",
        "BFsh",
        "GAS",
        "SOL",
        "TA",
        "PR",
        "FLXDG",
        "EXTDG",
    ]
    names = [n for g in MCGOWAN_GROUPS.values() for n in g]
    assert len(names) == len(set(names)) == 31  # gait2392 muscles in 25 paper MTUs
    assert not any(n.endswith(("_r", "_l")) for n in names)


def test_group_muscles_sides_and_errors(tmp_path: Path) -> None:
    table = _named_table(tmp_path, ["a_r", "b_r", "a_l", "c_l", "solo"])
    groups = {"G1": ["a", "b"], "G2": ["c"]}
    right = group_muscles(table, groups, side="r", allow_missing=True)
    assert {k: [m.name for m in v] for k, v in right.items()} == {"G1": ["a_r", "b_r"], "G2": []}
    with pytest.raises(KeyError, match=r"named\.osim.*b_l"):
        group_muscles(table, groups, side="l")
    exact = group_muscles(table, {"S": ["solo", "a_l"]}, side=None)
    assert [m.max_isometric_force for m in exact["S"]] == [5.0, 3.0]
    with pytest.raises(ValueError, match="'a_r' is in groups 'G1' and 'G3'"):
        group_muscles(table, {"G1": ["a"], "G3": ["a"]}, side="r")
    with pytest.raises(ValueError, match="side"):
        group_muscles(table, groups, side="right")


# --------------------------------------------------------------------------------------------
# (e) gait2392 and OpenSim itself
# --------------------------------------------------------------------------------------------

needs_gait2392 = pytest.mark.skipif(not GAIT2392.is_file(), reason=f"{GAIT2392} not present")

CHECK_MUSCLES = [
    "glut_med1_r",
    "rect_fem_r",
    "semimem_r",
    "soleus_l",
    "vas_med_r",
    "ercspn_r",
    "tib_post_l",
]

_OSIM_SCRIPT = r"""
import json, sys
import opensim as osim
osim.Logger.setLevelString("error")
model = osim.Model(sys.argv[1])
muscles = model.getMuscles()
out = {"n": muscles.getSize(), "muscles": {}}
for name in sys.argv[2:]:
    m = muscles.get(name)
    pts = []
    ps = m.getGeometryPath().getPathPointSet()
    for i in range(ps.getSize()):
        p = ps.get(i)
        kind = p.getConcreteClassName()
        loc = None
        if kind == "PathPoint":
            v = osim.PathPoint.safeDownCast(p).get_location()
            loc = [v.get(k) for k in range(3)]
        pts.append([p.getName(), kind, p.getParentFrame().getName(), loc])
    out["muscles"][name] = {
        "type": m.getConcreteClassName(),
        "fmax": m.getMaxIsometricForce(), "lopt": m.getOptimalFiberLength(),
        "lts": m.getTendonSlackLength(), "penn": m.getPennationAngleAtOptimalFiberLength(),
        "vmax": m.getMaxContractionVelocity(), "points": pts,
    }
print("JSON" + json.dumps(out))
"""


def _run_opensim(script: str, *args: str) -> dict:
    if not opensim_available():
        pytest.skip("opensim is not importable in a subprocess")
    return run_python_json(script, *args, timeout_s=300)


@needs_gait2392
def test_gait2392_parses() -> None:
    table = read_osim_muscles(GAIT2392)
    assert len(table) == 92 and {m.type for m in table} == {"Thelen2003Muscle"}
    kinds = {u.kind for u in table.unsupported}
    assert kinds == {"ConditionalPathPoint", "MovingPathPoint"}
    assert len(table.unsupported) == 26 + 8  # as many as the file has
    for side in ("r", "l"):
        groups = group_muscles(table, side=side)
        assert sum(len(v) for v in groups.values()) == 31
        assert all(m.name.endswith(f"_{side}") for v in groups.values() for m in v)
    with pytest.raises(OsimError, match="gait2392_thelen2003muscle.osim"):
        read_osim_muscles(GAIT2392, strict=True)


@needs_gait2392
def test_gait2392_matches_opensim() -> None:
    table = read_osim_muscles(GAIT2392)
    ref = _run_opensim(_OSIM_SCRIPT, str(GAIT2392), *CHECK_MUSCLES)
    assert ref["n"] == len(table) == 92
    for name in CHECK_MUSCLES:
        r, m = ref["muscles"][name], table[name]
        assert m.type == r["type"]
        got = (
            m.max_isometric_force,
            m.optimal_fiber_length,
            m.tendon_slack_length,
            m.pennation_angle_at_optimal,
            m.max_contraction_velocity,
        )
        assert got == pytest.approx(
            (r["fmax"], r["lopt"], r["lts"], r["penn"], r["vmax"]), rel=1e-12
        )
        fixed = [(i, p) for i, p in enumerate(r["points"]) if p[1] == "PathPoint"]
        assert [(p.index, p.name, p.body) for p in m.path_points] == [
            (i, p[0], p[2]) for i, p in fixed
        ]
        for p, (_, rp) in zip(m.path_points, fixed):
            assert p.location == pytest.approx(tuple(rp[3]), rel=1e-12, abs=1e-15)
        assert [(u.index, u.name, u.kind, u.body) for u in m.unsupported] == [
            (i, p[0], p[1], p[2]) for i, p in enumerate(r["points"]) if p[1] != "PathPoint"
        ]


@pytest.mark.skipif(not MILLARD2392.is_file(), reason=f"{MILLARD2392} not present")
def test_gait2392_millard_same_parameters() -> None:
    if not GAIT2392.is_file():
        pytest.skip(f"{GAIT2392} not present")
    thelen, millard = read_osim_muscles(GAIT2392), read_osim_muscles(MILLARD2392)
    assert {m.type for m in millard} == {"Millard2012EquilibriumMuscle"}
    assert thelen.names == millard.names
    for a, b in zip(thelen, millard):
        assert a.max_isometric_force == b.max_isometric_force
        assert a.path_points == b.path_points
