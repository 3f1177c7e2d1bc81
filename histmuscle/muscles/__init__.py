"""Muscle models: the registry, the plugins and the shared curves.

>>> from histmuscle import muscles
>>> muscles.available()[:3]
['hill', 'hill_fd', 'hill_fd_fe']
>>> model = muscles.get("hill_fd_fe", fe_transient_form="linear")
"""

from histmuscle.muscles import hill, hill_fd, hill_fd_fe  # noqa: F401  (register built-ins)
from histmuscle.muscles import hill_fd_fe_smooth as _smooth  # noqa: F401  (register built-in)
from histmuscle.muscles.base import MuscleContext, MuscleModel, MuscleOutputs, mtu_dynamics
from histmuscle.muscles.params import MuscleParams
from histmuscle.muscles.registry import available, get, get_class, register

__all__ = [
    "MuscleContext",
    "MuscleModel",
    "MuscleOutputs",
    "MuscleParams",
    "available",
    "get",
    "get_class",
    "mtu_dynamics",
    "register",
]
