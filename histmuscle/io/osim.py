"""Read an OpenSim ``.osim`` model without OpenSim: its muscles, bodies and joints.

The model file is parsed with :mod:`xml.etree.ElementTree` (``opensim`` is never imported, so
this works next to ``casadi`` in one process). :func:`read_osim_muscles` reads the muscles;
:func:`read_osim_model` reads the bodies and joints as well (see :class:`OsimModel`). For
every muscle of the model's ``ForceSet`` we read the five Hill-type parameters shared by all
OpenSim muscle classes and the ordered path points of its ``GeometryPath``:

========================================  ==============================================
OpenSim property                          :class:`OsimMuscle` field (unit)
========================================  ==============================================
``max_isometric_force``                   ``max_isometric_force`` (N)
``optimal_fiber_length``                  ``optimal_fiber_length`` (m)
``tendon_slack_length``                   ``tendon_slack_length`` (m)
``pennation_angle_at_optimal``            ``pennation_angle_at_optimal`` (rad)
``max_contraction_velocity``              ``max_contraction_velocity`` (optimal fibre
                                          lengths per second)
========================================  ==============================================

Muscle classes: ``Thelen2003Muscle``, ``Millard2012EquilibriumMuscle``,
``DeGrooteFregly2016Muscle`` and any other element of the ``ForceSet`` whose tag contains
``Muscle`` or which has both a ``GeometryPath`` and a ``max_isometric_force`` (e.g.
``RigidTendonMuscle``, ``Schutte1993Muscle_Deprecated``). Other forces (coordinate actuators,
contact forces, ligaments) are skipped. A property absent from the file takes the value of the
model's ``<defaults>`` object of the same class if there is one, else OpenSim's class default
(1000 N, 0.1 m, 0.2 m, 0 rad, 10 l_opt/s, checked against OpenSim 4.6); such properties are
listed in :attr:`OsimMuscle.defaulted`.

Layouts: OpenSim 4.x names a path point's frame with ``<socket_parent_frame>`` (a component
path such as ``/bodyset/femur_r``); OpenSim 3.x uses ``<body>femur_r</body>``. Both are read;
:attr:`OsimPathPoint.frame` keeps the text as written and :attr:`OsimPathPoint.body` the body
name. A ``<ForceSet file="...">`` reference (3.x) is followed relative to the model file.

Only ``PathPoint`` is a fixed point (:attr:`OsimMuscle.path_points`). ``ConditionalPathPoint``
(active only over a coordinate range), ``MovingPathPoint`` (location given by functions of
coordinates) and any other point class are left out of the fixed path and reported, never
silently dropped: each one becomes an :class:`UnsupportedPoint` in the muscle's
:attr:`OsimMuscle.unsupported` and in :attr:`OsimMuscleTable.unsupported`; with
``strict=True`` :func:`read_osim_muscles` raises :class:`OsimError` instead. The data of
conditional and moving points is kept in :attr:`OsimMuscle.conditional_points` and
:attr:`OsimMuscle.moving_points` (:attr:`OsimMuscle.points` lists all read points in path
order). Wrapping surfaces are ignored for lengths; their names are listed in
:attr:`OsimMuscle.wrap_objects`.

Bodies and joints (:func:`read_osim_model`) are read from the OpenSim 4.x layout (a
``<JointSet>`` whose joints name their parent and child frames, usually offset frames of the
joint's ``<frames>``); OpenSim 3.x models, whose joints are nested in the bodies, are refused
with an :class:`OsimError`.

:func:`group_muscles` gathers muscles into excitation groups; :data:`MCGOWAN_GROUPS` holds the
13 groups of McGowan, Neptune & Herzog (2013) in gait2392 names (without the side suffix).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TypeVar

__all__ = [
    "MCGOWAN_GROUPS",
    "MUSCLE_TYPES",
    "OPENSIM_MUSCLE_DEFAULTS",
    "OsimBody",
    "OsimConditionalPoint",
    "OsimCoordinate",
    "OsimError",
    "OsimFrame",
    "OsimFunction",
    "OsimJoint",
    "OsimModel",
    "OsimMovingPoint",
    "OsimMuscle",
    "OsimMuscleTable",
    "OsimPathPoint",
    "OsimTransformAxis",
    "UnsupportedPoint",
    "group_muscles",
    "read_osim_model",
    "read_osim_muscles",
]

#: Muscle classes known by name (others are recognised generically, see the module docstring).
MUSCLE_TYPES: tuple[str, ...] = (
    "Thelen2003Muscle",
    "Millard2012EquilibriumMuscle",
    "Millard2012AccelerationMuscle",
    "DeGrooteFregly2016Muscle",
    "RigidTendonMuscle",
)

#: OpenSim's default values of the five muscle properties (``OpenSim::Muscle``), SI units.
OPENSIM_MUSCLE_DEFAULTS: Mapping[str, float] = MappingProxyType(
    {
        "max_isometric_force": 1000.0,
        "optimal_fiber_length": 0.1,
        "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.0,
        "max_contraction_velocity": 10.0,
    }
)

# Older (OpenSim 1.x/2.x) spellings of the same properties.
_ALIASES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"pennation_angle_at_optimal": ("pennation_angle",)}
)

# Elements naming a path point's frame: 4.x socket, 4.0-beta connectee names, 3.x body.
_FRAME_TAGS = (
    "socket_parent_frame",
    "socket_parent_frame_connectee_name",
    "connector_parent_frame_connectee_name",
    "parent_frame",
    "body",
)

_SCOPED_TAG = re.compile(rb"(</?[A-Za-z_][\w.-]*)::([A-Za-z_])")

#: The 13 excitation groups of McGowan, Neptune & Herzog (2013) in gait2392 muscle names,
#: without the ``_r``/``_l`` suffix. The paper lumps several gait2392 muscles into one MTU
#: (gluteus maximus 1-3, adductor magnus 1-3, medial hamstrings = semimembranosus +
#: semitendinosus, anterior/posterior gluteus medius from gluteus medius 1-3); here every
#: gait2392 muscle of a group is listed.
MCGOWAN_GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "IL": ("iliacus", "psoas"),
        "GMAX": ("glut_max1", "glut_max2", "glut_max3", "add_mag1", "add_mag2", "add_mag3"),
        "GMED": ("glut_med1", "glut_med2", "glut_med3"),
        "VAS": ("vas_med", "vas_int", "vas_lat"),
        "RF": ("rect_fem",),
        "HAM": ("semimem", "semiten", "bifemlh"),
        "BFsh": ("bifemsh",),
        "GAS": ("med_gas", "lat_gas"),
        "SOL": ("soleus", "tib_post"),
        "TA": ("tib_ant", "per_tert"),
        "PR": ("per_long", "per_brev"),
        "FLXDG": ("flex_dig", "flex_hal"),
        "EXTDG": ("ext_dig", "ext_hal"),
    }
)


class OsimError(ValueError):
    """A ``.osim`` file that cannot be read as asked; the message names the file."""


@dataclass(frozen=True)
class OsimPathPoint:
    """A fixed path point.

    ``location`` (m) is expressed in the frame ``frame`` (text as written in the file:
    ``/bodyset/femur_r`` in OpenSim 4.x, ``femur_r`` in 3.x); ``body`` is the body name.
    ``index`` is the 0-based position in the muscle's ``PathPointSet``, counting unsupported
    points too, so gaps show where a conditional or moving point was.
    """

    name: str
    body: str
    frame: str
    location: tuple[float, float, float]
    index: int


@dataclass(frozen=True)
class OsimFunction:
    """A function of coordinates as written in the file (``kind`` is its XML tag).

    Functions given by points (``SimmSpline``, ``NaturalCubicSpline``, ``GCVSpline``,
    ``PiecewiseLinearFunction``, ...) hold their knots ``x`` (coordinate values, rad or m) and
    values ``y`` (m or rad). ``coefficients`` are polynomial coefficients, highest degree
    first: a ``LinearFunction`` gives (slope, intercept), a ``Constant`` (value,). Other
    classes keep only ``kind``.
    """

    kind: str
    x: tuple[float, ...] = ()
    y: tuple[float, ...] = ()
    coefficients: tuple[float, ...] = ()


@dataclass(frozen=True)
class OsimConditionalPoint:
    """A path point active only while ``coordinate`` lies in ``range`` (rad or m).

    ``location`` (m) is in the frame ``frame`` of body ``body`` (as for
    :class:`OsimPathPoint`); ``coordinate`` is the coordinate's name (the last component of
    its path); ``index`` is the position in the ``PathPointSet``.
    """

    name: str
    body: str
    frame: str
    location: tuple[float, float, float]
    index: int
    coordinate: str
    range: tuple[float, float]


@dataclass(frozen=True)
class OsimMovingPoint:
    """A path point whose x, y and z (m) in ``frame`` are functions of coordinates.

    ``x_location`` is a function of coordinate ``x_coordinate`` (its name), and likewise for
    y and z; ``index`` is the position in the ``PathPointSet``.
    """

    name: str
    body: str
    frame: str
    index: int
    x_coordinate: str
    y_coordinate: str
    z_coordinate: str
    x_location: OsimFunction
    y_location: OsimFunction
    z_location: OsimFunction


@dataclass(frozen=True)
class UnsupportedPoint:
    """A path point this reader does not model (conditional, moving or unknown class).

    ``kind`` is the XML tag (``ConditionalPathPoint``, ``MovingPathPoint``, ...); ``detail``
    summarises what it depends on (coordinate and range, or coordinates of the splines).
    """

    muscle: str
    name: str
    kind: str
    index: int
    body: str
    frame: str
    detail: str

    @property
    def message(self) -> str:
        """One-line human-readable warning."""
        return (
            f"{self.muscle}: path point {self.index} {self.name!r} is a {self.kind} "
            f"on {self.body or '?'} ({self.detail}); not supported, left out of the path"
        )


@dataclass(frozen=True)
class OsimMuscle:
    """One muscle of the model (SI units; velocity in optimal fibre lengths per second).

    ``path_points`` holds the fixed points in path order; ``unsupported`` the points left
    out of them; ``conditional_points`` and ``moving_points`` the data of the conditional and
    moving ones; ``defaulted`` the properties absent from the file (filled with defaults);
    ``applies_force`` is ``appliesForce`` (4.x) or ``not isDisabled`` (3.x).
    """

    name: str
    type: str
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle_at_optimal: float
    max_contraction_velocity: float
    path_points: tuple[OsimPathPoint, ...]
    unsupported: tuple[UnsupportedPoint, ...] = ()
    applies_force: bool = True
    defaulted: tuple[str, ...] = ()
    wrap_objects: tuple[str, ...] = ()
    conditional_points: tuple[OsimConditionalPoint, ...] = ()
    moving_points: tuple[OsimMovingPoint, ...] = ()

    @property
    def warnings(self) -> tuple[str, ...]:
        """Messages for the unsupported points of this muscle."""
        return tuple(u.message for u in self.unsupported)

    @property
    def points(self) -> tuple[OsimPathPoint | OsimConditionalPoint | OsimMovingPoint, ...]:
        """Fixed, conditional and moving points in path order (other classes left out)."""
        return tuple(
            sorted(
                (*self.path_points, *self.conditional_points, *self.moving_points),
                key=lambda p: p.index,
            )
        )

    @property
    def bodies(self) -> tuple[str, ...]:
        """Bodies of the fixed path points, in order."""
        return tuple(p.body for p in self.path_points)


@dataclass(frozen=True)
class OsimMuscleTable:
    """The muscles of one ``.osim`` file, in ``ForceSet`` order.

    ``source`` is the file read, ``model_name`` the ``<Model name>``, ``document_version``
    the ``OpenSimDocument Version`` attribute (e.g. 40000 for 4.x, 30000 for 3.x; ``None`` if
    absent); ``unsupported`` gathers every muscle's :class:`UnsupportedPoint` records.
    """

    muscles: tuple[OsimMuscle, ...]
    unsupported: tuple[UnsupportedPoint, ...] = ()
    source: str = ""
    model_name: str = ""
    document_version: int | None = None
    _index: Mapping[str, int] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index: dict[str, int] = {}
        for i, m in enumerate(self.muscles):
            if m.name in index:
                raise OsimError(f"{self.source}: muscle name {m.name!r} appears twice")
            index[m.name] = i
        object.__setattr__(self, "_index", MappingProxyType(index))

    def __len__(self) -> int:
        return len(self.muscles)

    def __iter__(self) -> Iterator[OsimMuscle]:
        return iter(self.muscles)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> OsimMuscle:
        """The muscle called ``name`` (KeyError naming the file if absent)."""
        try:
            return self.muscles[self._index[name]]
        except KeyError:
            raise KeyError(f"{self.source}: no muscle {name!r}") from None

    @property
    def names(self) -> tuple[str, ...]:
        """Muscle names in file order."""
        return tuple(m.name for m in self.muscles)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Messages for every unsupported point."""
        return tuple(u.message for u in self.unsupported)


