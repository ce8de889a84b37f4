"""Estimator benchmark: one forecast–analysis cycle and the ensemble-space update.

``run() -> dict`` (called by ``bench/run.py``). Single-threaded (BLAS via threadpoolctl when
available, torch via ``set_num_threads(1)``). Every figure is the median of repeated timings
and is reported next to a plain PyTorch implementation timed in the same run.

1. cycle: M = 200, n = 10, d = 11; forecast = RK4 step of the neural-ODE MLP
   (10→128→256→128→10, tanh) + process noise, observation = pressure head
   (10→64→64→32→11), stochastic EnKF analysis (sEnKF, d ≤ M). Goal ≤ 1.0 ms.
2. ES update: d = 2·10⁴, M = 200, n = 10 (observed ensemble given). Goal ≤ 30 ms.
"""

from __future__ import annotations

import contextlib
import math
import time

import numpy as np
import torch

from estimator_fmu import EnKF, Observation, Perturbations, Variant, fastpath
from estimator_fmu.examples import untrained_model
from estimator_fmu.fastpath import latent_dynamics, pressure_observation

M, N, D_SMALL, D_LARGE = 200, 10, 11, 20_000


def _single_thread():
    torch.set_num_threads(1)
    try:
        from threadpoolctl import threadpool_limits
        return threadpool_limits(limits=1)
    except ImportError:  # OMP_NUM_THREADS=1 is exported by the Makefile
        return contextlib.nullcontext()


def _median_ms(fn, repeats: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


# ------------------------------------------------------------------------ plain torch
def _torch_cycle(model, E, y, q_std, r_var, gen):
    """Straightforward torch: forecast, pressure head, whitened sEnKF gain, update."""
    with torch.no_grad():
        Ef = model.forecast(E) + q_std * torch.randn(E.shape, generator=gen)
        Y = model.pressure(Ef)
        Mm = Ef.shape[0]
        A = (Ef - Ef.mean(0)) / math.sqrt(Mm - 1)
        rinv = 1.0 / math.sqrt(r_var)
        B = (Y - Y.mean(0)) / math.sqrt(Mm - 1) * rinv
        S = B.T @ B + torch.eye(Y.shape[1])
        K = (A.T @ B @ torch.linalg.inv(S)) * rinv
        eta = math.sqrt(r_var) * torch.randn(Y.shape, generator=gen)
        return Ef + (y - Y - eta) @ K.T


def _torch_es_update(E, Y, y, r_var, gen):
    """Straightforward torch ES-EnKF (Woodbury): M × M inverse, perturbations in R^d."""
    with torch.no_grad():
        Mm = E.shape[0]
        A = (E - E.mean(0)) / math.sqrt(Mm - 1)
        rinv = 1.0 / math.sqrt(r_var)
        B = (Y - Y.mean(0)) / math.sqrt(Mm - 1) * rinv  # (M, d) = paper's Bᵀ
        G = torch.eye(Mm) + B @ B.T
        eta = torch.randn(Y.shape, generator=gen)
        T = (y - Y) * rinv - eta
        return E + (T @ B.T) @ torch.linalg.solve(G, A)


def run() -> dict:
    with _single_thread():
        return _run()


def _run() -> dict:
    out: dict = {"threads": 1, "M": M}
    model = untrained_model(seed=0, rhs_scale=0.3)  # the paper's shapes (cost only)
    rng = np.random.default_rng(0)
    E0 = (0.5 * rng.standard_normal((M, N))).astype(np.float32)
    y = pressure_observation(model).h(E0[:1])[0].copy()
    q, r = 1e-6, 1e-4

    cycle = {"n": N, "d": D_SMALL, "goal_ms": 1.0}
    for name, dt in (("fast_float32_ms", np.float32), ("fast_float64_ms", np.float64)):
        dyn = latent_dynamics(model, Q=q, dtype=dt, M_max=M)
        obs = pressure_observation(model, variance=r, dtype=dt, M_max=M)
        enkf = EnKF(variant=Variant.SENKF, dtype=dt)
        E = E0.astype(dt)
        yy = y.astype(dt)

        def one_cycle(enkf=enkf, dyn=dyn, obs=obs, E=E, yy=yy):
            Ef = enkf.forecast(E, 0.0, dyn, rng, 1)
            return enkf.analysis(Ef, yy, obs, rng, 1)[0]

        cycle[name] = _median_ms(one_cycle, 400)
        cycle[name.replace("_ms", "_backend")] = dyn.f.g.backend  # the one auto picked on this machine
    # the float64 cycle with each matrix-product backend fixed (the auto pick's evidence)
    for backend in fastpath.BACKENDS:
        dyn = latent_dynamics(model, Q=q, dtype=np.float64, M_max=M, backend=backend)
        obs = pressure_observation(model, variance=r, dtype=np.float64, M_max=M, backend=backend)
        enkf = EnKF(variant=Variant.SENKF, dtype=np.float64)
        E, yy = E0.astype(np.float64), y.astype(np.float64)
        cycle[f"fast_float64_{backend}_ms"] = _median_ms(
            lambda enkf=enkf, dyn=dyn, obs=obs, E=E, yy=yy: enkf.analysis(enkf.forecast(E, 0.0, dyn, rng, 1), yy,
                                                                       obs, rng, 1)[0], 200)
    gen = torch.Generator().manual_seed(0)
    Et, yt = torch.from_numpy(E0), torch.from_numpy(y)
    cycle["torch_baseline_ms"] = _median_ms(
        lambda: _torch_cycle(model, Et, yt, math.sqrt(q), r, gen), 400)
    # the forecast alone (4 MLP evaluations dominate)
    dyn32 = latent_dynamics(model, dtype=np.float32, M_max=M)
    cycle["fast_forecast_only_float32_ms"] = _median_ms(lambda: dyn32.f(E0, 0.0), 400)
    cycle["ratio_baseline_over_fast_float32"] = (cycle["torch_baseline_ms"]
                                                 / cycle["fast_float32_ms"])
    out["cycle"] = cycle

    es = {"n": N, "d": D_LARGE, "goal_ms": 30.0}
    Yl64 = rng.standard_normal((M, D_LARGE))
    El64 = rng.standard_normal((M, N))
    yl64 = rng.standard_normal(D_LARGE)
    for dt in (np.float32, np.float64):
        Yl, El, yl = Yl64.astype(dt), El64.astype(dt), yl64.astype(dt)
        obs = Observation(lambda _E, Yl=Yl: Yl, D_LARGE, 1e-1)
        for p in Perturbations:
            enkf = EnKF(variant=Variant.ES_ENKF, dtype=dt, perturbations=p)
            key = f"fast_{p.value}_perturbations_{np.dtype(dt).name}_ms"
            es[key] = _median_ms(lambda enkf=enkf, obs=obs, El=El, yl=yl:
                                 enkf.analysis(El, yl, obs, rng, 1), 30, warmup=3)
    Et, Yt, yt = (torch.from_numpy(a.astype(np.float32)) for a in (El64, Yl64, yl64))
    es["torch_baseline_float32_ms"] = _median_ms(
        lambda: _torch_es_update(Et, Yt, yt, 1e-1, gen), 30, warmup=3)
    es["ratio_baseline_over_fast_ensemble_float32"] = (
        es["torch_baseline_float32_ms"] / es["fast_ensemble_perturbations_float32_ms"])
    out["es_update"] = es
    return out


if __name__ == "__main__":
    import json
    print(json.dumps(run(), indent=2))
