"""The multibody: a Pinocchio model of the planar jumper (or any URDF) and its helpers.

``load_body()`` builds ``urdf/jumper.urdf`` on a planar floating base (a
``pin.JointModelComposite`` of prismatic x, prismatic y and revolute z, named ``root_joint``),
so that nq = nv = 13 with coordinates ``trunk_tx, trunk_ty, trunk_rz`` followed by the ten leg
joints. Gravity is (0, -9.81, 0) m/s^2: the sagittal plane is x (forward) - y (up) and every
joint axis is +z (OpenSim convention, z to the subject's right).

The :class:`Body` is immutable (model parameters); state-dependent work goes into a
``pin.Data`` from :meth:`Body.new_data` (one per thread).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from histmuscle.resources import URDF_DIR

__all__ = ["GRAVITY", "Body", "load_body", "center_of_mass", "check_vector", "planar_root_joint"]

GRAVITY = np.array([0.0, -9.81, 0.0])
"""Gravitational acceleration, m/s^2 (world frame)."""

ROOT_JOINT_NAME = "root_joint"
ROOT_COORDINATES = ("trunk_tx", "trunk_ty", "trunk_rz")


def check_vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
    """``x`` as a float vector of length ``n``; ValueError naming the problem otherwise."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"{name} must be a vector of length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr))
        raise ValueError(f"{name} has non-finite entries at indices {bad.tolist()}")
    return arr


def planar_root_joint() -> pin.JointModelComposite:
    """Planar floating base: prismatic x, prismatic y, revolute z (nq = nv = 3)."""
    root = pin.JointModelComposite(pin.JointModelPX())
    root.addJoint(pin.JointModelPY())
    root.addJoint(pin.JointModelRZ())
    return root


@dataclass(frozen=True)
class Body:
    """A Pinocchio model with named velocity coordinates.

    ``coordinate_names[i]`` names ``v[i]`` (and ``q[i]``: all joints have nq == nv here).
    """

    model: pin.Model
    coordinate_names: tuple[str, ...]
    urdf_path: Path | None = None

    def __post_init__(self) -> None:
        if len(self.coordinate_names) != self.model.nv:
            raise ValueError(
                f"{len(self.coordinate_names)} coordinate names for nv = {self.model.nv}"
            )

    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of velocity coordinates."""
        return self.model.nv

    def frame_id(self, name: str) -> int:
        """Id of frame ``name``; KeyError listing the available frames if absent.

        A link and a joint may share a name (``midfoot_r``): the link (BODY) frame wins, then
        operational/fixed-joint frames, then the joint frame.
        """
        ft = pin.FrameType
        for ftype in (ft.BODY, ft.OP_FRAME, ft.FIXED_JOINT, ft.SENSOR, ft.JOINT):
            if self.model.existFrame(name, ftype):
                return int(self.model.getFrameId(name, ftype))
        names = sorted({f.name for f in self.model.frames})
        raise KeyError(f"no frame {name!r} in the model; available: {', '.join(names)}")

    def joint_id(self, name: str) -> int:
        """Id of joint ``name``; KeyError listing the joints if absent."""
        if not self.model.existJointName(name):
            raise KeyError(f"no joint {name!r}; available: {', '.join(self.model.names[1:])}")
        return int(self.model.getJointId(name))

    def coordinate_index(self, name: str) -> int:
        """Index of coordinate ``name`` in q and v; KeyError listing names if absent."""
        try:
            return self.coordinate_names.index(name)
        except ValueError:
            raise KeyError(
                f"no coordinate {name!r}; available: {', '.join(self.coordinate_names)}"
            ) from None

    def new_data(self) -> pin.Data:
        """Fresh workspace for the algorithms (one per thread)."""
        return self.model.createData()

    def total_mass(self) -> float:
        """Sum of the link masses, kg."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def neutral(self) -> np.ndarray:
        """Neutral configuration (all zeros for the jumper), shape (nq,)."""
        return pin.neutral(self.model)


