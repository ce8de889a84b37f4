"""The PySHRED reference's adaptor and metrics (bench/pyshred_reference.py; issue 24 §2).

The adaptor and the metrics are numpy only and run here; the metrics are held equal to
``latentgust train report``'s (``training.train.metrics.split_metrics``, fed stub networks that
return chosen reconstructions). The test of pyshred's own window needs pyshred, which lives in its
own venv (numpy < 2: ``bench/pyshred_reference.sh``) and is skipped elsewhere.
"""

import numpy as np
import pytest

from bench.pyshred_reference import (
    LOAD_CHANNELS,
    check_causal,
    field_error,
    load_errors,
    noisy_cp,
    shred_arrays,
    split_errors,
)

SPLIT = {"train": ["case_0003", "case_0000", "case_0007"], "validation": ["case_0001"],
         "test": ["case_0005", "case_0002"]}
CP_STD = np.linspace(1.0, 5.0, 11)


def fake_case(number: int, t: int = 6) -> dict[str, np.ndarray]:
    g = np.random.default_rng(number)
    return {"vorticity": g.standard_normal((t, 4, 5)).astype(np.float32) + number,
            "cp": g.standard_normal((t, 11)).astype(np.float32),
            **{q: g.standard_normal(t).astype(np.float32) for q in ("cl", "cd", "alpha", "alpha_dot")}}


def test_arrays_stack_the_cards_split_in_order():
    cases = {c: fake_case(int(c[-4:])) for s in SPLIT.values() for c in s}
    a = shred_arrays(cases, SPLIT, CP_STD)
    order = SPLIT["train"] + SPLIT["validation"] + SPLIT["test"]
    assert a["case_ids"].tolist() == order
    assert a["field"].shape == (6, 6, 4, 5) and a["field"].dtype == np.float32
    for s, idx in (("train", [0, 1, 2]), ("validation", [3]), ("test", [4, 5])):
        assert a[f"{s}_indices"].tolist() == idx
        for i in idx:
            np.testing.assert_array_equal(a["field"][i], cases[order[i]]["vorticity"])
    # the second target: the clean Cp, then C_L, C_D, α, α̇
    assert a["loads"].shape == (6, 6, len(LOAD_CHANNELS))
    i = a["test_indices"][1]
    case = cases[order[i]]
    np.testing.assert_array_equal(a["loads"][i][:, :11], case["cp"])
    for k, q in enumerate(("cl", "cd", "alpha", "alpha_dot"), start=11):
        np.testing.assert_array_equal(a["loads"][i][:, k], case[q])
    assert not np.array_equal(a["sensors"][i], case["cp"])  # the input is the noisy Cp


def test_arrays_read_each_case_once():
    """The extract step hands a lazy mapping that reads a case from the dataset on each access."""
    from bench.pyshred_reference import _DatasetCases

    coord = type("Coord", (), {})
    ids = [c for s in SPLIT.values() for c in s]
    ds = {c: {"x": coord(), "y": coord(), "arrays": fake_case(int(c[-4:]))} for c in ids}
    for d in ds.values():
        d["x"].values, d["y"].values = np.arange(5.0), np.arange(4.0)
    reads = []
    dsx = type("Dsx", (), {"case": staticmethod(lambda c: (reads.append(c), ds[c])[1])})()
    cases = _DatasetCases(dsx, ids, {"x": list(range(5)), "y": list(range(4))}, lambda d: d["arrays"])
    shred_arrays(cases, SPLIT, CP_STD)
    assert sorted(reads) == sorted(ids)
    with pytest.raises(SystemExit, match="case case_0003: its x coordinate"):
        _DatasetCases(dsx, ids, {"x": [0.0, 1.0], "y": list(range(4))}, lambda d: None)["case_0003"]


def test_noise_is_the_sensor_fmus_per_case_and_seeded():
    cp = np.zeros((40_000, 11))
    z = noisy_cp(cp, CP_STD, 1e-4, "case_0004", seed=0)
    np.testing.assert_allclose(z.std(axis=0), 1e-2 * CP_STD, rtol=0.03)  # σ_i = √1e-4 · cp_std_i
    np.testing.assert_array_equal(z, noisy_cp(cp, CP_STD, 1e-4, "case_0004", seed=0))
    assert not np.allclose(z, noisy_cp(cp, CP_STD, 1e-4, "case_0005", seed=0))
    # a case's draw does not depend on which other cases the split holds
    cases = {c: fake_case(int(c[-4:])) for s in SPLIT.values() for c in s}
    full = shred_arrays(cases, SPLIT, CP_STD)
    small = shred_arrays(cases, {"train": ["case_0000"], "validation": ["case_0001"], "test": ["case_0002"]}, CP_STD)
    np.testing.assert_array_equal(full["sensors"][1], small["sensors"][0])


