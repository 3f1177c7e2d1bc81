"""histmuscle: muscle-driven simulation with history-dependent muscle properties."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("histmuscle")
except PackageNotFoundError:  # run from a source tree that was not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
