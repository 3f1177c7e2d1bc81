"""``histmuscle jump`` under interruption and misuse: kill -9 leaves no worker behind and no
half-written file, Ctrl-C keeps a checkpoint that resumes to the uninterrupted result, a
checkpoint of another run is refused, the result depends neither on the number of workers
nor on how long a simulation takes, seeds are checked and deterministic, bad input is
refused before anything is written."""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import histmuscle
from histmuscle import cli
from histmuscle.io import run_dir
from histmuscle.optimize.jump import CHECKPOINT, JumpProblem
from histmuscle.optimize.optimizers import EvaluationLog

psutil = pytest.importorskip("psutil")

ROOT = Path(histmuscle.__file__).resolve().parents[1]
MAX_SEED = 2**32 - 1
# a tiny run: the start and three CMA-ES generations of 18 on a 0.3 s motion
SMALL = ["--budget", "60", "--duration", "0.3"]
RESULT_FILES = ("best_excitations.json", "best_posture.json", "optimization.csv")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}


def _spawn(out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "histmuscle.cli", "jump", *args, "--out", str(out)],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _jump(out: Path, *args: str) -> int:
    return cli.main(["jump", *args, "--out", str(out)])


def _evaluations(out: Path) -> tuple[list, list]:
    """The evaluated points and costs in a run's checkpoint, in the order it saved them."""
    saved = json.loads((out / CHECKPOINT).read_text())
    return saved["x"], saved["f"]


def _costs(out: Path) -> dict[tuple, float]:
    """Cost by evaluated point in a run's checkpoint."""
    return {tuple(x): f for x, f in zip(*_evaluations(out))}


def _assert_same_result(a: Path, b: Path) -> None:
    for name in RESULT_FILES:
        assert (a / name).read_text() == (b / name).read_text(), name
    sa, sb = run_dir.read_summary(a), run_dir.read_summary(b)
    assert sa["best_cost"] == sb["best_cost"] and sa["evaluations"] == sb["evaluations"]
    assert _costs(a) == _costs(b)


