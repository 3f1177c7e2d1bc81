"""Polynomial surrogates of MTU length over the joint coordinates each MTU crosses.

An alternative path model for the collocation (``CollocationModel(paths="surrogate")``; the
default is the exact paths of :mod:`histmuscle.model.paths` written symbolically,
:meth:`~histmuscle.model.symbolic_body.SymbolicBody.mtu_lengths`: their fit errors,
0.5 % of the moment arms, grow in the unstable stance to centimetres of replay error, see
:data:`histmuscle.collocation.model.PATH_MODELS`). Here
each MTU length ``L(q)`` (m) is replaced by a polynomial of total degree ``d`` in the scaled
coordinates ``x_i = (q_i - c_i) / h_i`` in ``[-1, 1]`` of the coordinates it crosses, written
in the tensor Chebyshev basis ``prod_i T_{e_i}(x_i)``, ``sum e_i <= d`` (well conditioned up
to high degree); the moment arms are its exact derivatives
``r_i = -dL/dq_i = -(dL/dx_i) / h_i`` (m/rad), from the derivative recurrence of ``T_n``.

* Crossings: coordinates with a nonzero moment arm (> ``crossing_tol_m``) at some posture of
  a random sample (the rigid-body root coordinates never qualify).
* Fit: linear least squares on a Latin-hypercube sample (fixed seed) of the fit box, with
  rows for the lengths and for the moment arms (both in m, so one weight ``moment_weight``
  balances them), solved by SVD.
* Degree: an initial degree per number of crossed coordinates (:data:`INITIAL_DEGREE`),
  raised automatically per MTU until the errors on an independent validation sample are
  below ``target_fraction`` times the tolerances (0.5 mm length, 1 mm moment arm), up to
  :data:`MAX_DEGREE`. (The psoas/iliacus paths of this model flip their hip moment arm from
  +38 to -39 mm within ~0.3 rad near 1.2 rad of flexion, where the line of action crosses the
  joint centre: those need degree ~20.)

One source of truth for evaluation: :meth:`PathSurrogates.evaluate` is written against the
math namespace ``m`` (:data:`histmuscle.maths.NUMPY` or ``casadi_namespace()``), used both for
numpy arrays (any batch shape ``(..., nq)``) and by :meth:`PathSurrogates.casadi_function`.

Fitted coefficients are cached (npz) under a key built from the model, the muscle table
and the fit settings; the default cache directory is ``$HISTMUSCLE_CACHE_DIR`` or
``$XDG_CACHE_HOME/histmuscle`` (``~/.cache/histmuscle``), never the repository.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations_with_replacement
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
from scipy.stats import qmc

from histmuscle.maths import NUMPY, MathNamespace
from histmuscle.model.body import Body
from histmuscle.model.paths import MusclePaths, MuscleTable, moment_arms, mtu_lengths

if TYPE_CHECKING:
    import casadi as ca

__all__ = [
    "DEFAULT_RANGES_RAD",
    "INITIAL_DEGREE",
    "MAX_DEGREE",
    "LENGTH_TOL_M",
    "MOMENT_ARM_TOL_M",
    "MtuPolynomial",
    "PathSurrogates",
    "default_cache_dir",
    "fit_path_surrogates",
    "fit_ranges",
    "monomial_exponents",
]

FORMAT_VERSION = 1
LENGTH_TOL_M = 0.5e-3
"""Required accuracy of the surrogate lengths, m."""
MOMENT_ARM_TOL_M = 1.0e-3
"""Required accuracy of the surrogate moment arms, m (per rad)."""

DEFAULT_RANGES_RAD: dict[str, tuple[float, float]] = {
    "hip": (-0.5, 2.0),
    "knee": (-2.2, 0.05),
    "ankle": (-0.7, 0.5),
}
"""Fit ranges (rad) by coordinate-name prefix (``hip_r`` -> ``hip``); others: joint limits."""

INITIAL_DEGREE: dict[int, int] = {1: 5, 2: 5, 3: 4}
"""Initial total degree by number of crossed coordinates (4 for more)."""
MAX_DEGREE: dict[int, int] = {1: 40, 2: 24, 3: 14}
"""Largest total degree tried by number of crossed coordinates (10 for more)."""


def default_cache_dir() -> Path:
    """User cache directory for fitted surrogates (not inside the repository)."""
    env = os.environ.get("HISTMUSCLE_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "histmuscle"


def monomial_exponents(n_vars: int, degree: int) -> np.ndarray:
    """All exponent tuples of total degree <= ``degree`` in ``n_vars`` variables, (T, n_vars).

    Ordered by total degree (row 0 is the constant).
    """
    rows = [np.zeros(n_vars, dtype=int)]
    for d in range(1, degree + 1):
        for combo in combinations_with_replacement(range(n_vars), d):
            e = np.zeros(n_vars, dtype=int)
            for i in combo:
                e[i] += 1
            rows.append(e)
    return np.array(rows, dtype=int).reshape(-1, n_vars)


def _chebyshev(m: MathNamespace, x: Any, degree: int) -> tuple[list[Any], list[Any]]:
    """Chebyshev polynomials ``T_0..T_degree`` of ``x`` and their derivatives (recurrences)."""
    t: list[Any] = [1.0, x]
    dt: list[Any] = [0.0, 1.0]
    for n in range(1, degree):
        t.append(2.0 * x * t[n] - t[n - 1])
        dt.append(2.0 * t[n] + 2.0 * x * dt[n] - dt[n - 1])
    return t[: degree + 1], dt[: degree + 1]


def _basis(
    m: MathNamespace, x: Sequence[Any], exps: np.ndarray
) -> tuple[list[Any], list[list[Any]]]:
    """Tensor Chebyshev basis ``prod_i T_{e_i}(x_i)`` per exponent row, and d/dx_i of each.

    Written against ``m`` (only arithmetic): numpy arrays or CasADi expressions. Returns
    ``values[t]`` and ``grads[i][t]``.
    """
    degree = int(exps.max()) if exps.size else 0
    cheb = [_chebyshev(m, xi, max(degree, 1)) for xi in x]
    values: list[Any] = []
    grads: list[list[Any]] = [[] for _ in x]
    for e in exps:
        factors = [cheb[i][0][int(ei)] for i, ei in enumerate(e)]
        value: Any = 1.0
        for f in factors:
            value = f if isinstance(value, float) and value == 1.0 else value * f
        values.append(value)
        for i, ei in enumerate(e):
            if ei == 0:
                grads[i].append(0.0)
                continue
            g: Any = cheb[i][1][int(ei)]
            for j, f in enumerate(factors):
                if j != i and e[j] != 0:
                    g = g * f
            grads[i].append(g)
    return values, grads


@dataclass(frozen=True)
class MtuPolynomial:
    """Length polynomial of one MTU.

    Attributes:
        coordinates: indices into q of the crossed coordinates (k,).
        center_rad: centres ``c`` of the fit box (k,), rad; half_width_rad: ``h`` (k,), rad.
        exponents: (T, k) degrees of the Chebyshev factors per basis function
            ``prod_i T_{e_i}(x_i)``; coefficients: (T,) in m.
        degree: total degree.
    """

    coordinates: np.ndarray
    center_rad: np.ndarray
    half_width_rad: np.ndarray
    exponents: np.ndarray
    coefficients: np.ndarray
    degree: int

    def evaluate(self, m: MathNamespace, q: Any) -> tuple[Any, list[Any]]:
        """Length (m) and ``dL/dq_i`` (m/rad) for the crossed coordinates, via namespace ``m``.

        ``q`` is indexable as ``q[..., j]`` (numpy) or ``q[j]`` (CasADi vector).
        """
        x = [
            (_component(q, int(j)) - float(c)) * (1.0 / float(h))
            for j, c, h in zip(self.coordinates, self.center_rad, self.half_width_rad, strict=True)
        ]
        values, grads = _basis(m, x, self.exponents)
        length = _combine(self.coefficients, values)
        dq = [
            _combine(self.coefficients, g) * (1.0 / float(h))
            for g, h in zip(grads, self.half_width_rad, strict=True)
        ]
        return length, dq


_NPZ_FIELDS = {
    "coordinates": "coordinates",
    "center": "center_rad",
    "half_width": "half_width_rad",
    "exponents": "exponents",
    "coefficients": "coefficients",
}
"""The :class:`MtuPolynomial` fields in a saved file (``c<k>_<key>`` arrays)."""


def _component(q: Any, j: int) -> Any:
    if isinstance(q, np.ndarray):
        return q[..., j]
    return q[j]  # CasADi vector


def _combine(coefficients: np.ndarray, mono: Sequence[Any]) -> Any:
    """sum_t c_t b_t over the nonzero coefficients and basis values (numpy or CasADi)."""
    total: Any = 0.0
    for c, mt in zip(coefficients, mono, strict=True):
        if c != 0.0 and not (isinstance(mt, float) and mt == 0.0):
            total = total + float(c) * mt
    return total


class PathSurrogates:
    """Fitted surrogates of all MTUs of a table (see the module docstring).

    Attributes:
        names: MTU names; nq: length of q; polys: one :class:`MtuPolynomial` per MTU.
        fit_errors: dict with ``length_m`` and ``moment_arm_m`` (n_mtu,) maxima on the
            validation sample of the fit, and ``ranges_rad`` of the fit box per coordinate.
    """

    def __init__(
        self,
        names: Sequence[str],
        nq: int,
        polys: Sequence[MtuPolynomial],
        fit_errors: Mapping[str, Any],
        key: str = "",
        coordinate_names: Sequence[str] = (),
    ) -> None:
        self.names = tuple(names)
        self.nq = int(nq)
        self.polys = tuple(polys)
        self.fit_errors = dict(fit_errors)
        self.key = key
        self.coordinate_names = tuple(coordinate_names)
        self._casadi: Any = None

    @property
    def n_mtu(self) -> int:
        return len(self.names)

    def max_errors(self) -> dict[str, float]:
        """Largest validation errors of the fit: length (m) and moment arm (m)."""
        return {
            "length_m": float(np.max(self.fit_errors["length_m"])),
            "moment_arm_m": float(np.max(self.fit_errors["moment_arm_m"])),
        }

    def degrees(self) -> dict[str, int]:
        """Total polynomial degree per MTU."""
        return {n: p.degree for n, p in zip(self.names, self.polys, strict=True)}

    def crossed_coordinates(self) -> dict[str, tuple[int, ...]]:
        """Indices into q of the coordinates each MTU crosses."""
        return {
            n: tuple(int(j) for j in p.coordinates)
            for n, p in zip(self.names, self.polys, strict=True)
        }

    # -- evaluation ---------------------------------------------------------------------------

    def evaluate(self, m: MathNamespace, q: Any) -> tuple[list[Any], list[list[tuple[int, Any]]]]:
        """Per MTU: length (m) and ``[(j, r_j), ...]`` moment arms ``-dL/dq_j`` (m).

        The single implementation used for numpy (``m = NUMPY``) and CasADi.
        """
        lengths, arms = [], []
        for poly in self.polys:
            length, grads = poly.evaluate(m, q)
            lengths.append(length)
            arms.append([(int(j), -g) for j, g in zip(poly.coordinates, grads, strict=True)])
        return lengths, arms

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """MTU lengths (..., n_mtu), m, for q of shape (..., nq)."""
        return self.lengths_and_moment_arms(q)[0]

    def moment_arms(self, q: np.ndarray) -> np.ndarray:
        """Moment arms (..., n_mtu, nq), m: ``r = -dL/dq``."""
        return self.lengths_and_moment_arms(q)[1]

    def lengths_and_moment_arms(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both at once: (..., n_mtu) m and (..., n_mtu, nq) m."""
        q = np.asarray(q, dtype=float)
        lengths, arms = self.evaluate(NUMPY, q)
        shape = q.shape[:-1]
        L = np.stack([np.broadcast_to(x, shape) for x in lengths], axis=-1)
        R = np.zeros(shape + (self.n_mtu, self.nq))
        for k, row in enumerate(arms):
            for j, r in row:
                R[..., k, j] = r
        return L, R

    def casadi_function(self) -> ca.Function:
        """``casadi.Function`` ``q -> (L (n_mtu,), R (n_mtu, nq))`` (SX; built once)."""
        if self._casadi is None:
            import casadi as ca

            from histmuscle.maths import casadi_namespace

            q = ca.SX.sym("q", self.nq)
            lengths, arms = self.evaluate(casadi_namespace(), q)
            R = ca.SX(self.n_mtu, self.nq)
            for k, row in enumerate(arms):
                for j, r in row:
                    R[k, j] = r
            L = ca.vertcat(*[ca.SX(x) if isinstance(x, float) else x for x in lengths])
            self._casadi = ca.Function("path_surrogates", [q], [L, R], ["q"], ["L", "R"])
        return self._casadi

    def casadi_length_rate_function(self) -> ca.Function:
        """``(q, v) -> (L, dL/dt = -R v)`` (m, m/s) as a ``casadi.Function``."""
        import casadi as ca

        f = self.casadi_function()
        q, v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nq)
        L, R = f(q)
        return ca.Function(
            "mtu_length_rate", [q, v], [L, -ca.mtimes(R, v)], ["q", "v"], ["L", "Ldot"]
        )

    # -- checking -----------------------------------------------------------------------------

    def errors_against(
        self, paths: MusclePaths, q_samples: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Max |error| per MTU of lengths (m) and moment arms (m) vs the exact paths."""
        L_ref, R_ref = _exact(paths, q_samples)
        L, R = self.lengths_and_moment_arms(q_samples)
        return (np.max(np.abs(L - L_ref), axis=0), np.max(np.abs(R - R_ref), axis=(0, 2)))

    # -- persistence --------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write the coefficients and metadata as ``.npz`` (directories are created)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            f"c{k}_{key}": getattr(p, field)
            for k, p in enumerate(self.polys)
            for key, field in _NPZ_FIELDS.items()
        }
        meta = {
            "format": FORMAT_VERSION,
            "names": list(self.names),
            "nq": self.nq,
            "degrees": [p.degree for p in self.polys],
            "key": self.key,
            "coordinate_names": list(self.coordinate_names),
            "fit_errors": {k: np.asarray(v).tolist() for k, v in self.fit_errors.items()},
        }
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> PathSurrogates:
        """Read a file written by :meth:`save`; ValueError if the format is unknown."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT_VERSION:
                raise ValueError(f"{path}: unsupported surrogate format {meta.get('format')}")
            polys = []
            for k in range(len(meta["names"])):
                fields = {f: z[f"c{k}_{key}"] for key, f in _NPZ_FIELDS.items()}
                for f in ("coordinates", "exponents"):
                    fields[f] = fields[f].astype(int)
                polys.append(MtuPolynomial(**fields, degree=int(meta["degrees"][k])))
        errs = {
            k: (np.asarray(v) if k != "ranges_rad" else v) for k, v in meta["fit_errors"].items()
        }
        names, key = meta["names"], meta.get("key", "")
        return cls(names, meta["nq"], polys, errs, key, meta.get("coordinate_names", ()))


# ---------------------------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------------------------


def _exact(paths: MusclePaths, q_samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = paths.body.new_data()
    q_samples = np.atleast_2d(q_samples)
    L = np.array([mtu_lengths(paths, data, q) for q in q_samples])
    R = np.array([moment_arms(paths, data, q) for q in q_samples])
    return L, R


def fit_ranges(body: Body, ranges: Mapping[str, tuple[float, float]] | None = None) -> np.ndarray:
    """Fit box (nq, 2), rad: ``ranges`` by coordinate name or name prefix, else defaults.

    Lookup order per coordinate ``name``: ``ranges[name]``, ``ranges[prefix]``,
    :data:`DEFAULT_RANGES_RAD` ``[prefix]`` (prefix = name up to the last ``_``), the joint
    limits of the model. The root coordinates keep their (irrelevant) limits clipped to
    +-1.
    """
    model = body.model
    lo = np.array(model.lowerPositionLimit, dtype=float)
    hi = np.array(model.upperPositionLimit, dtype=float)
    out = np.column_stack([np.clip(lo, -1.0, 1.0), np.clip(hi, -1.0, 1.0)])
    user = dict(ranges or {})
    for i, name in enumerate(body.coordinate_names):
        prefix = name.rsplit("_", 1)[0]
        for table in (user, DEFAULT_RANGES_RAD):
            if name in table or prefix in table:
                out[i] = table[name] if name in table else table[prefix]
                break
        else:
            if max(abs(lo[i]), abs(hi[i])) < 100.0:  # finite joint limits (not the root)
                out[i] = (lo[i], hi[i])
    if np.any(out[:, 1] <= out[:, 0]):
        bad = [body.coordinate_names[i] for i in np.flatnonzero(out[:, 1] <= out[:, 0])]
        raise ValueError(f"empty fit range for {bad}")
    return out


def _sample(box: np.ndarray, n: int, seed: int, reference: np.ndarray) -> np.ndarray:
    """Latin-hypercube sample of the box (all coordinates), (n, nq)."""
    u = qmc.LatinHypercube(d=box.shape[0], seed=seed).random(n)
    q = box[:, 0] + u * (box[:, 1] - box[:, 0])
    q[:, :3] = reference[:3]  # root coordinates: any value (lengths are invariant)
    return q


def _cache_key(body: Body, table: MuscleTable, settings: Mapping[str, Any]) -> str:
    h = hashlib.sha256()
    model = body.model
    for jid in range(model.njoints):
        h.update(np.asarray(model.jointPlacements[jid].homogeneous).tobytes())
        h.update(model.joints[jid].shortname().encode())
    for f in model.frames:
        h.update(f.name.encode())
        h.update(np.asarray(f.placement.homogeneous).tobytes())
    h.update(repr(table.names).encode())
    h.update(repr(table.paths).encode())
    h.update(json.dumps(dict(settings), sort_keys=True, default=str).encode())
    h.update(str(FORMAT_VERSION).encode())
    return h.hexdigest()[:16]


def _fit_one(
    cols: np.ndarray,
    box: np.ndarray,
    q_fit: np.ndarray,
    L: np.ndarray,
    dLdq: np.ndarray,
    degree: int,
    moment_weight: float,
    samples_per_term: int = 12,
    min_samples: int = 800,
) -> MtuPolynomial:
    """Least squares on lengths and weighted derivatives (one MTU), Chebyshev basis.

    Uses the first ``max(samples_per_term * T, min_samples)`` postures of the sample (a
    uniform random subsample of the Latin hypercube) to keep the systems small.
    """
    center = 0.5 * (box[cols, 0] + box[cols, 1])
    half = 0.5 * (box[cols, 1] - box[cols, 0])
    exps = monomial_exponents(len(cols), degree)
    # enough postures for the number of unknowns (each gives 1 + k rows), not more
    n_use = min(q_fit.shape[0], max(samples_per_term * len(exps), min_samples))
    q_fit, L, dLdq = q_fit[:n_use], L[:n_use], dLdq[:n_use]
    x = [(q_fit[:, c] - c0) / h for c, c0, h in zip(cols, center, half, strict=True)]
    n = q_fit.shape[0]
    values, grads = _basis(NUMPY, x, exps)
    rows = [np.column_stack([np.broadcast_to(b, (n,)) for b in values])]
    rhs = [L]
    for i in range(len(cols)):
        gi = np.column_stack([np.broadcast_to(b, (n,)) for b in grads[i]]) / half[i]
        rows.append(moment_weight * gi)
        rhs.append(moment_weight * dLdq[:, cols[i]])
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    coef = scipy.linalg.lstsq(A, b, lapack_driver="gelsy", check_finite=False)[0]
    return MtuPolynomial(cols.astype(int), center, half, exps, coef, degree)


def fit_path_surrogates(
    body: Body,
    table: MuscleTable,
    paths: MusclePaths | None = None,
    seed: int = 0,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    n_fit: int = 3000,
    n_validate: int = 1500,
    max_degree: Mapping[int, int] | None = None,
    moment_weight: float = 1.0,
    target_fraction: float = 0.6,
    crossing_tol_m: float = 1e-7,
    cache_path: str | Path | None = None,
    use_cache: bool = True,
    verbose: bool = False,
) -> PathSurrogates:
    """Fit (or load from the cache) polynomial length surrogates of all MTUs of ``table``.

    Args:
        body, table, paths: the model (``paths`` is built from body and table if None).
        seed: seed of the fit sample (the validation sample uses ``seed + 1``).
        ranges: fit ranges (rad) by coordinate name or prefix, see :func:`fit_ranges`.
        n_fit, n_validate: sample sizes (postures).
        max_degree: largest total degree tried when raising the degree of an MTU, by
            number of crossed coordinates (default :data:`MAX_DEGREE`).
        moment_weight: weight of the moment-arm rows relative to the length rows.
        target_fraction: degrees are raised until the validation errors are below this
            fraction of :data:`LENGTH_TOL_M` and :data:`MOMENT_ARM_TOL_M`.
        crossing_tol_m: a coordinate is crossed if some |moment arm| exceeds this, m.
        cache_path: npz file to read/write; None: ``default_cache_dir()`` with a file name
            made of a hash of the model, the table and these settings.
        use_cache: False refits (and rewrites the cache file).

    Returns a :class:`PathSurrogates`; MTUs that miss the tolerances even at ``max_degree``
    are reported in ``fit_errors`` (and by :meth:`PathSurrogates.max_errors`), not hidden.
    """
    if paths is None:
        paths = MusclePaths(body, table)
    max_deg = dict(MAX_DEGREE if max_degree is None else max_degree)
    settings = {
        "seed": seed,
        "ranges": sorted((ranges or {}).items()),
        "n_fit": n_fit,
        "n_validate": n_validate,
        "max_degree": sorted(max_deg.items()),
        "moment_weight": moment_weight,
        "target_fraction": target_fraction,
        "crossing_tol_m": crossing_tol_m,
        "initial": sorted(INITIAL_DEGREE.items()),
        "defaults": sorted(DEFAULT_RANGES_RAD.items()),
    }
    key = _cache_key(body, table, settings)
    path = (
        Path(cache_path)
        if cache_path is not None
        else (default_cache_dir() / f"path_surrogates_{key}.npz")
    )
    if use_cache and path.is_file():
        try:
            cached = PathSurrogates.load(path)
            if cached.key == key and cached.names == table.names:
                return cached
        except (ValueError, KeyError, OSError):
            pass  # unreadable or stale: refit
    t0 = time.perf_counter()
    box = fit_ranges(body, ranges)
    ref = body.neutral()
    q_fit = _sample(box, n_fit, seed, ref)
    q_val = _sample(box, n_validate, seed + 1, ref)
    L_fit, R_fit = _exact(paths, q_fit)
    L_val, R_val = _exact(paths, q_val)
    crossed = np.max(np.abs(R_fit), axis=0) > crossing_tol_m  # (n_mtu, nv)
    polys: list[MtuPolynomial] = []
    err_L = np.zeros(table.n)
    err_R = np.zeros(table.n)
    for k in range(table.n):
        cols = np.flatnonzero(crossed[k])
        if cols.size == 0:
            raise ValueError(f"MTU {table.names[k]!r} crosses no coordinate in the fit box")
        degree = INITIAL_DEGREE.get(cols.size, 4)
        top = max_deg.get(cols.size, 10)
        best: tuple[float, MtuPolynomial, float, float] | None = None
        while True:
            poly = _fit_one(cols, box, q_fit, L_fit[:, k], -R_fit[:, k, :], degree, moment_weight)
            length, grads = poly.evaluate(NUMPY, q_val)
            eL = float(np.max(np.abs(length - L_val[:, k])))
            eR = float(
                np.max(
                    [np.max(np.abs(-g - R_val[:, k, j])) for j, g in zip(cols, grads, strict=True)]
                )
            )
            score = max(eL / LENGTH_TOL_M, eR / MOMENT_ARM_TOL_M)
            if best is None or score < best[0]:
                best = (score, poly, eL, eR)
            if score <= target_fraction or degree >= top:
                break
            degree = min(top, degree + (1 if degree < 10 else 2))
        _, poly, eL, eR = best
        polys.append(poly)
        err_L[k], err_R[k] = eL, eR
        if verbose:
            print(
                f"{table.names[k]:>16s} coords {cols.tolist()} degree {poly.degree}: "
                f"L {eL * 1e3:.4f} mm, r {eR * 1e3:.4f} mm"
            )
    errors = {
        "length_m": err_L,
        "moment_arm_m": err_R,
        "ranges_rad": {body.coordinate_names[i]: box[i].tolist() for i in range(body.nq)},
        "fit_time_s": time.perf_counter() - t0,
    }
    out = PathSurrogates(table.names, body.nq, polys, errors, key, body.coordinate_names)
    out.save(path)
    return out
