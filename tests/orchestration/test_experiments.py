"""`latentgust experiments` on the fixture model with short cases: one experiment end to end
(figures, numbers.json, summary.md), a rerun computes nothing, an interrupted run resumes at its
piece, the metrics table equals a hand computation, prerequisites are named."""

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from orchestration.experiments import metrics, noise, pressure
from orchestration.experiments.common import Output, Settings

_CARD = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json"
H = json.loads(_CARD.read_text())["forecast"]["dt"]
STEPS = 8  # before the Fig. 5 gust (t₀ = 0.5), so 4 solver substeps per cycle are stable


@pytest.fixture
def short(monkeypatch):
    """The analysis instants moved inside the short run."""
    monkeypatch.setattr(noise, "T_SCF", 4 * H)
    monkeypatch.setattr(pressure, "MODE_INSTANTS", (3 * H, 6 * H))
    monkeypatch.setattr(pressure, "FIELD_INSTANTS", (2 * H, 6 * H))


def _args(out, fmus, model_path):
    return ["--out", str(out), "--model", str(model_path), "--fmus", str(Path(fmus["estimator"]).parent),
            "--t-final", str(STEPS * H), "--ensemble", "20", "--field-every", "2", "--start", "rest", "--substeps", "4"]


@pytest.fixture(scope="module")
def first_run(tmp_path_factory, fmus, model_path):
    """`experiments noise` once (it runs the pressure experiment's live pieces too)."""
    from orchestration.cli import main

    mp = pytest.MonkeyPatch()
    mp.setattr(noise, "T_SCF", 4 * H)
    mp.setattr(pressure, "MODE_INSTANTS", (3 * H, 6 * H))
    mp.setattr(pressure, "FIELD_INSTANTS", (2 * H, 6 * H))
    out = tmp_path_factory.mktemp("exp")
    try:
        rc = main(["experiments", "noise", *_args(out, fmus, model_path)])
        rc += main(["experiments", "pressure", *_args(out, fmus, model_path)])  # its live runs are cached now
    finally:
        mp.undo()
    return rc, out


def test_noise_experiment_end_to_end(first_run):
    rc, out = first_run
    assert rc == 0
    for f in ("loads.png", "scf.png", "numbers.json", "summary.md"):
        assert (out / "noise" / f).stat().st_size > 0, f
    n = json.loads((out / "noise" / "numbers.json").read_text())
    assert set(n["errors"]) == {"0.0001", "0.01", "0.1"}
    scf = n["scf"]["0.0001"]["scf_gramian"]
    assert len(scf) == 4 and all(0 <= v < 1 for v in scf) and scf == sorted(scf, reverse=True)
    assert n["replay_vs_live_max_abs"] < 1e-12  # the 1e−4 replay is the live run
    # noise changes the estimates (the levels are really applied)
    assert n["errors"]["0.1"]["rmse_C_L"] != n["errors"]["0.0001"]["rmse_C_L"]
    status = json.loads((out / "experiments.json").read_text())["noise"]
    assert status["status"] == "done" and "pressure/live" in status["computed"]
    assert "| 0.01 |" in (out / "noise" / "summary.md").read_text()


def test_pressure_experiment_outputs(first_run):
    _, out = first_run
    for f in ("loads.png", "vorticity.png", "ranks.png", "modes.png", "sensitivities.png", "numbers.json",
              "summary.md"):
        assert (out / "pressure" / f).stat().st_size > 0, f
    n = json.loads((out / "pressure" / "numbers.json").read_text())
    r = n["ranks"]["live"]
    assert len(r["t"]) == len(r["r_state"]) == STEPS and all(0 <= v <= 4 for v in r["r_state"] + r["r_obs"])
    assert set(n["observation"]["live"]) == {f"{3 * H:.3f}", f"{6 * H:.3f}"}
    s = n["observation"]["live"][f"{3 * H:.3f}"]["sensitivities"]
    assert set(s) == {"C_L", "C_D", "alpha", "alpha_dot"} and len(s["C_L"]) == 11
    assert n["library_vs_fmu_max_abs"]["live"] < 1e-12  # the offline analysis sees the FMU's ensemble
    status = json.loads((out / "experiments.json").read_text())["pressure"]
    assert status["cached"][:2] == ["live", "pitch_only"]


