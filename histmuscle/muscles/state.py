"""Packing of per-MTU muscle states into one flat ODE state vector."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from histmuscle.muscles.base import MuscleModel


@dataclass(frozen=True)
class MuscleStateLayout:
    """State names of a plugin for ``n`` MTUs; flat layout is name-major: [a..., l_M..., h...]."""

    names: tuple[str, ...]
    n: int

    @classmethod
    def of(cls, model: MuscleModel, n: int) -> MuscleStateLayout:
        return cls(("activation", "fibre_length", *model.history_states), n)

    @property
    def size(self) -> int:
        return len(self.names) * self.n

    def unpack(self, y: np.ndarray) -> dict[str, np.ndarray]:
        """Views of the flat vector, one array of length n per state."""
        y = np.asarray(y)
        return {k: y[i * self.n : (i + 1) * self.n] for i, k in enumerate(self.names)}

    def pack(self, states: dict[str, np.ndarray]) -> np.ndarray:
        missing = [k for k in self.names if k not in states]
        if missing:
            raise KeyError(f"missing muscle states {missing}")
        return np.concatenate([np.broadcast_to(states[k], (self.n,)) for k in self.names])
