"""Read the muscles of an OpenSim ``.osim`` model without OpenSim.

The model file is parsed with :mod:`xml.etree.ElementTree` (``opensim`` is never imported, so
this works next to ``casadi`` in one process). For every muscle of the model's ``ForceSet``
we read the five Hill-type parameters shared by all OpenSim muscle classes and the ordered
path points of its ``GeometryPath``:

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

Not supported (reported, never silently dropped): ``ConditionalPathPoint`` (active only over
a coordinate range) and ``MovingPathPoint`` (location given by splines of a coordinate) -- or
any other point class. Each one becomes an :class:`UnsupportedPoint` in the muscle's
:attr:`OsimMuscle.unsupported` and in :attr:`OsimMuscleTable.unsupported`; with
``strict=True`` :func:`read_osim_muscles` raises :class:`OsimError` instead. Wrapping surfaces
are ignored for lengths; their names are listed in :attr:`OsimMuscle.wrap_objects`.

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

__all__ = [
    "MCGOWAN_GROUPS",
    "MUSCLE_TYPES",
    "OPENSIM_MUSCLE_DEFAULTS",
    "OsimError",
    "OsimMuscle",
    "OsimMuscleTable",
    "OsimPathPoint",
    "UnsupportedPoint",
    "group_muscles",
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
    out; ``defaulted`` the properties absent from the file (filled with defaults);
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

    @property
    def warnings(self) -> tuple[str, ...]:
        """Messages for the unsupported points of this muscle."""
        return tuple(u.message for u in self.unsupported)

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
    root = _parse_xml(path)
    model = root if root.tag == "Model" else root.find("Model")
    if model is None:
        raise OsimError(f"{path}: not an OpenSim model (no <Model> element under <{root.tag}>)")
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
