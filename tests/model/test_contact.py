"""Tests of histmuscle.model.contact against independent relations (virtual work, finite
differences, Pinocchio's gravity term, static equilibrium, energy balance)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from histmuscle.model.contact import (
    ContactModel,
    ContactParams,
    ContactPointTable,
    contact_dynamics,
    contact_forces,
    contact_points_state,
    elastic_energy,
    generalized_contact_forces,
    ground_reaction,
    normal_forces,
    plantar_contact_points,
    smooth_ramp,
)
from histmuscle.resources import DATA_DIR

G = 9.81
BODY_MASS = 71.2


def _planar_root() -> pin.JointModelComposite:
    root = pin.JointModelComposite()
    root.addJoint(pin.JointModelPX())
    root.addJoint(pin.JointModelPY())
    root.addJoint(pin.JointModelRZ())
    return root


def block_model(mass: float = BODY_MASS, length: float = 0.25) -> pin.Model:
    """A rigid block on a planar (PX, PY, RZ) root; frame ``foot`` at its centre."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0, 0.0, 0.0, 0.0]))
    jid = model.addJoint(0, _planar_root(), pin.SE3.Identity(), "root")
    izz = mass * (length**2 + 0.05**2) / 12.0
    model.appendBodyToJoint(
        jid, pin.Inertia(mass, np.zeros(3), np.diag([izz, izz, izz])), pin.SE3.Identity()
    )
    model.addFrame(pin.Frame("foot", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return model


def block_points(n: int = 30, length: float = 0.25, half_height: float = 0.025):
    xs = np.linspace(-length / 2, length / 2, n)
    return [("foot", (float(x), -half_height)) for x in xs]


def foot_chain_model() -> pin.Model:
    """Planar root + hindfoot, revolute midfoot and toes joints (a 3-segment foot)."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0, 0.0, 0.0, 0.0]))
    inertia = pin.Inertia(0.5, np.array([0.02, -0.01, 0.0]), np.diag([1e-3, 2e-3, 3e-3]))
    j0 = model.addJoint(0, _planar_root(), pin.SE3.Identity(), "root")
    model.appendBodyToJoint(j0, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("hindfoot", j0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    j1 = model.addJoint(
        j0, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.05, -0.03, 0])), "midfoot"
    )
    model.appendBodyToJoint(j1, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame("midfoot", j1, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    j2 = model.addJoint(
        j1, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.08, 0.015, 0])), "mtp"
    )
    model.appendBodyToJoint(j2, inertia, pin.SE3.Identity())
    # an offset, rotated frame so the frame-to-point mapping is exercised in full
    off = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.01, 0.002, 0.003]))
    model.addFrame(pin.Frame("toes", j2, off, pin.FrameType.OP_FRAME))
    return model


def chain_points():
    rng = np.random.default_rng(1)
    pts = []
    for frame, n in (("hindfoot", 5), ("midfoot", 4), ("toes", 3)):
        for _ in range(n):
            pts.append((frame, tuple(rng.uniform(-0.05, 0.05, size=3))))
    # interleave frames to check the internal per-frame sorting
    return pts[::2] + pts[1::2]


def double_pendulum() -> pin.Model:
    root = Path(pin.__file__).resolve()
    for parent in root.parents:
        cand = (
            parent / "cmeel.prefix/share/example-robot-data/robots/"
            "double_pendulum_description/urdf/double_pendulum.urdf"
        )
        if cand.is_file():
            return pin.buildModelFromUrdf(str(cand))
    pytest.skip("example-robot-data double_pendulum.urdf not found")


def _random_forces(rng, n):
    return rng.normal(scale=20.0, size=(n, 3))


def _fd_generalized(cm, model, q, forces, eps=1e-6):
    """sum_i J_i^T f_i with J_i from central differences of the point positions."""
    data = model.createData()
    tau = np.zeros(model.nv)
    for j in range(model.nv):
        dq = np.zeros(model.nv)
        dq[j] = eps
        pp, _ = contact_points_state(
            cm, model, data, pin.integrate(model, q, dq), np.zeros(model.nv)
        )
        pm, _ = contact_points_state(
            cm, model, data, pin.integrate(model, q, -dq), np.zeros(model.nv)
        )
        tau[j] = np.sum((pp - pm) / (2 * eps) * forces)
    return tau


# ---------------------------------------------------------------------------------------------
# generalised forces
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["chain", "pendulum"])
def test_generalized_forces_virtual_work_and_finite_differences(which):
    if which == "chain":
        model, points = foot_chain_model(), chain_points()
    else:
        model = double_pendulum()
        points = [
            ("link1", (0.01, -0.2, 0.03)),
            ("link2", (0.0, 0.0, -0.3)),
            ("link2", (0.02, 0.01, 0.1)),
        ]
    cm = ContactModel(model, points, ContactParams())
    data = model.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.normal(size=model.nv)
        forces = _random_forces(rng, cm.n_points)
        _, vel = contact_points_state(cm, model, data, q, v)
        tau = generalized_contact_forces(cm, model, data, q, forces)
        power = np.sum(forces * vel)
        assert tau @ v == pytest.approx(power, rel=1e-9, abs=1e-9)
        tau_reuse = generalized_contact_forces(cm, model, data, q, forces, kinematics_done=True)
        np.testing.assert_allclose(tau_reuse, tau, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tau, _fd_generalized(cm, model, q, forces), rtol=1e-7, atol=1e-7)


def test_contact_dynamics_matches_separate_calls():
    model, points = foot_chain_model(), chain_points()
    cm = ContactModel(model, points, ContactParams())
    data = model.createData()
    rng = np.random.default_rng(3)
    q = np.array([0.1, 0.02, 0.05, 0.1, -0.2])
    v = rng.normal(size=model.nv)
    st_ = contact_dynamics(cm, model, data, q, v)
    pos, vel = contact_points_state(cm, model, data, q, v)
    f = contact_forces(cm, pos, vel)
    assert np.any(f[:, 1] > 0)  # some elements penetrate
    np.testing.assert_allclose(st_.positions, pos, atol=1e-14)
    np.testing.assert_allclose(st_.velocities, vel, atol=1e-14)
    np.testing.assert_allclose(st_.forces, f, atol=1e-12)
    np.testing.assert_allclose(
        st_.generalized, generalized_contact_forces(cm, model, data, q, f), atol=1e-10
    )


def test_positions_match_pinocchio_frame_placement():
    model, points = foot_chain_model(), chain_points()
    cm = ContactModel(model, points, ContactParams())
    data = model.createData()
    q = np.array([0.3, -0.1, 0.4, -0.5, 0.6])
    pos, _ = contact_points_state(cm, model, data, q, np.zeros(model.nv))
    for i, (frame, p) in enumerate(points):
        oMf = data.oMf[model.getFrameId(frame)]
        np.testing.assert_allclose(pos[i], oMf.act(np.asarray(p)), atol=1e-14)


def test_unknown_frame_lists_frames():
    model = block_model()
    with pytest.raises(KeyError, match=r"heel.*foot"):
        ContactModel(model, [("heel", (0.0, 0.0))], ContactParams())


# ---------------------------------------------------------------------------------------------
# element forces
# ---------------------------------------------------------------------------------------------


def _one_point_model(params: ContactParams | None = None) -> ContactModel:
    return ContactModel(block_model(), [("foot", (0.0, 0.0))], params or ContactParams())


def _state(y, vx=0.0, vy=0.0, vz=0.0):
    y = np.atleast_1d(np.asarray(y, dtype=float))
    pos = np.zeros((y.size, 3))
    pos[:, 1] = y
    vel = np.zeros((y.size, 3))
    vel[:, 0], vel[:, 1], vel[:, 2] = vx, vy, vz
    return pos, vel


def test_no_force_above_ground():
    cm = _one_point_model(ContactParams(ground_height_m=0.1))
    pos, vel = _state(np.linspace(0.1, 1.0, 50), vx=3.0, vy=-5.0)
    assert np.all(contact_forces(cm, pos, vel) == 0.0)


def test_normal_force_monotonic_and_never_pulling():
    cm = _one_point_model()
    depth = np.linspace(-0.002, 0.02, 2001)
    for vy in (-1.0, 0.0, 0.1, 1.0, 10.0):
        fn = normal_forces(cm, *_state(-depth, vy=vy))
        assert np.all(fn >= 0.0)
        if vy <= 0.0:
            assert np.all(np.diff(fn) >= 0.0)
            assert np.all(np.diff(fn[depth > 1e-4]) > 0.0)
    # moving up fast: damping would pull, the ramp keeps the force at exactly zero
    fn = normal_forces(cm, *_state(-0.003, vy=10.0))
    assert fn[0] == 0.0


def test_normal_force_is_c1_at_onset():
    p = ContactParams()
    cm = _one_point_model(p)
    h = 1e-10
    for d0 in (0.0, p.penetration_smoothing_m, 0.5 * p.penetration_smoothing_m):
        f = [normal_forces(cm, *_state(-(d0 + s * h)))[0] for s in (-2, -1, 0, 1, 2)]
        left, right = (f[2] - f[0]) / (2 * h), (f[4] - f[2]) / (2 * h)
        assert abs(left - right) <= 1e-3 * max(1.0, abs(left))
    # the ramp itself: value and slope continuous at 0 and at the width
    w = 1e-4
    for x0 in (0.0, w):
        lo, hi = smooth_ramp(np.array([x0 - 1e-9, x0 + 1e-9]), w)
        assert abs(hi - lo) < 1e-8
        s_lo = (smooth_ramp(x0 - 1e-9, w) - smooth_ramp(x0 - 2e-9, w)) / 1e-9
        s_hi = (smooth_ramp(x0 + 2e-9, w) - smooth_ramp(x0 + 1e-9, w)) / 1e-9
        assert abs(s_hi - s_lo) < 1e-4


def test_elastic_force_matches_published_form_beyond_smoothing():
    p = ContactParams()
    cm = _one_point_model(p)
    d = np.array([0.001, 0.003, 0.01])
    fn = normal_forces(cm, *_state(-d))
    np.testing.assert_allclose(fn, p.stiffness * d**p.stiffness_exponent, rtol=1e-12)
    vy = -0.2
    fn = normal_forces(cm, *_state(-d, vy=vy))
    np.testing.assert_allclose(fn, p.stiffness * d**1.5 + p.damping * d * (-vy), rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    depth=st.floats(-0.01, 0.03),
    vx=st.floats(-5, 5),
    vy=st.floats(-5, 5),
    vz=st.floats(-5, 5),
)
@example(depth=1.9087205328597342e-45, vx=1.0, vy=-1.0, vz=2.0)  # found by a CI run
def test_friction_opposes_sliding_and_is_bounded(depth, vx, vy, vz):
    p = ContactParams()
    cm = _one_point_model(p)
    f = contact_forces(cm, *_state(-depth, vx=vx, vy=vy, vz=vz))[0]
    ft = np.array([f[0], f[2]])
    vt = np.array([vx, vz])
    assert f[1] >= 0.0
    # relative rounding, and 1e-12 N absolute: at a 1e-45 m depth (f_n ~ 1e-160 N) the
    # smoothed normal force is rounded differently on the two paths (3e-5 relative)
    assert np.linalg.norm(ft) <= p.friction_coefficient * f[1] * (1 + 1e-12) + 1e-12
    assert ft @ vt <= 0.0
    if f[1] > 0 and np.linalg.norm(vt) > 1e-3:
        # parallel to -v_t
        cross = ft[0] * vt[1] - ft[1] * vt[0]
        assert abs(cross) <= 1e-9 * np.linalg.norm(ft) * np.linalg.norm(vt) + 1e-12


def test_friction_saturates_at_mu_fn():
    p = ContactParams()
    cm = _one_point_model(p)
    f = contact_forces(cm, *_state(-0.003, vx=50 * p.slip_velocity_m_per_s))[0]
    assert f[0] == pytest.approx(-p.friction_coefficient * f[1], rel=1e-12)


def test_elastic_energy_derivative_is_elastic_force():
    p = ContactParams()
    cm = _one_point_model(p)
    for d in (2e-5, 7e-5, 1e-4, 5e-4, 4e-3):
        h = 1e-9
        e_p = elastic_energy(cm, _state(-(d + h))[0])
        e_m = elastic_energy(cm, _state(-(d - h))[0])
        fn = p.stiffness * smooth_ramp(d, p.penetration_smoothing_m) ** p.stiffness_exponent
        assert (e_p - e_m) / (2 * h) == pytest.approx(fn, rel=1e-5, abs=1e-9)
    assert elastic_energy(cm, _state(0.01)[0]) == 0.0


# ---------------------------------------------------------------------------------------------
# statics and a drop
# ---------------------------------------------------------------------------------------------


def _block_setup(mass=BODY_MASS):
    model = block_model(mass)
    cm = ContactModel(model, block_points(), ContactParams.default())
    return model, model.createData(), cm


def _rest_height(model, data, cm, mass):
    def residual(y):
        q = np.array([0.0, y, 0.0])
        pos, vel = contact_points_state(cm, model, data, q, np.zeros(3))
        return contact_forces(cm, pos, vel)[:, 1].sum() - mass * G

    return brentq(residual, 0.0, 0.025 + 1e-9, xtol=1e-15, rtol=1e-15)


@pytest.mark.parametrize("mass", [BODY_MASS, BODY_MASS / 2])
def test_static_equilibrium_of_block(mass):
    model, data, cm = _block_setup(mass)
    y = _rest_height(model, data, cm, mass)
    q, v0 = np.array([0.0, y, 0.0]), np.zeros(3)
    pos, vel = contact_points_state(cm, model, data, q, v0)
    forces = contact_forces(cm, pos, vel)
    penetration = cm.params.ground_height_m - pos[:, 1].min()
    assert 1e-3 <= penetration <= 10e-3
    assert forces[:, 1].sum() == pytest.approx(mass * G, rel=1e-6)
    # independent: the contact generalised forces balance Pinocchio's gravity term
    tau_c = generalized_contact_forces(cm, model, data, q, forces)
    gravity = pin.rnea(model, data, q, v0, np.zeros(3))
    np.testing.assert_allclose(tau_c, gravity, rtol=1e-6, atol=1e-6 * mass * G)
    gr = ground_reaction(cm, forces, pos)
    assert gr.fy == pytest.approx(mass * G, rel=1e-6)
    assert gr.cop[0] == pytest.approx(0.0, abs=1e-9)
    assert gr.cop[1] == cm.params.ground_height_m


def test_static_penetration_of_default_params_is_a_few_mm():
    """The documented figure: 71.2 kg on 30 elements -> about 2.9 mm."""
    p = ContactParams.default()
    d = (BODY_MASS * G / 30 / p.stiffness) ** (1 / p.stiffness_exponent)
    model, data, cm = _block_setup()
    y = _rest_height(model, data, cm, BODY_MASS)
    assert 0.025 - y == pytest.approx(d, rel=1e-9)
    assert d == pytest.approx(2.9e-3, abs=0.1e-3)


def test_ground_reaction_cop_and_selection():
    cm = ContactModel(block_model(), block_points(4), ContactParams())
    pos = np.array([[0.0, -0.001, 0.0], [0.1, -0.001, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]])
    forces = np.array([[1.0, 10.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    gr = ground_reaction(cm, forces, pos)
    np.testing.assert_allclose(gr.force, [1.0, 40.0, 0.0])
    # moment of the total force at the COP (on y = 0) equals the moment of the elements
    assert gr.cop[0] * gr.fy - 0.0 * gr.fx == pytest.approx(gr.moment_z, rel=1e-12)
    part = ground_reaction(cm, forces, pos, select=[1])
    assert part.cop[0] == pytest.approx(0.1)
    none = ground_reaction(cm, np.zeros((4, 3)), pos)
    assert np.all(np.isnan(none.cop))


def test_block_drop_settles_with_decreasing_energy():
    mass = BODY_MASS / 2
    model, data, cm = _block_setup(mass)
    y_rest = _rest_height(model, data, cm, mass)

    def rhs(_t, s):
        q, v = s[:3], s[3:]
        tau = contact_dynamics(cm, model, data, q, v).generalized
        return np.concatenate([v, pin.aba(model, data, q, v, tau)])

    def energy(s):
        q, v = s[:3], s[3:]
        pos, _ = contact_points_state(cm, model, data, q, v)
        ke = pin.computeKineticEnergy(model, data, q, v)
        pe = pin.computePotentialEnergy(model, data, q)
        return ke + pe + elastic_energy(cm, pos)

    # lowest point 2 cm above the ground, slightly tilted and sliding
    s0 = np.array([0.0, 0.025 + 0.02 + 0.0, 0.02, 0.2, 0.0, 0.0])
    s0[1] += 0.125 * np.sin(0.02)
    sol = solve_ivp(
        rhs, (0.0, 0.8), s0, method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True, max_step=1e-3
    )
    assert sol.success, sol.message
    t = np.linspace(0.0, 0.8, 1601)
    states = sol.sol(t)
    e = np.array([energy(states[:, k]) for k in range(t.size)])
    drop_energy = mass * G * 0.02
    # free fall conserves energy; afterwards it never rises (within integration tolerance)
    assert np.ptp(e[t < 0.05]) < 1e-6 * drop_energy
    assert np.all(np.diff(e) <= 1e-6 * drop_energy)
    assert e[-1] < e[0] - 0.9 * drop_energy  # most of the drop energy is dissipated
    q_end, v_end = states[:3, -1], states[3:, -1]
    assert np.linalg.norm(v_end) < 1e-3
    assert q_end[1] == pytest.approx(y_rest, abs=2e-5)
    assert q_end[2] == pytest.approx(0.0, abs=1e-4)


# ---------------------------------------------------------------------------------------------
# parameters and tables
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field",
    [
        "stiffness",
        "damping",
        "friction_coefficient",
        "slip_velocity_m_per_s",
        "penetration_smoothing_m",
        "area_factor",
        "stiffness_exponent",
    ],
)
@pytest.mark.parametrize("bad", [-1.0, float("nan")])
def test_params_validation_names_field(field, bad):
    with pytest.raises(ValueError, match=field):
        ContactParams(**{field: bad})


def test_params_zero_slip_velocity_rejected_and_negative_ground_allowed():
    with pytest.raises(ValueError, match="slip_velocity_m_per_s"):
        ContactParams(slip_velocity_m_per_s=0.0)
    assert ContactParams(ground_height_m=-0.5).ground_height_m == -0.5
    with pytest.raises(ValueError, match="ground_height_m"):
        ContactParams(ground_height_m=float("inf"))


def test_params_default_file(tmp_path):
    default = ContactParams.from_json(DATA_DIR / "contact_default.json")
    assert default == ContactParams()
    raw = json.loads((DATA_DIR / "contact_default.json").read_text())
    assert set(raw["_sources"]) >= {"stiffness", "damping", "friction_coefficient"}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"stifness": 1.0}))
    with pytest.raises(ValueError, match="stifness"):
        ContactParams.from_json(bad)


def test_default_contact_table_file():
    table = ContactPointTable.from_csv(DATA_DIR / "jumper_contact_points.csv")
    assert len(table) == 60
    names = set(table.frames)
    assert names == {f"{s}_{side}" for s in ("hindfoot", "midfoot", "toes") for side in "rl"}
    per_frame = {n: table.frames.count(n) for n in names}
    assert per_frame["hindfoot_r"] == 12 and per_frame["midfoot_r"] == 10
    assert per_frame["toes_l"] == 8
    one = ContactPointTable.from_csv(DATA_DIR / "jumper_contact_points.csv", sides=None)
    assert len(one) == 30
    # the documented geometry (file header) regenerates the file
    h = 1.62
    foot, ankle = 0.152 * h, 0.039 * h
    heel = -0.04877 * 0.9
    mid, mtp = (0.020475, -0.019755), (0.117027, -0.039555)
    pts = plantar_contact_points(-ankle, heel, mid, mtp, heel + foot)
    np.testing.assert_allclose(one.positions[:, :2], np.array([p for _, p in pts]), atol=1e-6)
    assert [s for s, _ in pts] == list(one.frames)
    # all elements on one sole line in the hindfoot frame (foot flat): y = -ankle height
    origin = {"hindfoot": (0.0, 0.0), "midfoot": mid, "toes": mtp}
    x_h = [p[0] + origin[f][0] for f, p in zip(one.frames, one.positions, strict=True)]
    y_h = [p[1] + origin[f][1] for f, p in zip(one.frames, one.positions, strict=True)]
    np.testing.assert_allclose(y_h, -ankle, atol=1e-6)
    assert np.all(np.diff(x_h) > 0) and x_h[0] > heel and x_h[-1] < heel + foot


def test_default_table_on_jumper_urdf_if_present():
    """The table's frame assumptions hold on the project's URDF (built by another module)."""
    urdf = DATA_DIR.parent / "urdf" / "jumper.urdf"
    if not urdf.is_file():
        pytest.skip("urdf/jumper.urdf not built yet")
    model = pin.buildModelFromUrdf(str(urdf), _planar_root())
    table = ContactPointTable.from_csv(DATA_DIR / "jumper_contact_points.csv")
    cm = ContactModel(model, table, ContactParams.default())
    data = model.createData()
    q = pin.neutral(model)
    pos, _ = contact_points_state(cm, model, data, q, np.zeros(model.nv))
    for side in "rl":
        idx = cm.indices(f"_{side}")
        assert idx.size == 30
        # with all joints at zero the 30 elements of a foot lie on one horizontal sole line
        np.testing.assert_allclose(pos[idx, 1], pos[idx, 1].mean(), atol=1e-6)
        assert np.all(np.diff(pos[idx, 0]) > 0)
        hind = model.getFrameId(f"hindfoot_{side}")
        ankle_y = data.oMf[hind].translation[1]
        assert ankle_y - pos[idx, 1].mean() == pytest.approx(0.039 * 1.62, abs=1e-6)


def test_table_from_csv_validation(tmp_path):
    path = tmp_path / "pts.csv"
    path.write_text("# comment\nsegment,x_m,y_m,area_factor\nfoot,0.1,-0.02,0.5\n")
    t = ContactPointTable.from_csv(path, sides=None)
    assert t.frames == ("foot",) and t.area_factors[0] == 0.5
    path.write_text("segment,x_m\nfoot,0.1\n")
    with pytest.raises(ValueError, match="y_m"):
        ContactPointTable.from_csv(path)
    path.write_text("segment,x_m,y_m\nfoot,abc,0\n")
    with pytest.raises(ValueError, match="row 1"):
        ContactPointTable.from_csv(path)


def test_area_factor_scales_normal_force():
    model = block_model()
    table = ContactPointTable(
        ("foot", "foot"), np.array([[0, 0, 0], [0.1, 0, 0]]), np.array([1.0, 0.25])
    )
    cm = ContactModel(model, table, ContactParams(area_factor=2.0))
    pos, vel = _state([-0.003, -0.003])
    fn = normal_forces(cm, pos, vel)
    assert fn[1] == pytest.approx(0.25 * fn[0])
    assert fn[0] == pytest.approx(2.0 * 1.5e5 * 0.003**1.5)


def test_duplicate_frame_name_prefers_body_frame():
    model = block_model()
    jid = model.getFrameId("foot")
    parent_joint = model.frames[jid].parentJoint
    shifted = pin.SE3(np.eye(3), np.array([0.0, 0.5, 0.0]))
    model.addFrame(pin.Frame("pad", parent_joint, shifted, pin.FrameType.JOINT))
    model.addFrame(pin.Frame("pad", parent_joint, pin.SE3.Identity(), pin.FrameType.BODY))
    cm = ContactModel(model, [("pad", (0.0, 0.0))], ContactParams())
    pos, _ = contact_points_state(cm, model, model.createData(), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(pos[0], 0.0, atol=1e-15)
    np.testing.assert_array_equal(cm.indices("pad"), [0])
