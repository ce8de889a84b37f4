"""Experiment 3 — vorticity slices (paper §3.1.3) on the case K = 1.0, D_y = 0.26, σ = 0.1,
y₀ = −0.23, t₀ = 1.8: pressure only, pressure + 1 slice (x = −0.3), pressure + 3 slices
(x = −0.3, 0.5, 1.1); ε(t) and the largest posterior standard deviation over time.

The master learns to feed slices in another branch (``slices``: the FMUs' slice outputs/inputs
and a master keyword). This module asks the master for it — a ``slices`` field of
:class:`CosimCase` or a ``slices`` keyword of :func:`orchestration.master.run` — and raises
:class:`ExperimentSkipped` saying so when neither exists. The largest posterior std needs the
ensemble's vorticity spread from the run (``CosimResult.std_fields``, if the master records it).
"""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np

from .common import ExperimentSkipped, Output, Settings, key_of, pyplot
from .runs import cosim_case

NAME = "slices"
CONFIGS = {"pressure": (), "pressure + 1 slice": (-0.3,), "pressure + 3 slices": (-0.3, 0.5, 1.1)}


def master_support() -> str | None:
    """How the master takes slices: 'case' (a CosimCase field), 'run' (a keyword), or None."""
    from .. import master

    if "slices" in {f.name for f in dataclasses.fields(master.CosimCase)}:
        return "case"
    if "slices" in inspect.signature(master.run).parameters:
        return "run"
    return None


def _live(settings: Settings, case, xs, how: str):
    from ..master import run

    solver, est = settings.fmu("Solver"), settings.fmu("Estimator")
    if how == "case":
        return run(solver, est, dataclasses.replace(case, slices=tuple(xs), field_std=True), model_path=settings.model,
                   sensor_fmu="python")  # as runs.live: the noise a replay can redraw
    return run(solver, est, case, model_path=settings.model, slices=tuple(xs), sensor_fmu="python")


def epsilon_series(res) -> np.ndarray:
    out = []
    for tf, ef in zip(res.true_fields, res.est_fields, strict=True):
        n = np.linalg.norm(tf)
        out.append(float(np.linalg.norm(ef - tf) / n) if n > 0 and np.isfinite(ef).all() else float("nan"))
    return np.asarray(out)


def run(settings: Settings, out: Output, progress=print) -> dict:
    from solver_fmu.cases import SLICES

    how = master_support()
    if how is None:
        raise ExperimentSkipped("the co-simulation master does not take vorticity slices yet (no `slices` field of "
                                "CosimCase, no `slices` keyword of orchestration.master.run; the `slices` branch adds "
                                "them): merge it, then rerun `latentgust experiments slices`")
    settings.require_model()
    digest = settings.card_digest()
    case = cosim_case(settings, SLICES)
    runs = {}
    for label, xs in CONFIGS.items():
        progress(f"  {NAME}: co-simulating '{label}'")
        runs[label] = out.cache.piece(f"live_{len(xs)}", key_of(card=digest, case=case, slices=xs),
                                      lambda xs=xs: _live(settings, case, xs, how))
    numbers = {"case": case, "configs": {k: list(v) for k, v in CONFIGS.items()}, "series": {}}
    for label, r in runs.items():
        eps = epsilon_series(r)
        sd = getattr(r, "std_fields", None)
        smax = np.asarray([float(np.nanmax(s)) for s in sd]) if sd is not None and len(sd) else None
        numbers["series"][label] = {"t": r.fields_t, "epsilon": eps, "max_std": smax,
                                    "epsilon_mean": float(np.nanmean(eps)) if len(eps) else float("nan")}
    means = [numbers["series"][k]["epsilon_mean"] for k in CONFIGS]
    numbers["claims"] = {"ε falls monotonically pressure → +1 slice → +3 slices":
                         f"{bool(means[0] > means[1] > means[2])} (mean ε {', '.join(f'{m:.3f}' for m in means)})"}
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
    for label, s in numbers["series"].items():
        axes[0].plot(s["t"], s["epsilon"], label=label)
        if s["max_std"] is not None:
            axes[1].plot(s["t"], s["max_std"], label=label)
    axes[0].set_ylabel("ε")
    axes[1].set_ylabel("max posterior std (vorticity)")
    for ax in axes:
        ax.set_xlabel("t (c/U∞)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "epsilon")
    out.numbers(numbers)
    lines = ["# Vorticity slices (paper §3.1.3)\n", "| configuration | mean ε |", "|---|---|"]
    lines += [f"| {k} | {numbers['series'][k]['epsilon_mean']:.3f} |" for k in CONFIGS]
    lines += [""] + [f"- {k}: {v}" for k, v in numbers["claims"].items()]
    out.summary("\n".join(lines) + "\n")
    return numbers
