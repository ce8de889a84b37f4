"""CasADi Jacobians vs autograd vs finite differences; observability closed forms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu import Covariance
from estimator_fmu import observability as obsy
from estimator_fmu.artifact import load_model
from estimator_fmu.examples import pressure_only_example
from estimator_fmu.networks import LOADS_OUTPUTS

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture(scope="module")
def model64():
    """The tiny fixture model (latent n = 4) in float64."""
    model = load_model(FIXTURE)
    for net in model.modules().values():
        net.double()
    return model


def _dense_part(decoder: torch.nn.Sequential) -> torch.nn.Sequential:
    """The decoder's dense layers (up to the reshape onto the bottleneck grid)."""
    cut = next(i for i, m in enumerate(decoder) if isinstance(m, torch.nn.Unflatten))
    return decoder[:cut]


def _fd(fun, E, eps=1e-6):
    M, n = E.shape
    J = []
    for j in range(n):
        dE = np.zeros_like(E)
        dE[:, j] = eps
        J.append((fun(E + dE) - fun(E - dE)) / (2 * eps))
    return np.stack(J, axis=2)  # (M, d, n)


@pytest.mark.parametrize("which", ["pressure", "loads", "forecast_rk4", "vorticity_dense"])
def test_casadi_jacobian_vs_autograd_vs_fd(model64, which):
    modules = {
        "pressure": (model64.loads, LOADS_OUTPUTS["cp"]),
        "loads": (model64.loads, None),
        "forecast_rk4": (model64.forecast, None),
        "vorticity_dense": (_dense_part(model64.vorticity), None),  # n → 16 → the bottleneck's 2·8·17
    }
    module, rows = modules[which]
    n = model64.n
    E = np.random.default_rng(0).standard_normal((6, n))
    jac = obsy.CasadiJacobian.from_torch(module, rows=rows)
    J_ca = jac(E)
    J_ad = obsy.torch_jacobians(module, E, rows=rows)

    def f(X):
        with torch.no_grad():
            y = module(torch.from_numpy(X)).numpy()
        return y if rows is None else y[:, rows]

    np.testing.assert_allclose(jac.value(E), f(E), atol=1e-12)
    np.testing.assert_allclose(J_ca, J_ad, atol=1e-12)
    np.testing.assert_allclose(J_ca, _fd(f, E), atol=1e-8)
    assert J_ca.shape == (6, jac.d, n)


def test_autograd_jacobian_of_conv_decoder_vs_fd(model64):
    m = model64.vorticity
    E = np.random.default_rng(1).standard_normal((1, model64.n))
    J = obsy.torch_jacobians(m, E)

    def f(X):
        with torch.no_grad():
            return m(torch.from_numpy(X)).reshape(X.shape[0], -1).numpy()

    np.testing.assert_allclose(J, _fd(f, E), atol=1e-7)


# -------------------------------------------------------------- linear model, closed forms
@pytest.fixture(scope="module")
def linear():
    rng = np.random.default_rng(4)
    n, d, M = 4, 6, 60
    H = rng.standard_normal((d, n))
    R = Covariance(rng.uniform(0.1, 1.0, d))
    E = rng.standard_normal((M, n)) @ rng.standard_normal((n, n)) + 1.0
    lin = torch.nn.Sequential(torch.nn.Linear(n, d)).double()
    with torch.no_grad():
        lin[0].weight.copy_(torch.from_numpy(H))
        lin[0].bias.uniform_()
    return H, R, E, lin


