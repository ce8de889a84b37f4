"""Metrics over every test-split case (the model card's ``split.test``, read from the card's
``dataset.path`` or ``--data``), each replayed through the estimator FMU by the replay plant,
per configuration: RMSE of C_L, C_D, α, α̇ (pooled over all cycles 1…K of all cases), ε mean
(mean over cases of each case's mean over its snapshots) and worst case (largest case ε), the
share of cycles with the truth inside mean ± 2σ per quantity (pooled), and the cycle time
(median over cases of the per-cycle wall time, FMI included). Writes ``DIR/metrics.md`` and
``DIR/metrics.json``; per-case records are cached in ``DIR/metrics/cache``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .common import Output, PrerequisiteMissingError, Settings, _jsonable, key_of
from .runs import QUANTITIES

NAME = "metrics"
#: configuration → estimator-case overrides (pressure only; the noise variances of experiment 5)
CONFIGS = {"pressure, σ² = 1e-4": {"noise_variance": 1e-4}, "pressure, σ² = 1e-2": {"noise_variance": 1e-2},
           "pressure, σ² = 1e-1": {"noise_variance": 1e-1}}
GOALS = {"C_L RMSE ≤ 5 % of its range": ("rmse_C_L_rel_range", 0.05, "le"),
         "α RMSE ≤ 2°": ("rmse_alpha_deg", 2.0, "le"),
         "coverage C_L ≥ 90 %": ("coverage_C_L", 0.9, "ge"), "coverage α ≥ 90 %": ("coverage_alpha", 0.9, "ge")}


def case_record(res) -> dict:
    """What the table needs from one estimated case (cycles 1…K; t = 0 carries no reading)."""
    sl = slice(1, None)
    rec = {"n": int(len(res.t) - 1), "per_step_ms": float(res.timings.get("per_step_ms", float("nan")))}
    for q in QUANTITIES:
        d = np.asarray(res.estimate[f"{q}_mean"][sl]) - np.asarray(res.truth[q][sl])
        inside = np.abs(d) <= 2 * np.asarray(res.estimate[f"{q}_std"][sl])
        rec[q] = {"sse": float(np.sum(d**2)), "inside": int(np.sum(inside)),
                  "min": float(np.min(res.truth[q][sl])), "max": float(np.max(res.truth[q][sl]))}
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
    for label, over in CONFIGS.items():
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
                         M=settings.ensemble, every=settings.field_every, t_final=settings.t_final)
            records[cid] = cache.piece(f"{slug(label)}_{cid}", key, compute)
        table[label] = aggregate(records)
    result = {"model": str(settings.model), "card_digest": digest, "dataset": str(data), "test_cases": ids,
              "configs": CONFIGS, "table": table, "goals": goals(table)}
    top = out.folder.parent
    from solver_fmu.files import atomic_path, write_json_atomic

    write_json_atomic(top / "metrics.json", _jsonable(result))
    with atomic_path(top / "metrics.md") as tmp:
        Path(tmp).write_text(markdown(result))
    return result


def goals(table: dict) -> dict:
    row = next(iter(table.values()))
    out = {}
    for text, (key, limit, how) in GOALS.items():
        v = row[key]
        out[text] = {"value": v, "holds": bool(v <= limit if how == "le" else v >= limit)}
    return out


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
    lines += ["", "Goals (first configuration): " + "; ".join(
        f"{k}: {'holds' if v['holds'] else 'MISSED'} ({v['value']:.4g})" for k, v in result["goals"].items())]
    return "\n".join(lines) + "\n"


def load(path: Path) -> dict:
    return json.loads(Path(path).read_text())
