"""Benchmark of this tree against an older revision, side by side: same results, no slower.

    OPENBLAS_NUM_THREADS=1 python -m bench.bench_baseline [--rev 8e79ebe] [--repeat 3]
        [--duration 1.0] [--traces DIR] [--tol 1e-9]

The revision's source is unpacked (``git archive``) into a temporary folder, removed at exit;
the new tree is the checkout this file is in, as it is on disk. Every run is
``histmuscle.cli`` in a fresh process with ``PYTHONPATH`` set to one tree and
``OPENBLAS_NUM_THREADS=1``, old and new alternating (which goes first swaps every repeat),
``--repeat`` times each, with options both versions accept:

- ``simulate`` of the default jump for ``hill``, ``hill_fd``, ``hill_fd_fe`` (engine
  ``sundials``) and ``hill`` (engine ``pinocchio``) over ``--duration`` s: jump height and
  take-off velocity from ``summary.json``, the integration's wall time (its ``wall_time_s``)
  and the process's;
- ``insitu`` with the default plugins on the embedded data (the nine stretches against the
  published values): every ``simulated_N`` of ``insitu_protocols.csv``;
- with ``--traces DIR`` (the measured Herzog & Leonard 2002 traces), ``insitu --traces``:
  every ``rmse_N`` of ``insitu_rmse.csv``.

The in situ values are taken at full precision (the CSV files round to 6 digits) from the
rows the CLI writes, as the ``histmuscle.experiments.insitu`` functions return them. A
result's |difference| is its largest deviation from the old tree's first run over every
run of both trees. Prints one table (progress goes to stderr); exit status 1 if a result
differs by more than ``--tol`` relative. Times are reported, never judged: new/old of the
medians, with each tree's min-max over the repeats.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_REV = "8e79ebe"
SIMULATIONS = (
    ("hill", "sundials"),
    ("hill_fd", "sundials"),
    ("hill_fd_fe", "sundials"),
    ("hill", "pinocchio"),
)
# summary.json keys compared: (quantity, key in the old version, key in the new one)
SUMMARY_KEYS = (
    ("jump height, m", "jump_height_m", "jump_height_m"),
    ("take-off velocity, m/s", "takeoff_com_velocity_m_per_s", "takeoff_com_velocity_m_per_s"),
)
INTEGRATION_TIME = ("integration time, s", "wall_time_s", "wall_time_s")
# in situ rows: (the name of a row, from its fields; the value compared)
INSITU_ROWS = {
    "protocols": ("{plugin} {speed_mm_per_s} mm/s +{stretch_mm} mm {quantity}", "simulated_N"),
    "traces": ("{plugin} {trial} {window} rmse_N", "rmse_N"),
}
# Runs the CLI and writes {"histmuscle": the package imported, "rows": the in situ rows}.
_DRIVER = """
import json, sys
import histmuscle
from histmuscle import cli
rows = []
if sys.argv[2] == "insitu":
    from histmuscle.experiments import insitu
    def keep(f):
        def wrapped(*args, **kwargs):
            out = f(*args, **kwargs)
            rows.extend(out)
            return out
        return wrapped
    insitu.run_protocols = keep(insitu.run_protocols)
    insitu.write_rmse_table = keep(insitu.write_rmse_table)
code = cli.main(sys.argv[2:])
with open(sys.argv[1], "w") as fh:
    json.dump({"histmuscle": histmuscle.__file__, "rows": rows}, fh, default=float)
