"""The loads head's representation error on the validation split (issue 25 §1) and how a card gets it.

For each output q ∈ {C_L, C_D, α, α̇}: :func:`loads_variance` = mean over the validation snapshots of
(L_q(E(ω, α̃, α̃̇)) − q_true)², physical units² — the error of the head at the *encoded truth*, which
no filter can remove; :func:`filter_residual` = the part of the filter's own error on validation that
its ensemble spread does not hold (RMSE² − mean σ²_ens). The estimator adds the card's
``loads_variance`` to the ensemble variance of q when it reports σ (``EstimatorSettings.predictive_error``),
as it adds ``cp_variance`` to the sensor noise in Σ_y. On the shipped v2 the encoded-truth error is
smaller than the filter's unexplained error (docs/estimator-verification.md), so its card holds the
filter residual, with the encoded-truth values beside it (``loads_variance_encoded``).

``python -m training.train.calibration --model models/latentgust-cpu-v3 [--data DIR] [--write]``
measures it on the card's ``split.validation`` and (``--write``) stores it in the card's
``observation_error`` block, beside ``cp_variance``. ``--catalogue STRIDE --write`` writes the recovery
catalogue (:mod:`estimator_fmu.recovery`) from the card's ``split.train``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

QUANTITIES = {"C_L": ("CL", "cl"), "C_D": ("CD", "cd"), "alpha": ("alpha", "alpha"),
              "alpha_dot": ("alphadot", "alpha_dot")}


def case_errors(model, vorticity: np.ndarray, loads: dict[str, np.ndarray], chunk: int = 50) -> dict[str, np.ndarray]:
    """Per snapshot, the head's error L_q(E(truth)) − q_true (physical) of one case: ``vorticity`` (S, ny, nx)
    physical, ``loads`` q → (S,) truth (α, α̇ feed the encoder when the model has kinematics)."""
    import torch

    from estimator_fmu.networks import LOADS_OUTPUTS

    S = vorticity.shape[0]
    for q in QUANTITIES:
        if np.shape(loads[q]) != (S,):
            raise ValueError(f"loads[{q!r}] has shape {np.shape(loads[q])}, expected ({S},) (one per snapshot)")
    outs = []
    with torch.no_grad():
        for a in range(0, S, chunk):
            c = slice(a, a + chunk)
            outs.append(model.loads(model.encode_truth(vorticity[c], loads["alpha"][c], loads["alpha_dot"][c]))
                        .double().numpy())
    L = np.concatenate(outs)
    return {q: np.asarray(model.denormalise(norm, L[:, LOADS_OUTPUTS[head]][:, 0]), float) - np.asarray(loads[q], float)
            for q, (head, norm) in QUANTITIES.items()}


def loads_variance(model, data: Path, ids: list[str]) -> dict:
    """The observation_error entries: ``loads_variance`` (q → mean squared error over all snapshots of the
    cases ``ids`` of ``data``/cases) with its units, split and definition."""
    from solver_fmu.io import load_result

    if not ids:
        raise ValueError("ids: no cases to measure the representation error on")
    sq = {q: 0.0 for q in QUANTITIES}
    n = 0
    for cid in ids:
        r = load_result(Path(data) / "cases" / f"{cid}.nc")
        truth = {"C_L": r.cl, "C_D": r.cd, "alpha": r.alpha, "alpha_dot": r.alpha_dot}
        err = case_errors(model, np.asarray(r.vorticity, np.float32),
                          {q: np.asarray(v, float) for q, v in truth.items()})
        for q in QUANTITIES:
            sq[q] += float(np.sum(err[q] ** 2))
        n += err["C_L"].size
    block = loads_block({q: sq[q] / n for q in QUANTITIES}, len(ids))
    block.update(loads_n_snapshots=n, loads_source="training.train.calibration.loads_variance")
    return block


def loads_block(variance: dict[str, float], n_cases: int) -> dict:
    return {"loads_variance": variance,
            "loads_units": "physical: C_L, C_D (1), alpha (rad^2), alpha_dot ((rad U_inf/c)^2)",
            "loads_split": "validation", "loads_n_cases": n_cases,
            "loads_definition": "per output: mean over the validation snapshots of (loads_head(encoder(truth)) - "
                                "truth)^2; the estimator adds it to the ensemble variance of that output"}


def from_metrics(card: dict) -> dict:
    """The same block from the card's stored validation metrics (``metrics.validation.<q>_rmse``, which
    the training pipeline measures with this definition: the loads head at the encoded truth)."""
    v = card["metrics"]["validation"]
    keys = {"C_L": "cl_rmse", "C_D": "cd_rmse", "alpha": "alpha_rmse", "alpha_dot": "alpha_dot_rmse"}
    block = loads_block({q: float(v[k]) ** 2 for q, k in keys.items()}, int(v["n_cases"]))
    block["loads_source"] = "metrics.validation (training pipeline)"
    return block


def filter_residual(libeval: dict) -> dict:
    """The block from a validation run of ``orchestration.experiments.libeval`` (its JSON, settings
    without ``predictive_error``): per output, the mean over seeds of RMSE² − mean σ²_ens = RMSE²(1 − r²),
    r the spread–skill ratio — the variance of the filter's error that its ensemble spread does not
    hold. Added to σ²_ens it makes the pooled spread–skill ratio 1 on validation."""
    if libeval["settings"].get("predictive_error", True):
        raise ValueError("libeval: run with --set predictive_error=false (the spread must be the ensemble's)")
    var = {q: float(np.mean([max(0.0, s[q]["rmse"] ** 2 * (1.0 - s[q]["spread_skill"] ** 2))
                             for s in libeval["per_seed"]])) for q in QUANTITIES}
    block = loads_block(var, len(libeval["cases"]))
    block.update(loads_source="orchestration.experiments.libeval on the validation split, seeds "
                              f"{libeval['seeds']}, settings {libeval['settings']}",
                 loads_definition="per output: pooled over the validation cycles of the filter runs, mean (mean - "
                                  "truth)^2 minus mean ensemble variance (>= 0); the estimator adds it to the "
                                  "ensemble variance of that output")
    return block


def isotropic_process_noise(process_noise: dict) -> dict:
    """The card's ``process_noise`` with the filter's Q made isotropic: Q = (tr Q̂ / n)·I, Q̂ the residual
    covariance the training estimated (kept as ``Q_estimated``; idempotent: a block that has it starts
    from it). Chosen on the validation split for v3: the estimated Q's correlations cost the filter α
    (docs/journal/2026-12-15-estimator-verification.md)."""
    est = np.asarray(process_noise.get("Q_estimated", process_noise["Q"]), float)
    if est.ndim != 2 or est.shape[0] != est.shape[1] or not np.all(np.isfinite(est)):
        raise ValueError(f"process_noise.Q: shape {est.shape}, expected a finite square matrix")
    n = est.shape[0]
    q = float(np.trace(est)) / n
    out = dict(process_noise)
    out.update(Q_estimated=est.tolist(), Q=(q * np.eye(n)).tolist(),
               Q_rule="isotropic, the trace of Q_estimated: Q = tr(Q_estimated)/n * I (chosen on the validation split)")
    return out


def edit_card(folder: Path, edit) -> dict:
    """Apply ``edit(card)`` (in place) to the model's card.json and write it back atomically in the
    card's own layout (key order kept, indent 1); returns the new card."""
    from solver_fmu.files import atomic_path

    path = Path(folder) / "card.json"
    card = json.loads(path.read_text())
    edit(card)
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(card, indent=1, allow_nan=False) + "\n")
    return card


