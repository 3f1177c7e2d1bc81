"""Foot-ground contact: viscoelastic elements with smoothed Coulomb friction.

Each contact element is a point fixed in a segment frame of a :class:`pinocchio.Model`. The
ground is the plane ``y = ground_height_m`` (world frame, +y up, the model's sagittal plane is
x-y). For an element at world position ``p`` moving with velocity ``v``:

* penetration (m): ``d = max(0, y_ground - p_y)``, smoothed by the C1 ramp :func:`smooth_ramp`
  of width ``penetration_smoothing_m`` (exactly 0 above ground, exactly ``d`` beyond the width);
* penetration rate (m/s): ``d_dot = -v_y``;
* normal force (N), the SIMM element used by Neptune et al. (2000)::

      f_n = A * ramp_F( a d^b + c d^dd |d_dot|^e sign(d_dot) )

  with ``A`` the area factor (global ``area_factor`` times the element's own factor). The
  damping term resists both penetration and separation; ``ramp_F`` (a C1 ramp of width
  ``force_smoothing_N``) stops the element from ever pulling the foot down when it lifts off
  fast, and the smoothed ``d`` means no damping above ground;
* friction (N), smoothed Coulomb, isotropic in the ground plane::

      f_t = -mu f_n tanh(|v_t| / v_slip) v_t / |v_t|,   |f_t| < mu f_n.

The per-element law (ramps, damping, friction) is :func:`element_forces` (with
:func:`normal_force`, :func:`friction_force`, :func:`smooth_ramp_m`), written against the
math namespace ``m`` of :mod:`histmuscle.maths`: the numpy code below calls it with ``NUMPY``
and the direct-collocation model (:mod:`histmuscle.model.symbolic_body`) with
``casadi_namespace()``, so both solvers share one source of truth.

Usage inside an ODE right-hand side (set-up once, everything vectorised over the elements,
one Pinocchio frame query per *segment frame*, not per element)::

    cm = ContactModel(model, ContactPointTable.from_csv(path), ContactParams.default())
    pos, vel = contact_points_state(cm, model, data, q, v)
    forces = contact_forces(cm, pos, vel)
    tau_c = generalized_contact_forces(cm, model, data, q, forces, kinematics_done=True)

or all at once with :func:`contact_dynamics`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from histmuscle.io.jsonfile import read_json
from histmuscle.maths import NUMPY, MathNamespace

__all__ = [
    "ContactParams",
    "ContactPointTable",
    "ContactModel",
    "ContactState",
    "GroundReaction",
    "smooth_ramp",
    "smooth_ramp_m",
    "normal_force",
    "friction_force",
    "element_forces",
    "contact_points_state",
    "contact_forces",
    "normal_forces",
    "elastic_energy",
    "generalized_contact_forces",
    "contact_dynamics",
    "ground_reaction",
    "plantar_contact_points",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# ---------------------------------------------------------------------------------------------
# smoothing
# ---------------------------------------------------------------------------------------------


def smooth_ramp_m(m: MathNamespace, x: Any, width: float) -> Any:
    """:func:`smooth_ramp` written against the math namespace ``m`` (numpy or CasADi).

    ``width`` is a plain float (a model constant); ``x`` may be a numpy array or a CasADi
    expression. Units are those of ``x``.
    """
    if width <= 0.0:
        return m.fmax(x, 0.0)
    xc = m.fmin(m.fmax(x, 0.0), width)
    return m.where(x >= width, x, xc * xc * (2.0 * width - xc) / (width * width))


def smooth_ramp(x: np.ndarray | float, width: float) -> np.ndarray:
    """C1 ramp: 0 for ``x <= 0``, ``x`` for ``x >= width``, a cubic in between.

    On ``0 < x < width`` the value is ``x^2 (2 width - x) / width^2``; value and slope match
    at both ends, it is monotonic and lies in ``[0, x]``. ``width = 0`` gives ``max(x, 0)``.
    Units are those of ``x`` (and ``width``).
    """
    return smooth_ramp_m(NUMPY, np.asarray(x, dtype=float), width)


def _power(m: MathNamespace, x: Any, exponent: float) -> Any:
    """``x ** exponent`` for ``x >= 0``, exactly 0 at ``x = 0`` with a NaN-free derivative.

    The guard matters for CasADi: the derivative of ``x sqrt(x)`` at 0 evaluates
    ``0 * inf``; the unselected branch of ``m.where`` does not propagate it.
    """
    if exponent == 1.0:
        return x
    if exponent == 0.0:
        return 1.0
    if exponent == 1.5:
        return m.where(x > 0.0, x * m.sqrt(x), 0.0)
    return m.where(x > 0.0, x**exponent, 0.0)


def normal_force(
    m: MathNamespace,
    params: ContactParams,
    penetration: Any,
    penetration_rate: Any,
    area: Any = 1.0,
) -> tuple[Any, Any]:
    """Normal force (N, >= 0) of elements and their smoothed penetration (m).

    Args:
        m: math namespace (:data:`~histmuscle.maths.NUMPY` or ``casadi_namespace()``).
        params: element constants.
        penetration: geometric penetration ``y_ground - p_y``, m (negative above ground).
        penetration_rate: ``-v_y``, m/s (positive while sinking in).
        area: area factor(s) ``A`` multiplying the force (dimensionless).

    Returns ``(f_n, d)`` with ``d`` the C1-smoothed penetration.
    """
    p = params
    d = smooth_ramp_m(m, penetration, p.penetration_smoothing_m)
    e = p.damping_velocity_exponent
    if e == 1.0:
        srate = penetration_rate
    else:
        sign = m.where(penetration_rate < 0.0, -1.0, m.where(penetration_rate > 0.0, 1.0, 0.0))
        srate = sign * m.fabs(penetration_rate) ** e
    elastic = p.stiffness * _power(m, d, p.stiffness_exponent)
    damp = p.damping * _power(m, d, p.damping_penetration_exponent) * srate
    fn = area * smooth_ramp_m(m, elastic + damp, p.force_smoothing_N)
    return fn, d


def friction_force(
    m: MathNamespace, params: ContactParams, f_n: Any, slip_x: Any, slip_z: Any | None = None
) -> tuple[Any, Any]:
    """Smoothed Coulomb friction (N) opposing the tangential velocity, ``|f_t| < mu f_n``.

    With ``slip_z`` (m/s) the law is isotropic in the ground plane,
    ``f_t = -mu f_n tanh(|v_t| / v_s) v_t / |v_t|``, returned as ``(f_x, f_z)``. Without it
    (planar models, ``v_z = 0``) the same law reduces exactly to
    ``f_x = -mu f_n tanh(v_x / v_s)``, which is smooth at ``v_x = 0`` (no ``|v|``), and
    ``(f_x, None)`` is returned.
    """
    p = params
    vs = p.slip_velocity_m_per_s
    if slip_z is None:
        return -p.friction_coefficient * f_n * m.tanh(slip_x * (1.0 / vs)), None
    # s = |v_t| / v_slip, floored so that tanh(s)/s -> 1 (its limit) without a division by 0
    s = m.fmax(m.sqrt(slip_x * slip_x + slip_z * slip_z) * (1.0 / vs), 1e-150)
    scale = (f_n * m.tanh(s) / s) * (-p.friction_coefficient / vs)
    return scale * slip_x, scale * slip_z


def element_forces(
    m: MathNamespace,
    params: ContactParams,
    penetration: Any,
    penetration_rate: Any,
    slip_x: Any,
    slip_z: Any | None = None,
    area: Any = 1.0,
) -> tuple[Any, Any, Any]:
    """The per-element force law, once for numpy and CasADi: ``(f_n, f_x, f_z)`` in N.

    ``penetration`` = ``y_ground - p_y`` (m), ``penetration_rate`` = ``-v_y`` (m/s),
    ``slip_x``/``slip_z`` the tangential velocity (m/s; ``slip_z=None`` for the planar,
    smooth form, then ``f_z`` is None). See :func:`normal_force`, :func:`friction_force`.
    """
    fn, _ = normal_force(m, params, penetration, penetration_rate, area)
    fx, fz = friction_force(m, params, fn, slip_x, slip_z)
    return fn, fx, fz


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactParams:
    """Constants of one contact element (identical for all elements of a :class:`ContactModel`).

    Attributes (units):
        stiffness: ``a`` in ``a d^b``, N/m^b.
        stiffness_exponent: ``b`` (1.5 = Hertz / Hunt-Crossley).
        damping: ``c`` in ``c d^dd |d_dot|^e``, N/(m^dd (m/s)^e).
        damping_penetration_exponent: ``dd`` (1: damping proportional to penetration).
        damping_velocity_exponent: ``e`` (1: linear in penetration rate).
        area_factor: global multiplier ``A`` of the normal force (dimensionless).
        friction_coefficient: Coulomb ``mu`` (dimensionless).
        slip_velocity_m_per_s: tanh velocity scale of friction, m/s.
        ground_height_m: height of the ground plane ``y``, m (any finite value).
        penetration_smoothing_m: width of the C1 onset ramp of ``d``, m (0 = hard max).
        force_smoothing_N: width of the C1 ramp that keeps ``f_n >= 0``, N (0 = hard max).

    The defaults are documented with their sources in ``data/contact_default.json``.
    """

    stiffness: float = 1.5e5
    stiffness_exponent: float = 1.5
    damping: float = 5.0e4
    damping_penetration_exponent: float = 1.0
    damping_velocity_exponent: float = 1.0
    area_factor: float = 1.0
    friction_coefficient: float = 0.8
    slip_velocity_m_per_s: float = 0.05
    ground_height_m: float = 0.0
    penetration_smoothing_m: float = 1.0e-4
    force_smoothing_N: float = 0.1

    def __post_init__(self) -> None:
        strictly_positive = {"stiffness_exponent", "slip_velocity_m_per_s"}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ValueError(
                    f"ContactParams.{f.name} must be a number, got {type(value).__name__}"
                )
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"ContactParams.{f.name} must be finite, got {value}")
            if f.name == "ground_height_m":
                pass
            elif f.name in strictly_positive and value <= 0.0:
                raise ValueError(f"ContactParams.{f.name} must be > 0, got {value}")
            elif value < 0.0:
                raise ValueError(f"ContactParams.{f.name} must be >= 0, got {value}")
            object.__setattr__(self, f.name, value)

    @classmethod
    def default(cls) -> ContactParams:
        """The project's default constants (``data/contact_default.json`` when present)."""
        from histmuscle.resources import DATA_DIR

        path = DATA_DIR / "contact_default.json"
        return cls.from_json(path) if path.is_file() else cls()

    @classmethod
    def from_dict(cls, values: dict) -> ContactParams:
        """Build from a mapping; keys starting with ``_`` (comments, sources) are ignored."""
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in values.items() if not str(k).startswith("_")}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(f"unknown ContactParams field(s) {unknown}; known: {sorted(known)}")
        return cls(**kwargs)

    @classmethod
    def from_json(cls, path: str | Path) -> ContactParams:
        """Read a JSON object of field values (extra ``_``-prefixed keys are ignored)."""
        values = read_json(path, "contact parameter file")
        if not isinstance(values, dict):
            raise ValueError(f"{path}: expected a JSON object of ContactParams fields")
        return cls.from_dict(values)