def test_linear_closed_forms(linear):
    H, R, E, lin = linear
    M, n = E.shape
    d = H.shape[0]
    jac = obsy.CasadiJacobian.from_torch(lin)
    J = jac(E)
    np.testing.assert_allclose(J, np.broadcast_to(H, (M, d, n)), atol=1e-14)
    Sigma = np.cov(E.T)
    w, V = np.linalg.eigh(Sigma)
    S = (V * np.sqrt(w)) @ V.T  # Σ_x^{1/2}
    np.testing.assert_allclose(obsy.ensemble_cov_sqrt(E), S, atol=1e-12)
    Ri = np.diag(1 / R.variances)
    Rih = np.diag(1 / np.sqrt(R.variances))
    Jw = obsy.whitened_jacobians(J, S, R)
    Cx, Cy = obsy.gramians(Jw)
    np.testing.assert_allclose(Cx, S @ H.T @ Ri @ H @ S, atol=1e-11)
    np.testing.assert_allclose(Cy, Rih @ H @ Sigma @ H.T @ Rih, atol=1e-11)
    # spectra: nonzero eigenvalues of both Gramians = squared singular values of H̃
    U, lam, Vt = obsy.whitened_svd(Jw[0])
    lx, _ = obsy.spectrum(Cx)
    ly, Uy = obsy.spectrum(Cy)
    np.testing.assert_allclose(lx, lam**2, rtol=1e-10)
    np.testing.assert_allclose(ly[:n], lam**2, rtol=1e-10)
    np.testing.assert_allclose(ly[n:], 0, atol=1e-10)
    # observation modes = left singular vectors (up to sign)
    np.testing.assert_allclose(np.abs(np.sum(Uy[:, :n] * U, axis=0)), 1, atol=1e-8)
    # state-correction fraction: Kalman posterior covariance in the whitened rotated frame
    K = Sigma @ H.T @ np.linalg.inv(H @ Sigma @ H.T + R.dense())
    Pa = Sigma - K @ H @ Sigma
    Si = np.linalg.inv(S)
    post = Vt @ Si @ Pa @ Si @ Vt.T  # diag(1/(1+λ²))
    scf = obsy.state_correction_fractions(lam)
    np.testing.assert_allclose(np.diag(post), 1 - scf, atol=1e-10)
    np.testing.assert_allclose(post - np.diag(np.diag(post)), 0, atol=1e-10)
    # ensemble gain = exact gain for a linear observation; sensitivities s_m = cᵀ K u_m
    Y = jac.value(E)
    Kens = obsy.ensemble_gain(E, Y, R)
    np.testing.assert_allclose(Kens, K, atol=1e-10)
    c = np.array([1.0, -2.0, 0.5, 0.0])
    s = obsy.sensitivities(np.tile(c, (M, 1)), Kens, Uy)
    np.testing.assert_allclose(s, c @ K @ Uy, atol=1e-12)
    rep = obsy.analyse(E, jac, R)
    assert rep.r_state == obsy.effective_rank(lam**2) and rep.r_obs <= n


def test_effective_rank_and_fractions():
    assert obsy.effective_rank([10.0, 1.0, 0.01]) == 2
    assert obsy.effective_rank([10.0, 1.0, 0.01], energy=0.9) == 1
    assert obsy.effective_rank([1.0, 1.0, 1.0, 1.0]) == 4
    assert obsy.effective_rank([0.0, 0.0]) == 0
    np.testing.assert_allclose(obsy.state_correction_fractions([0.0, 1.0, 3.0]),
                               [0.0, 0.5, 0.9])
    with pytest.raises(ValueError, match="energy"):
        obsy.effective_rank([1.0], energy=1.5)


def test_runnable_example():
    """The example against its no-data control (same seed and truth, every measurement NaN):
    the assimilated run's error in the measured quantity (Ĉp) is at most half the control's
    (measured 0.35 of it on average, 0.31 at the last cycle), the spread falls below 0.7 of the
    control's (0.55), and the latent error falls too. Pressure alone constrains the latent state
    only partly (11 taps at noise 1e−2 against an initial bias of 0.01 per component): its latent
    error is 0.78 of the control's, on average and at the last cycle (the Xavier-initialised
    networks of ``build_networks``; 0.55 with the former stand-in's weights)."""
    out = pressure_only_example(cycles=30)
    ctrl = pressure_only_example(cycles=30, missing=True)
    assert out["cp_error_mean"] <= 0.5 * ctrl["cp_error_mean"], (out["cp_error_mean"], ctrl["cp_error_mean"])
    assert out["cp_error_last"] <= 0.5 * ctrl["cp_error_last"], (out["cp_error_last"], ctrl["cp_error_last"])
    assert out["error_last"] <= 0.85 * ctrl["error_last"], (out["error_last"], ctrl["error_last"])
    assert out["error_mean"] <= 0.85 * ctrl["error_mean"], (out["error_mean"], ctrl["error_mean"])
    assert out["spread_last"] < 0.7 * ctrl["spread_last"], (out["spread_last"], ctrl["spread_last"])
    assert out["CL_band"][0] <= out["CL_mean"] <= out["CL_band"][1]
    assert 1 <= out["r_obs"] <= 10 and 1 <= out["r_state"] <= 10
