"""The experiments' piece cache: NPZ/JSON, keyed by the inputs and the computing code's source."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestration.experiments import cache as cache_mod
from orchestration.experiments.cache import Cache, CacheError, source_digest
from solver_fmu.config import GustConfig, MotionKind, SolverConfig
from solver_fmu.solver import SimulationResult


def _value():
    cfg = SolverConfig(gust=GustConfig(Dy=0.5), wake=None, dt=0.004)
    r = SimulationResult(cfg, np.arange(3.0), np.zeros(3), np.ones(3), np.full(3, np.nan), np.zeros(3),
                         np.zeros((3, 11)), np.zeros((3, 2, 4), np.float32), np.arange(4.0), np.arange(2.0),
                         np.linspace(0, 1, 11), 0.004, 0.012, timings={"k_history": [[6, 2]], "steps": 6})
    return {"result": r, "levels": {1e-4: (1, "a"), 0.1: None}, "kind": MotionKind.RAMP,
            "path": Path("models/x"), "nan": math.nan, "nested": [np.int64(3), {"__array__": "not one"}]}


def _same(a, b):
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, dict):
        return type(b) is dict and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(_same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    return type(a) is type(b) and a == b


def test_a_piece_reads_back_equal_without_pickle(tmp_path):
    c = Cache(tmp_path)
    v = c.piece("p", "k1", _value)
    assert c.computed == ["p"] and (tmp_path / "p.npz").is_file()
    again = Cache(tmp_path)
    got = again.piece("p", "k1", lambda: pytest.fail("recomputed a stored piece"))
    assert got.pop("nested") == [3, {"__array__": "not one"}]  # a numpy scalar reads as a Python number
    v.pop("nested")
    assert again.hits == ["p"] and _same(v, got)
    assert got["result"].config == v["result"].config  # the SolverConfig as a dataclass, not a dict
    with np.load(tmp_path / "p.npz", allow_pickle=False) as f:  # nothing in it needs pickle
        head = json.loads(str(f["piece"]))
        assert head["inputs"] == "k1" and head["code"] == list(cache_mod.DEFAULT_CODE)
    assert not list(tmp_path.glob("*.pkl"))


def test_other_inputs_recompute(tmp_path):
    c = Cache(tmp_path)
    c.piece("p", "k1", lambda: 1)
    assert c.piece("p", "k2", lambda: 2) == 2 and c.computed == ["p", "p"]


def test_a_change_in_the_computing_code_recomputes(tmp_path, monkeypatch):
    pkg = tmp_path / "src" / "piece_code_probe"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    code = ("piece_code_probe",)
    c = Cache(tmp_path / "cache")
    assert c.piece("p", "k", lambda: 1, code=code) == 1
    assert c.piece("p", "k", lambda: 2, code=code) == 1  # same source: a hit
    (pkg / "helper.py").write_text("Y = 2\n")  # the package's source changed
    source_digest.cache_clear()
    assert c.piece("p", "k", lambda: 3, code=code) == 3
    assert c.computed == ["p", "p"] and c.hits == ["p"]
    sys.modules.pop("piece_code_probe", None)
    source_digest.cache_clear()


def test_a_value_the_file_cannot_hold_is_a_named_error_and_writes_nothing(tmp_path):
    c = Cache(tmp_path)
    with pytest.raises(CacheError, match=r"p\['cases'\]: an array of Python objects"):
        c.piece("p", "k", lambda: {"cases": np.array([object()])})
    with pytest.raises(CacheError, match="a set cannot be stored"):
        c.piece("q", "k", lambda: {1, 2})
    assert not list(tmp_path.iterdir())