@dataclass(frozen=True)
class OsimBody:
    """A rigid body: ``mass_kg``; ``com_m`` in the body frame; ``inertia_kgm2`` about the COM
    in the body frame as (Ixx, Iyy, Izz, Ixy, Ixz, Iyz), tensor elements (kg m^2). Read by
    :func:`read_osim_model` and written by :func:`histmuscle.io.osim_model.write_osim_model`."""

    name: str
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_kgm2: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class OsimFrame:
    """A joint's parent or child frame, fixed in body ``body``.

    ``name`` is the frame's name (the body's own name if the joint attaches to the body
    directly); ``translation`` (m) and ``orientation`` (rad, body-fixed x-y-z rotations) place
    it in the body frame.
    """

    name: str
    body: str
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class OsimCoordinate:
    """A generalised coordinate: ``range`` and ``default_value`` in rad (rotations) or m."""

    name: str
    range: tuple[float, float]
    default_value: float = 0.0


@dataclass(frozen=True)
class OsimTransformAxis:
    """One axis of a ``CustomJoint``'s ``SpatialTransform`` (``rotation1`` ... ``translation3``).

    The rotation (rad) or translation (m) along the unit ``axis`` is ``function`` of
    ``coordinates`` (``None`` if the file gives no function).
    """

    name: str
    coordinates: tuple[str, ...]
    axis: tuple[float, float, float]
    function: OsimFunction | None


