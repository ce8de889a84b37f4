"""Library-level evaluation of the estimator on a split (issue 25): the OnlineEstimator in-process on
the recorded Cp of each case, read with the master's sensor model (same noise, same seed, so the
readings equal those the replay plant gives the FMU), per filter seed. Faster than the FMUs and the
tool to choose settings on the validation split; the final numbers come from ``experiments metrics``.

``python -m orchestration.experiments.libeval --split validation --seeds 0 1 2 3 --set innovation_gate=6``
prints, per quantity, the pooled RMSE, ±1σ/±2σ coverage, spread–skill ratio and CRPS as the mean ±
s.e. over seeds, the same over the gust window, the readings dropped and the per-case median |α error|
over the gust window (issue 25 §3)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

from ..scores import add, finish, gust_window, sums

QUANTITIES = ("C_L", "C_D", "alpha", "alpha_dot")


def readings(src, card: dict, noise_variance: float, seed: int = 1) -> np.ndarray:
    """(K, 11) the master's readings of cycles 1…K (``SensorModel``, seed ``sensor_seed``)."""
    from ..sensors import SensorModel

    std = math.sqrt(noise_variance) * np.asarray(card["normalisation"]["cp"]["std"], float)
    sensors = SensorModel(noise_std=tuple(std), seed=seed)
    rng = sensors.generator()
    return np.array([sensors.read(src.cp[k], rng) for k in range(1, src.n_steps + 1)])


def run_case(model, src, ys: np.ndarray, **settings) -> dict:
    """Means and reported σ per quantity over cycles 1…K, and the health counts."""
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    est = OnlineEstimator(model, EstimatorSettings(**settings))
    out = {q: np.zeros((len(ys), 2)) for q in QUANTITIES}
    z = []
    for k, y in enumerate(ys):
        est.step(y)
        z.append(est.innovation_z)
        s = est.summary()
        for q in QUANTITIES:
            out[q][k] = s[q]
    out["rejected"] = est.rejected_total
    out["z"] = np.concatenate(z)
    out["collapsed"] = est.collapsed_cycles
    return out


def evaluate(model_dir: Path, data: Path, ids: list[str], seeds=(0, 1, 2, 3), noise_variance: float = 1e-4,
             ensemble_size: int = 200, progress=None, **overrides) -> dict:
    """Per seed: pooled scores (all cycles and gust window) per quantity; then mean ± s.e. over seeds."""
    from estimator_fmu.artifact import load_model

    from ..replay import ReplaySource

    model = load_model(model_dir)
    cases = {}
    for cid in ids:
        src = ReplaySource.from_file(data / "cases" / f"{cid}.nc")
        src.vorticity = None
        cases[cid] = (src, readings(src, model.card, noise_variance))
    per_seed = []
    for seed in seeds:
        pooled = {q: None for q in QUANTITIES}
        gust = {q: None for q in QUANTITIES}
        dropped, n_read, collapsed, med, zs = 0, 0, 0, [], []
        for cid, (src, ys) in cases.items():
            r = run_case(model, src, ys, ensemble_size=ensemble_size, noise_variance_cp=noise_variance, seed=seed,
                         **overrides)
            t = src.t[1:]
            win = gust_window(t, float(src.params.get("t0", 0.5)))
            for q in QUANTITIES:
                x = src.loads[q][1:]
                pooled[q] = add(pooled[q], sums(r[q][:, 0], r[q][:, 1], x))
                gust[q] = add(gust[q], sums(r[q][win, 0], r[q][win, 1], x[win]))
            if win.any():
                med.append(float(np.median(np.abs(r["alpha"][win, 0] - src.loads["alpha"][1:][win]))))
            dropped += r["rejected"]
            zs.append(r["z"][np.isfinite(r["z"])])
            n_read += int(np.isfinite(ys).sum())
            collapsed += r["collapsed"]
            if progress:
                progress(f"seed {seed} {cid}")
        row = {q: finish(pooled[q]) for q in QUANTITIES}
        row.update({f"gust_{q}": finish(gust[q]) for q in QUANTITIES})
        zs = np.concatenate(zs)
        row.update({f"share_z_above_{g}": float(np.mean(zs > g)) for g in (4, 5, 6, 7, 8, 10)})
        row.update(dropped_share=dropped / max(n_read, 1), collapsed=collapsed,
                   gust_alpha_median_abs_deg=math.degrees(float(np.median(med))) if med else float("nan"))
        per_seed.append(row)
    return {"per_seed": per_seed, "summary": summarise(per_seed), "cases": ids, "seeds": list(seeds),
            "settings": dict(overrides, noise_variance_cp=noise_variance, ensemble_size=ensemble_size)}


def summarise(per_seed: list[dict]) -> dict:
    """Mean ± s.e. over seeds of every scalar score."""
    out = {}

    def ms(vals):
        v = np.asarray(vals, float)
        return [float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan")]

    for key in per_seed[0]:
        if isinstance(per_seed[0][key], dict):
            out[key] = {k: ms([r[key][k] for r in per_seed]) for k in per_seed[0][key] if k != "pit"}
            out[key]["pit"] = np.mean([r[key]["pit"] for r in per_seed], axis=0).tolist()
        else:
            out[key] = ms([r[key] for r in per_seed])
    return out


def table(summary: dict) -> str:
    lines = ["| quantity | RMSE | ±1σ | ±2σ | spread/skill | CRPS | gust ±2σ | gust spread/skill |",
             "|---|---|---|---|---|---|---|---|"]
    for q in QUANTITIES:
        a, g = summary[q], summary[f"gust_{q}"]
        scale = 180 / math.pi if q == "alpha" else 1.0
        name = f"{q}{' (°)' if q == 'alpha' else ''}"
        lines.append(f"| {name} | {a['rmse'][0] * scale:.4g} ± {a['rmse'][1] * scale:.2g} | "
                     f"{100 * a['coverage_1sigma'][0]:.1f} ± {100 * a['coverage_1sigma'][1]:.1f} % | "
                     f"{100 * a['coverage_2sigma'][0]:.1f} ± {100 * a['coverage_2sigma'][1]:.1f} % | "
                     f"{a['spread_skill'][0]:.3f} ± {a['spread_skill'][1]:.3f} | {a['crps'][0] * scale:.4g} | "
                     f"{100 * g['coverage_2sigma'][0]:.1f} % | {g['spread_skill'][0]:.3f} |")
    med = summary["gust_alpha_median_abs_deg"]
    lines.append(f"\ndropped {100 * summary['dropped_share'][0]:.3f} % of readings; collapsed cycles "
                 f"{summary['collapsed'][0]:.0f}; gust-window median |α error| {med[0]:.2f} ± {med[1]:.2f}°")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, default=Path(SHIPPED_MODEL))
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--split", choices=("validation", "test"), default="validation")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--ensemble", type=int, default=200)
    p.add_argument("--noise-variance", type=float, default=1e-4)
    p.add_argument("--max-cases", type=int, default=None)
    p.add_argument("--set", action="append", default=[], help="EstimatorSettings field=JSON value")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    card = json.loads((a.model / "card.json").read_text())
    data = a.data or Path(card["dataset"]["path"])
    ids = list(card["split"][a.split])[:a.max_cases]
    over = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        over[k] = json.loads(v) if v[:1] in "0123456789-[{tfn." else v
    t0 = time.perf_counter()
    res = evaluate(a.model, data, ids, a.seeds, a.noise_variance, a.ensemble, **over)
    print(f"{a.split}: {len(ids)} cases × seeds {a.seeds}, settings {over} ({time.perf_counter() - t0:.0f} s)")
    print(table(res["summary"]))
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