# ---------------------------------------------------------------------------------------------
# contact point tables
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ContactPointTable:
    """Contact element positions: frame name and position (m) in that frame, per element.

    Attributes:
        frames: frame name per element (length n).
        positions: (n, 3) positions in the frame, m.
        area_factors: (n,) per-element multipliers of the normal force (default 1).
    """

    frames: tuple[str, ...]
    positions: np.ndarray
    area_factors: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        frames = tuple(str(f) for f in self.frames)
        pos = np.array(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] not in (2, 3) or pos.shape[0] != len(frames):
            raise ValueError(
                f"positions must be (n, 2) or (n, 3) with n = {len(frames)} frames, "
                f"got shape {pos.shape}"
            )
        if pos.shape[1] == 2:
            pos = np.hstack([pos, np.zeros((pos.shape[0], 1))])
        if not np.all(np.isfinite(pos)):
            bad = int(np.argwhere(~np.isfinite(pos))[0, 0])
            raise ValueError(f"contact point {bad} ({frames[bad]}): position is not finite")
        if self.area_factors is None:
            af = np.ones(len(frames))
        else:
            af = np.array(self.area_factors, dtype=float).reshape(-1)
            if af.shape != (len(frames),):
                raise ValueError(f"area_factors must have length {len(frames)}")
            if not np.all(np.isfinite(af)) or np.any(af < 0):
                bad = int(np.argwhere(~(np.isfinite(af) & (af >= 0)))[0, 0])
                raise ValueError(f"contact point {bad} ({frames[bad]}): area_factor {af[bad]}")
        pos.setflags(write=False)
        af.setflags(write=False)
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "area_factors", af)

    def __len__(self) -> int:
        return len(self.frames)

    @classmethod
    def from_points(cls, points: Iterable[tuple[str, Sequence[float]]]) -> ContactPointTable:
        """From ``[(frame_name, (x, y[, z])), ...]`` (m, in the frame)."""
        pts = list(points)
        if not pts:
            raise ValueError("no contact points given")
        frames = [p[0] for p in pts]
        coords = [tuple(float(c) for c in p[1]) for p in pts]
        if any(len(c) not in (2, 3) for c in coords):
            raise ValueError("each contact point position needs 2 or 3 coordinates")
        arr = np.array([c + (0.0,) * (3 - len(c)) for c in coords])
        return cls(tuple(frames), arr)

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        sides: Sequence[str] | None = ("r", "l"),
        frame_format: str = "{segment}_{side}",
    ) -> ContactPointTable:
        """Read ``segment,x_m,y_m[,z_m][,area_factor]`` rows (``#`` lines are comments).

        With ``sides`` (default right and left) every row is repeated per side with the frame
        name ``frame_format.format(segment=..., side=...)`` (e.g. ``hindfoot_r``); rows are
        ordered side by side (all ``r`` first). ``sides=None`` uses ``segment`` as the frame
        name as it is.
        """
        with open(path, encoding="utf-8", newline="") as fh:
            lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
        reader = csv.DictReader(lines)
        cols = reader.fieldnames or []
        for need in ("segment", "x_m", "y_m"):
            if need not in cols:
                raise ValueError(f"{path}: missing column {need!r} (have {cols})")
        segs: list[str] = []
        rows: list[tuple[float, float, float]] = []
        areas: list[float] = []
        for i, row in enumerate(reader, start=1):
            try:
                x = float(row["x_m"])
                y = float(row["y_m"])
                z = float(row["z_m"]) if row.get("z_m") not in (None, "") else 0.0
                a = float(row["area_factor"]) if row.get("area_factor") not in (None, "") else 1.0
            except ValueError as exc:
                raise ValueError(f"{path}: data row {i}: {exc}") from None
            segs.append(row["segment"].strip())
            rows.append((x, y, z))
            areas.append(a)
        if sides is None:
            return cls(tuple(segs), np.array(rows), np.array(areas))
        frames: list[str] = []
        for side in sides:
            frames += [frame_format.format(segment=s, side=side) for s in segs]
        n_sides = len(sides)
        return cls(tuple(frames), np.tile(np.array(rows), (n_sides, 1)), np.tile(areas, n_sides))