@dataclass(frozen=True)
class OsimJoint:
    """A joint of the ``JointSet``: ``type`` is its XML tag (``CustomJoint``, ``PinJoint``, ...).

    ``parent`` and ``child`` are its frames; ``transform_axes`` is empty except for a
    ``CustomJoint``.
    """

    name: str
    type: str
    parent: OsimFrame
    child: OsimFrame
    coordinates: tuple[OsimCoordinate, ...]
    transform_axes: tuple[OsimTransformAxis, ...] = ()

    def coordinate(self, name: str) -> OsimCoordinate:
        """The coordinate called ``name`` (KeyError naming the joint if absent)."""
        for c in self.coordinates:
            if c.name == name:
                return c
        raise KeyError(f"joint {self.name!r} has no coordinate {name!r}")

    def transform_axis(self, name: str) -> OsimTransformAxis:
        """The transform axis called ``name`` (KeyError naming the joint if absent)."""
        for t in self.transform_axes:
            if t.name == name:
                return t
        raise KeyError(f"joint {self.name!r} has no transform axis {name!r}")


@dataclass(frozen=True)
class OsimModel:
    """Bodies, joints and muscles of one ``.osim`` file (file order; SI units).

    ``bodies`` and ``joints`` map names to records; ``muscles`` is what
    :func:`read_osim_muscles` returns for the file (with the file name and model name).
    """

    bodies: Mapping[str, OsimBody]
    joints: Mapping[str, OsimJoint]
    muscles: OsimMuscleTable


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------


