"""The fast path's matrix-product backend: numpy's BLAS or torch's, the faster per machine.

Both backends give the float64 products of the networks to round-off; ``auto`` takes torch only
when the measurement says it is clearly faster; the environment variable fixes the choice and a
wrong value is a named error."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from estimator_fmu import fastpath
from estimator_fmu.errors import ConfigError
from estimator_fmu.fastpath import BACKENDS, DenseStack, matmul_backend


def _mlp(seed: int = 0) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(10, 128), nn.Tanh(), nn.Linear(128, 256), nn.Tanh(),
                         nn.Linear(256, 10)).double()


@pytest.fixture(autouse=True)
def _fresh_choice(monkeypatch):
    monkeypatch.delenv(fastpath.MATMUL_ENV, raising=False)
    matmul_backend.cache_clear()
    yield
    matmul_backend.cache_clear()


@pytest.mark.parametrize("backend", BACKENDS)
def test_each_backend_gives_the_networks_products(backend):
    net = _mlp()
    X = np.random.default_rng(1).standard_normal((200, 10))
    with torch.no_grad():
        ref = net(torch.from_numpy(X)).numpy()
    stack = DenseStack(net, np.float64, 200, backend=backend)
    assert stack.backend == backend
    np.testing.assert_allclose(stack(X), ref, rtol=1e-12, atol=1e-13)
    # a float32 batch into a float64 stack: both backends cast it as numpy does
    np.testing.assert_allclose(stack(X.astype(np.float32)), net(torch.from_numpy(X.astype(np.float32)
                                                                                 .astype(np.float64))).detach().numpy(),
                               rtol=1e-12, atol=1e-13)


def test_the_backends_agree_to_round_off():
    net = _mlp(2)
    X = np.random.default_rng(3).standard_normal((64, 10))
    a = DenseStack(net, np.float64, 64, backend="numpy")(X).copy()
    b = DenseStack(net, np.float64, 64, backend="torch")(X).copy()
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize(("torch_s", "numpy_s", "expected"),
                         [(1.0, 2.0, "torch"), (1.0, 1.2, "numpy"), (2.0, 1.0, "numpy")])
def test_auto_takes_torch_only_when_clearly_faster(monkeypatch, torch_s, numpy_s, expected):
    seconds = {"torch": torch_s, "numpy": numpy_s}
    calls = []

    def fake(name, dims, M, dtype, repeats):
        calls.append(name)
        return seconds[name]

    monkeypatch.setattr(fastpath, "_time_backend", fake)
    stack = DenseStack(_mlp(), np.float64, 200)
    assert stack.backend == expected
    assert sorted(calls) == ["numpy", "torch"]
    DenseStack(_mlp(), np.float64, 200)  # the same shapes: measured once per process
    assert len(calls) == 2


def test_the_environment_fixes_the_backend_without_measuring(monkeypatch):
    monkeypatch.setattr(fastpath, "_time_backend", lambda *a: pytest.fail("measured despite the variable"))
    monkeypatch.setenv(fastpath.MATMUL_ENV, "torch")
    assert DenseStack(_mlp(), np.float64, 200).backend == "torch"


def test_a_wrong_backend_is_a_named_error(monkeypatch):
    monkeypatch.setenv(fastpath.MATMUL_ENV, "mkl")
    with pytest.raises(ConfigError, match="LATENTGUST_MATMUL"):
        DenseStack(_mlp(), np.float64, 200)
    with pytest.raises(ConfigError, match="backend"):
        DenseStack(_mlp(), np.float64, 200, backend="blas")


def test_the_measurement_times_both_on_the_stacks_shapes():
    t = fastpath._time_backend("numpy", (10, 128, 10), 50, np.dtype(np.float64), 3)
    assert 0 < t < 1.0
