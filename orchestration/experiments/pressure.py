"""Experiment 2 — pressure-only estimation on the paper's Fig. 5 case (K = 1.125, D_y = 0.58,
σ = 0.08, y₀ = 0.07, t₀ = 0.5), live through the solver FMU and the estimator FMU: C_L, C_D, α,
α̇ mean ± 2σ against the truth; vorticity true / true-decoded / estimated at the paper's
instants; effective ranks r_ξ, r_p (99 % energy) over time; observation modes and sensitivities
s^D_m at t = 0.8, 1.0, 1.4, 2.3; the same for the pitch-only run (the ramp without the gust).

The observability analysis is offline (``estimator_fmu.observability`` on the forecast
ensembles of the estimator library re-driven by the run's readings; the library's C_L means
equal the FMU's, reported as ``library_vs_fmu_max_abs``)."""

from __future__ import annotations

import math

import numpy as np

from ..figures import plot_band
from .common import Output, Settings, key_of, nearest, pyplot
from .runs import QUANTITIES, Observability, cosim_case, forecast_ensembles, live

NAME = "pressure"
FIELD_INSTANTS = (0.9, 1.4, 2.3, 3.5)
MODE_INSTANTS = (0.8, 1.0, 1.4, 2.3)
N_MODES = 3


def live_runs(settings: Settings, out: Output, progress=print) -> dict:
    """The two live runs (cached pieces ``live`` and ``pitch_only``); the noise study replays ``live``."""
    from solver_fmu.cases import FIG5

    settings.require_model()
    digest = settings.card_digest()
    runs = {}
    for name, gust in (("live", True), ("pitch_only", False)):
        case = cosim_case(settings, FIG5, name=f"fig5-{name}", gust=gust)
        progress(f"  {NAME}: live run '{name}' ({case.t_final:g} c/U∞; co-simulated unless cached)")
        runs[name] = out.cache.piece(name, key_of(card=digest, case=case), lambda c=case: live(settings, c))
    return runs


def analysis(model, res, noise_variance: float) -> dict:
    """Ranks at every cycle; modes and sensitivities at :data:`MODE_INSTANTS`."""
    obs = Observability(model, noise_variance)
    ens, cl = forecast_ensembles(model, res)
    t = np.asarray(res.t[1:])
    r_state, r_obs = [], []
    for Ef in ens:
        rep = obs.report(Ef)
        r_state.append(rep.r_state)
        r_obs.append(rep.r_obs)
    at = {}
    for k in nearest(t, MODE_INSTANTS):
        rep = obs.report(ens[k])
        at[f"{t[k]:.3f}"] = {"obs_eigenvalues": rep.obs_eigenvalues, "modes": rep.modes,
                             "sensitivities": obs.sensitivities(ens[k], rep.modes)}
    return {"t": t, "r_state": np.asarray(r_state), "r_obs": np.asarray(r_obs), "at": at,
            "library_vs_fmu_max_abs": float(np.max(np.abs(cl - res.estimate["C_L_mean"][1:]))) if len(cl) else 0.0}


def run(settings: Settings, out: Output, progress=print) -> dict:
    from estimator_fmu.artifact import load_model

    from ..figures import decoded_truth
    from ..master import errors

    runs = live_runs(settings, out, progress)
    model = load_model(settings.model)
    digest = settings.card_digest()
    res = runs["live"]
    an = {name: out.cache.piece(f"analysis_{name}", key_of(card=digest, case=r.case, what="observability"),
                                lambda r=r: analysis(model, r, r.case.noise_variance)) for name, r in runs.items()}
    dec = out.cache.piece("decoded_truth", key_of(card=digest, case=res.case, what="decoded"),
                          lambda: decoded_truth(res, settings.model) if len(res.fields_t) else None)
    e = errors(res)
    numbers = {"case": res.case, "errors": e, "timings": res.timings,
               "ranks": {n: {"t": a["t"], "r_state": a["r_state"], "r_obs": a["r_obs"]} for n, a in an.items()},
               "library_vs_fmu_max_abs": {n: a["library_vs_fmu_max_abs"] for n, a in an.items()},
               "observation": {n: a["at"] for n, a in an.items()}}
    numbers["claims"] = _claims(an["live"], res.case.t0)
    _loads_figure(res, out)
    _vorticity_figure(res, dec, out)
    _ranks_figure(an, res.case.t0, out)
    _modes_figures(an, out)
    out.numbers(numbers)
    lines = ["# Pressure-only estimation (paper Fig. 5 case)\n",
             f"Live co-simulation, M = {res.case.ensemble_size}, noise variance {res.case.noise_variance:g} "
             f"(normalised Cp), {res.timings['steps']} cycles, {res.timings['per_step_ms']:.0f} ms per step.\n",
             "| quantity | RMSE | inside ±2σ |", "|---|---|---|"]
    for q in QUANTITIES:
        s = math.degrees(1) if q == "alpha" else 1.0
        lines.append(f"| {q} | {s * e[f'rmse_{q}']:.4g}{'°' if q == 'alpha' else ''} | "
                     f"{100 * e[f'coverage_{q}']:.0f} % |")
    lines += ["", f"C_L RMSE {100 * e['rmse_C_L_rel_range']:.1f} % of its range; ε = {e['epsilon']:.3f}.", "",
              "Claims (paper §3.1.2):"] + [f"- {k}: {v}" for k, v in numbers["claims"].items()]
    lines += ["", "Figures: `loads.png`, `vorticity.png`, `ranks.png`, `modes.png`, `sensitivities.png`."]
    out.summary("\n".join(lines) + "\n")
    return numbers


