"""``histmuscle export-osim``: the written model holds the simulator's tables (read back with
the project's ``.osim`` reader, no OpenSim), and a bad ``--out`` is a clean error."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from histmuscle.cli import main
from histmuscle.io.osim import read_osim_muscles
from histmuscle.model.body import load_body
from histmuscle.model.osim_export import export_osim
from histmuscle.model.paths import load_muscle_table
from histmuscle.muscles import params as mp


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    return export_osim(tmp_path_factory.mktemp("osim") / "jumper.osim")


def test_muscles_and_fixed_points_round_trip(written):
    table = load_muscle_table()
    osim = read_osim_muscles(written)
    assert osim.names == table.names
    for i, name in enumerate(table.names):
        m = osim[name]
        assert m.type == "Thelen2003Muscle"
        assert m.defaulted == ()
        assert m.max_isometric_force == table.fmax_N[i]
        assert m.optimal_fiber_length == table.l_opt_m[i]
        assert m.tendon_slack_length == table.tendon_slack_m[i]
        assert m.pennation_angle_at_optimal == table.pennation_rad[i]
        assert m.max_contraction_velocity == table.vmax_lopt_per_s[i]
        fixed = [(k, p) for k, p in enumerate(table.paths[i]) if p.coordinate is None]
        assert [(k, p.segment, p.position_m) for k, p in fixed] == [
            (p.index, p.body, p.location) for p in m.path_points
        ]
        moving = [(k, p.segment) for k, p in enumerate(table.paths[i]) if p.coordinate]
        assert [(u.index, u.body) for u in m.unsupported] == moving
        assert all(u.kind == "MovingPathPoint" for u in m.unsupported)
    assert len(osim.unsupported) > 0  # the quadriceps insertions move with the knee


def test_bodies_joints_and_coordinates(written):
    body = load_body()
    root = ET.parse(written).getroot()
    model = root.find("Model")
    bodies = {b.get("name"): b for b in model.iter("Body")}
    for jid in range(1, body.model.njoints):
        inertia = body.model.inertias[jid]
        link = next(
            f.name for f in body.model.frames if f.parentJoint == jid and f.type.name == "BODY"
        )
        b = bodies.pop(link)
        assert float(b.findtext("mass")) == inertia.mass
        assert np.array(b.findtext("mass_center").split(), float) == pytest.approx(inertia.lever)
        xx, yy, zz, xy, xz, yz = map(float, b.findtext("inertia").split())
        tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        assert tensor == pytest.approx(inertia.inertia, abs=1e-15)
    assert bodies == {}
    coords = [c.get("name") for c in model.iter("Coordinate")]
    assert sorted(coords) == sorted(body.coordinate_names)
    planar = model.find("JointSet/objects/PlanarJoint")
    assert [c.get("name") for c in planar.iter("Coordinate")] == [
        "trunk_rz",
        "trunk_tx",
        "trunk_ty",
    ]
    assert planar.findtext("socket_child_frame") == "/bodyset/trunk"
    assert model.findtext("gravity").split() == ["0.0", "-9.81", "0.0"]
    thelen = model.find("ForceSet/objects/Thelen2003Muscle")
    assert float(thelen.findtext("activation_time_constant")) == mp.DEFAULT_TAU_ACT_S
    assert float(thelen.findtext("FmaxTendonStrain")) == mp.DEFAULT_TENDON_STRAIN


def test_cli_writes_the_model(tmp_path, capsys):
    out = tmp_path / "sub" / "jumper.osim"
    assert (
        main(["export-osim", "--out", str(out), "--muscle-class", "DeGrooteFregly2016Muscle"]) == 0
    )
    assert str(out) in capsys.readouterr().out
    assert {m.type for m in read_osim_muscles(out)} == {"DeGrooteFregly2016Muscle"}


@pytest.mark.parametrize("where", ["under_a_file", "a_directory", "wrong_extension"])
def test_bad_out_is_a_clean_error(tmp_path, capsys, where):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir.osim").mkdir()
    out = {
        "under_a_file": tmp_path / "file" / "jumper.osim",
        "a_directory": tmp_path / "dir.osim",
        "wrong_extension": tmp_path / "jumper.xml",
    }[where]
    assert main(["export-osim", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("histmuscle export-osim: error:") and str(out) in err
    assert "Traceback" not in err
    assert not (tmp_path / "jumper.xml").exists()