def plantar_contact_points(
    sole_y_m: float,
    heel_x_m: float,
    midfoot_joint_m: tuple[float, float],
    mtp_joint_m: tuple[float, float],
    toe_tip_x_m: float,
    counts: tuple[int, int, int] = (12, 10, 8),
    segments: tuple[str, str, str] = ("hindfoot", "midfoot", "toes"),
) -> list[tuple[str, tuple[float, float]]]:
    """Evenly spaced elements on a flat sole, expressed in the three foot-segment frames.

    All inputs are in the hindfoot frame (origin at the ankle joint centre, axes aligned with
    the world when the foot is flat): the sole is the line ``y = sole_y_m``; the heel, the
    midfoot joint, the MTP joint and the toe tip split it into hindfoot, midfoot and toes
    parts that get ``counts`` elements each, at the centres of equal cells. The midfoot and
    toes frames are assumed at their joint centres with axes parallel to the hindfoot frame
    (foot flat, joints at zero angle). Returns ``[(segment, (x, y)), ...]`` in m.
    """
    xm, ym = midfoot_joint_m
    xt, yt = mtp_joint_m
    if not heel_x_m < xm < xt < toe_tip_x_m:
        raise ValueError("need heel_x_m < midfoot joint x < MTP joint x < toe_tip_x_m")
    bounds = [(heel_x_m, xm, 0.0, 0.0), (xm, xt, xm, ym), (xt, toe_tip_x_m, xt, yt)]
    out: list[tuple[str, tuple[float, float]]] = []
    for seg, n, (x0, x1, ox, oy) in zip(segments, counts, bounds, strict=True):
        xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
        out += [(seg, (float(x - ox), float(sole_y_m - oy))) for x in xs]
    return out


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------


