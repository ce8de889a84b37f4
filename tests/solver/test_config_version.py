"""One default time grid and a versioned config dict whose digests do not move (issue 29)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from latentgust_contract.card import SHIPPED_MODEL
from solver_fmu.config import (
    CONFIG_VERSION,
    DEFAULT_WAKE,
    PAPER_STORE_INTERVAL,
    SolverConfig,
    WakeConfig,
)
from solver_fmu.errors import ConfigError
from solver_fmu.run import _precursor_key, precursor_config
from solver_fmu.solver import Solver

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"
CARDS = {"tiny": FIXTURES / "model-tiny" / "card.json", "shipped": ROOT / SHIPPED_MODEL / "card.json"}


def test_the_default_config_stores_on_the_paper_grid_like_the_cli_and_the_cases():
    from orchestration.cli import build_config, make_parser
    from solver_fmu.cases import FIG4
    from training.dataset.presets import get_preset

    cfg = SolverConfig()
    assert cfg.store_interval == PAPER_STORE_INTERVAL == 0.024 and cfg.dt is None
    assert Solver(cfg.replace(dx=0.04)).adaptive  # the Δt ladder
    assert build_config(make_parser().parse_args(["simulate"])) == cfg
    assert FIG4().store_interval == cfg.store_interval
    p = get_preset("paper")
    assert p.case_config(p.sample()[0]).store_interval == cfg.store_interval
    # a given Δt keeps its own cadence (every store_every steps), in Python as on the CLI
    assert SolverConfig(dt=0.01).store_interval is None
    assert build_config(make_parser().parse_args(["simulate", "--dt", "0.01"])) == SolverConfig(dt=0.01)


def test_to_dict_writes_a_version_and_reads_back_equal():
    cfg = SolverConfig(wake=None, dt=0.004)
    d = cfg.to_dict()
    assert d["config_version"] == CONFIG_VERSION and d["wake"] is None
    assert SolverConfig.from_dict(d) == cfg and SolverConfig.from_dict(json.loads(cfg.to_json())) == cfg
    assert SolverConfig.from_dict({"config_version": CONFIG_VERSION}) == SolverConfig()
    with pytest.raises(ConfigError, match="config_version"):
        SolverConfig.from_dict({"config_version": CONFIG_VERSION + 1})


def test_a_dict_without_a_version_keeps_its_old_reading():
    """Written before versions: no wake key is the paper's dropped edge, no storage interval a
    constant Δt, whatever today's defaults are."""
    old = SolverConfig.from_dict({"reynolds": 200.0})
    assert old.wake is None and old.store_interval is None and old.reynolds == 200.0
    assert SolverConfig.from_dict({"wake": {"every": 2}}).wake == WakeConfig(every=2)


@pytest.mark.parametrize("case, digest", [("pitch", "38c983b846f9bf14"), ("fig4", "7d94ba6a5bb11f0d")])
def test_digests_of_stored_configs_are_unchanged(case, digest):
    """tests/fixtures/wake_ref17.npz holds configs as written before versions: they read back with
    the digest they were stored under and the same precursor cache key."""
    with np.load(FIXTURES / "wake_ref17.npz") as f:
        text = str(f[f"{case}_config"])
    cfg = SolverConfig.from_dict(json.loads(text))
    assert cfg.wake is None  # no wake key: written before the buffer
    assert cfg.digest() == hashlib.sha256(text.encode()).hexdigest()[:16] == digest
    assert cfg.identity_json() == text
    assert _precursor_key(precursor_config(cfg)) == "3e296302e686d138cdb2"
    # and a versioned round trip keeps the digest
    assert SolverConfig.from_dict(cfg.to_dict()).digest() == digest


# Plan digests as the dataset factory recorded them before versions: data/paper/index.json's
# plan_digest is 54166f12cb3c4cc6 (the dataset of models/latentgust-cpu-v2 and -v3); the fixture model's
# synthetic small-preset dataset (8 cases) 2d91a02924597a97.
PLAN_DIGESTS = {("paper", 100): "54166f12cb3c4cc6", ("small", 8): "2d91a02924597a97"}


@pytest.mark.parametrize("card", sorted(CARDS))
def test_the_cards_datasets_keep_their_plan_and_grid(card):
    from training.dataset.api import build_plan

    c = json.loads(CARDS[card].read_text())
    name, n = c["dataset"]["preset"], c["dataset"]["n_cases"]
    plan = build_plan(name, n_cases=n)
    assert plan.digest == PLAN_DIGESTS[(name, n)]
    g = c["grid"]
    cfg = plan.jobs[0].config
    assert (cfg.reynolds, list(cfg.domain), list(cfg.crop)) == (g["reynolds"], g["domain"], g["crop"])
    assert cfg.wake == (None if g["wake"] is None else WakeConfig(**g["wake"]))
    if card == "shipped":
        assert cfg.wake == DEFAULT_WAKE
    # a precursor's cache key does not move with the dict's format
    pre = precursor_config(cfg)
    assert _precursor_key(pre) == hashlib.sha256(pre.identity_json().encode()).hexdigest()[:20]
    assert "config_version" not in pre.identity_json()
