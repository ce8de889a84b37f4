"""The recovery from the training catalogue (``estimator_fmu.recovery``; in ``OnlineEstimator.step``).

The rule on small hand-made tables (the check's count, floor, ratio and cadence, the tie order), then
the shipped model's session: an ensemble placed at a catalogue state at α ≈ 30° while the readings
are the steady α = 0 flow's is moved back at the third check (cycle 30), its anomalies kept; with
``recovery_ratio`` 0, or a model without a catalogue, it is not. The catalogue file is checked
against the card (missing, altered, wrong dtype)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from estimator_fmu import recovery
from estimator_fmu.errors import ArtifactCorruptError, ArtifactMismatchError, ArtifactNotFoundError, ArtifactSchemaError
from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
from estimator_fmu.recovery import EVERY, PERSIST, Recovery, best_states, misfit
from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / SHIPPED_MODEL
TINY = ROOT / "tests" / "fixtures" / "model-tiny"


def test_misfit_skips_missing_sensors_and_whitens():
    C = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    y = np.array([1.0, np.nan, 0.0])
    R = np.array([1.0, 1.0, 4.0])
    np.testing.assert_allclose(misfit(C, y, R), [9.0 / 4 / 2, 1.0 / 2])


def test_best_states_ascending_ties_to_the_lower_index():
    J = np.array([3.0, 1.0, 2.0, 1.0, 0.5])
    assert best_states(J, 3).tolist() == [4, 1, 3]


def _table(n=2, N=20):
    """Catalogue states i with ξ = (i, -i) and Cp = (i, i, i)."""
    xi = np.stack([np.arange(N), -np.arange(N)], 1).astype(float)
    cp = np.repeat(np.arange(N, dtype=float)[:, None], 3, 1)
    return xi, cp


def test_the_check_moves_after_persist_failed_checks_in_a_row():
    xi, cp = _table()
    rec = Recovery(xi, cp, ratio=4.0)
    R = np.ones(3)
    y = np.full(3, 15.0)  # catalogue state 15 fits exactly
    members = np.zeros((5, 3))  # the ensemble reads 0: misfit 225
    targets = [rec.check(k, y, R, members) for k in range(1, EVERY * PERSIST + 1)]
    assert all(t is None for t in targets[:-1])
    # the 10 best: 15, then 14 and 16, 13 and 17, … (ties: the lower index first)
    np.testing.assert_allclose(targets[-1], xi[[15, 14, 16, 13, 17, 12, 18, 11, 19, 10]].mean(axis=0))
    assert rec.total == 1 and rec.count == 0
    assert rec.last == (225.0, 0.0)


def test_a_passing_check_restarts_the_count():
    xi, cp = _table()
    R, bad, members = np.ones(3), np.full(3, 15.0), np.zeros((5, 3))
    rec = Recovery(xi, cp, ratio=4.0)
    rec.check(EVERY, bad, R, members)
    rec.check(2 * EVERY, bad, R, members)
    assert rec.count == 2
    assert rec.check(3 * EVERY, np.full(3, np.nan), R, members) is None and rec.count == 0  # nothing read
    rec.check(4 * EVERY, bad, R, members)
    assert rec.check(5 * EVERY, np.full(3, 0.05), R, members) is None and rec.count == 0  # below the floor
    rec.check(6 * EVERY, bad, R, members)
    fits = np.full(3, 0.6)  # the ensemble (0) misfit 0.36; the best state (1) 0.16: not 4 times better
    assert rec.check(7 * EVERY, fits, R, members) is None and rec.count == 0
    assert rec.total == 0


@pytest.fixture(scope="module")
def shipped():
    from estimator_fmu.artifact import load_model

    return load_model(MODEL)


def _lost_run(model, K=40, **kw):
    """M = 30, Σ_y = the sensor noise alone; the ensemble placed at the catalogue state at the end of
    the first training case (α ≈ 30°); the readings: the steady α = 0 flow's Cp plus noise."""
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=30, seed=3, model_error=False, **kw))
    cp0 = est.summary()["Cp"][0]
    E0 = est.E - est.E.mean(axis=0) + model.catalogue[124]
    est.E = E0.copy()
    alpha0 = est.summary()["alpha"][0]
    rng = np.random.default_rng(0)
    moved = []
    for k in range(1, K + 1):
        before = est.E
        est.step(cp0 + 0.01 * rng.standard_normal(11))
        if est.messages:
            moved.append((k, before, est.messages))
    return est, alpha0, moved


