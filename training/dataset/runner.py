"""Run a plan: parallel over jobs, resumable, fault-tolerant.

Backends (chosen by :func:`run_plan`):

* ``workers == 1`` and no scheduler: in this process, one job after the other;
* ``workers > 1`` (default: the CPU count): a local ``ProcessPoolExecutor`` (spawned workers);
* ``scheduler = "tcp://host:8786"``: an existing Dask distributed cluster. Workers write their
  stores straight into ``out``, so ``out`` must be on a file system all workers share (its
  absolute path is sent to them). Start one with ``dask scheduler`` / ``dask worker ADDRESS``
  (``--nthreads 1`` per process is best: the solver is single-threaded).

Only this process (the coordinator) writes ``index.json``; it holds an exclusive lock on
``out/.lock`` for the whole run. A job's store is renamed into place by the worker when complete;
the coordinator records it in the index when it hears back. On a rerun, stores already in place
whose recorded config digest matches the plan count as done, whatever the index says, so a kill
between the rename and the index update loses nothing. A job that raises is recorded as failed
with its error type, message and traceback; the others go on; failed jobs are retried on the next
run (``retry_failed``).
"""

from __future__ import annotations

import concurrent.futures as cf
import fcntl
import importlib.util
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from .errors import DatasetLockedError, DatasetMismatchError, MissingExtraError, PresetError, check_format
from .plan import Job, Plan
from .store import (
    FORMAT,
    FORMAT_VERSION,
    INDEX,
    append_log,
    read_index,
    remove_path,
    remove_stale_temporaries,
    store_digest,
    write_case,
    write_json_atomic,
)

#: A per-case runner: SolverConfig -> SimulationResult (or an object with the same fields).
Runner = Callable[[Any], Any]

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_runner(config):
    """The real flow solver (imported lazily so the factory imports without it)."""
    from solver_fmu.run import simulate

    return simulate(config, progress=False)


@dataclass
class Outcome:
    job_id: str
    status: str  # "done" | "failed"
    elapsed_s: float
    nbytes: int = 0
    n_snapshots: int = 0
    solver_version: str = ""
    dt_solver: float | None = None
    dt_store: float | None = None
    error: dict | None = None


def execute_job(job: Job, root: str, runner: Runner | None = None) -> Outcome:
    """Run one job and write its store (in a worker). Never raises an ``Exception``: a failure
    comes back as an ``Outcome`` with ``status == "failed"``."""
    runner = runner or default_runner
    t0 = time.perf_counter()
    try:
        result = runner(job.config)
        k, nbytes = write_case(result, job, Path(root) / job.store, job.config.max_snapshots)
        return Outcome(job.job_id, "done", time.perf_counter() - t0, nbytes=nbytes,
                       n_snapshots=k, solver_version=str(result.version),
                       dt_solver=float(result.dt_solver), dt_store=float(result.dt_store))
    except Exception as err:  # noqa: BLE001 - the job boundary: record and go on
        return Outcome(job.job_id, "failed", time.perf_counter() - t0,
                       error=_error_record(err, traceback.format_exc()))


def _error_record(err: BaseException, tb: str) -> dict:
    return {"type": type(err).__name__, "message": str(err), "traceback": tb[-4000:]}


@dataclass
class GenerationReport:
    root: Path
    plan: str
    n_jobs: int
    skipped: list[str] = field(default_factory=list)  # finished before this run
    done: list[str] = field(default_factory=list)  # finished by this run
    failed: dict[str, dict] = field(default_factory=dict)
    pending: list[str] = field(default_factory=list)  # not attempted (limit)
    elapsed_s: float = 0.0
    job_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.pending

    def summary(self) -> str:
        lines = [f"dataset {self.plan!r} at {self.root}: {len(self.skipped) + len(self.done)}/"
                 f"{self.n_jobs} runs finished ({len(self.done)} now, {len(self.skipped)} "
                 f"before), {len(self.failed)} failed, {len(self.pending)} not attempted, "
                 f"{self.elapsed_s:.1f} s"]
        for jid, err in self.failed.items():
            lines.append(f"  FAILED {jid}: {err['type']}: {err['message']}")
        if self.failed or self.pending:
            lines.append("  rerun the same command to retry / resume")
        return "\n".join(lines)


