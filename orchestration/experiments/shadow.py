"""Experiment 4 — shadow region (paper §3.2): the fixed-α = 20° model, PIV vorticity outside the
shadow beneath the airfoil (d ≈ 2·10⁴, ES-EnKF), vorticity-only vs vorticity + pressure, on the
case D_y = −0.58, σ = 0.18, y₀ = −0.16, t₀ = 0.9 (``solver_fmu.cases.SHADOW``), initial ensemble
bias 0.5, variance 0.25, process-noise variance 1e−2.

Both runs are live co-simulations: the solver FMU at fixed α = 20°, the master's PIV sensor
(``orchestration.master.PivSensor``: noise, NaN on the body and the shadow it casts with the
light sheet from above), the estimator FMU with ``piv_file`` and the fixed-α model. It needs
that model (``make data-fixed``, ``make train-fixed`` → ``models/latentgust-fixed-alpha-v1``,
or ``--fixed-model PATH``); without it it stops with :class:`PrerequisiteMissingError`. The PIV
operator decodes the whole crop for every member each cycle: its cost is reported with the
timings (issue 18's cost study: docs/journal/2026-12-15-experiments.md)."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from .common import Output, PrerequisiteMissingError, Settings, key_of, pyplot

NAME = "shadow"
#: the paper's filter settings of this study
INITIAL_BIAS, INITIAL_VARIANCE, PROCESS_NOISE = 0.5, 0.25, 1e-2
PIV_NOISE, PRESSURE_NOISE = 1e-1, 1e-4
CONFIGS = {"vorticity only": False, "vorticity + pressure": True}
#: ε over the region the PIV sees vs the shadow it misses (masks from the run's truth α)
REGIONS = ("measured", "shadow")
#: the paper's vorticity instants (Fig. "AoA20_whole_plane"), and the early window after t₀ where it
#: sees the vorticity-only lift lag (until t ≈ 1.0 for t₀ = 0.9; taken to t₀ + 0.3)
INSTANTS = (1.6, 2.0, 2.6)
EARLY = 0.3


def fixed_card(settings: Settings) -> dict:
    if not (settings.fixed_model / "card.json").is_file():
        raise PrerequisiteMissingError(
            f"the shadow study needs the fixed-α = 20° model at {settings.fixed_model}, which does not exist: build "
            "its dataset and model with `make data-fixed` (the fixed-alpha preset, 500 snapshots every 0.02) and "
            "`make train-fixed` (latent dimension 7), or pass --fixed-model PATH")
    return json.loads((settings.fixed_model / "card.json").read_text())


def shadow_case(settings: Settings, card: dict, pressure: bool):
    from solver_fmu.cases import SHADOW

    from ..master import CosimCase

    p = SHADOW.params
    n_snap = int(card["dataset"].get("n_snapshots") or 500)
    window = (n_snap - 1) * float(card["forecast"]["dt"])  # what the model was trained on
    return CosimCase(name=f"shadow-{'p' if pressure else 'w'}", motion="fixed", K=0.0, Dy=p["Dy"], sigma=p["sigma"],
                     y0=p["y0"], t0=p["t0"], t_final=min(settings.duration(window), window), start=settings.start,
                     substeps=settings.substeps, ensemble_size=settings.ensemble, field_every=settings.field_every,
                     solver_parameters={"alpha0": math.radians(p["alpha_deg"])}, piv="shadow", pressure=pressure,
                     slice_noise_variance=PIV_NOISE, noise_variance=PRESSURE_NOISE, initial_bias=INITIAL_BIAS,
                     initial_variance=INITIAL_VARIANCE, process_noise_variance=PROCESS_NOISE, field_std=True)


def region_errors(res, case, fields=None) -> dict[str, np.ndarray]:
    """ε(t) = ‖ω̂ − ω‖/‖ω‖ over the whole crop, the PIV-measured nodes and the shadow (``fields``:
    other estimates than the run's, e.g. the true-decoded snapshots)."""
    m = region_mask(res, case)
    out = {"all": [], "measured": [], "shadow": []}
    for tf, ef in zip(res.true_fields, res.est_fields if fields is None else fields, strict=True):
        for key, sel in (("all", np.ones_like(m)), ("measured", m), ("shadow", ~m)):
            n = np.linalg.norm(tf[sel])
            out[key].append(float(np.linalg.norm((ef - tf)[sel]) / n) if n > 0 else float("nan"))
    return {k: np.asarray(v) for k, v in out.items()}


def region_mask(res, case) -> np.ndarray:
    """True where the PIV measures (the run's own sensor geometry at its fixed α)."""
    from ..master import PivSensor

    return PivSensor(res.card, case, std=0.0).mask(float(np.median(res.truth["alpha"])))


def window_rmse(t: np.ndarray, a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> float:
    """RMS of a − b over the cycles with lo ≤ t < hi (cycle 0, before any analysis, excluded); NaN if none."""
    sel = (t >= lo) & (t < hi) & (np.arange(len(t)) > 0)
    return float(np.sqrt(np.mean((a[sel] - b[sel]) ** 2))) if sel.any() else float("nan")


def nearest(times: np.ndarray, wanted) -> list[int]:
    """Indices of the snapshots nearest the wanted instants (each once, in order)."""
    return list(dict.fromkeys(int(np.argmin(np.abs(np.asarray(times) - t))) for t in wanted))


def encoded_truth_loads(res, model_path) -> dict[str, np.ndarray]:
    """C_L and C_D from the loads head at the encoded true snapshots, L(E(ω_true)), physical units:
    what the model says of the truth. Against the filter's loads it separates the head's error
    from the analysis's."""
    import torch

    from estimator_fmu.artifact import LOADS_OUTPUTS, load_model

    from ..figures import encoded_truth

    model = load_model(model_path)
    with torch.no_grad():
        out = model.loads(encoded_truth(res, model)).numpy()
    return {"C_L": np.asarray(model.denormalise("cl", out[:, LOADS_OUTPUTS["CL"]][:, 0]), float),
            "C_D": np.asarray(model.denormalise("cd", out[:, LOADS_OUTPUTS["CD"]][:, 0]), float)}


def run(settings: Settings, out: Output, progress=print) -> dict:
    from ..figures import decoded_truth
    from ..master import run as cosim

    card = fixed_card(settings)
    digest = hashlib.sha256((settings.fixed_model / "card.json").read_bytes()).hexdigest()[:16]
    runs, cases = {}, {}
    for label, pressure in CONFIGS.items():
        case = cases[label] = shadow_case(settings, card, pressure)
        progress(f"  {NAME}: co-simulating '{label}' ({case.t_final:g} convective times, PIV every cycle)")
        runs[label] = out.cache.piece(
            f"live_{'p' if pressure else 'w'}", key_of(card=digest, case=case),
            lambda case=case: cosim(settings.fmu("Solver"), settings.fmu("Estimator"), case,
                                    model_path=settings.fixed_model))
    r, rw = runs["vorticity + pressure"], runs["vorticity only"]
    case = cases["vorticity + pressure"]
    dec = out.cache.piece("decoded_truth", key_of(card=digest, case=case, what="decoded"),
                          lambda: decoded_truth(r, settings.fixed_model) if len(r.fields_t) else None)
    head = out.cache.piece("encoded_truth_loads", key_of(card=digest, case=case, what="head"),
                           lambda: encoded_truth_loads(r, settings.fixed_model) if len(r.fields_t) else None)
    mask = region_mask(r, case)
    t0, t = float(case.t0), r.t
    early, late = (t0, t0 + EARLY), (t0 + EARLY, float(t[-1]) + 1.0)
    numbers: dict = {"model": str(settings.fixed_model), "card_digest": digest, "case": case,
                     "measured_share": float(mask.mean()), "early_window": early, "series": {}}
    for label, res in runs.items():
        eps = region_errors(res, cases[label])
        sl = slice(1, None)
        rmse = {q: float(np.sqrt(np.mean((res.estimate[f"{q}_mean"][sl] - res.truth[q][sl]) ** 2)))
                for q in ("C_L", "C_D")}
        cover = {q: float(np.mean(np.abs(res.estimate[f"{q}_mean"][sl] - res.truth[q][sl])
                                  <= 2 * res.estimate[f"{q}_std"][sl])) for q in ("C_L", "C_D")}
        sd = res.std_fields
        has_std = sd is not None and len(sd) > 0
        after = np.asarray(res.fields_t) >= t0
        numbers["series"][label] = {
            "t": res.fields_t, **{f"epsilon_{k}": v for k, v in eps.items()},
            "max_std": np.asarray([float(np.nanmax(s)) for s in sd]) if has_std else None,
            "epsilon_mean": {k: float(np.nanmean(v)) for k, v in eps.items()},
            "rmse": rmse, "coverage": cover,
            "C_L_rmse_early": window_rmse(t, res.estimate["C_L_mean"], res.truth["C_L"], *early),
            "C_L_rmse_late": window_rmse(t, res.estimate["C_L_mean"], res.truth["C_L"], *late),
            # the posterior std in the shadow relative to where PIV measures, over the snapshots from t₀ on
            "std_shadow_over_measured": float(np.mean([s[~mask].mean() / s[mask].mean() for s in sd[after]]))
            if has_std and after.any() else None,
            "measured_nodes": int(np.median(res.estimate["n_assimilated"][1:])) - 11 * CONFIGS[label],
            "per_step_ms": res.timings["per_step_ms"]}
    if dec is not None:
        e = region_errors(r, case, dec)
        numbers["series"]["true decoded"] = {"t": r.fields_t, **{f"epsilon_{k}": v for k, v in e.items()},
                                             "epsilon_mean": {k: float(np.nanmean(v)) for k, v in e.items()}}
    if head is not None:  # at the snapshots: the head on the encoded truth vs the filter (ω + p), per window
        snap = np.asarray([int(np.argmin(np.abs(t - ts))) for ts in r.fields_t])
        ts, true_cl = t[snap], r.truth["C_L"][snap]
        numbers["encoded_truth_C_L"] = {"t": r.fields_t, "C_L": head["C_L"], "C_D": head["C_D"], "rmse": {
            w_: {"head": window_rmse(ts, head["C_L"], true_cl, lo, hi),
                 "filter": window_rmse(ts, r.estimate["C_L_mean"][snap], true_cl, lo, hi)}
            for w_, (lo, hi) in {"all": (0.0, late[1]), "early": early, "after": late}.items()}}
    idx = nearest(r.fields_t, INSTANTS)
    scale = [float(np.nanmax(np.abs(r.true_fields[k]))) or 1.0 for k in idx]
    diff = [float(np.nanmax(np.abs(r.est_fields[k] - rw.est_fields[k]))) / s for k, s in zip(idx, scale, strict=True)]
    numbers["instants"] = {"t": [float(r.fields_t[k]) for k in idx], "difference_over_max_vorticity": diff}
    w, p = (numbers["series"][k] for k in CONFIGS)
    gap_early = window_rmse(t, r.estimate["C_L_mean"], rw.estimate["C_L_mean"], *early)
    gap_late = window_rmse(t, r.estimate["C_L_mean"], rw.estimate["C_L_mean"], *late)
    numbers["C_L_gap"] = {"early": gap_early, "late": gap_late}
    we, pe = w["epsilon_mean"], p["epsilon_mean"]

    def held(ok: bool, *values) -> str:  # a claim whose numbers are NaN (a run too short) is not judged
        return "not evaluated" if any(v is None or not np.isfinite(v) for v in values) else str(bool(ok))

    ew, ep = w["C_L_rmse_early"], p["C_L_rmse_early"]
    numbers["claims"] = {
        "adding the pressure lowers the early C_L error (t₀ to t₀ + 0.3)":
            f"{held(ep < ew, ep, ew)} (RMSE {ew:.4f} → {ep:.4f})",
        "the two lift estimates differ mostly early":
            f"{held(gap_early > gap_late, gap_early, gap_late)} "
            f"(RMS of the difference {gap_early:.4f} early, {gap_late:.4f} after)",
        "adding the pressure lowers ε in the shadow":
            f"{pe['shadow'] < we['shadow']} (mean ε in the shadow {we['shadow']:.3f} → {pe['shadow']:.3f})",
        "adding the pressure lowers ε over the whole crop":
            f"{pe['all'] < we['all']} ({we['all']:.3f} → {pe['all']:.3f})",
        "the difference of the two mean fields is within 1/15 of the vorticity scale at the instants":
            f"{max(diff) <= 1 / 15} (max |Δω| / max |ω| = {', '.join(f'{d:.3f}' for d in diff)})",
        "the posterior std is larger in the shadow than where PIV measures":
            f"{held((p['std_shadow_over_measured'] or 0) > 1, p['std_shadow_over_measured'])} "
            f"(ratio {p['std_shadow_over_measured']})"}
    _figures(out, numbers, runs, dec, mask, idx)
    out.numbers(numbers)
    lines = ["# Shadow region (paper §3.2)\n",
             f"PIV measures {numbers['measured_share']:.1%} of the crop; ε = ‖ω̂ − ω‖/‖ω‖ per region, mean over "
             "the snapshots; loads RMSE over the cycles; coverage = share of cycles inside ±2σ.\n",
             "| configuration | ε all | ε measured | ε shadow | C_L RMSE (early / after) | C_D RMSE | coverage C_L | "
             "ms/step |", "|---|---|---|---|---|---|---|---|"]
    for k in CONFIGS:
        s_ = numbers["series"][k]
        e = s_["epsilon_mean"]
        lines.append(f"| {k} | {e['all']:.3f} | {e['measured']:.3f} | {e['shadow']:.3f} | {s_['rmse']['C_L']:.4f} "
                     f"({s_['C_L_rmse_early']:.4f} / {s_['C_L_rmse_late']:.4f}) | {s_['rmse']['C_D']:.4f} | "
                     f"{s_['coverage']['C_L']:.0%} | {s_['per_step_ms']:.0f} |")
    if "true decoded" in numbers["series"]:
        e = numbers["series"]["true decoded"]["epsilon_mean"]
        lines.append(f"| true decoded (the decoder's floor) | {e['all']:.3f} | {e['measured']:.3f} | {e['shadow']:.3f} "
                     "| — | — | — | — |")
    if "encoded_truth_C_L" in numbers:
        e = numbers["encoded_truth_C_L"]["rmse"]
        lines += ["", "C_L RMSE at the snapshots, the loads head at the encoded truth vs the filter (ω + p): "
                  + ", ".join(f"{k} {v['head']:.3f} vs {v['filter']:.3f}" for k, v in e.items())]
    lines += [""] + [f"- {k}: {v}" for k, v in numbers["claims"].items()]
    out.summary("\n".join(lines) + "\n")
    return numbers


def _figures(out: Output, numbers, runs, dec, mask, idx) -> None:
    """``loads.png`` (the paper's top panel), ``epsilon.png`` (ε per region, max std), ``vorticity.png``
    (the paper's bottom panels at ``INSTANTS``: true with the shadow, decoded, both means, their
    difference, the posterior std)."""
    plt = pyplot()
    r = runs["vorticity + pressure"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    for ax, q in zip(axes, ("C_L", "C_D"), strict=True):
        ax.plot(r.t, r.truth[q], "k", lw=1.5, label="truth")
        for (label, res), st in zip(runs.items(), (":", "--"), strict=True):
            m, s = res.estimate[f"{q}_mean"], res.estimate[f"{q}_std"]
            ln, = ax.plot(res.t[1:], m[1:], st, label=f"{label} (mean)")
            ax.fill_between(res.t[1:], (m - 2 * s)[1:], (m + 2 * s)[1:], color=ln.get_color(), alpha=0.2)
        if "encoded_truth_C_L" in numbers:
            e = numbers["encoded_truth_C_L"]
            ax.plot(e["t"], e[q], "k.", ms=3, label="loads head at the encoded truth")
        ax.axvline(float(r.case.t0), color="grey", lw=0.8)
        ax.set_xlabel("t (c/U∞)")
        ax.set_ylabel(q)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "loads")
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for label, s in numbers["series"].items():
        st = "k--" if label == "true decoded" else "-"
        axes[0].plot(s["t"], s["epsilon_shadow"], st, label=label)
        axes[1].plot(s["t"], s["epsilon_measured"], st, label=label)
        if s.get("max_std") is not None:
            axes[2].plot(s["t"], s["max_std"], label=label)
    for ax, title in zip(axes, ("ε in the shadow", "ε where PIV measures", "max posterior std (vorticity)"),
                         strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t (c/U∞)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "epsilon")
    if not len(r.true_fields):
        return
    rw = runs["vorticity only"]
    cols = ["true (PIV view)", "true decoded", "mean (ω + p)", "mean (ω)", "mean (ω + p) − mean (ω)", "std (ω + p)"]
    fig, axes = plt.subplots(len(idx), len(cols), figsize=(2.9 * len(cols), 1.9 * len(idx) + 0.5), squeeze=False)
    for row, k in zip(axes, idx, strict=True):
        lim = float(np.nanmax(np.abs(r.true_fields[k]))) or 1.0
        seen = np.where(mask, r.true_fields[k], np.nan)
        panels = [(seen, lim, "RdBu_r"), (dec[k] if dec is not None else None, lim, "RdBu_r"),
                  (r.est_fields[k], lim, "RdBu_r"), (rw.est_fields[k], lim, "RdBu_r"),
                  (r.est_fields[k] - rw.est_fields[k], lim / 15, "RdBu_r"),
                  (r.std_fields[k] if r.std_fields is not None else None, None, "viridis")]
        for ax, (f, v, cmap), title in zip(row, panels, cols, strict=True):
            ax.set_facecolor("0.75")  # the shadow (NaN) shows grey
            if f is not None:
                kw = {"vmin": -v, "vmax": v} if v is not None else {"vmin": 0}
                ax.imshow(f, origin="lower", cmap=cmap, extent=r.crop, aspect="equal", **kw)
            ax.set_title(f"{title}, t = {r.fields_t[k]:.2f}" + (" (scale 1/15)" if "−" in title else ""), fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    out.figure(fig, "vorticity")