def read_osim_muscles(path: str | Path, *, strict: bool = False) -> OsimMuscleTable:
    """Read the muscles of the ``.osim`` model at ``path``.

    ``strict=True`` raises :class:`OsimError` at the first unsupported path point instead
    of reporting it. Raises :class:`FileNotFoundError` for a missing file and
    :class:`OsimError` (a :class:`ValueError`) for a file that is not XML, has no
    ``<Model>`` or no ``<ForceSet>``, or holds a malformed value; every message names the
    file (and the muscle/property where relevant).
    """
    path = Path(path)
    root, model = _parse_model(path)
    return _read_muscle_table(root, model, path, strict)


def read_osim_model(path: str | Path) -> OsimModel:
    """Read the bodies, joints and muscles of the OpenSim 4.x ``.osim`` model at ``path``.

    The muscles are read as by :func:`read_osim_muscles` (``strict=False``). Raises
    :class:`FileNotFoundError` for a missing file and :class:`OsimError` for a file
    :func:`read_osim_muscles` refuses, one without ``<BodySet>`` or ``<JointSet>``, or a
    missing or malformed body or joint property; every message names the file and the
    element.
    """
    path = Path(path)
    root, model = _parse_model(path)
    muscles = _read_muscle_table(root, model, path, False)
    name = model.get("name", "")
    bodyset = model.find("BodySet/objects")
    if bodyset is None:
        raise OsimError(f"{path}: model {name!r} has no <BodySet>")
    jointset = model.find("JointSet/objects")
    if jointset is None:
        raise OsimError(
            f"{path}: model {name!r} has no <JointSet> (OpenSim 3.x models nest their "
            "joints in the bodies; only the 4.x layout is read)"
        )
    bodies = _by_name([_read_body(b, path) for b in bodyset if b.tag == "Body"], path, "body")
    joints = _by_name(
        [_read_joint(j, path) for j in jointset if isinstance(j.tag, str)], path, "joint"
    )
    return OsimModel(bodies=bodies, joints=joints, muscles=muscles)


