"""The replay plant: a master-side source that plays a stored case at the model's Δt in place of
the solver FMU (``latentgust replay``; the all-case metrics).

A :class:`ReplaySource` holds one recorded case — sensor Cp, the truth (C_L, C_D, α, α̇) and,
where recorded, the vorticity crop — read from a dataset case (``cases/case_NNNN.nc``) or any
result file of :mod:`solver_fmu.io` (:meth:`ReplaySource.from_file`), or from the truth of a
finished co-simulation (:meth:`ReplaySource.from_cosim`). A :class:`ReplayPlant` exposes it
through the part of the solver FMU's interface the master uses (:class:`orchestration.fmi.FMU`:
``initialize``, ``real``, ``integer``, ``do_step``, ``close``; the crop written to
``crop_file`` as ``.npy`` float32, atomically, every ``crop_every`` steps and at t = 0), so
:func:`orchestration.master.run` drives the estimator FMU from it with the same loop, sensor model
and recording as a live run. Given the same Cp, a replay equals the live co-simulation to
round-off (``tests/orchestration/test_replay.py``).

Before any work the source is checked against the model card (:func:`check_source`): Δt (the
recording's time step equals the card's ``forecast.dt`` to 1e−6 relative, uniformly), sensor
positions, Re, Δx, crop extent and shape; every difference is listed in one
:class:`ReplayMismatchError`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from latentgust_contract.card import CardSummary
from solver_fmu.config import wake_fields

from .errors import CosimError, ModelCardMismatchError

N_SENSORS = 11
LOADS = ("C_L", "C_D", "alpha", "alpha_dot")
#: relative tolerance of the recording's time step against the card's Δt
DT_RTOL = 1e-6
UNRECORDED = "unrecorded"  # ReplaySource.wake of data that does not say which wake rule made it


class ReplaySourceError(CosimError, ValueError):
    """The file to replay cannot be read as a recorded case."""


class ReplayMismatchError(ModelCardMismatchError):
    """The recording's Δt, sensors, grid or length do not fit the model card / the run."""

    def __init__(self, mismatches: list[str], source: str = "recording"):
        self.mismatches = mismatches
        CosimError.__init__(self, f"{source} does not match the model card: " + "; ".join(mismatches))


@dataclass
class ReplaySource:
    """One recorded case. ``vorticity`` (S, ny, nx) is given at steps ``field_steps`` (every step
    of a dataset case; every ``field_every``-th of a co-simulation), or None."""

    name: str
    t: np.ndarray                       # (K+1,), uniform
    loads: dict[str, np.ndarray]        # C_L, C_D, alpha, alpha_dot (K+1,)
    cp: np.ndarray                      # (K+1, 11)
    sensor_fraction: np.ndarray         # (11,)
    reynolds: float
    dx: float
    crop: tuple[float, float, float, float]
    crop_shape: tuple[int, int]         # (ny, nx)
    vorticity: np.ndarray | None = None
    field_steps: np.ndarray | None = None
    params: dict = field(default_factory=dict)   # K, Dy, sigma, y0, t0, motion, start (for the record)
    # the solver's wake rule (WakeConfig fields; None: dropped at the edge); UNRECORDED for data
    # that does not say (measurements): then it is not checked against the card
    wake: dict | None | str = UNRECORDED

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else float("nan")

    @property
    def n_steps(self) -> int:
        return len(self.t) - 1

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path) -> ReplaySource:
        """A dataset case or a ``solver_fmu.io`` result file (NetCDF4/HDF5, the result schema)."""
        from solver_fmu.errors import SolverError
        from solver_fmu.io import load_result

        path = Path(path)
        try:
            r = load_result(path)
        except SolverError as err:
            raise ReplaySourceError(f"cannot replay {path}: {err}") from None
        cfg = r.config
        params = {"motion": str(getattr(cfg.motion.kind, "value", cfg.motion.kind)), "K": cfg.motion.K,
                  "t_ramp": cfg.motion.t_ramp, "start": cfg.start}
        if cfg.gust is not None:
            g = cfg.gust
            params.update(Dy=g.Dy, sigma=g.sigma_x, y0=g.y0, t0=g.t0)
        vort = np.asarray(r.vorticity, np.float32)
        n = len(r.t)
        return cls(name=path.stem, t=np.asarray(r.t, float),
                   loads={"C_L": np.asarray(r.cl, float), "C_D": np.asarray(r.cd, float),
                          "alpha": np.asarray(r.alpha, float), "alpha_dot": np.asarray(r.alpha_dot, float)},
                   cp=np.asarray(r.cp, float), sensor_fraction=np.asarray(r.sensor_fractions, float),
                   reynolds=float(cfg.reynolds), dx=float(cfg.dx), crop=tuple(float(v) for v in cfg.crop),
                   crop_shape=(len(r.crop_y), len(r.crop_x)), vorticity=vort if vort.shape[0] == n else None,
                   field_steps=np.arange(n) if vort.shape[0] == n else None, params=params,
                   wake=None if cfg.wake is None else dataclasses.asdict(cfg.wake))

    @classmethod
    def from_cosim(cls, res, name: str | None = None) -> ReplaySource:
        """The truth of a finished co-simulation (:class:`orchestration.master.CosimResult`)."""
        card, h = res.card, float(res.t[1] - res.t[0])  # the estimator FMU's CardSummary
        steps = np.rint(np.asarray(res.fields_t) / h).astype(int)
        c = res.case
        return cls(name=name or c.name, t=np.asarray(res.t, float),
                   loads={q: np.asarray(res.truth[q], float) for q in LOADS}, cp=np.asarray(res.truth["Cp"], float),
                   sensor_fraction=np.asarray(card.sensor_fraction, float), reynolds=card.reynolds,
                   dx=card.dx, crop=tuple(card.crop), crop_shape=(card.crop_ny, card.crop_nx),
                   vorticity=np.asarray(res.true_fields, np.float32) if len(steps) else None,
                   field_steps=steps if len(steps) else None,
                   params={"motion": c.motion, "K": c.K, "Dy": c.Dy, "sigma": c.sigma, "y0": c.y0, "t0": c.t0,
                           "start": c.start, "source": "co-simulation"},
                   wake=card.wake)

    def case(self, **overrides):
        """A :class:`CosimCase` that records this source's parameters (the master's ``case``)."""
        from .master import CosimCase

        p = self.params
        kw = {"name": self.name, "t_final": self.n_steps * self.dt, "motion": p.get("motion", "ramp"),
              "start": p.get("start", "steady"), "sensor_seed": 1}
        kw.update({k: float(p[k]) for k in ("K", "Dy", "sigma", "y0", "t0") if p.get(k) is not None})
        kw.update(overrides)
        return CosimCase(**kw)


