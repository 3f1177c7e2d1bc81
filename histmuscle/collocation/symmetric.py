"""The collocation jumper with both legs moving alike: half the variables, the same equations.

Both legs share each group's excitation, start from a symmetric standing posture and are
mirror images (same inertias, joint placements, contact points, MTU paths and parameters;
the MTU parameters and groups are checked when the model is built, the rest by the tests).
The dynamics then keep the left leg's states equal to the right leg's, so the NLP's left-leg
variables are copies that its constraints merely force to agree.
:class:`SymmetricCollocationModel` keeps the base and right-leg coordinates and the
right-leg MTUs only::

    q_full = E q          (E: the base coordinates once, the leg coordinates twice)
    res = S rnea(E q, E v, E a) - R^T F - S (J_c^T f_c + tau_passive),   S = pinv(E)

``S`` keeps the base rows and averages the two legs' rows (equal by symmetry), so ``res``
is the full model's residual at the base and right-leg rows; ``R = R_right(E q) E`` are
the right-leg MTUs' moment arms about the kept coordinates and the muscle and history
equations are those of the right-leg MTUs. Contact, inertia and gravity are evaluated on
the full body; the kept MTUs' lengths and moment arms are the full model's rows (its
:attr:`~CollocationModel.path_function`; the exact paths of the two legs are mirror
images, fitted surrogates of the two legs differ by the fit error, < 0.5 mm).

The reduction is exact for this NLP, not an approximation: a symmetric solution of the full
NLP is a solution of the reduced one and back (``tests/collocation/test_symmetric.py``
checks the residuals against the full model on random states). Inputs in the full model's
layout (postures, guesses, simulator trajectories) are reduced with :meth:`reduce_posture` /
:meth:`reduce_guess` (the mean of the two legs; ValueError if they differ by more than
:data:`SYMMETRY_TOL`), solutions expanded with
:meth:`expand_solution`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import casadi as ca
import numpy as np

from histmuscle.collocation.model import CollocationModel
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.state import MuscleStateLayout

__all__ = ["SymmetricCollocationModel", "SYMMETRY_TOL"]

SYMMETRY_TOL = 1e-3
"""Largest left-right difference (rad, m, or normalised muscle state) an input may have to be
reduced (to the mean of the two legs): the default jump's simulated coordinates agree to
~3e-4 rad (the toes after take-off, where rounding that differs between the legs grows),
solutions of the two-leg NLP with path surrogates (fitted to each leg separately) to ~1e-4;
more means the input is not a symmetric motion. Simulated velocities part further at toe-off
(~0.06 rad/s), so warm starts take only a simulation's excitations."""