def _parse_model(path: Path) -> tuple[ET.Element, ET.Element]:
    """The document root and its ``<Model>`` element."""
    root = _parse_xml(path)
    model = root if root.tag == "Model" else root.find("Model")
    if model is None:
        raise OsimError(f"{path}: not an OpenSim model (no <Model> element under <{root.tag}>)")
    return root, model


def _read_muscle_table(
    root: ET.Element, model: ET.Element, path: Path, strict: bool
) -> OsimMuscleTable:
    version = _document_version(root)
    forceset = model.find("ForceSet")
    if forceset is None:
        raise OsimError(f"{path}: model {model.get('name', '')!r} has no <ForceSet>")
    forceset, fs_source = _follow_file_reference(forceset, path)
    objects = forceset.find("objects")
    elements = list(objects) if objects is not None else []

    defaults = model.find("defaults")
    muscles: list[OsimMuscle] = []
    for el in elements:
        if not isinstance(el.tag, str) or not _is_muscle(el):
            continue
        default_el = None if defaults is None else defaults.find(el.tag)
        muscles.append(_read_muscle(el, default_el, fs_source, strict))
    unsupported = tuple(u for m in muscles for u in m.unsupported)
    return OsimMuscleTable(
        muscles=tuple(muscles),
        unsupported=unsupported,
        source=str(path),
        model_name=model.get("name", ""),
        document_version=version,
    )


def _parse_xml(path: Path) -> ET.Element:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: OpenSim model file not found")
    raw = path.read_bytes()
    # OpenSim writes nested-class tags such as <HuntCrossleyForce::ContactParameters>, which
    # are not valid XML names; rename them (same length of lines, so positions still hold).
    while (fixed := _SCOPED_TAG.sub(rb"\1__\2", raw)) != raw:
        raw = fixed
    try:
        return ET.fromstring(raw)
    except ET.ParseError as exc:
        line, col = exc.position
        raise OsimError(
            f"{path}: not a valid XML file (line {line}, column {col}: {exc})"
        ) from None


def _document_version(root: ET.Element) -> int | None:
    text = root.get("Version")
    try:
        return int(text) if text is not None else None
    except ValueError:
        return None


def _follow_file_reference(forceset: ET.Element, path: Path) -> tuple[ET.Element, Path]:
    """Resolve ``<ForceSet file="forces.xml"/>`` (OpenSim 3.x) relative to the model file."""
    ref = forceset.get("file")
    if not ref or forceset.find("objects") is not None:
        return forceset, path
    target = (path.parent / ref).resolve()
    if not target.is_file():
        raise OsimError(f"{path}: <ForceSet file={ref!r}> refers to a missing file {target}")
    root = _parse_xml(target)
    found = root if root.tag == "ForceSet" else root.find(".//ForceSet")
    if found is None:
        raise OsimError(f"{target} (ForceSet of {path}): no <ForceSet> element")
    return found, target


def _is_muscle(el: ET.Element) -> bool:
    if el.tag in MUSCLE_TYPES or "Muscle" in el.tag:
        return True
    return el.find("max_isometric_force") is not None and el.find("GeometryPath") is not None


def _text(el: ET.Element | None) -> str | None:
    if el is None or el.text is None:
        return None
    text = el.text.strip()
    return text or None


def _floats(text: str, where: str, n: int | None = None) -> tuple[float, ...]:
    try:
        vals = tuple(float(t) for t in text.split())
    except ValueError:
        raise OsimError(f"{where}: non-numeric value {text!r}") from None
    if n is not None and len(vals) != n:
        raise OsimError(f"{where}: expected {n} numbers, found {len(vals)} in {text!r}")
    return vals


def _read_property(
    el: ET.Element, default_el: ET.Element | None, prop: str, where: str
) -> tuple[float, bool]:
    """Value of ``prop`` and whether it was defaulted."""
    for source in (el, default_el):
        if source is None:
            continue
        for tag in (prop, *_ALIASES.get(prop, ())):
            text = _text(source.find(tag))
            if text is not None:
                value = _floats(text, f"{where}, <{tag}>", 1)[0]
                if not math.isfinite(value):
                    raise OsimError(f"{where}, <{tag}>: value {text!r} is not finite")
                return value, source is not el
    return OPENSIM_MUSCLE_DEFAULTS[prop], True


