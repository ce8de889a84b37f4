"""Issue 24 §2: PySHRED as the reference a user might pick instead of the latent EnKF.

PySHRED (PyPI ``pyshred`` 1.1.0, MIT; SHallow REcurrent Decoder: an LSTM over a causal window of
past sensor readings, an MLP decoder to the SVD coefficients of the field) trained on the shipped
model's split from the same 11 noisy surface-pressure sensors; ε and the load errors on the test
split, by the definitions of ``latentgust train report`` (``training/train/metrics.py``).

pyshred needs numpy < 2, the main venv has numpy 2, so the work is in two steps and two venvs
(``bench/pyshred_reference.sh`` = ``make bench-pyshred`` runs both)::

    # main venv: the dataset (h5netcdf) and the card's split → plain arrays
    python -m bench.pyshred_reference extract --data data/paper --out results/pyshred/arrays.npz
    # pyshred venv: SVD compression, training, test metrics, decode time → results/pyshred/*.json
    OMP_NUM_THREADS=1 .venv-pyshred/bin/python -m bench.pyshred_reference train \\
        --arrays results/pyshred/arrays.npz --out results/pyshred [--lags 52 --modes 150 --epochs 40]

The card defaults to the shipped model's (``latentgust_contract.card.SHIPPED_MODEL``). This module
imports only numpy and the standard-library contract at the top: the adaptor
(:func:`shred_arrays`) and the metrics (:func:`field_error`, :func:`load_errors`,
:func:`split_errors`) run in either venv and are tested in the main one against
``training/train/metrics.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

#: the card whose split, normalisation and grid the reference uses (the shipped model's)
DEFAULT_CARD = Path(SHIPPED_MODEL) / "card.json"
#: the channels of SHRED's second target, "loads" (not compressed): the clean Cp of the 11
#: sensors, then the loads and the kinematics, in the units of the dataset
LOAD_CHANNELS = tuple(f"cp{i}" for i in range(1, 12)) + ("cl", "cd", "alpha", "alpha_dot")
SPLITS = ("train", "validation", "test")
#: the simulated sensors' noise variance, normalised Cp units (docs/cosim.md, sensor FMU default)
NOISE_VARIANCE = 1e-4


def noisy_cp(cp: np.ndarray, cp_std: np.ndarray, variance: float, case_id: str, seed: int) -> np.ndarray:
    """Cp readings as the sensor FMU makes them: Cp + σ_i z, σ_i = √variance · cp_std_i
    (docs/cosim.md, "Units of the noise"). One generator per case, seeded from the case number,
    so a case's draw does not depend on which other cases are read."""
    cp = np.asarray(cp, np.float64)
    cp_std = np.asarray(cp_std, np.float64)
    if cp.ndim != 2 or cp.shape[1] != cp_std.size:
        raise ValueError(f"cp has shape {cp.shape}, expected (time, {cp_std.size}) for {cp_std.size} sensors")
    if not variance >= 0:
        raise ValueError(f"noise variance {variance!r}: expected ≥ 0")
    rng = np.random.default_rng([int(seed), int(case_id.rsplit("_", 1)[-1])])
    return cp + np.sqrt(variance) * cp_std * rng.standard_normal(cp.shape)


