"""Musculotendon paths: lengths, lengthening velocities and moment arms.

A path is an ordered list of points, each fixed in (or, for a *moving* point, sliding in) the
frame of one segment of a :class:`~histmuscle.model.body.Body`. The MTU length is the sum of the
straight segments between consecutive points (no wrapping surfaces). Moment arms follow the
convention of OpenSim: ``r = -dL/dq`` (so that the generalised force of a muscle with tension
``F`` is ``tau = r^T F``), computed analytically from joint Jacobians, including the
dependence of moving points on their driving coordinate.

Layout (model separate from data): :class:`MuscleTable` holds the validated, immutable
parameters read from ``data/jumper_muscles.csv`` (+ path files); :class:`MusclePaths` holds
the set-up work (joint ids, local point arrays, index arrays, spline coefficients);
the algorithms are plain functions taking ``(paths, data, q[, v])`` where ``data`` is a
``pin.Data`` from :meth:`Body.new_data`.

Moving points use the cubic spline of Forsythe, Malcolm & Moler (1977, *Computer Methods for
Mathematical Computations*, routine SPLINE): end conditions match the third derivative of
the cubic through the first (last) four knots. This is the end condition of SIMM's splines,
which OpenSim's ``SimmSpline`` carries over.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from histmuscle.model.body import Body, check_vector
from histmuscle.resources import data_file

__all__ = [
    "FMMSpline",
    "PathPoint",
    "MuscleTable",
    "MusclePaths",
    "fmm_spline",
    "load_muscle_table",
    "path_points",
    "world_points",
    "segment_directions",
    "mtu_lengths",
    "mtu_lengths_and_velocities",
    "moment_arms",
    "PathKinematics",
    "path_kinematics",
    "path_generalized_forces",
]


# --------------------------------------------------------------------------------------------
# Splines (SIMM / Forsythe-Malcolm-Moler end conditions)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FMMSpline:
    """Piecewise cubic ``s(x) = a_i + b_i h + c_i h^2 + d_i h^3``, ``h = x - x_i``.

    Outside ``[x_0, x_n]`` the first/last cubic is extended.
    """

    knots: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def __call__(self, x: float | np.ndarray) -> np.ndarray:
        """Value at ``x``."""
        i, h = self._interval(x)
        return self.a[i] + h * (self.b[i] + h * (self.c[i] + h * self.d[i]))

    def _interval(self, x: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.knots, x, side="right") - 1, 0, len(self.knots) - 2)
        return i, x - self.knots[i]


def fmm_spline(x: Sequence[float], y: Sequence[float]) -> FMMSpline:
    """Interpolating cubic spline with Forsythe-Malcolm-Moler end conditions.

    ``x`` strictly increasing, at least 2 knots (2 knots: a straight line; 3 knots: the
    end third derivatives are set to zero). Cubic data are reproduced exactly for >= 4 knots.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if x.ndim != 1 or y.shape != x.shape or n < 2:
        raise ValueError("spline needs 1-D x and y of equal length >= 2")
    if not np.all(np.diff(x) > 0):
        raise ValueError("spline knots must be strictly increasing")
    if n == 2:
        slope = (y[1] - y[0]) / (x[1] - x[0])
        z = np.zeros(2)
        return FMMSpline(x, y.copy(), np.array([slope, slope]), z, z.copy())
    h = np.diff(x)
    dy = np.diff(y) / h
    # Tridiagonal system for sigma_i = s''(x_i)/6 (FMM formulation).
    diag = np.empty(n)
    rhs = np.empty(n)
    diag[0] = -h[0]
    diag[-1] = -h[-1]
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    rhs[1:-1] = dy[1:] - dy[:-1]
    rhs[0] = rhs[-1] = 0.0
    if n > 3:
        r0 = rhs[2] / (x[3] - x[1]) - rhs[1] / (x[2] - x[0])
        rn = rhs[-2] / (x[-1] - x[-3]) - rhs[-3] / (x[-2] - x[-4])
        rhs[0] = r0 * h[0] ** 2 / (x[3] - x[0])
        rhs[-1] = -rn * h[-1] ** 2 / (x[-1] - x[-4])
    off = h  # off-diagonal entries (symmetric)
    for i in range(1, n):
        t = off[i - 1] / diag[i - 1]
        diag[i] -= t * off[i - 1]
        rhs[i] -= t * rhs[i - 1]
    sig = np.empty(n)
    sig[-1] = rhs[-1] / diag[-1]
    for i in range(n - 2, -1, -1):
        sig[i] = (rhs[i] - off[i] * sig[i + 1]) / diag[i]
    b = np.empty(n)
    c = 3.0 * sig
    d = np.empty(n)
    b[:-1] = dy - h * (sig[1:] + 2.0 * sig[:-1])
    d[:-1] = (sig[1:] - sig[:-1]) / h
    b[-1] = dy[-1] + h[-1] * (sig[-2] + 2.0 * sig[-1])
    d[-1] = d[-2]
    return FMMSpline(x, y.copy(), b, c, d)