def _applies_force(el: ET.Element, where: str) -> bool:
    for tag, invert in (("appliesForce", False), ("isDisabled", True)):
        text = _text(el.find(tag))
        if text is None:
            continue
        low = text.lower()
        if low not in ("true", "false"):
            raise OsimError(f"{where}, <{tag}>: expected true/false, found {text!r}")
        return (low == "true") != invert
    return True


def _frame_of(point: ET.Element) -> tuple[str, str]:
    """(frame as written, body name) of a path point; ('', '') if none."""
    for tag in _FRAME_TAGS:
        text = _text(point.find(tag))
        if text is not None:
            return text, _body_name(text)
    return "", ""


def _body_name(frame: str) -> str:
    """``/bodyset/femur_r`` -> ``femur_r``; ``../bodyset/femur_r`` likewise; ``femur_r`` as is.

    Frames outside the body set (e.g. an offset frame ``/jointset/hip_r/pelvis_offset``)
    give their last path component.
    """
    parts = [p for p in frame.split("/") if p and p not in (".", "..")]
    if "bodyset" in parts:
        i = parts.index("bodyset")
        if i + 1 < len(parts):
            return parts[i + 1]
    return parts[-1] if parts else frame


def _describe_unsupported(point: ET.Element) -> str:
    """Coordinates (and range) a conditional or moving point depends on."""
    bits: list[str] = []
    for tag in ("socket_coordinate", "coordinate"):
        text = _text(point.find(tag))
        if text is not None:
            bits.append(f"coordinate {text}")
            break
    rng = _text(point.find("range"))
    if rng is not None:
        try:
            shown = ", ".join(repr(float(t)) for t in rng.split())
        except ValueError:
            shown = rng
        bits.append(f"range [{shown}] (rad or m)")
    for axis in ("x", "y", "z"):
        for tag in (f"socket_{axis}_coordinate", f"{axis}_coordinate", f"{axis}Coordinate"):
            text = _text(point.find(tag))
            if text is not None:
                bits.append(f"{axis} = f({text})")
                break
    return "; ".join(bits) if bits else "no coordinate found"


def _read_muscle(
    el: ET.Element, default_el: ET.Element | None, source: Path, strict: bool
) -> OsimMuscle:
    name = el.get("name", "")
    where = f"{source}: muscle {name!r} ({el.tag})"
    if not name:
        raise OsimError(f"{source}: a <{el.tag}> muscle has no name attribute")
    values: dict[str, float] = {}
    defaulted: list[str] = []
    for prop in OPENSIM_MUSCLE_DEFAULTS:
        values[prop], was_default = _read_property(el, default_el, prop, where)
        if was_default:
            defaulted.append(prop)

    geom = el.find("GeometryPath")
    points: list[OsimPathPoint] = []
    unsupported: list[UnsupportedPoint] = []
    conditional: list[OsimConditionalPoint] = []
    moving: list[OsimMovingPoint] = []
    wraps: list[str] = []
    if geom is not None:
        pset = geom.find("PathPointSet/objects")
        children = [c for c in pset if isinstance(c.tag, str)] if pset is not None else []
        for index, pt in enumerate(children):
            pname = pt.get("name", f"P{index + 1}")
            frame, body = _frame_of(pt)
            if pt.tag == "PathPoint":
                loc_text = _text(pt.find("location"))
                pwhere = f"{where}, path point {pname!r}"
                if loc_text is None:
                    raise OsimError(f"{pwhere}: no <location>")
                if not frame:
                    raise OsimError(f"{pwhere}: no <socket_parent_frame> or <body>")
                loc = _floats(loc_text, f"{pwhere}, <location>", 3)
                points.append(OsimPathPoint(pname, body, frame, (loc[0], loc[1], loc[2]), index))
                continue
            u = UnsupportedPoint(
                muscle=name,
                name=pname,
                kind=pt.tag,
                index=index,
                body=body,
                frame=frame,
                detail=_describe_unsupported(pt),
            )
            if strict:
                raise OsimError(f"{source}: {u.message} (strict=True)")
            unsupported.append(u)
            pwhere = f"{where}, path point {pname!r} ({pt.tag})"
            if pt.tag == "ConditionalPathPoint":
                conditional.append(_read_conditional(pt, pname, body, frame, index, pwhere))
            elif pt.tag == "MovingPathPoint":
                moving.append(_read_moving(pt, pname, body, frame, index, pwhere))
        wset = geom.find("PathWrapSet/objects")
        if wset is not None:
            for w in wset:
                if isinstance(w.tag, str):
                    wraps.append(_text(w.find("wrap_object")) or w.get("name", w.tag))
    return OsimMuscle(
        name=name,
        type=el.tag,
        max_isometric_force=values["max_isometric_force"],
        optimal_fiber_length=values["optimal_fiber_length"],
        tendon_slack_length=values["tendon_slack_length"],
        pennation_angle_at_optimal=values["pennation_angle_at_optimal"],
        max_contraction_velocity=values["max_contraction_velocity"],
        path_points=tuple(points),
        unsupported=tuple(unsupported),
        applies_force=_applies_force(el, where),
        defaulted=tuple(defaulted),
        wrap_objects=tuple(wraps),
        conditional_points=tuple(conditional),
        moving_points=tuple(moving),
    )


