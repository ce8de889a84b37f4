"""``latentgust cosim``: build nothing, load the two FMUs, co-simulate one case, record.

Defaults: the paper's Fig. 5 case (K = 1.125, D_y = 0.58, σ = 0.08, y₀ = 0.07, t₀ = 0.5),
pressure-only, noise variance 1e−4 (normalised Cp units), the shipped model."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from latentgust_contract.card import SHIPPED_MODEL
from latentgust_contract.case import add_flags, flag_values, in_flags

DEFAULT_MODEL = Path(SHIPPED_MODEL)


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cosim", help="co-simulate solver FMU + estimator FMU (default: paper Fig. 5 case)",
                       description=__doc__)
    p.add_argument("--model", type=Path, default=DEFAULT_MODEL, help=f"model artifact (default {DEFAULT_MODEL})")
    p.add_argument("--fmus", type=Path, default=Path("build"), help="folder with the built FMUs (make fmus)")
    p.add_argument("--K", type=float, default=1.125, help="pitch rate K = α̇₀c/(2U∞) (dimensionless; default 1.125)")
    p.add_argument("--Dy", type=float, default=0.58, help="gust transverse body-force amplitude (U∞²/c; default 0.58)")
    p.add_argument("--sigma", type=float, default=0.08, help="gust width σ (chords; default 0.08)")
    p.add_argument("--y0", type=float, default=0.07, help="gust centre y₀ (chords; default 0.07)")
    p.add_argument("--t0", type=float, default=0.5, help="gust peak time t₀ (c/U∞; default 0.5)")
    p.add_argument("--t-final", type=float, default=6.0, help="duration (c/U∞; default 6: the paper's 250 snapshots)")
    p.add_argument("--dropout", type=float, default=0.0,
                   help="probability that a sensor reading is dropped, in [0, 1) (default 0)")
    p.add_argument("--order", choices=["gauss-seidel", "jacobi", "jacobi-chain"], default="gauss-seidel",
                   help="coupling order: gauss-seidel (the estimator sees this step's reading, the default), "
                        "jacobi, or jacobi-chain (solver → sensor FMU → estimator as a chain; pressure only)")
    p.add_argument("--slices", choices=["none", "1", "3"], default="none",
                   help="vorticity slices assimilated besides the pressure: none, 1 (x = -0.3) or 3 "
                        "(x = -0.3, 0.5, 1.1); default none")
    p.add_argument("--estimator", choices=["auto", "native", "python"], default="auto",
                   help="estimator FMU: native (LatentGustEstimatorC: C, pressure only, the model compiled in; "
                        "docs/native-estimator.md), python (LatentGustEstimator: also slices, PIV, the field's std) "
                        "or auto (the default: native when it is built in --fmus and the case is pressure only)")
    add_flags(p)  # the estimator's: --ensemble, --seed, --noise-variance, --model-error, … (the signal table)
    p.add_argument("--out", type=Path, default=Path("results/run"),
                   help="output stem: STEM.mcap, STEM.png, STEM.nc (a folder: DIR/run.*); never replaces an input "
                        "or a file cosim did not write")
    p.set_defaults(func=cmd_cosim)


#: the estimator FMUs by the name ``--estimator`` gives them
ESTIMATOR_IDS = {"native": "LatentGustEstimatorC", "python": "LatentGustEstimator"}


def pick_estimator(choice: str, case, fmus: Path) -> str:
    """``--estimator``'s unit: 'auto' is the native one when ``fmus`` holds it and ``case`` is pressure only
    (no slices, no PIV, no std field: what the C unit does), else the Python one."""
    if choice != "auto":
        return choice
    pressure_only = case.slices in (0, ()) and case.piv == "none" and not case.field_std
    return "native" if pressure_only and (Path(fmus) / f"{ESTIMATOR_IDS['native']}.fmu").is_file() else "python"


def cmd_cosim(args: argparse.Namespace) -> int:
    from latentgust_contract.card import CardSummary

    from . import outputs
    from .errors import CosimError
    from .figures import decoded_truth, mean_field_decoder, plot_run, report_health, save_summary
    from .master import CosimCase, errors, run
    from .outputs import output_paths, output_stem
    from .recorder import McapRecorder

    if not (args.model / "card.json").is_file():
        print(f"latentgust cosim: error: no trained model at {args.model} (expected card.json and "
              "weights.safetensors there). Train it first (make data; make train: the CPU model goes to "
              f"{SHIPPED_MODEL}/), or pass --model PATH. No stand-in model is used.", file=sys.stderr)
        return 2
    set_by_flags = dict(K=args.K, Dy=args.Dy, sigma=args.sigma, y0=args.y0, t0=args.t0, t_final=args.t_final,
                        dropout=args.dropout, order=args.order, slices=args.slices, **flag_values(args))
    try:
        case = CosimCase(**set_by_flags)
    except CosimError as err:
        print(f"latentgust cosim: error: {in_flags(err, set_by_flags)}", file=sys.stderr)
        return 2
    estimator = pick_estimator(args.estimator, case, args.fmus)
    est_id = ESTIMATOR_IDS[estimator]
    fmus = {n: args.fmus / f"{n}.fmu" for n in ("LatentGustSolver", est_id)}
    missing = [str(p) for p in fmus.values() if not p.is_file()]
    if missing:
        print(f"latentgust cosim: error: FMU(s) {', '.join(missing)} not built: run `make fmus`", file=sys.stderr)
        return 2
    try:
        card = CardSummary.from_card(json.loads((args.model / "card.json").read_text()))
        if round(case.t_final / card.dt) < 1:
            raise CosimError(f"t_final = {case.t_final!r}: shorter than one step of the model (dt = {card.dt:g})")
        paths = output_paths(output_stem(args.out, "run"))
        outputs.check_outputs(paths, [args.model / "card.json", *fmus.values()])
    except CosimError as err:
        print(f"latentgust cosim: error: {in_flags(err, set_by_flags)}", file=sys.stderr)
        return 2

    def progress(k, n):
        if k % 25 == 0 or k == n:
            print(f"\r  step {k}/{n}", end="" if k < n else "\n", flush=True)

    try:
        with outputs.Interrupted() as stop, outputs.staged(paths) as tmp:  # the set moves in last
            rec = McapRecorder(tmp["mcap"])
            res = run(fmus["LatentGustSolver"], fmus[est_id], case, model_path=args.model,
                      recorder=rec, progress=progress, decode=mean_field_decoder(args.model))
            plot_run(res, tmp["png"], decoded_truth(res, args.model) if len(res.fields_t) else None)
            save_summary(res, tmp["nc"])
    except (CosimError, OSError, KeyboardInterrupt) as err:
        if stop.signum is not None or isinstance(err, KeyboardInterrupt):  # an FMU may report it as fmi2Error
            print(f"latentgust cosim: {stop.message} (no output written; an earlier set is kept)", file=sys.stderr)
            return stop.code
        print(f"latentgust cosim: error: {err} (no output written; an earlier set is kept)", file=sys.stderr)
        return 2
    png, nc = paths["png"], paths["nc"]
    e = errors(res)
    tm = res.timings
    obs = "pressure" + (f" + {len(res.slice_x)} slice(s) at x = {list(res.slice_x)}" if res.slice_x else " only")
    print(f"co-simulated {res.t[-1]:.3f} c/U∞ ({obs}, estimator {est_id}) in {tm['steps']} steps "
          f"({tm['per_step_ms']:.0f} ms/step; "
          f"set-up {tm['estimator_init_s'] + tm['solver_init_s']:.1f} s)")
    rel = outputs.range_text(e) + ("; goal ≤ 5 %" if math.isfinite(e["rmse_C_L_rel_range"]) else "")
    print(f"C_L RMSE {e['rmse_C_L']:.4f} ({rel}), "
          f"C_D RMSE {e['rmse_C_D']:.4f}, α RMSE {e['rmse_alpha_deg']:.2f}° (goal ≤ 2°), "
          f"α̇ RMSE {e['rmse_alpha_dot']:.4f}, ε = {e['epsilon']:.3f} (goal ≤ 0.2)")
    print(f"truth inside mean ± 2σ: C_L {100 * e['coverage_C_L']:.0f} %, α {100 * e['coverage_alpha']:.0f} % "
          "(goal 90–99 %)")
    print(f"recording → {paths['mcap']}\nfigure    → {png}\nsummary   → {nc}")
    return report_health(res, "latentgust cosim")
