"""Compare the McGowan et al. (2013) muscle groups built from an .osim model with the jumper table.

Usage::

    python studies/osim_muscle_groups.py PATH/gait2392_thelen2003muscle.osim \
        [--side r] [--jumper data/jumper_muscles.csv]

For each of the 13 excitation groups (``histmuscle.io.osim.MCGOWAN_GROUPS``) prints the
model's muscles with their summed max isometric force (N), mean optimal fibre length (m)
and mean tendon slack length (m), next to the same figures for the project's
``data/jumper_muscles.csv``. The jumper table lumps some gait2392 muscles into one MTU
(gluteus maximus 1-3, adductor magnus 1-3, semimembranosus + semitendinosus, gluteus medius
1-3 split into anterior/posterior) and scales the subject (see its header comments): the
script reads the Fmax and length scale factors from those comments and flags groups whose
ratios differ from them, explaining why.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from histmuscle.io.osim import MCGOWAN_GROUPS, group_muscles, read_osim_muscles
from histmuscle.resources import data_file


@dataclass(frozen=True)
class JumperRow:
    """One MTU of the jumper table (SI units)."""

    name: str
    group: str
    side: str
    fmax_N: float
    l_opt_m: float
    tendon_slack_m: float
    source: str


def read_jumper(path: Path) -> tuple[list[JumperRow], list[str]]:
    """Rows and header comment lines of a ``*_muscles.csv`` table (plain csv, no model)."""
    comments: list[str] = []
    body: list[str] = []
    with open(path, newline="", encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("#"):
                comments.append(line[1:].strip())
            elif line.strip():
                body.append(line)
    rows = [
        JumperRow(
            r["name"],
            r["group"],
            r["side"],
            float(r["fmax_N"]),
            float(r["l_opt_m"]),
            float(r["tendon_slack_m"]),
            r.get("source", ""),
        )
        for r in csv.DictReader(body)
    ]
    return rows, comments


def scale_factors(comments: list[str]) -> tuple[float | None, float | None]:
    """(Fmax factor, length factor) stated in the jumper header comments, if found."""
    text = " ".join(comments)
    fmax = re.search(r"Fmax x ([0-9.]+)", text)
    length = re.search(r"l_opt, tendon slack x ([0-9.]+)", text)
    return (float(fmax.group(1)) if fmax else None, float(length.group(1)) if length else None)


# How studies/build_jumper_data.py handles the points histmuscle.io.osim reports as not fixed.
_JUMPER_HANDLING = {
    "ConditionalPathPoint": "the jumper keeps it always active if it is active in upright "
    "standing (all coordinates 0), else drops it",
    "MovingPathPoint": "the jumper follows its knee-angle splines (data/jumper_moving_points.csv)",
}


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def main(argv: list[str] | None = None) -> int:
    """Print the comparison; returns the process exit code."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("osim", type=Path, help="gait2392_thelen2003muscle.osim (or similar)")
    ap.add_argument("--side", default="r", choices=("r", "l"))
    ap.add_argument(
        "--jumper", type=Path, help="jumper muscle table (default: data/jumper_muscles.csv)"
    )
    args = ap.parse_args(argv)

    table = read_osim_muscles(args.osim)
    groups = group_muscles(table, MCGOWAN_GROUPS, side=args.side, allow_missing=True)
    jumper_path = args.jumper if args.jumper is not None else data_file("jumper_muscles.csv")
    jrows, comments = read_jumper(jumper_path)
    jrows = [r for r in jrows if r.side == args.side]
    f_scale, l_scale = scale_factors(comments)

    print(f"Model: {args.osim} ({table.model_name}, {len(table)} muscles); side {args.side}")
    print(f"Jumper table: {jumper_path} ({len(jrows)} MTUs on this side)")
    print(f"Jumper scale factors from its header: Fmax x {f_scale}, lengths x {l_scale}")
    hdr = (
        f"{'group':6} | {'model muscles':44} {'n':>2} {'sumFmax':>8} {'l_opt':>7} "
        f"{'l_ts':>7} | {'jumper MTUs':32} {'n':>2} {'sumFmax':>8} {'l_opt':>7} {'l_ts':>7}"
        f" | {'F ratio':>7} {'L ratio':>7}"
    )
    print(hdr)
    print("-" * len(hdr))
    notes: list[str] = []
    for group, members in groups.items():
        gm = [m.name.removesuffix(f"_{args.side}") for m in members]
        g_f = sum(m.max_isometric_force for m in members)
        g_l = _mean([m.optimal_fiber_length for m in members])
        g_t = _mean([m.tendon_slack_length for m in members])
        jm = [r for r in jrows if r.group == group]
        j_f = sum(r.fmax_N for r in jm)
        j_l = _mean([r.l_opt_m for r in jm])
        j_t = _mean([r.tendon_slack_m for r in jm])
        f_ratio = j_f / g_f if g_f else float("nan")
        l_ratio = j_l / g_l if g_l else float("nan")
        jnames = [r.name.removesuffix(f"_{args.side}") for r in jm]
        print(
            f"{group:6} | {', '.join(gm):44.44} {len(gm):2d} {g_f:8.1f} {g_l:7.4f} "
            f"{g_t:7.4f} | {', '.join(jnames):32.32} {len(jm):2d} {j_f:8.1f} {j_l:7.4f} "
            f"{j_t:7.4f} | {f_ratio:7.4f} {l_ratio:7.4f}"
        )
        missing = [b for b in MCGOWAN_GROUPS[group] if f"{b}_{args.side}" not in table]
        if missing:
            notes.append(f"{group}: not in the model: {', '.join(missing)}")
        if len(jm) != len(members):
            lumps = "; ".join(f"{r.name} = {r.source.split(';')[0]}" for r in jm if "+" in r.source)
            notes.append(
                f"{group}: {len(members)} model muscles -> {len(jm)} jumper MTUs "
                f"({lumps}); lumped MTUs keep the l_opt / tendon slack of the path "
                "muscle, so mean lengths differ from the model's mean"
            )
        if f_scale is not None and abs(f_ratio - f_scale) > 1e-3 * f_scale:
            notes.append(f"{group}: summed Fmax ratio {f_ratio:.4f} != header factor {f_scale:.6f}")
        if (
            l_scale is not None
            and len(jm) == len(members)
            and abs(l_ratio - l_scale) > 1e-3 * l_scale
        ):
            notes.append(f"{group}: l_opt ratio {l_ratio:.4f} != header factor {l_scale:.6f}")
        for kind, how in _JUMPER_HANDLING.items():
            cut = [f"{u.muscle}:{u.name}" for m in members for u in m.unsupported if u.kind == kind]
            if cut:
                notes.append(
                    f"{group}: {kind} not a fixed point in io.osim ({', '.join(cut)}); {how}"
                )
    grouped = {m.name for v in groups.values() for m in v}
    others = [n for n in table.names if n.endswith(f"_{args.side}") and n not in grouped]
    print()
    print(f"Model muscles of side {args.side} in no group ({len(others)}): {', '.join(others)}")
    print()
    print("Notes:")
    for note in notes or ["none: every group matches the header scale factors"]:
        print(f"  - {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
