"""`make bench`: run every benchmark module and write one JSON report.

Each module `bench/<name>.py` exposes ``run() -> dict``; results are collected under the
module's name. Benchmarks time ratios against a baseline run in the same process (the machines
are shared and noisy), so every module reports its baseline next to its own figure.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

MODULES = ("solver", "estimator", "dataset", "cosim", "observation_cost")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("results/bench.json"))
    parser.add_argument("--only", nargs="*", choices=MODULES, default=list(MODULES))
    args = parser.parse_args(argv)
    report: dict = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    for name in args.only:
        try:
            module = importlib.import_module(f"bench.{name}")
        except ModuleNotFoundError as err:
            report[name] = {"skipped": f"module not available: {err}"}
            continue
        print(f"[bench] {name} ...", flush=True)
        report[name] = module.run()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