# --------------------------------------------------------------------------------------------
# Muscle table (parameters + path geometry), validated once
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathPoint:
    """One path point in the frame of ``segment`` (a frame name of the body), metres.

    A moving point (``coordinate`` is a joint name) has its local x, y given by splines of that
    joint's angle through ``knots_rad`` / ``x_values_m`` / ``y_values_m``; ``position_m`` then
    holds the local position at angle 0 (informative only).
    """

    segment: str
    position_m: tuple[float, float, float]
    coordinate: str | None = None
    knots_rad: tuple[float, ...] = ()
    x_values_m: tuple[float, ...] = ()
    y_values_m: tuple[float, ...] = ()


_NUMERIC_COLUMNS = ("fmax_N", "l_opt_m", "tendon_slack_m", "pennation_rad", "vmax_lopt_per_s")


@dataclass(frozen=True)
class MuscleTable:
    """Rows of ``data/jumper_muscles.csv`` with their paths; arrays are (n_mtu,) in SI units."""

    names: tuple[str, ...]
    groups: tuple[str, ...]
    sides: tuple[str, ...]
    fmax_N: np.ndarray
    l_opt_m: np.ndarray
    tendon_slack_m: np.ndarray
    pennation_rad: np.ndarray
    vmax_lopt_per_s: np.ndarray
    paths: tuple[tuple[PathPoint, ...], ...]
    sources: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        n = len(self.names)
        if n == 0:
            raise ValueError("muscle table is empty")
        if len(set(self.names)) != n:
            raise ValueError("muscle names must be unique")
        for attr in ("groups", "sides", "paths"):
            if len(getattr(self, attr)) != n:
                raise ValueError(f"muscle table: {attr} has {len(getattr(self, attr))} != {n}")
        for attr in _NUMERIC_COLUMNS:
            arr = np.asarray(getattr(self, attr), dtype=float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"muscle table: {attr} must be {n} finite numbers")
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        for attr in ("fmax_N", "l_opt_m", "tendon_slack_m", "vmax_lopt_per_s"):
            bad = np.flatnonzero(getattr(self, attr) <= 0)
            if bad.size:
                raise ValueError(f"muscle table: {attr} must be > 0 (e.g. {self.names[bad[0]]})")
        bad = np.flatnonzero((self.pennation_rad < 0) | (self.pennation_rad >= np.pi / 2))
        if bad.size:
            raise ValueError(f"pennation must be in [0, pi/2) rad ({self.names[bad[0]]})")
        for name, pts in zip(self.names, self.paths, strict=True):
            if len(pts) < 2:
                raise ValueError(f"muscle {name!r} needs at least 2 path points")

    @property
    def n(self) -> int:
        """Number of MTUs."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Row of MTU ``name``; KeyError listing the names if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no MTU {name!r}; available: {', '.join(self.names)}") from None


def _read_csv(path: Path) -> list[dict[str, str]]:
    """CSV rows as dicts, skipping ``#`` comment lines; errors name the file."""
    if not path.is_file():
        raise FileNotFoundError(f"muscle data file not found: {path}")
    with path.open(newline="") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    rows = list(csv.DictReader(lines))
    if not rows:
        raise ValueError(f"{path}: no data rows")
    return rows


