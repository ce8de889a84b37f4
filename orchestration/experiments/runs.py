"""Runs the experiments share: a named case co-simulated live (solver FMU → estimator FMU), the
same recorded truth replayed (the replay plant), and the offline observability analysis of a
run (the estimator library re-driven by the run's readings, which reproduces the FMU's
estimates — checked and reported as ``library_vs_fmu``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from latentgust_contract.settings import EstimatorSettings
from latentgust_contract.signals import ESTIMATOR

from ..master import CosimCase, CosimResult
from .common import Settings

QUANTITIES = ("C_L", "C_D", "alpha", "alpha_dot")
#: loads-head slice name of each quantity (estimator_fmu.networks.LOADS_OUTPUTS)
HEAD = {"C_L": "CL", "C_D": "CD", "alpha": "alpha", "alpha_dot": "alphadot"}


def cosim_case(settings: Settings, named, name: str | None = None, gust: bool = True, **kw) -> CosimCase:
    """The :class:`CosimCase` of a ``solver_fmu.cases`` named case under ``settings``."""
    p = named.params
    base = dict(name=name or named.name, K=p.get("K", 0.0), Dy=p["Dy"], sigma=p["sigma"], y0=p["y0"], t0=p["t0"],
                t_final=settings.duration(), start=settings.start, substeps=settings.substeps,
                ensemble_size=settings.ensemble, field_every=settings.field_every)
    if not gust:
        base["solver_parameters"] = {"gust": False}
    base.update(kw)
    return CosimCase(**base)


def live(settings: Settings, case: CosimCase, progress=None) -> CosimResult:
    from ..master import run

    # the master's Python sensor model, not the sensor FMU: the experiments replay these runs through
    # `replay`, which draws the same noise only from the Python model (a replay bypasses the sensor FMU)
    return run(settings.fmu("Solver"), settings.fmu("Estimator"), case, model_path=settings.model, progress=progress,
               sensor_fmu="python")


def replayed(settings: Settings, truth: CosimResult, **overrides) -> CosimResult:
    """The truth of ``truth`` replayed through the estimator FMU with the case changed by
    ``overrides`` (e.g. another noise variance)."""
    from ..replay import ReplaySource, replay

    src = ReplaySource.from_cosim(truth)
    return replay(src, settings.fmu("Estimator"), settings.model, case=replace(truth.case, **overrides))


def settings_of(case: CosimCase, **extra) -> EstimatorSettings:
    """The estimator settings a case sets (the signal table's ``case`` → ``setting`` rows), pressure only
    (``extra``: the other fields, e.g. slices)."""
    kw = {row.setting: getattr(case, row.case) for row in ESTIMATOR if row.case and row.setting}
    kw["process_noise_variance"] = kw["process_noise_variance"] or None  # 0: the card's Q
    return EstimatorSettings(**{**kw, **extra})


def forecast_ensembles(model, res: CosimResult) -> tuple[list[np.ndarray], np.ndarray]:
    """Re-drive the estimator library with ``res``'s readings and settings; returns the forecast
    ensemble E_{k|k−1} of every cycle k = 1…K and the library's C_L means (which equal the FMU's)."""
    from estimator_fmu.fmu.session import OnlineEstimator

    est = OnlineEstimator(model, settings_of(res.case))
    captured: list[np.ndarray] = []
    est.enkf.on_forecast = lambda Ef: captured.append(np.array(Ef, copy=True))
    cl = []
    for y in res.readings[1:]:
        est.step(y)
        cl.append(est.summary()["C_L"][0])
    return captured, np.asarray(cl)


class Observability:
    """The pressure observation's Jacobians (CasADi) and the loads head's gradients for one model."""

    def __init__(self, model, noise_variance: float):
        from estimator_fmu.models import Covariance
        from estimator_fmu.networks import LOADS_OUTPUTS
        from estimator_fmu.observability import CasadiJacobian

        self.model = model
        self.jac = CasadiJacobian.from_torch(model.pressure)
        self.grad = {q: CasadiJacobian.from_torch(model.loads, rows=LOADS_OUTPUTS[HEAD[q]]) for q in QUANTITIES}
        self.R = Covariance(np.full(self.jac.d, float(noise_variance)))

    def report(self, Ef: np.ndarray):
        from estimator_fmu.observability import analyse

        return analyse(Ef, self.jac, self.R)

    def sensitivities(self, Ef: np.ndarray, modes: np.ndarray) -> dict[str, np.ndarray]:
        """s^D_m = E[∇D · K · u_m] for every quantity (normalised units of D per unit whitened…
        per unit normalised Cp along u_m), with K the filter's gain from this forecast ensemble."""
        from estimator_fmu.observability import ensemble_gain, sensitivities

        K = ensemble_gain(Ef, self.jac.value(Ef), self.R)
        return {q: sensitivities(g(Ef)[:, 0, :], K, modes) for q, g in self.grad.items()}

    def correction_fractions(self, Ef: np.ndarray) -> dict[str, np.ndarray]:
        """λ_i² of the whitened Jacobian and scf_i = λ_i²/(λ_i² + 1): from the ensemble's
        observation Gramian (``gramian``) and from the SVD of H̃ at the ensemble mean (``mean``)."""
        from estimator_fmu.observability import (
            ensemble_cov_sqrt,
            state_correction_fractions,
            whitened_jacobians,
            whitened_svd,
        )

        n = self.jac.n
        lam2_g = self.report(Ef).obs_eigenvalues[:n]
        Jw = whitened_jacobians(self.jac(Ef.mean(axis=0)[None]), ensemble_cov_sqrt(Ef), self.R)[0]
        lam = whitened_svd(Jw)[1]
        return {"lambda2_gramian": lam2_g, "scf_gramian": lam2_g / (lam2_g + 1.0),
                "lambda2_mean": lam**2, "scf_mean": state_correction_fractions(lam)}