def _mirror_index(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(kept, source): ``kept`` the indices of the unsided and right-side names, ``source[i]``
    the position in ``kept`` of name i's right-side counterpart (itself if unsided)."""
    kept = [i for i, n in enumerate(names) if not n.endswith("_l")]
    pos = {names[i]: j for j, i in enumerate(kept)}
    source = []
    for n in names:
        twin = n[:-2] + "_r" if n.endswith("_l") else n
        if twin not in pos:
            raise ValueError(f"symmetric model: {n!r} has no right-side counterpart {twin!r}")
        source.append(pos[twin])
    return np.array(kept, dtype=np.intp), np.array(source, dtype=np.intp)


class SymmetricCollocationModel(CollocationModel):
    """:class:`CollocationModel` on the base and right-leg coordinates and the right-leg MTUs
    (see the module docstring); ``full`` is the model it reduces."""

    def __init__(self, full: CollocationModel) -> None:
        # no super().__init__: the full model's pieces are shared, the dimensions reduced
        if isinstance(full, SymmetricCollocationModel):
            raise ValueError("SymmetricCollocationModel: the model is already reduced")
        self._full = full
        for k in "plugin body table cm passive sb contact mass_kg surrogates".split():
            setattr(self, k, getattr(full, k))
        names = tuple(full.body.coordinate_names)
        self.coordinate_index, self._q_source = _mirror_index(names)
        self.coordinate_names = tuple(names[i] for i in self.coordinate_index)
        self.nq = self.nv = len(self.coordinate_index)
        self._E = np.zeros((full.nq, self.nq))
        self._E[np.arange(full.nq), self._q_source] = 1.0
        self._S = np.linalg.pinv(self._E)
        self.mtu_index, self.mtu_source = _mirror_index(tuple(full.table.names))
        self._check_mirrored(full)
        keep = self.mtu_index
        p = full.params
        self.params = MuscleParams(
            tuple(p.names[i] for i in keep),
            **{
                f.name: getattr(p, f.name)[keep] for f in dataclasses.fields(p) if f.name != "names"
            },
        )
        self.n_mtu = len(keep)
        self.layout = MuscleStateLayout.of(self.plugin, self.n_mtu)
        self.nx = self.layout.size
        self.group_index = full.group_index[keep]
        self.n_groups = full.n_groups
        self.group_matrix = full.group_matrix[keep]
        self._core = self._node = self._implicit = None

    def _check_mirrored(self, full: CollocationModel) -> None:
        """ValueError unless each left MTU has its right twin's parameters and group."""
        p, t = full.params, full.table
        src = self.mtu_index[self.mtu_source]
        for f in dataclasses.fields(p):
            if f.name != "names":
                a = np.asarray(getattr(p, f.name))
                bad = np.flatnonzero(a != a[src])
                if bad.size:
                    raise ValueError(
                        f"symmetric model: {f.name} of {t.names[bad[0]]!r} "
                        "differs from its right-side twin's"
                    )
        groups = np.asarray(t.groups)
        if np.any(groups != groups[src]):
            raise ValueError("symmetric model: a left MTU is not in its twin's group")

    # -- the reduction (overrides of CollocationModel's identity hooks) ------------------------
    @property
    def full(self) -> CollocationModel:
        return self._full

    @property
    def coordinate_multiplicity(self) -> np.ndarray:
        return self._E.sum(axis=0)

    def _full_coordinates(self, z: Any) -> Any:
        return ca.mtimes(ca.DM(self._E), z)

    def _generalized(self, f: Any) -> Any:
        return ca.mtimes(ca.DM(self._S), f)

    def _path_kinematics(self, q: Any) -> tuple[Any, Any]:
        L, R = self._full.path_function(self._full_coordinates(q))
        keep = self.mtu_index.tolist()
        return L[keep], ca.mtimes(R[keep, :], ca.DM(self._E))

    # -- inputs and outputs in the full model's layout ---------------------------------------
    def _reduce(
        self, rows: np.ndarray, index: np.ndarray, source: np.ndarray, what: str
    ) -> np.ndarray:
        """The kept rows (``index``) of ``rows`` (full layout, first axis), each the mean of
        itself and its twin, after checking that twins agree to :data:`SYMMETRY_TOL` (NaN
        rows: both NaN)."""
        rows = np.asarray(rows, float)
        twin = rows[index][source]
        diff = np.abs(np.nan_to_num(rows - twin, nan=0.0))
        if np.any(np.isnan(rows) != np.isnan(twin)) or np.max(diff, initial=0.0) > SYMMETRY_TOL:
            k = int(np.unravel_index(np.argmax(diff), diff.shape)[0])
            raise ValueError(
                f"symmetric model: {what} is not left-right symmetric (row {k}, "
                f"difference {np.max(diff):.3g} > {SYMMETRY_TOL:g}); solve for "
                "both legs (symmetric=False, collocate --both-legs)"
            )
        total = np.zeros((len(index),) + rows.shape[1:])
        np.add.at(total, source, rows)
        return total / np.bincount(source, minlength=len(index)).reshape(
            (-1,) + (1,) * (rows.ndim - 1)
        )

    def reduce_coordinates(self, z: np.ndarray, what: str = "q") -> np.ndarray:
        return self._reduce(z, self.coordinate_index, self._q_source, what)

    def reduce_mtu(self, z: np.ndarray, what: str = "MTU array") -> np.ndarray:
        return self._reduce(z, self.mtu_index, self.mtu_source, what)

    def expand_coordinates(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z)[self._q_source]

    def expand_mtu(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z)[self.mtu_source]