def _leaf(path: str) -> str:
    """Last component of a component path: ``/jointset/knee_r/knee_angle_r`` -> ``knee_angle_r``."""
    return path.rstrip("/").rsplit("/", 1)[-1]


def _required(el: ET.Element, tags: Sequence[str], where: str) -> str:
    """Text of the first of ``tags`` present in ``el`` (OsimError naming them if none is)."""
    for tag in tags:
        text = _text(el.find(tag))
        if text is not None:
            return text
    raise OsimError(f"{where}: no {' or '.join(f'<{t}>' for t in tags)}")


def _vector(el: ET.Element, tag: str, where: str, n: int) -> tuple[float, ...]:
    return _floats(_required(el, (tag,), where), f"{where}, <{tag}>", n)


def _read_conditional(
    pt: ET.Element, name: str, body: str, frame: str, index: int, where: str
) -> OsimConditionalPoint:
    if not frame:
        raise OsimError(f"{where}: no <socket_parent_frame> or <body>")
    x, y, z = _vector(pt, "location", where, 3)
    lo, hi = _vector(pt, "range", where, 2)
    coordinate = _leaf(_required(pt, ("socket_coordinate", "coordinate"), where))
    return OsimConditionalPoint(name, body, frame, (x, y, z), index, coordinate, (lo, hi))


def _read_moving(
    pt: ET.Element, name: str, body: str, frame: str, index: int, where: str
) -> OsimMovingPoint:
    if not frame:
        raise OsimError(f"{where}: no <socket_parent_frame> or <body>")
    coords: list[str] = []
    functions: list[OsimFunction] = []
    for axis in "xyz":
        tags = (f"socket_{axis}_coordinate", f"{axis}_coordinate", f"{axis}Coordinate")
        coords.append(_leaf(_required(pt, tags, where)))
        function = _read_function(pt.find(f"{axis}_location"), f"{where}, <{axis}_location>")
        if function is None:
            raise OsimError(f"{where}: no function in <{axis}_location>")
        functions.append(function)
    (cx, cy, cz), (fx, fy, fz) = coords, functions
    return OsimMovingPoint(name, body, frame, index, cx, cy, cz, fx, fy, fz)


def _read_function(
    holder: ET.Element | None, where: str, skip: Sequence[str] = ()
) -> OsimFunction | None:
    """The function: the first element inside ``holder`` not in ``skip`` (``None`` if none)."""
    elements = () if holder is None else holder
    fn = next((c for c in elements if isinstance(c.tag, str) and c.tag not in skip), None)
    if fn is None:
        return None
    fwhere = f"{where}, <{fn.tag}>"
    x_text, y_text = _text(fn.find("x")), _text(fn.find("y"))
    if x_text is not None or y_text is not None:
        x = _floats(x_text or "", f"{fwhere}, <x>")
        y = _floats(y_text or "", f"{fwhere}, <y>", len(x))
        return OsimFunction(fn.tag, x=x, y=y)
    for tag in ("coefficients", "value"):
        text = _text(fn.find(tag))
        if text is not None:
            return OsimFunction(fn.tag, coefficients=_floats(text, f"{fwhere}, <{tag}>"))
    return OsimFunction(fn.tag)


_Named = TypeVar("_Named", OsimBody, OsimJoint)


def _by_name(records: Sequence[_Named], path: Path, what: str) -> Mapping[str, _Named]:
    out: dict[str, _Named] = {}
    for r in records:
        if r.name in out:
            raise OsimError(f"{path}: {what} name {r.name!r} appears twice")
        out[r.name] = r
    return MappingProxyType(out)


