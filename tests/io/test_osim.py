"""Tests of histmuscle.io.osim: reading muscles from .osim files without OpenSim.

(a) Small models written here (OpenSim 4 and 3 layouts) parse back to exactly what was
written, with conditional/moving points reported, defaults and ``<defaults>`` honoured;
(b) clear errors for missing / malformed / incomplete files; (c) McGowan groups;
(d) gait2392 (if ``../shared/opensim-models`` exists): 92 muscles, cross-checked against
OpenSim itself in a subprocess (skipped only if opensim is not importable there).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from histmuscle.io.osim import (
    MCGOWAN_GROUPS,
    OPENSIM_MUSCLE_DEFAULTS,
    OsimError,
    OsimMuscleTable,
    group_muscles,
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
# (c) groups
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
# (d) gait2392 and OpenSim itself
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
