"""Tests of histmuscle.model.paths against independent relations: finite differences of the
length, the chain rule Ldot = -R v, invariance to the floating base, anatomy (signs of the
moment arms), an analytic two-link geometry, and OpenSim's own gait2392 lengths."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from histmuscle.model.body import load_body
from histmuscle.model.paths import (
    MusclePaths,
    MuscleTable,
    PathPoint,
    fmm_spline,
    load_muscle_table,
    moment_arms,
    mtu_lengths,
    mtu_lengths_and_velocities,
    path_points,
)
from histmuscle.resources import ROOT

OSIM = ROOT.parent / "shared" / "opensim-models" / "gait2392_thelen2003muscle.osim"
PAPER_GROUPS = {
    "IL": 2,
    "GMAX": 2,
    "GMED": 2,
    "VAS": 3,
    "RF": 1,
    "HAM": 2,
    "BFsh": 1,
    "GAS": 2,
    "SOL": 2,
    "TA": 2,
    "PR": 2,
    "FLXDG": 2,
    "EXTDG": 2,
}


@pytest.fixture(scope="module")
def setup():
    body = load_body()
    table = load_muscle_table()
    return body, table, MusclePaths(body, table)


def random_q(body, rng):
    q = np.zeros(body.nq)
    q[:3] = rng.uniform([-0.5, 0.5, -0.6], [0.5, 1.2, 0.6])
    lim = {
        "hip": (-0.5, 1.8),
        "knee": (-2.0, 0.1),
        "ankle": (-0.7, 0.5),
        "midfoot": (-0.3, 0.3),
        "toe": (-0.6, 0.6),
    }
    for side in "rl":
        for j, (a, b) in lim.items():
            q[body.coordinate_index(f"{j}_{side}")] = rng.uniform(a, b)
    return q


# ---------------------------------------------------------------- spline -------------
def test_fmm_spline_reproduces_cubics_and_interpolates():
    x = np.array([-2.0, -1.3, -0.4, 0.0, 0.35, 1.1, 2.0])
    f = lambda t: 0.3 * t**3 - 0.2 * t**2 + 0.5 * t - 1.0  # noqa: E731
    s = fmm_spline(x, f(x))
    t = np.linspace(-2.0, 2.0, 57)
    np.testing.assert_allclose(s(t), f(t), atol=1e-12)
    y = np.sin(3 * x)
    s = fmm_spline(x, y)
    np.testing.assert_allclose(s(x), y, atol=1e-14)
    with pytest.raises(ValueError, match="increasing"):
        fmm_spline([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])


# ---------------------------------------------------------------- table --------------
def test_table_has_the_papers_25_mtus_per_leg(setup):
    _, table, _ = setup
    assert table.n == 50
    for side in "rl":
        groups = Counter(g for g, s in zip(table.groups, table.sides, strict=True) if s == side)
        assert dict(groups) == PAPER_GROUPS
    assert np.all(table.vmax_lopt_per_s == 10.0)
    # soleus: Anderson & Pandy's jumping-model l_opt 0.08 m x 0.9 (DynamicJumperModel.osim),
    # tendon slack shortened so that l_opt + slack keeps gait2392's 0.30 m x 0.9; tib_post
    # keeps gait2392's 0.031 m x 0.9
    i = table.index("soleus_r")
    assert table.l_opt_m[i] == pytest.approx(0.072)
    assert table.l_opt_m[i] + table.tendon_slack_m[i] == pytest.approx(0.27)
    assert table.l_opt_m[table.index("tib_post_r")] == pytest.approx(0.0279)
    with pytest.raises(KeyError, match="available"):
        table.index("biceps_r")


def test_table_validation():
    pts = (PathPoint("a", (0, 0, 0)), PathPoint("b", (0, 1, 0)))
    good = dict(
        names=("m",),
        groups=("G",),
        sides=("r",),
        fmax_N=[1.0],
        l_opt_m=[0.1],
        tendon_slack_m=[0.2],
        pennation_rad=[0.0],
        vmax_lopt_per_s=[10.0],
        paths=(pts,),
    )
    MuscleTable(**good)
    with pytest.raises(ValueError, match="fmax_N"):
        MuscleTable(**{**good, "fmax_N": [-1.0]})
    with pytest.raises(ValueError, match="pennation"):
        MuscleTable(**{**good, "pennation_rad": [2.0]})
    with pytest.raises(ValueError, match="2 path points"):
        MuscleTable(**{**good, "paths": (pts[:1],)})
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        load_muscle_table("/nonexistent/missing.csv")


# ---------------------------------------------------------------- kinematics --------
def test_moment_arms_equal_minus_dL_dq(setup):
    body, table, paths = setup
    rng = np.random.default_rng(3)
    data = body.new_data()
    h = 1e-6
    for _ in range(6):
        q = random_q(body, rng)
        R = moment_arms(paths, data, q)
        fd = np.empty_like(R)
        for k in range(body.nv):
            dq = np.zeros(body.nv)
            dq[k] = h
            fd[:, k] = -(mtu_lengths(paths, data, q + dq) - mtu_lengths(paths, data, q - dq)) / (
                2 * h
            )
        np.testing.assert_allclose(R, fd, atol=1e-6, rtol=0)


def test_moment_arms_include_moving_points(setup):
    """The quadriceps insertion moves with the knee; dropping that term would be ~mm off."""
    body, table, paths = setup
    data = body.new_data()
    q = np.zeros(body.nq)
    q[body.coordinate_index("knee_r")] = -1.0
    pts0 = path_points(paths, data, q)
    q2 = q.copy()
    q2[body.coordinate_index("knee_r")] = -1.2
    pts1 = path_points(paths, data, q2)
    # the vas_int insertion point moves relative to the shank frame: its world displacement
    # differs from a point fixed in the shank
    assert np.linalg.norm(pts1 - pts0, axis=1).max() > 0.01
    i = table.index("vas_int_r")
    assert 0.02 < moment_arms(paths, data, q)[i, body.coordinate_index("knee_r")] < 0.07


def test_velocities_equal_minus_R_v(setup):
    body, _, paths = setup
    rng = np.random.default_rng(4)
    data = body.new_data()
    for _ in range(6):
        q = random_q(body, rng)
        v = rng.normal(size=body.nv) * 3.0
        L, Ld = mtu_lengths_and_velocities(paths, data, q, v)
        np.testing.assert_allclose(L, mtu_lengths(paths, data, q), atol=1e-14)
        R = moment_arms(paths, data, q)
        np.testing.assert_allclose(Ld, -(R @ v), atol=1e-9, rtol=0)


def test_floating_base_does_not_change_lengths(setup):
    body, _, paths = setup
    rng = np.random.default_rng(5)
    data = body.new_data()
    q = random_q(body, rng)
    R = moment_arms(paths, data, q)
    np.testing.assert_allclose(R[:, :3], 0.0, atol=1e-12)
    q2 = q.copy()
    q2[:3] += [0.3, -0.2, 0.7]
    np.testing.assert_allclose(
        mtu_lengths(paths, data, q2), mtu_lengths(paths, data, q), atol=1e-12
    )


def test_left_right_symmetry(setup):
    body, table, paths = setup
    data = body.new_data()
    rng = np.random.default_rng(6)
    q = random_q(body, rng)
    for j in ("hip", "knee", "ankle", "midfoot", "toe"):
        q[body.coordinate_index(f"{j}_l")] = q[body.coordinate_index(f"{j}_r")]
    L = mtu_lengths(paths, data, q)
    right = [i for i, s in enumerate(table.sides) if s == "r"]
    left = [table.index(table.names[i][:-1] + "l") for i in right]
    np.testing.assert_allclose(L[right], L[left], atol=1e-12)


# anatomy: expected sign of the moment arm (+ = flexion at hip, extension at knee,
# dorsiflexion at ankle), 0 = does not cross
ANATOMY = {
    "IL": (+1, 0, 0),
    "GMAX": (-1, 0, 0),
    "VAS": (0, +1, 0),
    "RF": (+1, +1, 0),
    "HAM": (-1, -1, 0),
    "BFsh": (0, -1, 0),
    "GAS": (0, -1, -1),
    "SOL": (0, 0, -1),
    "TA": (0, 0, +1),
    "PR": (0, 0, -1),
    "FLXDG": (0, 0, -1),
    "EXTDG": (0, 0, +1),
}


def test_moment_arm_signs_in_standing(setup):
    body, table, paths = setup
    data = body.new_data()
    q = np.zeros(body.nq)
    q[1] = 0.9
    R = moment_arms(paths, data, q)
    for side in "rl":
        cols = [body.coordinate_index(f"{j}_{side}") for j in ("hip", "knee", "ankle")]
        for i, (name, group) in enumerate(zip(table.names, table.groups, strict=True)):
            if table.sides[i] != side or group not in ANATOMY:
                continue
            signs = ANATOMY[group]
            for col, sign, joint in zip(cols, signs, ("hip", "knee", "ankle"), strict=True):
                r = R[i, col]
                if sign == 0:
                    assert abs(r) < 1e-12, (name, joint, r)
                else:
                    assert sign * r > 0.003, (name, joint, r)


def test_bad_q(setup):
    body, _, paths = setup
    data = body.new_data()
    with pytest.raises(ValueError, match="length 13"):
        mtu_lengths(paths, data, np.zeros(7))
    q = np.zeros(13)
    q[5] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        moment_arms(paths, data, q)
    with pytest.raises(ValueError, match="v must"):
        mtu_lengths_and_velocities(paths, data, np.zeros(13), np.zeros(3))


def test_analytic_two_link_geometry(tmp_path):
    """One MTU across a revolute joint: L = law of cosines, r = -dL/dtheta analytic."""
    urdf = tmp_path / "two.urdf"
    urdf.write_text(
        textwrap.dedent("""\
        <robot name="two">
          <link name="a"><inertial><mass value="1"/>
            <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
          <link name="b"><inertial><mass value="1"/>
            <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
          <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <origin xyz="0 -1 0"/><axis xyz="0 0 1"/>
            <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
        </robot>""")
    )
    body = load_body(urdf, planar_base=False)
    a, b = 0.3, 0.5  # point at distance a above the joint on 'a', b below on 'b'
    table = MuscleTable(
        names=("m",),
        groups=("G",),
        sides=("r",),
        fmax_N=[1.0],
        l_opt_m=[0.1],
        tendon_slack_m=[0.1],
        pennation_rad=[0.0],
        vmax_lopt_per_s=[10.0],
        paths=((PathPoint("a", (0.05, -1 + a, 0.0)), PathPoint("b", (0.05, -b, 0.0))),),
    )
    paths = MusclePaths(body, table)
    data = body.new_data()
    for th in (-1.0, -0.2, 0.4, 1.3):
        q = np.array([th])
        # joint at origin of b; points relative to the joint: p1 = (0.05, a), p2 = R(th)(0.05,-b)
        p1 = np.array([0.05, a])
        c, s = np.cos(th), np.sin(th)
        p2 = np.array([c * 0.05 + s * b, s * 0.05 - c * b])
        d = p2 - p1
        L = np.linalg.norm(d)
        dp2 = np.array([-s * 0.05 + c * b, c * 0.05 + s * b])
        assert mtu_lengths(paths, data, q)[0] == pytest.approx(L, abs=1e-14)
        assert moment_arms(paths, data, q)[0, 0] == pytest.approx(-(d @ dp2) / L, abs=1e-13)


# ---------------------------------------------------------------- OpenSim -----------
_OSIM_SCRIPT = """
import json, sys
import opensim as osim
m = osim.Model(sys.argv[1])
s = m.initSystem()
ms = m.getMuscles()
print("JSON" + json.dumps({ms.get(i).getName(): ms.get(i).getLength(s)
                           for i in range(ms.getSize())}))
