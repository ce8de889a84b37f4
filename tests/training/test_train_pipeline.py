"""The whole training pipeline on a synthetic small-preset dataset: it trains (losses fall),
writes a loadable model, resumes after kill -9 to the same weights, refuses foreign
checkpoints; CUDA smoke test of the paper config."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu.artifact import load_model
from training.train.config import CONFIGS
from training.train.errors import CheckpointMismatchError
from training.train.pipeline import train, work_dir

ROOT = Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "model-tiny"
# windows of consecutive snapshots, a cosine schedule, noise regularisation and AdamW: kill-and-resume
# must reproduce all of them
TINY = CONFIGS["tiny"].replace(ae_epochs=5, fc_epochs=10, fc_lr=3e-3, ae_window=8, ae_batch_windows=3,
                               ae_schedule="cosine", ae_warmup=0.1, ae_lr_floor=0.1,
                               ae_latent_noise=0.05, ae_input_noise=0.05, ae_weight_decay=1e-3)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from training.fixture import synthetic_dataset

    g = json.loads((FIXTURE / "card.json").read_text())["grid"]
    grid = {k: np.asarray(g[k]) for k in ("x", "y", "sensor_fraction")}
    return synthetic_dataset(tmp_path_factory.mktemp("syn") / "data", grid, n_cases=6)


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    return train(dataset, TINY, tmp_path_factory.mktemp("m") / "model", progress=False)


def test_tiny_config_trains_end_to_end(trained):
    m = load_model(trained)
    h = m.card["training"]["history"]
    for stage in ("autoencoder", "forecast"):
        assert h[stage][-1]["train"] < 0.8 * h[stage][0]["train"], stage
        assert h[stage][-1]["val"] < h[stage][0]["val"], stage
    s = m.card["split"]
    assert len(s["train"]) == 4 and len(s["validation"]) == 1 and len(s["test"]) == 1
    assert m.card["metrics"]["test"]["cases"] == s["test"]
    assert np.all(np.linalg.eigvalsh(m.Q) >= -1e-12) and m.Q.shape == (4, 4)
    assert m.card["forecast"]["integrator"] == "rk4" and m.card["forecast"]["dt"] == pytest.approx(0.024)
    assert (trained / "log.jsonl").is_file() and (trained / "training_curves.png").is_file()
    lines = [json.loads(x) for x in (trained / "log.jsonl").read_text().splitlines()]
    assert sum(1 for r in lines if r.get("stage") == "autoencoder" and "epoch" in r and "train" in r) == 5


def test_rerun_resumes_finished_stages_without_training(dataset, trained):
    t = time.monotonic()
    again = train(dataset, TINY, trained, progress=False)
    m1, m2 = load_model(trained), load_model(again)
    assert all(torch.equal(a, b) for a, b in zip(m1.state_dict().values(), m2.state_dict().values(), strict=True))
    assert time.monotonic() - t < 30


def test_a_checkpoint_of_another_config_is_refused(dataset, trained):
    with pytest.raises(CheckpointMismatchError, match="--fresh"):
        train(dataset, TINY.replace(ae_lr=2e-3), trained, progress=False)


def _cli(dataset, cfg_file, out):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "orchestration.cli", "train", "--data", str(dataset),
                             "--config", str(cfg_file), "--out", str(out), "--quiet"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def test_kill_and_resume_gives_the_uninterrupted_weights(dataset, trained, tmp_path):
    cfg_file = tmp_path / "tiny.json"
    cfg_file.write_text(json.dumps(TINY.to_dict()))
    out = tmp_path / "killed"
    ckpt = work_dir(out) / "autoencoder.pt"
    proc = _cli(dataset, cfg_file, out)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if ckpt.exists() and ckpt.stat().st_size > 0:
            time.sleep(0.3)  # a few steps more: killed mid-stage, not at its first checkpoint
            break
        time.sleep(0.01)
    assert proc.poll() is None, proc.stdout.read().decode()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    state = torch.load(ckpt, weights_only=True)
    assert not state["done"], "killed after the stage ended: the test would prove nothing"
    proc = _cli(dataset, cfg_file, out)
    log, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, log.decode()
    events = [json.loads(x) for x in (work_dir(out) / "log.jsonl").read_text().splitlines()]
    assert any(e.get("event") == "resume" for e in events)
    a, b = load_model(trained).state_dict(), load_model(out).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert load_model(out).card["metrics"]["test"]["epsilon_mean"] == \
        load_model(trained).card["metrics"]["test"]["epsilon_mean"]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device (CI has none)")
def test_paper_config_trains_on_cuda():
    from estimator_fmu.networks import build_networks
    from training.train.config import AE_WEIGHTS
    from training.train.losses import autoencoder_terms, weighted_sum

    cfg = CONFIGS["paper"].with_grid((120, 240), 11)
    dev = torch.device("cuda")
    nets = {k: m.to(dev) for k, m in build_networks(cfg.architecture, seed=0).items()}
    T = 250
    batch = {"vorticity": torch.randn(T, 120, 240, device=dev), "cp": torch.randn(T, 11, device=dev),
             **{k: torch.rand(T, device=dev) for k in ("cl", "cd", "alpha", "alpha_dot")}}
    mods = {k: nets[k] for k in ("encoder", "decoder", "loads", "f_inv")}
    opt = torch.optim.Adam([p for m in mods.values() for p in m.parameters()], lr=1e-3)
    losses = []
    for _ in range(3):
        opt.zero_grad()
        loss = weighted_sum(autoencoder_terms(mods, batch, True), AE_WEIGHTS)
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < losses[0] and all(np.isfinite(losses))


def test_a_model_without_the_kinematics_branch_trains_and_loads(dataset, tmp_path):
    arch = dict(TINY.architecture, kinematics=False, latent_dim=3)
    out = train(dataset, TINY.replace(name="fixed-tiny", architecture=arch, ae_epochs=2, fc_epochs=2,
                                      ae_window=None, ae_schedule="constant"),  # whole cases (v2)
                tmp_path / "m", progress=False)
    m = load_model(out)
    assert m.encoder.kin is None and m.n == 3
    xi = m.encoder(torch.zeros(2, 1, *m.field_shape), None)
    assert xi.shape == (2, 3)


def test_the_pod_variant_trains_end_to_end_and_loads(dataset, tmp_path):
    from training.train.pod import projection_error

    arch = dict(TINY.architecture, family="pod", pod_modes=8, encoder_dense=[16], decoder_dense=[16])
    out = train(dataset, TINY.replace(name="pod-tiny", architecture=arch, ae_epochs=3, fc_epochs=2),
                tmp_path / "m", progress=False)
    m = load_model(out)
    h = m.card["training"]["history"]["autoencoder"]
    assert h[-1]["val"] < h[0]["val"]
    basis = torch.load(work_dir(out) / "pod_basis.pt", weights_only=True)
    assert torch.equal(basis["modes"], m.decoder.modes)  # the run's basis is the model's
    info = m.card["training"]["pod_basis"]
    assert info["n_modes"] == 8 and 0 < info["energy_fraction"] <= 1
    # the decoder cannot beat its own basis: ε ≥ the projection error of the same test cases
    from training.train.data import prepare
    prep = prepare(dataset)
    floor = projection_error(basis, [prep.tensors[c]["vorticity"] for c in m.card["split"]["test"]], [8])[8]
    assert m.card["metrics"]["test"]["epsilon_mean"] >= floor > 0
