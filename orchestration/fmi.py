"""A thin fmpy wrapper: one FMU instance, its variables by name, every call checked.

A non-OK status raises :class:`FMUCallError` with the FMU's logged messages. FMUs are unpacked
once into ``$LATENTGUST_FMU_CACHE`` (default ``~/.cache/latentgust/fmu/<name>-<sha256>``) and
reused: the packages inside keep their compiled numba kernels there between runs (a fresh
temporary unpacking recompiles them, ≈ 10 s), and an imported package never loses its files
while the process runs.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)

from solver_fmu.files import atomic_path, cache_dir

from .errors import FMUCallError, FMUFileError


def model_description(path: str | Path):
    """The FMU's model description (fmpy); a file that is no FMU raises :class:`FMUFileError`."""
    import zipfile

    try:
        return read_model_description(str(path))
    except (zipfile.BadZipFile, KeyError, OSError, ValueError) as err:
        raise FMUFileError(f"FMU {path} is not a readable FMU ({type(err).__name__}: {err}): rebuild it with "
                           "`make fmus`") from None


def unpacked(path: Path) -> Path:
    """The FMU's unpacked folder in the cache (unpacked atomically on first use)."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    root = Path(os.environ.get("LATENTGUST_FMU_CACHE", cache_dir() / "fmu"))
    target = root / f"{path.stem}-{digest}"
    if not (target / "modelDescription.xml").is_file():
        with atomic_path(target, keep_existing=True) as tmp:  # another process may win the race
            extract(str(path), unzipdir=str(tmp))
        _prune(root, path.stem, keep=target)
    return target


def _prune(root: Path, stem: str, keep: Path, n_keep: int = 4) -> None:
    """Drop all but the ``n_keep`` most recently unpacked builds of one FMU (each build has a new
    GUID, hence a new digest); a build in use by another process survives unless it is older."""
    old = sorted((p for p in root.glob(f"{stem}-*") if p != keep and p.is_dir()),
                 key=lambda p: p.stat().st_mtime, reverse=True)
    for p in old[n_keep - 1:]:
        shutil.rmtree(p, ignore_errors=True)


class FMU:
    """One co-simulation instance of the FMU at ``path`` (unpacked by :func:`unpacked` unless
    ``unzip_dir`` is given)."""

    def __init__(self, path: str | Path, instance_name: str, unzip_dir: str | Path | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU {self.path} does not exist (build it with `make fmus`)")
        self.md = model_description(self.path)
        if unzip_dir is None:
            self.dir = str(unpacked(self.path))
        else:
            self.dir = extract(str(self.path), unzipdir=str(unzip_dir))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.name = instance_name
        self.messages: list[str] = []

        @fmi2CallbackLoggerTYPE
        def logger(env, name, status, category, message):
            self.messages.append((message or b"").decode("utf-8", "replace"))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = logger
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._logger = logger  # keep the ctypes callback alive
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.fmu.instantiate(loggingOn=True, callbacks=self._cb)
        self._alive = True

    # -- calls ------------------------------------------------------------------------------
    def call(self, name: str, *args):
        before = len(self.messages)
        try:
            return getattr(self.fmu, name)(*args)
        except FMICallException as err:
            raise FMUCallError(self.name, f"fmi2{name[0].upper()}{name[1:]}", err.status,
                               self.messages[before:]) from None

    def initialize(self, start_values: dict, start_time: float = 0.0) -> None:
        self.call("setupExperiment", None, start_time)
        self.call("enterInitializationMode")
        self.set(start_values)
        self.call("exitInitializationMode")

    def vr(self, names):
        try:
            return [self.vars[n].valueReference for n in names]
        except KeyError as err:
            raise KeyError(f"{self.name}: no variable {err.args[0]!r} in {self.path.name}") from None

    def set(self, values: dict) -> None:
        by_type: dict[str, tuple[list, list]] = {}
        for k, v in values.items():
            t = self.vars[k].type if k in self.vars else None
            if t is None:
                self.vr([k])
            refs, vals = by_type.setdefault(t, ([], []))
            refs.append(self.vars[k].valueReference)
            vals.append(v)
        for t, (refs, vals) in by_type.items():
            self.call({"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean",
                       "String": "setString"}[t], refs, vals)

    def real(self, names) -> np.ndarray:
        return np.asarray(self.call("getReal", self.vr(names)), float)

    def integer(self, names) -> list[int]:
        return list(self.call("getInteger", self.vr(names)))

    def string(self, name: str) -> str:
        v = self.call("getString", self.vr([name]))[0]
        return v.decode() if isinstance(v, bytes) else v

    def do_step(self, t: float, h: float) -> None:
        self.call("doStep", t, h)

    def close(self) -> None:
        if self._alive:
            self._alive = False
            try:
                self.fmu.terminate()
            except FMICallException:
                pass
            self.fmu.freeInstance()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
