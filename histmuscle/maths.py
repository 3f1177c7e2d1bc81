"""The small math namespace every muscle equation is written against.

Each curve and history rule in :mod:`histmuscle.muscles` takes a namespace ``m`` as its first
argument and uses only ``m.exp``, ``m.where`` and friends. Passing :data:`NUMPY` evaluates the
equation on numpy arrays (forward simulation, vectorised over all MTUs); passing
:func:`casadi_namespace` evaluates the very same code on CasADi symbols (direct collocation).
So there is one source of truth per equation.

CasADi is imported lazily: OpenSim 4.6 bundles its own CasADi build, and the two cannot be
loaded into one Python process, so nothing here imports CasADi unless it is asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np


@dataclass(frozen=True)
class MathNamespace:
    """Elementwise functions with one calling convention for numpy and CasADi."""

    name: str
    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sinh: Callable[[Any], Any]
    asinh: Callable[[Any], Any]
    tanh: Callable[[Any], Any]
    fabs: Callable[[Any], Any]
    fmax: Callable[[Any, Any], Any]
    fmin: Callable[[Any, Any], Any]
    where: Callable[[Any, Any, Any], Any]
    """``where(condition, if_true, if_false)``, elementwise."""
    const: Callable[[Any], Any]
    """Turn a parameter array into something that combines elementwise with the variables."""
    stack: Callable[[list[Any]], Any]
    """Rows of equal length into one array: (k, n) for numpy, a column (row after row) for
    CasADi."""

    def clip(self, x: Any, lo: Any, hi: Any) -> Any:
        return self.fmin(self.fmax(x, lo), hi)

    def smooth_step(self, x: Any, width: Any) -> Any:
        """0 for x << 0, 1 for x >> 0, 0.5 at 0; ``width`` sets how sharp (same unit as x)."""
        return 0.5 * (1.0 + self.tanh(x / width))

    def smooth_max0(self, x: Any, width: Any) -> Any:
        """A C-infinity version of max(x, 0) that differs from it by at most width/2."""
        return 0.5 * (x + self.sqrt(x * x + width * width))


def _np_const(x: Any) -> Any:
    return np.asarray(x, dtype=float)


NUMPY = MathNamespace(
    name="numpy",
    exp=np.exp,
    log=np.log,
    sqrt=np.sqrt,
    cos=np.cos,
    sinh=np.sinh,
    asinh=np.arcsinh,
    tanh=np.tanh,
    fabs=np.abs,
    fmax=np.maximum,
    fmin=np.minimum,
    where=np.where,
    const=_np_const,
    stack=lambda rows: np.vstack(np.broadcast_arrays(*rows)),
)


@cache
def casadi_namespace() -> MathNamespace:
    """The same functions on CasADi SX/MX expressions (imports CasADi on first use)."""
    import casadi as ca

    def const(x: Any) -> Any:
        arr = np.asarray(x, dtype=float)
        return ca.DM(arr.reshape(-1, 1)) if arr.ndim else float(arr)

    def where(c: Any, a: Any, b: Any) -> Any:
        return ca.if_else(c, a, b)

    return MathNamespace(
        name="casadi",
        exp=ca.exp,
        log=ca.log,
        sqrt=ca.sqrt,
        cos=ca.cos,
        sinh=ca.sinh,
        asinh=ca.asinh,
        tanh=ca.tanh,
        fabs=ca.fabs,
        fmax=ca.fmax,
        fmin=ca.fmin,
        where=where,
        const=const,
        stack=lambda rows: ca.vertcat(*rows),
    )
