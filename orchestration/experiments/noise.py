"""Experiment 5 — measurement noise (paper App. B): the Fig. 5 case estimated with pressure noise
variance 1e−4, 1e−2 and 1e−1 (normalised Cp; the sensor model draws noise of the same variance),
and the state-correction fractions λ²/(λ² + 1) of the whitened observation Jacobian at t = 0.7
(paper: 0.997, 0.90, 0.75 for the leading direction).

The plant is the replay plant playing the truth of the pressure experiment's live run (the same
solver output; ``test_replay.py`` shows a replay equals the live run), so the three levels cost
three estimator runs, not three solver runs; the 1e−4 replay reproduces the live run's
estimates (reported as ``replay_vs_live_max_abs``)."""

from __future__ import annotations

import math

import numpy as np

from .common import Output, Settings, key_of, pyplot
from .runs import QUANTITIES, Observability, forecast_ensembles, replayed

NAME = "noise"
LEVELS = (1e-4, 1e-2, 1e-1)
T_SCF = 0.7
PAPER_SCF = {1e-4: 0.997, 1e-2: 0.90, 1e-1: 0.75}


def run(settings: Settings, out: Output, progress=print) -> dict:
    from estimator_fmu.artifact import load_model

    from ..master import errors
    from . import pressure

    upstream = Output(out.folder.parent / pressure.NAME)  # the live run is the pressure experiment's piece
    truth = pressure.live_runs(settings, upstream, progress)["live"]
    out.cache.hits += [f"{pressure.NAME}/{n}" for n in upstream.cache.hits]
    out.cache.computed += [f"{pressure.NAME}/{n}" for n in upstream.cache.computed]
    model = load_model(settings.model)
    digest = settings.card_digest()
    runs, scf = {}, {}
    for v in LEVELS:
        progress(f"  {NAME}: replaying the Fig. 5 truth with noise variance {v:g}")
        runs[v] = out.cache.piece(f"replay_{v:g}", key_of(card=digest, case=truth.case, variance=v),
                                  lambda v=v: replayed(settings, truth, noise_variance=v, name=f"fig5-noise-{v:g}"))
        scf[v] = out.cache.piece(f"scf_{v:g}", key_of(card=digest, case=runs[v].case, what="scf", t=T_SCF),
                                 lambda v=v: _fractions(model, runs[v]))
    numbers = {"levels": list(LEVELS), "t_scf": T_SCF,
               "errors": {f"{v:g}": errors(r) for v, r in runs.items()},
               "scf": {f"{v:g}": s for v, s in scf.items()},
               "paper_scf_leading": {f"{v:g}": p for v, p in PAPER_SCF.items()},
               "replay_vs_live_max_abs": float(np.max(np.abs(runs[LEVELS[0]].estimate["C_L_mean"]
                                                             - truth.estimate["C_L_mean"])))}
    _figures(runs, scf, out)
    out.numbers(numbers)
    lines = ["# Measurement-noise study (paper App. B)\n", "| noise variance | C_L RMSE | α RMSE (°) | ε | "
             f"scf₁ at t = {T_SCF} (Gramian) | scf₁ (mean Jacobian) | paper |", "|---|---|---|---|---|---|---|"]
    for v in LEVELS:
        e, s = numbers["errors"][f"{v:g}"], scf[v]
        g1 = s["scf_gramian"][0] if s else float("nan")
        m1 = s["scf_mean"][0] if s else float("nan")
        lines.append(f"| {v:g} | {e['rmse_C_L']:.4f} | {e['rmse_alpha_deg']:.2f} | {e['epsilon']:.3f} | {g1:.3f} | "
                     f"{m1:.3f} | {PAPER_SCF[v]} |")
    lines += ["", f"The 1e−4 replay vs the live run: max |ΔC_L mean| = {numbers['replay_vs_live_max_abs']:.2e}.",
              "Figures: `loads.png` (estimates per level), `scf.png` (λ² and scf at t = 0.7)."]
    out.summary("\n".join(lines) + "\n")
    return numbers


def _fractions(model, res) -> dict:
    """λ² and scf at the cycle nearest :data:`T_SCF` (the forecast ensemble of that cycle)."""
    t = np.asarray(res.t[1:])
    if not len(t) or not (t[0] - 1e-9 <= T_SCF <= t[-1] + 1e-9):
        return {}
    ens, _ = forecast_ensembles(model, res)
    k = int(np.argmin(np.abs(t - T_SCF)))
    return {"t": float(t[k]), **Observability(model, res.case.noise_variance).correction_fractions(ens[k])}


def _figures(runs, scf, out: Output) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    truth = runs[LEVELS[0]]
    for ax, q in zip(axes.flat, QUANTITIES, strict=True):
        s = math.degrees(1) if q == "alpha" else 1.0
        ax.plot(truth.t, truth.truth[q] * s, "k", lw=1.2, label="truth")
        for i, (v, r) in enumerate(runs.items()):
            m, sd = r.estimate[f"{q}_mean"] * s, r.estimate[f"{q}_std"] * s
            ax.fill_between(r.t, m - 2 * sd, m + 2 * sd, color=f"C{i}", alpha=0.2)
            ax.plot(r.t, m, f"C{i}--", lw=1, label=f"σ² = {v:g}")
        ax.set_ylabel(q)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "loads")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for i, (v, s) in enumerate(scf.items()):
        if s:
            idx = np.arange(1, len(s["lambda2_gramian"]) + 1)
            axes[0].semilogy(idx, np.maximum(s["lambda2_gramian"], 1e-16), f"C{i}o-", label=f"σ² = {v:g}")
            axes[1].plot(idx, s["scf_gramian"], f"C{i}o-", label=f"σ² = {v:g}")
    axes[0].set_ylabel(r"$\lambda_i^2$")
    axes[1].set_ylabel(r"$\lambda_i^2/(\lambda_i^2+1)$")
    for ax in axes:
        ax.set_xlabel("direction i")
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "scf")
