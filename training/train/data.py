"""Data pipeline: split (train / validation / test), arrays in memory, normalisation from the
train split only, the grid block of the model card (copied from the dataset).

The dataset's case-wise split is train/test; its test ids are divided, seeded, into validation
(early stopping, Q) and test (metrics only).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from estimator_fmu.artifact import normalise

from .errors import TrainDataError

QUANTITIES = ("vorticity", "cp", "cl", "cd", "alpha", "alpha_dot")


def divide_split(split: dict[str, list[str]], seed: int) -> dict[str, list[str]]:
    """{train, test} → {train, validation, test}: the test ids halved at random (seeded)."""
    train = sorted(split.get("train", []))
    held = sorted(split.get("test", []))
    rng = np.random.default_rng([int(seed), 13])
    order = rng.permutation(len(held))
    n_val = (len(held) + 1) // 2
    val = sorted(held[i] for i in order[:n_val])
    test = sorted(held[i] for i in order[n_val:])
    if not train or not val or not test:
        raise TrainDataError(f"split train {len(train)} / validation {len(val)} / test "
                             f"{len(test)} cases: every part needs at least one case")
    return {"train": train, "validation": val, "test": test}


def read_case(ds) -> dict[str, np.ndarray]:
    """All quantities of one lazily opened case as float32 numpy arrays."""
    out = {}
    for q in QUANTITIES:
        if q not in ds:
            raise TrainDataError(f"case {ds.attrs.get('case_id')}: no variable {q!r}")
        out[q] = np.asarray(ds[q].values, dtype=np.float32)
    return out


def normalisation_from(cases: list[dict[str, np.ndarray]]) -> dict:
    """Constants physical → network units, from the given (training) cases only."""
    cat = {q: np.concatenate([c[q] for c in cases], axis=0).astype(np.float64)
           for q in QUANTITIES if q != "vorticity"}
    ss = sum(float(np.sum(np.square(c["vorticity"], dtype=np.float64))) for c in cases)
    count = sum(c["vorticity"].size for c in cases)
    norm = {"vorticity": {"scale": float(np.sqrt(ss / count)) or 1.0,
                          "definition": "omega_n = omega / scale (scale = RMS over the train split)"}}
    cp = cat["cp"]
    std = cp.std(axis=0)
    norm["cp"] = {"mean": cp.mean(axis=0).tolist(), "std": np.where(std > 0, std, 1.0).tolist()}
    for q in ("cl", "cd"):
        s = float(cat[q].std())
        norm[q] = {"mean": float(cat[q].mean()), "std": s if s > 0 else 1.0}
    for q in ("alpha", "alpha_dot"):
        lo, hi = float(cat[q].min()), float(cat[q].max())
        note = None
        if not hi - lo > 1e-12:  # a fixed airfoil: constant kinematics → scaled value 0
            lo, hi, note = lo - 1.0, hi + 1.0, "constant over the train split; widened by ±1"
        norm[q] = {"low": lo, "high": hi}
        if note:
            norm[q]["note"] = note
    norm["source"] = "train split only"
    return norm


def to_tensors(case: dict[str, np.ndarray], norm: dict) -> dict[str, torch.Tensor]:
    return {q: torch.from_numpy(np.ascontiguousarray(normalise(norm, q, case[q]), dtype=np.float32))
            for q in QUANTITIES}


def _config_of(ds) -> dict:
    try:
        return json.loads(ds.attrs["config"])
    except (KeyError, TypeError, json.JSONDecodeError):
        return {}


def grid_block(ds) -> dict:
    """card.grid from one case store (coordinates as stored)."""
    cfg = _config_of(ds)
    if "sensor_fraction" in ds.coords or "sensor_fraction" in ds:
        fr = np.asarray(ds["sensor_fraction"].values, float).tolist()
        src = "dataset coordinate sensor_fraction"
    else:  # today's stores lack the coordinate: the solver's own sensor definition
        body = cfg.get("sensors")
        if body is None:
            from solver_fmu.bodies import PAPER_SENSORS
            body = list(PAPER_SENSORS)
        fr = [float(v) for v in body]
        src = "solver config sensors (None → solver_fmu.bodies.PAPER_SENSORS); the store has no coordinate"
    outline = None
    for name in ("body_outline", "body"):
        if name in ds:
            outline = np.asarray(ds[name].values, float).tolist()
            break
    if outline is None and "body_x" in ds and "body_y" in ds:
        outline = np.stack([ds["body_x"].values, ds["body_y"].values], axis=1).astype(float).tolist()
    motion = cfg.get("motion") or {}
    return {"x": np.asarray(ds["x"].values, float).tolist(),
            "y": np.asarray(ds["y"].values, float).tolist(),
            "sensor_fraction": fr, "sensor_fraction_source": src,
            "body_outline": outline,
            "reynolds": cfg.get("reynolds"), "dx": cfg.get("dx"), "domain": cfg.get("domain"),
            "crop": cfg.get("crop"), "pivot": motion.get("pivot"),
            # the far-wake buffer's WakeConfig fields, None: vorticity dropped at the domain's edge
            # (a config written without the key predates the buffer: dropped)
            "wake": cfg.get("wake")}


def dataset_digest(dsx, ids: list[str]) -> str:
    """Hash of the plan and of the config digest of every case used."""
    h = hashlib.sha256(str(dsx.index.get("plan_digest")).encode())
    for cid in sorted(ids):
        e = dsx.jobs[cid]
        h.update(f"{cid}:{e.get('config_digest')}:{e.get('nbytes')}".encode())
    return h.hexdigest()[:16]


@dataclass
class Prepared:
    """Everything the stages need, in memory."""

    path: Path
    split: dict[str, list[str]]
    raw: dict[str, dict[str, np.ndarray]]  # case id → physical arrays
    tensors: dict[str, dict[str, torch.Tensor]]  # case id → normalised tensors
    norm: dict
    grid: dict
    dataset_block: dict
    equilibrium: dict[str, torch.Tensor] | None  # steady undisturbed state (normalised), or None
    equilibrium_note: str
    references: dict[str, dict[str, torch.Tensor]]  # case id → its ramp-only reference


STEADY_TOL = 1e-2  # RMS change / RMS below which a flow counts as steady


def _rms_change(w: np.ndarray, a: int, b: int) -> float:
    w = w.astype(np.float64)
    return float(np.sqrt(np.mean((w[b] - w[a]) ** 2)) / (np.sqrt(np.mean(w[a] ** 2)) + 1e-30))


def _steady_reference(dsx, first_case: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray] | None, str]:
    """The undisturbed steady state for the equilibrium term: the steady reference's last
    snapshot, or — without a finished reference — the first snapshot of a training case (every
    case starts from the steady undisturbed flow, MISSION §1), if the flow is steady there."""
    a0 = float(np.degrees(first_case["alpha"][0]))
    ids = [r for r in dsx.reference_ids if "K" not in dsx.parameters(r)
           and abs(float(dsx.parameters(r).get("alpha_deg", np.nan)) - a0) < 0.5]
    if ids:  # the undisturbed fixed airfoil at the cases' initial α (0° ramp, 20° fixed-α)
        ref = read_case(dsx.reference(ids[0]))
        k = ref["vorticity"].shape[0]
        unsteady = _rms_change(ref["vorticity"], max(k - 5, 0), k - 1) if k > 1 else 0.0
        if unsteady > STEADY_TOL:
            return None, (f"reference {ids[0]} is not steady (RMS change {unsteady:.3g} of its RMS "
                          f"over its last 5 snapshots): the equilibrium term is dropped")
        return {q: v[-1:] for q, v in ref.items()}, f"last snapshot of reference {ids[0]} (steady)"
    w = first_case["vorticity"]
    unsteady = _rms_change(w, 0, min(2, w.shape[0] - 1))
    if unsteady > STEADY_TOL:
        return None, (f"no steady reference, and the initial flow changes by {unsteady:.3g} of its "
                      f"RMS over 2 snapshots (not steady): the equilibrium term is dropped")
    return ({q: v[:1].copy() for q, v in first_case.items()},
            f"no finished steady reference: snapshot 0 of the first training case (the steady "
            f"undisturbed start; RMS change over 2 snapshots {unsteady:.3g})")


def _dt_store(dsx, train: list[str], ids: list[str]) -> dict:
    """Snapshot interval for the forecast: the mean over the training cases (cases whose solver
    step does not divide the storage interval store at slightly different intervals); the
    range over all cases used is recorded beside it."""
    dts = {c: float(dsx.jobs[c].get("dt_store") or dsx.case(c).attrs["dt_store"]) for c in ids}
    return {"dt_store": float(np.mean([dts[c] for c in train])),
            "dt_store_range": [min(dts.values()), max(dts.values())],
            "dt_store_note": "forecast dt = mean dt_store over the train split"}


def portable_path(path: str | Path) -> str:
    """The dataset folder as the card records it: relative to the working directory (the repository root
    for ``make train``) when it lies beneath it, so the card stays valid in another clone; absolute
    otherwise. Readers resolve a relative path against their working directory."""
    full = Path(path).resolve()
    try:
        return full.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(full)


def prepare(path: str | Path, max_train_cases: int | None = None, allow_incomplete: bool = False,
            split_seed: int = 0, progress: bool = False) -> Prepared:
    from training.dataset import load_dataset

    dsx = load_dataset(path, allow_incomplete=allow_incomplete)
    split = divide_split(dsx.split, split_seed)
    if max_train_cases is not None:
        split["train"] = split["train"][:max_train_cases]
    ids = split["train"] + split["validation"] + split["test"]
    it = ids
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(ids, desc="reading cases", leave=False)
    raw = {cid: read_case(dsx.case(cid)) for cid in it}
    norm = normalisation_from([raw[c] for c in split["train"]])
    eq_raw, note = _steady_reference(dsx, raw[split["train"][0]])
    tensors = {}
    for cid in ids:  # the physical field is the denormalised tensor; keep one copy in memory
        tensors[cid] = to_tensors(raw[cid], norm)
        raw[cid].pop("vorticity")
    first = dsx.case(split["train"][0])
    refs = {}
    for cid in ids:
        rid = f"ramp_only_{cid}"
        if rid in dsx.reference_ids:
            refs[cid] = to_tensors(read_case(dsx.reference(rid)), norm)
    shapes = {tuple(tensors[c]["vorticity"].shape) for c in ids}
    if len(shapes) != 1:
        raise TrainDataError(f"cases have different (time, ny, nx) {sorted(shapes)}")
    block = {"path": portable_path(path), "digest": dataset_digest(dsx, ids),
             "preset": (dsx.preset or {}).get("name"),
             "solver_version": sorted({dsx.jobs[c].get("solver_version") for c in ids}),
             "n_cases": len(ids), "n_snapshots": int(next(iter(shapes))[0]),
             **_dt_store(dsx, split["train"], ids)}
    return Prepared(Path(path), split, raw, tensors, norm, grid_block(first), block,
                    None if eq_raw is None else to_tensors(eq_raw, norm), note, refs)
