"""Split and normalisation: the validation/test division and the train-only constants."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from training.train import data as tdata
from training.train.errors import TrainDataError

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from training.fixture import synthetic_dataset

    g = json.loads((FIXTURE / "card.json").read_text())["grid"]
    grid = {k: np.asarray(g[k]) for k in ("x", "y", "sensor_fraction")}
    return synthetic_dataset(tmp_path_factory.mktemp("syn") / "data", grid, n_cases=6)


def test_split_divides_the_test_ids_seeded():
    split = {"train": [f"c{i}" for i in range(7)], "test": [f"t{i}" for i in range(6)]}
    a, b = tdata.divide_split(split, 0), tdata.divide_split(split, 0)
    assert a == b and a["train"] == split["train"]
    assert sorted(a["validation"] + a["test"]) == split["test"] and not set(a["validation"]) & set(a["test"])
    assert len(a["validation"]) == 3
    assert any(tdata.divide_split(split, s)["validation"] != a["validation"] for s in range(1, 6))
    with pytest.raises(TrainDataError):
        tdata.divide_split({"train": ["a"], "test": ["b"]}, 0)


def test_normalisation_uses_the_train_split_only(dataset, monkeypatch):
    ref = tdata.prepare(dataset)
    held = set(ref.split["validation"] + ref.split["test"])
    read = tdata.read_case

    def poisoned(ds):  # held-out cases become 1000× larger: the constants must not move
        out = read(ds)
        if ds.attrs["case_id"] in held:
            out = {k: v * 1000 for k, v in out.items()}
        return out

    monkeypatch.setattr(tdata, "read_case", poisoned)
    leak = tdata.prepare(dataset)
    assert leak.norm == ref.norm
    train = [read(ref_case) for _, ref_case in _cases(dataset, ref.split["train"])]
    assert ref.norm == tdata.normalisation_from(train)
    everything = [read(c) for _, c in _cases(dataset, sorted(held | set(ref.split["train"])))]
    assert tdata.normalisation_from(everything) != ref.norm  # the check can fail
    t = leak.tensors[ref.split["test"][0]]["vorticity"]
    assert float(t.abs().max()) > 100 * float(ref.tensors[ref.split["test"][0]]["vorticity"].abs().max())


def _cases(path, ids):
    from training.dataset import load_dataset

    ds = load_dataset(path)
    return [(c, ds.case(c)) for c in ids]


def test_grid_is_copied_from_the_dataset(dataset):
    p = tdata.prepare(dataset)
    card_grid = json.loads((FIXTURE / "card.json").read_text())["grid"]
    assert p.grid["x"] == card_grid["x"] and p.grid["y"] == card_grid["y"]
    assert p.grid["crop"] == [-1.0, 2.2, -0.7, 0.7] and p.grid["dx"] == 0.024


def test_card_records_the_dataset_relative_to_the_working_directory(dataset, monkeypatch):
    """A card made in one clone stays valid in another: beneath the working directory the path is
    relative (and resolves back to the folder), elsewhere it is absolute."""
    monkeypatch.chdir(dataset.parent)
    block = tdata.prepare(dataset).dataset_block
    assert block["path"] == dataset.name and Path(block["path"]).resolve() == dataset.resolve()
    monkeypatch.chdir(dataset)  # the folder itself is not beneath its own child
    assert tdata.portable_path(dataset.parent / "elsewhere") == str((dataset.parent / "elsewhere").resolve())