_FRAME_PREFERENCE = (
    pin.FrameType.BODY,
    pin.FrameType.OP_FRAME,
    pin.FrameType.FIXED_JOINT,
    pin.FrameType.JOINT,
    pin.FrameType.SENSOR,
)


def _frame_id(model: pin.Model, name: str) -> int:
    """Id of frame ``name``; when a link and its joint share the name, the link (BODY)."""
    for ftype in _FRAME_PREFERENCE:
        if model.existFrame(name, ftype):
            return int(model.getFrameId(name, ftype))
    return int(model.getFrameId(name))


class ContactModel:
    """Contact elements bound to a Pinocchio model: frame ids and index arrays set up once.

    Args:
        model: any ``pinocchio.Model`` whose frames carry the elements.
        points: ``[(frame_name, (x, y[, z])), ...]`` or a :class:`ContactPointTable`. When
            several frames share a name (a URDF link and its joint), the BODY frame is used.
        params: element constants (:class:`ContactParams`).

    Raises:
        KeyError: a frame name is not in the model (the message lists the model's frames).

    The model keeps scratch buffers (frame Jacobians, rotations) between calls: like
    ``pin.Data``, use one ``ContactModel`` per thread.
    """

    def __init__(
        self,
        model: pin.Model,
        points: Sequence[tuple[str, Sequence[float]]] | ContactPointTable,
        params: ContactParams | None = None,
    ) -> None:
        table = (
            points
            if isinstance(points, ContactPointTable)
            else (ContactPointTable.from_points(points))
        )
        self.table = table
        self.params = params if params is not None else ContactParams.default()
        self.nv = int(model.nv)
        names = [f.name for f in model.frames]
        unique: list[str] = []
        for name in table.frames:
            if name not in unique:
                unique.append(name)
        missing = [n for n in unique if not model.existFrame(n)]
        if missing:
            raise KeyError(f"contact frame(s) {missing} not in the model; its frames: {names}")
        self.frame_names: tuple[str, ...] = tuple(unique)
        self.frame_ids: tuple[int, ...] = tuple(_frame_id(model, n) for n in unique)
        which = np.array([unique.index(n) for n in table.frames], dtype=np.intp)
        self.point_frame = which  # frame slot per element, table order
        self.local = np.ascontiguousarray(table.positions)  # (n, 3), table order
        self.area = self.params.area_factor * np.asarray(table.area_factors, dtype=float)
        self.n_points = len(table)
        self.n_frames = len(unique)
        rows = np.arange(self.n_points)
        # (n, n_frames) element -> frame incidence; (n, 4 n_frames) [local, 1] in its block
        self._one_hot = np.zeros((self.n_points, self.n_frames))
        self._one_hot[rows, which] = 1.0
        self._local_h = np.zeros((self.n_points, 4 * self.n_frames))
        for c in range(3):
            self._local_h[rows, 4 * which + c] = self.local[:, c]
        self._local_h[rows, 4 * which + 3] = 1.0
        # scratch buffers reused by every call: frame placements and Jacobians
        self._H = np.zeros((self.n_frames, 4, 4))
        self._J = np.zeros((self.n_frames, 6, self.nv))
        # elastic energy of the smoothed onset region, for :func:`elastic_energy`
        p = self.params
        w = p.penetration_smoothing_m
        gx, gw = np.polynomial.legendre.leggauss(24)
        self._gl = (0.5 * (gx + 1.0), 0.5 * gw)
        self._energy_ramp = (
            p.stiffness
            * w
            * float(np.sum(self._gl[1] * smooth_ramp(w * self._gl[0], w) ** p.stiffness_exponent))
            if w > 0
            else 0.0
        )

    def __repr__(self) -> str:
        return (
            f"ContactModel({self.n_points} points on frames {list(self.frame_names)}, "
            f"{self.params!r})"
        )

    def indices(self, frame_substring: str) -> np.ndarray:
        """Element indices (table order) whose frame name contains ``frame_substring``."""
        return np.array(
            [i for i, f in enumerate(self.table.frames) if frame_substring in f], dtype=np.intp
        )


