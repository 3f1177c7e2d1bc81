"""Stick-figure animations of run folders: GIF, MP4 (matplotlib) or a self-contained HTML page.

A run folder is what ``histmuscle simulate --out DIR`` (or ``jump``, ``collocate``) writes:
``kinematics.csv`` (``time_s`` and one column ``<coordinate>_m`` or ``<coordinate>_rad`` per
generalized coordinate of the body) and ``grf.csv`` (``time_s``, ``fx_N``, ``fy_N``, and
``cop_x_m`` when the centre of pressure is recorded).

Every frame is drawn from the Pinocchio forward kinematics of the body (default: the
repository's jumper, :func:`histmuscle.model.body.load_body`):

- per link a stick through its joint centres (a root link with several children: from their
  centre through its COM to the mirror point; a leaf link: from its joint through its COM to
  the mirror point);
- per link the outline of its URDF ``<visual>`` box, when the URDF has one;
- the ground line and the ground reaction force as an arrow from the centre of pressure (from
  ``grf.csv`` if recorded, else the mean position of the foot contact elements within
  :data:`CONTACT_BAND_M` of the ground), :data:`GRF_SCALE_M_PER_BW` metres per body weight;
- the time.

Several runs are drawn side by side (one panel each) or overlaid in one panel with a legend.
The output format follows the file's extension (:data:`FORMATS`); the file is written under a
temporary name and moved into place at the end, so a failed render leaves nothing behind.
"""

from __future__ import annotations

import html
import json
import math
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from histmuscle.io import run_dir
from histmuscle.model.body import GRAVITY, Body, load_body
from histmuscle.model.contact import ContactParams, ContactPointTable
from histmuscle.resources import DATA_DIR

__all__ = [
    "FORMATS",
    "AnimationError",
    "RunMotion",
    "Skeleton",
    "Scene",
    "read_run",
    "skeleton",
    "build_scene",
    "check_output",
    "animate",
]

FORMATS = (".gif", ".mp4", ".html")
"""Output formats, by file extension."""

GRF_SCALE_M_PER_BW = 0.3
"""Length of the GRF arrow per body weight of force, m."""

CONTACT_BAND_M = 0.01
"""Foot contact elements this close to the ground (or below it) locate the GRF arrow, m."""

CONTACT_POINTS_FILE = DATA_DIR / "jumper_contact_points.csv"


class AnimationError(ValueError):
    """An output file or an option that cannot be animated (the message says which and why);
    a run folder that cannot be read raises :class:`~histmuscle.io.run_dir.RunFolderError`."""


@dataclass(frozen=True)
class RunMotion:
    """One run's motion: sample times (n,), s; configurations (n, nq) in the body's
    coordinate order; GRF (n, 2) [fx, fy], N; centre-of-pressure x (n,), m, or None."""

    label: str
    time_s: np.ndarray
    q: np.ndarray
    grf_N: np.ndarray
    cop_x_m: np.ndarray | None


def read_run(path: str | Path, body: Body, label: str | None = None) -> RunMotion:
    """Read ``kinematics.csv`` and ``grf.csv`` of a run folder for ``body``.

    :class:`~histmuscle.io.run_dir.RunFolderError` if ``path`` is not a folder, a file is
    missing or unreadable, a coordinate of the body has no column or the two tables disagree
    on their times.
    """
    names = [(f"{n}_m", f"{n}_rad") for n in body.coordinate_names]
    run = run_dir.read_run(path, kinematics=names, grf=("fx_N", "fy_N"))
    kin, grf = run.kinematics, run.grf
    q = np.column_stack([next(kin[c] for c in cols if c in kin) for cols in names])
    cop = grf.get("cop_x_m")
    return RunMotion(
        label or Path(path).resolve().name,
        kin["time_s"],
        q,
        np.column_stack([grf["fx_N"], grf["fy_N"]]),
        None if cop is None else cop.copy(),
    )