def test_shipped_card_holds_its_catalogue(shipped):
    block = shipped.card["recovery_catalogue"]
    assert shipped.catalogue.shape == (block["n_states"], shipped.n)
    assert block["split"] == "train" and block["n_cases"] == len(shipped.card["split"]["train"])


def test_a_lost_ensemble_is_moved_back(shipped):
    est, alpha0, moved = _lost_run(shipped)
    assert math.degrees(alpha0) > 25
    assert [k for k, _, _ in moved] == [EVERY * PERSIST] and est.recoveries == 1
    assert "ensemble moved to the training catalogue" in moved[0][2][0]
    assert abs(math.degrees(est.summary()["alpha"][0])) < 3  # back at the steady α = 0


def test_without_the_recovery_it_stays_lost(shipped):
    est, _, moved = _lost_run(shipped, recovery_ratio=0.0)
    assert moved == [] and est.recoveries == 0
    assert math.degrees(est.summary()["alpha"][0]) > 20


def test_the_move_keeps_the_anomalies(shipped, monkeypatch):
    captured = {}
    real = Recovery.check

    def spy(self, k, y, R, cp):
        target = real(self, k, y, R, cp)
        if target is not None:
            captured["target"] = target
        return target

    monkeypatch.setattr(Recovery, "check", spy)
    est = OnlineEstimator(shipped, EstimatorSettings(ensemble_size=30, seed=3, model_error=False))
    est.E = est.E - est.E.mean(axis=0) + shipped.catalogue[124]
    cp0 = OnlineEstimator(shipped, EstimatorSettings(ensemble_size=30)).summary()["Cp"][0]
    seen = {}
    analysis = est.enkf.analysis

    def keep(*a, **kw):  # the analysis ensemble of each cycle, before any move
        E, info = analysis(*a, **kw)
        seen["E"] = E
        return E, info

    est.enkf.analysis = keep
    rng = np.random.default_rng(0)
    for _ in range(EVERY * PERSIST):
        est.step(cp0 + 0.01 * rng.standard_normal(11))
    assert est.recoveries == 1
    np.testing.assert_allclose(est.E.mean(axis=0), captured["target"], atol=1e-12)
    np.testing.assert_allclose(est.E - est.E.mean(axis=0), seen["E"] - seen["E"].mean(axis=0), atol=1e-12)


def test_a_model_without_catalogue_never_moves():
    from estimator_fmu.artifact import load_model

    tiny = load_model(TINY)
    assert tiny.catalogue is None
    est = OnlineEstimator(tiny, EstimatorSettings(ensemble_size=20))
    assert est.recovery is None and est.recoveries == 0


def _copy(tmp_path) -> Path:
    dst = tmp_path / "m"
    shutil.copytree(MODEL, dst, ignore=shutil.ignore_patterns("*.png", "log.jsonl"))
    return dst


def test_catalogue_file_checked_against_the_card(tmp_path):
    from safetensors.numpy import save

    from estimator_fmu.artifact import load_model

    folder = _copy(tmp_path)
    path = folder / recovery.FILE
    good = path.read_bytes()
    path.write_bytes(good[:-8] + b"\0" * 8)
    with pytest.raises(ArtifactCorruptError, match="sha256"):
        load_model(folder)
    path.unlink()
    with pytest.raises(ArtifactNotFoundError, match="recovery catalogue"):
        load_model(folder)
    card = json.loads((folder / "card.json").read_text())
    xi = np.zeros((card["recovery_catalogue"]["n_states"], 10), np.float32)  # float32: not the format
    data = save({"xi": xi})
    path.write_bytes(data)
    import hashlib

    card["recovery_catalogue"]["sha256"] = hashlib.sha256(data).hexdigest()
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(ArtifactMismatchError, match="float16"):
        load_model(folder)
    card["recovery_catalogue"]["file"] = "../elsewhere.safetensors"
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(ArtifactSchemaError, match="recovery_catalogue"):
        load_model(folder)
