"""Fig. 5 errors with the sensor FMU against the Python sensor model, over sensor seeds.

One live co-simulation (Python sensors, seed 1) gives the truth — the plant does not depend on the
readings — and every variant replays it through the master (the replay plant equals the live loop to
round-off, tests/orchestration/test_replay.py), so each variant costs only the estimator.

    PYTHONPATH=. OMP_NUM_THREADS=1 nice -n 5 python -m bench.sensor_fig5 --fmus build [--seeds 1 2 3 4]

``--fmus``: a folder with the three FMUs, the estimator bundling the model (``make fmus``).
Prints one JSON line per run and the mean ± sd per metric and sensor implementation.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

METRICS = ("rmse_C_L_rel_range", "rmse_alpha_deg", "epsilon", "coverage_C_L", "coverage_alpha")


def main(argv: list[str] | None = None) -> int:
    from orchestration.master import CosimCase, errors, run
    from orchestration.replay import ReplayPlant, ReplaySource

    ap = argparse.ArgumentParser(prog="python -m bench.sensor_fig5", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmus", type=Path, default=Path("build"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    args = ap.parse_args(argv)
    solver, est, sensor = (args.fmus / f"LatentGust{n}.fmu" for n in ("Solver", "Estimator", "Sensor"))
    live = run(solver, est, CosimCase(field_every=1), sensor_fmu="python")
    src = ReplaySource.from_cosim(live)
    rows: dict[str, list[dict]] = {"python": [], "fmu": []}
    for s in args.seeds:
        for which in rows:
            t = time.perf_counter()
            res = run(ReplayPlant(src), est, CosimCase(sensor_seed=s), sensor_fmu="python" if which == "python"
                      else sensor)
            e = errors(res)
            rows[which].append(e)
            print(json.dumps({"sensors": which, "seed": s, "wall_s": round(time.perf_counter() - t, 1),
                              **{k: round(e[k], 5) for k in METRICS}}), flush=True)
    for k in METRICS:
        p, f = (np.array([e[k] for e in rows[w]]) for w in ("python", "fmu"))
        print(f"{k}: python {p.mean():.5f} ± {p.std(ddof=1):.5f}, fmu {f.mean():.5f} ± {f.std(ddof=1):.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