def _coordinate_names(model: pin.Model, root_names: tuple[str, ...]) -> tuple[str, ...]:
    names: list[str] = []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if model.names[jid] == ROOT_JOINT_NAME and joint.nv == len(root_names):
            names.extend(root_names)
        elif joint.nv == 1:
            names.append(model.names[jid])
        else:
            names.extend(f"{model.names[jid]}_{k}" for k in range(joint.nv))
    return tuple(names)


_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def check_urdf_inertias(path: str | Path) -> None:
    """ValueError naming the file and the link unless every ``<inertial>`` of the URDF at
    ``path`` has a finite positive mass and a finite positive-definite inertia matrix (urdfdom,
    which Pinocchio uses, only prints a message for an unreadable mass and drops the link's
    inertia)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"URDF {path} is not valid XML: {exc}") from None
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"URDF {path}: link {link.get('name')!r}"
        mass_el = inertial.find("mass")
        text = None if mass_el is None else mass_el.get("value")
        if text is None:
            raise ValueError(f"{where}: <inertial> has no <mass value=...>")
        mass = _number(text)
        if not (math.isfinite(mass) and mass > 0):
            raise ValueError(f"{where}: mass {text!r} must be a positive finite number (kg)")
        inertia_el = inertial.find("inertia")
        if inertia_el is None:
            raise ValueError(f"{where}: <inertial> has no <inertia>")
        values = {k: _number(inertia_el.get(k)) for k in _INERTIA_KEYS}
        bad = [k for k, v in values.items() if not math.isfinite(v)]
        if bad:
            shown = {k: inertia_el.get(k) for k in bad}
            raise ValueError(f"{where}: inertia {shown} must be finite numbers (kg m^2)")
        xx, xy, xz, yy, yz, zz = (values[k] for k in _INERTIA_KEYS)
        matrix = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        if np.linalg.eigvalsh(matrix).min() <= 0:
            raise ValueError(f"{where}: inertia matrix {values} is not positive definite (kg m^2)")


def _number(text: str | None) -> float:
    try:
        return float(text) if text is not None else math.nan
    except ValueError:
        return math.nan


def load_body(urdf_path: str | Path | None = None, planar_base: bool = True) -> Body:
    """Build the Body from a URDF (default: the repository's ``urdf/jumper.urdf``).

    With ``planar_base`` the root link gets the PX-PY-RZ composite joint named
    ``root_joint`` (coordinates ``trunk_tx, trunk_ty, trunk_rz``); otherwise the root is
    fixed. Gravity is set to (0, -9.81, 0) m/s^2. A missing or unparsable file raises
    FileNotFoundError / ValueError naming it, and so does a link whose mass or inertia is
    not physical (:func:`check_urdf_inertias`).
    """
    path = Path(urdf_path) if urdf_path is not None else URDF_DIR / "jumper.urdf"
    if not path.is_file():
        raise FileNotFoundError(f"URDF file not found: {path}")
    check_urdf_inertias(path)
    try:
        if planar_base:
            model = pin.buildModelFromUrdf(str(path), planar_root_joint(), ROOT_JOINT_NAME)
        else:
            model = pin.buildModelFromUrdf(str(path))
    except Exception as exc:  # pinocchio raises ValueError/RuntimeError on bad XML
        raise ValueError(f"could not build a model from URDF {path}: {exc}") from exc
    model.gravity.linear = GRAVITY.copy()
    return Body(model, _coordinate_names(model, ROOT_COORDINATES), path)


def center_of_mass(
    body: Body, data: pin.Data, q: np.ndarray, v: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Whole-body centre of mass (3,), m, and its velocity (3,), m/s (zeros if ``v`` is None)."""
    q = check_vector(q, body.nq, "q")
    if v is None:
        com = pin.centerOfMass(body.model, data, q)
        return np.array(com), np.zeros(3)
    v = check_vector(v, body.nv, "v")
    com = pin.centerOfMass(body.model, data, q, v)
    return np.array(com), np.array(data.vcom[0])
