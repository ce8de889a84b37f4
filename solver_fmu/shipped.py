"""Steady precursor states shipped with the package, so that a first run on an empty cache does
not spend its set-up marching the precursor (docs/performance.md).

:func:`solver_fmu.run.steady_state` names a state by the digest of its precursor config
(``steady_<digest>.npz``). When the cache lacks that file it looks here for the same name, and
uses the shipped state only if its stored config equals the requested one and it was written by
this solver version (``solver_fmu.__version__``); any other file is ignored and the precursor is
computed as before. The shipped files hold what the cache holds, compressed: the shipped model's
default co-simulation case (the paper's Fig. 5 grid at α₀ = 0, and the same state relaxed at that
case's first Δt). ``make precursor`` (``python -m orchestration.precursor``) rewrites them; a
fast test checks that the shipped model's case finds them and that they are steady under the
current solver, a slow test recomputes them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import __version__
from .config import SolverConfig
from .files import atomic_path

#: the shipped states (the FMU build copies the package, this folder included)
SHIPPED = Path(__file__).with_name("resources") / "precursor"


def read_state(data) -> tuple[np.ndarray, np.ndarray, dict | None]:
    """(vorticity, surface point forces, far-wake state or None) from an open precursor ``.npz``."""
    wake = ({"blobs": data["wake_blobs"].copy(), "blend": data["wake_blend"].copy()}
            if "wake_blobs" in data else None)
    return data["omega"].copy(), data["force"].copy(), wake


def load_shipped(name: str, expected: SolverConfig, folder: Path | None = None) -> tuple | None:
    """The shipped state ``name`` if its stored config is ``expected`` (a :class:`SolverConfig`)
    and its solver version is this one; None otherwise (absent, another config or version,
    unreadable: then compute)."""
    path = Path(folder if folder is not None else SHIPPED) / name
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            if (str(data["solver_version"]) != __version__
                    or SolverConfig.from_dict(json.loads(str(data["config"]))) != expected):
                return None
            return read_state(data)
    except (OSError, KeyError, ValueError, TypeError):  # unreadable, or another version's config
        return None


def ship(cached: Path, folder: Path | None = None) -> Path:
    """Write the cache file ``cached`` (``steady_<digest>.npz``) compressed into ``folder``
    (default :data:`SHIPPED`), with this solver version; returns the written path."""
    cached = Path(cached)
    with np.load(cached) as data:
        arrays = {k: data[k] for k in data.files}
    out = Path(folder if folder is not None else SHIPPED) / cached.name
    with atomic_path(out) as tmp:
        np.savez_compressed(tmp, solver_version=np.str_(__version__), **arrays)
    return out
