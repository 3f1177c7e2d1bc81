"""``histmuscle animate``: GIF and HTML of simulated run folders, the stick figure against
Pinocchio's forward kinematics, and bad input refused with nothing written."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import matplotlib
import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from histmuscle.cli import main
from histmuscle.io import run_dir
from histmuscle.model.body import load_body
from histmuscle.resources import URDF_DIR
from histmuscle.simulate.jumper import simulate_to_dir
from histmuscle.viz.animate import AnimationError, animate, build_scene, read_run

matplotlib.use("Agg")

DURATION_S = 0.2
FPS = 10.0
N_FRAMES = 3  # t = 0, 0.1, 0.2 s
URDF_LINKS = [e.get("name") for e in ET.parse(URDF_DIR / "jumper.urdf").getroot().iter("link")]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "control"
    simulate_to_dir("hill", None, DURATION_S, str(out))
    return out


@pytest.fixture(scope="module")
def body():
    return load_body()


def _files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_gif_has_one_frame_per_playback_step(run, tmp_path):
    out = tmp_path / "jump.gif"
    assert main(["animate", str(run), str(run), "--labels", "a,b", "--out", str(out),
                 "--fps", str(FPS)]) == 0  # fmt: skip
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == N_FRAMES
        two_panels = im.size
    assert _files(tmp_path) == ["jump.gif"]  # no temporary file left
    with Image.open(animate([run], tmp_path / "one.gif", fps=FPS)) as im:
        assert im.size[1] == two_panels[1] and 1.5 * im.size[0] < two_panels[0]  # side by side


def test_overlay_gif(run, tmp_path):
    out = animate([run, run], tmp_path / "both.gif", fps=FPS, overlay=True)
    with Image.open(out) as im:
        assert im.n_frames == N_FRAMES


def test_html_names_every_segment_and_holds_the_frames(run, tmp_path):
    out = tmp_path / "jump.html"
    assert main(["animate", str(run), "--out", str(out), "--fps", str(FPS)]) == 0
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    for link in URDF_LINKS:
        assert f'data-link="{link}"' in text
        assert f"<title>{link}</title>" in text
    match = re.search(
        r'<script type="application/json" id="histmuscle-frames">(.*?)</script>', text, re.S
    )
    data = json.loads(match.group(1))
    assert sorted(data["links"]) == sorted(URDF_LINKS)
    assert len(data["time_s"]) == N_FRAMES
    (only,) = data["runs"]
    assert only["label"] == "control"
    for link in URDF_LINKS:
        assert np.array(only["sticks"][link]).shape[0] == N_FRAMES
        assert np.array(only["boxes"][link]).shape == (N_FRAMES, 4, 2)
    assert np.array(only["grf"]).shape == (N_FRAMES, 4)
    assert " src=" not in text and " href=" not in text  # self-contained: nothing loaded


def test_stick_figure_is_pinocchio_forward_kinematics(run, body):
    """The joint centres drawn at a frame are the joint origins of Pinocchio's forward
    kinematics of that frame's row of kinematics.csv (columns mapped by name here)."""
    scene = build_scene([read_run(run, body)], body, fps=FPS)
    k = 2
    i = int(scene.index[0][k])
    cols = run_dir.read_columns(run / run_dir.KINEMATICS)
    assert scene.shown_time_s[0][k] == pytest.approx(cols["time_s"][i])
    q = np.array(
        [
            cols[f"{n}_m"][i] if n in ("trunk_tx", "trunk_ty") else cols[f"{n}_rad"][i]
            for n in body.coordinate_names
        ]
    )
    model = body.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    sticks = scene.sticks[0]
    for jid in range(2, model.njoints):  # every leg joint: the proximal end of its link
        child = next(
            f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == jid
        )
        np.testing.assert_allclose(sticks[child][k][0], data.oMi[jid].translation[:2], atol=1e-12)
    # the knee is also the distal end of the thigh, the hip the proximal end of the trunk
    np.testing.assert_allclose(
        sticks["thigh_r"][k][1], data.oMi[model.getJointId("knee_r")].translation[:2], atol=1e-12
    )
    np.testing.assert_allclose(
        sticks["trunk"][k][0], data.oMi[model.getJointId("hip_r")].translation[:2], atol=1e-12
    )
    grf = run_dir.read_columns(run / run_dir.GRF)
    np.testing.assert_allclose(scene.grf[0][k][2:], [grf["fx_N"][i], grf["fy_N"][i]])
    assert scene.grf[0][k][1] == 0.0  # on the ground


