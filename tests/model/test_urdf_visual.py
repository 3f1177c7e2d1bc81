"""The jumper URDF's visual boxes: one per link, the uniform box of the link's mass and
inertia, and no effect on the dynamics (the model without them is the same)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from histmuscle.model.body import load_body
from histmuscle.resources import URDF_DIR

URDF = URDF_DIR / "jumper.urdf"


@pytest.fixture(scope="module")
def bodies(tmp_path_factory):
    tree = ET.parse(URDF)
    for link in tree.getroot().iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    bare = tmp_path_factory.mktemp("urdf") / "jumper_without_visuals.urdf"
    tree.write(bare)
    return load_body(URDF), load_body(bare)


def test_every_link_has_one_box():
    links = list(ET.parse(URDF).getroot().iter("link"))
    assert len(links) == 11
    for link in links:
        (visual,) = link.findall("visual")
        assert visual.find("geometry/box") is not None, link.get("name")


def test_dynamics_unchanged_by_the_visuals(bodies):
    with_vis, bare = bodies
    a, b = with_vis.model, bare.model
    assert with_vis.coordinate_names == bare.coordinate_names
    assert list(a.names) == list(b.names)
    for i in range(a.njoints):
        assert a.inertias[i].mass == b.inertias[i].mass
        np.testing.assert_array_equal(a.inertias[i].lever, b.inertias[i].lever)
        np.testing.assert_array_equal(a.inertias[i].inertia, b.inertias[i].inertia)
        assert a.jointPlacements[i] == b.jointPlacements[i]
    np.testing.assert_array_equal(a.lowerPositionLimit, b.lowerPositionLimit)
    np.testing.assert_array_equal(a.upperPositionLimit, b.upperPositionLimit)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-0.5, 0.5, a.nq)
        v = rng.uniform(-1, 1, a.nv)
        tau = rng.uniform(-50, 50, a.nv)
        qa = pin.aba(a, a.createData(), q, v, tau)
        qb = pin.aba(b, b.createData(), q, v, tau)
        np.testing.assert_array_equal(qa, qb)


def test_boxes_carry_the_link_inertia(bodies):
    """Each box, as a uniform solid of the link's mass, has the link's inertia about its COM
    (to the 6 digits of the box sizes; the toes' flat box is thickened to 1 cm)."""
    body = bodies[0]
    geom = pin.buildGeomFromUrdf(body.model, str(URDF), pin.GeometryType.VISUAL)
    assert len(geom.geometryObjects) == 11
    for obj in geom.geometryObjects:
        inertia = body.model.inertias[obj.parentJoint]
        np.testing.assert_allclose(obj.placement.translation, inertia.lever, atol=1e-8)
        a, b, c = 2 * np.asarray(obj.geometry.halfSide)
        m = inertia.mass
        local = np.diag([m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b)]) / 12
        rot = obj.placement.rotation
        tol = 5e-5 * m if obj.name.startswith("toes") else 2e-6
        np.testing.assert_allclose(rot @ local @ rot.T, inertia.inertia, atol=tol, err_msg=obj.name)
