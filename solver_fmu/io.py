"""Result files: one writer for single results (``save_result``) and dataset cases.

Files are NetCDF4/HDF5 written with h5netcdf in the schema of :mod:`solver_fmu.schema`: named
dimensions (HDF5 dimension scales), units and CF attributes, the config as JSON, the solver
version. ``.h5`` and ``.nc`` are the same format, so ``xarray.open_dataset`` (engine h5netcdf)
and ``h5py`` both read either. The vorticity is float32, one chunk per snapshot, shuffled and
deflated. Every file is written under a temporary name beside its final one and renamed into place
when complete, so an interrupted write never leaves a half-written file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__
from .config import SolverConfig
from .errors import OutputPathError, RestartFileError, SchemaError
from .files import atomic_path
from .schema import (
    ALPHA_CONVENTION,
    BODY_VARIABLES,
    CONVENTIONS,
    COORDINATES,
    DATA,
    OUTLINE_POINTS,
    SCHEMA,
    SCHEMA_VERSION,
    VARIABLES,
)

if TYPE_CHECKING:
    from .solver import SimulationResult

#: Suffixes of result files (all the same NetCDF4/HDF5 format).
SUFFIXES = (".h5", ".hdf5", ".nc")
#: Deflate level of the vorticity (gzip, after the byte shuffle).
DEFLATE_LEVEL = 4


# -- output paths -----------------------------------------------------------------------------
def check_output_path(path: str | os.PathLike, suffixes: tuple[str, ...] = SUFFIXES) -> Path:
    """Check, before any work, that ``path`` can be written: a known suffix and a folder that
    exists and is writable, or whose parent does (the folder is then created when writing).
    Raises :class:`OutputPathError`; creates nothing."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise OutputPathError(path, f"unknown suffix {path.suffix!r}; expected one of {', '.join(suffixes)}")
    if path.is_dir():
        raise OutputPathError(path, "is a folder; give a file name")
    folder = path.parent
    if not folder.exists():
        if not folder.parent.is_dir():
            raise OutputPathError(path, f"folder {folder} does not exist, nor does {folder.parent}; create it first")
        folder = folder.parent
    elif not folder.is_dir():
        raise OutputPathError(path, f"{folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(path, f"folder {folder} is not writable")
    return path


# -- schema arrays ----------------------------------------------------------------------------
def body_geometry(config: SolverConfig, sensor_fractions) -> dict[str, np.ndarray]:
    """Outline (reference pose, body coordinates, ``OUTLINE_POINTS`` points uniform in arc from
    the trailing edge) and sensor positions of the solver's own body; {} without a body."""
    if config.body is None:
        return {}
    from .bodies import make_body

    body = make_body(config.body, config.dx)
    outline = body.at_arc(np.arange(OUTLINE_POINTS) / OUTLINE_POINTS)[0]
    fr = np.asarray(sensor_fractions, dtype=np.float64)
    sensors = body.at_arc(fr)[0] if fr.size else np.zeros((0, 2))
    return {"sensor_fraction": fr, "sensor_x": sensors[:, 0], "sensor_y": sensors[:, 1],
            "outline_x": outline[:, 0], "outline_y": outline[:, 1]}


def result_arrays(result: SimulationResult, n_snapshots: int | None = None) -> dict[str, np.ndarray]:
    """The schema's variables of ``result`` (first ``n_snapshots`` snapshots), in their dtypes."""
    k = len(result.t) if n_snapshots is None else int(n_snapshots)
    cp = np.asarray(result.cp)
    out = {"time": np.asarray(result.t)[:k], "x": np.asarray(result.crop_x), "y": np.asarray(result.crop_y),
           "sensor": np.arange(1, cp.shape[-1] + 1)}
    for name in ("vorticity", "cp", "cl", "cd", "alpha", "alpha_dot"):
        out[name] = np.asarray(getattr(result, name))[:k]
    out.update(body_geometry(result.config, result.sensor_fractions))
    return {name: np.asarray(a, dtype=VARIABLES[name].dtype) for name, a in out.items()}


def result_attrs(result: SimulationResult, n_snapshots: int | None = None) -> dict:
    cfg = result.config
    k = len(result.t) if n_snapshots is None else int(n_snapshots)
    return {
        "Conventions": CONVENTIONS,
        "title": "LatentGust flow case",
        "source": f"LatentGust solver_fmu {__version__}",
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "frame": "inertial",
        "config": cfg.to_json(),
        "config_digest": cfg.digest(),
        "solver_version": str(result.version),
        "dt_solver": float(result.dt_solver),
        "dt_store": float(result.dt_store),
        "n_snapshots": k,
        "body_kind": "none" if cfg.body is None else cfg.body.kind.value,
        "body_pivot": np.asarray(cfg.motion.pivot, dtype=np.float64),
        "alpha_convention": ALPHA_CONVENTION,
    }


def _sizes(arrays: Mapping[str, np.ndarray]) -> dict[str, int]:
    sizes: dict[str, int] = {}
    for name, arr in arrays.items():
        if name not in VARIABLES:
            raise SchemaError(name, f"not in the result schema ({', '.join(VARIABLES)})")
        dims = VARIABLES[name].dims
        if arr.ndim != len(dims):
            raise SchemaError(name, f"shape {arr.shape}, expected dimensions {dims}")
        for dim, n in zip(dims, arr.shape, strict=True):
            if sizes.setdefault(dim, n) != n:
                raise SchemaError(name, f"dimension {dim!r} has length {n}, another variable gives {sizes[dim]}")
    missing = [v.name for v in COORDINATES + DATA if v.name not in arrays and v.name not in BODY_VARIABLES]
    if missing:
        raise SchemaError(missing[0], "missing")
    return sizes


# -- the writer -------------------------------------------------------------------------------
def write_arrays(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, object]) -> int:
    """Write schema arrays and global attributes to ``path`` (NetCDF4/HDF5) atomically; returns the
    file size in bytes. The one writer behind ``save_result`` and the dataset store."""
    import h5netcdf

    path = Path(path)
    sizes = _sizes(arrays)
    with atomic_path(path) as tmp:
        with h5netcdf.File(tmp, "w") as f:
            f.dimensions = sizes
            for key, value in attrs.items():
                f.attrs[key] = value
            for v in COORDINATES + DATA:
                if v.name not in arrays:
                    continue
                arr = np.asarray(arrays[v.name], dtype=v.dtype)
                kw: dict = {}
                if v.name == "vorticity" and arr.size:
                    kw = {"chunks": (1, *arr.shape[1:]), "compression": "gzip",
                          "compression_opts": DEFLATE_LEVEL, "shuffle": True}
                var = f.create_variable(v.name, v.dims, dtype=arr.dtype, data=arr, **kw)
                for key, value in v.cf_attrs().items():
                    var.attrs[key] = value
                if v.name == "cp" and "sensor_fraction" in arrays:
                    var.attrs["coordinates"] = "sensor_fraction sensor_x sensor_y"
            aux = [c.name for c in COORDINATES if c.name in arrays and c.dims != (c.name,)]
            if aux:  # CF: auxiliary coordinates (xarray reads them as coordinates)
                f.attrs["coordinates"] = " ".join(aux)
    return path.stat().st_size


