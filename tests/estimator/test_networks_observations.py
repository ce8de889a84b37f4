"""Network shapes, numpy fast path vs torch, masks/shadow geometry, operator composition."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu import observations as ob
from estimator_fmu.artifact import load_model
from estimator_fmu.fastpath import DenseStack, latent_dynamics, pressure_observation, rk4_from_torch
from estimator_fmu.networks import LOADS_OUTPUTS, PAPER_ARCHITECTURE, NeuralODEStep, build_networks, pressure_head
from estimator_fmu.summaries import summarize
from solver_fmu.config import SolverConfig
from solver_fmu.io import body_geometry

# Test geometry: the paper's crop nodes (Δx = 0.02 from the crop's lower-left corner; the contract test
# checks them against the solver) and the solver's NACA 0012 outline; the estimator takes both as data.
X = -1.5 + 0.02 * np.arange(240)
Y = -1.2 + 0.02 * np.arange(120)
_geo = body_geometry(SolverConfig(), ())
OUTLINE = np.stack([_geo["outline_x"], _geo["outline_y"]], axis=1)
PIVOT = (0.25, 0.0)
GEO = (X, Y, OUTLINE, PIVOT)
FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture(scope="module")
def model():
    """The tiny fixture model (latent n = 4, its own crop): the trainable path's networks."""
    return load_model(FIXTURE)


def test_shapes_match_the_paper():
    nets = build_networks(PAPER_ARCHITECTURE, seed=3)
    lin = lambda m: [(l.in_features, l.out_features) for l in m if isinstance(l, torch.nn.Linear)]  # noqa: E731,E501
    assert lin(nets["loads"]) == [(10, 64), (64, 64), (64, 32), (32, 15)]
    assert lin(pressure_head(nets["loads"])) == [(10, 64), (64, 64), (64, 32), (32, 11)]
    assert lin(nets["rhs"]) == [(10, 128), (128, 256), (256, 128), (128, 10)]
    x = torch.zeros(2, 10)
    assert nets["decoder"](x).shape == (2, 1, 120, 240)
    convs = [m.out_channels for m in nets["decoder"] if isinstance(m, torch.nn.Conv2d)]
    assert convs == [4, 4, 8, 8, 16, 16, 32, 32, 1]
    assert NeuralODEStep(nets["rhs"], 0.024)(x).shape == (2, 10)


def test_seeded_and_global_rng_untouched():
    torch.manual_seed(123)
    a = torch.rand(1)
    torch.manual_seed(123)
    m1 = build_networks(PAPER_ARCHITECTURE, seed=5)
    b = torch.rand(1)
    m2 = build_networks(PAPER_ARCHITECTURE, seed=5)
    assert torch.equal(a, b)
    for net in m1:
        for p, q in zip(m1[net].parameters(), m2[net].parameters(), strict=True):
            assert torch.equal(p, q)
    assert torch.all(m1["loads"][0].bias == 0)


def test_fastpath_matches_torch(model):
    E = np.random.default_rng(0).standard_normal((37, model.n)).astype(np.float32)
    with torch.no_grad():
        ref_cp = model.pressure(torch.from_numpy(E)).numpy()
        ref_f = model.forecast(torch.from_numpy(E)).numpy()
    np.testing.assert_allclose(DenseStack(model.pressure)(E), ref_cp, atol=2e-6)
    np.testing.assert_allclose(rk4_from_torch(model.forecast)(E), ref_f, atol=2e-6)
    np.testing.assert_allclose(pressure_observation(model).h(E), ref_cp, atol=2e-6)
    np.testing.assert_allclose(ob.pressure(model.loads).h(E), ref_cp, atol=2e-6)
    dyn = latent_dynamics(model)
    np.testing.assert_allclose(dyn.f(E, 0.0), ref_f, atol=2e-6)
    euler = NeuralODEStep(model.forecast.rhs, model.forecast.dt, "euler")
    with torch.no_grad():
        ref_e = euler(torch.from_numpy(E)).numpy()
    np.testing.assert_allclose(rk4_from_torch(euler)(E), ref_e, atol=2e-6)
    assert np.abs(ref_e - ref_f).max() > 1e-6  # the two steps differ: the Euler path is really taken


def test_grid_and_slices():
    x, y = ob.crop_grid(X, Y)
    assert np.array_equal(x, X) and np.array_equal(y, Y)  # the given nodes, not a linspace over the edges
    m = ob.slice_mask(X, Y, [-0.3, 0.5, 1.1])
    assert m.shape == (120, 240)
    assert m.sum() == 3 * 120 and np.all(m.sum(axis=0)[m.any(axis=0)] == 120)
    cols = np.flatnonzero(m.any(axis=0))
    np.testing.assert_allclose(x[cols], [-0.3, 0.5, 1.1], atol=1e-9)  # nodes at these x exist: exact
    with pytest.raises(ValueError, match="strictly increasing"):
        ob.crop_grid(X[::-1], Y)


