"""Issue 24: the autoencoder's window sampler and learning-rate schedule, the POD basis and
projection, and the POD architecture variant through save_model / load_model."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu.artifact import TrainedModel, load_model, save_model
from estimator_fmu.errors import ConfigError
from estimator_fmu.networks import NeuralODEStep, build_networks, check_architecture, set_pod_basis
from training.train.losses import autoencoder_terms, mse
from training.train.pod import coefficient_case, pod_basis, projection_error
from training.train.stages import cosine_factor, window_plan, window_starts

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


# ------------------------------------------------------------------------------ windows
@pytest.mark.parametrize("T, W", [(250, 25), (40, 7), (10, 10), (11, 3)])
def test_windows_cover_every_snapshot_with_a_fixed_count(T, W):
    counts = set()
    for seed in range(20):
        starts = window_starts(T, W, np.random.default_rng(seed))
        counts.add(len(starts))
        assert all(0 <= s <= T - W for s in starts)
        seen = np.zeros(T, bool)
        for s in starts:
            seen[s:s + W] = True
        assert seen.all(), (seed, starts)
    assert counts == {-(-T // W) + 1}


def test_window_plan_is_a_function_of_its_generator_and_mixes_cases():
    a = window_plan([40] * 5, 6, 4, np.random.default_rng([0, 0, 3]))
    b = window_plan([40] * 5, 6, 4, np.random.default_rng([0, 0, 3]))
    c = window_plan([40] * 5, 6, 4, np.random.default_rng([0, 0, 4]))
    assert a == b and a != c
    assert len(a) == len(c) == -(-5 * 8 // 4)
    assert len({i for i, _ in a[0]}) > 1  # one step sees windows of several cases
    assert sorted(i for batch in a for i, _ in batch) == sorted(list(range(5)) * 8)


def test_window_sampler_refuses_a_window_shorter_than_the_temporal_term():
    with pytest.raises(ValueError, match="3 ≤ window"):
        window_starts(40, 2, np.random.default_rng(0))


def test_cosine_schedule_warms_up_then_decays_to_the_floor():
    f = cosine_factor(0.1, 0.05)
    K = 100
    assert f(0, K) == pytest.approx(0.1) and f(9, K) == pytest.approx(1.0)
    assert f(10, K) == pytest.approx(1.0) and f(K, K) == pytest.approx(0.05)
    vals = [f(k, K) for k in range(10, K)]
    assert all(x >= y for x, y in zip(vals, vals[1:], strict=False))


def test_windowed_temporal_term_stays_inside_each_window():
    kin = False
    arch = dict(json.loads((FIXTURE / "card.json").read_text())["architecture"], kinematics=kin)
    nets = build_networks(arch, seed=0)
    T, (ny, nx) = 12, arch["field_shape"]
    g = torch.Generator().manual_seed(0)
    batch = {"vorticity": torch.randn(T, ny, nx, generator=g), "cp": torch.randn(T, 11, generator=g),
             **{k: torch.randn(T, generator=g) for k in ("cl", "cd", "alpha", "alpha_dot")}}
    with torch.no_grad():
        xi = nets["encoder"](batch["vorticity"][:, None], None)
        whole = autoencoder_terms(nets, batch, kin)["temporal"]
        win = autoencoder_terms(nets, batch, kin, window=4)["temporal"]
    d2 = xi[2:] - 2 * xi[1:-1] + xi[:-2]
    assert torch.allclose(whole, torch.mean(d2 ** 2))
    inside = [t for t in range(T - 2) if t % 4 < 2]  # second differences not crossing a window edge
    assert torch.allclose(win, torch.mean(d2[inside] ** 2))
    assert not torch.allclose(win, whole)


# ------------------------------------------------------------------------------ POD
def _low_rank(r=4, T=30, shape=(9, 14), cases=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    P = shape[0] * shape[1]
    phi = torch.linalg.qr(torch.randn(P, r, generator=g, dtype=torch.float64)).Q.T  # (r, P)
    mu = 3.0 + torch.randn(P, generator=g, dtype=torch.float64)
    amp = torch.tensor([8.0, 4.0, 2.0, 1.0, 0.5, 0.25][:r], dtype=torch.float64)
    out = []
    for _ in range(cases):
        a = torch.randn(T, r, generator=g, dtype=torch.float64) * amp
        out.append((mu + a @ phi).reshape(T, *shape).float())
    return out, phi, mu


def test_pod_basis_recovers_a_low_rank_family_and_its_projection_error():
    fields, phi, mu = _low_rank()
    b = pod_basis(fields, 4, seed=1)
    V = b["modes"].double()
    assert torch.allclose(V @ V.T, torch.eye(4, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(b["mean"].double(), torch.cat([f.reshape(30, -1) for f in fields]).double().mean(0),
                          atol=1e-4)
    # the span is the family's: projecting φ on V keeps it
    assert torch.allclose((phi @ V.T) @ V, phi, atol=1e-4)
    eps = projection_error(b, fields, [0, 2, 4])
    assert eps[4] < 1e-4 < eps[2] < eps[0]
    # ε with k modes by hand: the residual is the coefficients beyond k
    X = torch.cat([f.reshape(30, -1) for f in fields]).double()
    c = (X - b["mean"].double()) @ V.T
    hand = torch.mean(torch.linalg.vector_norm(c[:, 2:], dim=1) / torch.linalg.vector_norm(X, dim=1))
    assert eps[2] == pytest.approx(float(hand), rel=1e-4)
    assert torch.allclose(b["scale"].double(), torch.sqrt(torch.mean(c ** 2, 0)), rtol=1e-4)


def _pod_arch(modes=6):
    arch = dict(json.loads((FIXTURE / "card.json").read_text())["architecture"])
    return check_architecture(dict(arch, family="pod", pod_modes=modes))


def _pod_nets(modes=6, seed=0):
    arch = _pod_arch(modes)
    fields, _, _ = _low_rank(r=5, T=20, shape=tuple(arch["field_shape"]), cases=2, seed=seed)
    nets = build_networks(arch, seed=seed)
    b = pod_basis(fields, modes, seed=seed)
    set_pod_basis(nets["decoder"], b["mean"], b["modes"], b["scale"])
    return arch, nets, fields


def test_the_coefficient_space_vorticity_loss_equals_the_field_loss():
    arch, nets, fields = _pod_nets(modes=3)  # 3 of 5 modes: a non-zero residual
    T = fields[0].shape[0]
    case = {"vorticity": fields[0], "cp": torch.zeros(T, 11), **{k: torch.zeros(T) for k in
                                                                   ("cl", "cd", "alpha", "alpha_dot")}}
    cc = coefficient_case(nets["decoder"], case)
    assert "vorticity" not in cc and cc["pod_q"].shape == (T, 3) and float(cc["pod_residual"].min()) > 0
    with torch.no_grad():
        kin = torch.zeros(T, 2)
        field = autoencoder_terms(nets, case, True)
        coeff = autoencoder_terms(nets, cc, True)
        xi = nets["encoder"](fields[0][:, None], kin)
        direct = mse(nets["decoder"](xi), fields[0][:, None])
    assert float(coeff["vorticity"]) == pytest.approx(float(direct), rel=1e-4)
    for k in field:
        assert float(coeff[k]) == pytest.approx(float(field[k]), rel=1e-4, abs=1e-7), k


def test_pod_architecture_is_checked():
    arch = _pod_arch()
    with pytest.raises(ConfigError, match="family"):
        check_architecture(dict(arch, family="fourier"))
    with pytest.raises(ConfigError, match="pod_modes"):
        check_architecture(dict(arch, pod_modes=0))
    with pytest.raises(ConfigError, match="pod_modes"):
        check_architecture({k: v for k, v in arch.items() if k != "pod_modes"})


def test_pod_model_round_trips_through_save_and_load(tmp_path):
    from estimator_fmu.columns import ColumnDecoder

    arch, nets, fields = _pod_nets()
    card = copy.deepcopy(json.loads((FIXTURE / "card.json").read_text()))
    card["architecture"] = arch
    n = arch["latent_dim"]
    model = TrainedModel(card=card, encoder=nets["encoder"], decoder=nets["decoder"], loads=nets["loads"],
                         f_inv=nets["f_inv"], forecast=NeuralODEStep(nets["rhs"], 0.024),
                         Q=np.eye(n), xi_eq=np.zeros(n))
    state = model.state_dict()
    assert {"decoder.mean", "decoder.modes", "decoder.scale"} <= set(state)
    assert not [k for k in state if k.startswith("encoder.") and ("modes" in k or "mean" in k)]  # stored once
    save_model(tmp_path / "m", model, card)
    m2 = load_model(tmp_path / "m")
    s2 = m2.state_dict()
    assert s2.keys() == state.keys() and all(torch.equal(state[k], s2[k]) for k in state)
    omega = fields[1][:4, None]
    kin = torch.rand(4, 2)
    with torch.no_grad():
        xi1, xi2 = nets["encoder"](omega, kin), m2.encoder(omega, kin)
        assert torch.equal(xi1, xi2)  # the loaded encoder projects on the loaded basis
        w1, w2 = nets["decoder"](xi1), m2.decoder(xi2)
    assert torch.equal(w1, w2) and w2.shape == (4, 1, *m2.field_shape)
    cols = [0, 7, m2.field_shape[1] - 1]
    part = ColumnDecoder(m2.decoder, cols, m2.field_shape)(xi2)
    assert torch.allclose(part, w2[:, 0][..., cols], atol=1e-5)
