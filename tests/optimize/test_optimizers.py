"""Optimisers: convergence on functions with known minima, determinism, parallel and Dask
evaluation giving the serial result, and kill-then-resume reaching the uninterrupted result."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from histmuscle.optimize import minimize


def sphere(x: np.ndarray) -> float:
    return float(np.sum((x - 0.3) ** 2))


def rastrigin(x: np.ndarray) -> float:
    return float(10 * x.size + np.sum(x**2 - 10 * np.cos(2 * np.pi * x)))


BOX = (np.full(5, -1.0), np.full(5, 1.0))


def test_cmaes_finds_the_minimum_and_is_deterministic():
    a = minimize(sphere, np.full(5, -0.8), *BOX, "cmaes", budget=800, seed=3, progress=None)
    b = minimize(sphere, np.full(5, -0.8), *BOX, "cmaes", budget=800, seed=3, progress=None)
    np.testing.assert_allclose(a.x, 0.3, atol=2e-3)
    assert a.cost < 1e-5
    assert np.array_equal(a.x, b.x) and a.cost == b.cost
    assert a.n_evaluations <= 800
    assert [h[2] for h in a.history] == sorted([h[2] for h in a.history], reverse=True)


def test_sa_escapes_local_minima():
    lo, hi = np.full(3, -5.12), np.full(3, 5.12)
    r = minimize(rastrigin, np.full(3, 3.5), lo, hi, "sa", budget=4000, seed=0, progress=None)
    assert r.cost < 1e-6  # global minimum 0 at the origin, hundreds of local minima around
    assert r.n_evaluations <= 4000


def test_process_pool_gives_the_serial_result():
    serial = minimize(sphere, np.zeros(5), *BOX, "cmaes", budget=200, seed=1, progress=None)
    with ProcessPoolExecutor(2) as pool:
        par = minimize(
            sphere, np.zeros(5), *BOX, "cmaes", budget=200, seed=1, executor=pool, progress=None
        )
    assert np.array_equal(serial.x, par.x)


def test_dask_local_cluster_gives_the_serial_result():
    distributed = pytest.importorskip("distributed")
    serial = minimize(sphere, np.zeros(5), *BOX, "cmaes", budget=120, seed=2, progress=None)
    with distributed.LocalCluster(n_workers=2, processes=False, dashboard_address=None) as lc:
        with distributed.Client(lc) as client:
            ex = client.get_executor()
            dask = minimize(
                sphere, np.zeros(5), *BOX, "cmaes", budget=120, seed=2, executor=ex, progress=None
            )
    assert np.array_equal(serial.x, dask.x)


SCRIPT = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from histmuscle.optimize import minimize

    def slow(x):
        time.sleep(0.01)
        return float(np.sum((x - 0.3) ** 2) + 0.1 * np.sum(np.cos(7 * x)))

    method, ckpt = sys.argv[1], sys.argv[2]
    minimize(slow, np.zeros(4), np.full(4, -1.0), np.full(4, 1.0), method, budget=300, seed=5,
             checkpoint=ckpt, checkpoint_every=10, progress=None)
    """
)


def _slow(x: np.ndarray) -> float:
    time.sleep(0.01)
    return float(np.sum((x - 0.3) ** 2) + 0.1 * np.sum(np.cos(7 * x)))


@pytest.mark.parametrize("method", ["cmaes", "sa"])
def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path, method):
    ckpt = tmp_path / "ckpt.json"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), method, str(ckpt)])
    deadline = time.time() + 60
    while time.time() < deadline and not (ckpt.is_file() and ckpt.stat().st_size > 2000):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # no clean-up: as a crash or a killed job
    proc.wait()
    assert ckpt.is_file(), "the run wrote no checkpoint before it was killed"
    calls = []

    def counted(x: np.ndarray) -> float:
        calls.append(1)
        return _slow(x)

    args = (np.zeros(4), np.full(4, -1.0), np.full(4, 1.0), method)
    resumed = minimize(
        counted, *args, budget=300, seed=5, checkpoint=ckpt, resume=True, progress=None
    )
    fresh = minimize(_slow, *args, budget=300, seed=5, progress=None)
    assert np.array_equal(resumed.x, fresh.x) and resumed.cost == fresh.cost
    assert len(calls) < fresh.n_evaluations  # what the killed run computed was reused


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"method": "nelder"}, "unknown optimizer 'nelder'"),
        ({"lower": np.full(5, 2.0)}, "lower < upper"),
        ({"x0": np.full(5, 3.0)}, "x0 outside the bounds"),
        ({"budget": 0}, "budget must be a positive integer"),
    ],
)
def test_bad_input_is_named(kwargs, message):
    args = {"fun": sphere, "x0": np.zeros(5), "lower": BOX[0], "upper": BOX[1], **kwargs}
    with pytest.raises(ValueError, match=message):
        minimize(**args, progress=None)


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        minimize(
            sphere, np.zeros(5), *BOX, checkpoint=tmp_path / "none.json", resume=True, progress=None
        )
