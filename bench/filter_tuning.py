"""Filter settings on a split of the shipped model's dataset (the library filter, which equals the
estimator FMU to 1e-12): α RMSE, C_L RMSE / range, ±2σ coverage, pooled over the split's cases.
Sensors: the dataset Cp plus Gaussian noise of variance 1e−4 in normalised Cp (as the master).

    python -m bench.filter_tuning [validation|test] ['[model_error, Q_scale, inflation]']

Record: docs/cosim.md ("Filter settings on the validation split")."""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
import time

import numpy as np

from estimator_fmu.artifact import load_model
from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
from latentgust_contract.card import SHIPPED_MODEL
from training.dataset import load_dataset

MODEL, DATA = SHIPPED_MODEL, "data/paper"
GRID = list(itertools.product([True, False], [1, 10, 100, 1000], [1.0, 1.05]))


def read_cases(model, split: str) -> list[dict[str, np.ndarray]]:
    ds = load_dataset(DATA)
    return [{q: np.asarray(ds.case(cid)[q].values, float) for q in ("cp", "cl", "alpha")}
            for cid in model.card["split"][split]]


def evaluate(model, cases, model_error: bool, q_scale: float, inflation: float, seed: int = 0) -> dict:
    std = np.asarray(model.card["normalisation"]["cp"]["std"])
    err = {"alpha": [], "cl": [], "in_alpha": [], "in_cl": []}
    for i, c in enumerate(cases):
        rng = np.random.default_rng([seed, i])
        est = OnlineEstimator(model, EstimatorSettings(model_error=model_error, inflation=inflation, seed=seed))
        if q_scale != 1:
            est.hmm = dataclasses.replace(est.hmm, dynamics=dataclasses.replace(est.hmm.dynamics, Q=model.Q * q_scale))
        rows = []
        for k in range(1, c["cp"].shape[0]):
            est.step(c["cp"][k] + np.sqrt(1e-4) * std * rng.standard_normal(std.size))
            o = est.summary()
            rows.append((*o["alpha"], *o["C_L"]))
        a, sa, cl, scl = np.array(rows).T
        da, dc = a - c["alpha"][1:], cl - c["cl"][1:]
        err["alpha"].append(da)
        err["cl"].append(dc / np.ptp(c["cl"]))
        err["in_alpha"].append(np.abs(da) <= 2 * sa)
        err["in_cl"].append(np.abs(dc) <= 2 * scl)
    e = {k: np.concatenate(v) for k, v in err.items()}
    return {"alpha_deg": float(np.degrees(np.sqrt(np.mean(e["alpha"] ** 2)))),
            "cl_rel": float(np.sqrt(np.mean(e["cl"] ** 2))),
            "cov_alpha": float(e["in_alpha"].mean()), "cov_cl": float(e["in_cl"].mean())}


def main(argv: list[str]) -> None:
    model = load_model(MODEL)
    split = argv[0] if argv else "validation"
    cases = read_cases(model, split)
    grid = [tuple(json.loads(argv[1]))] if len(argv) > 1 else GRID
    for me, qs, infl in grid:
        t = time.perf_counter()
        r = evaluate(model, cases, me, qs, infl)
        print(json.dumps({"split": split, "model_error": me, "Q_scale": qs, "inflation": infl,
                          **{k: round(v, 4) for k, v in r.items()}, "s": round(time.perf_counter() - t, 1)}),
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