def load_muscle_table(
    path: str | Path | None = None,
    paths_path: str | Path | None = None,
    moving_path: str | Path | None = None,
) -> MuscleTable:
    """Read the muscle table, its path points and its moving-point splines.

    Defaults: ``data/jumper_muscles.csv``, ``data/jumper_muscle_paths.csv`` and
    ``data/jumper_moving_points.csv``; when only ``path`` is given the two others are looked
    for next to it with the same stem prefix replaced (``*_muscles.csv`` ->
    ``*_muscle_paths.csv``, ``*_moving_points.csv``).
    """
    path = Path(path) if path is not None else data_file("jumper_muscles.csv")
    stem = path.name.replace("_muscles.csv", "")
    if paths_path is None:
        paths_path = path.with_name(f"{stem}_muscle_paths.csv")
    if moving_path is None:
        moving_path = path.with_name(f"{stem}_moving_points.csv")
    paths_path, moving_path = Path(paths_path), Path(moving_path)

    rows = _read_csv(path)
    missing = {"name", "group", "side", *_NUMERIC_COLUMNS} - set(rows[0])
    if missing:
        raise ValueError(f"{path}: missing columns {sorted(missing)}")
    try:
        num = {k: np.array([float(r[k]) for r in rows]) for k in _NUMERIC_COLUMNS}
    except ValueError as exc:
        raise ValueError(f"{path}: non-numeric value ({exc})") from None
    names = tuple(r["name"] for r in rows)

    knots: dict[tuple[str, int, str], list[tuple[float, float]]] = {}
    if moving_path.is_file():
        for r in _read_csv(moving_path):
            key = (r["muscle"], int(r["order"]), r["axis"])
            knots.setdefault(key, []).append((float(r["knot_rad"]), float(r["value_m"])))

    pts: dict[str, list[tuple[int, PathPoint]]] = {n: [] for n in names}
    for r in _read_csv(paths_path):
        m = r["muscle"]
        if m not in pts:
            raise ValueError(f"{paths_path}: path point for unknown muscle {m!r}")
        order = int(r["order"])
        pos = (float(r["x_m"]), float(r["y_m"]), float(r.get("z_m") or 0.0))
        coord = (r.get("moving_coordinate") or "").strip() or None
        if coord is None:
            pts[m].append((order, PathPoint(r["segment"], pos)))
            continue
        kx, ky = knots.get((m, order, "x")), knots.get((m, order, "y"))
        if not kx or not ky:
            raise ValueError(f"{moving_path}: no spline knots for moving point {m} #{order}")
        (knots_x, xs), (knots_y, ys) = zip(*sorted(kx)), zip(*sorted(ky))
        if knots_x != knots_y:
            raise ValueError(f"{moving_path}: x and y knots of {m} #{order} differ")
        pts[m].append((order, PathPoint(r["segment"], pos, coord, knots_x, xs, ys)))
    paths = tuple(tuple(p for _, p in sorted(pts[n], key=lambda t: t[0])) for n in names)
    return MuscleTable(
        names=names,
        groups=tuple(r["group"] for r in rows),
        sides=tuple(r["side"] for r in rows),
        **num,
        paths=paths,
        sources=tuple(r.get("source", "") for r in rows),
    )


# --------------------------------------------------------------------------------------------
# Set-up: index arrays and local geometry
# --------------------------------------------------------------------------------------------


