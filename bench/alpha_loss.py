"""Why the filter loses α on some cases, and what a recovery from the training catalogue gains.

A study, not a test (docs/journal/2026-12-15-estimator-verification.md, "Where the α error comes
from"). Two parts, both on the card's split, read through the master's sensor model as
``orchestration.experiments.libeval`` does (σ² = 1e−4, M = 200, the defaults):

``diagnose``: per case, what the model itself can do and what the filter does:
  * the α head on the encoded truth, L_α(E(ω, α, α̇)) (the best the latent can hold);
  * the one-step forecast residual ‖f(ξ_k) − ξ_{k+1}‖ on the encoded truth, its RMS;
  * the pressure head's misfit on the encoded truth, max over snapshots of the whitened RMS
    √(mean_j (Ĉp_j − Cp_j)² / Σ_y,j) (Σ_y of the estimator: noise + the card's model error);
  * the filter's α RMSE per seed, and its normalised innovation, NIS = mean_j z_j² with
    z_j the gate's |innovation| / √(var + Σ_y), averaged over the last 2 c/U∞ (a loss that
    the data show: the NIS stays high after the flow has settled).

``analog``: the filter with a prototype recovery. Every ``every`` cycles the reading is compared
with the pressure head on a catalogue of latent states, the training split's encoded snapshots
(every second one). When the catalogue's best state fits the reading ``ratio`` times better than the
ensemble mean does, and the mean's whitened misfit exceeds ``floor``, on ``persist`` checks in a
row, the ensemble is moved (its anomalies kept) to the mean of the ``k`` best catalogue states.

    python -m bench.alpha_loss diagnose --split test --seeds 0 1 2 3 --out results/alpha_loss/test.json
    python -m bench.alpha_loss analog --split test --seeds 0 1 2 3 --out results/alpha_loss/analog-test.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("C_L", "C_D", "alpha", "alpha_dot")
TAIL = 2.0  # c/U∞ at the end of a run over which the NIS is averaged


def encoded_truth(model, result):
    """(S, n) float64: the encoder on the true snapshots and kinematics of one stored case."""
    return model.encode_truth(np.asarray(result.vorticity, np.float32), result.alpha, result.alpha_dot).double().numpy()


def head(model, xi: np.ndarray, name: str) -> np.ndarray:
    """The loads head's rows ``name`` (``networks.LOADS_OUTPUTS``) on ξ (B, n), network units, float64."""
    import torch

    from estimator_fmu.networks import LOADS_OUTPUTS

    with torch.no_grad():
        return model.loads.double()(torch.as_tensor(xi, dtype=torch.float64)).numpy()[:, LOADS_OUTPUTS[name]]


class Catalogue:
    """Latent states of the training split (float32, not the card's float16) with their pressure-head Cp."""

    def __init__(self, model, data: Path, stride: int = 2):
        from estimator_fmu.recovery import catalogue_cp
        from training.train.calibration import catalogue_states

        self.xi = catalogue_states(model, data, list(model.card["split"]["train"]), stride).astype(np.float64)
        self.cp = catalogue_cp(model, self.xi)


class Recovery:
    """The prototype of the module docstring, called after each ``OnlineEstimator.step``: the estimator's
    rule (``estimator_fmu.recovery.Recovery``) with its constants open, on another catalogue, and with
    the ensemble's misfit optionally from the head at the mean state (``members`` False)."""

    def __init__(self, catalogue: Catalogue, every: int = 10, ratio: float = 4.0, floor: float = 0.1,
                 persist: int = 3, k: int = 10, members: bool = True):
        from estimator_fmu import recovery

        self.members = members
        self.rule = recovery.Recovery(catalogue.xi, catalogue.cp, ratio, every=every, floor=floor, persist=persist,
                                      k=k)

    @property
    def shifts(self) -> int:
        return self.rule.total

    def __call__(self, est) -> bool:
        if est.k % self.rule.every:  # the head only on the check's cycles
            return False
        cp = head(est.model, est.E if self.members else est.E.mean(axis=0)[None], "cp")
        target = self.rule.check(est.k, est._last_y, est.hmm.observation.R.variances, cp)
        if target is None:
            return False
        est.E = est.E - est.E.mean(axis=0) + target
        return True


def run_filter(model, src, ys, seed: int, recovery: Recovery | None = None, ratio: float = 0.0) -> dict:
    """Per cycle 1…K: mean and σ of each quantity, the NIS, and the prototype recovery's shifts.
    ``ratio``: the estimator's own recovery (``EstimatorSettings.recovery_ratio``; 0: off, so that
    ``diagnose`` shows the filter without it and ``analog`` the prototype alone)."""
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=200, noise_variance_cp=1e-4, seed=seed,
                                                   recovery_ratio=ratio))
    out = {q: np.zeros((len(ys), 2)) for q in QUANTITIES}
    nis = np.zeros(len(ys))
    for k, y in enumerate(ys):
        est.step(y)
        nis[k] = float(np.nanmean(est.innovation_z ** 2))
        if recovery is not None:
            recovery(est)
        s = est.summary()
        for q in QUANTITIES:
            out[q][k] = s[q]
    out["nis"] = nis
    out["shifts"] = recovery.shifts if recovery else 0
    return out


def _cases(model, data: Path, split: str):
    from orchestration.experiments.libeval import readings
    from orchestration.replay import ReplaySource

    for cid in model.card["split"][split]:
        src = ReplaySource.from_file(data / "cases" / f"{cid}.nc")
        src.vorticity = None
        yield cid, src, readings(src, model.card, 1e-4)


