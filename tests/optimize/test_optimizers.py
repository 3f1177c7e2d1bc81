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


def test_every_seed_is_deterministic_and_out_of_range_seeds_are_refused():
    args = (sphere, np.zeros(5), *BOX, "cmaes")
    for seed in (0, 2**32 - 1):
        np.random.seed(1)  # the global numpy state plays no part
        a = minimize(*args, budget=60, seed=seed, progress=None)
        np.random.seed(2)
        b = minimize(*args, budget=60, seed=seed, progress=None)
        assert a.history == b.history
    assert minimize(*args, budget=60, seed=1, progress=None).history != a.history
    for seed in (-1, 2**32, 1.5, True):
        with pytest.raises(ValueError, match="seed must be"):
            minimize(*args, budget=60, seed=seed, progress=None)
    sa = [minimize(sphere, np.zeros(5), *BOX, "sa", 40, 2**32 - 1, progress=None) for _ in "ab"]
    assert sa[0].history == sa[1].history


def _checkpointed_run(tmp_path, **kwargs):
    ckpt = tmp_path / "ckpt.json"
    run = dict(budget=40, seed=4, checkpoint=ckpt, progress=None, **kwargs)
    first = minimize(sphere, np.zeros(5), *BOX, "cmaes", **run)
    return ckpt, run, first


def test_resume_refuses_a_checkpoint_of_other_settings_naming_them(tmp_path):
    ckpt, run, first = _checkpointed_run(tmp_path, fingerprint={"model": "a"})
    again = minimize(sphere, np.zeros(5), *BOX, "cmaes", resume=True, **run)
    assert again.history == first.history
    for change, message in (
        ({"budget": 41}, "budget: 40 in the checkpoint, 41 now"),
        ({"seed": 5}, "seed: 4 in the checkpoint, 5 now"),
        ({"fingerprint": {"model": "b"}}, "model: 'a' in the checkpoint, 'b' now"),
        ({"sigma0": 0.3}, "sigma0: 0.2 in the checkpoint, 0.3 now"),
    ):
        with pytest.raises(ValueError, match=message) as exc:
            minimize(sphere, np.zeros(5), *BOX, "cmaes", resume=True, **{**run, **change})
        assert str(ckpt) in str(exc.value)
    with pytest.raises(ValueError, match="start: "):
        minimize(sphere, np.full(5, 0.1), *BOX, "cmaes", resume=True, **run)


def test_a_damaged_checkpoint_is_refused_naming_the_file(tmp_path):
    import json

    from histmuscle.optimize.optimizers import _content_digest

    ckpt, run, _ = _checkpointed_run(tmp_path)
    saved = json.loads(ckpt.read_text())

    def resume_with(content) -> str:
        ckpt.write_text(json.dumps(content) if not isinstance(content, str) else content)
        with pytest.raises(ValueError) as exc:
            minimize(sphere, np.zeros(5), *BOX, "cmaes", resume=True, **run)
        assert str(ckpt) in str(exc.value)
        return str(exc.value)

    assert "not an optimiser checkpoint" in resume_with([1, 2])
    assert "not JSON" in resume_with('{"x": [')
    assert "no fingerprint" in resume_with({"x": saved["x"], "f": saved["f"]})
    edited = {**saved, "f": [saved["f"][0] - 1.0, *saved["f"][1:]]}
    assert "edited" in resume_with(edited)
    nan_f = [float("nan"), *saved["f"][1:]]
    digest = _content_digest(saved["fingerprint"], saved["x"], nan_f)
    assert "NaN" in resume_with({**saved, "f": nan_f, "digest": digest})
    short_x = [x[:3] for x in saved["x"]]
    digest = _content_digest(saved["fingerprint"], short_x, saved["f"])
    assert "vectors of 5" in resume_with({**saved, "x": short_x, "digest": digest})


def test_a_checkpoint_is_written_after_each_batch_and_at_most_every_interval(tmp_path):
    import json

    ckpt = tmp_path / "ckpt.json"
    sizes = []

    def watched(x: np.ndarray) -> float:
        sizes.append(len(json.loads(ckpt.read_text())["f"]) if ckpt.exists() else 0)
        return sphere(x)

    run = dict(budget=30, seed=4, checkpoint=ckpt, progress=None, popsize=5)
    minimize(watched, np.zeros(5), *BOX, "cmaes", checkpoint_interval_s=0.0, **run)
    # the start is saved before the first generation, every generation before the next
    assert sizes[:11] == [0, 1, 1, 1, 1, 1, 6, 6, 6, 6, 6]
    sizes.clear()
    minimize(watched, np.zeros(5), *BOX, "cmaes", checkpoint_interval_s=3600.0, **run)
    assert sizes[1:11] == [1] * 10  # within the interval only the first batch is saved


def test_an_unreachable_dask_scheduler_is_a_clear_error():
    pytest.importorskip("distributed")
    from histmuscle.optimize.executors import DaskExecutor

    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="no Dask scheduler reachable at 'tcp://127.0.0.1:9'"):
        DaskExecutor("tcp://127.0.0.1:9", connect_timeout_s=1.0)
    assert time.monotonic() - t0 < 20


def test_a_dask_run_without_workers_fails_with_a_clear_error_keeping_its_checkpoint(tmp_path):
    distributed = pytest.importorskip("distributed")
    from histmuscle.optimize.executors import DaskExecutor

    ckpt = tmp_path / "ckpt.json"
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as lc:
        ex = DaskExecutor(lc.scheduler_address, no_worker_timeout_s=1.0)
        try:
            with pytest.raises(RuntimeError, match="no worker for 1 s"):
                minimize(
                    sphere,
                    np.zeros(5),
                    *BOX,
                    "cmaes",
                    50,
                    executor=ex,
                    checkpoint=ckpt,
                    progress=None,
                )
        finally:
            ex.terminate()
    assert ckpt.is_file()  # the start, evaluated here, is kept