@dataclass(frozen=True, eq=False)
class ContactState:
    """Everything :func:`contact_dynamics` computed at one (q, v) (world frame, SI units)."""

    positions: np.ndarray  # (n, 3) m
    velocities: np.ndarray  # (n, 3) m/s
    forces: np.ndarray  # (n, 3) N on the body
    generalized: np.ndarray  # (nv,) generalised forces J^T f


@dataclass(frozen=True, eq=False)
class GroundReaction:
    """Summed ground reaction on the body (world frame).

    Attributes:
        force: (3,) N.
        moment_z: moment about the world z axis through the world origin, N m.
        cop: (3,) centre of pressure on the ground plane, m (NaN when no normal force).
    """

    force: np.ndarray
    moment_z: float
    cop: np.ndarray

    @property
    def fx(self) -> float:
        return float(self.force[0])

    @property
    def fy(self) -> float:
        return float(self.force[1])


# ---------------------------------------------------------------------------------------------
# kinematics, forces, generalised forces
# ---------------------------------------------------------------------------------------------


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (n, 3) arrays (faster than ``np.cross`` for small n)."""
    out = np.empty_like(a)
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out[:, 0] = a1 * b2 - a2 * b1
    out[:, 1] = a2 * b0 - a0 * b2
    out[:, 2] = a0 * b1 - a1 * b0
    return out


def _frame_jacobians(cm: ContactModel, model: pin.Model, data: pin.Data) -> None:
    """Fill frame placements and LOCAL_WORLD_ALIGNED Jacobians (joint Jacobians done)."""
    for k, fid in enumerate(cm.frame_ids):
        cm._J[k] = pin.getFrameJacobian(model, data, fid, _LWA)  # also updates data.oMf
        cm._H[k] = data.oMf[fid].homogeneous


def _points_from_frames(
    cm: ContactModel, v: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Element positions, velocities (if ``v``) and offsets from their frame origins."""
    # block [R_k^T; t_k^T] (4 x 3) per frame, stacked: pos = [local_i, 1] @ block_k
    blocks = cm._H[:, :3, :].transpose(0, 2, 1).reshape(4 * cm.n_frames, 3)
    pos = cm._local_h @ blocks
    r = pos - cm._one_hot @ cm._H[:, :3, 3]
    if v is None:
        return pos, None, r
    fv = cm._one_hot @ (cm._J @ v)  # (n, 6) frame-origin [linear; angular] velocity
    vel = fv[:, :3] + _cross(fv[:, 3:], r)
    return pos, vel, r