def test_rerun_recomputes_nothing(first_run, fmus, model_path, short):
    from orchestration.cli import main

    _, out = first_run
    before = {p: p.stat().st_mtime_ns for p in (out / "noise" / "cache").iterdir()}
    assert main(["experiments", "noise", *_args(out, fmus, model_path)]) == 0
    status = json.loads((out / "experiments.json").read_text())["noise"]
    assert status["computed"] == []
    assert sorted(status["cached"]) == sorted(["pressure/live", "pressure/pitch_only", "replay_0.0001", "scf_0.0001",
                                               "replay_0.01", "scf_0.01", "replay_0.1", "scf_0.1"])
    assert {p: p.stat().st_mtime_ns for p in (out / "noise" / "cache").iterdir()} == before


def test_interrupted_run_resumes_at_its_piece(first_run, fmus, model_path, tmp_path, monkeypatch, short):
    _, base = first_run
    shutil.copytree(base / "pressure", tmp_path / "pressure")  # the live runs exist; noise starts afresh
    settings = Settings(model=model_path, fmus=Path(fmus["estimator"]).parent, t_final=STEPS * H, ensemble=20,
                        field_every=2, start="rest", substeps=4)
    calls = []
    real = noise.replayed

    def interrupted(*a, **kw):
        calls.append(kw["noise_variance"])
        if len(calls) == 2:
            raise KeyboardInterrupt  # killed while the second level runs
        return real(*a, **kw)

    monkeypatch.setattr(noise, "replayed", interrupted)
    with pytest.raises(KeyboardInterrupt):
        noise.run(settings, Output(tmp_path / "noise"), progress=lambda s: None)
    cache = tmp_path / "noise" / "cache"
    assert sorted(p.name for p in cache.iterdir()) == ["replay_0.0001.npz", "scf_0.0001.npz"]  # nothing half-written
    monkeypatch.setattr(noise, "replayed", real)
    o = Output(tmp_path / "noise")
    noise.run(settings, o, progress=lambda s: None)
    assert "replay_0.0001" in o.cache.hits and "scf_0.0001" in o.cache.hits
    assert sorted(o.cache.computed) == ["replay_0.01", "replay_0.1", "scf_0.01", "scf_0.1"]
    assert json.loads((tmp_path / "noise" / "numbers.json").read_text()) == \
        json.loads((base / "noise" / "numbers.json").read_text())


def _record(truth, mean, std, eps_pairs, ms):
    t = np.arange(len(truth[0]))
    est = {}
    for q, m, s in zip(metrics.QUANTITIES, mean, std, strict=True):
        est[f"{q}_mean"], est[f"{q}_std"] = np.asarray(m, float), np.asarray(s, float)
    return SimpleNamespace(t=t, truth=dict(zip(metrics.QUANTITIES, map(np.asarray, truth), strict=True)),
                           estimate=est, true_fields=np.asarray([a for a, _ in eps_pairs], float),
                           est_fields=np.asarray([b for _, b in eps_pairs], float), timings={"per_step_ms": ms},
                           case=SimpleNamespace(t0=0.5),  # the gust window's onset
                           readings=np.zeros((len(t), 11)))  # every sensor read


