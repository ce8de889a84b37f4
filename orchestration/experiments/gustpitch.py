"""The gust-versus-pitch ambiguity (issue 25 §3): what the pressure sensors can tell apart over the
gust window [t_LE, t_LE + 0.5], t_LE = t₀ + (0 − x₀)/U∞, from the forecast ensembles of the filter.

Per gust-window cycle, with P^{1/2} the ensemble covariance root (symmetric), the pressure head's
Jacobians H_i at the members, H̃ = mean_i Σ_y^{-1/2} H_i P^{1/2} (whitened) and g_α the mean gradient of
the loads head's α output (normalised units), a = P^{1/2} g_α (α's direction in whitened state space):

* ``alpha_removal`` = 1 − aᵀ(I + H̃ᵀH̃)⁻¹a / aᵀa — the share of α's prior variance one cycle of the
  sensors can remove (linear-Gaussian; 0: α unobservable, 1: fully observed);
* ``alpha_gramian_share`` = aᵀ C_ξ a / (aᵀa · λ_max(C_ξ)) with C_ξ = H̃ᵀH̃ — how much of the strongest
  observable direction α's direction holds;
* ``innovation_alpha_cos`` = |δ · H̃â| / (‖δ‖ ‖H̃â‖) with δ = Σ_y^{-1/2}(y − ȳ) the whitened innovation and
  â = a/‖a‖: near 1 the gust's pressure change looks like a pitch change to the sensors, so the gain
  puts it into α (the ambiguity); near 0 they can tell it apart.

``python -m orchestration.experiments.gustpitch --split test --max-cases 15`` prints the medians over
the window's cycles and cases, and the same three outside it for contrast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

from ..scores import gust_window


def cycle_measures(Ef: np.ndarray, y: np.ndarray, jac, grad_alpha, R: np.ndarray) -> dict[str, float]:
    """The three measures of the module docstring for one forecast ensemble ``Ef`` (M, n) and reading
    ``y`` (d,) in network units; ``jac``/``grad_alpha`` CasADi Jacobians of the pressure head and of α."""
    from estimator_fmu.observability import ensemble_cov_sqrt

    S = ensemble_cov_sqrt(Ef)
    Hw = (jac(Ef) / np.sqrt(R)[None, :, None]).mean(axis=0) @ S  # (d, n)
    a = S @ grad_alpha(Ef)[:, 0, :].mean(axis=0)
    aa = float(a @ a)
    C = Hw.T @ Hw
    post = float(a @ np.linalg.solve(np.eye(C.shape[0]) + C, a))
    lam_max = float(np.linalg.eigvalsh(C)[-1])
    delta = (y - jac.value(Ef).mean(axis=0)) / np.sqrt(R)
    ha = Hw @ (a / np.sqrt(aa))
    ok = np.isfinite(delta)
    cos = float(abs(delta[ok] @ ha[ok]) / (np.linalg.norm(delta[ok]) * np.linalg.norm(ha[ok]) + 1e-300))
    return {"alpha_removal": 1.0 - post / aa, "alpha_gramian_share": float(a @ C @ a) / (aa * lam_max),
            "innovation_alpha_cos": cos}


def analyse_case(model, src, ys, settings) -> tuple[list[dict], np.ndarray]:
    """Run the estimator on ``ys`` capturing each forecast ensemble; the measures of every cycle and the
    gust-window mask (cycles 1…K)."""
    from estimator_fmu.fmu.session import OnlineEstimator
    from estimator_fmu.networks import LOADS_OUTPUTS
    from estimator_fmu.observability import CasadiJacobian

    est = OnlineEstimator(model, settings)
    jac = CasadiJacobian.from_torch(model.pressure)
    grad = CasadiJacobian.from_torch(model.loads, rows=LOADS_OUTPUTS["alpha"])
    R = est.hmm.observation.R.variances[:11]
    forecast, captured = est.enkf.forecast, []

    def capture(*a, **kw):
        Ef = forecast(*a, **kw)
        captured.append(Ef)
        return Ef

    est.enkf.forecast = capture
    rows = []
    for y in ys:
        est.step(y)
        yn = np.asarray(model.normalise("cp", y), float)
        rows.append(cycle_measures(captured[-1], yn, jac, grad, R))
    return rows, gust_window(src.t[1:], float(src.params.get("t0", 0.5)))


def main(argv=None) -> int:
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings

    from ..replay import ReplaySource
    from .libeval import readings

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", type=Path, default=Path(SHIPPED_MODEL))
    p.add_argument("--data", type=Path, default=None)
    p.add_argument("--split", choices=("validation", "test"), default="validation")
    p.add_argument("--max-cases", type=int, default=None)
    p.add_argument("--ensemble", type=int, default=200)
    a = p.parse_args(argv)
    model = load_model(a.model)
    data = a.data or Path(model.card["dataset"]["path"])
    inside, outside = [], []
    for cid in list(model.card["split"][a.split])[:a.max_cases]:
        src = ReplaySource.from_file(data / "cases" / f"{cid}.nc")
        settings = EstimatorSettings(ensemble_size=a.ensemble)
        rows, win = analyse_case(model, src, readings(src, model.card, 1e-4), settings)
        inside += [r for r, w in zip(rows, win, strict=True) if w]
        outside += [r for r, w in zip(rows, win, strict=True) if not w]
    out = {part: {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
           for part, rows in (("gust window", inside), ("other cycles", outside)) if rows}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
