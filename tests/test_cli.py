"""The command line: subcommands run, bad input gives a one-line error (exit 2), not a traceback."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from histmuscle.cli import main
from histmuscle.muscles import registry


def test_plugins_lists_every_registered_model(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    for name in registry.available():
        assert name in out


def test_unknown_plugin_is_a_clean_usage_error():
    proc = subprocess.run(
        [sys.executable, "-m", "histmuscle.cli", "cycles", "--out", "x", "--plugins", "hil"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "unknown muscle model 'hil'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_missing_traces_folder_is_a_clean_error(tmp_path, capsys):
    code = main(["insitu", "--traces", str(tmp_path / "none"), "--out", str(tmp_path)])
    assert code == 2
    assert "not found" in capsys.readouterr().err


def test_the_command_line_sets_one_blas_thread_before_numpy_loads():
    """cli.py sets OPENBLAS_NUM_THREADS before numpy is imported (OpenBLAS reads it once):
    importing the CLI module must not import numpy (a top-level import of the optimiser
    package once did)."""
    code = (
        "import os, sys; os.environ.pop('OPENBLAS_NUM_THREADS', None); import histmuscle.cli; "
        "print('numpy' in sys.modules, os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["False", "1"]


def test_manifest_without_traces_is_refused(tmp_path, capsys):
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("file,trial\n")
    code = main(["insitu", "--manifest", str(manifest), "--out", str(tmp_path / "out")])
    assert code == 2
    assert "--manifest lists the measured trials: it needs --traces DIR" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_cycles_writes_the_table(tmp_path):
    assert main(["cycles", "--out", str(tmp_path), "--plugins", "hill_fd_fe"]) == 0
    with open(tmp_path / "cycles.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["plugin", "cycle", "preceding_mm", "final_force_N"]
    assert {(r["cycle"], r["preceding_mm"]) for r in rows} == {
        (c, p) for c in ("stretch_shorten", "shorten_stretch") for p in ("0", "2", "4")
    }
    assert (tmp_path / "cycles.png").stat().st_size > 1000


@pytest.mark.slow
def test_insitu_protocols_out_of_the_box(tmp_path):
    assert main(["insitu", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "insitu_protocols.csv").is_file()


@pytest.mark.parametrize("legs", [[], ["--both-legs", "--hessian-shift", "0.05"]])
def test_collocate_writes_both_legs_either_way(tmp_path, legs, capsys):
    """`collocate` on a tiny mesh (two IPOPT iterations per stage: the plumbing, not the
    optimum), with the one-leg model (default) and with both legs' variables (and a Hessian
    shift, recorded in the summary; `hill`'s default is none)."""
    import json
    import warnings

    out = tmp_path / "c"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert (
            main(
                [
                    "collocate",
                    "--nodes",
                    "4",
                    "--scheme",
                    "first_order",
                    "--max-iter",
                    "2",
                    "--out",
                    str(out),
                    *legs,
                ]
            )
            == 0
        )
    s = json.loads((out / "summary.json").read_text())
    assert s["symmetric"] is (not legs) and s["nodes"] == 4
    assert s["hessian_shift"] == (0.05 if legs else 0.0)
    # the replay cross-check is reported, and warned about when it fails (as after two
    # iterations)
    assert s["resim_within_tolerance"] is (s["resim_hip_height_rmse_m"] <= 0.01)
    warned = any("does not replay" in str(w.message) for w in caught)
    assert warned is not s["resim_within_tolerance"]
    with open(out / "kinematics.csv") as fh:
        head = next(csv.reader(fh))
    assert "knee_l_rad" in head and "knee_r_rad" in head


def test_version_is_the_installed_package_version(capsys) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"histmuscle {version('histmuscle')}"