sys.exit(code)
"""


def git(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True)


def resolve(rev: str) -> str:
    """The commit of ``rev`` in this repository; SystemExit with the reason if there is none."""
    if git("rev-parse", "--show-toplevel").returncode != 0:
        sys.exit(f"bench_baseline: {REPO} is not a git checkout: no old revision to compare with")
    found = git("rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    if found.returncode != 0:
        sys.exit(f"bench_baseline: unknown revision {rev!r} in {REPO}")
    return found.stdout.strip()


def unpack(commit: str, into: Path) -> None:
    """The source of ``commit`` as files in ``into`` (nothing to clean in git)."""
    into.mkdir()
    archive = subprocess.Popen(["git", "-C", str(REPO), "archive", commit], stdout=subprocess.PIPE)
    tar = subprocess.run(["tar", "-x", "-C", str(into)], stdin=archive.stdout)
    archive.stdout.close()  # type: ignore[union-attr]
    if archive.wait() != 0 or tar.returncode != 0:
        sys.exit(f"bench_baseline: could not unpack {commit} into {into}")


Run = tuple[dict, float]  # a run's outputs and its process's wall time, s


class Runner:
    """Runs the CLI in a fresh process under one tree; each run gets its own folder."""

    def __init__(self, scratch: Path, total: int) -> None:
        self.scratch, self.total, self.done = scratch, total, 0

    def __call__(self, name: str, tree: Path, cli_args: list[str]) -> Run:
        """The run's outputs (``summary``: its summary.json; ``rows``: its in situ rows) and
        the process's wall time."""
        self.done += 1
        run = self.scratch / f"{self.done:03d}_{name}"
        run.mkdir()
        report = run / "driver.json"
        args = [*cli_args, "--out", str(run / "out")]
        env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
        t0 = time.perf_counter()
        proc = subprocess.run(  # cwd: not a tree, or `python -c` would import from it
            [sys.executable, "-c", _DRIVER, str(report), *args],
            cwd=run,
            env=env,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        label = f"{name} histmuscle {' '.join(cli_args)}"
        if proc.returncode != 0:
            sys.exit(f"bench_baseline: {label} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
        out = json.loads(report.read_text())
        if not Path(out["histmuscle"]).resolve().is_relative_to(tree.resolve()):
            sys.exit(f"bench_baseline: {label} imported {out['histmuscle']}, not {tree}")
        summary = run / "out" / "summary.json"
        if summary.is_file():
            out["summary"] = json.loads(summary.read_text())
        print(f"[{self.done}/{self.total}] {label}: {wall:.1f} s", file=sys.stderr, flush=True)
        return out, wall


Series = tuple[str, str, list, list]  # task, quantity, the old runs' values, the new runs'


def series(task: str, old: list[Run], new: list[Run]) -> tuple[list[Series], list[Series]]:
    """(results, times): the :data:`Series` of one task, from its old and new runs."""
    old_out, new_out = [o for o, _ in old], [n for n, _ in new]
    times: list[Series] = []
    if task.startswith("simulate"):

        def pair(keys: tuple[str, str, str]) -> Series:
            quantity, k_old, k_new = keys
            return (
                task,
                quantity,
                [o["summary"][k_old] for o in old_out],
                [n["summary"][k_new] for n in new_out],
            )

        results = [pair(keys) for keys in SUMMARY_KEYS]
        times.append(pair(INTEGRATION_TIME))
    else:
        naming, value = INSITU_ROWS[task.split()[1]]
        old_v = [{naming.format(**r): r[value] for r in o["rows"]} for o in old_out]
        new_v = [{naming.format(**r): r[value] for r in n["rows"]} for n in new_out]
        results = [
            (task, name, [v.get(name) for v in old_v], [v.get(name) for v in new_v])
            for name in dict.fromkeys([*old_v[0], *new_v[0]])
        ]
    times.append((task, "process time, s", [w for _, w in old], [w for _, w in new]))
    return results, times


def deviation(old: float | None, new: float | None) -> float:
    """|new - old|: 0 if both are equal, missing or NaN alike; inf if only one is."""
    if old == new or (old != old and new != new):  # x != x: NaN
        return 0.0
    if old is None or new is None or old != old or new != new:
        return math.inf
    return abs(new - old)


def text(value: float | None) -> str:
    return "-" if value is None else f"{value:.12g}"


def result_row(s: Series, tol: float) -> tuple[str, ...]:
    """Table cells of a result; the last one says DIFFERS beyond ``tol`` relative."""
    task, quantity, old, new = s
    diff = max(deviation(old[0], v) for v in [*old, *new])
    scale = max(abs(v) for v in [*old, *new, 0.0] if v is not None and v == v)
    flag = "" if diff <= tol * scale else "DIFFERS"
    return (task, quantity, text(old[0]), text(new[0]), f"{diff:.2e}", "", "", "", flag)


def time_row(s: Series) -> tuple[str, ...]:
    task, quantity, old, new = s
    mo, mn = statistics.median(old), statistics.median(new)
    spread = [f"{min(t):.3f}-{max(t):.3f}" for t in (old, new)]
    return (
        task,
        f"{quantity} (median)",
        f"{mo:.3f}",
        f"{mn:.3f}",
        "",
        f"{mn / mo:.2f}",
        *spread,
        "",
    )


HEADER = (
    "task",
    "quantity",
    "old",
    "new",
    "|difference|",
    "new/old",
    "old min-max",
    "new min-max",
    "",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default=DEFAULT_REV, help="old revision (default: %(default)s)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per tree and task")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated time, s")
    ap.add_argument("--traces", type=Path, default=None, help="measured in situ traces folder")
    ap.add_argument("--tol", type=float, default=1e-9, help="relative tolerance of results")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    if args.traces is not None and not args.traces.is_dir():
        ap.error(f"--traces: no folder {args.traces}")
    commit = resolve(args.rev)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the folder goes on SIGTERM too

    simulate = ["simulate", "--duration", str(args.duration)]
    tasks = {
        f"simulate {model} {engine}": [*simulate, "--muscle-model", model, "--engine", engine]
        for model, engine in SIMULATIONS
    }
    tasks["insitu protocols"] = ["insitu"]
    if args.traces is not None:
        tasks["insitu traces"] = ["insitu", "--traces", str(args.traces.resolve())]

    with tempfile.TemporaryDirectory(prefix="bench_baseline_") as tmp:
        trees = {"old": Path(tmp) / "old", "new": REPO}
        unpack(commit, trees["old"])
        (Path(tmp) / "runs").mkdir()
        run = Runner(Path(tmp) / "runs", 2 * args.repeat * len(tasks))
        runs: dict[tuple[str, str], list[Run]] = {}
        for i in range(args.repeat):
            order = ("old", "new") if i % 2 == 0 else ("new", "old")
            for task, cli_args in tasks.items():
                for side in order:
                    runs.setdefault((task, side), []).append(run(side, trees[side], cli_args))

    results: list[Series] = []
    times: list[Series] = []
    for task in tasks:
        r, t = series(task, runs[task, "old"], runs[task, "new"])
        results += r
        times += t
    table = [result_row(s, args.tol) for s in results] + [time_row(s) for s in times]
    failed = sum(row[-1] == "DIFFERS" for row in table)

    head = git("rev-parse", "--short=10", "HEAD").stdout.strip()
    dirty = " with uncommitted changes" if git("status", "--porcelain").stdout.strip() else ""
    print(
        f"old: {args.rev} ({commit[:10]}); new: this tree ({head}{dirty}); runs per tree: "
        f"{args.repeat}, alternating; simulate --duration {args.duration}; tolerance "
        f"{args.tol:g} relative"
    )
    widths = [max(len(r[i]) for r in (HEADER, *table)) for i in range(len(HEADER))]
    for row in (HEADER, *table):
        print(
            "  ".join(
                c.rjust(w) if 2 <= i <= 7 else c.ljust(w)
                for i, (c, w) in enumerate(zip(row, widths))
            ).rstrip()
        )
    print(f"{len(results) - failed} of {len(results)} results agree to {args.tol:g}")
    if failed:
        print(f"bench_baseline: {failed} result(s) DIFFER from {args.rev}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:  # the temporary folder is gone already
        sys.exit(130)
