"""``latentgust replay FILE --model DIR``: estimate a recorded case through the estimator FMU.

FILE is a dataset case (``data/paper/cases/case_0014.nc``) or any result file of ``latentgust
simulate --out``; it is played at the model's Δt by the replay plant (``orchestration.replay``)
in place of the solver FMU, through the same master, sensor model and recording as ``latentgust
cosim``, and writes the same outputs (OUT.mcap, OUT.png, OUT.nc). The file's Δt, sensors and crop
must match the model card (else a ``ReplayMismatchError`` lists every difference, before any
work). The sensor model adds noise of the estimator's variance by default (the recording is a
simulation's truth); pass ``--no-sensor-noise`` for measured data that already carries its noise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from latentgust_contract.card import SHIPPED_MODEL
from latentgust_contract.case import add_flags, flag_values, in_flags

#: the estimator flags of the signal table this command takes
FLAGS = ("--noise-variance", "--ensemble", "--seed", "--field-every")

DEFAULT_MODEL = Path(SHIPPED_MODEL)


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="estimate a recorded case (dataset case or result file) through the "
                       "estimator FMU", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", type=Path, help="dataset case or result file (.nc/.h5)")
    p.add_argument("--model", type=Path, default=DEFAULT_MODEL, help=f"model artifact (default {DEFAULT_MODEL})")
    p.add_argument("--fmus", type=Path, default=Path("build"), help="folder with the built FMUs (make fmus)")
    p.add_argument("--t-final", type=float, default=None, help="replay only up to this time (c/U∞; default: all of it)")
    p.add_argument("--sensor-noise", action=argparse.BooleanOptionalAction, default=True,
                   help="add the sensor model's noise to the recorded Cp (default on)")
    p.add_argument("--dropout", type=float, default=0.0,
                   help="probability that a sensor reading is dropped, in [0, 1) (default 0)")
    add_flags(p, *FLAGS)
    p.add_argument("--out", type=Path, default=None, help="output stem (default results/replay/<file stem>)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from . import outputs
    from .errors import CosimError
    from .figures import decoded_truth, plot_run, report_health, save_summary
    from .master import errors
    from .outputs import output_paths, output_stem
    from .recorder import McapRecorder
    from .replay import ReplaySource, replay

    if not (args.model / "card.json").is_file():
        print(f"latentgust replay: error: no trained model at {args.model} (expected card.json and "
              "weights.safetensors there); pass --model PATH.", file=sys.stderr)
        return 2
    est_fmu = args.fmus / "LatentGustEstimator.fmu"
    if not est_fmu.is_file():
        print(f"latentgust replay: error: FMU {est_fmu} not built: run `make fmus`", file=sys.stderr)
        return 2
    stop, over = None, {}
    try:
        paths = output_paths(output_stem(args.out or Path("results/replay") / Path(args.file).stem,
                                         Path(args.file).stem))
        outputs.check_outputs(paths, [args.file, args.model / "card.json", est_fmu])
        src = ReplaySource.from_file(args.file)
        over = {"sensor_noise": args.sensor_noise, "dropout": args.dropout, **flag_values(args, *FLAGS)}
        if args.t_final is not None:
            over["t_final"] = args.t_final
        with outputs.Interrupted() as stop, outputs.staged(paths) as tmp:  # the set moves in last
            res = replay(src, est_fmu, args.model, recorder=McapRecorder(tmp["mcap"]), **over)
            plot_run(res, tmp["png"], decoded_truth(res, args.model) if len(res.fields_t) else None)
            save_summary(res, tmp["nc"])
    except (CosimError, OSError, KeyboardInterrupt) as err:
        if isinstance(err, KeyboardInterrupt) or (stop is not None and stop.signum is not None):
            print(f"latentgust replay: {stop.message if stop else 'interrupted'} (no output written; an earlier "
                  "set is kept)", file=sys.stderr)
            return stop.code if stop else 130
        print(f"latentgust replay: error: {in_flags(err, over)} (no output written; an earlier set is kept)",
              file=sys.stderr)
        return 2
    png, nc = paths["png"], paths["nc"]
    e, tm = errors(res), res.timings
    print(f"replayed {src.name}: {res.t[-1]:.3f} c/U∞ in {tm['steps']} cycles ({tm['per_step_ms']:.2f} ms/cycle)")
    print(f"C_L RMSE {e['rmse_C_L']:.4f} ({outputs.range_text(e)}), C_D RMSE "
          f"{e['rmse_C_D']:.4f}, α RMSE {e['rmse_alpha_deg']:.2f}°, α̇ RMSE {e['rmse_alpha_dot']:.4f}, "
          f"ε = {e['epsilon']:.3f}; inside ±2σ: C_L {100 * e['coverage_C_L']:.0f} %, "
          f"α {100 * e['coverage_alpha']:.0f} %")
    print(f"recording → {paths['mcap']}\nfigure    → {png}\nsummary   → {nc}")
    return report_health(res, "latentgust replay")
