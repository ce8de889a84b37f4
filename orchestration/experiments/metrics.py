"""Metrics over every test-split case (the model card's ``split.test``, read from the card's
``dataset.path`` or ``--data``), each replayed through the estimator FMU by the replay plant,
per configuration: RMSE of C_L, C_D, α, α̇ (pooled over all cycles 1…K of all cases), ε mean
(mean over cases of each case's mean over its snapshots) and worst case (largest case ε), the
share of cycles with the truth inside mean ± 2σ per quantity (pooled), and the cycle time
(median over cases of the per-cycle wall time, FMI included); the calibration (issue 25,
``orchestration.scores``): ±1σ coverage, spread–skill ratio, CRPS and the PIT (rank) histogram
(figure ``DIR/metrics/rank_histogram.png``), pooled and over the gust window [t_LE, t_LE + 0.5],
the per-case median |α error| there, and the readings the estimator dropped. One filter seed per
run (``--filter-seed``); the issue's numbers are the mean ± s.e. over runs with seeds 0–3.
Writes ``DIR/metrics.md`` and ``DIR/metrics.json``; per-case records are cached in
``DIR/metrics/cache``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..scores import add, finish, gust_window, sums
from .common import Output, PrerequisiteMissingError, Settings, _jsonable, key_of
from .runs import QUANTITIES

NAME = "metrics"
#: configuration → estimator-case overrides (pressure only; the noise variances of experiment 5)
CONFIGS = {"pressure, σ² = 1e-4": {"noise_variance": 1e-4}, "pressure, σ² = 1e-2": {"noise_variance": 1e-2},
           "pressure, σ² = 1e-1": {"noise_variance": 1e-1}}
#: issue 25's goals (coverage in [90, 99] %, spread–skill in [0.8, 1.2], α RMSE ≤ 2°) plus the C_L RMSE one
GOALS = {"C_L RMSE ≤ 5 % of its range": ("rmse_C_L_rel_range", (None, 0.05)),
         "α RMSE ≤ 2°": ("rmse_alpha_deg", (None, 2.0)),
         **{f"±2σ coverage {q} in [90, 99] %": (f"coverage_{q}", (0.90, 0.99)) for q in QUANTITIES},
         **{f"spread–skill {q} in [0.8, 1.2]": (f"spread_skill_{q}", (0.8, 1.2)) for q in QUANTITIES}}


def case_record(res) -> dict:
    """What the table needs from one estimated case (cycles 1…K; t = 0 carries no reading)."""
    sl = slice(1, None)
    rec = {"n": int(len(res.t) - 1), "per_step_ms": float(res.timings.get("per_step_ms", float("nan")))}
    win = gust_window(np.asarray(res.t)[sl], float(res.case.t0))
    for q in QUANTITIES:
        m, s, x = (np.asarray(a)[sl] for a in (res.estimate[f"{q}_mean"], res.estimate[f"{q}_std"], res.truth[q]))
        d = m - x
        rec[q] = {"sse": float(np.sum(d**2)), "inside": int(np.sum(np.abs(d) <= 2 * s)),
                  "min": float(np.min(x)), "max": float(np.max(x)), "cal": sums(m, s, x),
                  "cal_gust": sums(m[win], s[win], x[win])}
    da = np.asarray(res.estimate["alpha_mean"])[sl][win] - np.asarray(res.truth["alpha"])[sl][win]
    rec["gust_alpha_median_abs"] = float(np.median(np.abs(da))) if win.any() else float("nan")
    rec["n_rejected"] = int(np.sum(res.estimate.get("n_rejected", [0])))
    rec["n_readings"] = int(np.isfinite(np.asarray(res.readings)[sl]).sum())
    rec["collapsed"] = int(np.count_nonzero(np.asarray(res.estimate.get("ensemble_status", [0])) == 1))
    eps = []
    for tf, ef in zip(res.true_fields, res.est_fields, strict=True):
        n = np.linalg.norm(tf)
        if n > 0 and np.isfinite(ef).all():
            eps.append(float(np.linalg.norm(ef - tf) / n))
    rec["epsilon"] = eps
    return rec


def aggregate(records: dict[str, dict]) -> dict:
    """The table's row of one configuration from its per-case records."""
    n = sum(r["n"] for r in records.values())
    row: dict = {"cases": len(records), "cycles": n}
    for q in QUANTITIES:
        row[f"rmse_{q}"] = math.sqrt(sum(r[q]["sse"] for r in records.values()) / n) if n else float("nan")
        row[f"coverage_{q}"] = sum(r[q]["inside"] for r in records.values()) / n if n else float("nan")
    lo = min(r["C_L"]["min"] for r in records.values())
    hi = max(r["C_L"]["max"] for r in records.values())
    row["rmse_C_L_rel_range"] = row["rmse_C_L"] / (hi - lo) if hi > lo else float("nan")
    row["rmse_alpha_deg"] = math.degrees(row["rmse_alpha"])
    for q in QUANTITIES:
        cal, gust = None, None
        for r in records.values():
            cal, gust = add(cal, r[q]["cal"]), add(gust, r[q]["cal_gust"])
        c, g = finish(cal), finish(gust)
        row.update({f"coverage1_{q}": c["coverage_1sigma"], f"spread_skill_{q}": c["spread_skill"],
                    f"crps_{q}": c["crps"], f"pit_{q}": c["pit"], f"gust_coverage1_{q}": g["coverage_1sigma"],
                    f"gust_coverage_{q}": g["coverage_2sigma"], f"gust_spread_skill_{q}": g["spread_skill"],
                    f"gust_crps_{q}": g["crps"], f"gust_rmse_{q}": g["rmse"]})
    med = [r["gust_alpha_median_abs"] for r in records.values() if math.isfinite(r["gust_alpha_median_abs"])]
    row["gust_alpha_median_abs_deg"] = math.degrees(float(np.median(med))) if med else float("nan")
    n_read = sum(r["n_readings"] for r in records.values())
    row["dropped_share"] = sum(r["n_rejected"] for r in records.values()) / n_read if n_read else float("nan")
    row["collapsed_cycles"] = sum(r["collapsed"] for r in records.values())
    per_case = {c: float(np.mean(r["epsilon"])) for c, r in records.items() if r["epsilon"]}
    row["epsilon_mean"] = float(np.mean(list(per_case.values()))) if per_case else float("nan")
    worst = max(per_case, key=per_case.get) if per_case else None
    row["epsilon_worst"] = per_case[worst] if worst else float("nan")
    row["epsilon_worst_case"] = worst
    row["cycle_ms"] = float(np.median([r["per_step_ms"] for r in records.values()]))
    return row


