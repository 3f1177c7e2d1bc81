"""Shared fixtures (kept small)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable

# One BLAS thread, as the CLI and the studies use, set before numpy loads: with several
# threads the summation order of a product changes with the split and results differ in the
# last bits (a symmetric jump's legs then drift apart by 1e-9 rad).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

from histmuscle.muscles.params import MuscleParams  # noqa: E402

# Property-based tests draw the same examples on every run (reproducible CI; a fresh clone
# has no example database to replay a past failure from).
settings.register_profile("histmuscle", derandomize=True)
settings.load_profile("histmuscle")

# Cat soleus, McGowan, Neptune & Herzog (2013), in situ simulations.
CAT_SOLEUS = dict(
    fmax_N=28.6, l_opt_m=0.036, tendon_slack_m=0.074, vmax_lopt_per_s=3.3, pennation_rad=0.0
)


@pytest.fixture
def printed_with_blas_threads() -> Callable[[str], dict[str, str]]:
    """``run(code)``: the last line ``python -c code`` prints with 1 and with 2 BLAS (and
    OpenMP) threads, by thread count."""

    def run(code: str) -> dict[str, str]:
        return {
            n: subprocess.run(
                [sys.executable, "-c", code],
                env={**os.environ, "OPENBLAS_NUM_THREADS": n, "OMP_NUM_THREADS": n},
                capture_output=True,
                text=True,
                check=True,
            ).stdout.splitlines()[-1]
            for n in ("1", "2")
        }

    return run


@pytest.fixture
def cat_soleus() -> MuscleParams:
    """One cat-soleus MTU."""
    return MuscleParams(("soleus",), **CAT_SOLEUS)