@dataclass(frozen=True)
class Skeleton:
    """What is drawn of a body, per link: ``links[i]`` is drawn as the polyline
    ``sticks[i]`` ((p, 3) points in the link frame ``frame_ids[i]``) and, if
    ``boxes[i]`` is not None, as the box ``(joint id, placement in that joint, half sides)``;
    ``contact_points[c]`` (m) is a foot contact element in the frame ``contact_frame_ids[c]``."""

    links: tuple[str, ...]
    frame_ids: tuple[int, ...]
    sticks: tuple[np.ndarray, ...]
    boxes: tuple[tuple[int, pin.SE3, np.ndarray] | None, ...]
    contact_frame_ids: np.ndarray
    contact_points: np.ndarray


def _visual_boxes(body: Body) -> dict[str, tuple[int, pin.SE3, np.ndarray]]:
    """The URDF's visual boxes by link name (none if the URDF has no visual geometry)."""
    if body.urdf_path is None:
        return {}
    try:
        geom = pin.buildGeomFromUrdf(body.model, str(body.urdf_path), pin.GeometryType.VISUAL)
    except Exception:  # no or unsupported visual geometry: sticks only
        return {}
    out = {}
    for obj in geom.geometryObjects:
        half = getattr(obj.geometry, "halfSide", None)
        if half is None:
            continue
        link = body.model.frames[obj.parentFrame].name
        out.setdefault(link, (int(obj.parentJoint), pin.SE3(obj.placement), np.array(half)))
    return out


def skeleton(body: Body) -> Skeleton:
    """The sticks and boxes of every link (BODY frame) of ``body``, and its foot contact
    elements (those of ``data/jumper_contact_points.csv`` whose frames the body has)."""
    model = body.model
    frames = [(i, f) for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY and i > 0]
    by_joint = {int(f.parentJoint): (i, f) for i, f in frames}
    boxes = _visual_boxes(body)
    links, ids, sticks, link_boxes = [], [], [], []
    for i, f in frames:
        j = int(f.parentJoint)
        to_link = f.placement.inverse()
        children = []
        for jc in range(1, model.njoints):
            if model.parents[jc] == j and jc in by_joint:
                child = by_joint[jc][1]
                children.append((to_link * model.jointPlacements[jc] * child.placement).translation)
        com = to_link.act(model.inertias[j].lever)
        if len(children) == 1:
            points = [np.zeros(3), children[0]]
        else:
            start = np.mean(children, axis=0) if children else np.zeros(3)
            points = [start, 2.0 * com - start]
        links.append(f.name)
        ids.append(i)
        sticks.append(np.array(points))
        link_boxes.append(boxes.get(f.name))
    cids, cpts = [], []
    if CONTACT_POINTS_FILE.is_file():
        table = ContactPointTable.from_csv(CONTACT_POINTS_FILE)
        for name, p in zip(table.frames, table.positions):
            if model.existFrame(name, pin.FrameType.BODY):
                cids.append(int(model.getFrameId(name, pin.FrameType.BODY)))
                cpts.append(p)
    return Skeleton(
        tuple(links),
        tuple(ids),
        tuple(sticks),
        tuple(link_boxes),
        np.array(cids, dtype=int),
        np.array(cpts, dtype=float).reshape(-1, 3),
    )