def shred_arrays(cases: Mapping[str, dict[str, np.ndarray]], split: dict[str, list[str]],
                 cp_std, variance: float = NOISE_VARIANCE, seed: int = 0) -> dict[str, np.ndarray]:
    """SHRED's inputs and targets from our cases (physical arrays of ``read_case``).

    Trajectories are stacked train, then validation, then test, each in the card's order.
    Returns ``field`` (trajectory, time, y, x) float32, ``sensors`` (trajectory, time, 11) the
    noisy Cp (SHRED's only input), ``loads`` (trajectory, time, 15) the clean channels of
    :data:`LOAD_CHANNELS` (SHRED's second target), ``{train,validation,test}_indices`` into the
    trajectory axis and ``case_ids``. Each case is read from ``cases`` once (a lazy mapping
    keeps one case in memory besides the output)."""
    ids = [c for s in SPLITS for c in split[s]]
    if len(set(ids)) != len(ids):
        raise ValueError("a case is in more than one split")
    missing = [c for c in ids if c not in cases]
    if missing:
        raise ValueError(f"no arrays for cases {missing[:5]} of the split")
    field = sensors = loads = None
    for k, cid in enumerate(ids):
        case = cases[cid]
        w = np.asarray(case["vorticity"], np.float32)
        if field is None:
            field = np.empty((len(ids),) + w.shape, np.float32)
            sensors = np.empty((len(ids), w.shape[0], len(LOAD_CHANNELS) - 4), np.float32)
            loads = np.empty((len(ids), w.shape[0], len(LOAD_CHANNELS)), np.float32)
        if w.shape != field.shape[1:]:
            raise ValueError(f"case {cid} has (time, y, x) {w.shape}, {ids[0]} has {field.shape[1:]}")
        field[k] = w
        sensors[k] = noisy_cp(case["cp"], cp_std, variance, cid, seed)
        loads[k] = np.concatenate([np.asarray(case["cp"], np.float64)]
                                  + [np.asarray(case[q], np.float64)[:, None]
                                     for q in ("cl", "cd", "alpha", "alpha_dot")], axis=1)
    out = {"field": field, "sensors": sensors, "loads": loads, "case_ids": np.array(ids)}
    start = 0
    for s in SPLITS:
        out[f"{s}_indices"] = np.arange(start, start + len(split[s]))
        start += len(split[s])
    return out


def field_error(w: np.ndarray, w_hat: np.ndarray) -> np.ndarray:
    """ε per snapshot, ‖ω − ω̂‖ / ‖ω‖ over the crop (``train report``'s ε is the mean over a
    case's snapshots, then over the cases). Shapes (time, ...) alike."""
    w = np.asarray(w, np.float64).reshape(len(w), -1)
    w_hat = np.asarray(w_hat, np.float64).reshape(len(w_hat), -1)
    if w.shape != w_hat.shape:
        raise ValueError(f"field {w.shape} and reconstruction {w_hat.shape} differ")
    return np.linalg.norm(w - w_hat, axis=1) / np.maximum(np.linalg.norm(w, axis=1), 1e-30)


def load_errors(pred: np.ndarray, true: np.ndarray) -> dict:
    """RMSE of each channel of :data:`LOAD_CHANNELS` over all snapshots, and as a fraction of the
    range of the truth (``training/train/metrics.py``): the card's ``cp_rmse_fraction_of_range``,
    ``cl_…``, ``cd_…``, ``alpha_rmse_deg``, ``alpha_dot_rmse``. Shapes (snapshots, 15)."""
    pred = np.asarray(pred, np.float64)
    true = np.asarray(true, np.float64)
    if pred.shape != true.shape or pred.shape[-1] != len(LOAD_CHANNELS):
        raise ValueError(f"predictions {pred.shape} and truth {true.shape}: expected (snapshots, "
                         f"{len(LOAD_CHANNELS)})")
    rmse = np.sqrt(np.mean((pred - true) ** 2, axis=0))
    rng = true.max(axis=0) - true.min(axis=0)
    frac = rmse / np.maximum(rng, 1e-30)
    out = {"cp_rmse": rmse[:11].tolist(), "cp_range": rng[:11].tolist(),
           "cp_rmse_fraction_of_range": frac[:11].tolist()}
    for k, q in enumerate(("cl", "cd", "alpha", "alpha_dot"), start=11):
        out[f"{q}_rmse"] = float(rmse[k])
        out[f"{q}_range"] = float(rng[k])
        out[f"{q}_rmse_fraction_of_range"] = float(frac[k])
    out["alpha_rmse_deg"] = float(np.degrees(rmse[13]))
    return out


