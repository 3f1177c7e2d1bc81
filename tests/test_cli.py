"""The command line: subcommands run, bad input gives a one-line error (exit 2), not a traceback."""

from __future__ import annotations

import csv
import os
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


# --- bad input: a clear error naming the option or file, before any work, nothing written ---

_COMMANDS = {
    "simulate": ["simulate", "--duration", "0.05"],
    "insitu": ["insitu", "--plugins", "hill"],
    "cycles": ["cycles", "--plugins", "hill"],
    "jump": ["jump", "--quick"],
    "collocate": ["collocate", "--nodes", "4"],
    "moment-arms": ["moment-arms"],
}


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("command", list(_COMMANDS))
@pytest.mark.parametrize("where", ["file", "inside_file"])
def test_an_out_that_cannot_be_a_folder_is_refused_before_work(tmp_path, capsys, command, where):
    f = tmp_path / "afile"
    f.write_text("keep")
    out = f if where == "file" else f / "run"
    assert main([*_COMMANDS[command], "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"histmuscle {command}: error: --out {out}: " in err
    assert "is a file, not a folder" in err
    assert _listing(tmp_path) == ["afile"] and f.read_text() == "keep"


@pytest.mark.parametrize("command", ["simulate", "jump", "collocate"])
def test_an_out_in_a_read_only_folder_is_refused(tmp_path, capsys, monkeypatch, command):
    from histmuscle.io import run_dir

    real = os.access
    monkeypatch.setattr(
        run_dir.os,
        "access",
        lambda p, mode: False if os.fspath(p) == str(tmp_path) else real(p, mode),
    )
    assert main([*_COMMANDS[command], "--out", str(tmp_path / "run")]) == 2
    assert f"--out {tmp_path / 'run'}: folder {tmp_path} is not writable" in capsys.readouterr().err
    assert _listing(tmp_path) == []


def test_collocate_warm_start_out_is_checked_too(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    code = main(
        ["collocate", "--out", str(tmp_path / "c"), "--warm-start-out", str(tmp_path / "afile")]
    )
    assert code == 2
    assert "--warm-start-out" in capsys.readouterr().err
    assert _listing(tmp_path) == ["afile"]


@pytest.mark.parametrize("duration", ["1e9", "61", "0", "-1", "nan", "x"])
def test_simulate_refuses_a_duration_out_of_range(tmp_path, capsys, duration):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--duration", duration, "--out", str(tmp_path / "s")])
    assert exc.value.code == 2
    assert "argument --duration" in capsys.readouterr().err
    assert _listing(tmp_path) == []


def _old_run(folder, names):
    folder.mkdir()
    for name in names:
        (folder / name).write_text("old")


def test_simulate_into_a_jump_folder_replaces_the_whole_run(tmp_path, capsys):
    out = tmp_path / "run"
    old = ("summary.json", "muscles.csv", "best_excitations.json", "checkpoint.json")
    _old_run(out, (*old, "optimization.csv"))
    assert main(["simulate", "--duration", "0.05", "--out", str(out)]) == 0
    files = _listing(out)
    assert {"summary.json", "grf.csv", "kinematics.csv", "muscles.csv"} <= set(files)
    assert not {"best_excitations.json", "checkpoint.json", "optimization.csv"} & set(files)
    assert (out / "muscles.csv").read_text().startswith("time_s,")
    assert _listing(tmp_path) == ["run", *(f"run/{f}" for f in files)]


def test_simulate_refuses_a_folder_with_foreign_files_before_simulating(tmp_path, capsys):
    out = tmp_path / "mine"
    _old_run(out, ("notes.txt", "summary.json"))
    assert main(["simulate", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out}: the folder holds files histmuscle did not write (notes.txt)" in err
    assert _listing(out) == ["notes.txt", "summary.json"]
    assert (out / "summary.json").read_text() == "old"


def test_an_interrupted_simulate_leaves_the_earlier_run_whole(tmp_path, monkeypatch):
    """Ctrl-C (or a crash) after grf.csv was written: the folder still holds the old run only,
    and no temporary folder is left beside it."""
    from histmuscle.io import run_dir
    from histmuscle.simulate.jumper import simulate_to_dir
    from histmuscle.simulate.results import Trajectory

    def write(self, out, plots=True):
        run_dir.write_columns(out / run_dir.GRF, self.grf_columns())
        raise KeyboardInterrupt

    monkeypatch.setattr(Trajectory, "write", write)
    out = tmp_path / "run"
    _old_run(out, ("summary.json", "muscles.csv", "grf.csv"))
    with pytest.raises(KeyboardInterrupt):
        simulate_to_dir("hill", None, 0.05, str(out))
    assert _listing(tmp_path) == ["run", "run/grf.csv", "run/muscles.csv", "run/summary.json"]
    assert all((out / n).read_text() == "old" for n in ("summary.json", "muscles.csv", "grf.csv"))


HEADER = "trial,file,time_col,length_col,force_col,stim_on_s,stim_off_s,role\n"


def _trace_dir(tmp_path, shuffle=False):
    """A synthetic trace (0-3 s at 100 Hz, a 3 -> 9 mm ramp at 1-1.5 s) in tmp_path/traces."""
    import numpy as np

    folder = tmp_path / "traces"
    folder.mkdir()
    t = np.round(np.arange(0.0, 3.0, 0.01), 6)
    rows = [(ti, float(np.interp(ti, [1.0, 1.5], [3.0, 9.0])), 10.0) for ti in t]
    if shuffle:
        rows = [rows[i] for i in np.random.default_rng(0).permutation(len(rows))]
    with open(folder / "tr.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "l", "f"])
        w.writerows(rows)
    (folder / "empty.csv").write_text("")
    return folder


@pytest.mark.parametrize(
    "line, shuffle, message",
    [
        ("r,tr.csv,t,l,f,0.5,2.5,reference\n", False, "has no trial with role 'test'"),
        ("a,empty.csv,t,l,f,0.5,2.5,test\n", False, "empty.csv for trial 'a' is empty"),
        (
            "a,tr.csv,t,l,f,10,12,test\n",
            False,
            "trial 'a': its stimulation window 10-12 s holds 0 samples of its trace",
        ),
        ("a,tr.csv,t,l,f,0.5,2.5,test\n", True, "tr.csv: time column 't' goes back at line"),
    ],
)
def test_insitu_refuses_bad_manifests_and_traces(tmp_path, capsys, line, shuffle, message):
    traces = _trace_dir(tmp_path, shuffle)
    manifest = tmp_path / "m.csv"
    manifest.write_text(HEADER + line)
    out = tmp_path / "out"
    args = ["--manifest", str(manifest), "--traces", str(traces), "--out", str(out)]
    assert main(["insitu", "--plugins", "hill", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "traces"]


def test_insitu_with_a_good_manifest_writes_its_table(tmp_path, capsys):
    traces = _trace_dir(tmp_path)
    manifest = tmp_path / "m.csv"
    manifest.write_text(HEADER + "a,tr.csv,t,l,f,0.5,2.5,test\n")
    out = tmp_path / "out"
    args = ["--manifest", str(manifest), "--traces", str(traces), "--out", str(out)]
    assert main(["insitu", "--plugins", "hill", *args]) == 0
    assert _listing(out) == ["insitu_rmse.csv", "insitu_tr.png", "run.log"]
    with open(out / "insitu_rmse.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["window"] for r in rows] == ["stimulated", "from_stretch"]
    assert all(float(r["rmse_N"]) >= 0 for r in rows)  # not NaN


@pytest.mark.parametrize(
    "field, value", [("fmax_N", "abc"), ("rest_fibre_length", "x"), ("tau_act_s", [1, 2])]
)
def test_a_muscle_json_with_a_non_number_names_file_muscle_and_field(
    tmp_path, capsys, field, value
):
    import json

    from histmuscle.resources import data_file

    cfg = json.loads(data_file("cat_soleus_fitted.json").read_text())
    cfg[field] = value
    path = tmp_path / "muscle.json"
    path.write_text(json.dumps(cfg))
    out = tmp_path / "out"
    assert main(["cycles", "--plugins", "hill", "--muscle", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: muscle 'cat_soleus': {field} must be a number, got {value!r}" in err
    assert not out.exists()


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 cut short", b"{}"])
def test_collocate_resume_from_an_unreadable_checkpoint_names_it(tmp_path, capsys, content):
    out = tmp_path / "c"
    out.mkdir()
    (out / "checkpoint.npz").write_bytes(content)
    args = ["--scheme", "first_order", "--max-iter", "2", "--resume", "--out", str(out)]
    assert main(["collocate", "--nodes", "4", *args]) == 2
    err = capsys.readouterr().err
    assert f"checkpoint {out / 'checkpoint.npz'} cannot be read" in err
    assert "Traceback" not in err
    assert _listing(out) == ["checkpoint.npz"]
    assert (out / "checkpoint.npz").read_bytes() == content


def test_no_traceback_reaches_the_user_for_a_bad_out(tmp_path):
    (tmp_path / "afile").write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "histmuscle.cli", "simulate", "--out", str(tmp_path / "afile")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "is a file, not a folder" in proc.stderr and "Traceback" not in proc.stderr


def test_simulate_killed_mid_write_leaves_the_earlier_run_whole(tmp_path):
    """kill -9 of `simulate` while it writes its files (after grf.csv, before the rest): the
    folder still holds the earlier run, untouched, not a mix of the two."""
    out = tmp_path / "run"
    names = ("summary.json", "muscles.csv", "grf.csv", "kinematics.csv")
    _old_run(out, names)
    script = (
        "import os, signal, sys\n"
        "from histmuscle.io import run_dir\n"
        "from histmuscle.simulate.results import Trajectory\n"
        "def write(self, out, plots=True):\n"
        "    run_dir.write_columns(out / run_dir.GRF, self.grf_columns())\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
        "Trajectory.write = write\n"
        "from histmuscle.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, "simulate", "--duration", "0.05", "--out", str(out)],
        capture_output=True,
    )
    assert proc.returncode == -9
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    assert all((out / n).read_text() == "old" for n in names)


def test_every_option_help_shows_its_default_and_the_registered_models() -> None:
    import argparse

    from histmuscle import muscles
    from histmuscle.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in commands.choices.items():
        text = " ".join(sub.format_help().split())
        for action in sub._actions:
            if not action.option_strings or action.default in (None, False, argparse.SUPPRESS):
                continue
            assert action.help, (name, action.option_strings)
            assert "default" in sub._get_formatter()._get_help_string(action), (name, action.dest)
        if any(a.dest == "muscle_model" and a.choices is None for a in sub._actions):
            assert all(m in text for m in muscles.available()), name


def test_a_run_folder_keeps_what_the_command_printed(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.05", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    log = (out / "run.log").read_text()
    assert log.startswith("$ histmuscle simulate --duration 0.05") and printed in log
    assert f"results in {out}" in log
    # a failed command into the same folder leaves it (and its log) as it was
    assert (
        main(
            [
                "simulate",
                "--duration",
                "0.05",
                "--engine",
                "sundials",
                "--excitations",
                str(tmp_path / "missing.json"),
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert (out / "run.log").read_text() == log
