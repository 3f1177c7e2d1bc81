"""``histmuscle`` command line: every subcommand calls the public API and writes into --out."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from histmuscle import __version__
from histmuscle.resources import data_file

# One BLAS thread per simulation process (set before numpy loads): with default threading and
# a second busy process, one simulation ran 15x slower on a 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default, unless it has none or its help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action) or text


class _CommandParser(argparse.ArgumentParser):
    """A subcommand's parser: its help shows the defaults."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]


def _plugins(text: str) -> tuple[str, ...]:
    from histmuscle.muscles import registry

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one muscle model name")
    for n in names:
        try:
            registry.get_class(n)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return names


def _number(cast: type, valid: Callable[[Any], bool], rule: str) -> Callable[[str], Any]:
    """An argparse type: the text as ``cast`` (int or float), refused with ``rule`` unless
    ``valid``."""

    def parse(text: str) -> Any:
        try:
            value = cast(text)
        except ValueError:
            kind = "an integer" if cast is int else "a number"
            raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from None
        if not valid(value):
            raise argparse.ArgumentTypeError(f"{text}: {rule}")
        return value

    return parse


# Longest `simulate --duration`, s: a jump takes ~1.5 s; every 10 ms is an output row.
MAX_DURATION_S = 60.0
_duration = _number(
    float,
    lambda v: 0.0 < v <= MAX_DURATION_S,
    f"give a simulated time in (0, {MAX_DURATION_S:g}] s (a jump takes ~1.5 s)",
)
_seed = _number(int, lambda v: 0 <= v <= 2**32 - 1, f"must be in 0..{2**32 - 1}")
_positive_int = _number(int, lambda v: v >= 1, "must be >= 1")
_positive_float = _number(float, lambda v: 0.0 < v < math.inf, "must be positive and finite")


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse output folders that cannot be written (a file, inside a file, read-only); a
    command whose ``--out`` is a file (``out_is_file``) checks it itself."""
    from histmuscle.io import run_dir

    for option in ("out", "warm_start_out"):
        if option == "out" and getattr(args, "out_is_file", False):
            continue
        path = getattr(args, option, None)
        if path is not None:
            run_dir.check_out_dir(path, "--" + option.replace("_", "-"))


def _collocation_models() -> list[str]:
    """The registered plugins that declare :attr:`MuscleModel.collocation`."""
    from histmuscle.muscles import registry

    return [n for n in registry.available() if registry.get_class(n).collocation]


def _print_table(rows: list[dict], columns: tuple[str, ...]) -> None:
    def fmt(v: object) -> str:
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    cells = [[fmt(r[c]) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells), 0) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))


# The outcomes a jump command prints (all of them are in its summary.json).
JUMP_OUTCOMES = (
    "status",
    "jump_height_m",
    "takeoff_com_velocity_m_per_s",
    "com_apex_rise_m",
    "com_lowering_m",
    "peak_vertical_grf_bw",
    "takeoff_time_s",
    "end_time_s",
)


def _print_outcomes(summary: dict, keys: tuple[str, ...], out: Path, files: str) -> None:
    """A headed, rounded table of ``keys`` of ``summary``, then where the results are."""
    width = max(len(k) for k in keys)
    print(f"{'quantity':{width}s}  value")
    for k in keys:
        v = summary.get(k)
        print(f"{k:{width}s}  {f'{v:.4g}' if isinstance(v, float) else v}")
    print(f"results in {out}: {files}")


def cmd_plugins(args: argparse.Namespace) -> int:
    from histmuscle.muscles import registry

    for name in registry.available():
        print(f"{name:20s} {registry.get_class(name).description}")
    return 0


def cmd_insitu(args: argparse.Namespace) -> int:
    from histmuscle.experiments import insitu
    from histmuscle.io import run_dir

    if args.manifest is not None and args.traces is None:
        raise ValueError("--manifest lists the measured trials: it needs --traces DIR")
    out = Path(args.out)
    muscle = insitu.InSituMuscle.from_json(args.muscle)
    t0 = time.perf_counter()
    if args.traces is None:
        cols = ("plugin", "speed_mm_per_s", "stretch_mm", "quantity", "simulated_N", "published_N")
        with run_dir.staged(out) as tmp:
            rows = insitu.run_protocols(args.plugins, muscle)
            insitu.write_csv(tmp / "insitu_protocols.csv", rows, cols)
            insitu.plot_protocols(rows, tmp / "insitu_protocols.png")
        _print_table(rows, cols)
        print(
            f"\nwrote {out / 'insitu_protocols.csv'} ({time.perf_counter() - t0:.1f} s); "
            "give --traces DIR to compare with the measured traces"
        )
        return 0
    manifest = args.manifest or data_file("herzog_leonard_2002_manifest.csv")
    with run_dir.staged(out) as tmp:
        results = insitu.run_manifest(
            manifest,
            args.traces,
            args.plugins,
            scale_to_reference=args.scale_to_reference,
            muscle=muscle,
        )
        rows = insitu.write_rmse_table(results, tmp / "insitu_rmse.csv")
        insitu.plot_trials(results, tmp)
    _print_table(rows, ("plugin", "trial", "window", "rmse_N"))
    print()
    _print_table(insitu.mean_rmse(rows), ("plugin", "window", "mean_rmse_N"))
    print(f"\nwrote {out / 'insitu_rmse.csv'} ({time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_cycles(args: argparse.Namespace) -> int:
    from histmuscle.experiments import insitu
    from histmuscle.io import run_dir

    out = Path(args.out)
    muscle = insitu.InSituMuscle.from_json(args.muscle)
    cols = ("plugin", "cycle", "preceding_mm", "final_force_N")
    with run_dir.staged(out) as tmp:
        rows, series = insitu.run_cycles(args.plugins, muscle)
        insitu.write_csv(tmp / "cycles.csv", rows, cols)
        insitu.plot_cycles(series, tmp / "cycles.png")
    _print_table(rows, cols)
    print(f"\nwrote {out / 'cycles.csv'}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from histmuscle.simulate.jumper import simulate_to_dir

    summary = simulate_to_dir(
        args.muscle_model,
        args.excitations,
        args.duration,
        args.out,
        engine=args.engine,
        jit=args.jit,
    )
    _print_outcomes(
        summary,
        (*JUMP_OUTCOMES, "engine", "wall_time_s"),
        args.out,
        "summary.json, kinematics.csv, grf.csv, muscles.csv, OpenSim .mot files, plots",
    )
    return 0


def cmd_jump(args: argparse.Namespace) -> int:
    from histmuscle.optimize.jump import CHECKPOINT, TrackingTarget, run_jump

    if args.track and args.target_run:
        raise ValueError("give either --track or --target-run, not both")
    target = None
    if args.target_run:
        target = TrackingTarget.from_run(args.target_run)
    elif args.track:
        if not args.track_grf:
            raise ValueError("--track FILE.mot needs --track-grf GRF.mot (experimental GRF)")
        target = TrackingTarget.from_opensim(args.track, args.track_grf, args.body_mass)
    budget = QUICK_BUDGET if args.quick else args.budget
    try:
        summary = run_jump(
            args.out,
            args.muscle_model,
            args.optimizer,
            budget,
            args.seed,
            target,
            args.start,
            args.workers,
            args.dask_scheduler,
            args.resume,
            duration_s=args.duration,
            jit=args.jit,
        )
    except KeyboardInterrupt:
        checkpoint = args.out / CHECKPOINT
        kept = (
            f"progress kept in {checkpoint}; the same command with --resume goes on from it"
            if checkpoint.is_file()
            else "nothing was computed yet"
        )
        print(f"\nhistmuscle jump: interrupted; {kept}", file=sys.stderr)
        return 130
    _print_outcomes(
        summary,
        (
            "mode",
            "muscle_model",
            "optimizer",
            "evaluations",
            "best_cost",
            *JUMP_OUTCOMES,
            "optimization_wall_time_s",
        ),
        args.out,
        "summary.json, best_excitations.json, optimization.csv, the best jump's run files",
    )
    return 0


QUICK_BUDGET = 60
_JIT_HELP = (
    "compile the simulator's graph to C (gcc): 20-40 s per muscle model the first time, "
    "then loaded from ~/.cache/histmuscle/jit; about 2x faster simulations (bench/README.md)"
)


def cmd_collocate(args: argparse.Namespace) -> int:
    from histmuscle.collocation.run import CHECKPOINT_FILE, CollocationOptions, collocate_to_dir
    from histmuscle.io.force_plate import GrfTarget

    if args.track and args.track_grf:
        raise ValueError("give either --track or --track-grf, not both")
    if args.target_scale is not None and not args.track_grf:
        raise ValueError("--target-scale applies to --track-grf")
    target = None
    if args.track_grf:  # read and checked before anything is written
        target = GrfTarget.from_force_record(args.track_grf)
        if args.target_scale is not None:
            target = target.scaled(args.target_scale)
    try:
        summary = collocate_to_dir(
            args.muscle_model,
            args.nodes,
            args.out,
            CollocationOptions(
                progress=not args.verbose,
                track_dir=args.track,
                track_target=target,
                max_excitation=args.max_excitation,
                objective=args.objective,
                hessian=args.hessian,
                max_iter=args.max_iter,
                warm_start_dir=args.warm_start,
                print_level=5 if args.verbose else 0,
                smoothing_scale=args.smoothing_scale,
                symmetric=not args.both_legs,
                jit=args.jit,
                resume=args.resume,
                hessian_shift=args.hessian_shift,
                **{"scheme": args.scheme} if args.scheme else {},
            ),
            warm_start_out=args.warm_start_out,
        )
    except KeyboardInterrupt:
        kept = [
            str(p)
            for p in (args.out / CHECKPOINT_FILE, args.out / "first_order" / CHECKPOINT_FILE)
            if p.exists()
        ]
        print(
            f"histmuscle collocate: interrupted; progress kept in {', '.join(kept) or '-'}; "
            "the same command with --resume goes on from it",
            file=sys.stderr,
        )
        return 130
    keys = ("status", "iterations", "objective", "jump_height_m", "max_constraint_violation")
    _print_outcomes(
        summary,
        tuple(k for k in (*keys, *(k for k in summary if k.startswith("track_"))) if k in summary),
        args.out,
        "summary.json, solution.npz, the solution's run files (and its forward replay)",
    )
    return 0


def cmd_moment_arms(args: argparse.Namespace) -> int:
    from histmuscle.peers.moment_arm_report import moment_arms_to_dir

    summary = moment_arms_to_dir(args.out, args.osim)
    _print_outcomes(summary, tuple(summary), args.out, "moment-arm tables and plots")
    return 0


def cmd_export_osim(args: argparse.Namespace) -> int:
    from histmuscle.model.osim_export import export_osim

    try:
        path = export_osim(args.out, muscle_class=args.muscle_class)
    except OSError as exc:
        print(f"histmuscle export-osim: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from histmuscle.viz.animate import animate

    labels = [s.strip() for s in args.labels.split(",")] if args.labels else None
    path = animate(
        args.run_dirs, args.out, labels=labels, fps=args.fps, speed=args.speed, overlay=args.overlay
    )
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="histmuscle",
        description="Muscle-driven simulation with history-dependent muscle properties.",
        epilog="examples:\n"
        "  histmuscle plugins\n"
        "  histmuscle simulate --muscle-model hill_fd_fe --out out/jump\n"
        "  histmuscle animate out/jump --out out/jump.gif\n"
        "  histmuscle insitu --out out/insitu\n"
        "  histmuscle <command> --help",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--version", action="version", version=f"histmuscle {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_CommandParser)
    from histmuscle.muscles import registry

    models = ", ".join(registry.available())
    model_help = f"muscle model (registered: {models})"
    plugins_help = f"comma-separated muscle models (registered: {models})"
    out_help = "output folder (replaced whole by the new run)"

    p = sub.add_parser("plugins", help="list the registered muscle models")
    p.set_defaults(func=cmd_plugins)

    muscle_help = (
        "muscle JSON (default: data/cat_soleus_fitted.json; the paper's parameters "
        "are data/cat_soleus.json)"
    )
    p = sub.add_parser(
        "insitu",
        help="in situ stretches of Herzog & Leonard 2002 (paper Fig. 2)",
        epilog="example:\n"
        "  histmuscle insitu --out out/insitu\n"
        "  histmuscle insitu --traces DIR --scale-to-reference --out out/insitu_traces",
    )
    p.add_argument("--manifest", type=Path, help="trial manifest CSV (default: the shipped one)")
    p.add_argument(
        "--traces",
        type=Path,
        help="folder of the measured traces; without it the "
        "nine stretches run as protocols against the published summary values",
    )
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument(
        "--plugins", type=_plugins, default=("hill", "hill_fd", "hill_fd_fe"), help=plugins_help
    )
    p.add_argument(
        "--scale-to-reference",
        action="store_true",
        help="scale Fmax so the simulated reference trial matches the measured one",
    )
    p.add_argument("--muscle", type=Path, help=muscle_help)
    p.set_defaults(func=cmd_insitu)

    p = sub.add_parser(
        "cycles",
        help="stretch-shorten and shorten-stretch cycles (paper Fig. 3)",
        epilog="example:\n  histmuscle cycles --plugins hill_fd_fe --out out/cycles",
    )
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument(
        "--plugins", type=_plugins, default=("hill", "hill_fd", "hill_fd_fe"), help=plugins_help
    )
    p.add_argument("--muscle", type=Path, help=muscle_help)
    p.set_defaults(func=cmd_cycles)

    p = sub.add_parser(
        "simulate",
        help="forward simulation of the planar jumper",
        epilog="example:\n"
        "  histmuscle simulate --muscle-model hill_fd_fe --out out/jump\n"
        "  histmuscle simulate --excitations my_pattern.json --duration 1.0 --out out/mine",
    )
    p.add_argument("--muscle-model", type=lambda s: _plugins(s)[0], default="hill", help=model_help)
    p.add_argument(
        "--excitations", type=Path, help="excitation JSON (default: data/default_excitations.json)"
    )
    p.add_argument(
        "--duration",
        type=_duration,
        default=1.5,
        help=f"simulated time, s (at most {MAX_DURATION_S:g}); the run stops earlier at the "
        "apex of the flight",
    )
    p.add_argument(
        "--engine",
        choices=("auto", "sundials", "pinocchio"),
        default="auto",
        help="sundials: compiled graph + CVODES through scikit-sundae, warm across "
        "discrete history events; pinocchio: pin.aba + scipy BDF (reference); auto: "
        "sundials where the compiled graph applies, else pinocchio",
    )
    p.add_argument("--jit", action="store_true", help=_JIT_HELP)
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "jump",
        help="optimise a countermovement jump (paper Figs. 5-6)",
        epilog="example:\n"
        "  histmuscle jump --quick --out out/opt\n"
        "  histmuscle jump --muscle-model hill_fd_fe --target-run out/opt --out out/opt_fe",
    )
    p.add_argument("--muscle-model", type=lambda s: _plugins(s)[0], default="hill", help=model_help)
    p.add_argument(
        "--optimizer",
        choices=("sa", "cmaes"),
        default="cmaes",
        help="cmaes: CMA-ES; sa: simulated annealing",
    )
    p.add_argument("--budget", type=_positive_int, default=2000, help="number of simulations")
    p.add_argument("--seed", type=_seed, default=0, help="random seed, 0..4294967295")
    p.add_argument(
        "--duration", type=_positive_float, default=1.2, help="simulated time per candidate, s"
    )
    p.add_argument("--track", type=Path, help="experimental kinematics .mot/.sto to track")
    p.add_argument("--track-grf", type=Path, help="experimental GRF .mot (with --track)")
    p.add_argument(
        "--body-mass", type=_positive_float, default=71.2, help="subject mass for --track, kg"
    )
    p.add_argument("--target-run", type=Path, help="a previous run's --out folder to track")
    p.add_argument("--start", type=Path, help="a previous run's --out folder to start from")
    p.add_argument(
        "--workers",
        type=_positive_int,
        help="parallel simulations (default: every core for cmaes, whose result "
        "does not depend on it; 1 for sa, one chain per worker)",
    )
    p.add_argument("--dask-scheduler", help="evaluate on a Dask cluster at this address")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from OUT/checkpoint.json (written after every generation, at most "
        "every 2 s, and on Ctrl-C; refused if written with other arguments)",
    )
    p.add_argument("--jit", action="store_true", help=_JIT_HELP)
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a demo with a budget of {QUICK_BUDGET} simulations (CMA-ES stops at the last "
        "whole generation within it; under a minute)",
    )
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.set_defaults(func=cmd_jump)

    p = sub.add_parser(
        "collocate",
        help="direct collocation of the jump (CasADi + IPOPT)",
        epilog="example:\n"
        "  histmuscle collocate --nodes 50 --warm-start out/jump --out out/colloc\n"
        "  histmuscle collocate --track-grf data/human_cmj_target.csv --target-scale 0.75 "
        "--out out/track",
    )
    p.add_argument(
        "--muscle-model",
        choices=_collocation_models(),
        default="hill",
        help="muscle model (the plugins with smooth equations)",
    )
    p.add_argument(
        "--smoothing-scale",
        type=float,
        help="hill_fd_fe_smooth: its smoothing widths times this factor (default "
        "3: converges where 1 did not; see collocation.run.SMOOTHING_SCALE)",
    )
    p.add_argument(
        "--nodes",
        type=int,
        default=50,
        help="mesh nodes (interval boundaries); a Radau scheme adds its "
        "collocation points between them (radau2: 2 * nodes - 1 points)",
    )
    p.add_argument(
        "--scheme",
        help="collocation scheme: radau2 (default for hill), radau3 (Radau IIA, "
        "every state; solved from a first-order solution on the same nodes), "
        "first_order (trapezoidal q, backward-Euler v and muscles; default "
        "for hill_fd_fe_smooth), or backward_euler / trapezoidal (skeleton; "
        "muscles backward Euler)",
    )
    p.add_argument(
        "--warm-start",
        type=Path,
        help="start from an earlier solution's folder (a `collocate` output at any "
        "node count, or a `simulate`/`jump` output) instead of the default jump",
    )
    p.add_argument(
        "--warm-start-out",
        type=Path,
        help="folder to also write the warm-start forward simulation into",
    )
    p.add_argument(
        "--track",
        type=Path,
        help="a `histmuscle simulate`/`jump` output folder to track instead of maximising the jump",
    )
    p.add_argument(
        "--track-grf",
        type=Path,
        help="a measured countermovement jump to track instead (CSV of time_s and "
        "vertical force fz_N, or an OpenSim GRF .mot): its vertical GRF in "
        "body weights and the COM height it implies, aligned at movement onset",
    )
    p.add_argument(
        "--target-scale",
        type=float,
        help="with --track-grf: scale its deviation from body weight, "
        "F* = 1 + k (F - 1), k in (0, 1]",
    )
    p.add_argument(
        "--max-excitation",
        type=float,
        default=1.0,
        help="upper bound of every excitation (a submaximal jump)",
    )
    p.add_argument(
        "--objective",
        choices=("com_apex_rise", "flight_height"),
        default="flight_height",
        help="what the predictive jump maximises: the COM's rise above standing "
        "at the apex, or the rise after take-off (v^2 / 2g, as a force plate "
        "measures jump height)",
    )
    p.add_argument(
        "--max-iter", type=int, default=3000, help="IPOPT iterations per continuation stage"
    )
    p.add_argument(
        "--hessian",
        choices=("exact", "limited-memory"),
        default="exact",
        help="IPOPT Hessian (limited-memory does not converge on the jump)",
    )
    p.add_argument(
        "--hessian-shift",
        type=float,
        help="constant added to the exact Hessian's diagonal (scaled variables; "
        "default 0.01 for plugins with history states, 0 for hill; saves "
        "IPOPT's failed factorisations where it regularises every iteration)",
    )
    p.add_argument(
        "--jit",
        action="store_true",
        help="compile the NLP's point derivatives to C (about a minute the first "
        "time, kept in ~/.cache/histmuscle/jit; ~4x faster Hessians)",
    )
    p.add_argument(
        "--both-legs",
        action="store_true",
        help="solve for both legs' variables (default: the base and one leg; the "
        "legs share the excitations and start alike, so they move alike)",
    )
    p.add_argument("--verbose", action="store_true", help="print IPOPT's iterations")
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on from OUT/checkpoint.npz (written every 10 IPOPT iterations; "
        "run with the same arguments)",
    )
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.set_defaults(func=cmd_collocate)

    p = sub.add_parser("moment-arms", help="moment arm of each muscle group over its joints")
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument(
        "--osim", type=Path, help="gait2392 .osim model: draw OpenSim 4.6's curves beside ours"
    )
    p.set_defaults(func=cmd_moment_arms)

    from histmuscle.io.osim_model import MUSCLE_CLASSES

    p = sub.add_parser(
        "export-osim",
        help="write the jumper as an OpenSim model (.osim) whose coordinates are the "
        "columns of a run's kinematics.mot",
    )
    p.add_argument("--out", type=Path, required=True, help="model file to write (.osim)")
    p.add_argument(
        "--muscle-class",
        choices=MUSCLE_CLASSES,
        default=MUSCLE_CLASSES[0],
        help="OpenSim muscle class of every MTU (default: %(default)s)",
    )
    p.set_defaults(func=cmd_export_osim, out_is_file=True)

    p = sub.add_parser(
        "animate", help="stick-figure animation of run folders (.gif, .mp4 or .html)"
    )
    p.add_argument(
        "run_dirs",
        nargs="+",
        type=Path,
        metavar="RUN_DIR",
        help="output folder of `histmuscle simulate`, `jump` or `collocate`",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        help="file to write; the format follows the extension: .gif, .mp4 (needs ffmpeg) "
        "or .html (a self-contained page a browser plays)",
    )
    p.add_argument(
        "--labels", default=None, help="comma-separated run names (default: folder names)"
    )
    p.add_argument("--overlay", action="store_true", help="all runs in one panel with a legend")
    p.add_argument(
        "--fps", type=float, default=30.0, help="frames per second of playback (default: 30)"
    )
    p.add_argument(
        "--speed", type=float, default=1.0, help="playback speed, 0.25: 4x slow motion (default: 1)"
    )
    p.set_defaults(func=cmd_animate, out_is_file=True)
    return ap


def main(argv: list[str] | None = None) -> int:
    from histmuscle.io import run_dir

    args = build_parser().parse_args(argv)
    out_dir = None if getattr(args, "out_is_file", False) else getattr(args, "out", None)
    with run_dir.tee_output("stdout", "stderr") as log:
        try:
            _check_outputs(args)
            code = args.func(args)
        except (ValueError, OSError, KeyError, RuntimeError) as exc:
            print(f"histmuscle {args.command}: error: {exc}", file=sys.stderr)
            code = 2
    # what the command printed, beside its results (a failed run leaves the folder as it was)
    if code in (0, 130) and out_dir is not None and Path(out_dir).is_dir():
        command = " ".join(["histmuscle", *(sys.argv[1:] if argv is None else argv)])
        run_dir.write_text(Path(out_dir) / run_dir.RUN_LOG, f"$ {command}\n{log.getvalue()}")
    return code


if __name__ == "__main__":
    sys.exit(main())