def test_split_errors_are_named():
    cases = {c: fake_case(int(c[-4:])) for c in ("case_0000", "case_0001")}
    with pytest.raises(ValueError, match="no arrays for cases"):
        shred_arrays(cases, {"train": ["case_0000"], "validation": ["case_0001"], "test": ["case_0009"]}, CP_STD)
    with pytest.raises(ValueError, match="more than one split"):
        shred_arrays(cases, {"train": ["case_0000"], "validation": ["case_0001"], "test": ["case_0000"]}, CP_STD)
    with pytest.raises(ValueError, match=r"expected \(time, 11\)"):
        noisy_cp(np.zeros((3, 10)), CP_STD, 1e-4, "case_0000", 0)
    cases["case_0002"] = fake_case(2, t=7)
    with pytest.raises(ValueError, match=r"case case_0002 has \(time, y, x\) \(7, 4, 5\), case_0000 has \(6, 4, 5\)"):
        shred_arrays(cases, {"train": ["case_0000"], "validation": ["case_0001"], "test": ["case_0002"]}, CP_STD)


def test_field_error_is_train_reports_epsilon():
    w = np.random.default_rng(0).standard_normal((5, 4, 5))
    np.testing.assert_allclose(field_error(w, 0.5 * w), 0.5)
    np.testing.assert_allclose(field_error(w, w), 0.0)
    w_hat = w.copy()
    w_hat[2] = 0.0  # one snapshot lost: ε = 1 there
    np.testing.assert_allclose(field_error(w, w_hat), [0, 0, 1, 0, 0])


def test_load_errors_rmse_over_range():
    t = np.linspace(0.0, 1.0, 101)
    true = np.stack([t * (k + 1) for k in range(len(LOAD_CHANNELS))], axis=1)
    pred = true + 0.01
    m = load_errors(pred, true)
    np.testing.assert_allclose(m["cp_rmse"], 0.01)
    np.testing.assert_allclose(m["cp_range"], np.arange(1, 12))
    np.testing.assert_allclose(m["cl_rmse_fraction_of_range"], 0.01 / 12)
    np.testing.assert_allclose(m["alpha_rmse_deg"], np.degrees(0.01))
    np.testing.assert_allclose(m["alpha_dot_range"], 15.0)


def _stub_report(fields, recs, loads_pred, loads_true):
    """``split_metrics`` of training/train/metrics.py on chosen reconstructions: the stub encoder
    maps each snapshot to its row number, the stub decoder and loads head look the row up."""
    import torch

    try:
        from estimator_fmu.artifact import normalise
        from training.train.metrics import split_metrics
    except ModuleNotFoundError as err:
        if int(np.__version__.split(".")[0]) >= 2:
            raise  # the main venv: training's dependencies must be there
        pytest.skip(f"the pyshred venv (numpy {np.__version__}) lacks training's dependencies ({err.name}); "
                    "the main venv runs this test (make test, CI)")

    scale = 2.5
    norm = {"vorticity": {"scale": scale}, "cp": {"mean": np.linspace(-1, 1, 11).tolist(), "std": CP_STD.tolist()},
            "cl": {"mean": 0.3, "std": 2.0}, "cd": {"mean": 0.1, "std": 0.5},
            "alpha": {"low": -0.2, "high": 0.4}, "alpha_dot": {"low": -1.0, "high": 1.5}}
    rows, w_hat, heads = {}, [], []
    data = type("Data", (), {"tensors": {}, "raw": {}})()
    for c in fields:
        w = torch.from_numpy(np.asarray(fields[c], np.float32) / scale)
        for k in range(len(w)):
            rows[w[k].numpy().tobytes()] = len(w_hat)
            w_hat.append(torch.from_numpy(np.asarray(recs[c][k], np.float32) / scale))
            p = np.asarray(loads_pred[c][k], np.float64)
            heads.append(np.concatenate([normalise(norm, "cp", p[:11]), [normalise(norm, "cl", p[11]),
                                         normalise(norm, "cd", p[12]), normalise(norm, "alpha", p[13]),
                                         normalise(norm, "alpha_dot", p[14])]]))
        t = np.asarray(loads_true[c])
        data.tensors[c] = {"vorticity": w, "alpha": torch.zeros(len(w)), "alpha_dot": torch.zeros(len(w))}
        data.raw[c] = {"cp": t[:, :11], **{q: t[:, k] for k, q in enumerate(("cl", "cd", "alpha", "alpha_dot"), 11)}}
    W_hat, H = torch.stack(w_hat), torch.from_numpy(np.stack(heads))
    nets = {"encoder": lambda w, kin: torch.tensor([[float(rows[x.numpy().tobytes()])] for x in w[:, 0]]),
            "decoder": lambda xi: W_hat[xi[:, 0].long()][:, None],
            "loads": lambda xi: H[xi[:, 0].long()]}
    paths = {c: torch.zeros(len(fields[c]), 2) for c in fields}
    return split_metrics(nets, lambda x: x, data, norm, list(fields), False, paths,
                         dict.fromkeys(fields, 0), "cpu")