class MusclePaths:
    """Set-up of the paths of ``table`` on ``body`` (done once, outside any RHS).

    Attributes (read-only by convention): ``n_mtu``, ``n_points``, ``names``, and the set-up
    arrays that other evaluators of the same paths (the reference engine's generalized forces,
    the symbolic body's lengths) build on:

    - ``local_points`` (n_points, 3): each point in its parent joint's frame (a moving point's
      entry is overwritten by its splines at ``q``);
    - ``point_joints``: the joints that carry points, ascending; ``point_slot`` (n_points,):
      each point's index into ``point_joints``;
    - ``segment_start``, ``segment_end``, ``segment_muscle`` (n_segments,): the two points of
      each segment between consecutive points of one muscle, and that muscle;
    - ``segment_to_point`` (n_points, n_segments): a point's force from the segment forces
      (+1 at the start, -1 at the end); ``point_to_slot`` (len(point_joints), n_points): sums
      point quantities per joint slot;
    - moving points (those with a ``coordinate``), one row each: ``moving_index`` (the point),
      ``moving_q`` / ``moving_v`` (the coordinate's index in q / v), ``moving_knots``
      (padded with inf), ``moving_n_knots``, ``moving_coef`` (point, axis x/y, powers a..d,
      interval), ``moving_z`` (the constant local z), ``moving_rotation`` /
      ``moving_translation`` (the frame's placement in its joint) and ``moving_identity``
      (True if every such placement is the identity).
    """

    def __init__(self, body: Body, table: MuscleTable) -> None:
        model = body.model
        self.body = body
        self.table = table
        self.names = table.names
        self.n_mtu = table.n
        joint_of_point: list[int] = []
        local: list[np.ndarray] = []
        muscle_of_point: list[int] = []
        moving: list[tuple[int, PathPoint, pin.SE3]] = []
        for m, pts in enumerate(table.paths):
            for p in pts:
                fid = body.frame_id(p.segment)
                frame = model.frames[fid]
                k = len(local)
                joint_of_point.append(int(frame.parentJoint))
                local.append(frame.placement.act(np.asarray(p.position_m, dtype=float)))
                muscle_of_point.append(m)
                if p.coordinate is not None:
                    moving.append((k, p, frame.placement))
        self.n_points = len(local)
        self.local_points = np.array(local)
        mop = np.array(muscle_of_point)
        self._starts = np.flatnonzero(np.r_[True, mop[1:] != mop[:-1]])
        # Segments between consecutive points of the same muscle.
        same = mop[1:] == mop[:-1]
        self.segment_start = np.flatnonzero(same)
        self.segment_end = self.segment_start + 1
        self.segment_muscle = mop[self.segment_start]
        # Unique joints carrying points, and the slot of each point in that list.
        self.point_joints = [int(j) for j in np.unique(joint_of_point)]
        slot = {j: i for i, j in enumerate(self.point_joints)}
        self.point_slot = np.array([slot[j] for j in joint_of_point], dtype=int)
        # Moving points: spline tables padded to a common number of knots.
        self.moving_index = np.array([k for k, _, _ in moving], dtype=int)
        self.moving_rotation = np.array([pl.rotation for _, _, pl in moving]).reshape(-1, 3, 3)
        self.moving_translation = np.array([pl.translation for _, _, pl in moving]).reshape(-1, 3)
        self.moving_q = np.empty(len(moving), dtype=int)
        self.moving_v = np.empty(len(moving), dtype=int)
        nk = max((len(p.knots_rad) for _, p, _ in moving), default=2)
        nm = len(moving)
        self.moving_knots = np.full((nm, nk), np.inf)
        self.moving_n_knots = np.empty(nm, dtype=int)
        self.moving_coef = np.zeros((nm, 2, 4, nk))  # point, axis, (a,b,c,d), interval
        for i, (_, p, _) in enumerate(moving):
            jid = model.getJointId(p.coordinate) if model.existJointName(p.coordinate) else None
            if jid is None or model.joints[jid].nq != 1:
                raise ValueError(
                    f"moving point on {p.segment!r}: coordinate {p.coordinate!r} is not a "
                    "1-DOF joint of the model"
                )
            self.moving_q[i] = model.joints[jid].idx_q
            self.moving_v[i] = model.joints[jid].idx_v
            n = len(p.knots_rad)
            self.moving_knots[i, :n] = p.knots_rad
            self.moving_n_knots[i] = n
            for ax, vals in enumerate((p.x_values_m, p.y_values_m)):
                s = fmm_spline(p.knots_rad, vals)
                self.moving_coef[i, ax, :, :n] = np.array([s.a, s.b, s.c, s.d])
        self.moving_identity = bool(
            np.allclose(self.moving_rotation, np.eye(3))
            and np.allclose(self.moving_translation, 0.0)
        )
        self.moving_z = np.array([p.position_m[2] for _, p, _ in moving], dtype=float)
        self._nv = model.nv
        self._nq = model.nq
        self._setup_fused(model)

    def _setup_fused(self, model: pin.Model) -> None:
        """Arrays of the one-pass evaluation (:func:`path_kinematics`)."""
        nj, n_pt = len(self.point_joints), self.n_points
        # pts = A @ blocks, blocks = [R_k^T; t_k^T] stacked per joint slot (4 nj x 3).
        A = np.zeros((n_pt, 4 * nj))
        for k in range(n_pt):
            c = 4 * self.point_slot[k]
            A[k, c : c + 3] = self.local_points[k]
            A[k, c + 3] = 1.0
        self._A = A
        self._mov_cols = (4 * self.point_slot[self.moving_index])[:, None] + np.arange(3)[None, :]
        # Coefficients flattened to (point, interval, axis*4 + power) for one fancy index.
        nm, nk = self.moving_knots.shape
        self._coef_rows = np.ascontiguousarray(
            self.moving_coef.transpose(0, 3, 2, 1).reshape(nm * nk, 4, 2)
        )  # (point*interval, pow, ax)
        self._kn_flat = self.moving_knots.ravel().copy()
        self._mov_base = np.arange(nm) * nk
        self._kn_inner = np.ascontiguousarray(self.moving_knots[:, 1:])
        if self.moving_identity:  # the local z of a moving point is constant
            A[self.moving_index, 4 * self.point_slot[self.moving_index] + 2] = self.moving_z
        # Support of each joint slot: S[dof, slot] = 1 if dof moves the slot's joint.
        parents = list(model.parents)
        S = np.zeros((model.nv, nj))
        for slot, j in enumerate(self.point_joints):
            a = j
            while a > 0:
                jm = model.joints[a]
                S[jm.idx_v : jm.idx_v + jm.nv, slot] = 1.0
                a = parents[a]
        self._support = S
        n_seg = self.segment_start.size
        # Point forces from segment forces (+u at a, -u at b), then per joint slot.
        seg_to_pt = np.zeros((n_pt, n_seg))
        seg_to_pt[self.segment_start, np.arange(n_seg)] = 1.0
        seg_to_pt[self.segment_end, np.arange(n_seg)] = -1.0
        self.segment_to_point = seg_to_pt
        pt_to_slot = np.zeros((nj, n_pt))
        pt_to_slot[self.point_slot, np.arange(n_pt)] = 1.0
        self.point_to_slot = pt_to_slot
        seg_to_mtu = np.zeros((self.n_mtu, n_seg))
        seg_to_mtu[self.segment_muscle, np.arange(n_seg)] = 1.0
        self._seg_to_mtu = seg_to_mtu
        self._mov_slot = self.point_slot[self.moving_index]

    # -- moving points -------------------------------------------------------------------
    def _moving_local(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local positions (nm,3) in the joint frames and their d/dtheta (nm,3)."""
        th = q[self.moving_q]
        i = np.sum(th[:, None] >= self.moving_knots[:, 1:], axis=1)
        i = np.minimum(i, self.moving_n_knots - 2)
        rows = np.arange(th.size)
        h = th - self.moving_knots[rows, i]
        c = self.moving_coef[rows, :, :, i]  # (nm, 2, 4)
        val = c[:, :, 0] + h[:, None] * (
            c[:, :, 1] + h[:, None] * (c[:, :, 2] + h[:, None] * c[:, :, 3])
        )
        der = c[:, :, 1] + h[:, None] * (2.0 * c[:, :, 2] + 3.0 * h[:, None] * c[:, :, 3])
        p = np.column_stack([val, self.moving_z])
        dp = np.column_stack([der, np.zeros(th.size)])
        if not self.moving_identity:
            p = np.einsum("kij,kj->ki", self.moving_rotation, p) + self.moving_translation
            dp = np.einsum("kij,kj->ki", self.moving_rotation, dp)
        return p, dp

    def _local_points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        if self.moving_index.size == 0:
            return self.local_points, None
        local = self.local_points.copy()
        p, dp = self._moving_local(q)
        local[self.moving_index] = p
        return local, dp

    def _placements(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        oMi = data.oMi
        H = np.array([oMi[j].homogeneous for j in self.point_joints])
        return H[:, :3, :3], H[:, :3, 3]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n,3) arrays (faster than np.cross for small n)."""
    out = np.empty_like(b)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _check_q(paths: MusclePaths, q: np.ndarray) -> np.ndarray:
    return check_vector(q, paths._nq, "q")


def world_points(
    paths: MusclePaths, data: pin.Data, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """After forward kinematics in ``data`` at ``q``: world points (n_points, 3), their offsets
    ``r = R p`` from their joints (n_points, 3), the joints' rotations (len(point_joints),
    3, 3) and the moving points' local d/dtheta (None without moving points)."""
    rot, trans = paths._placements(data)
    local, dp = paths._local_points(q)
    r = np.einsum("kij,kj->ki", rot[paths.point_slot], local)
    return trans[paths.point_slot] + r, r, rot, dp


def segment_directions(paths: MusclePaths, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths (n_segments,) and unit vectors start to end (n_segments, 3) of the segments of
    the world points ``pts``; raises if two consecutive points of a muscle coincide."""
    d = pts[paths.segment_end] - pts[paths.segment_start]
    ln = np.sqrt(np.einsum("ki,ki->k", d, d))
    if np.any(ln < 1e-12):
        k = int(np.argmin(ln))
        raise ValueError(
            f"two consecutive path points of {paths.names[paths.segment_muscle[k]]!r}"
            " coincide; the length is not differentiable there"
        )
    return ln, d / ln[:, None]


def path_points(paths: MusclePaths, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """World positions (n_points, 3) of all path points, metres, muscle by muscle."""
    q = _check_q(paths, q)
    pin.forwardKinematics(paths.body.model, data, q)
    return world_points(paths, data, q)[0]


def mtu_lengths(paths: MusclePaths, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """MTU lengths (n_mtu,), metres, at configuration ``q`` (nq,)."""
    q = _check_q(paths, q)
    pin.forwardKinematics(paths.body.model, data, q)
    pts = world_points(paths, data, q)[0]
    ln, _ = segment_directions(paths, pts)
    return np.bincount(paths.segment_muscle, weights=ln, minlength=paths.n_mtu)


def mtu_lengths_and_velocities(
    paths: MusclePaths, data: pin.Data, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """MTU lengths L (m) and lengthening velocities dL/dt (m/s), each (n_mtu,).

    One forward-kinematics pass with velocities; no Jacobians (fast path for an ODE RHS).
    """
    q = _check_q(paths, q)
    v = check_vector(v, paths._nv, "v")
    model = paths.body.model
    pin.forwardKinematics(model, data, q, v)
    pts, r, rot, dp = world_points(paths, data, q)
    vel = data.v
    V = np.array([vel[j].vector for j in paths.point_joints])  # (nj, 6) local [linear, angular]
    # Local (joint-frame) spatial velocity -> world: v_o = R v_lin, w = R w_loc.
    v_o = np.einsum("kij,kj->ki", rot, V[:, :3])
    w = np.einsum("kij,kj->ki", rot, V[:, 3:])
    s = paths.point_slot
    vp = v_o[s] + _cross(w[s], r)
    if dp is not None:
        mi = paths.moving_index
        vp[mi] += np.einsum("kij,kj->ki", rot[s[mi]], dp) * v[paths.moving_v][:, None]
    ln, u = segment_directions(paths, pts)
    rate = np.einsum("ki,ki->k", u, vp[paths.segment_end] - vp[paths.segment_start])
    L = np.bincount(paths.segment_muscle, weights=ln, minlength=paths.n_mtu)
    Ld = np.bincount(paths.segment_muscle, weights=rate, minlength=paths.n_mtu)
    return L, Ld


def moment_arms(paths: MusclePaths, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Moment arms ``R = -dL/dq`` (n_mtu, nv), metres (or dimensionless for prismatic dofs).

    Generalised force of MTU tensions ``F`` (N): ``tau = R.T @ F``. Requires nq == nv
    (derivatives are taken with respect to the velocity coordinates).
    """
    q = _check_q(paths, q)
    model = paths.body.model
    pin.computeJointJacobians(model, data, q)
    pts, r, rot, dp = world_points(paths, data, q)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    J = np.zeros((len(paths.point_joints), 6, model.nv))
    for k, j in enumerate(paths.point_joints):
        if j > 0:  # joint 0 (universe) does not move
            J[k] = np.reshape(pin.getJointJacobian(model, data, j, frame), (6, model.nv))
    s = paths.point_slot
    Jv = J[s, :3, :]
    Jw = J[s, 3:, :]
    # v_p = v_o + w x r  ->  J_p = J_v - [r]x J_w = J_v + J_w x r (column-wise).
    Jp = Jv.copy()
    Jp[:, 0] += Jw[:, 1] * r[:, 2, None] - Jw[:, 2] * r[:, 1, None]
    Jp[:, 1] += Jw[:, 2] * r[:, 0, None] - Jw[:, 0] * r[:, 2, None]
    Jp[:, 2] += Jw[:, 0] * r[:, 1, None] - Jw[:, 1] * r[:, 0, None]
    if dp is not None:
        mi = paths.moving_index
        Jp[mi, :, paths.moving_v] += np.einsum("kij,kj->ki", rot[s[mi]], dp)
    _, u = segment_directions(paths, pts)
    g = np.zeros((paths.n_points, 3))
    np.add.at(g, paths.segment_end, u)
    np.subtract.at(g, paths.segment_start, u)
    contrib = np.einsum("ki,kiv->kv", g, Jp)
    dLdq = np.add.reduceat(contrib, paths._starts, axis=0)
    return -dLdq


# --------------------------------------------------------------------------------------------
# One pass for an ODE right-hand side: lengths, rates and generalised forces
# --------------------------------------------------------------------------------------------


@dataclass
class PathKinematics:
    """Result of :func:`path_kinematics` at one ``(q, v)`` (arrays owned by the caller).

    ``L``/``Ld`` (n_mtu,) MTU lengths (m) and lengthening velocities (m/s); ``points`` world
    path points (n_points, 3); ``u`` unit vectors of the segments (a -> b); ``dp_world`` world
    d(point)/d(theta) of the moving points (n_moving, 3), or None.
    """

    L: np.ndarray
    Ld: np.ndarray
    points: np.ndarray
    u: np.ndarray
    dp_world: np.ndarray | None


_POWERS = np.arange(4.0)
_DPOWERS = np.array([1.0, 2.0, 3.0])


def _moving_fused(paths: MusclePaths, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moving-point local x, y (nm, 2) and their d/dtheta (nm, 2) (same splines)."""
    i = np.minimum((th[:, None] >= paths._kn_inner).sum(axis=1), paths.moving_n_knots - 2)
    fi = paths._mov_base + i
    h = th - paths._kn_flat[fi]
    c = paths._coef_rows[fi]  # (nm, 4, 2): power, axis
    hp = h[:, None] ** _POWERS  # (nm, 4): 1, h, h^2, h^3
    val = np.einsum("kp,kpa->ka", hp, c)
    der = np.einsum("kp,kpa->ka", hp[:, :3] * _DPOWERS, c[:, 1:])
    return val, der


def path_kinematics(
    paths: MusclePaths, data: pin.Data, q: np.ndarray, v: np.ndarray
) -> PathKinematics:
    """Lengths, lengthening velocities and the geometry for :func:`path_generalized_forces`.

    Requires ``pin.computeJointJacobians(model, data, q)`` already done for this ``q``
    (placements ``data.oMi`` and world joint Jacobians ``data.J``); no further kinematics
    pass. Equal to :func:`mtu_lengths_and_velocities` (tested to 1e-12).
    """
    oMi = data.oMi
    H = np.array([oMi[j].homogeneous for j in paths.point_joints])  # (nj, 4, 4)
    nj = H.shape[0]
    R, t = H[:, :3, :3], H[:, :3, 3]
    # Per joint: point = R l + t, velocity = v_o + w x (R l + t) = [w]x R l + (v_o + w x t)
    # with (v_o, w) the world spatial velocity at the origin; both are [l, 1] @ block.
    Vw = ((data.J * v) @ paths._support).T  # (nj, 6)
    w = Vw[:, 3:]
    wx = np.zeros((nj, 3, 3))
    wx[:, 0, 1], wx[:, 0, 2], wx[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    wx[:, 1, 0], wx[:, 2, 0], wx[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    blocks = np.empty((nj, 4, 6))
    blocks[:, :3, :3] = R.transpose(0, 2, 1)
    blocks[:, 3, :3] = t
    blocks[:, :3, 3:] = (wx @ R).transpose(0, 2, 1)
    blocks[:, 3, 3:] = Vw[:, :3] + (wx @ t[:, :, None])[:, :, 0]
    A = paths._A
    dpw = None
    if paths.moving_index.size:
        A = A.copy()
        val, der = _moving_fused(paths, q[paths.moving_q])
        if paths.moving_identity:
            A[paths.moving_index[:, None], paths._mov_cols[:, :2]] = val
            dpw = np.einsum("kij,kj->ki", R[paths._mov_slot, :, :2], der)
        else:
            nm = val.shape[0]
            p = np.empty((nm, 3))
            p[:, :2] = val
            p[:, 2] = paths.moving_z
            dp = np.zeros((nm, 3))
            dp[:, :2] = der
            p = np.einsum("kij,kj->ki", paths.moving_rotation, p) + paths.moving_translation
            dp = np.einsum("kij,kj->ki", paths.moving_rotation, dp)
            A[paths.moving_index[:, None], paths._mov_cols] = p
            dpw = np.einsum("kij,kj->ki", R[paths._mov_slot], dp)  # world d(point)/d(theta)
    pv = A @ blocks.reshape(4 * nj, 6)
    pts, vp = pv[:, :3], pv[:, 3:]
    if dpw is not None:
        vp[paths.moving_index] += dpw * v[paths.moving_v][:, None]
    dd = pv[paths.segment_end] - pv[paths.segment_start]  # (n_seg, 6): positions and velocities
    d = dd[:, :3]
    ln = np.sqrt(np.einsum("ki,ki->k", d, d))
    if ln.min() < 1e-12:
        segment_directions(paths, pts)  # raises with the muscle's name
    u = d / ln[:, None]
    rate = np.einsum("ki,ki->k", u, dd[:, 3:])
    S = paths._seg_to_mtu
    return PathKinematics(S @ ln, S @ rate, pts, u, dpw)


def path_generalized_forces(
    paths: MusclePaths, data: pin.Data, kin: PathKinematics, force_N: np.ndarray
) -> np.ndarray:
    """``R(q)^T F`` (nv,) for MTU tensions ``force_N``, from :func:`path_kinematics` output.

    Segment forces are reduced to wrenches about the world origin per joint, summed over the
    joints each dof moves, and projected on the world joint Jacobians ``data.J`` (same
    ``data`` and ``q`` as ``kin``). Equal to ``moment_arms(...).T @ F`` (tested).
    """
    fseg = kin.u * np.asarray(force_N)[paths.segment_muscle][:, None]  # pulls a towards b
    f = paths.segment_to_point @ fseg
    pts = kin.points
    wr = np.empty((paths.n_points, 6))
    wr[:, :3] = f
    wr[:, 3:] = _cross(pts, f)
    W = paths.point_to_slot @ wr  # (nj, 6)
    tau = (data.J * (W.T @ paths._support.T)).sum(axis=0)
    if kin.dp_world is not None:
        mi = paths.moving_index
        np.add.at(tau, paths.moving_v, (kin.dp_world * f[mi]).sum(axis=1))
    return tau