# -- index reconciliation -----------------------------------------------------------------------
def _job_entry(job: Job) -> dict:
    return {"role": job.role, "store": job.store, "params": job.params,
            "description": job.description, "config_digest": job.digest,
            "config": job.config.to_dict(), "status": "pending", "error": None}


def _new_index(plan: Plan) -> dict:
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "name": plan.name,
            "plan_digest": plan.digest, "meta": plan.meta, "split": plan.split,
            "jobs": {j.job_id: _job_entry(j) for j in plan.jobs}}


def _first_difference(a: object, b: object, path: str = "") -> tuple[str, object, object]:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
    return path or "plan", a, b


def reconcile(root: Path, plan: Plan) -> dict:
    """Load (or create) the index and make it agree with what is on disk."""
    index = read_index(root)
    if index is None:
        index = _new_index(plan)
    else:
        check_format(root / INDEX, index.get("format"), index.get("format_version"), FORMAT, FORMAT_VERSION)
        if index.get("plan_digest") != plan.digest:
            new = _new_index(plan)
            fld, old, req = _first_difference(
                {"meta": index.get("meta"), "split": index.get("split"),
                 "jobs": sorted(index.get("jobs", {}))},
                {"meta": new["meta"], "split": new["split"], "jobs": sorted(new["jobs"])})
            raise DatasetMismatchError(root, fld, old, req)
    for job in plan.jobs:
        entry = index["jobs"][job.job_id]
        final = root / job.store
        digest = store_digest(final) if final.exists() else None
        if digest == job.digest:
            if entry["status"] != "done":
                entry.update(status="done", error=None)
        else:
            if final.exists():  # unreadable or from another configuration: redo it
                remove_path(final)
            if entry["status"] == "done":
                entry["status"] = "pending"
    return index


@contextmanager
def dataset_lock(root: Path) -> Iterator[None]:
    path = root / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            raise DatasetLockedError(root, holder) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {os.uname().nodename}".encode(), 0)
        yield
    finally:
        os.close(fd)


# -- backends ---------------------------------------------------------------------------------
def _iter_serial(jobs, root, runner):
    for job in jobs:
        yield execute_job(job, root, runner)


def _iter_local(jobs, root, runner, workers):
    for name in THREAD_ENV:  # the solver is single-threaded per case; one case per core
        os.environ.setdefault(name, "1")
    remaining = {j.job_id: j for j in jobs}
    for attempt in (1, 2):
        if not remaining:
            return
        broken = False
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=min(workers, len(remaining)),
                                    mp_context=ctx) as pool:
            futures = {pool.submit(execute_job, j, root, runner): j for j in remaining.values()}
            try:
                for fut in cf.as_completed(futures):
                    job = futures[fut]
                    try:
                        outcome = fut.result()
                    except cf.process.BrokenProcessPool as err:
                        broken = True
                        if attempt == 2:
                            outcome = Outcome(job.job_id, "failed", 0.0, error=_error_record(
                                err, "a worker process died (killed, or out of memory) while "
                                     "this job was queued or running"))
                        else:
                            continue
                    remaining.pop(job.job_id, None)
                    yield outcome
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        if not broken:
            return


def _iter_dask(jobs, root, runner, scheduler):
    from distributed import Client, as_completed

    with Client(scheduler) as client:
        futures = {client.submit(execute_job, j, root, runner, pure=False,
                                 key=f"latentgust-{j.job_id}-{os.getpid()}-{time.time_ns()}"): j
                   for j in jobs}
        try:
            for fut in as_completed(list(futures)):
                job = futures[fut]
                try:
                    yield fut.result()
                except Exception as err:  # noqa: BLE001 - e.g. KilledWorker
                    yield Outcome(job.job_id, "failed", 0.0,
                                  error=_error_record(err, traceback.format_exc()))
        finally:
            client.cancel(list(futures))


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return os.cpu_count() or 1


