"""Tests of histmuscle.model.body against independent relations (CRBA/RNEA vs ABA, a
hand-computed centre of mass, finite differences, example-robot-data's human URDF)."""

from __future__ import annotations

import sysconfig
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from histmuscle.model.body import center_of_mass, load_body
from histmuscle.resources import DATA_DIR, URDF_DIR

LEG_JOINTS = ("hip", "knee", "ankle", "midfoot", "toe")
SEGMENTS = ("thigh", "shank", "hindfoot", "midfoot", "toes")


def _human_urdf() -> Path:
    base = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share"
    return base / "example-robot-data/robots/human_description/robots/human.urdf"


@pytest.fixture(scope="module")
def body():
    return load_body()


def random_state(body, rng):
    q = np.zeros(body.nq)
    q[:3] = rng.uniform([-0.5, 0.5, -0.5], [0.5, 1.2, 0.5])
    for side in "rl":
        lo = np.array([-0.5, -1.8, -0.6, -0.3, -0.5])
        hi = np.array([1.5, 0.0, 0.5, 0.3, 0.5])
        for name, a, b in zip(LEG_JOINTS, lo, hi, strict=True):
            q[body.coordinate_index(f"{name}_{side}")] = rng.uniform(a, b)
    return q, rng.normal(size=body.nv) * 2.0


def test_model_structure(body):
    assert body.nq == body.nv == 13
    assert body.coordinate_names[:3] == ("trunk_tx", "trunk_ty", "trunk_rz")
    expected = {f"{j}_{s}" for j in LEG_JOINTS for s in "rl"}
    assert set(body.coordinate_names[3:]) == expected
    np.testing.assert_allclose(body.model.gravity.linear, [0.0, -9.81, 0.0])
    for s in "rl":
        for seg in ("trunk",) + tuple(f"{g}_{s}" for g in SEGMENTS):
            body.frame_id(seg)  # every link exists
    # all leg joints revolute about +z
    for jid in range(2, body.model.njoints):
        assert body.model.joints[jid].shortname() == "JointModelRZ"


def test_total_mass(body):
    assert body.total_mass() == pytest.approx(71.2, rel=0.005)


def test_joint_limits_present(body):
    lo, hi = body.model.lowerPositionLimit, body.model.upperPositionLimit
    for name in body.coordinate_names[3:]:
        i = body.coordinate_index(name)
        assert np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] < 0.0 < hi[i], name
    # gait2392 knee range: flexion is negative, ~10 deg hyperextension
    k = body.coordinate_index("knee_r")
    assert lo[k] == pytest.approx(-2.0944, abs=1e-3) and hi[k] == pytest.approx(0.1745, abs=1e-3)


