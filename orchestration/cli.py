"""`latentgust` command line. Angles on the command line are in degrees; everything else in
chord/free-stream units. Subcommands: ``simulate`` (one flow case); later stages add theirs."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

PLOT_SUFFIXES = (".png", ".pdf", ".svg")


GUST_HELP = {"Dx": "streamwise body-force amplitude D_x (U∞²/c; default 2)",
             "Dy": "transverse body-force amplitude D_y (U∞²/c; default 0)",
             "sigma": "spatial width σ_x = σ_y (chords)", "sigma-x": "streamwise width σ_x (chords; default 0.1)",
             "sigma-y": "transverse width σ_y (chords; default 0.1)",
             "sigma-t": "duration σ_t (convective times; default 0.1)",
             "x0": "centre x₀ (chords; default -0.8)", "y0": "centre y₀ (chords; default 0)",
             "t0": "peak time t₀ (convective times; default 1)"}


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    from solver_fmu.cases import CASES

    p = sub.add_parser("simulate", help="run one flow case (solver_fmu)",
                       description="Run one flow case and write its data file and figure.")
    p.add_argument("--case", choices=["default", *CASES], default="default",
                   help="start from a named case (options below override its values): 'default' (config "
                        "defaults, no gust); " + "; ".join(f"'{c.name}' ({c.description})" for c in CASES.values()))
    g = p.add_argument_group("flow and grid")
    g.add_argument("--re", type=float, help="Reynolds number U∞c/ν (default 100)")
    g.add_argument("--dx", type=float, help="grid spacing Δx/c (default 0.02)")
    g.add_argument("--domain", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                   help="vorticity domain (chords; default -2 4 -2 2)")
    g.add_argument("--wake", choices=["drop", "buffer"],
                   help="vorticity reaching the domain edge: 'buffer' (kept as coarse vortex blobs that go on "
                        "acting on the flow, the default: docs/journal/2026-12-15-wake.md) or 'drop' "
                        "(the paper's rule)")
    g.add_argument("--crop", type=float, nargs=4, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                   help="recorded vorticity window (chords; default -1.5 3.3 -1.2 1.2); must lie inside the domain")
    g.add_argument("--t-final", type=float, help="duration in convective times (default 6)")
    g.add_argument("--dt", type=float, help="fixed solver step; must divide --store-interval "
                                           "(default: adaptive, Δt = interval/k)")
    g.add_argument("--cfl", type=float, help="Δt = cfl·Δx/U_ref with U_ref bounding the peak speed, gust included "
                                           "(default 1; at most 1.2, the stability limit √3/√2)")
    g.add_argument("--store-every", type=int,
                   help="store every N solver steps of a constant Δt (instead of --store-interval)")
    g.add_argument("--store-interval", type=float,
                   help="store exactly every Δt_store (default 0.024: the paper's cadence, the forecast's step)")
    g.add_argument("--max-snapshots", type=int, help="most snapshots stored (a count; default: no limit)")
    g.add_argument("--start", choices=["steady", "rest"],
                   help="initial flow: 'steady' (the precursor's state at α₀, the default) or 'rest'")
    g.add_argument("--precursor-time", type=float, help="duration of the steady precursor (convective times c/U∞)")
    b = p.add_argument_group("body")
    b.add_argument("--body", choices=["naca0012", "circle", "ellipse", "flat_plate"],
                   help="body shape (default naca0012)")
    b.add_argument("--body-size", type=float, help="chord or diameter (chords; default 1)")
    b.add_argument("--body-center", type=float, nargs=2, metavar=("X", "Y"), help="body centre (chords)")
    b.add_argument("--body-thickness", type=float, help="ellipse axis ratio (dimensionless)")
    b.add_argument("--body-spacing", type=float, help="surface-point spacing in Δx (default 1.4)")
    b.add_argument("--delta", choices=["smooth3", "roma3", "peskin4"],
                   help="regularized delta function (default smooth3)")
    m = p.add_argument_group("motion (angles in degrees)")
    m.add_argument("--motion", choices=["ramp", "fixed", "table"],
                   help="pitch motion: 'ramp' (Eldredge smoothed ramp, the default), 'fixed' (α = α₀) or 'table'")
    m.add_argument("--alpha0", type=float, help="initial angle of attack α₀ (degrees; default 0)")
    m.add_argument("--delta-alpha", type=float, help="ramp amplitude Δα (degrees; default 30)")
    m.add_argument("--t-ramp", type=float, help="ramp start time t_r (convective times; default 1)")
    m.add_argument("--K", type=float, help="pitch rate K = α̇₀c/(2U∞) (dimensionless; default 0.125)")
    m.add_argument("--a-s", type=float, help="ramp smoothing a_s (1/convective time; default 11)")
    m.add_argument("--pivot", type=float, nargs=2, metavar=("X", "Y"),
                   help="pitch axis in body coordinates (chords; default 0.25 0)")
    m.add_argument("--alpha-table", type=Path, help="CSV with columns t, alpha_deg (motion=table)")
    q = p.add_argument_group("gust (Gaussian body force)")
    q.add_argument("--gust", action=argparse.BooleanOptionalAction, default=None,
                   help="add (--gust) or remove (--no-gust) the gust; any gust option below implies --gust")
    for name, text in GUST_HELP.items():
        q.add_argument(f"--{name}", type=float, dest=f"g_{name.replace('-', '_')}", help=text)
    o = p.add_argument_group("output")
    o.add_argument("--out", type=Path, help="data file (.h5 or .nc: the same NetCDF4/HDF5 format)")
    o.add_argument("--plot", type=Path, help="figure (.png, .pdf or .svg)")
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_simulate)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def build_config(args: argparse.Namespace):
    import dataclasses

    import numpy as np

    from solver_fmu.cases import CASES
    from solver_fmu.config import BodyConfig, GustConfig, SolverConfig, parse_wake
    from solver_fmu.errors import ConfigError

    def pick(**kw):
        return {k: v for k, v in kw.items() if v is not None}

    cfg = CASES[args.case]() if args.case in CASES else SolverConfig()
    gust = cfg.gust
    deg = math.radians
    body = dataclasses.replace(cfg.body or BodyConfig(), **pick(
        kind=args.body, size=args.body_size, center=tuple(args.body_center) if args.body_center else None,
        thickness=args.body_thickness, spacing_factor=args.body_spacing, delta=args.delta))
    motion_kw = pick(kind=args.motion, alpha0=None if args.alpha0 is None else deg(args.alpha0),
                     delta_alpha=None if args.delta_alpha is None else deg(args.delta_alpha),
                     t_ramp=args.t_ramp, K=args.K, a_s=args.a_s,
                     pivot=tuple(args.pivot) if args.pivot else None)
    if args.alpha_table is not None:
        expected = "a CSV file with two columns t, alpha_deg"
        if not args.alpha_table.is_file():
            raise ConfigError("--alpha-table", str(args.alpha_table), f"an existing file ({expected})")
        try:  # a first line of column names (t,alpha_deg, as the help says) is a header
            with open(args.alpha_table, encoding="utf-8") as f:
                first = f.readline().replace(",", " ").split()
            header = bool(first) and not all(_is_number(v) for v in first)
            table = np.loadtxt(args.alpha_table, delimiter=",", ndmin=2, comments="#", skiprows=int(header))
        except (OSError, ValueError, UnicodeDecodeError) as err:
            raise ConfigError("--alpha-table", str(args.alpha_table), f"{expected} ({err})") from None
        if table.shape[1] != 2:
            raise ConfigError("--alpha-table", str(args.alpha_table), f"{expected}, got {table.shape[1]} columns")
        motion_kw.update(kind="table", table_t=tuple(table[:, 0]), table_alpha=tuple(np.radians(table[:, 1])))
    elif args.motion == "table":
        raise ConfigError("--alpha-table", None, "a CSV file with columns t, alpha_deg for --motion table")
    motion = dataclasses.replace(cfg.motion, **motion_kw)
    gust_kw = pick(Dx=args.g_Dx, Dy=args.g_Dy, sigma_x=args.g_sigma_x if args.g_sigma_x is not None else args.g_sigma,
                   sigma_y=args.g_sigma_y if args.g_sigma_y is not None else args.g_sigma,
                   sigma_t=args.g_sigma_t, x0=args.g_x0, y0=args.g_y0, t0=args.g_t0)
    if args.gust is True or (args.gust is None and gust_kw):
        gust = dataclasses.replace(gust, **gust_kw) if gust is not None else GustConfig(**gust_kw)
    elif args.gust is False:
        gust = None
    if args.store_every is not None and args.store_interval is None:
        cfg = cfg.replace(store_interval=None)  # a named case's cadence gives way to --store-every
    elif args.store_interval is None and args.dt is not None and args.case not in CASES:
        # SolverConfig's rule: the 0.024 grid on the adaptive ladder, a given Δt without a grid
        cfg = cfg.replace(store_interval=None)
    if args.wake is not None:  # not through pick(): 'drop' is the value None
        cfg = cfg.replace(wake=parse_wake(args.wake))
    return cfg.replace(body=body, motion=motion, gust=gust, **pick(
        reynolds=args.re, dx=args.dx, domain=tuple(args.domain) if args.domain else None,
        crop=tuple(args.crop) if args.crop else None, t_final=args.t_final,
        dt=args.dt, cfl=args.cfl, store_every=args.store_every, store_interval=args.store_interval,
        max_snapshots=args.max_snapshots, start=args.start, precursor_time=args.precursor_time))


def cmd_simulate(args: argparse.Namespace) -> int:
    from solver_fmu.io import check_output_path, save_result
    from solver_fmu.plotting import plot_result
    from solver_fmu.run import simulate

    if args.out:  # every output is checked before any work: a run is never lost to a bad path
        check_output_path(args.out)
    if args.plot:
        check_output_path(args.plot, PLOT_SUFFIXES)
    cfg = build_config(args)
    result = simulate(cfg, progress=not args.quiet)
    tm = result.timings
    print(f"simulated {result.t[-1]:.3f} convective times in {tm['steps']} steps (Δt = {result.dt_solver:.5g}); "
          f"{len(result.t)} snapshots; precursor {tm['precursor_s']:.1f} s, set-up {tm['setup_s']:.1f} s, "
          f"march {tm['march_s']:.1f} s; peak (|u| + |v|)Δt/Δx = {tm['max_cfl']:.2f} (inviscid limit √3 ≈ 1.73)")
    print(f"C_L ∈ [{result.cl.min():.3f}, {result.cl.max():.3f}], C_D ∈ [{result.cd.min():.3f}, {result.cd.max():.3f}]")
    if args.out:
        print(f"data   → {save_result(result, args.out)}")
    if args.plot:
        print(f"figure → {plot_result(result, args.plot)}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="latentgust", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_simulate(sub)
    from training.dataset.cli import add_subparser as add_dataset  # the dataset stage
    from training.train.cli import add_subparser as add_train  # the training stage

    add_dataset(sub)
    add_train(sub)
    from .cosim_cli import add_subparser as add_cosim  # the co-simulation stage

    add_cosim(sub)
    from .replay_cli import add_subparser as add_replay  # recorded cases through the estimator FMU

    add_replay(sub)
    from .experiments.cli import add_subparser as add_experiments  # the paper's experiments

    add_experiments(sub)
    _add_fmu(sub)
    return parser


def _add_fmu(sub) -> None:
    """``latentgust fmu build``: the FMUs (and, with --model, the native estimator and the SSP) into --out."""
    from .fmubuild.build import add_arguments, run

    p = sub.add_parser("fmu", help="build the FMUs (solver, estimator, sensor; with --model the native estimator "
                                   "and the SSP)")
    fsub = p.add_subparsers(dest="fmu_command", required=True, help="build: the FMUs into a folder")
    b = fsub.add_parser("build", help="build the FMUs into --out (default build/), bundling --model DIR",
                        description="Build LatentGustSolver.fmu, LatentGustEstimator.fmu and the sensor FMU; with "
                                    "--model DIR the estimator bundles that model and LatentGustEstimatorC.fmu "
                                    "(C, the model compiled in) and LatentGust.ssp are built too.")
    add_arguments(b)
    b.set_defaults(func=run, prog="latentgust fmu build")


def main(argv: list[str] | None = None) -> int:
    from solver_fmu.errors import SolverError

    from .outputs import Interrupted

    args = make_parser().parse_args(argv)
    try:
        with Interrupted() as stop:  # Ctrl-C and SIGTERM unwind (every temporary file goes): one line
            return int(args.func(args) or 0)
    except SolverError as err:
        print(f"latentgust: error: {_in_flags(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"latentgust {args.command}: {stop.message}", file=sys.stderr)
        return stop.code


#: solver-config parameters as the simulate flags that set them (messages in the user's words)
FLAG_OF = {"reynolds": "--re", "gust.sigma_x": "--sigma-x (or --sigma)", "gust.sigma_y": "--sigma-y (or --sigma)",
           "gust.sigma_t": "--sigma-t", "gust.Dx": "--Dx", "gust.Dy": "--Dy", "gust.x0": "--x0", "gust.y0": "--y0",
           "gust.t0": "--t0", "body.size": "--body-size", "body.center": "--body-center",
           "body.thickness": "--body-thickness", "body.spacing_factor": "--body-spacing", "motion.K": "--K",
           "motion.alpha0": "--alpha0 (degrees)", "motion.delta_alpha": "--delta-alpha (degrees)",
           "motion.t_ramp": "--t-ramp", "motion.a_s": "--a-s", "motion.pivot": "--pivot",
           "motion.table_t": "--alpha-table (column t)", "motion.table_alpha": "--alpha-table (column alpha_deg)"}
SAME_NAME = {"dx", "dt", "cfl", "domain", "crop", "t_final", "max_snapshots", "precursor_time", "store_every",
             "store_interval", "wake"}  # parameters whose flag is their name


def _in_flags(err) -> str:
    """The error with its config parameter named by the flag of ``simulate`` that sets it."""
    from solver_fmu.errors import ConfigError

    name = getattr(err, "parameter", None)
    if not isinstance(err, ConfigError) or name is None:
        return str(err)
    flag = FLAG_OF.get(name) or ("--" + name.replace("_", "-") if name in SAME_NAME else name)
    text = str(err)
    return text.replace(name, flag, 1) if text.startswith(name) else text


if __name__ == "__main__":
    raise SystemExit(main())
