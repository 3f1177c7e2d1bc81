"""Optimisation of excitations and initial conditions: optimisers by name, executors,
checkpoints (see :mod:`histmuscle.optimize.optimizers`)."""

from histmuscle.optimize.optimizers import OPTIMIZERS, OptimizationResult, minimize

__all__ = ["OPTIMIZERS", "OptimizationResult", "minimize"]
