"""Decoded vorticity on a few grid columns, exactly, without decoding the whole field.

The vertical slices observe whole columns of the (ny, nx) crop. The decoder's convolutions are
local, so one output column depends only on a window of columns at every stage (its receptive
field): this module runs the decoder's layers on those windows alone. The dense head (latent →
bottleneck grid) runs in full; it is cheap. The result equals the full decode restricted to the
columns to float rounding (tests/estimator/test_columns.py), at a cost that scales with the
windows' width instead of nx (bench/observation_cost.py; issue 18's cost study).

Supported layers (what :func:`estimator_fmu.networks.build_vorticity_decoder` builds): Linear and
element-wise activations before ``Unflatten``; after it 3 × 3 stride-1 Conv2d with padding 1,
element-wise activations, nearest Upsample (size or integer scale), PixelShuffle, CropTo and
bilinear Upsample (align_corners False). Anything else is refused at construction
(:class:`ConfigError`), so a new architecture cannot silently decode the wrong numbers. A
decoder with a ``decode_columns(xi, columns)`` method (the POD family,
:class:`estimator_fmu.networks.PODDecoder`) decodes the columns itself.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .errors import ConfigError

_ELEMENTWISE = (nn.Tanh, nn.ReLU, nn.GELU, nn.SiLU, nn.ELU, nn.LeakyReLU, nn.Sigmoid, nn.Identity, nn.Softplus)


def _flat(module: nn.Module) -> list[nn.Module]:
    if isinstance(module, nn.Sequential):
        return [m for sub in module for m in _flat(sub)]
    return [module]


def _nearest_src(n_out: int, n_in: int, scale: float | None) -> np.ndarray:
    """Source index of each output index of PyTorch's 'nearest' (floor(dst · in/out), or
    floor(dst / scale_factor) when a scale factor was given)."""
    # in float32, as ATen's nearest_idx computes it
    s = np.float32(n_in) / np.float32(n_out) if scale is None else np.float32(1.0 / scale)
    if n_out == n_in:
        return np.arange(n_out)
    return np.minimum(np.floor(np.arange(n_out, dtype=np.float32) * s).astype(np.int64), n_in - 1)


def _bilinear_src(n_out: int, n_in: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i0, i1, λ1) of PyTorch's bilinear, align_corners False: out = (1−λ1)·in[i0] + λ1·in[i1]."""
    s = np.float32(n_in) / np.float32(n_out)  # float32, as ATen's area_pixel_compute_source_index
    src = np.maximum(s * (np.arange(n_out, dtype=np.float32) + np.float32(0.5)) - np.float32(0.5), np.float32(0))
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, (src - i0).astype(np.float64)