def _wait_for(condition, timeout_s: float, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the run ended early (exit {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            pytest.fail("timed out waiting for the run")
        time.sleep(0.05)


def _checkpointed(out: Path, n: int):
    def ready() -> bool:
        try:
            return len(_evaluations(out)[1]) >= n
        except (FileNotFoundError, json.JSONDecodeError):
            return False

    return ready


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run: 2 workers, the largest seed; counts its summary writes."""
    out = tmp_path_factory.mktemp("reference") / "run"
    writes = []
    real = run_dir.write_summary

    def counted(*a, **k):
        writes.append(a[0])
        return real(*a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(run_dir, "write_summary", counted)
        assert _jump(out, *SMALL, "--workers", "2", "--seed", str(MAX_SEED)) == 0
    assert len(writes) == 1  # summary.json written once, complete
    return out


def test_kill_9_leaves_no_worker_process_and_no_partial_file(tmp_path):
    out = tmp_path / "run"
    proc = _spawn(out, "--budget", "2000", "--duration", "0.3", "--workers", "2")
    parent = psutil.Process(proc.pid)
    try:
        _wait_for(_checkpointed(out, 19), 120, proc)  # mid-run, the workers busy
        _wait_for(lambda: len(parent.children(recursive=True)) >= 2, 30, proc)
        workers = parent.children(recursive=True)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()

    def gone(p) -> bool:
        try:
            return p.status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return True

    deadline = time.monotonic() + 5.0
    while not all(gone(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [p.pid for p in workers if not gone(p)]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"workers {alive} outlived the killed run"
    # only the checkpoint, complete (its digest checks every value), no result file
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [CHECKPOINT]
    saved = json.loads((out / CHECKPOINT).read_text())
    log = EvaluationLog.resume(out / CHECKPOINT, fingerprint=saved["fingerprint"])
    assert log.n >= 19


def test_ctrl_c_keeps_the_checkpoint_and_resume_reaches_the_uninterrupted_result(
    tmp_path, reference, monkeypatch
):
    out = tmp_path / "run"
    args = (*SMALL, "--workers", "2", "--seed", str(MAX_SEED))
    proc = _spawn(out, *args)
    try:
        _wait_for(_checkpointed(out, 1), 120, proc)  # the start saved, the first generation on
        os.kill(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "interrupted" in stderr and "--resume" in stderr and str(out / CHECKPOINT) in stderr
    assert not (out / run_dir.SUMMARY).exists()
    kept_x, _ = _evaluations(out)
    assert 1 <= len(kept_x) < len(_evaluations(reference)[0])
    from histmuscle.simulate import jumper

    real, calls = jumper.simulate, []

    @functools.wraps(real)
    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(jumper, "simulate", counted)
    # resumed on one worker (CMA-ES gives the same for any number), its simulations counted
    assert _jump(out, *SMALL, "--workers", "1", "--seed", str(MAX_SEED), "--resume") == 0
    _assert_same_result(out, reference)
    # every kept evaluation reused: only the others simulated, and the best once more
    assert len(calls) == len(_evaluations(reference)[0]) - len(kept_x) + 1


def test_resume_refuses_another_models_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    assert _jump(out, "--budget", "19", "--duration", "0.3", "--workers", "1") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    rc = _jump(
        out,
        "--budget",
        "19",
        "--duration",
        "0.3",
        "--workers",
        "1",
        "--muscle-model",
        "hill_fd",
        "--resume",
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert str(out / CHECKPOINT) in err and "another run" in err
    assert "muscle_model: 'hill' in the checkpoint, 'hill_fd' now" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing written
    assert _jump(out, "--budget", "19", "--duration", "0.3", "--seed", "3", "--resume") == 2
    assert "seed: 0 in the checkpoint, 3 now" in capsys.readouterr().err


OLD_WALL_LIMIT_S = 8.0  # JumpProblem.max_wall_s before the limit counted solver steps


def test_workers_1_and_2_agree_when_one_simulation_is_slower_than_the_old_wall_limit(
    tmp_path, reference, monkeypatch
):
    """One serial candidate is held up past the old 8 s wall limit (a loaded machine): the
    optimisation is the 2-worker one, evaluation for evaluation."""
    assert not [f.name for f in fields(JumpProblem) if "wall" in f.name]
    from histmuscle.simulate import jumper

    real, calls = jumper.simulate, []

    @functools.wraps(real)
    def loaded(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            time.sleep(OLD_WALL_LIMIT_S + 0.5)
        return real(*args, **kwargs)

    monkeypatch.setattr(jumper, "simulate", loaded)
    out = tmp_path / "serial"
    assert _jump(out, *SMALL, "--workers", "1", "--seed", str(MAX_SEED)) == 0
    assert len(calls) > 3
    _assert_same_result(out, reference)


def test_seeds_are_checked_when_parsing_and_the_largest_is_deterministic(
    tmp_path, reference, capsys
):
    for bad in ("-1", str(MAX_SEED + 1), "1.5"):
        out = tmp_path / f"bad{bad}"
        with pytest.raises(SystemExit) as exc:
            _jump(out, "--seed", bad)
        assert exc.value.code == 2
        assert "--seed" in capsys.readouterr().err
        assert not out.exists()
    # an independent run of the same seed: the reference's first generation, point for point
    again, first = tmp_path / "again", ["--budget", "19", "--duration", "0.3"]
    assert _jump(again, *first, "--workers", "2", "--seed", str(MAX_SEED)) == 0
    assert _evaluations(again) == tuple(v[:19] for v in _evaluations(reference))
    other = tmp_path / "other"
    assert _jump(other, *first, "--workers", "2", "--seed", "0") == 0
    assert _evaluations(other)[0][1:] != _evaluations(reference)[0][1:19]


def test_bad_arguments_and_inputs_are_refused_before_anything_is_written(
    tmp_path, reference, capsys
):
    out = tmp_path / "run"
    for args in (["--budget", "0"], ["--workers", "0"], ["--duration", "nan"]):
        with pytest.raises(SystemExit):
            _jump(out, *args)
        assert args[0] in capsys.readouterr().err
    assert not out.exists()
    assert _jump(out, "--resume") == 2
    assert "nothing to resume" in capsys.readouterr().err
    target = tmp_path / "target"
    shutil.copytree(reference, target)
    text = (target / run_dir.KINEMATICS).read_text()
    (target / run_dir.KINEMATICS).write_text(text[: len(text) // 2])  # cut mid-row
    assert _jump(out, "--target-run", str(target)) == 2
    err = capsys.readouterr().err
    assert str(target / run_dir.KINEMATICS) in err and "Traceback" not in err
    assert not out.exists()
    (tmp_path / "file").write_text("")
    assert _jump(tmp_path / "file", "--budget", "5") == 2
    assert "is a file" in capsys.readouterr().err
    np.testing.assert_equal((tmp_path / "file").read_text(), "")