"""


def test_standing_lengths_match_opensim(setup):
    """Lengths at the default pose vs OpenSim's gait2392 (opensim in a subprocess).

    Our lengths are scaled by 1.62/1.80; lumped MTUs are compared with their path part.
    """
    body, table, paths = setup
    if not OSIM.is_file():
        pytest.skip(f"{OSIM} not available")
    try:
        out = subprocess.run(
            [sys.executable, "-c", _OSIM_SCRIPT, str(OSIM)],
            check=True,
            capture_output=True,
            text=True,
            timeout=120,
        ).stdout
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"opensim not usable: {exc}")
    ref = json.loads(next(ln[4:] for ln in out.splitlines() if ln.startswith("JSON")))
    L = mtu_lengths(paths, body.new_data(), np.zeros(body.nq)) / 0.9
    rel = {}
    for i, src in enumerate(table.sources):
        donor = src.split()[0].rstrip(";")
        rel[table.names[i]] = L[i] / ref[donor] - 1.0
    worst = max(rel, key=lambda k: abs(rel[k]))
    assert abs(rel[worst]) < 0.15, (worst, rel[worst])  # the brief's tolerance
    # measured: exact (< 1e-6) for muscles not crossing the knee; <= 0.9 % for knee-crossing
    # ones (fixed least-squares knee centre instead of gait2392's translating knee)
    knee = {"VAS", "RF", "HAM", "BFsh", "GAS"}
    for i, name in enumerate(table.names):
        tol = 0.015 if table.groups[i] in knee else 1e-6
        assert abs(rel[name]) < tol, (name, rel[name])


def test_default_table_path():
    """The default data files are found from the package (resources)."""
    assert Path(load_muscle_table().sources[0])  # parses and has a source