def slug(label: str) -> str:
    """A file-name-safe form of a configuration's label ("pressure, σ² = 1e-4" → "pressure_var1e-4")."""
    return label.replace(", σ² = ", "_var").replace(" ", "_")


def split_cases(settings: Settings, card: dict) -> tuple[Path, list[str]]:
    ids = list(card["split"]["test"])
    data = Path(settings.data) if settings.data is not None else Path(card["dataset"]["path"])
    missing = [c for c in ids if not (data / "cases" / f"{c}.nc").is_file()]
    if missing:
        raise PrerequisiteMissingError(
            f"the test cases {missing[:3]}{'…' if len(missing) > 3 else ''} of the model card are not in {data}/cases "
            f"(the card's dataset.path is {card['dataset']['path']!r}): run `make data`, or pass --data DIR")
    if settings.max_cases is not None:
        ids = ids[:settings.max_cases]
    return data, ids


def run(settings: Settings, out: Output, progress=print) -> dict:
    from ..replay import ReplaySource, replay

    card = settings.require_model()
    data, ids = split_cases(settings, card)
    digest = settings.card_digest()
    est = settings.fmu("Estimator")
    cache = out.cache
    table = {}
    configs = dict(list(CONFIGS.items())[:settings.n_configs])
    for label, over in configs.items():
        over = dict(over, filter_seed=settings.filter_seed)
        records = {}
        for cid in ids:
            path = data / "cases" / f"{cid}.nc"

            def compute(path=path, over=over):
                src = ReplaySource.from_file(path)
                kw = dict(over, ensemble_size=settings.ensemble, field_every=settings.field_every)
                if settings.t_final is not None:
                    kw["t_final"] = min(settings.t_final, src.n_steps * src.dt)
                return case_record(replay(src, est, settings.model, **kw))

            progress(f"  {NAME}: {label}: {cid}")
            key = key_of(card=digest, file=str(path.resolve()), mtime=path.stat().st_mtime_ns, over=over,
                         M=settings.ensemble, every=settings.field_every, t_final=settings.t_final, record=2)
            records[cid] = cache.piece(f"{slug(label)}_s{settings.filter_seed}_{cid}", key, compute)
        table[label] = aggregate(records)
    result = {"model": str(settings.model), "card_digest": digest, "dataset": str(data), "test_cases": ids,
              "configs": configs, "filter_seed": settings.filter_seed, "table": table, "goals": goals(table)}
    rank_histogram(table, out)
    top = out.folder.parent
    from solver_fmu.files import atomic_path, write_json_atomic

    write_json_atomic(top / "metrics.json", _jsonable(result))
    with atomic_path(top / "metrics.md") as tmp:
        Path(tmp).write_text(markdown(result))
    return result


