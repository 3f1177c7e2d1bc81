"""The symbolic planar model against Pinocchio (and contact.py) on random states."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from histmuscle.model.body import Body, load_body
from histmuscle.model.contact import (
    ContactModel,
    ContactParams,
    ContactPointTable,
    contact_dynamics,
    contact_points_state,
)
from histmuscle.model.symbolic_body import SymbolicBody
from histmuscle.resources import DATA_DIR

N_STATES = 20
RTOL = 1e-9


def rel_err(x, ref) -> float:
    """max |x - ref| over max(max |ref|, 1): relative for large values, absolute near 0."""
    x = np.asarray(x, dtype=float)
    ref = np.asarray(ref, dtype=float)
    return float(np.max(np.abs(x - ref)) / max(float(np.max(np.abs(ref))), 1.0))


@pytest.fixture(scope="module")
def body() -> Body:
    return load_body()


@pytest.fixture(scope="module")
def sb(body: Body) -> SymbolicBody:
    return SymbolicBody(body)


@pytest.fixture(scope="module")
def contact(body: Body) -> ContactModel:
    table = ContactPointTable.from_csv(DATA_DIR / "jumper_contact_points.csv")
    return ContactModel(body.model, table, ContactParams.default())


def random_states(body: Body, seed: int, n: int = N_STATES):
    """(q, v, a) within the joint limits, root anywhere near standing."""
    rng = np.random.default_rng(seed)
    model = body.model
    lo = np.array(model.lowerPositionLimit, dtype=float)
    hi = np.array(model.upperPositionLimit, dtype=float)
    lo[:3] = (-0.5, 0.8, -1.0)
    hi[:3] = (0.5, 1.2, 1.0)
    for _ in range(n):
        yield rng.uniform(lo, hi), rng.normal(0.0, 3.0, model.nv), rng.normal(0.0, 20.0, model.nv)


def test_rnea_crba_nle_com(body: Body, sb: SymbolicBody) -> None:
    model, data = body.model, body.new_data()
    worst = {}
    for q, v, a in random_states(body, 1):
        tau = np.array(sb.rnea(q, v, a)).ravel()
        errs = {"rnea": rel_err(tau, pin.rnea(model, data, q, v, a))}
        mp = pin.crba(model, data, q)
        mp = np.triu(mp) + np.triu(mp, 1).T
        errs["crba"] = rel_err(sb.mass_matrix(q), mp)
        errs["nle"] = rel_err(
            np.array(sb.nonlinear_effects(q, v)).ravel(), pin.nonLinearEffects(model, data, q, v)
        )
        errs["gravity"] = rel_err(
            np.array(sb.gravity_torques(q)).ravel(), pin.computeGeneralizedGravity(model, data, q)
        )
        com = pin.centerOfMass(model, data, q, v)
        errs["com"] = rel_err(np.array(sb.center_of_mass(q)).ravel(), com)
        errs["vcom"] = rel_err(np.array(sb.center_of_mass_velocity(q, v)).ravel(), data.vcom[0])
        for k, e in errs.items():
            worst[k] = max(worst.get(k, 0.0), e)
    print("max relative errors vs Pinocchio:", worst)
    assert all(e < RTOL for e in worst.values()), worst


def test_forward_dynamics_matches_aba(body: Body, sb: SymbolicBody) -> None:
    model, data = body.model, body.new_data()
    rng = np.random.default_rng(7)
    for q, v, _ in random_states(body, 2, n=10):
        tau = rng.normal(0.0, 50.0, model.nv)
        mass = np.array(sb.mass_matrix(q))
        h = np.array(sb.nonlinear_effects(q, v)).ravel()
        qdd = np.linalg.solve(mass, tau - h)
        ref = pin.aba(model, data, q, v, tau)
        assert rel_err(qdd, ref) < RTOL
        assert rel_err(np.array(sb.forward_dynamics(q, v, tau)).ravel(), ref) < RTOL


def test_frame_and_joint_placements(body: Body, sb: SymbolicBody) -> None:
    model, data = body.model, body.new_data()
    rng = np.random.default_rng(3)
    for q, v, _ in random_states(body, 3):
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        ang, pos = sb.frame_kinematics(q)
        ang, pos = np.array(ang).ravel(), np.array(pos)
        jang, jpos = sb.forward_kinematics(q)
        jang, jpos = np.array(jang).ravel(), np.array(jpos)
        for fid, frame in enumerate(model.frames):
            omf = data.oMf[fid]
            assert rel_err(pos[fid], omf.translation) < RTOL, frame.name
            rot = omf.rotation
            assert abs(np.cos(ang[fid]) - rot[0, 0]) < 1e-12
            assert abs(np.sin(ang[fid]) - rot[1, 0]) < 1e-12
            local = rng.normal(0.0, 0.1, 3)
            p = np.array(sb.frame_position(fid, q, local)).ravel()
            assert rel_err(p, omf.act(local)) < RTOL
            vel = pin.getFrameVelocity(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            v_ref = vel.linear + np.cross(vel.angular, omf.rotation @ local)
            v_sym = np.array(sb.frame_velocity(fid, q, v, local)).ravel()
            assert rel_err(v_sym, v_ref) < RTOL, frame.name
        toes = body.frame_id("toes_r")
        assert (
            rel_err(np.array(sb.frame_position("toes_r", q)).ravel(), data.oMf[toes].translation)
            < RTOL
        )
        assert abs(float(sb.frame_angle("toes_r", q)) - ang[toes]) < 1e-15
        for jid in range(1, model.njoints):
            assert rel_err(jpos[jid - 1], data.oMi[jid].translation) < RTOL
            assert abs(np.cos(jang[jid - 1]) - data.oMi[jid].rotation[0, 0]) < 1e-12


def test_contact_points_forces_generalised(
    body: Body, sb: SymbolicBody, contact: ContactModel
) -> None:
    model, data = body.model, body.new_data()
    cf = sb.contact_functions(contact)
    rng = np.random.default_rng(4)
    worst = [0.0, 0.0, 0.0, 0.0]
    n_loaded = 0
    for q, v, _ in random_states(body, 4):
        q[:3] = (rng.uniform(-0.3, 0.3), 0.0, rng.uniform(-0.3, 0.3))
        v *= 0.1
        pos0, _ = contact_points_state(contact, model, data, q, v)
        q[1] = -pos0[:, 1].min() - rng.uniform(-0.002, 0.01)  # lowest point 2 mm up .. 10 down
        ref = contact_dynamics(contact, model, data, q, v)
        pos, vel = cf.points(q, v)
        forces, tau = cf.forces(q, v)
        n_loaded += int(np.any(ref.forces[:, 1] > 0))
        for i, (x, r) in enumerate(
            [
                (pos, ref.positions),
                (vel, ref.velocities),
                (forces, ref.forces),
                (np.array(tau).ravel(), ref.generalized),
            ]
        ):
            worst[i] = max(worst[i], rel_err(x, r))
        tau_given = np.array(cf.generalized(q, ref.forces)).ravel()
        assert rel_err(tau_given, ref.generalized) < RTOL
    print("contact max relative errors (pos, vel, forces, J^T f):", worst)
    assert n_loaded >= N_STATES // 2
    assert max(worst) < RTOL, worst


def test_contact_derivatives_finite_in_flight_and_at_rest(
    body: Body, sb: SymbolicBody, contact: ContactModel
) -> None:
    import casadi as ca

    cf = sb.contact_functions(contact)
    q, v = ca.SX.sym("q", body.nq), ca.SX.sym("v", body.nv)
    tau = cf.forces(q, v)[1]
    jac = ca.Function("j", [q, v], [ca.jacobian(tau, ca.vertcat(q, v))])
    q0 = np.zeros(body.nq)
    q0[1] = 2.0  # all elements far above the ground
    assert np.all(np.isfinite(np.array(jac(q0, np.zeros(body.nv)))))
    q0[1] = 0.9  # standing-ish height: some elements penetrate; zero slip velocity
    assert np.all(np.isfinite(np.array(jac(q0, np.zeros(body.nv)))))


def _composite_test_model() -> Body:
    """A planar chain with rotated/offset placements inside and outside a composite root."""
    model = pin.Model()
    model.gravity.linear = np.array([0.3, -9.81, 0.0])
    root = pin.JointModelComposite(pin.JointModelPY())
    root.addJoint(pin.JointModelRZ(), pin.SE3(pin.utils.rotate("z", 0.4), np.array([0.1, 0, 0])))
    root.addJoint(pin.JointModelPX(), pin.SE3(pin.utils.rotate("z", -0.2), np.array([0, 0.2, 0])))
    j1 = model.addJoint(
        0, root, pin.SE3(pin.utils.rotate("z", 0.3), np.array([1.0, 2.0, 0.5])), "root"
    )
    inertia = pin.Inertia(2.0, np.array([0.1, -0.2, 0.05]), np.diag([0.1, 0.2, 0.3]))
    model.appendBodyToJoint(j1, inertia, pin.SE3.Identity())
    j2 = model.addJoint(
        j1, pin.JointModelRZ(), pin.SE3(pin.utils.rotate("z", 1.1), np.array([0.3, -0.4, 0.1])), "a"
    )
    model.appendBodyToJoint(
        j2,
        pin.Inertia(1.5, np.array([0.2, 0.1, 0.0]), np.diag([0.05, 0.06, 0.07])),
        pin.SE3.Identity(),
    )
    j3 = model.addJoint(
        j2, pin.JointModelPY(), pin.SE3(pin.utils.rotate("z", -0.7), np.array([0.5, 0.0, 0.0])), "b"
    )
    model.appendBodyToJoint(
        j3,
        pin.Inertia(0.7, np.array([0.0, 0.3, 0.0]), np.diag([0.01, 0.02, 0.03])),
        pin.SE3.Identity(),
    )
    model.addFrame(
        pin.Frame(
            "tip",
            j3,
            pin.SE3(pin.utils.rotate("z", 0.5), np.array([0.1, 0.2, 0.3])),
            pin.FrameType.OP_FRAME,
        )
    )
    return Body(model, ("y", "rz", "x", "a", "b"))


def test_general_planar_tree_with_placements() -> None:
    body = _composite_test_model()
    model, data = body.model, body.new_data()
    sb = SymbolicBody(body)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q, v, a = rng.normal(size=5), rng.normal(size=5), rng.normal(size=5)
        assert rel_err(np.array(sb.rnea(q, v, a)).ravel(), pin.rnea(model, data, q, v, a)) < RTOL
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        fid = model.getFrameId("tip")
        assert (
            rel_err(np.array(sb.frame_position(fid, q)).ravel(), data.oMf[fid].translation) < RTOL
        )
        vel = pin.getFrameVelocity(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        assert rel_err(np.array(sb.frame_velocity(fid, q, v)).ravel(), vel.linear) < RTOL
        ang = float(sb.frame_angle(fid, q))
        assert abs(np.sin(ang) - data.oMf[fid].rotation[1, 0]) < 1e-12
        assert (
            rel_err(np.array(sb.center_of_mass(q)).ravel(), pin.centerOfMass(model, data, q)) < RTOL
        )


def test_unsupported_joint_raises() -> None:
    model = pin.Model()
    model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "tilt")
    with pytest.raises(ValueError, match="JointModelRX is not supported"):
        SymbolicBody(Body(model, ("tilt",)))
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), pin.SE3(pin.utils.rotate("x", 0.1), np.zeros(3)), "z")
    with pytest.raises(ValueError, match="not about z"):
        SymbolicBody(Body(model, ("z",)))


def test_mtu_lengths_and_velocities_match_the_path_module(body: Body, sb: SymbolicBody) -> None:
    """The symbolic MTU lengths (knee splines in the truncated-power basis) and their forward
    derivative equal the path module's piecewise evaluation: random states, and both knees
    swept over their range and through the three knots 0-0.35 mrad apart (the largest jumps
    of the third derivative, ~8e3 m/rad^3)."""
    from histmuscle.model.paths import MusclePaths, load_muscle_table, mtu_lengths_and_velocities

    paths = MusclePaths(body, load_muscle_table())
    q, v = sb.q_symbol, sb.v_symbol
    L = sb.mtu_lengths(paths)
    f = ca.Function("L", [q, v], [L, ca.jtimes(L, q, v)])
    data = body.new_data()
    knees = sorted({int(i) for i in paths.moving_q})
    states = [(qq, vv) for qq, vv, _ in random_states(body, 7)]
    for th in np.r_[np.linspace(-2.2, 0.3, 41), np.linspace(-2e-4, 6e-4, 17)]:
        qq, vv = states[0][0].copy(), np.full(body.nv, 2.0)
        qq[knees] = th
        states.append((qq, vv))
    worst_l = worst_v = 0.0
    for qq, vv in states:
        ref_l, ref_v = mtu_lengths_and_velocities(paths, data, qq, vv)
        got_l, got_v = (np.asarray(x).ravel() for x in f(qq, vv))
        worst_l = max(worst_l, float(np.max(np.abs(got_l - ref_l))))
        worst_v = max(worst_v, float(np.max(np.abs(got_v - ref_v))))
    assert worst_l < 1e-12 and worst_v < 1e-11, (worst_l, worst_v)


def test_a_spline_that_is_not_c2_is_refused() -> None:
    """The truncated-power basis is exact only for twice continuously differentiable splines."""
    from histmuscle.model.symbolic_body import _spline_expr, _truncated_powers

    th = ca.SX.sym("th")
    knots = np.array([0.0, 1.0, 2.0])
    c2 = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])  # a straight line
    _spline_expr(_truncated_powers(th, knots), knots, c2)
    kink = c2.copy()
    kink[1, 1] = 2.0  # the slope jumps at the middle knot
    with pytest.raises(ValueError, match="twice continuously"):
        _spline_expr(_truncated_powers(th, knots), knots, kink)
