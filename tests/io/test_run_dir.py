"""Run folders: output paths checked before any work, a whole run swapped into place at once."""

from __future__ import annotations

import os
import re

import pytest

from histmuscle.io import run_dir


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_an_output_path_that_is_a_file_or_inside_one_is_refused(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep")
    with pytest.raises(ValueError, match=r"--out .*afile: is a file, not a folder"):
        run_dir.check_out_dir(f)
    with pytest.raises(ValueError, match=r"--out .*afile/sub/run: .*afile is a file, not a folder"):
        run_dir.check_out_dir(f / "sub" / "run")
    assert f.read_text() == "keep"
    assert run_dir.check_out_dir(tmp_path / "new" / "run") == tmp_path / "new" / "run"


def test_an_output_path_in_a_read_only_folder_is_refused(tmp_path, monkeypatch):
    """The access check itself (as root every folder is writable, so it is simulated)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(
        run_dir.os, "access", lambda p, mode: False if os.fspath(p) == str(ro) else real(p, mode)
    )
    with pytest.raises(ValueError, match=r"--out .*ro/x: folder .*ro is not writable"):
        run_dir.check_out_dir(ro / "x")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root may write anywhere")
def test_a_real_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(ValueError, match="is not writable"):
            run_dir.check_out_dir(ro / "x")
    finally:
        ro.chmod(0o755)


def _old_run(folder):
    folder.mkdir()
    for name in ("summary.json", "muscles.csv", "best_excitations.json", "checkpoint.json"):
        (folder / name).write_text("old")


def test_staged_replaces_an_earlier_run_as_a_whole(tmp_path):
    out = tmp_path / "run"
    _old_run(out)
    with run_dir.staged(out) as tmp:
        assert tmp.parent == out.parent and tmp != out
        assert _listing(out) == [  # nothing changes in out while the run writes
            "best_excitations.json",
            "checkpoint.json",
            "muscles.csv",
            "summary.json",
        ]
        (tmp / "summary.json").write_text("new")
        (tmp / "grf.csv").write_text("new")
    assert _listing(out) == ["grf.csv", "summary.json"]
    assert (out / "summary.json").read_text() == "new"
    assert _listing(tmp_path) == ["run"]  # no staging or old folder left


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_staged_leaves_out_as_it_was_when_the_run_fails(tmp_path, error):
    out = tmp_path / "run"
    _old_run(out)
    with pytest.raises(error), run_dir.staged(out) as tmp:
        (tmp / "summary.json").write_text("new")
        (tmp / "muscles.csv").write_text("time_s,half a ro")
        raise error("killed mid-write")
    assert all((out / n).read_text() == "old" for n in _listing(out))
    assert len(_listing(out)) == 4
    assert _listing(tmp_path) == ["run"]


def test_staged_refuses_a_folder_with_files_it_did_not_write(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("precious")
    (out / "summary.json").write_text("old")
    ran = []
    with pytest.raises(ValueError, match=r"--out .*mine: .*did not write \(notes.txt\)"):
        with run_dir.staged(out):
            ran.append(True)
    assert not ran
    assert (out / "notes.txt").read_text() == "precious"
    assert _listing(tmp_path) == ["mine"]


def test_staged_creates_a_new_folder_and_its_parents(tmp_path):
    out = tmp_path / "a" / "b"
    with run_dir.staged(out) as tmp:
        (tmp / "cycles.csv").write_text("x")
    assert _listing(out) == ["cycles.csv"]
    assert _listing(tmp_path / "a") == ["b"]
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_summary_says_how_the_run_was_made(tmp_path, monkeypatch) -> None:
    from importlib.metadata import version

    monkeypatch.setattr("sys.argv", ["/usr/bin/histmuscle", "simulate", "--out", "x"])
    run_dir.write_summary(tmp_path, {"jump_height_m": 0.2, "seed": 7})
    made = run_dir.read_summary(tmp_path)["provenance"]
    assert made["histmuscle_version"] == version("histmuscle")
    assert made["command"] == ["histmuscle", "simulate", "--out", "x"]
    assert made["seed"] == 7
    commit = made["git_commit"]
    assert commit is None or len(commit.removesuffix("+dirty")) == 40
    run_dir.write_summary(tmp_path, {"jump_height_m": 0.2})
    assert run_dir.read_summary(tmp_path)["provenance"]["seed"] is None


def test_what_a_killed_run_left_is_cleaned_up(tmp_path) -> None:
    """A run killed mid-write leaves its staging folder; one killed between the two renames
    of the swap leaves the earlier run moved aside and no ``out``. The next run into ``out``
    removes the first and puts the second back before replacing it; a live run's are kept."""
    import subprocess
    import sys

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    pid = int(dead.stdout)
    out = tmp_path / "run"
    hexes = iter(["a" * 32, "b" * 32, "c" * 32])
    staging = tmp_path / f".run.{pid}.{next(hexes)}.staging"
    moved = tmp_path / f".run.{pid}.{next(hexes)}.old"
    live = tmp_path / f".run.{os.getpid()}.{next(hexes)}.staging"
    for d in (staging, moved, live):
        d.mkdir()
    (moved / run_dir.SUMMARY).write_text("{}")
    with run_dir.staged(out) as tmp:
        assert (out / run_dir.SUMMARY).exists()  # the earlier run back in place meanwhile
        (tmp / run_dir.SUMMARY).write_text('{"new": 1}')
    assert run_dir.read_summary(out) == {"new": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, "run"])


def _run(folder, kin_times=(0.0, 0.1), grf_times=(0.0, 0.1), summary='{"body_mass_kg": 60}'):
    folder.mkdir()
    run_dir.write_columns(folder / run_dir.KINEMATICS, {"time_s": kin_times, "hip_m": kin_times})
    run_dir.write_columns(folder / run_dir.GRF, {"time_s": grf_times, "fy_N": grf_times})
    (folder / run_dir.SUMMARY).write_text(summary)
    return folder


@pytest.mark.parametrize(
    ("damage", "ask", "message"),
    [
        ({}, {"muscles": ()}, "not a run folder (no muscles.csv"),
        ({}, {"kinematics": (("hip_rad", "hip_deg"),)}, "kinematics.csv: no column hip_rad or"),
        ({"kin_times": (0.0,), "grf_times": (0.0,)}, {}, "kinematics.csv: fewer than 2 rows"),
        ({"grf_times": (0.0, 0.2)}, {}, "grf.csv and kinematics.csv have different times"),
        ({"summary": "{"}, {"summary": ()}, "summary.json: not JSON"),
        ({"summary": '{"body_mass_kg": 0}'}, {"summary": ["body_mass_kg"]}, "no positive 'body"),
    ],
)
def test_a_run_folder_is_read_checked(tmp_path, damage, ask, message) -> None:
    good = run_dir.read_run(_run(tmp_path / "good"), kinematics=("hip_m",), grf=(), summary=())
    assert good.muscles == {} and good.summary == {"body_mass_kg": 60}
    assert list(good.kinematics["hip_m"]) == [0.0, 0.1]
    folder = _run(tmp_path / "bad", **damage)
    with pytest.raises(run_dir.RunFolderError, match=re.escape(message)) as err:
        run_dir.read_run(folder, **{"kinematics": (), "grf": (), **ask})
    assert str(folder) in str(err.value)
    with pytest.raises(run_dir.RunFolderError, match="no such directory"):
        run_dir.read_run(tmp_path / "missing", kinematics=())
