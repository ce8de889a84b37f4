"""Statistical equivalence of the native estimator with the Python one over the test split.

Per test case of the model card (``split.test``, read from ``--data``): the recorded Cp of every
cycle k = 1…K through the master's sensor model (noise σ² = 1e−4 in normalised units, sensor
seed 1: the same readings for both), into the Python ``OnlineEstimator`` and the C session
(``estimator_fmu.native.lib``, the FMU's code) with filter seeds 0–3, M = 200, the defaults of
``make run``. Per case and quantity (C_L, C_D, α, α̇): the RMSE of the mean against the truth and
the coverage (share of cycles with the truth inside mean ± 2σ); the native path passes where
|mean_n − mean_p| ≤ 2·√(s²_n/4 + s²_p/4) over the four seeds (issue 26).

``python -m bench.native_equivalence [--model DIR] [--data DIR] [--out results/native_equivalence.json]``
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("C_L", "C_D", "alpha", "alpha_dot")
SEEDS = (0, 1, 2, 3)


def _scores(means, stds, truth) -> dict:
    out = {}
    for q in QUANTITIES:
        d = np.asarray(means[q]) - truth[q]
        out[f"rmse_{q}"] = float(np.sqrt(np.mean(d**2)))
        out[f"coverage_{q}"] = float(np.mean(np.abs(d) <= 2 * np.asarray(stds[q])))
    return out


def run_case(path: Path, model, core, M: int = 200) -> dict:
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
    from orchestration.replay import ReplaySource
    from orchestration.sensors import SensorModel

    src = ReplaySource.from_file(path)
    std = np.sqrt(1e-4) * np.asarray(model.card["normalisation"]["cp"]["std"], float)
    sensors = SensorModel(noise_std=tuple(np.broadcast_to(std, (11,))), seed=1)
    rng = sensors.generator()
    readings = [sensors.read(src.cp[k], rng) for k in range(1, src.n_steps + 1)]
    truth = {q: np.asarray(src.loads[q][1:], float) for q in QUANTITIES}
    rec: dict = {"case": src.name, "cycles": len(readings), "python": [], "native": [], "cpu_s": {}}
    for path_name in ("python", "native"):
        tc = time.process_time()
        for seed in SEEDS:
            means, stds = {q: [] for q in QUANTITIES}, {q: [] for q in QUANTITIES}
            if path_name == "python":
                est = OnlineEstimator(model, EstimatorSettings(ensemble_size=M, seed=seed))
                for y in readings:
                    est.step(y)
                    s = est.summary()
                    for q in QUANTITIES:
                        means[q].append(s[q][0])
                        stds[q].append(s[q][1])
            else:
                est = core.session(ensemble_size=M, seed=seed)
                for y in readings:
                    est.step(y)
                    o = est.outputs()
                    for q in QUANTITIES:
                        means[q].append(o[q][0])
                        stds[q].append(o[q][1])
            rec[path_name].append(_scores(means, stds, truth))
        rec["cpu_s"][path_name] = round(time.process_time() - tc, 1)
    rec["verdict"] = {}
    for key in rec["python"][0]:
        p = np.array([r[key] for r in rec["python"]])
        n = np.array([r[key] for r in rec["native"]])
        bound = 2 * np.sqrt(n.var(ddof=1) / 4 + p.var(ddof=1) / 4)
        rec["verdict"][key] = {"python": float(p.mean()), "native": float(n.mean()),
                               "diff": float(n.mean() - p.mean()), "bound": float(bound),
                               "ok": bool(abs(n.mean() - p.mean()) <= bound)}
    return rec


def run(model: Path = ROOT / SHIPPED_MODEL, data: Path | None = None, cases: int | None = None,
        out: Path | None = None) -> dict:
    from estimator_fmu.artifact import load_model
    from estimator_fmu.native.codegen import compile_library
    from estimator_fmu.native.lib import Core

    model_obj = load_model(model)
    card = model_obj.card
    data = Path(data) if data is not None else ROOT / card["dataset"]["path"]
    names = list(card["split"]["test"])
    paths = [data / "cases" / f"{n}.nc" for n in names]
    present = [p for p in paths if p.is_file()][:cases]
    core = Core(compile_library(model, tempfile.mkdtemp(prefix="native-eq-"), fmi=False))
    report = {"model": model.name, "data": str(data), "test_cases": len(names), "run_cases": len(present),
              "missing": [p.stem for p in paths if not p.is_file()], "seeds": list(SEEDS), "M": 200, "cases": []}
    for p in present:
        print(f"[native-equivalence] {p.stem} ...", flush=True)
        report["cases"].append(run_case(p, model_obj, core))
        if out is not None:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            Path(out).write_text(json.dumps(report, indent=1))
    checks = [v["ok"] for c in report["cases"] for v in c["verdict"].values()]
    report["passed"] = int(sum(checks))
    report["checked"] = len(checks)
    if out is not None:
        Path(out).write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=ROOT / SHIPPED_MODEL)
    ap.add_argument("--data", type=Path, default=None, help="dataset folder (default: the card's dataset.path)")
    ap.add_argument("--cases", type=int, default=None, help="at most this many test cases")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "native_equivalence.json")
    a = ap.parse_args()
    r = run(a.model, a.data, a.cases, a.out)
    print(json.dumps({k: v for k, v in r.items() if k != "cases"}, indent=1))
    for c in r["cases"]:
        bad = [k for k, v in c["verdict"].items() if not v["ok"]]
        print(c["case"], c["cpu_s"], "all within the seed spread" if not bad else f"outside: {bad}")
