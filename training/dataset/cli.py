"""Command-line layer: ``latentgust dataset …`` (wired by orchestration/cli.py) and
``python -m training.dataset …`` (standalone).

    latentgust dataset --preset paper --out data/paper [--workers N] [--scheduler ADDRESS]
                       [--cases N] [--seed S] [--limit N] [--references] [--no-progress]
                       [--no-retry-failed]
    latentgust dataset --decompose [--out results/decomposition] [--dx 0.02]
    latentgust dataset info PATH
    latentgust dataset validate PATH

Exit status: 0 all runs finished, 1 some runs failed or were not attempted, 2 bad input,
130 interrupted (rerun the same command to resume).
"""

from __future__ import annotations

import argparse
import json
import sys

from .errors import DatasetError
from .presets import PRESETS


def configure_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("action", nargs="?", choices=("generate", "info", "validate"),
                   default="generate", help="generate (default), info PATH, validate PATH")
    p.add_argument("path", nargs="?", help="dataset folder (info, validate)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                   help="paper: 100 LHS pitch-ramp + gust cases, Δx 0.02, 250 snapshots; "
                        "fixed-alpha: α = 20° fixed, 500 snapshots; small: coarse, 4 cases "
                        "(tests)")
    p.add_argument("--out", help="output folder (default data/<preset>, or "
                                 "results/decomposition with --decompose)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: CPU count; 1 = in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask distributed cluster, e.g. tcp://head:8786; "
                        "--out must be on a file system every worker shares")
    p.add_argument("--cases", type=int, default=None, help="override the number of cases")
    p.add_argument("--seed", type=int, default=None, help="override the sampling seed")
    p.add_argument("--limit", type=int, default=None,
                   help="run at most this many unfinished runs now (partial run; resume later)")
    p.add_argument("--references", action="store_true",
                   help="also run the ramp-only reference of every case (doubles the run time; "
                        "the steady α = 0 reference is always made)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-retry-failed", action="store_true",
                   help="keep runs recorded as failed as they are")
    p.add_argument("--decompose", action="store_true",
                   help="response decomposition (MISSION §5.1): gust only, ramp only, combined, "
                        "with its figure")
    p.add_argument("--dx", type=float, default=0.02, help="grid spacing Δx/c for --decompose (chords; default 0.02)")
    p.add_argument("--json", action="store_true", help="info: print JSON")
    return p


def add_subparser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``dataset`` to an existing ``add_subparsers()`` object; the parsed namespace carries
    ``func`` (call ``args.func(args)`` and exit with its return value)."""
    p = subparsers.add_parser("dataset", help="generate, inspect and validate training datasets",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    configure_parser(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Execute a parsed ``dataset`` command; returns the exit status."""
    from .api import format_info, generate, info, validate
    from .decompose import decompose

    try:
        if args.action in ("info", "validate"):
            if not args.path:
                print(f"latentgust dataset {args.action}: a dataset PATH is required",
                      file=sys.stderr)
                return 2
            if args.action == "info":
                s = info(args.path)
                print(json.dumps(s, indent=1) if args.json else format_info(s))
            else:
                ds = validate(args.path)
                print(f"{args.path}: valid ({len(ds.case_ids)} cases, "
                      f"{len(ds.reference_ids)} references)")
            return 0
        progress = not args.no_progress
        if args.decompose:
            rep = decompose(args.out or "results/decomposition", dx=args.dx,
                            workers=args.workers, scheduler=args.scheduler, progress=progress)
            print(rep.generation.summary())
            if rep.figure:
                print(f"figure: {rep.figure}")
            return 0 if rep.generation.ok else 1
        rep = generate(args.preset, args.out or f"data/{args.preset}", workers=args.workers,
                       scheduler=args.scheduler, n_cases=args.cases, seed=args.seed,
                       limit=args.limit, progress=progress,
                       retry_failed=not args.no_retry_failed, references=args.references or None)
        print(rep.summary())
        return 0 if rep.ok else 1
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except DatasetError as err:
        print(f"latentgust dataset: {err}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    parser = configure_parser(argparse.ArgumentParser(
        prog="python -m training.dataset", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter))
    return run(parser.parse_args(argv))
