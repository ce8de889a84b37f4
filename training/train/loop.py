"""The epoch loop shared by the stages: deterministic batch order, Adam, early stopping on the
validation loss, wall-clock checkpoints, resume, tqdm bar and a JSON-lines log.

Batch order of epoch e of stage s is ``default_rng([seed, s, e]).permutation`` — a function of
the counters only, so a resumed run draws exactly what the uninterrupted one would have. A stage
with a ``plan`` (the autoencoder's window sampler) draws its batches from that same generator,
and a learning-rate ``lr_factor`` is a function of the global step (epoch · steps + step): the
checkpoint's counters fix both, so there is no sampler or scheduler state to store. A stage
with a ``generator`` (the autoencoder's noise regularisation) has it reseeded before every step
from (seed, stage, epoch, step), so its draws too are a function of the counters.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_checkpoint, save_checkpoint
from .errors import CheckpointMismatchError


@dataclass
class Stage:
    name: str
    index: int
    modules: dict[str, nn.Module]
    optimizer: torch.optim.Optimizer
    n_batches: int
    batch_loss: Callable[[list[int]], tuple[torch.Tensor, dict[str, float]]]
    val_loss: Callable[[], tuple[float, dict[str, float]]]
    epochs: int
    patience: int
    batch_size: int = 1  # items per batch (the permutation is chunked)
    #: the epoch's batches from its generator (None: the permutation of n_batches, chunked);
    #: must return the same number of batches every epoch (the schedule counts steps)
    plan: Callable[[np.random.Generator], list[list]] | None = None
    #: learning rate = base · lr_factor(global step, total steps); None: constant
    lr_factor: Callable[[int, int], float] | None = None
    #: reseeded before each optimizer step from the counters (:func:`step_seed`); None: no draws
    generator: torch.Generator | None = None

    def batches(self, epoch: int, seed: int) -> list[list]:
        rng = np.random.default_rng([seed, self.index, epoch])
        if self.plan is not None:
            return self.plan(rng)
        order = rng.permutation(self.n_batches)
        n_chunks = -(-self.n_batches // self.batch_size)
        return [order[i * self.batch_size:(i + 1) * self.batch_size].tolist() for i in range(n_chunks)]


def step_seed(seed: int, stage: int, epoch: int, step: int) -> int:
    """The seed of one optimizer step's draws: a function of the counters only."""
    return int(np.random.SeedSequence([seed, stage, epoch, step]).generate_state(1, np.uint64)[0] >> 1)


def _states(modules: dict[str, nn.Module]) -> dict:
    return {k: copy.deepcopy(m.state_dict()) for k, m in modules.items()}


def _load(modules: dict[str, nn.Module], states: dict) -> None:
    for k, m in modules.items():
        m.load_state_dict(states[k])