def split_errors(fields: Mapping[str, np.ndarray], reconstructions: Mapping[str, np.ndarray],
                 loads_pred: Mapping[str, np.ndarray], loads_true: Mapping[str, np.ndarray]) -> dict:
    """ε and the load errors of one split, aggregated as ``latentgust train report`` does
    (``training.train.metrics.split_metrics``): ε per snapshot (:func:`field_error`), its mean
    over each case's snapshots, then the mean over the cases; the load errors
    (:func:`load_errors`) over the split's snapshots pooled. Each argument maps case id →
    (time, ...) array; the cases are those of ``fields``, in its order."""
    ids = list(fields)
    for name, m in (("reconstructions", reconstructions), ("loads_pred", loads_pred), ("loads_true", loads_true)):
        absent = [c for c in ids if c not in m]
        if absent:
            raise ValueError(f"{name} has no arrays for cases {absent[:5]}")
    eps_case = {c: float(field_error(fields[c], reconstructions[c]).mean()) for c in ids}
    pooled = {name: np.concatenate([np.asarray(m[c], np.float64) for c in ids], axis=0)
              for name, m in (("pred", loads_pred), ("true", loads_true))}
    return {"n_cases": len(ids), "cases": ids, "epsilon_mean": float(np.mean(list(eps_case.values()))),
            "epsilon_per_case": eps_case, **load_errors(pooled["pred"], pooled["true"])}


def check_causal(lagger, lags: int) -> None:
    """Raise unless ``lagger(s, lags)`` (pyshred's ``generate_lagged_sensor_measurements``) gives
    for each t the window s(t-lags+1)…s(t), zeros before t = 0: nothing later than t enters."""
    s = np.arange(1.0, 2.0 * lags + 1.0)[:, None] * [1.0, -1.0]
    got = np.asarray(lagger(s, lags))
    want = np.zeros((len(s), lags, 2))
    for t in range(len(s)):
        first = max(0, t - lags + 1)
        want[t, lags - (t + 1 - first):] = s[first:t + 1]
    if got.shape != want.shape or not np.array_equal(got, want):
        raise RuntimeError(f"pyshred's sensor window for lags={lags} is not s(t-lags+1)…s(t) zero-padded: "
                           "the reference would not be causal")


# ---------------------------------------------------------------- step 1 (main venv)

class _DatasetCases(Mapping):
    """Case id → the arrays of ``read_case``, read from the dataset on access (one case in memory
    at a time); each case's crop coordinates are checked against the card's grid."""

    def __init__(self, dsx, ids: list[str], grid: dict, read_case) -> None:
        self._dsx, self._ids, self._grid, self._read = dsx, list(ids), grid, read_case
        self._n = 0

    def __getitem__(self, cid: str) -> dict[str, np.ndarray]:
        if cid not in self._ids:
            raise KeyError(cid)
        ds = self._dsx.case(cid)
        for ax in ("x", "y"):
            got = np.asarray(ds[ax].values, float)
            if got.shape != (len(self._grid[ax]),) or not np.allclose(got, self._grid[ax]):
                raise SystemExit(f"case {cid}: its {ax} coordinate ({got.size} nodes) differs from the "
                                 f"card's grid ({len(self._grid[ax])} nodes)")
        self._n += 1
        print(f"\rread {self._n}/{len(self._ids)} cases", end="", file=sys.stderr, flush=True)
        return self._read(ds)

    def __contains__(self, cid) -> bool:  # Mapping's default would read the case
        return cid in self._ids

    def __iter__(self):
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)