def add_to_card(folder: Path, block: dict) -> dict:
    """Write ``block`` into the card's observation_error (:func:`edit_card`); returns the new card."""
    return edit_card(folder, lambda card: card.setdefault("observation_error", {}).update(block))


def catalogue_states(model, data: Path, ids: list[str], stride: int) -> np.ndarray:
    """(N, n) float32: the encoder on every ``stride``-th snapshot of the cases ``ids`` (their true
    vorticity and kinematics), in case order then time order; :func:`write_catalogue` stores them as
    float16 (3 digits: a target for a move, which the filter refines)."""
    from solver_fmu.io import load_result

    if stride < 1:
        raise ValueError(f"stride {stride}: expected a positive integer")
    out = []
    for cid in ids:
        r = load_result(Path(data) / "cases" / f"{cid}.nc")
        xi = model.encode_truth(np.asarray(r.vorticity, np.float32)[::stride], r.alpha[::stride], r.alpha_dot[::stride])
        out.append(xi.numpy())
    return np.concatenate(out)


def write_catalogue(folder: Path, xi: np.ndarray, stride: int, n_cases: int) -> dict:
    """Write ``xi`` as the model's recovery catalogue (``estimator_fmu.recovery.FILE``, atomically), then
    its block into the card (:func:`edit_card`); returns the block."""
    import hashlib

    from safetensors.numpy import save

    from estimator_fmu.recovery import FILE
    from solver_fmu.files import atomic_path

    data = save({"xi": np.ascontiguousarray(xi, np.float16)})
    with atomic_path(Path(folder) / FILE) as tmp:
        Path(tmp).write_bytes(data)
    block = {"file": FILE, "sha256": hashlib.sha256(data).hexdigest(), "n_states": int(xi.shape[0]),
             "split": "train", "n_cases": int(n_cases), "stride": int(stride),
             "definition": "the encoder on every stride-th snapshot of each training case (true vorticity and "
                           "kinematics), float16; estimator_fmu.recovery moves an ensemble lost for good to "
                           "the mean of the states that fit the reading best",
             "source": "training.train.calibration --catalogue"}
    edit_card(folder, lambda card: card.__setitem__("recovery_catalogue", block))
    return block


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--data", type=Path, default=None, help="dataset folder (default: the card's dataset.path)")
    p.add_argument("--write", action="store_true", help="store the result in the card")
    p.add_argument("--from-metrics", action="store_true", help="take it from the card's stored validation metrics "
                   "instead of measuring (no dataset needed)")
    p.add_argument("--isotropic-q", action="store_true", help="make the card's process noise isotropic with "
                   "the trace of the estimated one (isotropic_process_noise; with --write) and stop")
    p.add_argument("--from-libeval", type=Path, default=None, help="the filter's residual variance from a libeval "
                   "JSON of the validation split (filter_residual); the encoded-truth error is kept as "
                   "loads_variance_encoded")
    p.add_argument("--catalogue", type=int, default=None, metavar="STRIDE", help="write the recovery catalogue: "
                   "the training split's encoded snapshots, every STRIDE-th (catalogue_states; with --write)")
    a = p.parse_args(argv)
    if a.catalogue is not None:
        from estimator_fmu.artifact import load_model

        model = load_model(a.model)
        ids = list(model.card["split"]["train"])
        xi = catalogue_states(model, a.data or Path(model.card["dataset"]["path"]), ids, a.catalogue)
        print(f"{xi.shape[0]} states of {len(ids)} training cases (stride {a.catalogue})")
        if a.write:
            write_catalogue(a.model, xi, a.catalogue, len(ids))
            print(f"written to {a.model}")
        return 0
    if a.isotropic_q:
        block = isotropic_process_noise(json.loads((a.model / "card.json").read_text())["process_noise"])
        print(json.dumps({k: v for k, v in block.items() if k not in ("Q", "Q_estimated")}, indent=1))
        if a.write:
            edit_card(a.model, lambda card: card.__setitem__("process_noise", block))
            print(f"written to {a.model / 'card.json'}")
        return 0
    from estimator_fmu.artifact import load_model

    model = load_model(a.model)
    data = a.data or Path(model.card["dataset"]["path"])
    block = (from_metrics(model.card) if a.from_metrics
             else loads_variance(model, data, list(model.card["split"]["validation"])))
    if a.from_libeval is not None:
        enc = block["loads_variance"]
        block = filter_residual(json.loads(a.from_libeval.read_text()))
        block["loads_variance_encoded"] = enc
    print(json.dumps(block, indent=1))
    if a.write:
        add_to_card(a.model, block)
        print(f"written to {a.model / 'card.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
