"""``python -m orchestration.precursor [--model M]``: (re)write the steady precursor states that
``solver_fmu`` ships (``solver_fmu/resources/precursor/``, see :mod:`solver_fmu.shipped`) for
the model's default co-simulation case, the one ``make run`` co-simulates.

The solver config is the one the solver FMU builds from the master's parameters for that case
(:func:`case_config`), so the shipped files carry exactly the digests the run looks up. They are
computed in a fresh cache folder (never copied from a cache that may predate a solver change).
Rerun it after a change of the solver's physics or of its config fields; ``tests/solver/
test_shipped_precursor.py`` fails until then (and ``make run`` falls back to computing them).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from .cosim_cli import DEFAULT_MODEL
from .master import CosimCase, solver_parameters


def case_config(model: Path = DEFAULT_MODEL, case: CosimCase | None = None):
    """The :class:`SolverConfig` the solver FMU builds for ``case`` (default: the master's
    default, the paper's Fig. 5 case) with the grid of the model card at ``model``."""
    from latentgust_contract.card import CardSummary
    from solver_fmu.fmu.latentgust_solver import LatentGustSolver

    card = CardSummary.from_card(json.loads((Path(model) / "card.json").read_text()))
    params = solver_parameters(case or CosimCase(), card, card.dt, "")
    slave = LatentGustSolver(instance_name="precursor")
    variables = {v.name: v for v in slave.vars.values()}
    unknown = sorted(set(params) - set(variables))
    if unknown:
        raise KeyError(f"solver parameters {unknown} are not variables of the solver FMU")
    for name, value in params.items():
        variables[name].setter(value)
    return slave.config()


def write(model: Path = DEFAULT_MODEL, folder: Path | None = None, progress: bool = True) -> list[Path]:
    """Compute the case's two precursor states in a fresh cache and ship them into ``folder``."""
    import solver_fmu.shipped as shipped
    from solver_fmu.run import steady_state
    from solver_fmu.solver import Solver

    cfg = case_config(model)
    with tempfile.TemporaryDirectory(prefix="precursor-") as tmp:
        cache = Path(tmp)
        saved, shipped.SHIPPED = shipped.SHIPPED, cache / "none"  # compute, never reuse old ones
        try:  # what solver_fmu.run.start_state does, into the fresh cache
            solver = Solver(cfg)
            solver.set_state(*steady_state(cfg, progress=progress, cache=cache, wake=True))
            steady_state(cfg, progress=progress, cache=cache, dt=solver.first_time_step(), wake=True)
        finally:
            shipped.SHIPPED = saved
        return [shipped.ship(p, folder) for p in sorted(cache.glob("steady_*.npz"))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m orchestration.precursor", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, default=DEFAULT_MODEL,
                   help=f"model artifact whose grid the case uses (default {DEFAULT_MODEL})")
    p.add_argument("--out", type=Path, default=None,
                   help="folder to write to (default: solver_fmu/resources/precursor/)")
    args = p.parse_args(argv)
    if not (args.model / "card.json").is_file():
        print(f"python -m orchestration.precursor: error: no model card at {args.model}/card.json", file=sys.stderr)
        return 2
    for path in write(args.model, args.out):
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