def check_source(src: ReplaySource, card, n_steps: int | None = None, field_every: int | None = None) -> None:
    """Raise :class:`ReplayMismatchError` listing every way ``src`` does not fit ``card`` (a
    :class:`latentgust_contract.card.CardSummary`, or anything with its ``dt``, ``reynolds``, ``dx``,
    ``crop``, ``crop_ny``, ``crop_nx``, ``sensor_fraction`` and ``wake``), a run of ``n_steps``
    steps, or snapshots every ``field_every`` steps."""
    bad = []
    h = float(card.dt)
    t = np.asarray(src.t, float)
    if len(t) < 2:
        bad.append(f"time: {len(t)} sample(s), at least 2 needed")
    else:
        d = np.diff(t)
        if not np.allclose(d, h, rtol=DT_RTOL, atol=0):
            bad.append(f"Δt: the recording's step is {d.min():.9g}…{d.max():.9g}, the model's forecast.dt is "
                       f"{h:.9g} (relative tolerance {DT_RTOL:g}; replay a recording stored at the model's Δt)")
        if abs(t[0]) > DT_RTOL * h:
            bad.append(f"time: the recording starts at t = {t[0]:.9g}, expected 0")

    def cmp(label, got, want, tol):
        got, want = np.atleast_1d(np.asarray(got, float)), np.atleast_1d(np.asarray(want, float))
        if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=tol):
            bad.append(f"{label}: recording {got.tolist()} vs card {want.tolist()}")

    cmp("sensor_fraction", src.sensor_fraction, card.sensor_fraction, 1e-9)
    cmp("reynolds", src.reynolds, card.reynolds, 1e-9)
    cmp("dx", src.dx, card.dx, 1e-12)
    cmp("crop", src.crop, card.crop, 1e-9)
    cmp("crop shape (ny, nx)", src.crop_shape, [card.crop_ny, card.crop_nx], 0)
    if src.wake != UNRECORDED and src.wake != card.wake:
        bad.append(f"wake: recording {src.wake} vs card {card.wake} (None: vorticity dropped at the edge)")
    if src.cp.shape != (len(t), N_SENSORS):
        bad.append(f"Cp: shape {src.cp.shape}, expected ({len(t)}, {N_SENSORS})")
    for q in LOADS:
        if src.loads[q].shape != t.shape or not np.isfinite(src.loads[q]).all():
            bad.append(f"{q}: expected {len(t)} finite values")
    if n_steps is not None and n_steps > src.n_steps:
        bad.append(f"length: the run needs {n_steps} steps (t_final = {n_steps * h:.6g}), the recording holds "
                   f"{src.n_steps}")
    if field_every is not None and src.field_steps is not None:
        want = np.arange(0, (src.n_steps if n_steps is None else n_steps) + 1, field_every)
        if not np.isin(want, src.field_steps).all():
            bad.append(f"vorticity: snapshots every {field_every} steps requested, the recording has them at "
                       f"steps {src.field_steps[:5].tolist()}…")
    if src.vorticity is not None and src.vorticity.shape[1:] != tuple(src.crop_shape):
        bad.append(f"vorticity: shape {src.vorticity.shape[1:]}, expected the crop's {tuple(src.crop_shape)}")
    if bad:
        raise ReplayMismatchError(bad, f"recording {src.name!r}")


