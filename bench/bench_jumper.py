"""Benchmark of the whole-body jumper (not a test): wall time per plugin and engine, accuracy.

Run: ``OPENBLAS_NUM_THREADS=1 python bench/bench_jumper.py [--duration 1.0] [--profile]``.
For the default jump on one core, per plugin and engine (``sundials``: the compiled graph and
its sparse Jacobian as callbacks of SUNDIALS CVODES through scikit-sundae, warm across discrete
events; ``pinocchio``: ``pin.aba`` + numpy + scipy BDF; each at its default tolerance;
``+jit``: the graph compiled to C), the fastest of ``--repeat`` runs: integration wall time,
real-time factor, RHS and Jacobian evaluations, steps, discrete events (and null crossings),
solver (re)starts (events that changed the dynamics; the others keep the solver going), the
ratio to ``hill`` on the same engine (of wall time, and of wall time per simulated second,
"rt": with ``--apex`` the plugins stop at their own apex), and the largest centre-of-mass
deviation from a reference run of the same plugin with sundials at ``--ref-rtol`` (default
1e-9, atol 10x smaller), over
the whole ``--duration`` (1 s: push-off, flight and, for the history plugins, the landing),
or to the apex with ``--apex``. Build times (graph, Jacobian) are printed apart: they are paid
once per process and plugin. ``--jitter N``: the default jump over N rounding-level variants
of its excitations (the same jump on other solver paths: one run's step count is a lottery of
rounding), and ``--perturbed N``: N variants that move other bodies
(:func:`perturbed_patterns`), each as medians and percentiles (``--jit-plugins`` on the
compiled engines too). ``--same-motion`` (default on with ``hill_fd_fe``): also
``hill_fd_fe x1e-9``, every history force scaled by 1e-9, which jumps as ``hill`` does (to
~1e-5 m) with ``hill_fd_fe``'s states, events and graph: its ratio to ``hill`` is what the
history machinery costs on the same motion, apart from what history effects do to the motion.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from histmuscle.model.excitations import ExcitationPattern  # noqa: E402
from histmuscle.model.posture import standing_posture  # noqa: E402
from histmuscle.muscles.base import MuscleModel  # noqa: E402
from histmuscle.muscles.registry import get, get_class  # noqa: E402
from histmuscle.simulate.compiled import compiled_jumper  # noqa: E402
from histmuscle.simulate.jumper import DEFAULT_EXCITATIONS, Jumper, simulate  # noqa: E402

_JUMPERS: dict[str, Jumper] = {}
SAME_MOTION = "hill_fd_fe x1e-9"  # the module docstring's --same-motion variant
_SCALED_OPTIONS = (
    "fd_work_coefficient",
    "fd_transient_coefficient",
    "fe_force_ratio",
    "fe_plateau_fraction",
    "fe_ascending_fraction",
)


def jumper(plugin: str) -> Jumper:
    """One Jumper per plugin (its compiled graph is built on first use and kept)."""
    if plugin not in _JUMPERS:
        model: str | MuscleModel = plugin
        if plugin == SAME_MOTION:
            defaults = get_class("hill_fd_fe").option_defaults
            model = get("hill_fd_fe", **{k: 1e-9 * defaults[k] for k in _SCALED_OPTIONS})
        _JUMPERS[plugin] = Jumper(model, ExcitationPattern.from_json(DEFAULT_EXCITATIONS))
    return _JUMPERS[plugin]


def run(
    plugin: str,
    duration: float,
    engine: str,
    rtol: float | None = None,
    atol: float | None = None,
    apex: bool = False,
    jit: bool = False,
):
    """One simulation of the default jump; returns the Trajectory."""
    posture = standing_posture()
    j = jumper(plugin)
    y0, d0 = j.initial_state(posture.q)
    return simulate(
        j,
        y0,
        d0,
        duration,
        output_dt_s=0.002,
        rtol=rtol,
        atol=atol,
        stop_at_apex=apex,
        standing_com_y_m=posture.com_y_m,
        engine=engine,
        jit=jit,
    )


def perturbed_patterns(
    n: int, seed: int, shift_sd_s: float = 0.005, gain_spread: float = 0.03
) -> list[ExcitationPattern]:
    """``n`` variants of the default excitations (seeded): every burst in use shifted by
    N(0, ``shift_sd_s``) at each end and its magnitude scaled by U(1 -+ ``gain_spread``).
    Standing bursts (onset < 0, peak at t = 0) are kept: they hold the posture's equilibrium
    (with their onsets clamped to 0, every body collapsed from standing).
    The defaults make other jumps (``hill`` 0.19-0.22 m; ``hill_fd_fe``'s default jump,
    0.098 m, is near failing, and a few of its variants do not take off: counted), to see
    whether a speed holds beyond the one default jump; with
    ``shift_sd_s=0, gain_spread=1e-12`` the same jump (heights within 1e-5 m) on other solver
    paths: its step count is a lottery of rounding (a 1e-15 change of the knee splines took
    ``hill`` from 1521 to 2183 right-hand sides)."""
    base = ExcitationPattern.from_json(DEFAULT_EXCITATIONS)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = base.params.copy()
        for gi, nb in enumerate(base.n_bursts):
            for k in range(nb):
                on, off, mag = p[gi, k]
                if on < 0.0:  # a standing burst (peak at t = 0): the posture's equilibrium
                    continue
                on = max(on + rng.normal(0.0, shift_sd_s), 0.0) if shift_sd_s else on
                off = max(off + rng.normal(0.0, shift_sd_s), on + 0.02) if shift_sd_s else off
                gain = rng.uniform(1.0 - gain_spread, 1.0 + gain_spread)
                p[gi, k] = (on, off, min(mag * gain, 1.0))
        out.append(ExcitationPattern(base.groups, p, base.n_bursts, base.min_excitation))
    return out


def perturbed_table(
    plugins: list[str],
    n: int,
    seed: int,
    engines: list[str],
    jitter: bool = False,
    jit_plugins: tuple[str, ...] = (),
    duration: float = 1.0,
    apex: bool = False,
) -> None:
    """Each plugin on each engine over :func:`perturbed_patterns` (``jitter``: the default jump
    on rounding-level variants): median wall time, right-hand sides and jump height, and the
    median over the jumps of the per-jump ratio to ``hill`` on the same engine, of wall time
    per simulated second (over ``duration``, or to the apex with ``apex``). The
    plugins of ``jit_plugins`` also run on each engine compiled to C (``+jit``)."""
    posture = standing_posture()
    runs: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
    kw = {"shift_sd_s": 0.0, "gain_spread": 1e-12} if jitter else {}
    for pattern in perturbed_patterns(n, seed, **kw):
        for plugin in plugins:
            j = jumper(plugin)
            j.set_excitation(pattern)
            y0, d0 = j.initial_state(posture.q)
            for engine in engines + [f"{e}+jit" for e in engines if plugin in jit_plugins]:
                try:
                    tr = simulate(
                        j,
                        y0,
                        d0,
                        duration,
                        output_dt_s=0.002,
                        stop_at_apex=apex,
                        engine=engine.removesuffix("+jit"),
                        jit=engine.endswith("+jit"),
                        standing_com_y_m=posture.com_y_m,
                    )
                    height = tr.summary()["jump_height_m"]  # None: no take-off
                    row = (
                        tr.wall_time_s,
                        float(tr.time_s[-1]),
                        tr.n_rhs,
                        np.nan if height is None else height,
                    )
                except RuntimeError as exc:  # a failed variant counts as missing
                    print(f"  {plugin} {engine}: {exc}")
                    row = (np.nan, np.nan, np.nan, np.nan)
                runs.setdefault((plugin, engine), []).append(row)
    for plugin in plugins:
        jumper(plugin).set_excitation(ExcitationPattern.from_json(DEFAULT_EXCITATIONS))
    what = "jittered default jumps (burst magnitudes x 1 +- 1e-12)" if jitter else "perturbed jumps"
    span = "to the apex" if apex else f"{duration} s"
    print(
        f"\n{n} {what} (seed {seed}), {span}, one core: median wall s, RHS and jump "
        "height [10th-90th percentile], and the median over jumps of (wall / simulated s) / "
        "hill's on the same engine [10th-90th percentile]"
    )
    for (plugin, engine), rs in runs.items():
        w, sim, rhs, h = np.asarray(rs).T
        hill = np.asarray(runs.get(("hill", engine), np.full((len(rs), 4), np.nan))).T
        r = (w / sim) / (hill[0] / hill[1])
        lo, med, hi = np.nanpercentile(r, [10, 50, 90])
        wlo, whi = np.nanpercentile(w, [10, 90])
        print(
            f"  {plugin:<18} {engine:<12} {np.nanmedian(w):7.3f} s [{wlo:.3f}-{whi:.3f}]  "
            f"RHS {np.nanmedian(rhs):6.0f}  height "
            f"{np.nanmedian(h):7.4f} m [{np.nanmin(h):.4f}, {np.nanmax(h):.4f}]  "
            f"x hill {med:5.2f} [{lo:.2f}-{hi:.2f}]   failed {int(np.isnan(w).sum())}  "
            f"no take-off {int(np.isnan(h).sum() - np.isnan(w).sum())}"
        )


def per_call_table(
    plugins: list[str], jit_plugins: tuple[str, ...], calls: int = 2000, rounds: int = 5
) -> None:
    """Cost of one compiled call per plugin (sundials engine: the right-hand side, its
    Jacobian and every event row, at the standing state; fastest of ``rounds`` rounds of
    ``calls`` calls, the plugins interleaved), and the ratio to ``hill``: a run's wall time is
    about its call counts times these."""
    posture = standing_posture()
    cases = []
    for plugin in plugins:
        for jit in (False, True) if plugin in jit_plugins else (False,):
            j = jumper(plugin)
            c = compiled_jumper(j.model, j.pattern, jit)
            y0, d0 = j.initial_state(posture.q)
            p = c.parameters(d0, j.pattern)
            roots = c.roots_function(2)
            fns = {
                "RHS": lambda c=c, y=y0, p=p: c.rhs_at(0.1, y, p),
                "Jacobian": lambda c=c, y=y0, p=p: c.jacobian_at(0.1, y, p),
                "event rows": lambda r=roots, y=y0, p=p: r(0.1, y, p),
            }
            cases.append((plugin + (" +jit" if jit else ""), roots(0.1, y0, p).size, fns))
    best: dict[tuple[str, str], float] = {}
    for _ in range(rounds):
        for name, _, fns in cases:
            for what, f in fns.items():
                n = calls // 10 if what == "Jacobian" else calls
                t0 = time.perf_counter()
                for _ in range(n):
                    f()
                us = (time.perf_counter() - t0) / n * 1e6
                best[(name, what)] = min(best.get((name, what), np.inf), us)
    print("\nper compiled call, us (fastest of rounds; ratio to hill on the same graph)")
    print(f"{'plugin':<22} {'rows':>5} " + " ".join(f"{w:>16}" for w in cases[0][2]))
    for name, n_rows, fns in cases:
        ref = "hill +jit" if name.endswith("+jit") else "hill"
        cells = []
        for what in fns:
            us = best[(name, what)]
            h = best.get((ref, what))
            cells.append(f"{us:8.1f} ({us / h:4.2f}x)" if h else f"{us:8.1f}        ")
        print(f"{name:<22} {n_rows:5d} " + " ".join(f"{c:>16}" for c in cells))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--plugins", default="hill,hill_fd,hill_fd_fe,hill_fd_fe_smooth")
    ap.add_argument("--engines", default="sundials,pinocchio")
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs per plugin and engine; the table shows the fastest",
    )
    ap.add_argument("--ref-rtol", type=float, default=1e-9)
    ap.add_argument(
        "--apex", action="store_true", help="stop at the apex (default: the whole --duration)"
    )
    ap.add_argument(
        "--jit-plugins",
        default="hill,hill_fd_fe",
        help="plugins also run with the graph compiled to C (sundials+jit; ~70-90 s "
        "compile each the first time, then from the disk cache; not timed); empty to skip",
    )
    ap.add_argument(
        "--perturbed",
        type=int,
        default=12,
        help="also run this many perturbed default jumps (seeded) per plugin on "
        "the compiled engines: median wall time and ratio to hill; 0 to skip",
    )
    ap.add_argument(
        "--jitter",
        type=int,
        default=12,
        help="also run this many rounding-level variants of the default jump "
        "(burst magnitudes x 1 +- 1e-12, seeded): the same jump on other "
        "solver paths; 0 to skip",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the perturbed jumps")
    ap.add_argument(
        "--same-motion",
        action=argparse.BooleanOptionalAction,
        default=True,
        help=f"also run {SAME_MOTION!r} (history forces x 1e-9: hill's jump with "
        "hill_fd_fe's states, events and graph; with hill_fd_fe)",
    )
    args = ap.parse_args()
    plugins = args.plugins.split(",")
    jit_plugins = tuple(args.jit_plugins.split(","))
    if args.same_motion and "hill_fd_fe" in plugins:
        plugins.append(SAME_MOTION)
        if "hill_fd_fe" in jit_plugins:
            jit_plugins += (SAME_MOTION,)
    standing_posture()  # solve (and cache) the posture outside the timings
    rows, builds = [], []
    for plugin in plugins:
        t0 = time.perf_counter()
        c = compiled_jumper(jumper(plugin).model, jumper(plugin).pattern)
        c.jacobian_function()
        builds.append((plugin, c.build_time_s, time.perf_counter() - t0))
        ref = run(plugin, args.duration, "sundials", args.ref_rtol, 0.1 * args.ref_rtol, args.apex)
        engines = args.engines.split(",")
        if plugin in jit_plugins:
            engines += [f"{e}+jit" for e in engines if e != "pinocchio"]
        for engine in engines:
            base, jit = engine.removesuffix("+jit"), engine.endswith("+jit")
            if jit:  # compile outside the timing
                t1 = time.perf_counter()
                c = compiled_jumper(jumper(plugin).model, jumper(plugin).pattern, jit=True)
                c.jacobian_function()
                builds.append((f"{plugin} (jit)", 0.0, time.perf_counter() - t1))
            trs = [
                run(plugin, args.duration, base, apex=args.apex, jit=jit)
                for _ in range(args.repeat)
            ]
            tr = min(trs, key=lambda r: r.wall_time_s)
            n = min(len(tr.time_s), len(ref.time_s)) - 1  # common output times
            dev = float(np.max(np.linalg.norm(tr.com_m[:n] - ref.com_m[:n], axis=1)))
            rows.append(
                (
                    plugin,
                    engine,
                    float(tr.time_s[-1]),
                    tr.wall_time_s,
                    tr.n_rhs,
                    tr.n_jac,
                    tr.n_steps,
                    tr.n_discrete_events,
                    tr.n_null_events,
                    dev,
                    ref.wall_time_s,
                    tr.n_restarts,
                )
            )
            print(f"  {plugin} {engine}: {tr.wall_time_s:.3f} s", file=sys.stderr, flush=True)
    span = " (to the apex)" if args.apex else ""
    print(
        f"\ndefault jump, up to {args.duration} s{span}, one core; "
        f"reference: sundials rtol {args.ref_rtol}"
    )
    print(
        f"{'plugin':<18} {'engine':<10} {'sim s':>6} {'wall s':>7} {'x real':>7} "
        f"{'/hill':>6} {'/hill rt':>8} {'RHS':>6} {'Jac':>5} {'steps':>6} {'events':>6} "
        f"{'null':>5} {'restarts':>8} {'COM dev mm':>10} {'ref wall s':>10}"
    )
    hill = {r[1]: r for r in rows if r[0] == "hill"}
    for r in rows:
        h = hill.get(r[1])
        ratio = r[3] / h[3] if h else float("nan")
        ratio_rt = (r[3] / r[2]) / (h[3] / h[2]) if h else float("nan")
        print(
            f"{r[0]:<18} {r[1]:<10} {r[2]:6.3f} {r[3]:7.3f} {r[2] / r[3]:7.2f} {ratio:6.2f} "
            f"{ratio_rt:8.2f} "
            f"{r[4]:6d} {r[5]:5d} {r[6]:6d} {r[7]:6d} {r[8]:5d} {r[11]:8d} {r[9] * 1e3:10.3f} "
            f"{r[10]:10.2f}"
        )
    if "sundials" in hill and "pinocchio" in hill:
        print(
            f"hill: sundials is {hill['pinocchio'][3] / hill['sundials'][3]:.1f}x faster than "
            "pinocchio"
        )
    for jit in ("", "+jit"):  # each plugin on its fastest engine against hill on its fastest
        best = {}
        for r in rows:
            if r[1].endswith("+jit") == bool(jit) and (r[0] not in best or r[3] < best[r[0]][3]):
                best[r[0]] = r
        if "hill" in best and len(best) > 1:
            print(
                f"fastest engine{' (compiled to C)' if jit else ''} per plugin: "
                + ", ".join(
                    f"{k} {r[1]} {r[3]:.3f} s ({r[3] / best['hill'][3]:.2f}x hill)"
                    for k, r in best.items()
                )
            )
    print("\nbuild (once per process and plugin): graph s, graph + Jacobian s")
    for b in builds:
        print(f"  {b[0]:<18} {b[1]:6.2f} {b[2]:6.2f}")
    per_call_table(plugins, jit_plugins)
    compiled = [e for e in args.engines.split(",") if e != "pinocchio"]
    if args.jitter:
        perturbed_table(
            plugins,
            args.jitter,
            args.seed,
            compiled,
            jitter=True,
            jit_plugins=jit_plugins,
            duration=args.duration,
            apex=args.apex,
        )
    if args.perturbed:
        perturbed_table(
            plugins,
            args.perturbed,
            args.seed,
            compiled,
            jit_plugins=jit_plugins,
            duration=args.duration,
            apex=args.apex,
        )
    if args.profile:
        for plugin in ("hill", "hill_fd_fe"):
            for jit in (False, True) if plugin in jit_plugins else (False,):
                run(plugin, args.duration, "sundials", apex=args.apex, jit=jit)  # builds outside
                pr = cProfile.Profile()
                t0 = time.perf_counter()
                pr.enable()
                run(plugin, args.duration, "sundials", apex=args.apex, jit=jit)
                pr.disable()
                print(
                    f"\n--- cProfile {plugin} sundials{'+jit' if jit else ''} "
                    f"({time.perf_counter() - t0:.2f} s)"
                )
                pstats.Stats(pr).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