def contact_points_state(
    cm: ContactModel, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World positions (m) and velocities (m/s) of all elements, each (n, 3), table order.

    Runs ``pin.computeJointJacobians(model, data, q)`` (which includes the forward kinematics
    of ``q``); afterwards :func:`generalized_contact_forces` may be called with
    ``kinematics_done=True`` for the same ``q``.
    """
    pin.computeJointJacobians(model, data, q)
    _frame_jacobians(cm, model, data)
    pos, vel, _ = _points_from_frames(cm, np.asarray(v, dtype=float))
    return pos, vel  # type: ignore[return-value]


def _normal_and_penetration(cm: ContactModel, pos: np.ndarray, vel: np.ndarray):
    p = cm.params
    return normal_force(NUMPY, p, p.ground_height_m - pos[:, 1], -vel[:, 1], cm.area)


def normal_forces(cm: ContactModel, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """(n,) normal (vertical, +y) force of each element on the body, N; always >= 0."""
    return _normal_and_penetration(cm, pos, vel)[0]


def contact_forces(cm: ContactModel, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """(n, 3) force of the ground on the body at each element, world frame, N.

    ``pos``/``vel`` are world positions (m) and velocities (m/s) from
    :func:`contact_points_state`. Column 1 is the normal force, columns 0 and 2 the smoothed
    Coulomb friction, opposing the tangential velocity and bounded by ``mu f_n``.
    """
    fn = normal_forces(cm, pos, vel)
    fx, fz = friction_force(NUMPY, cm.params, fn, vel[:, 0], vel[:, 2])
    out = np.empty((fn.shape[0], 3))
    out[:, 0] = fx
    out[:, 1] = fn
    out[:, 2] = fz
    return out


def elastic_energy(cm: ContactModel, pos: np.ndarray) -> float:
    """Energy (J) stored in the elastic parts of all elements: sum A int_0^d a s^b ds.

    Uses the smoothed penetration, so ``-d(energy)/d(p_y)`` equals the elastic normal force
    exactly (the force ramp of ``force_smoothing_N`` aside). For energy-balance checks.
    """
    p = cm.params
    raw = p.ground_height_m - pos[:, 1]
    w = p.penetration_smoothing_m
    b = p.stiffness_exponent
    e = np.zeros_like(raw)
    deep = raw >= w
    if w > 0:
        e[deep] = cm._energy_ramp + p.stiffness * (raw[deep] ** (b + 1) - w ** (b + 1)) / (b + 1)
        shallow = (raw > 0) & ~deep
        if np.any(shallow):
            x, wt = cm._gl
            s = raw[shallow, None] * x[None, :]
            e[shallow] = p.stiffness * raw[shallow] * np.sum(wt * smooth_ramp(s, w) ** b, axis=1)
    else:
        e[deep] = p.stiffness * raw[deep] ** (b + 1) / (b + 1)
    return float(np.sum(cm.area * e))


def _frame_wrenches(cm: ContactModel, forces: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(n_frames, 6) [force; moment about frame origin] summed per frame, world axes."""
    wr = np.empty((cm.n_points, 6))
    wr[:, :3] = forces
    wr[:, 3:] = _cross(r, forces)
    return cm._one_hot.T @ wr


def _tau(cm: ContactModel, wrench: np.ndarray) -> np.ndarray:
    return cm._J.reshape(6 * cm.n_frames, cm.nv).T @ wrench.reshape(-1)


def generalized_contact_forces(
    cm: ContactModel,
    model: pin.Model,
    data: pin.Data,
    q: np.ndarray,
    forces: np.ndarray,
    kinematics_done: bool = False,
) -> np.ndarray:
    """Generalised forces ``sum_i J_i^T f_i`` (nv,) of element forces (n, 3) in world frame.

    Per segment frame the element forces are reduced to one wrench at the frame origin (world
    axes) and mapped with the frame's ``LOCAL_WORLD_ALIGNED`` Jacobian: identical to the
    per-point Jacobians, at one ``getFrameJacobian`` per frame. With ``kinematics_done=True``
    the frame Jacobians from the last :func:`contact_points_state` call of ``cm`` (same
    ``q``, same ``data``) are reused.
    """
    if not kinematics_done:
        pin.computeJointJacobians(model, data, q)
        _frame_jacobians(cm, model, data)
    _, _, r = _points_from_frames(cm, None)
    return _tau(cm, _frame_wrenches(cm, np.asarray(forces, dtype=float), r))


def contact_dynamics(
    cm: ContactModel, model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray
) -> ContactState:
    """Positions, velocities, forces and generalised forces at (q, v), one kinematics pass."""
    pin.computeJointJacobians(model, data, q)
    _frame_jacobians(cm, model, data)
    pos, vel, r = _points_from_frames(cm, np.asarray(v, dtype=float))
    forces = contact_forces(cm, pos, vel)  # type: ignore[arg-type]
    tau = _tau(cm, _frame_wrenches(cm, forces, r))
    return ContactState(pos, vel, forces, tau)  # type: ignore[arg-type]


def ground_reaction(
    cm: ContactModel,
    forces: np.ndarray,
    pos: np.ndarray | None = None,
    select: np.ndarray | Sequence[int] | None = None,
) -> GroundReaction:
    """Sum of element forces (N), optionally restricted to ``select`` (indices or a mask).

    With ``pos`` (element positions, m) also the moment about world z through the origin and
    the centre of pressure on the ground plane: ``x_cop = (M_z + y_g F_x) / F_y``
    (``z_cop`` analogously, from the moment about x); NaN when ``F_y <= 0``.
    """
    f = forces if select is None else forces[select]
    total = f.sum(axis=0)
    if pos is None:
        return GroundReaction(total, float("nan"), np.full(3, np.nan))
    ps = pos if select is None else pos[select]
    yg = cm.params.ground_height_m
    with np.errstate(divide="ignore", invalid="ignore"):  # F_y <= 0: no centre (NaN below)
        mz, (cop_x, cop_z) = pressure_moment_and_centre(np.sum, f.T, ps.T, total, yg)
    cop = np.array([cop_x, yg, cop_z]) if total[1] > 0 else np.full(3, np.nan)
    return GroundReaction(total, float(mz), cop)


def pressure_moment_and_centre(
    total_of: Any, f: Any, pos: Any, total: Any, ground_y_m: float
) -> tuple[Any, tuple[Any, Any]]:
    """The moment about world z through the origin of element forces ``f`` at ``pos`` (rows
    x, y, z; ``total``: their sums, ``total_of`` sums a row) and the centre of pressure on
    the ground plane y = ``ground_y_m``: ``x_cop = (M_z + y_g F_x) / F_y``, ``z_cop =
    (y_g F_z - M_x) / F_y`` (undefined where F_y <= 0). numpy (np.sum) or CasADi (ca.sum1)."""
    mz = total_of(pos[0] * f[1] - pos[1] * f[0])
    mx = total_of(pos[1] * f[2] - pos[2] * f[1])
    return mz, ((mz + ground_y_m * total[0]) / total[1], (ground_y_m * total[2] - mx) / total[1])