def test_aba_matches_crba_rnea(body):
    rng = np.random.default_rng(1)
    data, data2 = body.new_data(), body.new_data()
    for _ in range(5):
        q, v = random_state(body, rng)
        tau = rng.normal(size=body.nv) * 50.0
        a_aba = pin.aba(body.model, data, q, v, tau)
        M = pin.crba(body.model, data2, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.rnea(body.model, data2, q, v, np.zeros(body.nv))
        np.testing.assert_allclose(a_aba, np.linalg.solve(M, tau - nle), atol=1e-9, rtol=1e-9)


def test_gravity_only_translational_at_rest(body):
    """Free fall: zero torque, zero velocity -> the base accelerates at g, no joint motion."""
    data = body.new_data()
    q = np.zeros(body.nq)
    a = pin.aba(body.model, data, q, np.zeros(body.nv), np.zeros(body.nv))
    np.testing.assert_allclose(a[:2], [0.0, -9.81], atol=1e-9)
    np.testing.assert_allclose(a[2:], 0.0, atol=1e-9)


def test_center_of_mass_by_hand_and_fd(body):
    rng = np.random.default_rng(2)
    data = body.new_data()
    q, v = random_state(body, rng)
    com, vcom = center_of_mass(body, data, q, v)
    pin.forwardKinematics(body.model, data, q)
    acc, m = np.zeros(3), 0.0
    for jid in range(1, body.model.njoints):
        inertia = body.model.inertias[jid]
        acc += inertia.mass * data.oMi[jid].act(inertia.lever)
        m += inertia.mass
    np.testing.assert_allclose(com, acc / m, atol=1e-12)
    h = 1e-6
    cp, _ = center_of_mass(body, body.new_data(), q + h * v)
    cm, _ = center_of_mass(body, body.new_data(), q - h * v)
    np.testing.assert_allclose(vcom, (cp - cm) / (2 * h), atol=1e-7)


def test_sign_conventions(body):
    """gait2392 signs: hip flexion +, knee flexion -, ankle dorsiflexion +, toe extension +."""
    data = body.new_data()

    def pos(q, frame):
        pin.framesForwardKinematics(body.model, data, q)
        return data.oMf[body.frame_id(frame)].translation.copy()

    q0 = np.zeros(body.nq)

    def moved(coord, frame, dq):
        q = q0.copy()
        q[body.coordinate_index(coord)] = dq
        return pos(q, frame) - pos(q0, frame)

    assert moved("hip_r", "shank_r", 0.3)[0] > 0.0  # flexion swings the knee forward
    assert moved("knee_r", "hindfoot_r", -0.5)[0] < 0.0  # flexion swings the ankle back
    assert moved("ankle_r", "toes_r", 0.2)[1] > 0.0  # dorsiflexion lifts the forefoot
    assert moved("midfoot_r", "toes_r", 0.2)[1] > 0.0
    # standing: feet below the hips, toes in front of the heel
    assert pos(q0, "hindfoot_r")[1] < pos(q0, "shank_r")[1] < pos(q0, "thigh_r")[1]
    assert pos(q0, "toes_r")[0] > pos(q0, "hindfoot_r")[0]


def test_against_example_robot_data_human():
    """Anthropometry within sane tolerance of an independent model (after mass scaling)."""
    path = _human_urdf()
    if not path.is_file():
        pytest.skip(f"example-robot-data human.urdf not found at {path}")
    human = pin.buildModelFromUrdf(str(path))
    hm = sum(i.mass for i in human.inertias)
    assert hm == pytest.approx(74.7, abs=0.1)
    jumper = load_body()
    assert jumper.total_mass() == pytest.approx(hm, rel=0.1)

    def seg_len(model, joint):
        return float(np.linalg.norm(model.jointPlacements[model.getJointId(joint)].translation))

    # length ratio thigh/shank (height-independent)
    h_ratio = seg_len(human, "right_knee_Z") / seg_len(human, "right_ankle_Z")
    j_ratio = seg_len(jumper.model, "knee_r") / seg_len(jumper.model, "ankle_r")
    assert j_ratio == pytest.approx(h_ratio, rel=0.15)
    # mass fractions of thigh and shank
    for h_link, j_link in (("right_upperleg", "thigh_r"), ("right_lowerleg", "shank_r")):
        hf = human.inertias[human.frames[human.getFrameId(h_link)].parentJoint].mass / hm
        jm = jumper.model
        jf = jm.inertias[jm.frames[jumper.frame_id(j_link)].parentJoint].mass
        assert jf / jumper.total_mass() == pytest.approx(hf, rel=0.15)
    # leg length (hip-ankle) per body height: jumper 1.62 m; human.urdf height taken as the
    # same leg/height proportion within 15 % of the jumper's (Winter: ~0.49 H hip-to-ankle).
    leg = seg_len(jumper.model, "knee_r") + seg_len(jumper.model, "ankle_r")
    assert leg / 1.62 == pytest.approx(0.245 + 0.246, rel=0.15)


def test_anthropometry_csv_matches_urdf(body):
    import csv

    with (DATA_DIR / "jumper_anthropometry.csv").open() as fh:
        rows = list(csv.DictReader(ln for ln in fh if not ln.startswith("#")))
    assert len(rows) == 11
    for r in rows:
        jid = body.model.frames[body.frame_id(r["segment"])].parentJoint
        assert body.model.inertias[jid].mass == pytest.approx(float(r["mass_kg"]), rel=1e-6)


def test_bad_inputs(tmp_path, body):
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        load_body(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(ValueError, match="bad.urdf"):
        load_body(bad)
    with pytest.raises(KeyError, match="available"):
        body.frame_id("femur_r")
    with pytest.raises(ValueError, match="length 13"):
        center_of_mass(body, body.new_data(), np.zeros(12))
    q = np.zeros(13)
    q[4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        center_of_mass(body, body.new_data(), q)


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('<mass value="43.586586"/>', '<mass value="nan"/>', "mass 'nan'"),
        ('<mass value="43.586586"/>', '<mass value="heavy"/>', "mass 'heavy'"),
        ('<mass value="43.586586"/>', '<mass value="-5"/>', "mass '-5'"),
        ('<mass value="43.586586"/>', "", "<inertial> has no <mass value"),
        ('ixx="2.2940563"', 'ixx="inf"', "inertia {'ixx': 'inf'} must be finite"),
        ('ixx="2.2940563"', 'ixx="-2.2940563"', "is not positive definite"),
        ('ixy="0.16196738"', 'ixy="5"', "is not positive definite"),
    ],
)
def test_a_link_without_a_physical_mass_or_inertia_is_refused(tmp_path, old, new, message):
    """urdfdom drops the trunk's inertia of such a file (27.6 kg instead of 71.2) with only a
    message on stderr: the error names the file and the link instead."""
    text = (URDF_DIR / "jumper.urdf").read_text()
    assert old in text
    path = tmp_path / "bad.urdf"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ValueError, match="bad.urdf: link 'trunk'") as err:
        load_body(path)
    assert message in str(err.value)


def test_works_on_other_urdf():
    """load_body on example-robot-data's human (no planar base, 36 revolute joints)."""
    path = _human_urdf()
    if not path.is_file():
        pytest.skip("human.urdf missing")
    b = load_body(path, planar_base=False)
    assert b.nv == len(b.coordinate_names) == b.model.nq
    com, _ = center_of_mass(b, b.new_data(), b.neutral())
    assert np.all(np.isfinite(com))
