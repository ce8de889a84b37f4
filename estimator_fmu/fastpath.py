"""CPU fast path: the latent networks as plain numpy/BLAS with preallocated work arrays.

Weights are copied out of the torch modules once; a call then costs one GEMM + one in-place
tanh per layer and no allocation. Used by the benchmark and by anything that runs the
filter in real time on one core (the FMU). Results are numerically the torch networks'
(tested to float32 round-off).

* :class:`DenseStack` — a ``Sequential`` of ``Linear``/``Tanh`` as numpy, its matrix products
  through numpy's BLAS or torch's (:func:`matmul_backend`: whichever is faster on this machine for
  the stack's shapes, timed once per process; ``LATENTGUST_MATMUL=numpy|torch`` fixes it).
* :class:`RK4Step` — f_W(ξ) = ξ + RK4(g, Δt) with a :class:`DenseStack` right-hand side.
* :func:`latent_dynamics` / :func:`pressure_observation` — ready-made
  :class:`~estimator_fmu.models.Dynamics` / :class:`~estimator_fmu.models.Observation`.
"""

from __future__ import annotations

import functools
import itertools
import os
import time
from typing import Protocol

import numpy as np
import torch
from torch import nn

from .errors import ConfigError, ShapeError
from .models import Dynamics, Observation
from .networks import NeuralODEStep, explicit_step


class LatentModel(Protocol):
    """What the fast path reads of a model: a trained one (:class:`~estimator_fmu.artifact.TrainedModel`)
    or the networks of an architecture before training (:class:`~estimator_fmu.examples.UntrainedModel`)."""

    forecast: NeuralODEStep
    n: int

    @property
    def pressure(self) -> nn.Sequential: ...


#: the matrix-product backends of :class:`DenseStack`; the environment variable fixes the choice
BACKENDS = ("numpy", "torch")
MATMUL_ENV = "LATENTGUST_MATMUL"
#: torch replaces numpy only when it is this much faster, so that a close race does not flip the
#: choice (and the last bits of the results) from one process to the next
TORCH_MARGIN = 1.3


def _matmul_numpy(h, W, out):
    np.matmul(h, W, out=out)


def _matmul_torch(h, W, out):
    # views of the same memory: torch's BLAS (MKL in the CPU wheel) writes into the numpy buffer
    h = np.ascontiguousarray(h, dtype=W.dtype)  # numpy casts a mixed product itself, torch refuses it
    torch.matmul(torch.from_numpy(h), torch.from_numpy(W), out=torch.from_numpy(out))


_MATMUL = {"numpy": _matmul_numpy, "torch": _matmul_torch}


def _time_backend(name: str, dims: tuple[int, ...], M: int, dtype: np.dtype, repeats: int) -> float:
    """Best-of-``repeats`` seconds for one pass of products (M × dims[i]) · (dims[i] × dims[i+1])."""
    rng = np.random.default_rng(0)
    Ws = [rng.standard_normal((a, b)).astype(dtype) for a, b in itertools.pairwise(dims)]
    bufs = [np.empty((M, W.shape[1]), dtype) for W in Ws]
    X = rng.standard_normal((M, dims[0])).astype(dtype)
    mm = _MATMUL[name]
    best = float("inf")
    for _ in range(repeats + 1):  # the first pass warms the library up
        t = time.perf_counter()
        h = X
        for W, out in zip(Ws, bufs, strict=True):
            mm(h, W, out)
            h = out
        best = min(best, time.perf_counter() - t)
    return best


@functools.cache
def matmul_backend(dims: tuple[int, ...], M: int, dtype: str, repeats: int = 20) -> str:
    """The faster of numpy's and torch's matrix product for a stack of layer widths ``dims`` on
    batches of ``M`` rows in ``dtype``, measured once per process and shape (≈ 10 ms at the
    forecast's shapes); torch only when it is :data:`TORCH_MARGIN` times faster, else numpy.
    ``LATENTGUST_MATMUL=numpy|torch`` skips the measurement. Both give the
    same products up to round-off (tests/estimator/test_fastpath.py); which one runs changes the
    last bits only. OpenBLAS's float64 kernels were ≈ 2× slower than MKL's on an AMD EPYC
    (docs/performance.md), the float32 ones faster."""
    forced = os.environ.get(MATMUL_ENV, "").strip()
    if forced:
        if forced not in BACKENDS:
            raise ConfigError(MATMUL_ENV, forced, f"one of {', '.join(BACKENDS)} (or unset: measured)")
        return forced
    t = {b: _time_backend(b, dims, M, np.dtype(dtype), repeats) for b in BACKENDS}
    return "torch" if t["torch"] * TORCH_MARGIN < t["numpy"] else "numpy"