def read_card_summary(model_dir: str | Path) -> CardSummary:
    """The card summary of a model folder's card.json (what the estimator FMU publishes), without
    loading the estimator package."""
    return CardSummary.from_card(json.loads((Path(model_dir) / "card.json").read_text()))


class ReplayPlant:
    """The solver FMU's interface (as the master uses it) over a :class:`ReplaySource`."""

    def __init__(self, source: ReplaySource):
        self.src = source
        self.k = 0
        self.h = None
        self._p: dict = {}

    def initialize(self, params: dict, start_time: float = 0.0) -> None:
        """Takes the solver parameters the master builds (``communication_step``, ``crop_file``,
        ``crop_every``, the grid); checks Δt and the grid of the parameters against the recording."""
        self._p = dict(params)
        h = float(params["communication_step"])
        view = SimpleNamespace(dt=h, reynolds=params["reynolds"], dx=params["dx"],
                               crop=[params[f"crop[{i}]"] for i in range(1, 5)], crop_ny=self.src.crop_shape[0],
                               crop_nx=self.src.crop_shape[1], sensor_fraction=self.src.sensor_fraction,
                               wake=wake_fields(str(params.get("wake", "drop"))))
        check_source(self.src, view, field_every=int(params.get("crop_every", 1)) if self._crop_file() else None)
        if abs(start_time) > 1e-12:
            raise ReplayMismatchError([f"start time {start_time}: a recording replays from t = 0"])
        self.h, self.k = h, 0
        self._write_crop()

    def _crop_file(self) -> str:
        return str(self._p.get("crop_file") or "")

    def _write_crop(self) -> None:
        path, src = self._crop_file(), self.src
        if not path or src.vorticity is None:
            return
        idx = np.flatnonzero(src.field_steps == self.k)
        if not len(idx):
            return
        from solver_fmu.files import atomic_path

        with atomic_path(path) as tmp:
            np.save(tmp, np.asarray(src.vorticity[idx[0]], np.float32))

    def real(self, names) -> np.ndarray:
        s, out = self.src, []
        for n in names:
            if n in s.loads:
                out.append(s.loads[n][self.k])
            elif n.startswith("Cp["):
                out.append(s.cp[self.k, int(n[3:-1]) - 1])
            elif n.startswith("sensor_fraction["):
                out.append(s.sensor_fraction[int(n[16:-1]) - 1])
            elif n.startswith("crop["):
                out.append(s.crop[int(n[5:-1]) - 1])
            elif n in ("reynolds", "dx"):
                out.append(getattr(s, n))
            elif n == "t":
                out.append(s.t[self.k])
            else:
                raise KeyError(f"replay plant: no variable {n!r}")
        return np.asarray(out, float)

    def string(self, name: str) -> str:
        if name != "wake_config":
            raise KeyError(f"replay plant: no string variable {name!r}")
        # a recording that does not say which rule made it takes the one the master asked for
        wake = wake_fields(str(self._p.get("wake", "drop"))) if self.src.wake == UNRECORDED else self.src.wake
        return json.dumps(wake, sort_keys=True)

    def integer(self, names) -> list[int]:
        table = {"crop_ny": self.src.crop_shape[0], "crop_nx": self.src.crop_shape[1]}
        try:
            return [int(table[n]) for n in names]
        except KeyError as err:
            raise KeyError(f"replay plant: no integer variable {err.args[0]!r}") from None

    def do_step(self, t: float, h: float) -> None:
        if self.h is None:
            raise CosimError("replay plant: do_step before initialize")
        if abs(h - self.h) > 1e-9 * self.h:
            raise CosimError(f"replay plant: step {h!r} differs from the communication step {self.h!r}")
        if abs(t - self.src.t[self.k]) > 1e-9 * max(1.0, abs(t)) + DT_RTOL * self.h:
            raise CosimError(f"replay plant: doStep at t = {t!r}, the recording is at t = {self.src.t[self.k]!r}")
        if self.k >= self.src.n_steps:
            raise ReplayMismatchError([f"length: step {self.k + 1} requested, the recording holds {self.src.n_steps}"])
        self.k += 1
        if self.k % int(self._p.get("crop_every", 1)) == 0:
            self._write_crop()

    def close(self) -> None:
        pass


def replay(source: ReplaySource, estimator_fmu: str | Path, model_path: str | Path, case=None, recorder=None,
           progress=None, **case_overrides):
    """Estimate a recorded case through the estimator FMU (the master's loop; returns its
    :class:`CosimResult`). ``case`` defaults to ``source.case(**case_overrides)``."""
    from .master import run

    case = case or source.case(**case_overrides)
    card = read_card_summary(model_path)
    check_source(source, card, int(round(case.t_final / card.dt)), case.field_every)
    return run(ReplayPlant(source), estimator_fmu, case, model_path=model_path, recorder=recorder, progress=progress)

