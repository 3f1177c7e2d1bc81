"""Write an OpenSim 4 model file (``.osim``) as XML text, without OpenSim.

The model is described by plain records (:class:`~histmuscle.io.osim.OsimBody` and
:class:`~histmuscle.io.osim.OsimCoordinate`, as the reader gives them, :class:`OsimJointSpec`,
:class:`OsimMuscleSpec`) and written by :func:`write_osim_model` in the layout OpenSim 4.x
reads (``OpenSimDocument Version="40000"``; sockets name frames by component path, e.g.
``/bodyset/thigh_r``)::

    <Model>  gravity, credits
      BodySet    Body: mass, mass_center, inertia [Ixx Iyy Izz Ixy Ixz Iyz] about the COM
      JointSet   PlanarJoint (coordinates rz, tx, ty) or PinJoint (rotation about z),
                 parent side through a PhysicalOffsetFrame at the joint location,
                 child side the child body's own frame
      ForceSet   one muscle per MTU (Thelen2003Muscle or DeGrooteFregly2016Muscle) whose
                 GeometryPath holds PathPoint / MovingPathPoint elements, and one
                 ObjectGroup per muscle group

Moving path points are written as ``MovingPathPoint`` with ``SimmSpline`` x and y locations
of one coordinate and a ``Constant`` z location. Coordinates are written unclamped (a motion
outside the range still plays) and unlocked. Numbers are written with ``repr(float)`` so
that OpenSim reads exactly the values given.

The records are validated before anything is written (unique names, known parent and child
bodies, a tree rooted at ``ground``, known frames and coordinates of path points, positive
muscle parameters); a problem raises :class:`ValueError` naming it.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

from histmuscle.io.osim import OsimBody, OsimCoordinate

__all__ = [
    "MUSCLE_CLASSES",
    "OsimJointSpec",
    "OsimMuscleSpec",
    "OsimPointSpec",
    "write_osim_model",
]

#: Muscle classes :func:`write_osim_model` can write.
MUSCLE_CLASSES: tuple[str, ...] = ("Thelen2003Muscle", "DeGrooteFregly2016Muscle")

GROUND = "ground"
_JOINT_KINDS = {"planar": ("PlanarJoint", 3), "pin": ("PinJoint", 1)}


@dataclass(frozen=True)
class OsimJointSpec:
    """A joint between ``parent`` (a body name or ``"ground"``) and ``child`` (a body name).

    ``kind`` ``"planar"``: coordinates (rotation about z, translation x, translation y), in
    that order; ``"pin"``: one coordinate, rotation about z. The joint frame sits at
    ``location_m`` in the parent frame, rotated by ``orientation_rad`` (body-fixed x-y-z), and
    coincides with the child body frame when the coordinates are zero.
    """

    name: str
    kind: str
    parent: str
    child: str
    coordinates: tuple[OsimCoordinate, ...]
    location_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class OsimPointSpec:
    """A path point in the frame of body ``segment`` (m).

    With ``coordinate`` set it is a moving point: its x and y follow natural cubic splines
    (SIMM end conditions, OpenSim ``SimmSpline``) through ``knots`` (values of the coordinate)
    and ``x_values_m`` / ``y_values_m``; z stays ``location_m[2]``.
    """

    segment: str
    location_m: tuple[float, float, float]
    coordinate: str | None = None
    knots: tuple[float, ...] = ()
    x_values_m: tuple[float, ...] = ()
    y_values_m: tuple[float, ...] = ()


@dataclass(frozen=True)
class OsimMuscleSpec:
    """One musculotendon unit (SI units; ``vmax_lopt_per_s`` in optimal fibre lengths per s).

    ``tendon_strain`` and ``passive_strain`` are the tendon and passive fibre strains at
    maximum isometric force; ``group`` (optional) becomes an ``ObjectGroup`` of the ForceSet.
    """

    name: str
    fmax_N: float
    l_opt_m: float
    tendon_slack_m: float
    pennation_rad: float
    vmax_lopt_per_s: float
    tau_act_s: float
    tau_deact_s: float
    tendon_strain: float
    passive_strain: float
    points: tuple[OsimPointSpec, ...]
    group: str | None = None


# every number of a muscle record but its pennation, which may be 0
_POSITIVE_MUSCLE_FIELDS = tuple(
    f.name for f in fields(OsimMuscleSpec) if f.type == "float" and f.name != "pennation_rad"
)


def _num(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x!r} in the model")
    return repr(x)


def _vec(values: Sequence[float]) -> str:
    return " ".join(_num(v) for v in values)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not name or any(c in name for c in " \t\n/\\<>&\"'"):
        raise ValueError(f"{what} name {name!r}: must be a non-empty word without / or spaces")
    return name


def _check_vector(values: Sequence[float], n: int, what: str) -> None:
    if len(values) != n or not all(math.isfinite(float(v)) for v in values):
        raise ValueError(f"{what}: expected {n} finite numbers, got {tuple(values)!r}")


def _validate(
    bodies: Sequence[OsimBody],
    joints: Sequence[OsimJointSpec],
    muscles: Sequence[OsimMuscleSpec],
    muscle_class: str,
) -> dict[str, str]:
    """Check the records; returns coordinate name -> joint name."""
    if muscle_class not in MUSCLE_CLASSES:
        raise ValueError(
            f"muscle class {muscle_class!r}: choose one of {', '.join(MUSCLE_CLASSES)}"
        )
    if not bodies:
        raise ValueError("the model needs at least one body")
    names: set[str] = set()
    for b in bodies:
        _check_name(b.name, "body")
        if b.name in names or b.name == GROUND:
            raise ValueError(f"body name {b.name!r} used twice (or is 'ground')")
        names.add(b.name)
        if not (math.isfinite(b.mass_kg) and b.mass_kg > 0):
            raise ValueError(f"body {b.name!r}: mass must be positive, got {b.mass_kg!r}")
        _check_vector(b.com_m, 3, f"body {b.name!r} com_m")
        _check_vector(b.inertia_kgm2, 6, f"body {b.name!r} inertia_kgm2")
    children: dict[str, str] = {}
    joint_names: set[str] = set()
    coord_joint: dict[str, str] = {}
    for j in joints:
        _check_name(j.name, "joint")
        if j.name in joint_names:
            raise ValueError(f"joint name {j.name!r} used twice")
        joint_names.add(j.name)
        if j.kind not in _JOINT_KINDS:
            raise ValueError(f"joint {j.name!r}: kind {j.kind!r}, expected 'planar' or 'pin'")
        if j.parent != GROUND and j.parent not in names:
            raise ValueError(f"joint {j.name!r}: unknown parent body {j.parent!r}")
        if j.child not in names:
            raise ValueError(f"joint {j.name!r}: unknown child body {j.child!r}")
        if j.child in children:
            raise ValueError(f"body {j.child!r} is the child of two joints")
        children[j.child] = j.parent
        n_coord = _JOINT_KINDS[j.kind][1]
        if len(j.coordinates) != n_coord:
            raise ValueError(f"joint {j.name!r} ({j.kind}) needs {n_coord} coordinates")
        for c in j.coordinates:
            _check_name(c.name, "coordinate")
            if c.name in coord_joint:
                raise ValueError(f"coordinate name {c.name!r} used twice")
            coord_joint[c.name] = j.name
            _check_vector(c.range, 2, f"coordinate {c.name!r} range")
            if not c.range[0] < c.range[1]:
                raise ValueError(f"coordinate {c.name!r}: range {c.range} is empty")
        _check_vector(j.location_m, 3, f"joint {j.name!r} location_m")
        _check_vector(j.orientation_rad, 3, f"joint {j.name!r} orientation_rad")
    for b in bodies:
        seen = {b.name}
        node = b.name
        while node != GROUND:
            if node not in children:
                raise ValueError(f"body {node!r} is not connected to ground by a joint")
            node = children[node]
            if node in seen:
                raise ValueError(f"the joints form a loop through body {node!r}")
            seen.add(node)
    muscle_names: set[str] = set()
    for m in muscles:
        _check_name(m.name, "muscle")
        if m.name in muscle_names or m.name in joint_names:
            raise ValueError(f"muscle name {m.name!r} used twice")
        muscle_names.add(m.name)
        for attr in _POSITIVE_MUSCLE_FIELDS:
            value = float(getattr(m, attr))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"muscle {m.name!r}: {attr} must be positive, got {value!r}")
        if not 0.0 <= m.pennation_rad < math.pi / 2:
            raise ValueError(f"muscle {m.name!r}: pennation must be in [0, pi/2) rad")
        if m.group is not None:
            _check_name(m.group, f"muscle {m.name!r} group")
        if len(m.points) < 2:
            raise ValueError(f"muscle {m.name!r} needs at least 2 path points")
        for k, p in enumerate(m.points):
            if p.segment not in names:
                raise ValueError(f"muscle {m.name!r} point {k}: unknown body {p.segment!r}")
            _check_vector(p.location_m, 3, f"muscle {m.name!r} point {k} location_m")
            if p.coordinate is None:
                continue
            if p.coordinate not in coord_joint:
                raise ValueError(
                    f"muscle {m.name!r} point {k}: unknown coordinate {p.coordinate!r}"
                )
            n = len(p.knots)
            if n < 2 or len(p.x_values_m) != n or len(p.y_values_m) != n:
                raise ValueError(
                    f"muscle {m.name!r} point {k}: needs >= 2 knots and one x and y per knot"
                )
            if any(b <= a for a, b in zip(p.knots, p.knots[1:])):
                raise ValueError(f"muscle {m.name!r} point {k}: knots must increase")
    return coord_joint


def _offset_frame(
    parent: ET.Element, name: str, of: str, translation: Sequence[float], rotation: Sequence[float]
) -> None:
    frame = _sub(parent, "PhysicalOffsetFrame", name=name)
    _sub(frame, "socket_parent", of)
    _sub(frame, "translation", _vec(translation))
    _sub(frame, "orientation", _vec(rotation))


def _frame_path(name: str) -> str:
    return "/ground" if name == GROUND else f"/bodyset/{name}"


def _spline(parent: ET.Element, tag: str, knots: Sequence[float], values: Sequence[float]) -> None:
    spline = _sub(_sub(parent, tag), "SimmSpline")
    _sub(spline, "x", _vec(knots))
    _sub(spline, "y", _vec(values))


def _muscle(
    forces: ET.Element, m: OsimMuscleSpec, muscle_class: str, coord_joint: dict[str, str]
) -> None:
    el = _sub(forces, muscle_class, name=m.name)
    _sub(el, "min_control", "0.01" if muscle_class == "Thelen2003Muscle" else "0")
    _sub(el, "max_control", "1")
    path = _sub(el, "GeometryPath", name="path")
    points = _sub(_sub(path, "PathPointSet"), "objects")
    for k, p in enumerate(m.points):
        name = f"{m.name}-P{k + 1}"
        if p.coordinate is None:
            pt = _sub(points, "PathPoint", name=name)
            _sub(pt, "socket_parent_frame", _frame_path(p.segment))
            _sub(pt, "location", _vec(p.location_m))
            continue
        pt = _sub(points, "MovingPathPoint", name=name)
        _sub(pt, "socket_parent_frame", _frame_path(p.segment))
        coord = f"/jointset/{coord_joint[p.coordinate]}/{p.coordinate}"
        for axis in "xyz":
            _sub(pt, f"socket_{axis}_coordinate", coord)
        _spline(pt, "x_location", p.knots, p.x_values_m)
        _spline(pt, "y_location", p.knots, p.y_values_m)
        _sub(_sub(_sub(pt, "z_location"), "Constant"), "value", _num(p.location_m[2]))
    _sub(el, "max_isometric_force", _num(m.fmax_N))
    _sub(el, "optimal_fiber_length", _num(m.l_opt_m))
    _sub(el, "tendon_slack_length", _num(m.tendon_slack_m))
    _sub(el, "pennation_angle_at_optimal", _num(m.pennation_rad))
    _sub(el, "max_contraction_velocity", _num(m.vmax_lopt_per_s))
    _sub(el, "activation_time_constant", _num(m.tau_act_s))
    _sub(el, "deactivation_time_constant", _num(m.tau_deact_s))
    if muscle_class == "Thelen2003Muscle":
        _sub(el, "FmaxTendonStrain", _num(m.tendon_strain))
        _sub(el, "FmaxMuscleStrain", _num(m.passive_strain))
    else:
        _sub(el, "tendon_strain_at_one_norm_force", _num(m.tendon_strain))
        _sub(el, "passive_fiber_strain_at_one_norm_force", _num(m.passive_strain))


def write_osim_model(
    path: str | Path,
    bodies: Sequence[OsimBody],
    joints: Sequence[OsimJointSpec],
    muscles: Sequence[OsimMuscleSpec] = (),
    *,
    name: str = "model",
    gravity_m_s2: tuple[float, float, float] = (0.0, -9.81, 0.0),
    muscle_class: str = "Thelen2003Muscle",
    credits: str = "",
) -> Path:
    """Write the model to ``path`` (extension ``.osim``; parent folders created); returns it.

    Every record is validated first (see the module docstring), so a bad model writes
    nothing. OSError (e.g. a folder in the way) propagates from the file system.
    """
    path = Path(path)
    if path.suffix.lower() != ".osim":
        raise ValueError(f"{path}: an OpenSim model file needs the extension .osim")
    _check_name(name, "model")
    _check_vector(gravity_m_s2, 3, "gravity_m_s2")
    coord_joint = _validate(bodies, joints, muscles, muscle_class)

    doc = ET.Element("OpenSimDocument", Version="40000")
    model = _sub(doc, "Model", name=name)
    if credits:
        _sub(model, "credits", credits)
    _sub(model, "gravity", _vec(gravity_m_s2))
    _sub(model, "Ground", name=GROUND)

    body_objects = _sub(_sub(model, "BodySet", name="bodyset"), "objects")
    for b in bodies:
        el = _sub(body_objects, "Body", name=b.name)
        _sub(el, "mass", _num(b.mass_kg))
        _sub(el, "mass_center", _vec(b.com_m))
        _sub(el, "inertia", _vec(b.inertia_kgm2))

    joint_objects = _sub(_sub(model, "JointSet", name="jointset"), "objects")
    for j in joints:
        el = _sub(joint_objects, _JOINT_KINDS[j.kind][0], name=j.name)
        offset = f"{j.parent}_offset"
        _sub(el, "socket_parent_frame", offset)
        _sub(el, "socket_child_frame", _frame_path(j.child))
        coords = _sub(el, "coordinates")
        for c in j.coordinates:
            ce = _sub(coords, "Coordinate", name=c.name)
            _sub(ce, "default_value", _num(c.default_value))
            _sub(ce, "range", _vec(c.range))
            _sub(ce, "clamped", "false")
            _sub(ce, "locked", "false")
        frames = _sub(el, "frames")
        _offset_frame(frames, offset, _frame_path(j.parent), j.location_m, j.orientation_rad)

    force_set = _sub(model, "ForceSet", name="forceset")
    force_objects = _sub(force_set, "objects")
    for m in muscles:
        _muscle(force_objects, m, muscle_class, coord_joint)
    groups: dict[str, list[str]] = {}
    for m in muscles:
        if m.group is not None:
            groups.setdefault(m.group, []).append(m.name)
    if groups:
        group_el = _sub(force_set, "groups")
        for group, members in groups.items():
            _sub(_sub(group_el, "ObjectGroup", name=group), "objects", " ".join(members))

    ET.indent(doc, space="\t")
    text = '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(doc, encoding="unicode")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text + "\n")
    return path
