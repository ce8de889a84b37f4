"""The output set of ``latentgust cosim``/``replay`` (``STEM.mcap``, ``STEM.png``, ``STEM.nc``):
its names from ``--out``, and the check before any work that it replaces neither an input of the
run nor a file that is not an earlier output of the same command (issue 31 §1, §3).

Names: only a known suffix (``.mcap``, ``.nc``, ``.png``) is stripped, so ``--out run_K0.5`` writes
``run_K0.5.mcap`` …; a trailing slash or an existing folder means ``DIR/<default name>.*``.
An existing ``.nc``/``.mcap`` is an earlier output when it is a co-simulation summary (the
``title`` attribute :func:`orchestration.figures.to_dataset` writes) / an MCAP with the
``latentgust`` metadata record; an existing ``.png`` when a sibling of its set is one.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import CosimError

TMP_MARK = ".tmp-"  # as solver_fmu.files.TMP_MARK: a sweeper may remove what holds it
SUFFIXES = (".mcap", ".png", ".nc")
SUMMARY_TITLE = "LatentGust co-simulation summary"


class OutputError(CosimError):
    """An output path would replace an input of the run or a file this command did not write."""


def output_stem(out: str | Path, default_name: str) -> Path:
    """The stem of the output set ``--out`` names (see the module docstring)."""
    text = str(out)
    p = Path(out)
    if text.endswith(("/", os.sep)) or p.is_dir():
        return p / default_name
    return p.with_suffix("") if p.suffix in SUFFIXES else p


def output_paths(stem: Path) -> dict[str, Path]:
    """``{"mcap": STEM.mcap, "png": STEM.png, "nc": STEM.nc}`` (the suffix appended, never substituted)."""
    return {s[1:]: stem.with_name(stem.name + s) for s in SUFFIXES}


def _is_summary(path: Path) -> bool:
    try:
        import h5py

        with h5py.File(path, "r") as f:
            title = f.attrs.get("title")
    except (OSError, ValueError):
        return False
    return (title.decode() if isinstance(title, bytes) else title) == SUMMARY_TITLE


def _is_recording(path: Path) -> bool:
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            return any(m.name == "latentgust" for m in make_reader(f).iter_metadata())
    except Exception:  # noqa: BLE001 — any unreadable file is not an earlier recording
        return False


def check_outputs(paths: dict[str, Path], inputs: list[str | Path]) -> None:
    """Raise :class:`OutputError` if an output is an input of the run, or exists and is not an
    earlier output of this command; the folder must be writable (created if absent)."""
    existing = {k: p for k, p in paths.items() if p.exists()}
    for p in existing.values():
        for i in inputs:
            if Path(i).exists() and os.path.samefile(p, i):
                raise OutputError(f"output {p} is the input {i} of this run: choose another --out")
    ours = {k for k, p in existing.items() if (k == "nc" and _is_summary(p)) or (k == "mcap" and _is_recording(p))}
    for k, p in existing.items():
        if k not in ours and not (k == "png" and ours):
            raise OutputError(f"output {p} exists and is not an earlier output of this command: choose another "
                              "--out or remove it")
    folder = next(iter(paths.values())).parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"output folder {folder}: cannot be created ({err.strerror})") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {folder} is not writable")


def check_folder(folder: str | Path, what: str = "output folder") -> Path:
    """Raise :class:`OutputError` unless ``folder`` is a writable folder or could be created as one
    (its nearest existing ancestor is a writable folder); creates nothing."""
    folder = Path(folder)
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{what} {folder}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {folder}: {probe} is not writable")
    return folder


class Interrupted:
    """Inside ``with Interrupted() as stop:`` SIGINT (Ctrl-C) and SIGTERM raise KeyboardInterrupt, so
    every ``finally`` runs (no staging or work folder is left); ``stop.signum`` records the signal
    even when an FMU turned the KeyboardInterrupt into an fmi2Error; ``stop.code`` is 128 + it."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum, self._previous = None, {}

    def _handler(self, signum, frame):
        self.signum = signum
        raise KeyboardInterrupt

    def __enter__(self) -> Interrupted:
        for s in self.SIGNALS:
            self._previous[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)

    @property
    def code(self) -> int:
        return 128 + int(self.signum or signal.SIGINT)

    @property
    def message(self) -> str:
        return "terminated" if self.signum == signal.SIGTERM else "interrupted"


def range_text(e: dict) -> str:
    """The C_L RMSE as a percentage of the truth's range, or why there is none (a run too short)."""
    rel = e["rmse_C_L_rel_range"]
    if math.isfinite(rel):
        return f"{100 * rel:.1f} % of its range"
    return f"the truth C_L varies by only {e['C_L_range']:.2g} in this run: no range to compare with"


WORK_PREFIX = "cosim-"  # a run's work folder in the temp folder: cosim-<pid>-<random>/, holding PID_FILE
PID_FILE = "pid"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def sweep_work_folders(root: str | Path | None = None) -> list[Path]:
    """Remove the ``cosim-*`` work folders under ``root`` (default: the temp folder) whose recorded
    PID is no longer alive (a run killed by SIGKILL, or a power cut); a folder whose PID is alive, or
    that records none (not ours), is left alone. Returns the folders removed."""
    import tempfile

    root = Path(root or tempfile.gettempdir())
    removed = []
    for d in root.glob(f"{WORK_PREFIX}*"):
        try:
            pid = int((d / PID_FILE).read_text().strip())
        except (OSError, ValueError):
            continue
        if pid != os.getpid() and not _alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def new_work_folder(root: str | Path | None = None) -> Path:
    """A fresh ``cosim-<pid>-*`` work folder under ``root`` (default: the temp folder) that records
    this process's PID (after sweeping the dead runs' folders); the caller removes it."""
    import tempfile

    sweep_work_folders(root)
    work = Path(tempfile.mkdtemp(prefix=f"{WORK_PREFIX}{os.getpid()}-", dir=root))
    (work / PID_FILE).write_text(str(os.getpid()))
    return work


@contextmanager
def staged(paths: dict[str, Path]) -> Iterator[dict[str, Path]]:
    """Write the set into a hidden staging folder beside it (the names of ``paths`` inside it) and
    move every staged file into place when the block ends without an error; on an error the staging
    folder goes and the previous set stays as it was."""
    final = next(iter(paths.values()))
    stage = final.parent / f".{final.stem}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    stage.mkdir(parents=True)
    try:
        yield {k: stage / p.name for k, p in paths.items()}
        for p in paths.values():
            if (stage / p.name).exists():
                os.replace(stage / p.name, p)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
