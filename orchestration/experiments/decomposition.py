"""Experiment 1 — response decomposition (paper Fig. 4, MISSION §5.1): the FIG4 case's gust alone
(α held at 0), its ramp alone, and both (``solver_fmu.cases.decomposition``, the one definition
the dataset factory's ``decompose`` uses too); three solver runs (no estimation), on the model
card's grid (the solver defaults without a model). Loads, Cp at sensor 5 and vorticity at the
paper's instants t₁…t₄ = 1.1, 1.8, 2.8, 3.1 (``DECOMPOSITION_INSTANTS``)."""

from __future__ import annotations

import math

import numpy as np

from solver_fmu.cases import DECOMPOSITION, DECOMPOSITION_INSTANTS

from .common import Output, Settings, key_of, nearest, pyplot

NAME = "decomposition"
INSTANTS = DECOMPOSITION_INSTANTS
RUNS = tuple(DECOMPOSITION)
COLOURS = {"gust_only": "C0", "ramp_only": "c", "combined": "m"}


def grid(settings: Settings) -> dict:
    """SolverConfig fields of the grid: the model card's (Re, Δx, domain, crop), else the defaults."""
    if not (settings.model / "card.json").is_file():
        return {}
    from latentgust_contract.card import CardSummary

    c = CardSummary.from_card(settings.require_model())
    return {"reynolds": c.reynolds, "dx": c.dx, "domain": c.domain, "crop": c.crop}


def configs(settings: Settings) -> dict:
    from solver_fmu.cases import PAPER_STORE_INTERVAL, decomposition

    kw = {"t_final": settings.duration(4.0), "start": settings.start, **grid(settings)}
    if settings.substeps:
        kw["dt"] = PAPER_STORE_INTERVAL / settings.substeps
    return decomposition(**kw)


def _summary(r) -> dict:
    t = np.asarray(r.t)
    i_cl, i_cd = int(np.argmax(r.cl)), int(np.argmax(r.cd))
    at = {f"{t[i]:.3f}": {"C_L": float(r.cl[i]), "C_D": float(r.cd[i]), "Cp5": float(r.cp[i, 4]),
                          "alpha_deg": math.degrees(float(r.alpha[i]))} for i in nearest(t, INSTANTS)}
    return {"C_L_max": float(r.cl[i_cl]), "t_C_L_max": float(t[i_cl]), "C_D_max": float(r.cd[i_cd]),
            "t_C_D_max": float(t[i_cd]), "snapshots": len(t), "dt_store": float(r.dt_store), "at": at}


def run(settings: Settings, out: Output, progress=print) -> dict:
    from solver_fmu import __version__ as solver_version
    from solver_fmu.run import simulate

    cache = out.cache
    results = {}
    for name, cfg in configs(settings).items():
        progress(f"  {NAME}: solver run '{name}'")
        results[name] = cache.piece(name, key_of(config=cfg.identity_json(), solver=solver_version),
                                    lambda c=cfg: simulate(c), code=("solver_fmu",))
    numbers = {name: _summary(r) for name, r in results.items()}
    claims = _claims(results)
    numbers["claims"] = claims
    _figures(results, out)
    out.numbers(numbers)
    lines = ["# Response decomposition (paper Fig. 4)\n", "FIG4 case: t_ramp = 1, K = 0.125, D_y = −1.92, σ = 0.15, "
             "y₀ = −0.12, t₀ = 1; grid of the model card. Figures: `loads.png`, `vorticity.png`.\n",
             "| run | max C_L (t) | max C_D (t) |", "|---|---|---|"]
    lines += [f"| {n} | {numbers[n]['C_L_max']:.3f} ({numbers[n]['t_C_L_max']:.2f}) | "
              f"{numbers[n]['C_D_max']:.3f} ({numbers[n]['t_C_D_max']:.2f}) |" for n in RUNS]
    lines += ["", "Paper statements (checked where the run covers the time):"]
    lines += [f"- {k}: {v}" for k, v in claims.items()]
    out.summary("\n".join(lines) + "\n")
    return numbers


def _claims(results) -> dict:
    out = {}
    r = {k: v for k, v in results.items()}
    t = np.asarray(r["combined"].t)
    early = (t >= 1.0) & (t <= 1.2)
    if early.any():
        peak = {k: float(np.max(v.cl[early])) for k, v in r.items()}
        out["combined early C_L peak above gust and ramp alone (t ∈ [1, 1.2])"] = (
            f"{peak['combined'] > max(peak['gust_only'], peak['ramp_only'])} ({peak})")
    mid = (t >= 1.8) & (t <= 2.8)
    if mid.any():
        d = float(np.mean(r["combined"].cd[mid] - r["ramp_only"].cd[mid]))
        out["combined C_D above ramp-only over [t₂, t₃]"] = f"{d > 0} (mean difference {d:.4f})"
    return out


def _figures(results, out: Output) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for name, r in results.items():
        t, c = np.asarray(r.t), COLOURS[name]
        axes[0, 0].plot(t, np.degrees(r.alpha), c, label=name)
        axes[0, 1].plot(t, r.cp[:, 4], c)
        axes[1, 0].plot(t, r.cl, c)
        axes[1, 1].plot(t, r.cd, c)
    if len(results["ramp_only"].t) > 2:
        ax2 = axes[0, 0].twinx()
        r = results["ramp_only"]
        ax2.plot(r.t, np.gradient(r.alpha_dot, r.t), "k:", lw=0.8)
        ax2.set_ylabel(r"$\ddot\alpha$ (ramp)")
    for ax, lab in zip(axes.flat, (r"$\alpha$ (deg)", "$C_p$, sensor 5", "$C_L$", "$C_D$"), strict=True):
        ax.set_ylabel(lab)
        for ti in INSTANTS:
            ax.axvline(ti, color="0.8", lw=0.6)
    axes[1, 0].set_xlabel("t (c/U∞)")
    axes[1, 1].set_xlabel("t (c/U∞)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "loads")
    idx = nearest(results["combined"].t, INSTANTS)
    if not idx:
        return
    fig, axes = plt.subplots(3, len(idx), figsize=(3.2 * len(idx), 6.5), squeeze=False)
    lim = max(float(np.nanpercentile(np.abs(r.vorticity[idx]), 99)) for r in results.values()) or 1.0
    for i, name in enumerate(RUNS):
        r = results[name]
        ext = (r.crop_x[0], r.crop_x[-1], r.crop_y[0], r.crop_y[-1])
        for j, k in enumerate(idx):
            ax = axes[i, j]
            ax.imshow(r.vorticity[k], origin="lower", extent=ext, cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set_title(f"{name}, t = {r.t[k]:.2f}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    out.figure(fig, "vorticity")
