"""Muscle-model registry: names -> plugin classes.

Built-in plugins register with :func:`register`; third-party packages add theirs through the
entry-point group ``histmuscle.muscle_models`` (each entry point names a module that registers
its plugins on import, or a :class:`~histmuscle.muscles.base.MuscleModel` subclass).
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points
from typing import Any, TypeVar

from histmuscle.muscles.base import MuscleModel

ENTRY_POINT_GROUP = "histmuscle.muscle_models"
_REGISTRY: dict[str, type[MuscleModel]] = {}
_entry_points_loaded = False

M = TypeVar("M", bound=type[MuscleModel])


def register(name: str, description: str | None = None) -> Callable[[M], M]:
    """Class decorator: make a :class:`MuscleModel` subclass available under ``name``."""

    def decorate(cls: M) -> M:
        if not (isinstance(cls, type) and issubclass(cls, MuscleModel)):
            raise TypeError(f"@register({name!r}) expects a MuscleModel subclass, got {cls!r}")
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(
                f"muscle model name {name!r} is already registered by {_REGISTRY[name]}"
            )
        cls.name = name
        if description is not None:
            cls.description = description
        elif not cls.__dict__.get("description"):  # its own, not a parent's
            cls.description = (cls.__doc__ or name).strip().splitlines()[0]
        _REGISTRY[name] = cls
        return cls

    return decorate


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
        except Exception as exc:  # a broken third-party plugin must not hide the others
            raise ImportError(
                f"muscle-model plugin entry point {ep.name!r} ({ep.value}) failed to load: {exc}"
            ) from exc
        if isinstance(obj, type) and issubclass(obj, MuscleModel) and obj.name not in _REGISTRY:
            register(ep.name)(obj)


def available() -> list[str]:
    """Names of all registered muscle models, built-in and from entry points, sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def get_class(name: str) -> type[MuscleModel]:
    """The plugin class registered as ``name``; ValueError listing the names if unknown."""
    _load_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown muscle model {name!r}; available: {', '.join(sorted(_REGISTRY))}"
        ) from None


def get(name: str, **options: Any) -> MuscleModel:
    """An instance of the plugin ``name`` with ``options`` (validated by the plugin)."""
    return get_class(name)(**options)
