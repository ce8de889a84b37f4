"""The generated C latent model equals the Python paths: the float64 fast path
(estimator_fmu/fastpath.py) to 1e-12 relative, torch float32 to 1e-5; and its random numbers are
Philox4x32-10 (Random123's known answers) with the documented Box–Muller transform."""

import numpy as np
import pytest
import torch

from estimator_fmu.artifact import load_model
from estimator_fmu.fastpath import DenseStack, rk4_from_torch
from estimator_fmu.observability import CasadiJacobian

from .conftest import SHIPPED, TINY


def _states(model, M=64, seed=0):
    """Latent states about the card's steady state with a spread like a filter's."""
    rng = np.random.default_rng(seed)
    return model.xi_eq + 0.5 * rng.standard_normal((M, model.n))


@pytest.mark.parametrize("folder", [TINY, SHIPPED], ids=["tiny", "shipped"])
def test_forecast_and_heads_equal_the_fast_path(core_for, folder):
    model, core = load_model(folder), core_for(folder)
    E = _states(model)
    ref = rk4_from_torch(model.forecast, np.float64, 64)(E)
    got = core.forecast(E)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    L = DenseStack(model.loads, np.float64, 64)(E)
    np.testing.assert_allclose(core.loads(E), L, rtol=0, atol=1e-12 * np.abs(L).max())
    P = DenseStack(model.pressure, np.float64, 64)(E)  # the pressure head the filter observes with
    np.testing.assert_allclose(core.loads(E)[:, :11], P, rtol=0, atol=1e-12 * np.abs(P).max())
    with torch.no_grad():
        t = model.forecast(torch.as_tensor(E, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(got, t, rtol=0, atol=1e-5)


def test_jacobian_equals_casadi(core_for):
    model, core = load_model(TINY), core_for(TINY)
    E = _states(model, 8)
    ref = CasadiJacobian.from_torch(model.loads, rows=slice(0, 11))(E)
    np.testing.assert_allclose(core.jacobian(E), ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_tanh_to_round_off(core_for):
    core = core_for(TINY)
    x = np.concatenate([np.linspace(-25, 25, 4001), np.linspace(-0.7, 0.7, 2001), [0.0, -1e-300, 0.625, -0.625]])
    got = np.array([core.lib.lgn_tanh(v) for v in x])
    np.testing.assert_allclose(got, np.tanh(x), rtol=4.5e-16, atol=0)


# Random123 tests/kat_vectors, the philox4x32 10 lines (counter, key, output)
KAT = [((0, 0, 0, 0), (0, 0), (0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8)),
       ((0xffffffff,) * 4, (0xffffffff,) * 2, (0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd)),
       ((0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344), (0xa4093822, 0x299f31d0),
        (0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1))]


@pytest.mark.parametrize("ctr,key,out", KAT)
def test_philox_known_answers(core_for, ctr, key, out):
    assert core_for(TINY).philox(ctr, key) == list(out)


def test_normals_follow_the_stated_transform(core_for):
    """normal 2b, 2b+1 of stream (seed, k, purpose) from Philox block (b, 0, k, purpose), key (seed lo, hi)."""
    core = core_for(TINY)
    seed, k, purpose, count = 2**33 + 7, 5, 2, 9
    z = core.normals(seed, k, purpose, count)
    ref = []
    for b in range((count + 1) // 2):
        x = core.philox((b, 0, k, purpose), (seed & 0xffffffff, seed >> 32))
        u1 = (float((x[0] << 32 | x[1]) >> 11) + 0.5) * 2.0**-53
        u2 = float((x[2] << 32 | x[3]) >> 11) * 2.0**-53
        r = np.sqrt(-2 * np.log(u1))
        ref += [r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)]
    np.testing.assert_allclose(z, ref[:count], rtol=1e-14, atol=1e-15)
    big = core.normals(1, 1, 0, 200000)
    assert abs(big.mean()) < 0.01 and abs(big.std() - 1) < 0.01
    assert not np.array_equal(core.normals(1, 1, 1, 8), core.normals(1, 2, 1, 8))  # streams differ by cycle
