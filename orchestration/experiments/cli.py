"""``latentgust experiments [all | decomposition | pressure | slices | shadow | noise | metrics]
--out DIR``: the paper's experiments (MISSION §5, issue 18) and the all-test-case metrics table.

Each experiment writes figures (PNG), ``numbers.json`` and ``summary.md`` into DIR/<experiment>/
and caches every piece it computed in DIR/<experiment>/cache/ (a rerun recomputes nothing; an
interrupted run resumes at the piece it was in). ``metrics`` writes DIR/metrics.md and
DIR/metrics.json. DIR/experiments.json records each experiment's status, wall time and which
pieces were computed or taken from the cache. An experiment whose prerequisite is missing (the
fixed-α model for ``shadow``, slice support in the master for ``slices``) says what to build;
``all`` runs the others and exits with status 2 if any experiment failed (a skip is not a failure).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from latentgust_contract.card import SHIPPED_MODEL
from latentgust_contract.case import add_flags

ORDER = ("decomposition", "pressure", "noise", "slices", "shadow", "metrics")


def modules() -> dict:
    from . import decomposition, metrics, noise, pressure, shadow, slices

    return {m.NAME: m for m in (decomposition, pressure, noise, slices, shadow, metrics)}


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiments", help="the paper's experiments and the test-split metrics (issue 18)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("which", nargs="?", default="all", choices=("all", *ORDER), help="experiment to run (default all)")
    p.add_argument("--out", type=Path, default=Path("results/experiments"),
                   help="output folder (default results/experiments)")
    p.add_argument("--model", type=Path, default=Path(SHIPPED_MODEL), help="model artifact folder")
    p.add_argument("--fixed-model", type=Path, default=Path("models/latentgust-fixed-alpha-v1"),
                   help="fixed-α model artifact folder (the shadow experiment)")
    p.add_argument("--fmus", type=Path, default=Path("build"), help="folder with the built FMUs (make fmus)")
    p.add_argument("--data", type=Path, default=None, help="dataset of the test cases (default: the card's)")
    p.add_argument("--t-final", type=float, default=None, help="shorten every run (default: the paper's)")
    add_flags(p, "--ensemble", "--field-every")  # the signal table's flags (CosimCase defaults)
    p.add_argument("--start", choices=("steady", "rest"), default="steady", help="solver start (default steady)")
    p.add_argument("--substeps", type=int, default=0, help="solver substeps per cycle (0: from the CFL bound)")
    p.add_argument("--max-cases", type=int, default=None, help="metrics: only the first N test cases")
    p.add_argument("--filter-seed", type=int, default=0, help="metrics: the estimator's seed")
    p.add_argument("--configs", type=int, default=None, help="metrics: only the first N configurations "
                   "(1: pressure, σ² = 1e-4)")
    p.set_defaults(func=cmd_experiments)


def run_experiments(names, settings, out: Path, progress=print) -> dict:
    """Run ``names`` in order; returns {name: {status, wall_s, computed, cached, message}}."""
    from solver_fmu.errors import SolverError
    from solver_fmu.files import write_json_atomic

    from ..errors import CosimError
    from .common import ExperimentError, ExperimentSkipped, Output

    mods = modules()
    status_path = out / "experiments.json"
    status = json.loads(status_path.read_text()) if status_path.is_file() else {}
    for name in names:
        o = Output(out / name)
        t0 = time.perf_counter()
        progress(f"experiment {name}")
        entry = {"status": "done", "message": ""}
        try:
            mods[name].run(settings, o, progress)
        except ExperimentSkipped as err:
            entry = {"status": "skipped", "message": str(err)}
            o.summary(f"# {name}: skipped\n\n{err}\n")
        except (ExperimentError, CosimError, SolverError) as err:
            entry = {"status": "failed", "message": f"{type(err).__name__}: {err}"}
        entry.update(wall_s=round(time.perf_counter() - t0, 2), computed=o.cache.computed, cached=o.cache.hits)
        progress(f"  {name}: {entry['status']} in {entry['wall_s']:.1f} s "
                 f"({len(o.cache.computed)} pieces computed, {len(o.cache.hits)} from the cache)"
                 + (f": {entry['message']}" if entry["message"] else ""))
        status[name] = entry
        write_json_atomic(status_path, status)
    return {n: status[n] for n in names}


def cmd_experiments(args: argparse.Namespace) -> int:
    from ..errors import CosimError
    from ..outputs import check_folder
    from .common import ExperimentError, Settings

    try:
        check_folder(args.out, "--out")  # before any work: a run is never lost to an unwritable folder
        settings = Settings(model=args.model, fmus=args.fmus, data=args.data, fixed_model=args.fixed_model,
                            t_final=args.t_final, ensemble=args.ensemble_size, field_every=args.field_every,
                            start=args.start, substeps=args.substeps, max_cases=args.max_cases,
                            filter_seed=args.filter_seed, n_configs=args.configs)
    except (ExperimentError, CosimError) as err:
        print(f"latentgust experiments: error: {err}", file=sys.stderr)
        return 2
    names = ORDER if args.which == "all" else (args.which,)
    result = run_experiments(names, settings, args.out)
    failed = {n: e["message"] for n, e in result.items() if e["status"] == "failed"}
    for n, msg in failed.items():
        print(f"latentgust experiments: error: {n}: {msg}", file=sys.stderr)
    print(f"outputs → {args.out}/<experiment>/ (figures, numbers.json, summary.md); status → "
          f"{args.out}/experiments.json")
    return 2 if failed else 0
