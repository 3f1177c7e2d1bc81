"""Muscle excitation patterns: up to four Hann-window ("Henning") bursts per muscle group.

A burst with onset ``t_on`` (s), offset ``t_off`` (s) and magnitude ``M`` (0..1) is::

    u(t) = M/2 (1 - cos(2 pi (t - t_on) / (t_off - t_on)))   for t_on <= t <= t_off, else 0

(McGowan et al. 2013, after Rankin et al. 2011; the shape is inferred, Rankin's definition
was not found).
Its peak is ``M`` at the burst centre and its integral ``M (t_off - t_on) / 2``. A group's
excitation is the sum of its bursts clipped to ``[min_excitation, max_excitation]``;
``min_excitation`` is 0 and ``max_excitation`` 1 by default (the paper's clip to [0, 1]);
:data:`DEFAULT_MIN_EXCITATION` = 0.01 is the usual floor when a strictly positive excitation
is wanted (e.g. to keep activation dynamics away from zero). A ``max_excitation`` below 1
caps every group (a submaximal control: activation, which follows the excitation with first-
order dynamics, then stays at or below the cap too).

Groups are the 13 of McGowan et al. (2013): :data:`GROUPS`. Both legs share a group's
pattern; a side-specific override is a group named ``"<GROUP>_r"`` or ``"<GROUP>_l"``
(:meth:`ExcitationPattern.columns` picks the right column for a side).

JSON: ``{"VAS": [{"onset_s": 0.1, "offset_s": 0.4, "magnitude": 0.8}, ...], ...}``; keys
starting with ``_`` are comments, except ``"_min_excitation"`` and ``"_max_excitation"``.

Decision vector (optimiser, :meth:`ExcitationPattern.from_vector`): group-major in the
pattern's group order, then burst 1..4, then ``(onset_s, offset_s, magnitude)``; entry
``12 g + 3 k + j`` for group ``g``, burst ``k``, field ``j``; 13 x 4 x 3 = 156 values for the
default groups. Unused burst slots are ``(0, 0, 0)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histmuscle.io.jsonfile import read_json
from histmuscle.maths import NUMPY, MathNamespace

__all__ = [
    "GROUPS",
    "SIDES",
    "MAX_BURSTS",
    "BURST_FIELDS",
    "DEFAULT_MIN_EXCITATION",
    "ExcitationPattern",
    "burst_phase",
    "hann_bursts",
]

GROUPS: tuple[str, ...] = (
    "IL",
    "GMAX",
    "GMED",
    "VAS",
    "RF",
    "HAM",
    "BFsh",
    "GAS",
    "SOL",
    "TA",
    "PR",
    "FLXDG",
    "EXTDG",
)
SIDES: tuple[str, ...] = ("r", "l")
MAX_BURSTS = 4
BURST_FIELDS: tuple[str, ...] = ("onset_s", "offset_s", "magnitude")
DEFAULT_MIN_EXCITATION = 0.01
_TWO_PI = 2.0 * math.pi
_maximum, _minimum = np.maximum, np.minimum


def burst_phase(m: MathNamespace, t: Any, onset_s: Any, omega_rad_per_s: Any) -> Any:
    """The phase of each burst at time ``t`` (s), elementwise: ``omega (t - t_on)`` clipped
    to [0, 2 pi], so that ``1 - cos(phase)`` is 0 outside [t_on, t_off].

    ``omega_rad_per_s`` = 2 pi / (t_off - t_on), 0 for an empty slot (:class:`ExcitationPattern`
    holds it per burst slot, ``slot_omega_rad_per_s``). ``m``: :data:`~histmuscle.maths.NUMPY`
    or :func:`~histmuscle.maths.casadi_namespace`.
    """
    return m.clip((t - onset_s) * omega_rad_per_s, 0.0, _TWO_PI)


def hann_bursts(
    m: MathNamespace, t: Any, onset_s: Any, omega_rad_per_s: Any, half_magnitude: Any
) -> Any:
    """Each burst at time ``t`` (s), elementwise: ``M/2 (1 - cos(phase))`` (phase:
    :func:`burst_phase`; ``half_magnitude`` = M/2). :meth:`ExcitationPattern.evaluate` sums
    the same bursts of a group as ``sum(M/2) - sum(M/2 cos(phase))``, one matrix product for
    all groups."""
    return half_magnitude * (1.0 - m.cos(burst_phase(m, t, onset_s, omega_rad_per_s)))


def _valid_group_names() -> set[str]:
    return set(GROUPS) | {f"{g}_{s}" for g in GROUPS for s in SIDES}


def _check_group_name(name: object) -> str:
    if not isinstance(name, str) or name not in _valid_group_names():
        raise ValueError(
            f"unknown muscle group {name!r}; known: {', '.join(GROUPS)} "
            f"(optionally with a side suffix _r or _l)"
        )
    return name


def _check_burst(group: str, k: int, onset: object, offset: object, mag: object) -> None:
    """Validate one burst (k is 0-based; messages use 1-based burst numbers)."""
    label = f"{group} burst {k + 1}"
    for name, value in zip(BURST_FIELDS, (onset, offset, mag), strict=True):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{label}: {name} must be a number, got {type(value).__name__}")
        if not math.isfinite(float(value)):
            raise ValueError(f"{label}: {name} is not finite ({value})")
    if float(onset) > float(offset):  # type: ignore[arg-type]
        raise ValueError(f"{label}: onset_s {onset} is after offset_s {offset}")
    if not 0.0 <= float(mag) <= 1.0:  # type: ignore[arg-type]
        raise ValueError(f"{label}: magnitude {mag} outside [0, 1]")


@dataclass(frozen=True, eq=False)
class ExcitationPattern:
    """Burst parameters of every muscle group and a fast evaluator.

    Attributes:
        groups: group names (columns of :meth:`evaluate`), e.g. :data:`GROUPS`.
        params: (n_groups, 4, 3) array of ``(onset_s, offset_s, magnitude)`` per burst slot;
            s, s, dimensionless. Unused slots are zeros.
        n_bursts: bursts in use per group (0..4); only these are written to JSON.
        min_excitation: lower clip of the summed excitation (0 <= min < 1).
        max_excitation: upper clip of the summed excitation (min < max <= 1).
    """

    groups: tuple[str, ...]
    params: np.ndarray
    n_bursts: tuple[int, ...] = field(default=None)  # type: ignore[assignment]
    min_excitation: float = 0.0
    max_excitation: float = 1.0

    def __post_init__(self) -> None:
        groups = tuple(self.groups)
        for g in groups:
            _check_group_name(g)
        if len(set(groups)) != len(groups):
            raise ValueError(f"duplicate muscle groups in {groups}")
        p = np.array(self.params, dtype=float)
        if p.shape != (len(groups), MAX_BURSTS, 3):
            raise ValueError(
                f"params must have shape ({len(groups)}, {MAX_BURSTS}, 3), got {p.shape}"
            )
        nb = (MAX_BURSTS,) * len(groups) if self.n_bursts is None else tuple(self.n_bursts)
        if len(nb) != len(groups) or any(not 0 <= int(n) <= MAX_BURSTS for n in nb):
            raise ValueError(f"n_bursts must be {len(groups)} integers in 0..{MAX_BURSTS}")
        nb = tuple(int(n) for n in nb)
        for gi, g in enumerate(groups):
            for k in range(MAX_BURSTS):
                _check_burst(g, k, *p[gi, k])
            if np.any(p[gi, nb[gi] :] != 0.0):
                raise ValueError(f"{g}: burst slots beyond n_bursts={nb[gi]} must be zero")
        umin = self.min_excitation
        if (
            isinstance(umin, bool)
            or not isinstance(umin, (int, float, np.floating))
            or not (math.isfinite(float(umin)) and 0.0 <= float(umin) < 1.0)
        ):
            raise ValueError(f"min_excitation must be a number in [0, 1), got {umin!r}")
        umax = self.max_excitation
        if (
            isinstance(umax, bool)
            or not isinstance(umax, (int, float, np.floating))
            or not (math.isfinite(float(umax)) and float(umin) < float(umax) <= 1.0)
        ):
            raise ValueError(
                f"max_excitation must be a number in (min_excitation={umin}, 1], got {umax!r}"
            )
        p.setflags(write=False)
        object.__setattr__(self, "groups", groups)
        object.__setattr__(self, "params", p)
        object.__setattr__(self, "n_bursts", nb)
        object.__setattr__(self, "min_excitation", float(umin))
        object.__setattr__(self, "max_excitation", float(umax))
        # :func:`hann_bursts`'s arguments per burst slot (n_groups * 4, group-major)
        flat = p.reshape(-1, 3)
        dur = flat[:, 1] - flat[:, 0]
        # bursts shorter than 1 ns contribute nothing (and would overflow 2 pi / duration)
        real = dur > 1e-9
        object.__setattr__(self, "slot_onset_s", flat[:, 0].copy())
        object.__setattr__(
            self, "slot_omega_rad_per_s", np.where(real, _TWO_PI / np.where(real, dur, 1.0), 0.0)
        )
        half = 0.5 * flat[:, 2]
        object.__setattr__(self, "slot_half_magnitude", half)
        sel = np.zeros((len(groups), flat.shape[0]))  # (n_groups, n_slots) block of M/2
        for gi in range(len(groups)):
            block = slice(gi * MAX_BURSTS, (gi + 1) * MAX_BURSTS)
            sel[gi, block] = half[block]
        object.__setattr__(self, "_half_sum", sel.sum(axis=1))
        object.__setattr__(self, "_sel_T", np.ascontiguousarray(sel.T))
        object.__setattr__(self, "_group_index", {g: i for i, g in enumerate(groups)})

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ExcitationPattern):
            return NotImplemented
        return (
            self.groups == other.groups
            and self.n_bursts == other.n_bursts
            and self.min_excitation == other.min_excitation
            and self.max_excitation == other.max_excitation
            and bool(np.array_equal(self.params, other.params))
        )

    __hash__ = object.__hash__

    # ---------------------------------------------------------------------------------------
    # construction
    # ---------------------------------------------------------------------------------------

    @classmethod
    def from_dict(
        cls,
        spec: Mapping[str, object],
        groups: Sequence[str] | None = None,
        require_all: bool = False,
        min_excitation: float | None = None,
        max_excitation: float | None = None,
    ) -> ExcitationPattern:
        """From ``{group: [{"onset_s", "offset_s", "magnitude"}, ...]}``.

        ``groups`` defaults to :data:`GROUPS` followed by any side overrides in ``spec`` (in
        :data:`GROUPS` order). Missing groups get zero excitation, or raise ``ValueError``
        with ``require_all``. ``min_excitation`` / ``max_excitation`` override the
        ``"_min_excitation"`` / ``"_max_excitation"`` entries.
        """
        if not isinstance(spec, Mapping):
            raise ValueError(f"excitation spec must be a JSON object, got {type(spec).__name__}")
        entries = {k: v for k, v in spec.items() if not str(k).startswith("_")}
        for name in entries:
            _check_group_name(name)
        if groups is None:
            overrides = [f"{g}_{s}" for g in GROUPS for s in SIDES if f"{g}_{s}" in entries]
            groups = GROUPS + tuple(overrides)
        groups = tuple(groups)
        extra = [k for k in entries if k not in groups]
        if extra:
            raise ValueError(f"muscle group(s) {extra} are not in the requested groups {groups}")
        if require_all:
            missing = [g for g in groups if g not in entries]
            if missing:
                raise ValueError(f"missing muscle group(s) {missing} (require_all=True)")
        params = np.zeros((len(groups), MAX_BURSTS, 3))
        nb = [0] * len(groups)
        for gi, g in enumerate(groups):
            bursts = entries.get(g, [])
            if not isinstance(bursts, (list, tuple)):
                raise ValueError(f"{g}: expected a list of bursts, got {type(bursts).__name__}")
            if len(bursts) > MAX_BURSTS:
                raise ValueError(f"{g}: {len(bursts)} bursts given, at most {MAX_BURSTS} allowed")
            for k, b in enumerate(bursts):
                label = f"{g} burst {k + 1}"
                if not isinstance(b, Mapping):
                    raise ValueError(f"{label}: expected an object with {BURST_FIELDS}")
                unknown = sorted(set(b) - set(BURST_FIELDS))
                if unknown:
                    raise ValueError(f"{label}: unknown key(s) {unknown}; allowed {BURST_FIELDS}")
                missing = [f for f in BURST_FIELDS if f not in b]
                if missing:
                    raise ValueError(f"{label}: missing {missing}")
                values = [b[f] for f in BURST_FIELDS]
                _check_burst(g, k, *values)
                params[gi, k] = [float(x) for x in values]
            nb[gi] = len(bursts)
        if min_excitation is None:
            min_excitation = spec.get("_min_excitation", 0.0)  # type: ignore[assignment]
        if max_excitation is None:
            max_excitation = spec.get("_max_excitation", 1.0)  # type: ignore[assignment]
        return cls(
            groups,
            params,
            tuple(nb),
            min_excitation,  # type: ignore[arg-type]
            max_excitation,
        )  # type: ignore[arg-type]

    @classmethod
    def from_json(
        cls,
        path: str | Path,
        groups: Sequence[str] | None = None,
        require_all: bool = False,
        min_excitation: float | None = None,
        max_excitation: float | None = None,
    ) -> ExcitationPattern:
        """Read a JSON file (see :meth:`from_dict`)."""
        return cls.from_dict(
            read_json(path, "excitation file"), groups, require_all, min_excitation, max_excitation
        )

    @classmethod
    def from_vector(
        cls,
        x: Sequence[float] | np.ndarray,
        groups: Sequence[str] = GROUPS,
        min_excitation: float = 0.0,
        max_excitation: float = 1.0,
    ) -> ExcitationPattern:
        """From the optimiser's decision vector (ordering in the module docstring).

        Every burst slot is in use (``n_bursts = 4``); an invalid burst raises ``ValueError``
        naming the group, burst and vector entries.
        """
        groups = tuple(groups)
        arr = np.asarray(x, dtype=float).reshape(-1)
        n = len(groups) * MAX_BURSTS * 3
        if arr.shape != (n,):
            raise ValueError(f"decision vector must have {n} entries, got {arr.size}")
        params = arr.reshape(len(groups), MAX_BURSTS, 3)
        for gi, g in enumerate(groups):
            for k in range(MAX_BURSTS):
                try:
                    _check_burst(g, k, *params[gi, k])
                except ValueError as exc:
                    i0 = (gi * MAX_BURSTS + k) * 3
                    raise ValueError(f"{exc} (vector entries {i0}..{i0 + 2})") from None
        return cls(groups, params, (MAX_BURSTS,) * len(groups), min_excitation, max_excitation)

    @classmethod
    def zeros(cls, groups: Sequence[str] = GROUPS) -> ExcitationPattern:
        """No bursts in any group."""
        groups = tuple(groups)
        return cls(groups, np.zeros((len(groups), MAX_BURSTS, 3)), (0,) * len(groups))

    # ---------------------------------------------------------------------------------------
    # output
    # ---------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, object]:
        """JSON-ready mapping (bursts in use only; ``_min_excitation`` / ``_max_excitation``
        when not 0 / 1)."""
        out: dict[str, object] = {}
        for gi, g in enumerate(self.groups):
            out[g] = [
                {f: float(self.params[gi, k, j]) for j, f in enumerate(BURST_FIELDS)}
                for k in range(self.n_bursts[gi])
            ]
        if self.min_excitation:
            out["_min_excitation"] = self.min_excitation
        if self.max_excitation != 1.0:
            out["_max_excitation"] = self.max_excitation
        return out

    # ---------------------------------------------------------------------------------------
    # lookup and evaluation
    # ---------------------------------------------------------------------------------------

    def columns(self, side: str | None = None, groups: Sequence[str] = GROUPS) -> np.ndarray:
        """Column per base group for ``side`` (``"r"``/``"l"``): its override if present."""
        idx = self._group_index  # type: ignore[attr-defined]
        out = []
        for g in groups:
            key = f"{g}_{side}" if side is not None and f"{g}_{side}" in idx else g
            if key not in idx:
                raise KeyError(f"group {g!r} (side {side}) not in pattern groups {self.groups}")
            out.append(idx[key])
        return np.array(out, dtype=np.intp)

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Excitation of every group at time ``t`` (s).

        Scalar ``t`` -> (n_groups,); a 1-D time array (n_t,) -> (n_t, n_groups). Values lie in
        ``[min_excitation, max_excitation]``.
        """
        if isinstance(t, float) or np.ndim(t) == 0:
            tt: float | np.ndarray = float(t)
        else:
            tt = np.asarray(t, dtype=float)
            if tt.ndim != 1:
                raise ValueError(f"t must be a scalar or a 1-D array, got shape {tt.shape}")
            tt = tt[:, None]
        phase = burst_phase(NUMPY, tt, self.slot_onset_s, self.slot_omega_rad_per_s)  # type: ignore[attr-defined]
        u = self._half_sum - NUMPY.cos(phase) @ self._sel_T  # type: ignore[attr-defined]
        _maximum(u, self.min_excitation, out=u)
        _minimum(u, self.max_excitation, out=u)
        return u

    __call__ = evaluate
