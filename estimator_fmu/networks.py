"""Torch definitions of the paper's latent networks (Table A.1, Table A.2; MISSION §2), one
generation: :func:`build_networks` of an architecture dict (:data:`PAPER_ARCHITECTURE` is Table
A.1 at 120 × 240; :func:`check_architecture` validates one) builds every network a model holds.

* loads head ξ (n) → Dense 64, 64, 32 → [Cp (11), C_L, C_D, α̃, α̃̇] (one linear output layer of
  15 units, sliced by :data:`LOADS_OUTPUTS`); :func:`pressure_head` is its Cp part.
* :class:`Encoder` and :func:`build_vorticity_decoder` (Table A.1's conv stages, any field shape).
* the neural-ODE right-hand side n → 128 → 256 → 128 → n (Table A.2) and :class:`NeuralODEStep`,
  the one-step Markov map f_W(ξ) = ξ + Φ_Δt (RK4 or forward Euler).

Tanh everywhere except the output layers (linear), Xavier-uniform weights and zero biases
(seeded without touching torch's global random state).
"""

from __future__ import annotations

import torch
from torch import nn

from .errors import ConfigError

LOADS_OUTPUTS = {"cp": slice(0, 11), "CL": slice(11, 12), "CD": slice(12, 13),
                 "alpha": slice(13, 14), "alphadot": slice(14, 15)}
N_LOADS = 15


def mlp(sizes: list[int]) -> nn.Sequential:
    """Dense layers with Tanh between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def pressure_head(loads: nn.Sequential) -> nn.Sequential:
    """The pressure part of a loads head: same trunk, output rows 0..10 (10→64→64→32→11).

    Shares the trunk's parameters; the final layer is a copy restricted to the Cp rows."""
    last = loads[-1]
    out = nn.Linear(last.in_features, 11).to(last.weight.dtype)
    with torch.no_grad():
        out.weight.copy_(last.weight[LOADS_OUTPUTS["cp"]])
        out.bias.copy_(last.bias[LOADS_OUTPUTS["cp"]])
    return nn.Sequential(*list(loads)[:-1], out)


def explicit_step(g, x, h: float, method: str = "rk4"):
    """x + Φ(x; h): one classical RK4 (or forward-Euler) step of dx/dt = g(x).

    The one definition of the step, used by the torch module (:class:`NeuralODEStep`), its
    CasADi expression (observability) and the numpy fast path: it uses only ``+`` and ``*``,
    so ``x`` may be a torch tensor, a CasADi symbol or a numpy array. ``g`` must return a new
    object (not a buffer that its next call overwrites)."""
    if method == "euler":
        return x + h * g(x)
    k1 = g(x)
    k2 = g(x + 0.5 * h * k1)
    k3 = g(x + 0.5 * h * k2)
    k4 = g(x + h * k3)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


class NeuralODEStep(nn.Module):
    """f_W(ξ) = ξ + Φ(ξ; Δt): one RK4 (or forward-Euler) step of dξ/dt = g(ξ)."""

    def __init__(self, rhs: nn.Module, dt: float, method: str = "rk4"):
        super().__init__()
        if method not in ("rk4", "euler"):
            raise ConfigError("method", method, "'rk4' or 'euler'")
        if not dt > 0:
            raise ConfigError("dt", dt, "a positive time step")
        self.rhs, self.dt, self.method = rhs, float(dt), method

    def forward(self, xi: torch.Tensor) -> torch.Tensor:
        return explicit_step(self.rhs, xi, self.dt, self.method)


