"""The estimator FMU's outputs are the library's EnKF on the same inputs and seed (to 1e-12).

The reference is assembled here from the public API (load_model, fastpath, HMM, EnKF.cycle),
independently of the FMU's session module."""

import math

import numpy as np
import pytest

from orchestration.fmi import FMU
from orchestration.master import CP

M, SEED, CYCLES = 40, 11, 12


def _reference(model_path, ys, model_error=True):
    from estimator_fmu import HMM, EnKF, InitialEnsemble, Variant
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fastpath import DenseStack, latent_dynamics, pressure_observation
    from estimator_fmu.networks import LOADS_OUTPUTS

    model = load_model(model_path)
    dyn = latent_dynamics(model, Q=model.Q, dtype=np.float64, M_max=M)
    # Σ_y = sensor noise + the card's pressure-head error (the FMU's default model_error = true)
    R = 1e-4 + (np.asarray(model.card["observation_error"]["cp_variance"], float) if model_error else 0.0)
    obs = pressure_observation(model, variance=R, dtype=np.float64, M_max=M)
    hmm = HMM(dyn, obs, InitialEnsemble(model.xi_eq + 0.01, 1e-4), dt=model.forecast.dt)
    enkf = EnKF(variant=Variant.AUTO, dtype=np.float64)
    rng = np.random.default_rng(SEED)
    E = hmm.initial.sample(rng, M, np.float64)
    loads = DenseStack(model.loads, np.float64, M)
    out = []
    for k, y in enumerate(ys, start=1):
        E, _ = enkf.cycle(E, model.normalise("cp", y), hmm, k, rng)
        L = loads(E)
        cl = model.denormalise("cl", L[:, LOADS_OUTPUTS["CL"]][:, 0])
        alpha = model.denormalise("alpha", L[:, LOADS_OUTPUTS["alpha"]][:, 0])
        cp = model.denormalise("cp", L[:, LOADS_OUTPUTS["cp"]])
        out.append(np.concatenate([[cl.mean(), cl.std(ddof=1), alpha.mean(), alpha.std(ddof=1)], cp.mean(0),
                                   E.mean(0)]))
    return np.array(out), model.n


@pytest.mark.parametrize("model_error", [True, False])
def test_fmu_equals_library_enkf(fmus, model_path, model_error):
    rng = np.random.default_rng(5)
    ys = -0.5 + 0.3 * rng.standard_normal((CYCLES, 11))
    ys[3, [0, 6]] = math.nan  # missing sensors in one cycle
    ys[7, :] = math.nan  # none in another: forecast only
    ref, n = _reference(model_path, ys, model_error)
    names = (["C_L_mean", "C_L_std", "alpha_mean", "alpha_std"] + [f"Cp_mean[{i}]" for i in range(1, 12)]
             + [f"xi_mean[{i}]" for i in range(1, n + 1)])
    rows = []
    with FMU(fmus["estimator"], "e") as e:
        # the gate and the stuck detector off: the reference is the bare EnKF (they are tested in test_bad_reading_fmu)
        e.initialize({"model_path": str(model_path), "ensemble_size": M, "seed": SEED, "model_error": model_error,
                      "innovation_gate": 0.0, "stuck_cycles": 0})
        h = e.real(["model_dt"])[0]
        for k, y in enumerate(ys):
            e.set(dict(zip(CP, y, strict=True)))
            e.do_step(k * h, h)
            rows.append(e.real(names))
    np.testing.assert_allclose(np.array(rows), ref, rtol=0, atol=1e-12)
    assert np.ptp(ref[:, 0]) > 1e-6  # the comparison sees the filter move