def extract(card_path: Path, data: Path, out: Path, allow_incomplete: bool = False) -> dict:
    """Read the card's split, normalisation and grid and the dataset's cases; write the arrays
    of :func:`shred_arrays` to ``out`` (.npz) and a sidecar ``out.json``."""
    from training.dataset import load_dataset
    from training.train.data import dataset_digest, read_case

    card = json.loads(Path(card_path).read_text())
    split = {s: list(card["split"][s]) for s in SPLITS}
    cp_std = np.asarray(card["normalisation"]["cp"]["std"], float)
    dsx = load_dataset(data, allow_incomplete=allow_incomplete)
    ids = [c for s in SPLITS for c in split[s]]
    have = set(dsx.case_ids)
    absent = [c for c in ids if c not in have]
    if absent:
        if not allow_incomplete:
            raise SystemExit(f"{data}: cases {absent[:5]}… of the card's split are not finished")
        split = {s: [c for c in split[s] if c in have] for s in SPLITS}
        ids = [c for s in SPLITS for c in split[s]]
    cases = _DatasetCases(dsx, ids, card["grid"], read_case)
    arrays = shred_arrays(cases, split, cp_std, NOISE_VARIANCE, seed=int(card["split"].get("seed", 0)))
    print(file=sys.stderr)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **arrays)
    meta = {"card": str(card_path), "model": card.get("name"), "data": str(data),
            "dataset_digest": dataset_digest(dsx, ids), "card_dataset_digest": card["dataset"]["digest"],
            "split": {s: len(split[s]) for s in SPLITS}, "complete_split": not absent,
            "noise_variance_normalised_cp": NOISE_VARIANCE, "cp_std": cp_std.tolist(),
            "noise_seed": int(card["split"].get("seed", 0)), "load_channels": list(LOAD_CHANNELS),
            "dt_store": card["dataset"].get("dt_store")}
    Path(str(out) + ".json").write_text(json.dumps(meta, indent=1))
    return meta


# ---------------------------------------------------------------- step 2 (pyshred venv)

