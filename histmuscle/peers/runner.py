"""Run a peer (OpenSim) script in a fresh interpreter and read its JSON answer.

OpenSim 4.6 bundles its own CasADi build, which cannot be loaded beside the CasADi that
histmuscle uses: every OpenSim computation therefore runs in a subprocess.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache


@cache
def opensim_available() -> bool:
    """Whether ``import opensim`` works in a fresh interpreter."""
    proc = subprocess.run(
        [sys.executable, "-c", "import opensim"], capture_output=True, timeout=300
    )
    return proc.returncode == 0


def run_python_json(
    script: str, *args: str, stdin: str | None = None, timeout_s: float = 600
) -> dict:
    """Run ``script`` with ``args``; its answer is the last stdout line that starts with
    ``JSON`` (the prefix removed), or else its last line. RuntimeError with the script's stderr
    if it fails."""
    proc = subprocess.run(
        [sys.executable, "-c", script, *args],
        input=stdin,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"peer script failed: {proc.stderr.strip()[-2000:]}")
    lines = proc.stdout.strip().splitlines()
    if not lines:
        raise RuntimeError("peer script printed nothing")
    tagged = [ln[4:] for ln in lines if ln.startswith("JSON")]
    return json.loads(tagged[-1] if tagged else lines[-1])