def write_result(result: SimulationResult, path: str | os.PathLike, *, n_snapshots: int | None = None,
                 attrs: Mapping[str, object] | None = None) -> int:
    """Write ``result`` (its first ``n_snapshots`` snapshots) with extra global ``attrs``."""
    all_attrs = result_attrs(result, n_snapshots)
    all_attrs.update(attrs or {})
    return write_arrays(path, result_arrays(result, n_snapshots), all_attrs)


def save_result(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Write a result to ``path`` (.h5, .hdf5 or .nc: the same NetCDF4/HDF5 format) atomically."""
    path = check_output_path(path)
    write_result(result, path)
    return path


# -- readers ----------------------------------------------------------------------------------
def load_result(path: str | os.PathLike) -> SimulationResult:
    """Read a result file (any suffix of :data:`SUFFIXES`) back into a ``SimulationResult``."""
    import h5netcdf

    from .solver import SimulationResult

    path = Path(path)
    if not path.exists():
        raise RestartFileError(f"result file {path} does not exist")
    try:
        with h5netcdf.File(path, "r") as f:
            schema = f.attrs.get("schema")
            if schema != SCHEMA:
                got = ("no schema attribute (a file of the pre-schema layout, or not a LatentGust result)"
                       if schema is None else f"schema {schema!r}")
                raise ValueError(f"{got}, expected schema {SCHEMA!r}")
            v = {name: f.variables[name][...] for name in f.variables}
            cfg = SolverConfig.from_dict(json.loads(f.attrs["config"]))
            return SimulationResult(
                config=cfg, t=v["time"], alpha=v["alpha"], alpha_dot=v["alpha_dot"], cl=v["cl"], cd=v["cd"],
                cp=v["cp"], vorticity=v["vorticity"], crop_x=v["x"], crop_y=v["y"],
                sensor_fractions=v.get("sensor_fraction", np.zeros(0)), dt_solver=float(f.attrs["dt_solver"]),
                dt_store=float(f.attrs["dt_store"]), version=str(f.attrs["solver_version"]))
    except (OSError, KeyError, ValueError, TypeError) as err:
        raise RestartFileError(f"{path} is not a readable LatentGust result ({type(err).__name__}: {err})") from err


def open_result(path: str | os.PathLike, chunks: Mapping[str, int] | None = None):
    """Open a result file lazily as an ``xarray.Dataset`` (dask arrays when ``chunks`` is given,
    e.g. ``{"time": 50}``; ``{}`` keeps the file's chunks)."""
    import xarray as xr

    return xr.open_dataset(path, engine="h5netcdf", chunks=chunks)


def to_xarray(result: SimulationResult):
    """``result`` as an in-memory ``xarray.Dataset`` in the schema."""
    import xarray as xr

    arrays = result_arrays(result)
    coords = {n: (VARIABLES[n].dims, a, VARIABLES[n].cf_attrs()) for n, a in arrays.items()
              if n in {c.name for c in COORDINATES}}
    data = {n: (VARIABLES[n].dims, a, VARIABLES[n].cf_attrs()) for n, a in arrays.items() if n not in coords}
    return xr.Dataset(data, coords=coords, attrs=result_attrs(result))


__all__ = ["SUFFIXES", "check_output_path", "save_result", "load_result", "open_result", "to_xarray",
           "write_result", "write_arrays", "result_arrays", "result_attrs", "body_geometry"]