def train(arrays: Path, out: Path, lags: int, modes: int, epochs: int, batch_size: int,
          lr: float, hidden: int, members: int = 200) -> dict:
    """Fit PySHRED (pyshred's defaults but the numbers given) on the train split, evaluate the
    validation and test splits by :func:`split_errors`, time the decode of ``members`` latent
    vectors; write ``out/pyshred_reference.json`` and return it."""
    import resource

    import pyshred
    import torch
    from pyshred.processor.utils import generate_lagged_sensor_measurements

    torch.set_num_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)
    check_causal(generate_lagged_sensor_measurements, lags)
    meta = json.loads(Path(str(arrays) + ".json").read_text())
    a = np.load(arrays)
    field, sensors, loads = a["field"], a["sensors"], a["loads"]
    idx = {s: a[f"{s}_indices"] for s in SPLITS}
    ids = a["case_ids"].tolist()
    n = len(ids)
    timing = {}

    t0 = time.perf_counter()
    dm = pyshred.ParametricDataManager(lags=lags, train_size=len(idx["train"]) / n,
                                       val_size=len(idx["validation"]) / n, test_size=len(idx["test"]) / n)
    dm.train_indices, dm.val_indices, dm.test_indices = idx["train"], idx["validation"], idx["test"]
    # the field: StandardScaler per node + randomized SVD to `modes` (fitted on train only)
    dm.add_data(data=field, id="vorticity", measurements=sensors, compress=modes)
    dm.add_data(data=loads, id="loads", compress=False)
    train_ds, val_ds, _ = dm.prepare()
    timing["compress_and_prepare_s"] = time.perf_counter() - t0
    print(f"compression + windows: {timing['compress_and_prepare_s']:.0f} s", file=sys.stderr)

    model = pyshred.SHRED(sequence_model=pyshred.LSTM(hidden_size=hidden, num_layers=2),
                          decoder_model=pyshred.MLP(hidden_sizes=[350, 400], dropout=0.1))
    t0 = time.perf_counter()
    val_curve = model.fit(train_ds, val_ds, batch_size=batch_size, num_epochs=epochs, lr=lr,
                          patience=epochs, verbose=True)
    timing["fit_s"] = time.perf_counter() - t0
    timing["fit_s_per_epoch"] = timing["fit_s"] / max(len(val_curve), 1)
    engine = pyshred.ParametricSHREDEngine(dm, model)

    T, grid = field.shape[1], field.shape[2:]
    res = {"settings": {"pyshred": pyshred.__version__, "torch": torch.__version__, "lags": lags,
                        "modes": modes, "epochs": epochs, "batch_size": batch_size, "lr": lr,
                        "sequence": f"LSTM, 2 layers, hidden {hidden}", "decoder": "MLP [350, 400], dropout 0.1",
                        "optimizer": "AdamW (pyshred default, weight decay 0.01)", "threads": 1,
                        "batches": "pyshred's DataLoader(shuffle=False): windows in trajectory-time order",
                        "inputs": "11 noisy Cp (sigma^2 = 1e-4 normalised), lagged window s(t-lags+1)...s(t), "
                                  "zero-padded before t = 0 (pyshred; checked by check_causal)",
                        "targets": f"vorticity compressed to {modes} SVD modes (per-node StandardScaler first); "
                                   f"loads {list(LOAD_CHANNELS)} uncompressed; MinMax-scaled, one MSE",
                        "model_returned": "pyshred's fit() restores a state_dict() taken by reference: the "
                                          "weights of the last epoch"},
           "data": meta, "validation_mse_curve": [float(v) for v in val_curve]}
    sc, vt = dm._preSVD_scaler_registry["vorticity"], dm._Vt_registry["vorticity"]
    basis = sc.scale_[:, None] * vt.T.astype(np.float64)  # (nodes, modes): the field's modes, physical units
    lift = np.linalg.pinv(basis)  # least squares onto their span
    t0 = time.perf_counter()
    for split in ("validation", "test"):
        cids = [ids[i] for i in idx[split]]
        rec = engine.decode(engine.sensor_to_latent(sensors[idx[split]]))
        w_hat = rec["vorticity"].reshape((len(cids), T) + grid)
        l_hat = rec["loads"].reshape(len(cids), T, -1)
        m = split_errors({c: field[i] for c, i in zip(cids, idx[split], strict=True)},
                         dict(zip(cids, w_hat, strict=True)), dict(zip(cids, l_hat, strict=True)),
                         {c: loads[i] for c, i in zip(cids, idx[split], strict=True)})
        # ε once every snapshot's window holds `lags` readings (no zero padding)
        m["epsilon_mean_window_filled"] = float(np.mean(np.concatenate(
            [field_error(field[i][lags - 1:], w_hat[k][lags - 1:]) for k, i in enumerate(idx[split])])))
        # the compression's floors, ε as above. SHRED's target is the truth through pyshred's
        # per-node StandardScaler and SVD basis: the best its decoder can learn. The span of the
        # basis itself (least squares in physical units) is lower; nodes whose training variance
        # is float noise make the first floor blow up on cases that have vorticity there.
        floor = {c: sc.inverse_transform((sc.transform(field[i].reshape(T, -1)) @ vt.T) @ vt)
                 for c, i in zip(cids, idx[split], strict=True)}
        m["epsilon_svd_floor"] = float(np.mean([field_error(field[i], floor[c]).mean()
                                                for c, i in zip(cids, idx[split], strict=True)]))
        m["epsilon_svd_floor_per_case"] = {c: float(field_error(field[i], floor[c]).mean())
                                           for c, i in zip(cids, idx[split], strict=True)}
        span = {c: sc.mean_ + (field[i].reshape(T, -1) - sc.mean_) @ lift.T @ basis.T
                for c, i in zip(cids, idx[split], strict=True)}
        m["epsilon_basis_span_floor"] = float(np.mean([field_error(field[i], span[c]).mean()
                                                       for c, i in zip(cids, idx[split], strict=True)]))
        res[split] = m
    timing["evaluate_s"] = time.perf_counter() - t0
    # decode time: `members` latent vectors → the field on the crop (MLP, scalers, SVD lift), best of 5
    lat = torch.from_numpy(engine.sensor_to_latent(sensors[idx["test"][:1]])[:members].copy())
    engine.decode(lat)
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        engine.decode(lat)
        best = min(best, time.perf_counter() - t)
    timing["decode_members"] = int(lat.shape[0])
    timing["decode_s"] = best
    # sensors → field for one whole test case (its T windows, the LSTM included), best of 5
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        engine.decode(engine.sensor_to_latent(sensors[idx["test"][:1]]))
        best = min(best, time.perf_counter() - t)
    timing["sensors_to_field_one_case_s"] = best
    timing["peak_rss_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    res["timing"] = timing
    out.mkdir(parents=True, exist_ok=True)
    (out / "pyshred_reference.json").write_text(json.dumps(res, indent=1))
    return res


def summary(res: dict, card: dict | None = None) -> str:
    """A markdown table of the test split beside the card's ``metrics.test``."""
    def row(name, m, train_s, decode_s):
        w = int(np.argmax(m["cp_rmse_fraction_of_range"]))
        return (f"| {name} | {m['epsilon_mean']:.3f} | {100 * m['cp_rmse_fraction_of_range'][w]:.2f} % "
                f"(sensor {w + 1}) | {100 * m['cl_rmse_fraction_of_range']:.2f} % | "
                f"{100 * m['cd_rmse_fraction_of_range']:.2f} % | {m['alpha_rmse_deg']:.2f}° | "
                f"{m['alpha_dot_rmse']:.3f} | {train_s} | {decode_s} |")
    lines = ["| test split | ε | Cp worst sensor | C_L | C_D | α | α̇ | training | decode 200 |",
             "|---|---|---|---|---|---|---|---|---|"]
    t = res["timing"]
    lines.append(row("PySHRED", res["test"], f"{(t['compress_and_prepare_s'] + t['fit_s']) / 60:.1f} min",
                     f"{1000 * t['decode_s']:.0f} ms"))
    if card is not None:
        tt = sum(card["training"]["time_s"].values())
        lines.append(row(f"{card['name']} (card metrics.test: encoder on the true field)", card["metrics"]["test"],
                         f"{tt / 60:.0f} min", "—"))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench.pyshred_reference", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("extract", help="main venv: dataset + the card's split → arrays (.npz)")
    e.add_argument("--card", type=Path, default=DEFAULT_CARD)
    e.add_argument("--data", type=Path, default=Path("data/paper"))
    e.add_argument("--out", type=Path, default=Path("results/pyshred/arrays.npz"))
    e.add_argument("--allow-incomplete", action="store_true", help="use the finished cases only (debugging)")
    t = sub.add_parser("train", help="pyshred venv: train, test metrics, decode time → OUT/pyshred_reference.json")
    t.add_argument("--arrays", type=Path, default=Path("results/pyshred/arrays.npz"))
    t.add_argument("--out", type=Path, default=Path("results/pyshred"))
    t.add_argument("--lags", type=int, default=52, help="window length, snapshots (causal)")
    t.add_argument("--modes", type=int, default=150, help="SVD modes of the field")
    t.add_argument("--epochs", type=int, default=40)
    t.add_argument("--batch-size", type=int, default=64)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--hidden", type=int, default=64, help="LSTM hidden size (= SHRED's latent dimension)")
    t.add_argument("--card", type=Path, default=DEFAULT_CARD,
                   help="for the table beside the card's metrics.test")
    s = sub.add_parser("table", help="the markdown table of OUT/pyshred_reference.json beside the card")
    s.add_argument("--out", type=Path, default=Path("results/pyshred"))
    s.add_argument("--card", type=Path, default=DEFAULT_CARD)
    a = p.parse_args(argv)
    if a.cmd == "extract":
        print(json.dumps(extract(a.card, a.data, a.out, a.allow_incomplete), indent=1))
    elif a.cmd == "train":
        res = train(a.arrays, a.out, a.lags, a.modes, a.epochs, a.batch_size, a.lr, a.hidden)
        print(summary(res, json.loads(a.card.read_text())))
    else:
        res = json.loads((a.out / "pyshred_reference.json").read_text())
        print(summary(res, json.loads(a.card.read_text())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