def test_metrics_table_equals_a_hand_computation():
    # two cases, row 0 (t = 0) is ignored; one quantity pattern reused for all four
    a = _record(truth=[[9, 1, 2, 3]] * 4, mean=[[0, 1.5, 2, 2]] * 4, std=[[1, 0.2, 0.1, 1]] * 4,
                eps_pairs=[([[3.0, 4.0]], [[3.0, 4.0]]), ([[3.0, 4.0]], [[0.0, 4.0]])], ms=2.0)
    b = _record(truth=[[0, 0, 4]] * 4, mean=[[5, 1, 4]] * 4, std=[[1, 1, 0]] * 4,
                eps_pairs=[([[0.0, 2.0]], [[0.0, 1.0]])], ms=4.0)
    row = metrics.aggregate({"a": metrics.case_record(a), "b": metrics.case_record(b)})
    # errors over cycles 1…: a: 0.5, 0, −1; b: 1, 0 → SSE 0.25 + 1 + 1 = 2.25 over 5 cycles
    assert row["cycles"] == 5 and row["cases"] == 2
    assert row["rmse_C_L"] == pytest.approx(np.sqrt(2.25 / 5), rel=1e-14)
    assert row["rmse_alpha_deg"] == pytest.approx(np.degrees(np.sqrt(2.25 / 5)), rel=1e-14)
    # inside |d| ≤ 2σ: a: 0.5 > 0.4 no, 0 ≤ 0.2 yes, 1 ≤ 2 yes; b: 1 ≤ 2 yes, 0 ≤ 0 yes → 4/5
    assert row["coverage_C_D"] == pytest.approx(4 / 5, rel=1e-14)
    # C_L range over both cases' cycles 1…: min 0, max 4
    assert row["rmse_C_L_rel_range"] == pytest.approx(np.sqrt(2.25 / 5) / 4, rel=1e-14)
    # ε: a = mean(0, 3/5) = 0.3, b = 1/2 → mean 0.4, worst 0.5 (b)
    assert row["epsilon_mean"] == pytest.approx(0.4, rel=1e-14)
    assert (row["epsilon_worst"], row["epsilon_worst_case"]) == (pytest.approx(0.5), "b")
    assert row["cycle_ms"] == pytest.approx(3.0)