def xavier_init_(module: nn.Module) -> nn.Module:
    """Xavier-uniform weights, zero biases for every Linear/Conv2d."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return module


# ------------------------------------------------------------------ the trainable autoencoder
#: Table A.1 at 120 × 240 (the ``paper`` configuration); every key is stored in a model card.
PAPER_ARCHITECTURE: dict = {
    "latent_dim": 10,
    "kinematics": True,
    "field_shape": [120, 240],
    "n_sensors": 11,
    "first_stride": 1,  # input/output resampling factor s (1 = full resolution, as in the paper)
    "resample": "conv",  # s > 1: "conv" = stride-s first conv in, bilinear upsampling out;
    #                      "shuffle" = pixel-unshuffle in (s² channels), conv to s² + pixel-shuffle out
    "encoder_channels": [[32, 32], [16, 16], [8, 8], [4, 4]],  # per stage, pooled between
    "pooling": [2, 2, 5],  # max-pooling factors between the stages
    "kinematics_layers": [64, 64],
    "encoder_dense": [256, 128],
    "decoder_dense": [128, 256],
    "decoder_channels": [[4, 4], [8, 8], [16, 16], [32, 32]],
    "loads_layers": [64, 64, 32],
    "f_inv_layers": [128, 128],
    "forecast_layers": [128, 256, 128],
}


#: decoder families: "conv" (the Table A.1 autoencoder) or "pod" (POD-DL-ROM: MLPs between the latent
#: state and the coefficients of a POD basis stored with the weights; keys ``family``, ``pod_modes``)
FAMILIES = ("conv", "pod")


def stage_sizes(arch: dict) -> list[tuple[int, int]]:
    """(h, w) of each encoder stage: the field over ``first_stride``, then each pooling (ceil,
    so any field shape works; Table A.1's 120 × 240 gives 120×240, 60×120, 30×60, 6×12)."""
    ny, nx = arch["field_shape"]
    s = int(arch["first_stride"])
    h, w = -(-ny // s), -(-nx // s)
    sizes = [(h, w)]
    for p in arch["pooling"]:
        h, w = -(-h // p), -(-w // p)
        sizes.append((h, w))
    return sizes


def check_architecture(arch: dict) -> dict:
    """Validate an architecture dict (raises :class:`ConfigError`); returns it."""
    need = set(PAPER_ARCHITECTURE)
    missing = need - set(arch)
    if missing:
        raise ConfigError("architecture", sorted(missing), f"all keys {sorted(need)}")
    if len(arch["field_shape"]) != 2 or min(arch["field_shape"]) < 1:
        raise ConfigError("architecture.field_shape", arch["field_shape"], "[ny, nx] ≥ 1")
    if len(arch["encoder_channels"]) != len(arch["pooling"]) + 1:
        raise ConfigError("architecture.pooling", arch["pooling"],
                          "one factor fewer than encoder stages")
    if len(arch["decoder_channels"]) != len(arch["encoder_channels"]):
        raise ConfigError("architecture.decoder_channels", arch["decoder_channels"],
                          "as many stages as the encoder")
    if arch["resample"] not in ("conv", "shuffle"):
        raise ConfigError("architecture.resample", arch["resample"], "'conv' or 'shuffle'")
    if int(arch["first_stride"]) < 1 or int(arch["latent_dim"]) < 1:
        raise ConfigError("architecture", (arch["first_stride"], arch["latent_dim"]),
                          "first_stride ≥ 1 and latent_dim ≥ 1")
    family = arch.get("family", "conv")  # optional key: cards before the POD variant lack it
    if family not in FAMILIES:
        raise ConfigError("architecture.family", family, f"one of {FAMILIES}")
    if family == "pod":
        m = arch.get("pod_modes")
        ny, nx = (int(v) for v in arch["field_shape"])
        if not (isinstance(m, int) and not isinstance(m, bool) and 1 <= m <= ny * nx):
            raise ConfigError("architecture.pod_modes", m, f"an integer in [1, {ny * nx}] (the POD basis size)")
    return arch


def _conv_stack(channels: list[int], c_in: int, first_stride: int = 1) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for i, c in enumerate(channels):
        s = first_stride if i == 0 else 1
        layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=s, padding=1), nn.Tanh()]
        c_in = c
    return layers


def kinematics_branch(arch: dict) -> tuple[nn.Sequential, int]:
    """The encoders' kinematics input (α̃, α̃̇) → Dense layers → Tanh, and its width."""
    kin = mlp([2, *arch["kinematics_layers"]])
    kin.append(nn.Tanh())
    return kin, int(arch["kinematics_layers"][-1])


class Encoder(nn.Module):
    """(ω_n (B, 1, ny, nx), kin (B, 2) or None) → ξ (B, n) (Table A.1 encoder).

    Conv stages with max pooling between them (``ceil_mode``, so any field shape works; equal
    to plain pooling when the sizes divide, as at 120 × 240), flatten, Tanh, concatenated with
    the kinematics branch, dense layers to ξ (linear output)."""

    def __init__(self, arch: dict):
        super().__init__()
        check_architecture(arch)
        self.field_shape = tuple(int(v) for v in arch["field_shape"])
        self.kinematics = bool(arch["kinematics"])
        sizes = stage_sizes(arch)
        layers: list[nn.Module] = []
        c_in, stride = 1, int(arch["first_stride"])
        if stride > 1 and arch["resample"] == "shuffle":
            layers += [PadTo((sizes[0][0] * stride, sizes[0][1] * stride)), nn.PixelUnshuffle(stride)]
            c_in, stride = stride * stride, 1
        for i, chans in enumerate(arch["encoder_channels"]):
            layers += _conv_stack(chans, c_in, stride if i == 0 else 1)
            c_in = chans[-1]
            if i < len(arch["pooling"]):
                p = int(arch["pooling"][i])
                layers.append(nn.MaxPool2d(p, ceil_mode=True))
        layers.append(nn.Flatten())
        self.conv = nn.Sequential(*layers)
        h, w = sizes[-1]
        n_flat = c_in * h * w
        n_cat = n_flat
        self.kin, n_kin = kinematics_branch(arch) if self.kinematics else (None, 0)
        n_cat += n_kin
        self.head = mlp([n_cat, *arch["encoder_dense"], int(arch["latent_dim"])])
        self.cat_tanh = nn.Tanh()

    def forward(self, omega: torch.Tensor, kin: torch.Tensor | None = None) -> torch.Tensor:
        if omega.ndim != 4 or tuple(omega.shape[2:]) != self.field_shape or omega.shape[1] != 1:
            raise ConfigError("omega", tuple(omega.shape), f"(B, 1, {self.field_shape[0]}, "
                                                            f"{self.field_shape[1]})")
        z = self.cat_tanh(self.conv(omega))
        if self.kinematics:
            if kin is None or kin.ndim != 2 or kin.shape[1] != 2 or kin.shape[0] != omega.shape[0]:
                raise ConfigError("kin", None if kin is None else tuple(kin.shape),
                                  f"(B, 2) scaled α̃, α̃̇ for B = {omega.shape[0]}")
            z = torch.cat([z, self.kin(kin)], dim=1)
        return self.head(z)


def build_vorticity_decoder(arch: dict) -> nn.Sequential:
    """ξ → ω_n (B, 1, ny, nx): dense layers, reshape to the bottleneck grid, conv stages with
    nearest upsampling to each encoder stage size (Table A.1 mirror), a 1-channel conv, and —
    only when ``first_stride`` > 1 — a bilinear upsampling to the exact field shape."""
    check_architecture(arch)
    sizes = stage_sizes(arch)
    chans = arch["decoder_channels"]
    h, w = sizes[-1]
    c0 = arch["encoder_channels"][-1][-1]
    n_flat = c0 * h * w
    layers: list[nn.Module] = list(mlp([int(arch["latent_dim"]), *arch["decoder_dense"], n_flat]))
    layers += [nn.Tanh(), nn.Unflatten(1, (c0, h, w))]
    c_in = c0
    for i, stage in enumerate(chans):
        if i > 0:
            layers.append(nn.Upsample(size=sizes[-1 - i], mode="nearest"))
        layers += _conv_stack(stage, c_in)
        c_in = stage[-1]
    field = tuple(int(v) for v in arch["field_shape"])
    s = int(arch["first_stride"])
    if s > 1 and arch["resample"] == "shuffle":
        layers += [nn.Conv2d(c_in, s * s, kernel_size=3, padding=1), nn.PixelShuffle(s)]
        if (sizes[0][0] * s, sizes[0][1] * s) != field:
            layers.append(CropTo(field))
        return nn.Sequential(*layers)
    layers.append(nn.Conv2d(c_in, 1, kernel_size=3, padding=1))
    if sizes[0] != field:
        layers.append(nn.Upsample(size=field, mode="bilinear", align_corners=False))
    return nn.Sequential(*layers)


class PadTo(nn.Module):
    """Zero-pad (…, h, w) at the bottom/right to ``shape``."""

    def __init__(self, shape: tuple[int, int]):
        super().__init__()
        self.shape = tuple(int(v) for v in shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        dh, dw = self.shape[0] - x.shape[-2], self.shape[1] - x.shape[-1]
        return nn.functional.pad(x, (0, dw, 0, dh)) if dh or dw else x


class CropTo(nn.Module):
    """Keep the top-left ``shape`` of (…, h, w)."""

    def __init__(self, shape: tuple[int, int]):
        super().__init__()
        self.shape = tuple(int(v) for v in shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.shape[0], : self.shape[1]]


class PODDecoder(nn.Module):
    """POD-DL-ROM decoder (Fresca & Manzoni, CMAME 2022): ξ (B, n) → MLP → normalised POD
    coefficients q̃ (B, N) → ω_n = μ + (s ⊙ q̃) V, shape (B, 1, ny, nx).

    Buffers (saved with the weights): ``mean`` μ (P,), ``modes`` V (N, P) with orthonormal rows,
    ``scale`` s (N,) the coefficients' standard deviations over the training split; P = ny · nx.
    Until :func:`set_pod_basis` fills them, V holds the first N unit vectors and μ = 0, s = 1."""

    def __init__(self, arch: dict):
        super().__init__()
        check_architecture(arch)
        self.field_shape = tuple(int(v) for v in arch["field_shape"])
        N, P = int(arch["pod_modes"]), self.field_shape[0] * self.field_shape[1]
        self.mlp = mlp([int(arch["latent_dim"]), *arch["decoder_dense"], N])
        self.register_buffer("mean", torch.zeros(P))
        self.register_buffer("modes", torch.eye(N, P))
        self.register_buffer("scale", torch.ones(N))

    def coefficients(self, xi: torch.Tensor) -> torch.Tensor:
        """Normalised coefficients q̃ (B, N) of the decoded field."""
        return self.mlp(xi)

    def forward(self, xi: torch.Tensor) -> torch.Tensor:
        q = self.mlp(xi) * self.scale
        return torch.addmm(self.mean, q, self.modes).reshape(-1, 1, *self.field_shape)

    def project(self, omega: torch.Tensor) -> torch.Tensor:
        """ω_n (B, 1, ny, nx) or (B, ny, nx) → its normalised coefficients q̃ = V(ω − μ) / s."""
        flat = omega.reshape(omega.shape[0], -1)
        return ((flat - self.mean) @ self.modes.T) / self.scale

    def coefficient_mse(self, xi: torch.Tensor, q: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
        """mean over snapshots and nodes of (ω̂ − ω)², from the target's normalised coefficients
        ``q`` (B, N) and its squared projection residual ``residual`` (B,) = ‖ω − μ − (s ⊙ q) V‖²:
        with orthonormal V the field error is the coefficient error plus the residual."""
        d = (self.mlp(xi) - q) * self.scale
        return (torch.sum(d ** 2) + torch.sum(residual)) / (q.shape[0] * self.mean.shape[0])

    def decode_columns(self, xi: torch.Tensor, columns) -> torch.Tensor:
        """(B, ny, k): the decoded field on crop columns ``columns`` only (what the slices observe)."""
        ny, nx = self.field_shape
        idx = (torch.arange(ny, device=self.modes.device)[:, None] * nx
               + torch.as_tensor(list(columns), device=self.modes.device)[None, :]).reshape(-1)
        q = self.mlp(xi) * self.scale
        return torch.addmm(self.mean[idx], q, self.modes[:, idx]).reshape(xi.shape[0], ny, len(columns))


class PODEncoder(nn.Module):
    """(ω_n, kin) → ξ for the POD family: project on the decoder's basis (q̃, no parameters of
    its own: it reads ``basis``'s buffers, so the basis is stored once), concatenate the
    kinematics branch, dense layers ``encoder_dense`` to ξ (linear output)."""

    def __init__(self, arch: dict, basis: PODDecoder):
        super().__init__()
        self.field_shape = tuple(int(v) for v in arch["field_shape"])
        self.kinematics = bool(arch["kinematics"])
        self.__dict__["_basis"] = basis  # a reference, not a submodule: its buffers are the decoder's
        n_cat = int(arch["pod_modes"])
        self.kin, n_kin = kinematics_branch(arch) if self.kinematics else (None, 0)
        n_cat += n_kin
        self.head = mlp([n_cat, *arch["encoder_dense"], int(arch["latent_dim"])])

    def from_coefficients(self, q: torch.Tensor, kin: torch.Tensor | None = None) -> torch.Tensor:
        z = q
        if self.kinematics:
            if kin is None or kin.ndim != 2 or kin.shape[1] != 2 or kin.shape[0] != q.shape[0]:
                raise ConfigError("kin", None if kin is None else tuple(kin.shape),
                                  f"(B, 2) scaled α̃, α̃̇ for B = {q.shape[0]}")
            z = torch.cat([q, self.kin(kin)], dim=1)
        return self.head(z)

    def forward(self, omega: torch.Tensor, kin: torch.Tensor | None = None) -> torch.Tensor:
        if omega.ndim != 4 or tuple(omega.shape[2:]) != self.field_shape or omega.shape[1] != 1:
            raise ConfigError("omega", tuple(omega.shape), f"(B, 1, {self.field_shape[0]}, "
                                                            f"{self.field_shape[1]})")
        return self.from_coefficients(self._basis.project(omega), kin)


def set_pod_basis(decoder: PODDecoder, mean, modes, scale) -> None:
    """Fill a :class:`PODDecoder`'s basis in place (the encoder sees it through its reference)."""
    with torch.no_grad():
        for name, v in (("mean", mean), ("modes", modes), ("scale", scale)):
            buf = getattr(decoder, name)
            v = torch.as_tensor(v, dtype=buf.dtype)
            if tuple(v.shape) != tuple(buf.shape):
                raise ConfigError(f"pod {name}", tuple(v.shape), f"{tuple(buf.shape)}")
            buf.copy_(v)


def build_networks(arch: dict, seed: int | None = None) -> dict[str, nn.Module]:
    """All networks of a model, Xavier-initialised (seeded without touching the global RNG
    when ``seed`` is given): encoder, decoder (vorticity), loads, f_inv, forecast rhs."""
    check_architecture(arch)
    n = int(arch["latent_dim"])

    def make() -> dict[str, nn.Module]:
        if arch.get("family", "conv") == "pod":
            dec = xavier_init_(PODDecoder(arch))
            enc, dec = xavier_init_(PODEncoder(arch, dec)), dec
        else:
            enc = xavier_init_(Encoder(arch))
            dec = xavier_init_(build_vorticity_decoder(arch))
        return {
            "encoder": enc,
            "decoder": dec,
            "loads": xavier_init_(mlp([n, *arch["loads_layers"], N_LOADS])),
            "f_inv": xavier_init_(mlp([int(arch["n_sensors"]), *arch["f_inv_layers"], n])),
            "rhs": xavier_init_(mlp([n, *arch["forecast_layers"], n])),
        }

    if seed is None:
        return make()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return make()