def test_split_errors_are_train_reports():
    g = np.random.default_rng(3)
    lengths = {"case_0004": 7, "case_0001": 3, "case_0009": 5}  # unequal: the mean of case means ≠ the pooled mean
    fields = {c: g.standard_normal((t, 4, 5)).astype(np.float32) for c, t in lengths.items()}
    recs = {c: (w * g.uniform(0.2, 1.5, (len(w), 1, 1)) + 0.3 * g.standard_normal(w.shape)).astype(np.float32)
            for c, w in fields.items()}
    true = {c: g.standard_normal((t, len(LOAD_CHANNELS))) * np.arange(1, 16) for c, t in lengths.items()}
    pred = {c: v + g.standard_normal(v.shape) * np.linspace(0.01, 0.3, 15) for c, v in true.items()}
    ours, theirs = split_errors(fields, recs, pred, true), _stub_report(fields, recs, pred, true)
    assert ours["cases"] == theirs["cases"] == list(lengths)
    keys = ["epsilon_mean", "cp_rmse", "cp_range", "cp_rmse_fraction_of_range", "alpha_rmse_deg"] + [
        f"{q}_{m}" for q in ("cl", "cd", "alpha", "alpha_dot") for m in ("rmse", "range", "rmse_fraction_of_range")]
    for k in keys:
        np.testing.assert_allclose(ours[k], theirs[k], rtol=1e-5, err_msg=k)
    for c in lengths:
        np.testing.assert_allclose(ours["epsilon_per_case"][c], theirs["epsilon_per_case"][c], rtol=1e-5)
    with pytest.raises(ValueError, match=r"loads_pred has no arrays for cases \['case_0009'\]"):
        split_errors(fields, recs, {c: pred[c] for c in ("case_0004", "case_0001")}, true)


def _lagged(s, lags):  # the window s(t-lags+1)…s(t), zeros before t = 0
    return np.stack([np.concatenate([np.zeros((max(0, lags - 1 - t), s.shape[1])), s[max(0, t - lags + 1):t + 1]])
                     for t in range(len(s))])


@pytest.mark.parametrize("name, lagger, causal", [
    ("causal", _lagged, True),
    ("one step ahead", lambda s, lags: _lagged(np.concatenate([s[1:], s[-1:]]), lags), False),
    ("padding by the first reading", lambda s, lags: np.where(_lagged(s, lags) == 0, s[0], _lagged(s, lags)), False),
])
def test_check_causal(name, lagger, causal):
    if causal:
        check_causal(lagger, 4)
    else:
        with pytest.raises(RuntimeError, match="not be causal"):
            check_causal(lagger, 4)


def test_pyshred_window_is_causal():
    try:
        from pyshred.processor.utils import generate_lagged_sensor_measurements
    except Exception as err:  # noqa: BLE001 — an import of another venv's package fails in many ways
        pytest.skip(f"pyshred not importable ({type(err).__name__}): an optional extra in its own venv "
                    "(numpy < 2); runs as .venv-pyshred/bin/pytest tests/training/test_pyshred_reference.py "
                    "after make bench-pyshred (not in CI)")
    s = np.arange(1.0, 9.0)[:, None] * [1.0, 10.0]  # (time 8, sensors 2), no zero reading
    lag = generate_lagged_sensor_measurements(s, 3)
    assert lag.shape == (8, 3, 2)
    for t in range(8):  # the window for t ends at s(t) and holds nothing later
        np.testing.assert_array_equal(lag[t, -1], s[t])
        first = max(0, t - 2)
        np.testing.assert_array_equal(lag[t, 3 - (t - first + 1):], s[first:t + 1])
        assert np.all(lag[t, : 3 - (t - first + 1)] == 0)  # before t = 0: zero padding
    for lags in (1, 3, 52):
        check_causal(generate_lagged_sensor_measurements, lags)