class ColumnDecoder:
    """``decoder`` (ξ (B, n) → ω (B, 1, ny, nx)) evaluated on the crop columns ``columns`` only:
    ``self(xi)`` → (B, ny, k) in the decoder's (normalised) units, column order as given."""

    def __init__(self, decoder: nn.Module, columns, field_shape: tuple[int, int]):
        self._direct = None
        if hasattr(decoder, "decode_columns"):  # a POD decoder: columns of the basis, no receptive field
            self._init_direct(decoder, columns, field_shape)
            return
        layers = _flat(decoder)
        cut = [i for i, m in enumerate(layers) if isinstance(m, nn.Unflatten)]
        if len(cut) != 1:
            raise ConfigError("decoder", type(decoder).__name__, "dense layers, one Unflatten, then conv layers")
        self.head = nn.Sequential(*layers[:cut[0] + 1])
        self.tail = layers[cut[0] + 1:]
        for m in self.head:
            if not isinstance(m, (nn.Linear, nn.Unflatten, *_ELEMENTWISE)):
                raise ConfigError("decoder", type(m).__name__, "Linear or an element-wise activation before Unflatten")
        self.field_shape = tuple(int(v) for v in field_shape)
        self._take_columns(decoder, columns)
        # the (h, w) entering and leaving every tail layer: one probe through the full decoder
        with torch.no_grad():
            x = self.head(torch.zeros(1, self.head[0].in_features, dtype=self.dtype, device=self.device))
            self._shapes = []
            for m in self.tail:
                self._check(m)
                y = m(x)
                self._shapes.append((tuple(x.shape[-2:]), tuple(y.shape[-2:])))
                x = y
        if tuple(x.shape[-2:]) != self.field_shape or x.shape[1] != 1:
            raise ConfigError("field_shape", self.field_shape, f"the decoder's output {tuple(x.shape[1:])}")
        # one plan per column: the window [a, b) needed at each layer's input, backward from the output
        self._plans = [self._plan(c) for c in self.columns]

    def _take_columns(self, decoder, columns) -> None:
        """The checked column indices, and the decoder's dtype and device."""
        cols = [int(c) for c in np.atleast_1d(columns)]
        if not cols or any(not 0 <= c < self.field_shape[1] for c in cols):
            raise ConfigError("columns", cols, f"crop column indices in [0, {self.field_shape[1]})")
        self.columns = tuple(cols)
        p = next(decoder.parameters())
        self.dtype, self.device = p.dtype, p.device

    def _init_direct(self, decoder, columns, field_shape) -> None:
        self.field_shape = tuple(int(v) for v in field_shape)
        if tuple(decoder.field_shape) != self.field_shape:
            raise ConfigError("field_shape", self.field_shape, f"the decoder's output {tuple(decoder.field_shape)}")
        self._take_columns(decoder, columns)
        self._direct = decoder

    @staticmethod
    def _check(m: nn.Module) -> None:
        if isinstance(m, nn.Conv2d):
            if (m.kernel_size, m.stride, m.padding, m.dilation, m.groups) != ((3, 3), (1, 1), (1, 1), (1, 1), 1) \
                    or m.padding_mode != "zeros":
                raise ConfigError("decoder", repr(m), "3 × 3 stride-1 convolutions with zero padding 1")
        elif isinstance(m, nn.Upsample):
            if m.mode not in ("nearest", "bilinear") or (m.mode == "bilinear" and m.align_corners):
                raise ConfigError("decoder", repr(m), "nearest or bilinear (align_corners False) upsampling")
            if m.size is None and isinstance(m.scale_factor, tuple) and len(set(m.scale_factor)) > 1:
                raise ConfigError("decoder", repr(m), "one scale factor for both axes")
        elif not isinstance(m, (nn.PixelShuffle, *_ELEMENTWISE)) and type(m).__name__ != "CropTo":
            raise ConfigError("decoder", type(m).__name__, "a layer ColumnDecoder knows (see estimator_fmu.columns)")

    def _scale(self, m) -> float | None:
        if m.size is not None or m.scale_factor is None:
            return None
        sf = m.scale_factor[0] if isinstance(m.scale_factor, tuple) else m.scale_factor
        return None if getattr(m, "recompute_scale_factor", None) else float(sf)

    def _plan(self, col: int) -> list[tuple[int, int]]:
        c, d = col, col + 1
        wins = []
        for m, ((_, w_in), (_, w_out)) in zip(reversed(self.tail), reversed(self._shapes), strict=True):
            if isinstance(m, nn.Conv2d):
                a, b = max(c - 1, 0), min(d + 1, w_in)
            elif isinstance(m, nn.Upsample) and m.mode == "nearest":
                src = _nearest_src(w_out, w_in, self._scale(m))[c:d]
                a, b = int(src.min()), int(src.max()) + 1
            elif isinstance(m, nn.Upsample):
                i0, i1, _ = _bilinear_src(w_out, w_in)
                a, b = int(i0[c:d].min()), int(i1[c:d].max()) + 1
            elif isinstance(m, nn.PixelShuffle):
                s = m.upscale_factor
                a, b = c // s, (d - 1) // s + 1
            else:  # element-wise, CropTo (keeps the top-left: column j is column j)
                a, b = c, d
            wins.append(((a, b), (c, d)))
            c, d = a, b
        return wins[::-1]

    @torch.no_grad()
    def __call__(self, xi) -> torch.Tensor:
        xi = torch.as_tensor(xi, dtype=self.dtype, device=self.device)
        if self._direct is not None:
            return self._direct.decode_columns(xi, self.columns)
        z = self.head(xi)
        outs = [self._run(z, plan) for plan in self._plans]
        return torch.cat(outs, dim=-1)[:, 0]

    def _run(self, z: torch.Tensor, plan) -> torch.Tensor:
        x = z[..., plan[0][0][0]:plan[0][0][1]]
        for m, ((h_in, w_in), (h_out, w_out)), ((a, b), (c, d)) in zip(self.tail, self._shapes, plan, strict=True):
            if isinstance(m, nn.Conv2d):
                pl, pr = int(a == 0), int(b == w_in)
                y = F.conv2d(F.pad(x, (pl, pr, 0, 0)), m.weight, m.bias, padding=(1, 0))
                first = a + 1 - pl  # the column of y[..., 0]
                x = y[..., c - first:d - first]
            elif isinstance(m, nn.Upsample) and m.mode == "nearest":
                rows = torch.as_tensor(_nearest_src(h_out, h_in, self._scale(m)), device=x.device)
                cols = torch.as_tensor(_nearest_src(w_out, w_in, self._scale(m))[c:d] - a, device=x.device)
                x = x.index_select(-2, rows).index_select(-1, cols)
            elif isinstance(m, nn.Upsample):
                y = F.interpolate(x, size=(h_out, b - a), mode="bilinear", align_corners=False)  # rows only
                i0, i1, lam = _bilinear_src(w_out, w_in)
                lam = torch.as_tensor(lam[c:d], dtype=x.dtype, device=x.device)
                x = (y.index_select(-1, torch.as_tensor(i0[c:d] - a, device=x.device)) * (1 - lam)
                     + y.index_select(-1, torch.as_tensor(i1[c:d] - a, device=x.device)) * lam)
            elif isinstance(m, nn.PixelShuffle):
                y = m(x)
                first = a * m.upscale_factor
                x = y[..., c - first:d - first]
            elif type(m).__name__ == "CropTo":
                x = x[..., :h_out, :]
            else:
                x = m(x)
        return x

    def width(self) -> int:
        """Columns computed at the widest stage, summed over the columns (the cost measure)."""
        if self._direct is not None:
            return len(self.columns)
        return int(sum(max(b - a for (a, b), _ in plan) for plan in self._plans))

