"""Loss terms against hand computations."""

from __future__ import annotations

import numpy as np
import torch

from estimator_fmu.networks import NeuralODEStep
from training.train.losses import forecast_terms, rollout, temporal_smoothness


def test_temporal_loss_equals_a_hand_computation():
    xi = torch.tensor([[0.0, 1.0], [1.0, 1.0], [4.0, 0.0], [9.0, 2.0]])
    # second differences: t=1: (4 - 2 + 0, 0 - 2 + 1) = (2, -1); t=2: (9 - 8 + 1, 2 - 0 + 1) = (2, 3)
    expected = (2**2 + 1**2 + 2**2 + 3**2) / 4
    assert torch.isclose(temporal_smoothness(xi), torch.tensor(expected))
    line = torch.stack([torch.arange(5.0), 3 * torch.arange(5.0) - 1], 1)  # linear in t → 0
    assert temporal_smoothness(line) == 0


def _affine_step(A, b, method="rk4"):
    lin = torch.nn.Linear(A.shape[0], A.shape[0])
    with torch.no_grad():
        lin.weight.copy_(A)
        lin.bias.copy_(b)
    return NeuralODEStep(torch.nn.Sequential(lin), dt=0.5, method=method)


def test_equilibrium_loss_is_zero_for_a_map_with_that_fixed_point():
    A = torch.tensor([[-1.0, 2.0], [0.0, -3.0]])
    xi_eq = torch.tensor([1.0, 2.0])
    step = _affine_step(A, -(A @ xi_eq))  # g(ξ) = A (ξ − ξ_eq): exact in binary
    paths = torch.stack([rollout(step, torch.tensor([[3.0, -1.0]]), 4)[0]])
    terms = forecast_terms(step, paths, torch.ones(1, 5, dtype=torch.bool), xi_eq)
    assert terms["equilibrium"] == 0
    assert terms["one_step"] < 1e-12 and terms["rollout"] < 1e-12  # its own trajectory
    other = forecast_terms(step, paths, torch.ones(1, 5, dtype=torch.bool), xi_eq + 1)
    assert other["equilibrium"] > 0.1


def test_forecast_terms_ignore_the_padding():
    step = _affine_step(torch.zeros(2, 2), torch.zeros(2), method="euler")  # identity map
    paths = torch.tensor([[[1.0, 1.0], [1.0, 1.0], [5.0, 5.0]]])
    mask = torch.tensor([[True, True, False]])
    t = forecast_terms(step, paths, mask, None)
    assert t["one_step"] == 0 and t["rollout"] == 0 and t["equilibrium"] == 0
    t2 = forecast_terms(step, paths, torch.ones(1, 3, dtype=torch.bool), None)
    assert torch.isclose(t2["one_step"], torch.tensor(16.0 / 2))  # (0 + 16) over 2 pairs


def test_batched_rollout_equals_one_case_at_a_time():
    """rollout_finals runs all cases in one batch; each case's final error and step count equal
    a per-case loop (cases of different lengths and starts, one of zero steps)."""
    import torch

    from training.train.metrics import rollout_finals

    g = torch.Generator().manual_seed(3)
    A = 0.9 * torch.eye(3) + 0.05 * torch.randn(3, 3, generator=g, dtype=torch.float64)

    def step(x):
        return x @ A.T + 0.01 * torch.tanh(x)

    paths = {"a": torch.randn(9, 3, generator=g, dtype=torch.float64),
             "b": torch.randn(14, 3, generator=g, dtype=torch.float64),
             "c": torch.randn(4, 3, generator=g, dtype=torch.float64)}
    starts = {"a": 2, "b": 0, "c": 3}
    finals, steps = rollout_finals(step, paths, starts, ["a", "b", "c"])
    for c, xi in paths.items():
        w = xi[starts[c]:]
        x = w[:1]
        for _ in range(w.shape[0] - 1):
            x = step(x)
        assert steps[c] == w.shape[0] - 1
        assert abs(finals[c] - float(torch.linalg.vector_norm(x[0] - w[-1]))) < 1e-12


