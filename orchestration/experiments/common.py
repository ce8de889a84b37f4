"""What every experiment shares: its settings, the piece cache (atomic, resumable), the output
writer (figures, ``numbers.json``, ``summary.md`` in ``DIR/<experiment>/``) and named errors.

A *piece* is one unit of work an experiment caches: a co-simulation, a solver run, an offline
analysis. :meth:`.cache.Cache.piece` returns the stored value when a file for the piece exists and
was computed from the same inputs (:func:`key_of`: the model card's digest, the case, the settings
that change the result) and the same source of the modules that compute it; else it computes the
value and writes it atomically as NPZ/JSON (temporary name, then rename), so an interrupted
experiment resumes at the piece it was in and a finished piece is never recomputed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

from latentgust_contract.card import SHIPPED_MODEL
from latentgust_contract.signals import default
from solver_fmu.files import atomic_path, write_json_atomic

from .cache import Cache


class ExperimentError(Exception):
    """Base class of the experiments' named errors."""


class PrerequisiteMissingError(ExperimentError):
    """Something an experiment needs (a model, a dataset, a master feature) is absent; the
    message says what to build."""


class ExperimentSkipped(ExperimentError):
    """The experiment cannot run with this checkout yet (reason in the message); not a failure."""


@dataclass(frozen=True)
class Settings:
    """Settings of one ``latentgust experiments`` run. ``t_final`` None: each case's own duration
    (6 convective times, the paper's 250 cycles); ``start``/``substeps`` go to the solver
    (``rest`` and a fixed substep count make small test runs cheap)."""

    model: Path = Path(SHIPPED_MODEL)
    fmus: Path = Path("build")
    data: Path | None = None
    fixed_model: Path = Path("models/latentgust-fixed-alpha-v1")
    t_final: float | None = None
    ensemble: int = default("ensemble_size")
    field_every: int = 5
    start: str = "steady"
    substeps: int = 0
    max_cases: int | None = None
    filter_seed: int = 0  # the estimator's seed (metrics: the mean ± s.e. over seeds is over runs of this)
    n_configs: int | None = None  # metrics: only the first N configurations (None: all)

    def __post_init__(self) -> None:
        if self.t_final is not None and not self.t_final > 0:
            raise ExperimentError(f"t_final = {self.t_final!r}: expected a positive duration")
        if not (isinstance(self.ensemble, int) and self.ensemble >= 2):
            raise ExperimentError(f"ensemble = {self.ensemble!r}: expected an integer ≥ 2")
        if not (isinstance(self.field_every, int) and self.field_every >= 1):
            raise ExperimentError(f"field_every = {self.field_every!r}: expected an integer ≥ 1")
        if self.start not in ("steady", "rest"):
            raise ExperimentError(f"start = {self.start!r}: expected 'steady' or 'rest'")

    def duration(self, default: float = 6.0) -> float:
        return default if self.t_final is None else float(self.t_final)

    def require_model(self) -> dict:
        if not (self.model / "card.json").is_file():
            raise PrerequisiteMissingError(f"no trained model at {self.model} (card.json + weights.safetensors): "
                                           "run `make train`, or pass --model PATH")
        return json.loads((self.model / "card.json").read_text())

    def fmu(self, which: str) -> Path:
        p = self.fmus / f"LatentGust{which}.fmu"
        if not p.is_file():
            raise PrerequisiteMissingError(f"FMU {p} not built: run `make fmus` (or pass --fmus DIR)")
        return p

    def card_digest(self) -> str:
        return hashlib.sha256((self.model / "card.json").read_bytes()).hexdigest()[:16]


def _jsonable(obj):
    if is_dataclass(obj):
        return _jsonable(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


def key_of(**parts) -> str:
    """A digest of the inputs a piece depends on (the code that computes it is keyed by
    :meth:`.cache.Cache.piece`)."""
    text = json.dumps(_jsonable(parts), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass
class Output:
    """What an experiment writes into ``DIR/<name>/``: figures (PNG), ``numbers.json``,
    ``summary.md`` — each atomically."""

    folder: Path

    def __post_init__(self) -> None:
        self.folder = Path(self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.cache = Cache(self.folder / "cache")

    def figure(self, fig, name: str) -> Path:
        import matplotlib.pyplot as plt

        path = self.folder / f"{name}.png"
        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110, format="png")
        finally:
            plt.close(fig)
        return path

    def numbers(self, obj: dict) -> Path:
        return write_json_atomic(self.folder / "numbers.json", _jsonable(obj))

    def summary(self, text: str) -> Path:
        path = self.folder / "summary.md"
        with atomic_path(path) as tmp:
            Path(tmp).write_text(text)
        return path


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def nearest(t, values) -> list[int]:
    """Indices of the entries of ``t`` nearest to each of ``values`` (values beyond t's range are
    dropped)."""
    import numpy as np

    t = np.asarray(t, float)
    if not len(t):
        return []
    h = t[1] - t[0] if len(t) > 1 else 1.0
    return [int(np.argmin(np.abs(t - v))) for v in values if t[0] - h / 2 <= v <= t[-1] + h / 2]