def _read_body(el: ET.Element, path: Path) -> OsimBody:
    name = el.get("name", "")
    if not name:
        raise OsimError(f"{path}: a <Body> has no name attribute")
    where = f"{path}: body {name!r}"
    (mass,) = _vector(el, "mass", where, 1)
    cx, cy, cz = _vector(el, "mass_center", where, 3)
    ixx, iyy, izz, ixy, ixz, iyz = _vector(el, "inertia", where, 6)
    return OsimBody(name, mass, (cx, cy, cz), (ixx, iyy, izz, ixy, ixz, iyz))


def _read_joint(el: ET.Element, path: Path) -> OsimJoint:
    name = el.get("name", "")
    if not name:
        raise OsimError(f"{path}: a <{el.tag}> joint has no name attribute")
    where = f"{path}: joint {name!r} ({el.tag})"
    offsets: dict[str, OsimFrame] = {}
    for f in el.findall("frames/*"):
        fname = f.get("name", "")
        fwhere = f"{where}, frame {fname!r}"
        tx, ty, tz = _vector(f, "translation", fwhere, 3)
        rx, ry, rz = _vector(f, "orientation", fwhere, 3)
        parent = _body_name(_required(f, ("socket_parent",), fwhere))
        offsets[fname] = OsimFrame(fname, parent, (tx, ty, tz), (rx, ry, rz))

    def frame(tag: str) -> OsimFrame:
        """The joint's own offset frame named by ``tag``, else the body it names."""
        text = _required(el, (tag,), where)
        key = text.removeprefix("./").removeprefix(f"/jointset/{name}/")
        if key in offsets:
            return offsets[key]
        return OsimFrame(_body_name(text), _body_name(text))

    coords: list[OsimCoordinate] = []
    for c in el.findall("coordinates/Coordinate"):
        cname = c.get("name", "")
        cwhere = f"{where}, coordinate {cname!r}"
        lo, hi = _vector(c, "range", cwhere, 2)
        text = _text(c.find("default_value"))
        default = 0.0 if text is None else _floats(text, f"{cwhere}, <default_value>", 1)[0]
        coords.append(OsimCoordinate(cname, (lo, hi), default))
    axes: list[OsimTransformAxis] = []
    for ta in el.findall("SpatialTransform/TransformAxis"):
        twhere = f"{where}, transform axis {ta.get('name', '')!r}"
        ax, ay, az = _vector(ta, "axis", twhere, 3)
        names = tuple((_text(ta.find("coordinates")) or "").split())
        function = _read_function(ta, twhere, skip=("coordinates", "axis"))
        axes.append(OsimTransformAxis(ta.get("name", ""), names, (ax, ay, az), function))
    return OsimJoint(
        name=name,
        type=el.tag,
        parent=frame("socket_parent_frame"),
        child=frame("socket_child_frame"),
        coordinates=tuple(coords),
        transform_axes=tuple(axes),
    )


# --------------------------------------------------------------------------------------------
# Groups
# --------------------------------------------------------------------------------------------


def group_muscles(
    table: OsimMuscleTable,
    groups: Mapping[str, Sequence[str]] = MCGOWAN_GROUPS,
    *,
    side: str | None = "r",
    allow_missing: bool = False,
) -> dict[str, list[OsimMuscle]]:
    """Muscles of ``table`` gathered by group, in the order of ``groups``.

    ``groups`` maps a group name to base muscle names; with ``side`` (``"r"`` or ``"l"``) the
    looked-up name is ``f"{base}_{side}"``, with ``side=None`` the names are used as given.
    A name absent from the table raises :class:`KeyError` (listing all the absent names and
    the file) unless ``allow_missing=True``, in which case it is skipped. A muscle named in
    two groups raises :class:`ValueError` (each muscle has one excitation).
    """
    if side is not None and side not in ("r", "l"):
        raise ValueError(f"side must be 'r', 'l' or None, got {side!r}")
    out: dict[str, list[OsimMuscle]] = {}
    seen: dict[str, str] = {}
    missing: list[str] = []
    for group, bases in groups.items():
        if isinstance(bases, str):
            raise TypeError(f"group {group!r}: expected a list of muscle names, got a string")
        members: list[OsimMuscle] = []
        for base in bases:
            name = f"{base}_{side}" if side is not None else base
            if name in seen:
                raise ValueError(f"muscle {name!r} is in groups {seen[name]!r} and {group!r}")
            seen[name] = group
            if name in table:
                members.append(table[name])
            else:
                missing.append(name)
        out[group] = members
    if missing and not allow_missing:
        raise KeyError(f"{table.source}: muscles not in the model: {', '.join(missing)}")
    return out
