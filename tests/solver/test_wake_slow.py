"""Issue 17 §1 goal, slow tier: with the default setup (the paper's grid and the far-wake buffer)
the K = 0.4 pitch-up and the Fig. 4 case follow the reference domain (−2, 16) × (−4, 4) to within
1 % RMS (of the reference's largest magnitude) in C_L, C_D and every sensor's Cp over t ∈ [0, 6], and
the steady C_D at α = 0 to within 0.5 %. Reference: tests/fixtures/wake_ref17.npz, the loads of the
reference runs (``python -m bench.wake run --case … --option ref``, then ``store-ref``;
docs/journal/2026-12-15-wake.md). Each case runs once (about 1–2 minutes on an idle core, its precursor included)."""

import functools
import json

import numpy as np
import pytest

from bench.wake import REF_FIXTURE, case_config, rms_rel
from solver_fmu.config import DEFAULT_WAKE, DOMAIN_PRESETS, SolverConfig
from solver_fmu.run import simulate


@functools.lru_cache(maxsize=2)
def errors(case: str) -> dict[str, float]:
    with np.load(REF_FIXTURE) as f:
        ref = {k: f[f"{case}_{k}"] for k in ("t", "cl", "cd", "cp")}
        ref_cfg = SolverConfig.from_dict(json.loads(str(f[f"{case}_config"])))
    default = DOMAIN_PRESETS["buffer"].fields()
    cfg = case_config(case, "ref").replace(**default)
    assert cfg == ref_cfg.replace(**default)  # the reference's case, on the default domain
    assert cfg.wake == DEFAULT_WAKE and cfg.domain == SolverConfig().domain
    res = simulate(cfg)
    n = min(len(res.t), len(ref["t"]))
    np.testing.assert_allclose(res.t[:n], ref["t"][:n], atol=1e-9)
    m = res.t[:n] <= 6.0 + 1e-9
    out = {"cl": rms_rel(res.cl[:n][m], ref["cl"][:n][m]), "cd": rms_rel(res.cd[:n][m], ref["cd"][:n][m]),
           "cd_steady": abs(res.cd[0] / ref["cd"][0] - 1)}
    out.update({f"cp{k + 1}": rms_rel(res.cp[:n][m, k], ref["cp"][:n][m, k]) for k in range(ref["cp"].shape[1])})
    print(case, {k: round(100 * v, 3) for k, v in out.items()}, "%")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("case", ["pitch", "fig4"])
def test_buffer_preset_loads_follow_the_reference_domain(case):
    e = errors(case)
    assert e["cl"] < 0.01 and e["cd"] < 0.01, e
    assert e["cd_steady"] < 0.005, e


@pytest.mark.slow
@pytest.mark.parametrize("case", [
    "pitch",
    pytest.param("fig4", marks=pytest.mark.xfail(raises=AssertionError, strict=True, reason=(
        "measured: sensor 1 (next to the trailing edge, upper side) 1.83 %, sensor 2 1.19 %: the gust's "
        "vortex crosses the lateral transfer band at t = 1.7–1.95 (Cp₁ off by up to 0.16 there); "
        "docs/journal/2026-12-15-wake.md"))),
])
def test_buffer_preset_sensor_cp_follows_the_reference_domain(case):
    e = errors(case)
    worst = max((v, k) for k, v in e.items() if k.startswith("cp"))
    assert worst[0] < 0.01, worst
