"""Runnable API examples (a test runs them against a no-data control, so the README cannot rot).

:func:`pressure_only_example` is a twin experiment in the latent space of Xavier-initialised
networks of the paper's architecture (:func:`untrained_model`: ``build_networks`` of
``PAPER_ARCHITECTURE``, the trainable path): a truth trajectory ξ_k from the neural-ODE step, measurements
y_k = Ĉp(ξ_k) + η, the stochastic EnKF with the paper's settings (M = 200, initial bias 0.01
and variance 1e−4, Σ_y = 1e−4 I), then C_L ±2σ and the observability of the last ensemble.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from . import observability as obsy
from .fastpath import DenseStack, latent_dynamics, pressure_observation
from .filters import EnKF, Variant
from .models import HMM, InitialEnsemble
from .networks import LOADS_OUTPUTS, PAPER_ARCHITECTURE, NeuralODEStep, build_networks, pressure_head
from .summaries import summarize


@dataclass(frozen=True)
class UntrainedModel:
    """The networks of an architecture before training, with the names a trained model
    (:class:`~estimator_fmu.artifact.TrainedModel`) gives the fast path and the observability
    tools: ``forecast`` (f_W), ``loads``, ``vorticity`` (the decoder), ``pressure``, ``n``."""

    forecast: NeuralODEStep
    loads: nn.Sequential
    vorticity: nn.Sequential
    n: int
    field_shape: tuple[int, int]

    @property
    def pressure(self) -> nn.Sequential:
        return pressure_head(self.loads)


def untrained_model(arch: dict = PAPER_ARCHITECTURE, seed: int = 0, dt: float = 0.024, method: str = "rk4",
                    dtype: torch.dtype = torch.float32, rhs_scale: float = 1.0) -> UntrainedModel:
    """:func:`~estimator_fmu.networks.build_networks` of ``arch`` (Xavier weights, zero biases,
    seeded without touching torch's global random state). ``rhs_scale`` multiplies the forecast
    right-hand side's output layer (a random tanh MLP makes a fast, arbitrary vector field; a
    smaller scale gives gentler dynamics)."""
    nets = build_networks(arch, seed=seed)
    with torch.no_grad():
        nets["rhs"][-1].weight.mul_(rhs_scale)
    model = UntrainedModel(NeuralODEStep(nets["rhs"], dt, method), nets["loads"], nets["decoder"],
                           int(arch["latent_dim"]), tuple(int(v) for v in arch["field_shape"]))
    for m in (model.forecast, model.loads, model.vorticity):
        m.to(dtype).eval().requires_grad_(False)
    return model


def pressure_only_example(cycles: int = 50, M: int = 200, seed: int = 0, missing: bool = False) -> dict:
    """Assimilate ``cycles`` pressure measurements; returns errors, spread and ranks.

    ``missing=True`` is the no-data control: the same truth and seed with every measurement
    missing (NaN), so the filter only forecasts."""
    rng = np.random.default_rng(seed)
    model = untrained_model(seed=seed, rhs_scale=0.3)  # networks with the paper's shapes
    dyn = latent_dynamics(model, Q=1e-6, dtype=np.float64)  # f_W: RK4 step, numpy path
    obs = pressure_observation(model, variance=1e-4, dtype=np.float64)  # h = Cp head

    xi0 = 0.5 * rng.standard_normal(model.n)  # true initial latent state
    xi_true, truth, ys = xi0, [], []
    for _ in range(cycles):
        xi_true = dyn.f(xi_true[None], 0.0)[0].copy()
        truth.append(xi_true)
        ys.append(obs.h(xi_true[None])[0] + 1e-2 * rng.standard_normal(obs.d))
    if missing:
        ys = [np.full(obs.d, np.nan) for _ in ys]
    # initial ensemble: true initial latent + bias 0.01, variance 1e-4 (paper §3.1)
    hmm = HMM(dyn, obs, InitialEnsemble(xi0 + 0.01, 1e-4), dt=model.forecast.dt)
    enkf = EnKF(variant=Variant.AUTO, inflation=1.0)
    res = enkf.assimilate(hmm, ys, M, rng, keep_ensembles=True)

    # posterior C_L mean and ±2σ band at the last cycle, one batched pass
    loads = DenseStack(model.loads, np.float64, M)
    cl = summarize(res.ensembles[-1], lambda E: loads(E)[:, LOADS_OUTPUTS["CL"]].copy())

    # observability at the last cycle: CasADi Jacobians of the pressure head
    jac = obsy.CasadiJacobian.from_torch(model.loads, rows=LOADS_OUTPUTS["cp"])
    rep = obsy.analyse(res.ensembles[-1], jac, obs.R)
    err = np.linalg.norm(res.mean[1:] - np.array(truth), axis=1)
    # error of the measured quantity: Ĉp of the posterior mean against Ĉp of the truth
    cp_err = np.linalg.norm(obs.h(res.mean[1:]).copy() - obs.h(np.array(truth)), axis=1)
    return {"error_first": float(err[0]), "error_last": float(err[-1]), "error_mean": float(err.mean()),
            "cp_error_last": float(cp_err[-1]), "cp_error_mean": float(cp_err.mean()),
            "spread_last": float(np.linalg.norm(res.std[-1])),
            "CL_mean": float(cl.mean[0]), "CL_band": (float(cl.lower[0]), float(cl.upper[0])),
            "r_state": rep.r_state, "r_obs": rep.r_obs, "cycles": cycles}