class _LinearAE(torch.nn.Module):
    """Stand-ins for the four networks of ``autoencoder_terms``: a linear encoder of the flattened
    field (P = 6 nodes → n = 2), a linear decoder D, a linear loads head, F_inv = 0."""

    def __init__(self):
        super().__init__()
        g = torch.Generator().manual_seed(0)
        self.E = torch.randn(2, 6, generator=g, dtype=torch.float64)
        self.D = torch.randn(6, 2, generator=g, dtype=torch.float64)
        self.L = torch.randn(15, 2, generator=g, dtype=torch.float64)

    def nets(self):
        return {"encoder": lambda om, kin: om.reshape(om.shape[0], -1) @ self.E.T,
                "decoder": lambda xi: (xi @ self.D.T).reshape(-1, 1, 2, 3),
                "loads": lambda xi: xi @ self.L.T,
                "f_inv": lambda cp: torch.zeros(cp.shape[0], 2, dtype=cp.dtype)}


def _ae_batch(T=40):
    g = torch.Generator().manual_seed(1)
    r = lambda *s: torch.randn(*s, generator=g, dtype=torch.float64)  # noqa: E731
    return {"vorticity": r(T, 2, 3), "cp": r(T, 11), "cl": r(T), "cd": r(T), "alpha": r(T), "alpha_dot": r(T)}


def test_latent_noise_adds_its_expected_penalty_and_spares_the_clean_terms():
    """With a linear decoder D, E‖D(ξ + σz) − ω‖²/P = ‖Dξ − ω‖²/P + σ² ‖D‖²_F / P: the mean of the
    noisy vorticity term over many draws must match it; the temporal term sees the clean ξ; the
    same generator seed gives the same draw; σ = 0 is the noise-free loss exactly."""
    from training.train.losses import autoencoder_terms

    ae, batch = _LinearAE(), _ae_batch()
    clean = autoencoder_terms(ae.nets(), batch, kinematics=False)
    off = autoencoder_terms(ae.nets(), batch, False, latent_noise=0.0, input_noise=0.0)
    assert off["vorticity"] == clean["vorticity"]
    sigma, g = 0.3, torch.Generator()
    draws = []
    for k in range(400):
        t = autoencoder_terms(ae.nets(), batch, False, latent_noise=sigma, generator=g.manual_seed(k))
        assert t["temporal"] == clean["temporal"]
        draws.append(float(t["vorticity"]))
    expected = float(clean["vorticity"]) + sigma**2 * float(torch.sum(ae.D**2)) / 6
    assert abs(np.mean(draws) - expected) < 4 * np.std(draws) / np.sqrt(len(draws))
    assert abs(np.mean(draws) - float(clean["vorticity"])) > 10 * np.std(draws) / np.sqrt(len(draws))
    a = autoencoder_terms(ae.nets(), batch, False, latent_noise=sigma, generator=g.manual_seed(5))
    b = autoencoder_terms(ae.nets(), batch, False, latent_noise=sigma, generator=g.manual_seed(5))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_input_noise_perturbs_the_encoder_input_only():
    """Input noise moves ξ (so every term changes) but the targets stay the clean field: with a
    linear encoder, E‖DE(ω + σz) − ω‖² = ‖DEω − ω‖² + σ² ‖DE‖²_F per node."""
    from training.train.losses import autoencoder_terms

    ae, batch = _LinearAE(), _ae_batch()
    clean = float(autoencoder_terms(ae.nets(), batch, kinematics=False)["vorticity"])
    sigma, g = 0.2, torch.Generator()
    draws = [float(autoencoder_terms(ae.nets(), batch, False, input_noise=sigma,
                                     generator=g.manual_seed(k))["vorticity"]) for k in range(400)]
    expected = clean + sigma**2 * float(torch.sum((ae.D @ ae.E) ** 2)) / 6
    assert abs(np.mean(draws) - expected) < 4 * np.std(draws) / np.sqrt(len(draws))