def diagnose(model, data: Path, split: str, seeds) -> list[dict]:
    import torch

    from estimator_fmu.fmu.session import EstimatorSettings, cp_variances
    from solver_fmu.io import load_result

    R = cp_variances(model, EstimatorSettings(noise_variance_cp=1e-4))
    params = json.loads((data / "index.json").read_text())["jobs"]
    rows = []
    for cid, src, ys in _cases(model, data, split):
        r = load_result(data / "cases" / f"{cid}.nc")
        xi = encoded_truth(model, r)
        a_enc = np.asarray(model.denormalise("alpha", head(model, xi, "alpha")[:, 0]))
        with torch.no_grad():
            step = model.forecast.double()(torch.as_tensor(xi[:-1])).numpy()
        cp_true = np.asarray(model.normalise("cp", np.asarray(r.cp)))
        misfit = np.sqrt(np.mean((head(model, xi, "cp") - cp_true) ** 2 / R, axis=1))
        t = src.t[1:]
        tail = t >= t[-1] - TAIL
        per_seed = []
        for seed in seeds:
            f = run_filter(model, src, ys, seed)
            per_seed.append({"alpha_rmse_deg": math.degrees(float(np.sqrt(np.mean((f["alpha"][:, 0]
                                                                                   - src.loads["alpha"][1:]) ** 2)))),
                             "tail_nis": float(np.mean(f["nis"][tail]))})
        rows.append({"case": cid, **{k: float(v) for k, v in params[cid]["params"].items()},
                     "encoded_alpha_rmse_deg": math.degrees(float(np.sqrt(np.mean((a_enc - r.alpha) ** 2)))),
                     "forecast_residual_rms": float(np.sqrt(np.mean(np.sum((step - xi[1:]) ** 2, axis=1)))),
                     "encoded_cp_misfit_max": float(misfit.max()), "seeds": per_seed})
        print(_row(rows[-1]), flush=True)
    return rows


def _row(r: dict) -> str:
    a = " ".join(f"{s['alpha_rmse_deg']:5.2f}" for s in r["seeds"])
    n = " ".join(f"{s['tail_nis']:.3f}" for s in r["seeds"])
    return (f"{r['case']}  Dy {r['Dy']:+.2f} σ {r['sigma']:.3f} K {r['K']:.2f} | "
            f"encoded α {r['encoded_alpha_rmse_deg']:.2f}° residual {r['forecast_residual_rms']:.3f} "
            f"Cp misfit max {r['encoded_cp_misfit_max']:.1f} | "
            f"filter α {a} | tail NIS {n}")


def analog(model, data: Path, split: str, seeds, stride: int = 2, **options) -> dict:
    from orchestration.scores import add, finish, sums

    cat = Catalogue(model, data, stride)
    cases = list(_cases(model, data, split))
    per_seed, shifts = [], {}
    for seed in seeds:
        pooled = {q: None for q in QUANTITIES}
        for cid, src, ys in cases:
            rec = Recovery(cat, **options)
            f = run_filter(model, src, ys, seed, rec)
            shifts[f"{cid}/{seed}"] = rec.shifts
            for q in QUANTITIES:
                pooled[q] = add(pooled[q], sums(f[q][:, 0], f[q][:, 1], src.loads[q][1:]))
        per_seed.append({q: finish(pooled[q]) for q in QUANTITIES})
        print(f"seed {seed}: " + " ".join(f"{q} {_fmt(q, per_seed[-1][q])}" for q in QUANTITIES), flush=True)
    mean = {q: {k: float(np.mean([s[q][k] for s in per_seed])) for k in ("rmse", "coverage_2sigma", "spread_skill")}
            for q in QUANTITIES}
    print("mean:   " + " ".join(f"{q} {_fmt(q, mean[q])}" for q in QUANTITIES))
    print(f"shifts: {sum(shifts.values())} ({', '.join(k for k, v in shifts.items() if v)})")
    return {"options": options, "per_seed": per_seed, "mean": mean, "shifts": shifts,
            "catalogue_states": int(cat.xi.shape[0])}


def _fmt(q: str, s: dict) -> str:
    scale = 180 / math.pi if q == "alpha" else 1.0
    return f"{s['rmse'] * scale:.3f}/{100 * s['coverage_2sigma']:.0f}%/{s['spread_skill']:.2f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("diagnose", "analog"))
    p.add_argument("--model", type=Path, default=ROOT / SHIPPED_MODEL)
    p.add_argument("--data", type=Path, default=ROOT / "data" / "paper")
    p.add_argument("--split", choices=("validation", "test"), default="validation")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--ratio", type=float, default=4.0)
    p.add_argument("--floor", type=float, default=0.1)
    p.add_argument("--persist", type=int, default=3)
    p.add_argument("--k", type=int, default=10)
    p.add_argument("--at-mean", action="store_true", help="the mean's misfit from the head at the mean state")
    p.add_argument("--stride", type=int, default=2, help="catalogue: every STRIDE-th training snapshot")
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    if not (a.data / "index.json").is_file():
        p.error(f"--data {a.data}: no dataset there (make data)")
    from estimator_fmu.artifact import load_model

    model = load_model(a.model)
    if a.what == "diagnose":
        result = {"split": a.split, "seeds": a.seeds, "cases": diagnose(model, a.data, a.split, a.seeds)}
    else:
        result = {"split": a.split, "seeds": a.seeds,
                  **analog(model, a.data, a.split, a.seeds, stride=a.stride, every=a.every, ratio=a.ratio,
                           floor=a.floor, persist=a.persist, k=a.k, members=not a.at_mean)}
    if a.out:
        from solver_fmu.files import write_json_atomic

        write_json_atomic(a.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
