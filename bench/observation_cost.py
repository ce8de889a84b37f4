"""Cost of the large observation operators (issue 18): the decoded vorticity of all M = 200
members that the slice and PIV operators need at every cycle.

    python -m bench.observation_cost [--archs cpu fixed-alpha paper] [--threads 1 2] [--out FILE]

For each decoder architecture (the shipped cpu model's own weights when it is present, else and
for the other configurations Xavier-initialised networks of the configuration's architecture:
the cost does not depend on the weights) it times, side by side in one process:

* ``full_fp32``: the whole field for every member, float32, batches of 16 — what
  ``observations.masked_vorticity`` does (the baseline; the PIV operator needs this);
* ``full_fp32_b200``: the same in one batch of 200;
* ``full_bf16``: the same under CPU bfloat16 autocast (AMX where the CPU has it);
* ``slices_1`` / ``slices_3``: the slice operators through ``ColumnDecoder`` (decoding only the
  receptive field of the slice columns at x = −0.3; −0.3, 0.5, 1.1), and the ratio to the baseline.

Goals (issue 18): slices ≤ 0.2 s per cycle (M = 200, the shipped cpu model); PIV ≤ 2 s per cycle
(the fixed-α model). Minimum of ``repeats`` timings after one warm-up; the machine is shared, so
read the ratios, and the load average printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {"cpu": ROOT / SHIPPED_MODEL}
SLICES = {1: (-0.3,), 3: (-0.3, 0.5, 1.1)}
M = 200


def _decoder(name: str):
    """(decoder, latent dim, crop x, source) for a configuration name."""
    from estimator_fmu.networks import build_vorticity_decoder
    from training.train.config import CONFIGS

    path = SHIPPED.get(name)
    if path is not None and (path / "card.json").is_file():
        from estimator_fmu.artifact import load_model

        m = load_model(path)
        return m.decoder, m.n, np.asarray(m.crop_x), f"shipped model {path.name}"
    arch = CONFIGS[name].with_grid((120, 240), 11).architecture
    x = -1.5 + 0.02 * np.arange(240)  # the paper crop's nodes (−1.5 … 3.28)
    return build_vorticity_decoder(arch).eval(), int(arch["latent_dim"]), x, "Xavier-initialised (cost only)"


def _best(fn, repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


@torch.no_grad()
def measure(name: str, threads: int, repeats: int) -> dict:
    from estimator_fmu.columns import ColumnDecoder
    from estimator_fmu.observations import slice_mask

    torch.set_num_threads(threads)
    dec, n, x, source = _decoder(name)
    field = tuple(int(v) for v in dec(torch.zeros(1, n)).shape[-2:])
    xi = torch.as_tensor(np.random.default_rng(0).normal(size=(M, n)), dtype=torch.float32)
    y = np.linspace(-1.2, 1.2, field[0])

    def full(batch):
        return lambda: torch.cat([dec(xi[a:a + batch]) for a in range(0, M, batch)])

    def bf16():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return torch.cat([dec(xi[a:a + 50]) for a in range(0, M, 50)])

    out = {"source": source, "threads": threads, "M": M, "field": list(field)}
    reps = 1 if name == "paper" else repeats
    out["full_fp32_s"] = _best(full(16), reps)
    out["full_fp32_b200_s"] = _best(full(M), reps)
    out["full_bf16_s"] = _best(bf16, reps)
    for k, xs in SLICES.items():
        cols = [int(np.flatnonzero(slice_mask(x, y, [v]).any(axis=0))[0]) for v in xs]
        cd = ColumnDecoder(dec, cols, field)
        out[f"slices_{k}_s"] = _best(lambda cd=cd: cd(xi), repeats)
        out[f"slices_{k}_speedup"] = round(out["full_fp32_s"] / out[f"slices_{k}_s"], 1)
        out[f"slices_{k}_columns_at_widest_stage"] = cd.width()
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}


def run(archs=("cpu", "fixed-alpha", "paper"), threads=(1, 2), repeats: int = 3) -> dict:
    res = {"load_average": list(os.getloadavg()), "goals": {"slices_s": 0.2, "piv_s": 2.0}}
    for name in archs:
        for t in threads:
            res[f"{name}_threads{t}"] = measure(name, t, repeats)
            print(f"[observation_cost] {name}, {t} thread(s): {res[f'{name}_threads{t}']}", flush=True)
    res["load_average_end"] = list(os.getloadavg())
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.observation_cost", description=__doc__.split("\n")[0])
    ap.add_argument("--archs", nargs="+", default=["cpu", "fixed-alpha", "paper"])
    ap.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    res = run(tuple(a.archs), tuple(a.threads), a.repeats)
    text = json.dumps(res, indent=2)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
