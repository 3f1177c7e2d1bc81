"""Run every benchmark of the project and print its table (ratios measured in this run).

OPENBLAS_NUM_THREADS=1 python -m bench [--skip jumper,optimizers] [--write]

``--write`` also puts each suite's output into ``bench/README.md`` (its section replaced, the
sections of suites not run kept), with the machine and the date it was measured on.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import time
from datetime import date
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from histmuscle.io import run_dir  # noqa: E402

SUITES = (
    "insitu",
    "opensim_insitu",
    "optimizers",
    "opensim_jumper",
    "jumper",
    "collocation",
    "baseline",
)
README = Path(__file__).with_name("README.md")
_SECTION = re.compile(r"<!-- bench:(\w+) -->\n.*?<!-- /bench:\1 -->\n", re.S)


def machine() -> str:
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )


def section(name: str, output: str, wall_s: float) -> str:
    return (
        f"<!-- bench:{name} -->\n### `bench_{name}.py`\n\n"
        f"Measured {date.today().isoformat()} on {machine()} ({wall_s:.0f} s):\n\n"
        f"```text\n{output.strip()}\n```\n<!-- /bench:{name} -->\n"
    )


def write_readme(outputs: dict[str, str]) -> None:
    """Replace the sections of ``outputs`` in README.md (appended if new), atomically."""
    text = README.read_text(encoding="utf-8")
    present = {m.group(1) for m in _SECTION.finditer(text)}
    text = _SECTION.sub(lambda m: outputs.get(m.group(1), m.group(0)), text)
    for name in SUITES:
        if name in outputs and name not in present:
            text = text.rstrip("\n") + "\n\n" + outputs[name]
    run_dir.write_text(README, text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--skip", default="", help="comma-separated suites to skip: " + ",".join(SUITES)
    )
    ap.add_argument("--write", action="store_true", help="put the outputs into bench/README.md")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    unknown = skip - set(SUITES)
    if unknown:
        ap.error(f"--skip: unknown suite(s) {sorted(unknown)}; suites are {', '.join(SUITES)}")
    outputs: dict[str, str] = {}
    for name in SUITES:
        if name in skip:
            continue
        module = __import__(f"bench.bench_{name}", fromlist=["main"])
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        saved, sys.argv = sys.argv, [f"bench_{name}"]
        try:
            with run_dir.tee_output("stdout") as printed:
                module.main()
        finally:
            sys.argv = saved
        wall = time.perf_counter() - t0
        print(f"({wall:.0f} s)", flush=True)
        outputs[name] = section(name, printed.getvalue(), wall)
        if args.write:  # after each suite: a later failure keeps the earlier ones
            write_readme({name: outputs[name]})


if __name__ == "__main__":
    main()
