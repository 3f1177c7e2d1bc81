"""Where the project's own data files live (``data/`` and ``urdf/`` at the repository root)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA_DIR = ROOT / "data"
URDF_DIR = ROOT / "urdf"


def data_file(name: str) -> Path:
    """Path of a file shipped in ``data/``; a clear error if it is missing."""
    path = DATA_DIR / name
    if not path.is_file():
        raise FileNotFoundError(
            f"histmuscle data file {name!r} not found at {path}; install histmuscle from a "
            "source checkout (pip install -e .) so that data/ is available"
        )
    return path
