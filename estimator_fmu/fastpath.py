"""CPU fast path: the latent networks as plain numpy/BLAS with preallocated work arrays.

Weights are copied out of the torch modules once; a call then costs one GEMM + one in-place
tanh per layer and no allocation. Used by the benchmark and by anything that runs the
filter in real time on one core (the FMU). Results are numerically the torch networks'
(tested to float32 round-off).

* :class:`DenseStack` — a ``Sequential`` of ``Linear``/``Tanh`` as numpy.
* :class:`RK4Step` — f_W(ξ) = ξ + RK4(g, Δt) with a :class:`DenseStack` right-hand side.
* :func:`latent_dynamics` / :func:`pressure_observation` — ready-made
  :class:`~estimator_fmu.models.Dynamics` / :class:`~estimator_fmu.models.Observation`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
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


class DenseStack:
    """Numpy evaluation of ``Linear``/``Tanh`` layers for batches of up to ``M_max`` rows.

    The returned array is an internal buffer, overwritten by the next call (copy it to keep).
    """

    def __init__(self, module: nn.Sequential, dtype=np.float32, M_max: int = 256):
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
            np.matmul(h, W, out=out)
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


def rk4_from_torch(step: NeuralODEStep, dtype=np.float32, M_max: int = 256) -> RK4Step:
    return RK4Step(DenseStack(step.rhs, dtype, M_max), step.dt, step.method)


def latent_dynamics(model: LatentModel, Q=None, dtype=np.float32, M_max: int = 256
                    ) -> Dynamics:
    """Dynamics f_W (numpy RK4 fast path) with process noise Q."""
    return Dynamics(rk4_from_torch(model.forecast, dtype, M_max), model.n, Q)


def pressure_observation(model: LatentModel, variance: float = 1e-4, dtype=np.float32,
                         M_max: int = 256) -> Observation:
    """Pressure head h(ξ) = Ĉp (d = 11) as numpy, Σ_y = variance · I (MISSION: 1e−4)."""
    head = DenseStack(model.pressure, dtype, M_max)
    return Observation(head, head.n_out, variance, (("pressure", slice(0, head.n_out)),))
