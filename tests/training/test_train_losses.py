"""Loss terms against hand computations."""

from __future__ import annotations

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
