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
timings (issue 18's cost study: docs/experiments.md)."""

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


def region_errors(res, case) -> dict[str, np.ndarray]:
    """ε(t) = ‖ω̂ − ω‖/‖ω‖ over the whole crop, the PIV-measured nodes and the shadow."""
    from ..master import PivSensor

    sensor = PivSensor(res.card, case, std=0.0)
    alpha = float(np.median(res.truth["alpha"]))  # fixed α
    m = sensor.mask(alpha)
    out = {"all": [], "measured": [], "shadow": []}
    for tf, ef in zip(res.true_fields, res.est_fields, strict=True):
        for key, sel in (("all", np.ones_like(m)), ("measured", m), ("shadow", ~m)):
            n = np.linalg.norm(tf[sel])
            out[key].append(float(np.linalg.norm((ef - tf)[sel]) / n) if n > 0 else float("nan"))
    return {k: np.asarray(v) for k, v in out.items()}


def run(settings: Settings, out: Output, progress=print) -> dict:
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
    numbers: dict = {"model": str(settings.fixed_model), "card_digest": digest,
                     "case": cases["vorticity + pressure"], "series": {}}
    for label, r in runs.items():
        eps = region_errors(r, cases[label])
        sl = slice(1, None)
        rmse = {q: float(np.sqrt(np.mean((r.estimate[f"{q}_mean"][sl] - r.truth[q][sl]) ** 2))) for q in ("C_L", "C_D")}
        sd = r.std_fields
        numbers["series"][label] = {
            "t": r.fields_t, **{f"epsilon_{k}": v for k, v in eps.items()},
            "max_std": np.asarray([float(np.nanmax(s)) for s in sd]) if sd is not None and len(sd) else None,
            "epsilon_mean": {k: float(np.nanmean(v)) for k, v in eps.items()},
            "rmse": rmse, "measured_nodes": int(np.median(r.estimate["n_assimilated"][1:])) - 11 * CONFIGS[label],
            "per_step_ms": r.timings["per_step_ms"]}
    w, p = (numbers["series"][k]["epsilon_mean"] for k in CONFIGS)
    numbers["claims"] = {
        "adding the pressure lowers ε in the shadow": f"{p['shadow'] < w['shadow']} "
                                                      f"(mean ε in the shadow {w['shadow']:.3f} → {p['shadow']:.3f})",
        "adding the pressure lowers ε over the whole crop": f"{p['all'] < w['all']} ({w['all']:.3f} → {p['all']:.3f})"}
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for label, s in numbers["series"].items():
        axes[0].plot(s["t"], s["epsilon_shadow"], label=label)
        axes[1].plot(s["t"], s["epsilon_measured"], label=label)
        if s["max_std"] is not None:
            axes[2].plot(s["t"], s["max_std"], label=label)
    for ax, title in zip(axes, ("ε in the shadow", "ε where PIV measures", "max posterior std (vorticity)"),
                         strict=True):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t (c/U∞)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    out.figure(fig, "epsilon")
    r = runs["vorticity + pressure"]
    if len(r.true_fields):
        k = len(r.true_fields) // 2
        fig, axes = plt.subplots(1, 3, figsize=(14, 3.2))
        lim = float(np.nanmax(np.abs(r.true_fields[k]))) or 1.0
        panels = (("true", r.true_fields[k]), ("vorticity only", runs["vorticity only"].est_fields[k]),
                  ("vorticity + pressure", r.est_fields[k]))
        for ax, (title, f) in zip(axes, panels, strict=True):
            ax.imshow(f, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim, extent=r.crop, aspect="equal")
            ax.set_title(f"{title}, t = {r.fields_t[k]:.2f}", fontsize=9)
        fig.tight_layout()
        out.figure(fig, "vorticity")
    out.numbers(numbers)
    lines = ["# Shadow region (paper §3.2)\n",
             "| configuration | ε all | ε measured | ε shadow | C_L RMSE | C_D RMSE | ms/step |",
             "|---|---|---|---|---|---|---|"]
    for k in CONFIGS:
        s = numbers["series"][k]
        e = s["epsilon_mean"]
        lines.append(f"| {k} | {e['all']:.3f} | {e['measured']:.3f} | {e['shadow']:.3f} | {s['rmse']['C_L']:.4f} | "
                     f"{s['rmse']['C_D']:.4f} | {s['per_step_ms']:.0f} |")
    lines += [""] + [f"- {k}: {v}" for k, v in numbers["claims"].items()]
    out.summary("\n".join(lines) + "\n")
    return numbers