def check_run_arguments(out: str | os.PathLike, workers: int | None) -> None:
    """Before any work (no folder made): ``workers`` is None (the CPU count) or an integer ≥ 1, and
    ``out`` is a writable folder or can be created as one."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise PresetError("--workers", workers, "an integer ≥ 1 (1 = in this process; leave it out for "
                          f"the CPU count, {default_workers()})")
    probe = Path(out)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise PresetError("--out", str(out), f"a writable folder ({probe} is "
                          + ("a file)" if not probe.is_dir() else "not writable)"))


def run_plan(plan: Plan, out: str | os.PathLike, *, workers: int | None = None,
             scheduler: str | None = None, runner: Runner | None = None, progress: bool = True,
             retry_failed: bool = True, limit: int | None = None,
             prepare: Callable[[list[Job]], None] | None = None) -> GenerationReport:
    """Generate (or resume) every job of ``plan`` into ``out``. See the module docstring.

    ``limit`` runs at most that many of the unfinished jobs (partial runs, benchmarks).
    ``prepare(jobs)`` runs once in the coordinator before the fan-out (e.g. to compute the
    solver's cached steady precursor once rather than in every worker)."""
    t_start = time.perf_counter()
    check_run_arguments(out, workers)
    if scheduler is not None and importlib.util.find_spec("distributed") is None:
        raise MissingExtraError(f"--scheduler {scheduler}", "distributed", "distributed")
    root = Path(out).resolve()
    root.mkdir(parents=True, exist_ok=True)
    report = GenerationReport(root, plan.name, len(plan.jobs))
    with dataset_lock(root):
        index = reconcile(root, plan)
        remove_stale_temporaries(root)
        todo = []
        for job in plan.jobs:
            status = index["jobs"][job.job_id]["status"]
            if status == "done":
                report.skipped.append(job.job_id)
            elif status == "failed" and not retry_failed:
                report.failed[job.job_id] = index["jobs"][job.job_id]["error"]
            else:
                todo.append(job)
        if limit is not None:
            report.pending = [j.job_id for j in todo[limit:]]
            todo = todo[:limit]
        write_json_atomic(root / INDEX, index)
        n_workers = workers or default_workers()
        backend = ("dask" if scheduler else "serial" if n_workers == 1 or len(todo) <= 1
                   else "local")
        append_log(root, "start", plan=plan.name, todo=len(todo), skipped=len(report.skipped),
                   backend=backend, workers=n_workers, scheduler=scheduler)
        if todo and prepare is not None:
            prepare(todo)
        root_s = str(root)
        if backend == "dask":
            outcomes = _iter_dask(todo, root_s, runner, scheduler)
        elif backend == "local":
            outcomes = _iter_local(todo, root_s, runner, n_workers)
        else:
            outcomes = _iter_serial(todo, root_s, runner)
        bar = tqdm(total=len(todo), desc=f"dataset {plan.name}", unit="run", disable=not progress,
                   dynamic_ncols=True)
        try:
            for outcome in outcomes:
                entry = index["jobs"][outcome.job_id]
                entry.update(status=outcome.status, error=outcome.error)
                if outcome.status == "done":
                    entry.update(nbytes=outcome.nbytes, n_snapshots=outcome.n_snapshots,
                                 solver_version=outcome.solver_version,
                                 dt_solver=outcome.dt_solver, dt_store=outcome.dt_store)
                    report.done.append(outcome.job_id)
                    report.failed.pop(outcome.job_id, None)
                else:
                    report.failed[outcome.job_id] = outcome.error
                report.job_seconds[outcome.job_id] = outcome.elapsed_s
                write_json_atomic(root / INDEX, index)
                append_log(root, outcome.status, job=outcome.job_id,
                           elapsed_s=round(outcome.elapsed_s, 3),
                           error=(outcome.error or {}).get("message"))
                bar.update(1)
                bar.set_postfix(failed=len(report.failed), refresh=False)
        except KeyboardInterrupt:
            append_log(root, "interrupted", done=len(report.done))
            raise
        finally:
            bar.close()
        report.elapsed_s = time.perf_counter() - t_start
        append_log(root, "end", done=len(report.done), failed=len(report.failed),
                   elapsed_s=round(report.elapsed_s, 3))
    return report