def test_not_a_run_folder(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "x.gif"
    assert main(["animate", str(empty), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not a run folder" in err and "kinematics.csv" in err
    assert main(["animate", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert not out.exists()


def test_missing_coordinate_column(run, tmp_path, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    cols = run_dir.read_columns(run / run_dir.KINEMATICS)
    del cols["knee_r_rad"]
    run_dir.write_columns(bad / run_dir.KINEMATICS, cols)
    run_dir.write_columns(bad / run_dir.GRF, run_dir.read_columns(run / run_dir.GRF))
    assert main(["animate", str(bad), "--out", str(tmp_path / "x.html")]) == 2
    assert "knee_r" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()


@pytest.mark.parametrize("name", ["jump.avi", "jump"])
def test_unknown_extension(run, tmp_path, capsys, name):
    out = tmp_path / "out" / name
    out.parent.mkdir()
    assert main(["animate", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown format" in err and ".gif" in err
    assert _files(out.parent) == []


def test_unwritable_out(run, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out in (tmp_path / "no" / "such" / "x.gif", blocker / "x.gif", tmp_path):
        target = out if out != tmp_path else tmp_path / "dir.gif"
        if out == tmp_path:
            target.mkdir()
        assert main(["animate", str(run), "--out", str(target)]) == 2
        err = capsys.readouterr().err
        assert "--out" in err and ("does not exist" in err or "is a folder" in err)
    assert _files(tmp_path) == ["dir.gif", "file"]
    assert list((tmp_path / "dir.gif").iterdir()) == []


def test_mp4_without_ffmpeg_says_what_to_do(run, tmp_path, capsys, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    assert main(["animate", str(run), "--out", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err
    assert "ffmpeg" in err and ".gif" in err
    assert _files(tmp_path) == []


def test_api_errors(run, tmp_path, body):
    with pytest.raises(AnimationError, match="labels"):
        animate([run], tmp_path / "x.gif", labels=["a", "b"])
    with pytest.raises(AnimationError, match="positive"):
        build_scene([read_run(run, body)], body, fps=0)
    assert _files(tmp_path) == []


_DOM = r"""
const fs = require("fs");
const html = fs.readFileSync(process.argv[1], "utf8");
const json = html.match(
  /<script type="application\/json" id="histmuscle-frames">([\s\S]*?)<\/script>/)[1];
const code = html.match(/<script>([\s\S]*?)<\/script>/)[1];
const els = {};
const el = (id) => (els[id] = els[id] || { id, attrs: {}, textContent: "", value: 0, max: 0,
  setAttribute(k, v) { this.attrs[k] = String(v); }, addEventListener() {} });
for (const m of html.matchAll(/ id="([^"]+)"/g)) el(m[1]);
el("histmuscle-frames").textContent = json;
global.document = { getElementById: (id) => els[id] || null };
let calls = 0;
global.requestAnimationFrame = (f) => { if (calls++ < 50) setImmediate(() => f(calls * 200)); };
eval(code);
setTimeout(() => console.log(JSON.stringify(Object.values(els).map((e) => [e.id, e.attrs]))), 300);
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's script")
def test_html_script_draws_every_segment(run, tmp_path):
    """The page's script, run by node against a stub DOM, sets every segment's points."""
    out = animate([run, run], tmp_path / "jump.html", fps=FPS)
    proc = subprocess.run(
        ["node", "-e", _DOM, str(out)], capture_output=True, text=True, timeout=60, check=True
    )
    attrs = dict(json.loads(proc.stdout))
    for r in (0, 1):
        for link in URDF_LINKS:
            points = attrs[f"stick-{r}-{link}"]["points"].split()
            xy = [float(v) for p in points for v in p.split(",")]
            assert len(points) == 2 and np.all(np.isfinite(xy))
        assert {"x1", "y1", "x2", "y2"} <= set(attrs[f"grf-{r}"])


def test_an_existing_animation_is_replaced(run, tmp_path):
    out = tmp_path / "jump.gif"
    out.write_bytes(b"old")
    assert main(["animate", str(run), "--out", str(out)]) == 0
    assert out.read_bytes()[:3] == b"GIF"