class DenseStack:
    """Numpy evaluation of ``Linear``/``Tanh`` layers for batches of up to ``M_max`` rows.

    The returned array is an internal buffer, overwritten by the next call (copy it to keep).
    ``backend``: ``"numpy"``, ``"torch"`` or ``"auto"`` (:func:`matmul_backend`); ``self.backend``
    says which one runs.
    """

    def __init__(self, module: nn.Sequential, dtype=np.float32, M_max: int = 256, backend: str = "auto"):
        self.dtype = np.dtype(dtype)
        self.layers: list[tuple[np.ndarray, np.ndarray, bool]] = []
        mods = list(module)
        for i, m in enumerate(mods):
            if isinstance(m, nn.Linear):
                act = i + 1 < len(mods) and isinstance(mods[i + 1], nn.Tanh)
                W = m.weight.detach().cpu().numpy().T.astype(self.dtype).copy()
                b = m.bias.detach().cpu().numpy().astype(self.dtype).copy()
                self.layers.append((W, b, act))
            elif not isinstance(m, nn.Tanh):
                raise ConfigError("module", type(m).__name__, "only Linear and Tanh layers")
        self.n_in = self.layers[0][0].shape[0]
        self.n_out = self.layers[-1][0].shape[1]
        if backend == "auto":
            dims = (self.n_in,) + tuple(W.shape[1] for W, _, _ in self.layers)
            backend = matmul_backend(dims, int(M_max), self.dtype.name)
        elif backend not in BACKENDS:
            raise ConfigError("backend", backend, f"one of {', '.join(BACKENDS)} or auto")
        self.backend = backend
        self._mm = _MATMUL[backend]
        self._alloc(M_max)

    def _alloc(self, M: int) -> None:
        self.M_max = M
        self._buf = [np.empty((M, W.shape[1]), self.dtype) for W, _, _ in self.layers]

    def __call__(self, X: np.ndarray) -> np.ndarray:
        M = X.shape[0]
        if X.ndim != 2 or X.shape[1] != self.n_in:
            raise ShapeError("X", X.shape, f"(M, {self.n_in})")
        if M > self.M_max:
            self._alloc(M)
        h = X
        for (W, b, act), buf in zip(self.layers, self._buf, strict=True):
            out = buf[:M]
            self._mm(h, W, out)
            out += b
            if act:
                np.tanh(out, out=out)
            h = out
        return h


class RK4Step:
    """ξ_{k+1} = ξ_k + Δt/6 (k1 + 2k2 + 2k3 + k4) (:func:`~estimator_fmu.networks.explicit_step`,
    the torch module's own step), k_i from a :class:`DenseStack` (or forward Euler)."""

    def __init__(self, rhs: DenseStack, dt: float, method: str = "rk4"):
        self.g, self.dt, self.method = rhs, float(dt), method

    def _rhs(self, X: np.ndarray) -> np.ndarray:
        return self.g(X).copy()  # the stack returns its buffer, which the next stage overwrites

    def __call__(self, X: np.ndarray, t: float = 0.0) -> np.ndarray:
        X = np.asarray(X, dtype=self.g.dtype)
        return explicit_step(self._rhs, X, self.dt, self.method)


def rk4_from_torch(step: NeuralODEStep, dtype=np.float32, M_max: int = 256, backend: str = "auto") -> RK4Step:
    return RK4Step(DenseStack(step.rhs, dtype, M_max, backend), step.dt, step.method)


def latent_dynamics(model: LatentModel, Q=None, dtype=np.float32, M_max: int = 256, backend: str = "auto"
                    ) -> Dynamics:
    """Dynamics f_W (numpy RK4 fast path) with process noise Q."""
    return Dynamics(rk4_from_torch(model.forecast, dtype, M_max, backend), model.n, Q)


def pressure_observation(model: LatentModel, variance: float = 1e-4, dtype=np.float32,
                         M_max: int = 256, backend: str = "auto") -> Observation:
    """Pressure head h(ξ) = Ĉp (d = 11) as numpy, Σ_y = variance · I (MISSION: 1e−4)."""
    head = DenseStack(model.pressure, dtype, M_max, backend)
    return Observation(head, head.n_out, variance, (("pressure", slice(0, head.n_out)),))