class Log:
    """Append-only JSON lines; truncated back to a checkpoint's length on resume."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def size(self) -> int:
        return self.path.stat().st_size if self.path.exists() else 0

    def truncate(self, n: int) -> None:
        if self.path.exists() and self.size() > n:
            with open(self.path, "r+b") as f:
                f.truncate(n)

    def write(self, **rec) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(rec, sort_keys=True) + "\n")
            f.flush()


def run_stage(stage: Stage, ckpt: Path, *, seed: int, digest: str, interval_s: float, log: Log,
              progress: bool = True) -> dict:
    """Train one stage to its end (or resume it); returns its summary. The best weights (by
    validation loss) are in the modules afterwards."""
    state = load_checkpoint(ckpt)
    t_used = 0.0
    if state is not None:
        if state["digest"] != digest:
            raise CheckpointMismatchError(
                f"{ckpt}: written for configuration/dataset {state['digest']}, this run is "
                f"{digest}; use another --out or --fresh")
        _load(stage.modules, state["modules"])
        if state["done"]:
            return json.loads(state["summary"])
        stage.optimizer.load_state_dict(state["optimizer"])
        epoch, step = int(state["epoch"]), int(state["step"])
        best, best_states = float(state["best_val"]), state["best_modules"]
        bad, sums, history = int(state["bad"]), json.loads(state["sums"]), json.loads(state["history"])
        t_used = float(state["time_s"])
        log.truncate(int(state["log_bytes"]))
        log.write(stage=stage.name, event="resume", epoch=epoch, step=step)
    else:
        epoch, step, best, best_states, bad, sums, history = 0, 0, math.inf, None, 0, {}, []
        log.write(stage=stage.name, event="start", digest=digest)
    t0 = time.monotonic()
    last = t0

    def snapshot(done: bool, summary: dict | None = None) -> None:
        save_checkpoint(ckpt, {
            "digest": digest, "stage": stage.name, "done": done, "epoch": epoch, "step": step,
            "modules": _states(stage.modules), "optimizer": stage.optimizer.state_dict(),
            "best_val": best, "best_modules": best_states if best_states is not None else {},
            "bad": bad, "sums": json.dumps(sums), "history": json.dumps(history),
            "time_s": t_used + time.monotonic() - t0, "log_bytes": log.size(),
            "summary": json.dumps(summary or {}),
        })

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=stage.epochs, initial=epoch, desc=stage.name, unit="epoch")
    n_chunks = len(stage.batches(0, seed))
    base_lr = [g.get("initial_lr", g["lr"]) for g in stage.optimizer.param_groups]
    for g, lr in zip(stage.optimizer.param_groups, base_lr, strict=True):
        g["initial_lr"] = lr
    stopped = False
    try:
        while epoch < stage.epochs and not stopped:
            chunks = stage.batches(epoch, seed)
            if len(chunks) != n_chunks:
                raise ValueError(f"stage {stage.name}: epoch {epoch} has {len(chunks)} batches, "
                                 f"epoch 0 had {n_chunks}")
            for m in stage.modules.values():
                m.train()
            while step < n_chunks:
                if stage.lr_factor is not None:
                    f = stage.lr_factor(epoch * n_chunks + step, stage.epochs * n_chunks)
                    for g, lr in zip(stage.optimizer.param_groups, base_lr, strict=True):
                        g["lr"] = lr * f
                if stage.generator is not None:
                    stage.generator.manual_seed(step_seed(seed, stage.index, epoch, step))
                stage.optimizer.zero_grad(set_to_none=True)
                loss, terms = stage.batch_loss(chunks[step])
                loss.backward()
                stage.optimizer.step()
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                sums["loss"] = sums.get("loss", 0.0) + float(loss.detach())
                step += 1
                if time.monotonic() - last >= interval_s and step < n_chunks:
                    snapshot(False)
                    last = time.monotonic()
            for m in stage.modules.values():
                m.eval()
            with torch.no_grad():
                val, val_terms = stage.val_loss()
            train = {k: v / n_chunks for k, v in sums.items()}
            rec = {"stage": stage.name, "epoch": epoch + 1, "train": train, "val": val,
                   "val_terms": val_terms, "time_s": round(t_used + time.monotonic() - t0, 3),
                   "lr": float(stage.optimizer.param_groups[0]["lr"])}
            history.append({"epoch": epoch + 1, "train": train["loss"], "val": val})
            if val < best:
                best, best_states, bad = val, _states(stage.modules), 0
            else:
                bad += 1
            rec["best_val"] = best
            log.write(**rec)
            epoch, step, sums = epoch + 1, 0, {}
            if bad >= stage.patience:
                stopped = True
                log.write(stage=stage.name, event="early_stop", epoch=epoch, best_val=best)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{train['loss']:.4g}", val=f"{val:.4g}", best=f"{best:.4g}")
            if time.monotonic() - last >= interval_s:
                snapshot(False)
                last = time.monotonic()
    finally:
        if bar is not None:
            bar.close()
    if best_states:
        _load(stage.modules, best_states)
    summary = {"epochs": epoch, "best_val": best, "early_stopped": stopped,
               "time_s": t_used + time.monotonic() - t0, "history": history,
               "threads": torch.get_num_threads(), "pid": os.getpid()}
    snapshot(True, summary)
    log.write(stage=stage.name, event="done", epochs=epoch, best_val=best,
              time_s=summary["time_s"])
    return summary
