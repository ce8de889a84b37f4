"""On-disk layout: one Zarr (v3) store per case, written under a temporary name and renamed into
place when complete, plus ``index.json`` (written atomically) that lists the plan and the status
of every job.

    <root>/index.json                         plan, split, per-job status / error
    <root>/log.jsonl                          one line per run event (timestamps live only here)
    <root>/cases/case_0000.zarr               one case: vorticity, cp, cl, cd, alpha, alpha_dot
    <root>/references/steady_alpha0.zarr      undisturbed references, same layout

A store only ever appears under its final name complete (``os.rename`` of a directory is atomic
on POSIX), so a killed run leaves at most ``.tmp-*`` folders, which the next run removes.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np
import xarray as xr
import zarr.codecs

from .errors import CaseValidationError

FORMAT = "latentgust-dataset"
FORMAT_VERSION = 1
INDEX = "index.json"
LOG = "log.jsonl"
TMP_MARK = ".tmp-"

#: name → (dims, units, long name). Every field is stored as float32.
FIELDS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "vorticity": (("time", "y", "x"), "U/c", "vorticity on the inertial crop grid"),
    "cp": (("time", "sensor"), "1", "surface pressure coefficient at the sensors"),
    "cl": (("time",), "1", "lift coefficient (normal to the free stream)"),
    "cd": (("time",), "1", "drag coefficient (along the free stream)"),
    "alpha": (("time",), "rad", "angle of attack (nose-up positive)"),
    "alpha_dot": (("time",), "rad U/c", "pitch rate"),
}
COORD_UNITS = {"time": "c/U", "x": "c", "y": "c", "sensor": "1"}
VORTICITY_CHUNK = 50  # snapshots per vorticity chunk (≈ 5.8 MB raw at 120 × 240)


def _codec() -> zarr.codecs.BloscCodec:
    return zarr.codecs.BloscCodec(cname="zstd", clevel=5, shuffle="bitshuffle")


def result_to_dataset(result, job, n_snapshots: int | None) -> xr.Dataset:
    """Package one solver result (``SimulationResult`` or anything with its fields) as a
    self-describing xarray Dataset; keeps the first ``n_snapshots`` snapshots."""
    t = np.asarray(result.t, dtype=np.float64)
    k = t.shape[0]
    if n_snapshots is not None:
        if k < n_snapshots:
            raise CaseValidationError(
                job.job_id, "time",
                f"the solver returned {k} snapshots, the dataset keeps {n_snapshots} "
                f"(Δt_store = {float(result.dt_store):.4g}, t_final = {job.config.t_final}); "
                f"raise t_final")
        k = n_snapshots
    data = {
        "vorticity": np.asarray(result.vorticity)[:k],
        "cp": np.asarray(result.cp)[:k],
        "cl": np.asarray(result.cl)[:k],
        "cd": np.asarray(result.cd)[:k],
        "alpha": np.asarray(result.alpha)[:k],
        "alpha_dot": np.asarray(result.alpha_dot)[:k],
    }
    crop_x = np.asarray(result.crop_x, dtype=np.float64)
    crop_y = np.asarray(result.crop_y, dtype=np.float64)
    n_sensors = data["cp"].shape[1] if data["cp"].ndim == 2 else -1
    expected = {"vorticity": (k, crop_y.size, crop_x.size), "cp": (k, n_sensors)}
    for name, arr in data.items():
        shape = expected.get(name, (k,))
        if arr.shape != shape:
            raise CaseValidationError(job.job_id, name,
                                      f"solver output has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            raise CaseValidationError(job.job_id, name, "solver output is not finite")
    variables = {
        name: (FIELDS[name][0], arr.astype(np.float32),
               {"units": FIELDS[name][1], "long_name": FIELDS[name][2]})
        for name, arr in data.items()
    }
    coords = {
        "time": ("time", t[:k], {"units": COORD_UNITS["time"], "long_name": "time"}),
        "x": ("x", crop_x, {"units": "c", "long_name": "x (inertial, leading edge at 0)"}),
        "y": ("y", crop_y, {"units": "c", "long_name": "y (inertial)"}),
        "sensor": ("sensor", np.arange(1, n_sensors + 1, dtype=np.int32),
                   {"units": "1", "long_name": "sensor number (6 = leading edge)"}),
    }
    config = job.config
    attrs = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "case_id": job.job_id,
        "role": job.role,
        "description": job.description,
        "parameters": json.dumps(job.params, sort_keys=True),
        "config": config.to_json(),
        "config_digest": config.digest(),
        "solver_version": str(result.version),
        "dt_solver": float(result.dt_solver),
        "dt_store": float(result.dt_store),
        "n_snapshots": int(k),
    }
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def write_store(ds: xr.Dataset, final: Path) -> int:
    """Write ``ds`` to a temporary store beside ``final`` and rename it into place.

    Returns the size on disk in bytes. If ``final`` already exists (another worker finished the
    same job first) the new copy is discarded and the existing one kept."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}{TMP_MARK}{uuid.uuid4().hex[:8]}")
    k = ds.sizes["time"]
    encoding = {name: {"compressors": (_codec(),)} for name in FIELDS}
    encoding["vorticity"]["chunks"] = (min(VORTICITY_CHUNK, k), ds.sizes["y"], ds.sizes["x"])
    try:
        ds.to_zarr(tmp, mode="w-", zarr_format=3, consolidated=False, encoding=encoding)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.exists():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return du(final)


def du(path: Path) -> int:
    """Bytes on disk under ``path`` (file sizes; what ``du --apparent-size`` reports)."""
    path = Path(path)
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def open_store(path: Path) -> xr.Dataset:
    """Lazily open one case store (dask-backed arrays)."""
    return xr.open_zarr(path, consolidated=False, zarr_format=3)


def store_digest(path: Path) -> str | None:
    """Config digest recorded in a finished store, or None if there is no readable store."""
    try:
        import zarr

        return zarr.open_group(str(path), mode="r", zarr_format=3).attrs.get("config_digest")
    except Exception:  # noqa: BLE001 - anything unreadable counts as "not finished"
        return None


def remove_stale_temporaries(root: Path) -> list[Path]:
    """Delete ``.tmp-*`` stores left by a killed run (call only while holding the lock)."""
    removed = []
    for p in Path(root).glob(f".{INDEX}{TMP_MARK}*"):  # an index write cut short
        p.unlink(missing_ok=True)
        removed.append(p)
    for sub in ("cases", "references"):
        d = Path(root) / sub
        if d.is_dir():
            for p in d.iterdir():
                if TMP_MARK in p.name:
                    shutil.rmtree(p, ignore_errors=True)
                    removed.append(p)
    return removed


# -- index ------------------------------------------------------------------------------------
def write_json_atomic(path: Path, obj: object) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_index(root: Path) -> dict | None:
    p = Path(root) / INDEX
    if not p.exists():
        return None
    with open(p) as f:
        return json.load(f)


def append_log(root: Path, event: str, **fields: object) -> None:
    rec = {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "pid": os.getpid(), "event": event}
    rec.update(fields)
    with open(Path(root) / LOG, "a") as f:
        f.write(json.dumps(rec, sort_keys=True) + "\n")
