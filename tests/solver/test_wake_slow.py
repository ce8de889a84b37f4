"""Issue 17 §1 goal, slow tier: with the default setup (the paper's grid and the far-wake buffer)
the K = 0.4 pitch-up and the Fig. 4 case follow the reference domain (−2, 16) × (−4, 4) to within
1 % RMS (of the reference's largest magnitude) in C_L, C_D and every sensor's Cp over t ∈ [0, 6], and
the steady C_D at α = 0 to within 0.5 %. Reference: tests/fixtures/wake_ref17.npz, the loads of the
reference runs (``python -m bench.wake run --case … --option ref``, then ``store-ref``;
docs/wake.md). About 1–2 minutes a case on an idle core (the precursor included)."""

import json

import numpy as np
import pytest

from bench.wake import REF_FIXTURE, case_config, rms_rel
from solver_fmu.config import DOMAIN_PRESETS, SolverConfig
from solver_fmu.run import simulate


@pytest.mark.slow
@pytest.mark.parametrize("case", ["pitch", "fig4"])
def test_default_setup_follows_the_reference_domain(case):
    with np.load(REF_FIXTURE) as f:
        ref = {k: f[f"{case}_{k}"] for k in ("t", "cl", "cd", "cp")}
        ref_cfg = SolverConfig.from_dict(json.loads(str(f[f"{case}_config"])))
    cfg = case_config(case, "ref").replace(**DOMAIN_PRESETS["default"].fields())
    assert cfg == ref_cfg.replace(**DOMAIN_PRESETS["default"].fields())  # the same case, the default domain
    assert cfg.wake == SolverConfig().wake and cfg.domain == SolverConfig().domain
    res = simulate(cfg)
    n = min(len(res.t), len(ref["t"]))
    np.testing.assert_allclose(res.t[:n], ref["t"][:n], atol=1e-9)
    m = res.t[:n] <= 6.0 + 1e-9
    errors = {"cl": rms_rel(res.cl[:n][m], ref["cl"][:n][m]), "cd": rms_rel(res.cd[:n][m], ref["cd"][:n][m])}
    errors.update({f"cp{k + 1}": rms_rel(res.cp[:n][m, k], ref["cp"][:n][m, k]) for k in range(ref["cp"].shape[1])})
    assert max(errors.values()) < 0.01, errors
    assert abs(res.cd[0] / ref["cd"][0] - 1) < 0.005, (res.cd[0], ref["cd"][0])
