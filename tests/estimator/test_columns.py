"""ColumnDecoder (estimator_fmu.columns): the decoder on a few columns equals the full decode
restricted to them, for every shipped architecture, at the domain edges and inside."""

import numpy as np
import pytest
import torch
from torch import nn

from estimator_fmu.columns import ColumnDecoder
from estimator_fmu.errors import ConfigError
from estimator_fmu.networks import build_vorticity_decoder
from estimator_fmu.observations import column_vorticity, masked_vorticity
from training.train.config import CONFIGS

FIELD = (120, 240)
COLUMNS = [0, 1, 2, 3, 59, 60, 61, 119, 120, 150, 235, 236, 237, 238, 239]


def _decoder(name: str, seed: int = 0) -> tuple[nn.Sequential, int]:
    arch = CONFIGS[name].with_grid(FIELD, 11).architecture
    torch.manual_seed(seed)
    dec = build_vorticity_decoder(arch)
    with torch.no_grad():  # weights far from Xavier's: every layer's contribution shows
        for p in dec.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return dec.eval(), int(arch["latent_dim"])


@pytest.mark.parametrize("name", ["cpu", "paper", "fixed-alpha", "tiny"])
def test_columns_equal_full_decode(name):
    dec, n = _decoder(name)
    xi = torch.randn(5, n, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        full = dec(xi)[:, 0]
    part = ColumnDecoder(dec, COLUMNS, FIELD)(xi)
    assert part.shape == (5, FIELD[0], len(COLUMNS))
    # float32 rounding only (the convolutions sum in another order on a narrower input)
    np.testing.assert_allclose(part.numpy(), full[..., COLUMNS].numpy(), rtol=0, atol=2e-6 * float(full.abs().max()))


def test_column_operator_equals_masked_operator():
    dec, n = _decoder("cpu", seed=3)
    cols = [200, 17, 90]  # any order: the operator's is the mask's (row-major, columns ascending)
    mask = np.zeros(FIELD, bool)
    mask[:, cols] = True
    E = np.random.default_rng(2).normal(size=(9, n))
    a = column_vorticity(dec, cols, 0.1, field_shape=FIELD)
    b = masked_vorticity(dec, mask, 0.1, field_shape=FIELD)
    assert a.d == b.d == 3 * FIELD[0]
    np.testing.assert_allclose(a.h(E), b.h(E), rtol=0, atol=1e-5)
    np.testing.assert_array_equal(a.R.variances, b.R.variances)


def test_unknown_layers_and_bad_columns_are_refused():
    dec, _ = _decoder("cpu")
    with pytest.raises(ConfigError, match="columns"):
        ColumnDecoder(dec, [240], FIELD)
    with pytest.raises(ConfigError, match="columns"):
        ColumnDecoder(dec, [], FIELD)
    bad = nn.Sequential(*list(dec)[:-2], nn.Conv2d(16, 16, kernel_size=5, padding=2), *list(dec)[-2:])
    with pytest.raises(ConfigError, match="3 × 3"):
        ColumnDecoder(bad, [3], FIELD)
    with pytest.raises(ConfigError, match="field_shape"):
        ColumnDecoder(dec, [3], (120, 200))