def test_outline_rotation_nose_up_is_clockwise():
    p0, p = ob.body_outline(OUTLINE, 0.0, PIVOT), ob.body_outline(OUTLINE, np.deg2rad(20), PIVOT)
    assert np.array_equal(p0[0], p0[-1])  # closed
    le = np.argmin(p0[:, 0])
    np.testing.assert_allclose(p0[le], [0, 0], atol=1e-12)
    assert p[le, 1] > 0.08 and p[0, 1] < -0.25  # nose up, trailing edge down
    np.testing.assert_allclose(np.max(p0[:, 1]), 0.06, atol=2e-4)  # 12 % thick
    # the quarter-chord pivot does not move
    np.testing.assert_allclose(ob.body_outline(OUTLINE, 0.7, PIVOT)[le] - [0.25, 0], np.array(
        [[np.cos(0.7), np.sin(0.7)], [-np.sin(0.7), np.cos(0.7)]]) @ [-0.25, 0], atol=1e-12)


@pytest.mark.parametrize("alpha_deg", [0.0, 20.0])
def test_shadow_beneath_body_for_sheet_from_above(alpha_deg):
    a = np.deg2rad(alpha_deg)
    x, y = ob.crop_grid(X, Y)
    XX, YY = np.meshgrid(x, y)
    body, sh = ob.body_mask(*GEO, a), ob.shadow_mask(*GEO, a, "above")
    assert body.sum() > 50 and np.all(sh[body])  # body is inside the masked region
    poly = ob.body_outline(OUTLINE, a, PIVOT)
    # shadowed nodes lie under the body: within its x-extent and below its top
    assert XX[sh].min() >= poly[:, 0].min() - 1e-9 and XX[sh].max() <= poly[:, 0].max() + 1e-9
    assert YY[sh].max() <= poly[:, 1].max() + 1e-9
    # every shadowed column reaches down to the bottom edge of the crop
    assert np.all(sh[0, sh.any(axis=0)])
    # nodes just above the body are lit
    top = poly[np.argmax(poly[:, 1])]
    j, i = np.argmin(abs(x - top[0])), np.searchsorted(y, top[1] + 0.05)
    assert not sh[i, j]
    below = ob.shadow_mask(*GEO, a, "below")
    assert np.all(below[body]) and YY[below & ~body].min() >= poly[:, 1].min() - 1e-9
    assert ob.shadow_mask(*GEO, a, -np.pi / 2).sum() == sh.sum()
    piv = ob.piv_mask(*GEO, a)
    assert piv.sum() == 120 * 240 - sh.sum()
    if alpha_deg == 20.0:
        assert 2.0e4 < piv.sum() < 2.9e4  # d ≈ 2·10⁴ (paper §3.2)


def test_concat_blocks_and_variances(model):
    x, y = model.crop_x, model.crop_y
    ny = len(y)
    p = ob.pressure(model.loads)
    v = ob.masked_vorticity(model.vorticity, ob.slice_mask(x, y, [-0.3]), field_shape=model.field_shape)
    h = ob.concat(p, v)
    assert h.d == 11 + ny
    assert h.blocks == (("pressure", slice(0, 11)), ("vorticity", slice(11, 11 + ny)))
    np.testing.assert_array_equal(h.R.variances[:11], 1e-4)
    np.testing.assert_array_equal(h.R.variances[11:], 1e-1)
    E = np.random.default_rng(1).standard_normal((3, model.n)).astype(np.float32)
    obs = h.h(E)
    np.testing.assert_allclose(obs[:, :11], p.h(E))
    with torch.no_grad():
        w = model.vorticity(torch.from_numpy(E)).numpy()[:, 0]
    col = np.argmin(abs(x + 0.3))
    np.testing.assert_allclose(obs[:, 11:], w[:, :, col], atol=1e-6)


def test_mask_errors():
    with pytest.raises(ValueError, match=r"mask: shape \(10, 10\)"):
        ob.masked_vorticity(None, np.ones((10, 10), bool), field_shape=(120, 240))
    with pytest.raises(ValueError, match="slice x"):
        ob.slice_mask(X, Y, [5.0])


def test_summaries_one_pass_matches_numpy(model):
    E = np.random.default_rng(2).standard_normal((50, model.n)).astype(np.float64)
    head = DenseStack(model.loads, np.float64, 64)
    full = head(E).copy()
    for batch in (7, 256):
        s = summarize(E, lambda X: head(X).copy(), batch=batch)
        np.testing.assert_allclose(s.mean, full.mean(0), atol=1e-12)
        np.testing.assert_allclose(s.std, full.std(0, ddof=1), atol=1e-12)
        np.testing.assert_allclose(s.upper - s.lower, 4 * full.std(0, ddof=1), atol=1e-12)
    ny, nx = model.field_shape
    vort = ob.masked_vorticity(model.vorticity, np.ones((ny, nx), bool), batch=8, field_shape=model.field_shape)
    E32 = E[:10].astype(np.float32)
    s = summarize(E32, vort.h, batch=4)
    # reference: the same batches decoded and stacked (the decoder's float32 output depends on
    # the batch), moments by numpy in float64
    field = np.concatenate([np.array(vort.h(E32[i:i + 4]), dtype=np.float64) for i in range(0, 10, 4)])
    assert s.mean.shape == (ny * nx,)
    np.testing.assert_allclose(s.mean, field.mean(0), rtol=0, atol=1e-9 * np.abs(field).max())
    np.testing.assert_allclose(s.std, field.std(0, ddof=1), rtol=0, atol=1e-6 * field.std(0, ddof=1).max())
    assert LOADS_OUTPUTS["CL"] == slice(11, 12)