def _claims(a: dict, t0: float) -> dict:
    t, rs, ro = a["t"], a["r_state"], a["r_obs"]
    out = {}
    before = (t > t0 - 0.2) & (t <= t0)
    after = (t > t0) & (t <= 1.0)
    if before.any() and after.any():
        out["ranks rise from 3 to 4 once the gust is introduced"] = (
            f"r_ξ {int(np.median(rs[before]))} → {int(np.median(rs[after]))}, r_p {int(np.median(ro[before]))} → "
            f"{int(np.median(ro[after]))} (medians over ({t0 - 0.2:g}, {t0:g}] and ({t0:g}, 1])")
    lead = []
    for tk, v in a["at"].items():
        s = {q: np.abs(np.asarray(v["sensitivities"][q])) for q in QUANTITIES}
        share = {q: float(s[q][:2].sum() / s[q].sum()) if s[q].sum() else float("nan") for q in QUANTITIES}
        lead.append(f"t = {float(tk):.2f}: " + ", ".join(f"{q} {100 * share[q]:.0f} %" for q in QUANTITIES))
    if lead:
        out["share of |s^D_m| in modes 1–2 (lift from the leading modes; C_D, α, α̇ need higher ones)"] = \
            "; ".join(lead)
    return out


def _loads_figure(res, out: Output) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for ax, q in zip(axes.flat, QUANTITIES, strict=True):
        plot_band(ax, res, q, band="uncertainty (±2σ)", mean="mean")
    axes[0, 0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t (c/U∞)")
    fig.tight_layout()
    out.figure(fig, "loads")


def _vorticity_figure(res, dec, out: Output) -> None:
    idx = nearest(res.fields_t, FIELD_INSTANTS)
    if not idx:
        return
    plt = pyplot()
    rows = [("true", res.true_fields)] + ([("true decoded", dec)] if dec is not None else []) + \
        [("estimated mean", res.est_fields)]
    fig, axes = plt.subplots(len(rows), len(idx), figsize=(3.2 * len(idx), 2.2 * len(rows)), squeeze=False)
    c = res.crop
    lim = float(np.nanpercentile(np.abs(res.true_fields), 99)) or 1.0
    for i, (label, arr) in enumerate(rows):
        for j, k in enumerate(idx):
            ax = axes[i, j]
            ax.imshow(arr[k], origin="lower", extent=(c[0], c[1], c[2], c[3]), cmap="RdBu_r", vmin=-lim, vmax=lim)
            ax.set_title(f"{label}, t = {res.fields_t[k]:.2f}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    out.figure(fig, "vorticity")


def _ranks_figure(an, t0, out: Output) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, a in an.items():
        ls = "-" if name == "live" else ":"
        ax.step(a["t"], a["r_state"], "C0" + ls, where="post", label=rf"$r_\xi$ ({name})")
        ax.step(a["t"], a["r_obs"], "C3" + ls, where="post", label=f"$r_p$ ({name})")
    ax.axvline(t0, color="0.6", lw=0.8)
    ax.set_xlabel("t (c/U∞)")
    ax.set_ylabel("effective rank (99 %)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "ranks")


def _modes_figures(an, out: Output) -> None:
    plt = pyplot()
    times = list(an["live"]["at"])
    if not times:
        return
    fig, axes = plt.subplots(1, len(times), figsize=(3.2 * len(times), 3), squeeze=False, sharey=True)
    sensors = np.arange(1, 12)
    for j, tk in enumerate(times):
        ax = axes[0, j]
        for name, ls in (("live", "-"), ("pitch_only", ":")):
            if tk in an.get(name, {}).get("at", {}):
                U = np.asarray(an[name]["at"][tk]["modes"])
                for m in range(N_MODES):
                    u = U[:, m] * np.sign(U[np.argmax(np.abs(U[:, m])), m])
                    ax.plot(sensors, u, f"C{m}{ls}", marker="o", ms=3, label=f"$u_{m + 1}$ ({name})")
        ax.set_title(f"t = {float(tk):.2f}", fontsize=9)
        ax.set_xlabel("sensor")
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    out.figure(fig, "modes")
    fig, axes = plt.subplots(len(QUANTITIES), len(times), figsize=(3.2 * len(times), 8), squeeze=False)
    for j, tk in enumerate(times):
        s = an["live"]["at"][tk]["sensitivities"]
        for i, q in enumerate(QUANTITIES):
            v = np.asarray(s[q])
            axes[i, j].bar(np.arange(1, len(v) + 1), v, color="C2")
            axes[i, j].set_title(f"{q}, t = {float(tk):.2f}", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("observation mode")
    fig.tight_layout()
    out.figure(fig, "sensitivities")