@dataclass(frozen=True)
class Scene:
    """Frame-by-frame drawing data (x-y plane, m) of one or several runs.

    ``time_s`` (K,): the playback times; ``index[r]`` (K,): the sample of run ``r`` shown
    at each frame (its last sample once the run has ended) and ``shown_time_s[r]`` (K,) that
    sample's time; ``sticks[r][link]`` (K, p, 2);
    ``boxes[r][link]`` (K, 4, 2) (links with a visual box only); ``grf[r]`` (K, 4): the GRF
    arrow's base x, y and its vector (N); ``ground_y_m``; ``body_weight_N``.
    """

    labels: tuple[str, ...]
    links: tuple[str, ...]
    time_s: np.ndarray
    index: tuple[np.ndarray, ...]
    shown_time_s: tuple[np.ndarray, ...]
    sticks: tuple[dict[str, np.ndarray], ...]
    boxes: tuple[dict[str, np.ndarray], ...]
    grf: tuple[np.ndarray, ...]
    ground_y_m: float
    body_weight_N: float

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of everything drawn, m, with a margin."""
        pts = [a.reshape(-1, 2) for run in self.sticks for a in run.values()]
        pts += [a.reshape(-1, 2) for run in self.boxes for a in run.values()]
        xy = np.vstack(pts)
        x0, y0 = xy.min(axis=0)
        x1, y1 = xy.max(axis=0)
        reach = GRF_SCALE_M_PER_BW * max(
            (float(np.max(np.abs(g[:, 2:]))) / self.body_weight_N for g in self.grf), default=0
        )
        y1 = max(y1, self.ground_y_m + reach)
        return x0 - 0.15, x1 + 0.15, min(y0, self.ground_y_m) - 0.05, y1 + 0.1


def _frame_times(runs: Sequence[RunMotion], fps: float, speed: float) -> np.ndarray:
    t0 = min(float(r.time_s[0]) for r in runs)
    t1 = max(float(r.time_s[-1]) for r in runs)
    step = speed / fps
    return t0 + step * np.arange(int(math.floor((t1 - t0) / step + 1e-9)) + 1)


def build_scene(
    runs: Sequence[RunMotion], body: Body, fps: float = 30.0, speed: float = 1.0
) -> Scene:
    """The drawing data of ``runs`` at ``fps`` frames per second of playback, played at
    ``speed`` times real time (each frame shows the sample nearest its time)."""
    if not runs:
        raise AnimationError("no run to animate")
    if not (fps > 0 and math.isfinite(fps)) or not (speed > 0 and math.isfinite(speed)):
        raise AnimationError(f"fps and speed must be positive, got fps={fps}, speed={speed}")
    sk = skeleton(body)
    model = body.model
    data = body.new_data()
    ground = ContactParams.default().ground_height_m
    weight = body.total_mass() * float(np.linalg.norm(GRAVITY))
    times = _frame_times(runs, fps, speed)
    indices, sticks, boxes, grfs = [], [], [], []
    for run in runs:
        t = run.time_s
        after = np.clip(np.searchsorted(t, times), 0, t.size - 1)
        before = np.clip(after - 1, 0, t.size - 1)
        idx = np.where(np.abs(t[before] - times) <= np.abs(t[after] - times), before, after)
        st = {name: np.empty((times.size, len(p), 2)) for name, p in zip(sk.links, sk.sticks)}
        bx = {name: np.empty((times.size, 4, 2)) for name, b in zip(sk.links, sk.boxes) if b}
        grf = np.empty((times.size, 4))
        for k, i in enumerate(idx):
            pin.forwardKinematics(model, data, run.q[i])
            pin.updateFramePlacements(model, data)
            for name, fid, pts, box in zip(sk.links, sk.frame_ids, sk.sticks, sk.boxes):
                st[name][k] = (pts @ data.oMf[fid].rotation.T + data.oMf[fid].translation)[:, :2]
                if box is not None:
                    jid, placement, half = box
                    m = data.oMi[jid] * placement
                    corners = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]) * half
                    bx[name][k] = (corners @ m.rotation.T + m.translation)[:, :2]
            grf[k, 2:] = run.grf_N[i]
            grf[k, 1] = ground
            if run.cop_x_m is not None and np.isfinite(run.cop_x_m[i]):
                grf[k, 0] = run.cop_x_m[i]
            elif sk.contact_frame_ids.size:
                world = np.array(
                    [
                        data.oMf[int(f)].act(p)
                        for f, p in zip(sk.contact_frame_ids, sk.contact_points)
                    ]
                )
                near = world[:, 1] <= ground + CONTACT_BAND_M
                grf[k, 0] = world[near if near.any() else slice(None), 0].mean()
            else:
                low = np.vstack([a[k] for a in st.values()])
                grf[k, 0] = low[np.argmin(low[:, 1]), 0]
        indices.append(idx)
        sticks.append(st)
        boxes.append(bx)
        grfs.append(grf)
    return Scene(
        tuple(r.label for r in runs),
        sk.links,
        times,
        tuple(indices),
        tuple(r.time_s[i] for r, i in zip(runs, indices)),
        tuple(sticks),
        tuple(boxes),
        tuple(grfs),
        float(ground),
        weight,
    )


def check_output(out: str | Path) -> tuple[Path, str]:
    """The output path and its format; AnimationError for an unknown extension, a folder or
    a destination whose folder does not exist or cannot be written."""
    path = Path(out)
    fmt = path.suffix.lower()
    if fmt not in FORMATS:
        raise AnimationError(
            f"--out {path}: unknown format {path.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(FORMATS)}"
        )
    if path.is_dir():
        raise AnimationError(f"--out {path}: is a folder; give a file name ending in {fmt}")
    parent = path.parent
    if not parent.is_dir():
        raise AnimationError(f"--out {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise AnimationError(f"--out {path}: folder {parent} is not writable")
    if fmt == ".mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise AnimationError(
                f"--out {path}: writing .mp4 needs ffmpeg, which is not installed; "
                "write .gif or .html instead, or install ffmpeg"
            )
    return path, fmt


def _colour(r: int) -> str:
    palette = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
    return palette[r % len(palette)]


def _left(link: str) -> bool:
    return link.endswith("_l")


def _render_matplotlib(scene: Scene, tmp: Path, fmt: str, fps: float, overlay: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Polygon

    x0, x1, y0, y1 = scene.bounds()
    n_panels = 1 if overlay else len(scene.labels)
    height = 5.0
    width = max(2.0, height * (x1 - x0) / (y1 - y0) + 0.6)
    fig, axes = plt.subplots(
        1, n_panels, figsize=(width * n_panels, height), squeeze=False, sharey=True
    )
    axes = list(axes[0])
    artists: list[tuple[int, str, object, object]] = []
    arrows, clocks = [], []
    scale = GRF_SCALE_M_PER_BW / scene.body_weight_N
    for r, label in enumerate(scene.labels):
        ax = axes[0 if overlay else r]
        colour = _colour(r) if overlay else "#1f77b4"
        for link in scene.links:
            alpha = 0.45 if _left(link) else 1.0
            box = None
            if link in scene.boxes[r]:
                box = Polygon(
                    scene.boxes[r][link][0], closed=True, fc=colour, ec="none", alpha=0.15 * alpha
                )
                ax.add_patch(box)
            (line,) = ax.plot(
                *scene.sticks[r][link][0].T, "-o", color=colour, alpha=alpha, lw=2.5, ms=3
            )
            artists.append((r, link, line, box))
        g = scene.grf[r][0]
        arrow = ax.annotate(
            "",
            xy=(g[0] + scale * g[2], g[1] + scale * g[3]),
            xytext=(g[0], g[1]),
            arrowprops=dict(arrowstyle="-|>", color="#2ca02c" if not overlay else colour, lw=2),
        )
        arrows.append(arrow)
        if overlay:
            ax.plot([], [], "-", color=colour, lw=2.5, label=label)
    for i, ax in enumerate(axes):
        ax.axhline(scene.ground_y_m, color="0.3", lw=1.5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, forward)")
        if i == 0:
            ax.set_ylabel("y (m, up)")
        if not overlay:
            ax.set_title(scene.labels[i], fontsize=10)
        clocks.append(ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top"))
    axes[0].plot(
        [],
        [],
        color="0.3" if overlay else "#2ca02c",
        lw=2,
        label=f"GRF, {GRF_SCALE_M_PER_BW:g} m per body weight",
    )
    axes[0].legend(loc="lower right", fontsize=7)
    fig.tight_layout()

    def draw(k: int) -> list:
        for r, link, line, box in artists:
            line.set_data(*scene.sticks[r][link][k].T)
            if box is not None:
                box.set_xy(scene.boxes[r][link][k])
        for r, arrow in enumerate(arrows):
            g = scene.grf[r][k]
            arrow.xy = (g[0] + scale * g[2], g[1] + scale * g[3])
            arrow.set_position((g[0], g[1]))
        for i, clock in enumerate(clocks):
            t = scene.time_s[k] if overlay else scene.shown_time_s[i][k]
            clock.set_text(f"t = {t:.3f} s")
        return []

    anim = animation.FuncAnimation(fig, draw, frames=scene.time_s.size, blit=False)
    writer = (animation.PillowWriter if fmt == ".gif" else animation.FFMpegWriter)(fps=fps)
    try:
        anim.save(str(tmp), writer=writer, dpi=80)
    finally:
        plt.close(fig)


_HTML_SCRIPT = """
(function () {
  const data = JSON.parse(document.getElementById("histmuscle-frames").textContent);
  const n = data.time_s.length;
  const slider = document.getElementById("frame");
  const clock = document.getElementById("clock");
  const button = document.getElementById("play");
  const fmt = (p) => p.map((xy) => xy[0] + "," + xy[1]).join(" ");
  function show(k) {
    data.runs.forEach((run, r) => {
      for (const link of data.links) {
        document.getElementById("stick-" + r + "-" + link).setAttribute(
          "points", fmt(run.sticks[link][k]));
        const box = document.getElementById("box-" + r + "-" + link);
        if (box) box.setAttribute("points", fmt(run.boxes[link][k]));
      }
      const g = run.grf[k];
      const a = document.getElementById("grf-" + r);
      a.setAttribute("x1", g[0]);
      a.setAttribute("y1", g[1]);
      a.setAttribute("x2", g[0] + data.grf_scale * g[2]);
      a.setAttribute("y2", g[1] + data.grf_scale * g[3]);
      const c = document.getElementById("clock-" + r);
      if (c) c.textContent = "t = " + data.shown_time_s[r][k].toFixed(3) + " s";
    });
    clock.textContent = "t = " + data.time_s[k].toFixed(3) + " s";
    slider.value = k;
  }
  let k = 0, playing = true, last = null;
  function tick(now) {
    if (playing) {
      if (last === null) last = now;
      if (now - last >= 1000 / data.fps) {
        last = now;
        k = (k + 1) % n;
        show(k);
      }
    }
    requestAnimationFrame(tick);
  }
  slider.max = n - 1;
  slider.addEventListener("input", () => { k = Number(slider.value); show(k); });
  button.addEventListener("click", () => {
    playing = !playing;
    button.textContent = playing ? "pause" : "play";
  });
  show(0);
  requestAnimationFrame(tick);
})();
"""


def _html(scene: Scene, fps: float, overlay: bool) -> str:
    x0, x1, y0, y1 = scene.bounds()
    w = x1 - x0
    n_panels = 1 if overlay else len(scene.labels)

    def rounded(a: np.ndarray) -> list:
        return np.round(a, 4).tolist()

    payload = {
        "fps": fps,
        "time_s": rounded(scene.time_s),
        "shown_time_s": [rounded(t) for t in scene.shown_time_s],
        "links": list(scene.links),
        "grf_scale": GRF_SCALE_M_PER_BW / scene.body_weight_N,
        "runs": [
            {
                "label": label,
                "sticks": {k: rounded(v) for k, v in scene.sticks[r].items()},
                "boxes": {k: rounded(v) for k, v in scene.boxes[r].items()},
                "grf": [[round(float(x), 4) for x in g] for g in scene.grf[r]],
            }
            for r, label in enumerate(scene.labels)
        ],
    }
    text = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    esc = html.escape
    body = []
    for r, label in enumerate(scene.labels):
        colour = _colour(r) if overlay else "#1f77b4"
        dx = 0.0 if overlay else r * w
        body.append(f'<g transform="translate({dx:.4f} 0)" data-run="{esc(label)}">')
        if not overlay:
            body.append(
                f'<text x="{x0 + w / 2:.4f}" y="{-y1 + 0.06:.4f}" font-size="0.05" '
                f'text-anchor="middle" transform="scale(1 -1)">{esc(label)}</text>'
            )
            body.append(
                f'<text id="clock-{r}" x="{x0 + 0.03:.4f}" y="{-y1 + 0.14:.4f}" '
                'font-size="0.04" transform="scale(1 -1)"></text>'
            )
        body.append(
            f'<line x1="{x0:.4f}" y1="{scene.ground_y_m}" x2="{x1:.4f}" '
            f'y2="{scene.ground_y_m}" stroke="#555" stroke-width="0.008"/>'
        )
        for link in scene.links:
            opacity = 0.45 if _left(link) else 1.0
            if link in scene.boxes[r]:
                body.append(
                    f'<polygon id="box-{r}-{esc(link)}" data-link="{esc(link)}" '
                    f'fill="{colour}" fill-opacity="{0.15 * opacity:.3f}" stroke="none">'
                    f"<title>{esc(link)}</title></polygon>"
                )
            body.append(
                f'<polyline id="stick-{r}-{esc(link)}" data-link="{esc(link)}" fill="none" '
                f'stroke="{colour}" stroke-opacity="{opacity}" stroke-width="0.018" '
                f'stroke-linecap="round" stroke-linejoin="round"><title>{esc(link)}</title>'
                "</polyline>"
            )
        body.append(
            f'<line id="grf-{r}" stroke="#2ca02c" stroke-width="0.012" marker-end="url(#arrow)"/>'
        )
        body.append("</g>")
    legend = "".join(
        f'<li style="color:{_colour(r) if overlay else "#1f77b4"}">{esc(label)}</li>'
        for r, label in enumerate(scene.labels)
    )
    view = f"{x0:.4f} {-y1:.4f} {w * n_panels:.4f} {y1 - y0:.4f}"
    px_h = 520
    px_w = int(px_h * w * n_panels / (y1 - y0))
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>histmuscle: {esc(", ".join(scene.labels))}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
#controls {{ margin: 0.5em 0; }}
#clock {{ font-family: monospace; margin-left: 1em; }}
svg {{ border: 1px solid #ddd; background: #fff; }}
</style>
</head>
<body>
<h1 style="font-size:1.2em">histmuscle: {esc(", ".join(scene.labels))}</h1>
<div id="controls"><button id="play">pause</button>
<input id="frame" type="range" min="0" value="0" style="width:20em">
<span id="clock"></span></div>
<svg xmlns="http://www.w3.org/2000/svg" width="{px_w}" height="{px_h}" viewBox="{view}">
<defs><marker id="arrow" viewBox="0 0 10 10" refX="8" refY="5" markerWidth="4"
markerHeight="4" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#2ca02c"/>
</marker></defs>
<g transform="scale(1 -1)">
{chr(10).join(body)}
</g>
</svg>
<ul>{legend}</ul>
<p>Segments: {esc(", ".join(scene.links))} (left side lighter). Ground reaction force in
green from the centre of pressure, {GRF_SCALE_M_PER_BW:g} m per body weight
({scene.body_weight_N:.0f} N).</p>
<script type="application/json" id="histmuscle-frames">{text}</script>
<script>{_HTML_SCRIPT}</script>
</body>
</html>
"""


