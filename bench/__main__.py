"""Run every benchmark of the project and print its table (ratios measured in this run).

OPENBLAS_NUM_THREADS=1 python -m bench [--skip jumper,optimizers]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SUITES = ("insitu", "opensim_insitu", "optimizers", "opensim_jumper", "jumper", "collocation")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--skip", default="", help="comma-separated suites to skip: " + ",".join(SUITES)
    )
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    for name in SUITES:
        if name in skip:
            continue
        module = __import__(f"bench.bench_{name}", fromlist=["main"])
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        saved, sys.argv = sys.argv, [f"bench_{name}"]
        try:
            module.main()
        finally:
            sys.argv = saved
        print(f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
