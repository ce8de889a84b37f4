"""Bad command-line input is refused with one line before any work (issue 31): ranges of the
signal table (FMI Integer is 32-bit), the case's physics, output names and paths."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from orchestration.cli import main

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture()
def dummy(tmp_path):
    """A model folder and FMU files that must never be opened: the checks come first."""
    model = tmp_path / "model"
    shutil.copytree(FIXTURE, model)
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for n in ("LatentGustSolver", "LatentGustEstimator", "LatentGustSensor"):
        (fmus / f"{n}.fmu").write_bytes(b"not a zip: opening it would fail with BadZipFile")
    return model, fmus, tmp_path


@pytest.mark.parametrize("flag, value, expected", [
    ("--ensemble", "4294967298", "[2, 10000]"),  # wrapped to M = 2 by the 32-bit FMI Integer
    ("--ensemble", "10001", "[2, 10000]"),
    ("--ensemble", "1", "[2, 10000]"),
    ("--seed", "4294967295", "[0, 2147483647]"),  # reported as −1
    ("--seed", "-1", "[0, 2147483647]"),
    ("--dropout", "2", "[0, 1)"),
    ("--sigma", "0", "positive"),
    ("--K", "nan", "finite"),
    ("--Dy", "inf", "finite"),
    ("--noise-variance", "0", "> 0"),
    ("--field-every", "0", "≥ 1"),
    ("--t-final", "-1", "positive"),
])
def test_cosim_refuses_out_of_range_values_in_one_line(dummy, capsys, flag, value, expected):
    """One line naming the flag the user typed (``--seed``, not the case field ``filter_seed``)."""
    model, fmus, tmp = dummy
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "r"), flag, value])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith(f"latentgust cosim: error: {flag}: got ") and expected in err, err
    assert "\n" not in err and "Traceback" not in err and "BadZipFile" not in err
    assert not list(tmp.glob("r*"))


def test_cosim_names_the_missing_fmus_as_paths_not_a_list(tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(FIXTURE, model)
    code = main(["cosim", "--model", str(model), "--fmus", str(tmp_path / "none"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    none = tmp_path / "none"
    assert code == 2 and f"FMU(s) {none / 'LatentGustSolver.fmu'}, {none / 'LatentGustEstimator.fmu'} not built" in err
    assert "[" not in err, err


# -- outputs never replace inputs (issue 31 §1) and take their names whole (§3) ------------------
def test_cosim_refuses_to_replace_a_file_it_did_not_write(dummy, capsys):
    model, fmus, tmp = dummy
    victim = tmp / "X.nc"
    victim.write_bytes(b"a result of `latentgust simulate`")
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "X")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "X.nc" in err and "not an earlier output" in err and "\n" not in err, err
    assert victim.read_bytes() == b"a result of `latentgust simulate`" and not (tmp / "X.mcap").exists()


@pytest.mark.parametrize("out, stem", [("run_K0.5", "run_K0.5"), ("run_K0.5.nc", "run_K0.5"), ("a/b.mcap", "a/b"),
                                       ("res/", "res/run"), ("v1.2.png", "v1.2")])
def test_output_names_strip_only_known_suffixes(tmp_path, out, stem):
    from orchestration.outputs import output_paths, output_stem

    s = output_stem(str(tmp_path / out) + ("/" if out.endswith("/") else ""), "run")
    assert s == tmp_path / stem
    assert output_paths(s)["nc"].name == Path(stem).name + ".nc"
    (tmp_path / "existing").mkdir()
    assert output_stem(tmp_path / "existing", "run") == tmp_path / "existing" / "run"


def test_cli_output_names_keep_the_dots(monkeypatch, dummy):
    """cosim and replay take their output set from outputs.output_stem (not Path.with_suffix)."""
    from orchestration import cosim_cli, outputs, replay_cli

    seen = []
    monkeypatch.setattr(outputs, "check_outputs", lambda paths, inputs: seen.append(paths) or
                        (_ for _ in ()).throw(outputs.OutputError("stop")))
    model, fmus, tmp = dummy
    for cli in (cosim_cli, replay_cli):
        extra = [str(tmp / "case.nc")] if cli is replay_cli else []
        main([cli.__name__.split(".")[-1].replace("_cli", ""), *extra, "--model", str(model), "--fmus", str(fmus),
              "--out", str(tmp / "run_K0.5")])
    assert [p["mcap"].name for p in seen] == ["run_K0.5.mcap", "run_K0.5.mcap"]


def test_replay_never_replaces_its_input(fmus, model_path, tmp_path, capsys):
    from solver_fmu.cases import paper_gust, paper_ramp
    from solver_fmu.config import SolverConfig
    from solver_fmu.io import save_result
    from solver_fmu.run import simulate

    g = __import__("json").loads((model_path / "card.json").read_text())["grid"]
    h = __import__("json").loads((model_path / "card.json").read_text())["forecast"]["dt"]
    cfg = SolverConfig(reynolds=g["reynolds"], dx=g["dx"], domain=tuple(g["domain"]), crop=tuple(g["crop"]),
                       wake=None, motion=paper_ramp(1.125), gust=paper_gust(0.58, 0.08, 0.07, 0.5), start="rest",
                       t_final=3 * h, dt=h / 4, store_interval=h)
    victim = save_result(simulate(cfg), tmp_path / "victim.nc")
    before = victim.read_bytes()
    for out in ("victim.nc", "victim"):
        code = main(["replay", str(victim), "--model", str(model_path), "--fmus", str(fmus["estimator"].parent),
                     "--ensemble", "10", "--out", str(tmp_path / out)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and "is the input" in err, err
    assert victim.read_bytes() == before and not (tmp_path / "victim.mcap").exists()


# -- the outputs are one set (issue 31 §4) --------------------------------------------------------
def _earlier_set(tmp):
    """An earlier output set of cosim at tmp/run.* (a summary .nc, a recording .mcap, a figure)."""
    import h5py
    from mcap.writer import Writer

    with h5py.File(tmp / "run.nc", "w") as f:
        f.attrs["title"] = "LatentGust co-simulation summary"
    with open(tmp / "run.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("latentgust", {"case": "{}"})
        w.finish()
    (tmp / "run.png").write_bytes(b"old figure")
    return {p.name: p.read_bytes() for p in tmp.glob("run.*")}


@pytest.mark.parametrize("fail_at", ["run", "summary"])
def test_a_failed_cosim_leaves_the_previous_set_intact(dummy, monkeypatch, capsys, fail_at):
    from orchestration import figures, master
    from orchestration.errors import CosimError

    model, fmus, tmp = dummy
    before = _earlier_set(tmp)

    def fake_run(solver, est, case, model_path=None, recorder=None, progress=None, **kw):
        recorder.begin({"case": case.to_dict(), "card_digest": "0", "card": {"crop": [0, 1, 0, 1], "dx": 0.1},
                        "dt": 0.1})
        if fail_at == "run":
            recorder.abort()
            raise CosimError("the run failed")
        recorder.end()
        return type("R", (), {"fields_t": []})()

    def fail_summary(res, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(master, "run", fake_run)
    monkeypatch.setattr(figures, "plot_run", lambda res, path, truth=None: Path(path).write_bytes(b"new") and path)
    monkeypatch.setattr(figures, "save_summary", fail_summary)
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "Traceback" not in err, err
    assert {p.name: p.read_bytes() for p in tmp.glob("run.*")} == before  # nothing new, nothing lost
    assert not [p for p in tmp.iterdir() if p.name.startswith(".")]  # no staging left behind


def test_cosim_shorter_than_one_step_is_refused_before_any_work(dummy, capsys):
    model, fmus, tmp = dummy
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "tiny"), "--t-final", "0.01"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "t_final" in err and "step" in err and "\n" not in err, err
    assert not list(tmp.glob("tiny*"))


def test_recorder_writes_a_missing_truth_cp_as_null(tmp_path):
    """issue 31 §6: a recording with NaN Cp (a missing sensor) replays; the recorder wrote no JSON before."""
    import json as _json

    import numpy as np
    from mcap.reader import make_reader

    from orchestration.recorder import McapRecorder

    rec = McapRecorder(tmp_path / "r.mcap")
    rec.begin({"case": {}, "card_digest": "0", "card": {"crop": [0, 1, 0, 1], "dx": 0.1}, "dt": 0.1})
    cp = np.full(11, 0.5)
    cp[3] = np.nan
    est = {**{f"{q}_{s}": 0.0 for q in ("C_L", "C_D", "alpha", "alpha_dot") for s in ("mean", "std")},
           "Cp_mean": np.zeros(11), "Cp_std": np.zeros(11), "innovation_rms": float("nan"), "spread": 0.1}
    rec.step(0.1, {"C_L": 0.1, "C_D": 0.2, "alpha": 0.0, "alpha_dot": 0.0, "Cp": cp}, cp, est)
    rec.end()
    with open(tmp_path / "r.mcap", "rb") as f:
        msgs = {c.topic: _json.loads(m.data) for _, c, m in make_reader(f).iter_messages()}
    assert msgs["/truth/cp"]["Cp"][3] is None and msgs["/sensors/cp"]["Cp"][3] is None


@pytest.mark.parametrize("slices", ["none", "1"])
def test_a_truncated_fmu_is_a_one_line_error(dummy, capsys, slices):
    """issue 31 §6: a damaged FMU in --fmus (BadZipFile traceback before)."""
    model, fmus, tmp = dummy
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "r"), "--slices", slices])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "is not a readable FMU" in err and "make fmus" in err and "\n" not in err, err
    assert not list(tmp.glob("r.*"))
