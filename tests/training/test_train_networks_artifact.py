"""Networks (Table A.1 shapes, any field shape) and the model artifact (round trip, named errors)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu.artifact import build_model, load_model, save_model
from estimator_fmu.errors import (
    ArtifactCorruptError,
    ArtifactMismatchError,
    ArtifactNotFoundError,
    ArtifactSchemaError,
    EstimatorError,
)
from estimator_fmu.networks import PAPER_ARCHITECTURE, build_networks
from training.train.config import CONFIGS

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


def test_paper_architecture_is_table_a1():
    nets = build_networks(PAPER_ARCHITECTURE, seed=0)
    enc = nets["encoder"]
    convs = [m for m in enc.conv if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 32, 16, 16, 8, 8, 4, 4]
    assert enc.head[0].in_features == 288 + 64  # flatten 288, kinematics 64: concat 352
    assert [m.out_features for m in enc.head if isinstance(m, torch.nn.Linear)] == [256, 128, 10]
    # Table A.1's decoder: Dense 128, 256, 288 → (4, 6, 12) → Conv 4, 4 → Up → Conv 8, 8 → Up →
    # Conv 16, 16 → Up → Conv 32, 32 → Conv 1 (weights, biases)
    dense = [(128, 10), (128,), (256, 128), (256,), (288, 256), (288,)]
    convs = [(4, 4), (4, 4), (8, 4), (8, 8), (16, 8), (16, 16), (32, 16), (32, 32), (1, 32)]
    paper_dec = dense + [s for o, i in convs for s in ((o, i, 3, 3), (o,))]
    assert [tuple(p.shape) for p in nets["decoder"].parameters()] == paper_dec
    xi = enc(torch.zeros(2, 1, 120, 240), torch.zeros(2, 2))
    assert xi.shape == (2, 10) and nets["decoder"](xi).shape == (2, 1, 120, 240)
    assert [m.out_features for m in nets["rhs"] if isinstance(m, torch.nn.Linear)] == [128, 256, 128, 10]
    assert [m.out_features for m in nets["f_inv"] if isinstance(m, torch.nn.Linear)] == [128, 128, 10]


@pytest.mark.parametrize("name", ["cpu", "tiny", "fixed-alpha"])
@pytest.mark.parametrize("shape", [(58, 133), (120, 240)])
def test_reduced_configs_return_the_exact_field_shape(name, shape):
    arch = CONFIGS[name].with_grid(shape, 11).architecture
    nets = build_networks(arch, seed=0)
    kin = torch.zeros(3, 2) if arch["kinematics"] else None
    xi = nets["encoder"](torch.zeros(3, 1, *shape), kin)
    assert nets["decoder"](xi).shape == (3, 1, *shape)


def test_fixture_grid_is_the_small_preset_solver_grid():
    card = json.loads((FIXTURE / "card.json").read_text())
    g = card["grid"]
    assert len(g["x"]) == 133 and len(g["y"]) == 58
    assert g["x"][0] == -1.0 and g["y"][0] == -0.7
    assert np.allclose(np.diff(g["x"]), 0.024) and np.allclose(np.diff(g["y"]), 0.024)
    assert card["architecture"]["field_shape"] == [58, 133]
    assert np.allclose(g["sensor_fraction"], (np.arange(1, 12) - 0.5) / 11)


def test_round_trip_is_bit_identical(tmp_path):
    m1 = load_model(FIXTURE)
    save_model(tmp_path / "m", m1, m1.card)
    m2 = load_model(tmp_path / "m")
    s1, s2 = m1.state_dict(), m2.state_dict()
    assert s1.keys() == s2.keys() and all(torch.equal(s1[k], s2[k]) for k in s1)
    assert m2.card == m1.card
    assert np.array_equal(m2.Q, m1.Q) and np.array_equal(m2.xi_eq, m1.xi_eq)
    assert (tmp_path / "m" / "weights.safetensors").read_bytes() == (FIXTURE / "weights.safetensors").read_bytes()
    xi = torch.zeros(1, m2.n)
    assert m2.decoder(xi).shape == (1, 1, *m2.field_shape)
    assert m2.loads(xi).shape == (1, 15) and m2.f_inv(torch.zeros(1, 11)).shape == (1, m2.n)
    assert m2.crop_x.shape == (133,) and m2.sensor_fractions.shape == (11,)
    cp = np.linspace(-1, 1, 11)
    assert np.allclose(m2.denormalise("cp", m2.normalise("cp", cp)), cp)


def test_model_runs_in_the_estimator_fast_path():
    from estimator_fmu.fastpath import latent_dynamics, pressure_observation

    m = load_model(FIXTURE)
    dyn, obs = latent_dynamics(m, Q=m.Q), pressure_observation(m)
    X = np.tile(m.xi_eq.astype(np.float32), (5, 1))
    with torch.no_grad():
        ref = m.forecast(torch.from_numpy(X)).numpy()
        cp = m.loads(torch.from_numpy(X))[:, :11].numpy()
    assert np.allclose(dyn.f(X), ref, atol=1e-5) and np.allclose(obs.h(X), cp, atol=1e-5)


def _copy(tmp_path) -> Path:
    d = tmp_path / "m"
    shutil.copytree(FIXTURE, d)
    return d


def _edit_card(d: Path, fn) -> None:
    card = json.loads((d / "card.json").read_text())
    fn(card)
    (d / "card.json").write_text(json.dumps(card))


def test_missing_artifacts_raise_not_found(tmp_path):
    with pytest.raises(ArtifactNotFoundError, match="no such model folder"):
        load_model(tmp_path / "nothing")
    d = _copy(tmp_path)
    (d / "weights.safetensors").unlink()
    with pytest.raises(ArtifactNotFoundError, match="weights.safetensors"):
        load_model(d)


def test_corrupt_files_raise_corrupt(tmp_path):
    d = _copy(tmp_path)
    (d / "card.json").write_text('{"schema_version": 1, "name": ')
    with pytest.raises(ArtifactCorruptError, match="not valid JSON"):
        load_model(d)
    d2 = tmp_path / "m2"
    shutil.copytree(FIXTURE, d2)
    data = (d2 / "weights.safetensors").read_bytes()
    (d2 / "weights.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactCorruptError, match="complete safetensors"):
        load_model(d2)


@pytest.mark.parametrize("edit, match", [
    (lambda c: c.update(schema_version=2), "schema_version 2"),
    (lambda c: c.pop("normalisation"), "lacks"),
    (lambda c: c["grid"]["x"].pop(), "field_shape"),
    (lambda c: c["process_noise"].update(Q=[[1.0]]), "process_noise.Q"),
    (lambda c: c["forecast"].update(integrator="leapfrog"), "integrator"),
])
def test_bad_cards_raise_schema_errors(tmp_path, edit, match):
    d = _copy(tmp_path)
    _edit_card(d, edit)
    with pytest.raises(ArtifactSchemaError, match=match):
        load_model(d)


def test_weights_that_disagree_with_the_card_raise_mismatch(tmp_path):
    from safetensors.torch import load_file, save_file

    d = _copy(tmp_path)
    state = load_file(str(d / "weights.safetensors"))
    extra = dict(state, **{"decoder.99.weight": torch.zeros(2)})
    save_file(extra, str(d / "weights.safetensors"))
    with pytest.raises(ArtifactMismatchError, match="unexpected"):
        load_model(d)
    key = "encoder.head.0.weight"
    bad = dict(state, **{key: torch.zeros(state[key].shape[0], state[key].shape[1] + 1)})
    save_file(bad, str(d / "weights.safetensors"))
    with pytest.raises(ArtifactMismatchError, match="shape"):
        load_model(d)
    _edit_card(d, lambda c: c["architecture"].update(latent_dim=5))  # card now wants n = 5
    save_file(state, str(d / "weights.safetensors"))
    with pytest.raises(EstimatorError):
        load_model(d)


def test_save_is_atomic_and_refuses_a_bad_card(tmp_path):
    m = load_model(FIXTURE)
    card = json.loads(json.dumps(m.card))
    card["architecture"]["latent_dim"] = 3
    with pytest.raises(EstimatorError):
        save_model(tmp_path / "m", m, card)
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    build_model(m.card)  # the fixture's own card builds