def goals(table: dict) -> dict:
    row = next(iter(table.values()))
    out = {}
    for text, (key, (lo, hi)) in GOALS.items():
        v = row[key]
        out[text] = {"value": v, "holds": bool((lo is None or v >= lo) and (hi is None or v <= hi))}
    return out


def rank_histogram(table: dict, out: Output) -> None:
    """PIT (rank) histogram of each quantity's Gaussian predictive, first configuration: flat = calibrated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label, row = next(iter(table.items()))
    fig, axes = plt.subplots(1, len(QUANTITIES), figsize=(3.2 * len(QUANTITIES), 2.8), sharey=True)
    for ax, q in zip(axes, QUANTITIES, strict=True):
        pit = np.asarray(row[f"pit_{q}"])
        ax.bar((np.arange(pit.size) + 0.5) / pit.size, pit, width=1.0 / pit.size, edgecolor="k")
        ax.axhline(1.0 / pit.size, color="r", lw=1)
        ax.set_title(f"{q}: spread/skill {row[f'spread_skill_{q}']:.2f}", fontsize=9)
        ax.set_xlabel("Φ((truth − mean)/σ)")
    axes[0].set_ylabel("share of cycles")
    fig.suptitle(f"rank (PIT) histograms, test split, {label}", fontsize=10)
    fig.tight_layout()
    out.figure(fig, "rank_histogram")
    plt.close(fig)


def markdown(result: dict) -> str:
    lines = [f"# Metrics over the test split ({len(result['test_cases'])} cases)\n",
             f"Model `{result['model']}` (card {result['card_digest']}), dataset `{result['dataset']}`; every case "
             "replayed through the estimator FMU (replay plant). RMSE and coverage pooled over all cycles; ε per case "
             "= mean over its snapshots.\n",
             "| configuration | C_L RMSE (% range) | C_D RMSE | α RMSE (°) | α̇ RMSE | ε mean | ε worst (case) | "
             "±2σ coverage C_L / C_D / α / α̇ | cycle (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    for label, r in result["table"].items():
        cov = " / ".join(f"{100 * r[f'coverage_{q}']:.0f} %" for q in QUANTITIES)
        lines.append(f"| {label} | {r['rmse_C_L']:.4f} ({100 * r['rmse_C_L_rel_range']:.1f} %) | {r['rmse_C_D']:.4f} | "
                     f"{r['rmse_alpha_deg']:.2f} | {r['rmse_alpha_dot']:.4f} | {r['epsilon_mean']:.3f} | "
                     f"{r['epsilon_worst']:.3f} ({r['epsilon_worst_case']}) | {cov} | {r['cycle_ms']:.2f} |")
    lines += ["", "| configuration | ±1σ coverage C_L / C_D / α / α̇ | spread–skill | CRPS | gust window: ±2σ "
              "coverage | gust spread–skill | gust median abs α error (°) | readings dropped |",
              "|---|---|---|---|---|---|---|---|"]

    def per_q(r, key, fmt="{:.2f}"):
        return " / ".join(fmt.format(r[f"{key}_{q}"]) for q in QUANTITIES)

    for label, r in result["table"].items():
        lines.append(f"| {label} | {per_q(r, 'coverage1', '{:.0%}')} | {per_q(r, 'spread_skill')} | "
                     f"{per_q(r, 'crps', '{:.3g}')} | {per_q(r, 'gust_coverage', '{:.0%}')} | "
                     f"{per_q(r, 'gust_spread_skill')} | {r['gust_alpha_median_abs_deg']:.2f} | "
                     f"{100 * r['dropped_share']:.3f} % |")
    lines += ["", "Goals (first configuration): " + "; ".join(
        f"{k}: {'holds' if v['holds'] else 'MISSED'} ({v['value']:.4g})" for k, v in result["goals"].items())]
    return "\n".join(lines) + "\n"


def load(path: Path) -> dict:
    return json.loads(Path(path).read_text())