def animate(
    run_dirs: Sequence[str | Path],
    out: str | Path,
    *,
    labels: Sequence[str] | None = None,
    fps: float = 30.0,
    speed: float = 1.0,
    overlay: bool = False,
    body: Body | None = None,
) -> Path:
    """Animate the runs in ``run_dirs`` into ``out`` (format from its extension, see
    :data:`FORMATS`), one panel per run or all in one with ``overlay``. ``labels`` name the
    runs (default: the folder names). Everything is checked before anything is written;
    AnimationError (RunFolderError for a run folder) names the problem. Returns the written
    path."""
    path, fmt = check_output(out)
    if not run_dirs:
        raise AnimationError("give at least one run folder")
    if labels is not None and len(labels) != len(run_dirs):
        raise AnimationError(f"{len(labels)} labels for {len(run_dirs)} run folders")
    body = body if body is not None else load_body()
    runs = [
        read_run(d, body, None if labels is None else labels[i]) for i, d in enumerate(run_dirs)
    ]
    scene = build_scene(runs, body, fps, speed)
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex}.tmp{path.suffix}")
    try:
        if fmt == ".html":
            tmp.write_text(_html(scene, fps, overlay), encoding="utf-8")
        else:
            _render_matplotlib(scene, tmp, fmt, fps, overlay)
        os.replace(tmp, path)
    except OSError as exc:
        raise AnimationError(f"--out {path}: could not write: {exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path
