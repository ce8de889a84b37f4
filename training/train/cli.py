"""``latentgust train`` (registered by :mod:`orchestration.cli`).

    latentgust train --data DIR --config cpu|paper|tiny|fixed-alpha|FILE --out DIR
                     [--stage autoencoder|forecast|noise|all] [--resume | --fresh]
    latentgust train report MODEL [--figure PNG] [--split test|validation]

Running the same command again resumes from the last checkpoint (``--resume`` says so
explicitly and fails when there is none); ``--fresh`` discards the checkpoints.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the autoencoder, forecast and Q (issue 13)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", nargs="?", choices=["report"], help="'report MODEL': show metrics")
    p.add_argument("model", nargs="?", type=Path, help="model folder (report)")
    p.add_argument("--data", type=Path, help="dataset folder (training.dataset)")
    p.add_argument("--config", default="cpu", help="cpu (default) | paper | tiny | fixed-alpha | JSON file")
    p.add_argument("--out", type=Path, help="model folder to write")
    p.add_argument("--stage", default="all", choices=["autoencoder", "forecast", "noise", "all"],
                   help="train up to this stage (default all)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="require a checkpoint to resume from")
    g.add_argument("--fresh", action="store_true", help="discard checkpoints and start over")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="train on the finished cases of an unfinished dataset")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--note", default="", help="free text kept in the card's `note` (e.g. why the data was "
                   "regenerated and which model this one replaces)")
    p.add_argument("--figure", type=Path, help="report figure path (default MODEL/report_SPLIT.png)")
    p.add_argument("--split", default="test", choices=["test", "validation"], help="report: cases to evaluate")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from estimator_fmu.errors import EstimatorError
    from training.dataset.errors import DatasetError

    from .errors import TrainError

    try:
        if args.action == "report":
            if args.model is None:
                print("latentgust train report: give the model folder", file=sys.stderr)
                return 2
            from .report import report
            print(report(args.model, args.figure, args.split))
            return 0
        if args.data is None or args.out is None:
            print("latentgust train: --data and --out are required", file=sys.stderr)
            return 2
        from .pipeline import train, work_dir
        if args.resume and not any(work_dir(args.out).glob("*.pt")):
            print(f"latentgust train: --resume: no checkpoint in {work_dir(args.out)}", file=sys.stderr)
            return 2
        out = train(args.data, args.config, args.out, stage=args.stage, fresh=args.fresh,
                    progress=not args.quiet, allow_incomplete=args.allow_incomplete, note=args.note)
        print(f"model → {out}")
        return 0
    except (TrainError, EstimatorError, DatasetError) as err:
        print(f"latentgust train: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 2