def test_metrics_over_the_test_split(fmus, model_path, tmp_path):
    """The card's test case (a synthetic case on the card's grid) replayed; the table written."""
    from orchestration.cli import main
    from solver_fmu.cases import FIG5
    from solver_fmu.io import write_result
    from training.synthetic import synthetic_result

    card = json.loads(_CARD.read_text())
    g = card["grid"]
    res = synthetic_result(FIG5(t_final=5 * H, max_snapshots=6), np.asarray(g["x"]), np.asarray(g["y"]),
                           np.asarray(g["sensor_fraction"]), dt_store=H)
    res.config = res.config.replace(reynolds=g["reynolds"], dx=g["dx"], domain=tuple(g["domain"]),
                                    crop=tuple(g["crop"]), wake=None)  # the fixture card: dropped
    write_result(res, tmp_path / "data" / "cases" / f"{card['split']['test'][0]}.nc")
    out = tmp_path / "out"
    rc = main(["experiments", "metrics", "--data", str(tmp_path / "data"), *_args(out, fmus, model_path)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["test_cases"] == card["split"]["test"] and set(m["table"]) == set(metrics.CONFIGS)
    row = m["table"]["pressure, σ² = 1e-4"]
    assert row["cycles"] == 5 and np.isfinite(row["rmse_C_L"]) and 0 <= row["coverage_alpha"] <= 1
    assert "| pressure, σ² = 1e-4 |" in (out / "metrics.md").read_text()
    rc = main(["experiments", "metrics", "--data", str(tmp_path / "nowhere"), *_args(out, fmus, model_path)])
    assert rc == 2


def test_prerequisites_are_named(fmus, model_path, tmp_path, capsys):
    from orchestration.cli import main

    args = _args(tmp_path, fmus, model_path)
    assert main(["experiments", "shadow", *args, "--fixed-model", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "PrerequisiteMissingError" in err and "make data-fixed" in err and "make train-fixed" in err
    from orchestration.experiments.slices import master_support

    if master_support() is None:
        assert main(["experiments", "slices", *args]) == 0
        assert "skipped" in (tmp_path / "slices" / "summary.md").read_text()
        assert json.loads((tmp_path / "experiments.json").read_text())["slices"]["status"] == "skipped"


def test_decomposition_three_solver_runs(model_path, tmp_path, monkeypatch):
    """Gust only, ramp only, combined on the card's grid (its domain widened: the FIG4 gust's 3σ
    must fit), a short window with the instants moved inside it."""
    from orchestration.experiments import decomposition

    grid = decomposition.grid
    monkeypatch.setattr(decomposition, "grid", lambda s: {**grid(s), "domain": (-1.6, 2.4, -0.9, 0.9)})
    monkeypatch.setattr(decomposition, "INSTANTS", (2 * H, 4 * H))
    settings = Settings(model=model_path, t_final=4 * H, start="rest", substeps=2)
    cfg = decomposition.configs(settings)
    assert cfg["gust_only"].motion.kind.value == "fixed" and cfg["ramp_only"].gust is None
    assert cfg["combined"].gust == cfg["gust_only"].gust and cfg["combined"].motion == cfg["ramp_only"].motion
    o = Output(tmp_path / "decomposition")
    n = decomposition.run(settings, o, progress=lambda s: None)
    assert sorted(o.cache.computed) == ["combined", "gust_only", "ramp_only"]
    assert all(n[r]["snapshots"] == 5 and len(n[r]["at"]) == 2 for r in decomposition.RUNS)
    for f in ("loads.png", "vorticity.png", "numbers.json", "summary.md"):
        assert (tmp_path / "decomposition" / f).stat().st_size > 0, f


def test_shadow_experiment_end_to_end(fmus, model_path, tmp_path, monkeypatch):
    """The shadow study's wiring on the fixture model standing in for the fixed-α one (3 cycles at
    α = 20°, its domain widened for the gust's 3σ): both live runs, PIV with the shadow, figures."""
    from dataclasses import replace

    from orchestration.experiments import shadow

    case_of = shadow.shadow_case
    g = json.loads(_CARD.read_text())["grid"]
    grid = {"reynolds": g["reynolds"], "dx": g["dx"], "domain": (-1.6, 2.4, -0.9, 0.9), "crop": g["crop"],
            "wake": g.get("wake")}
    monkeypatch.setattr(shadow, "shadow_case", lambda s, c, p: replace(case_of(s, c, p), grid=grid))
    settings = Settings(model=model_path, fixed_model=model_path, fmus=Path(fmus["estimator"]).parent,
                        t_final=3 * H, ensemble=20, field_every=1, start="rest", substeps=4)
    c = shadow.shadow_case(settings, json.loads(_CARD.read_text()), True)
    assert (c.piv, c.motion, c.initial_bias, c.initial_variance, c.process_noise_variance) == (
        "shadow", "fixed", 0.5, 0.25, 1e-2)
    o = Output(tmp_path / "shadow")
    n = shadow.run(settings, o, progress=lambda s: None)
    w, p = n["series"]["vorticity only"], n["series"]["vorticity + pressure"]
    assert w["measured_nodes"] == p["measured_nodes"] > 0
    assert len(p["epsilon_shadow"]) == 4 and np.isfinite(p["epsilon_shadow"][1:]).all()  # t = 0: at rest, no flow
    assert 0 < n["measured_share"] < 1
    assert set(n["series"]) == {"vorticity only", "vorticity + pressure", "true decoded"}
    # the paper's instants lie after this 3-cycle run: the nearest snapshot, once; the early window is empty
    assert len(n["instants"]["t"]) == 1 and n["instants"]["difference_over_max_vorticity"][0] >= 0
    assert n["claims"]["adding the pressure lowers the early C_L error (t₀ to t₀ + 0.3)"].startswith("not evaluated")
    head = n["encoded_truth_C_L"]  # the loads head at the encoded truth, one value per snapshot
    assert len(head["C_L"]) == 4 and np.isfinite(head["C_L"]).all() and np.isfinite(head["rmse"]["all"]["head"])
    for f in ("loads.png", "epsilon.png", "vorticity.png", "numbers.json", "summary.md"):
        assert (tmp_path / "shadow" / f).stat().st_size > 0, f


def test_shadow_windows_and_instants_by_hand():
    """The early/after lift windows skip cycle 0 and are half-open; the instants map to distinct
    nearest snapshots."""
    from orchestration.experiments.shadow import nearest, window_rmse

    t = np.arange(6) * 0.1
    a, b = np.array([9.0, 1, 2, 3, 4, 5]), np.zeros(6)
    assert window_rmse(t, a, b, 0.0, 0.25) == pytest.approx(np.sqrt((1 + 4) / 2))  # cycles 1, 2 (not 0)
    assert window_rmse(t, a, b, 0.25, 1.0) == pytest.approx(np.sqrt((9 + 16 + 25) / 3))
    assert np.isnan(window_rmse(t, a, b, 2.0, 3.0))
    assert nearest(t, (0.21, 0.19, 0.52, 9.0)) == [2, 5]
