"""Bad command-line input of ``train``, ``dataset`` and ``experiments`` is refused with one line
before any work, in the user's words (issue 31 §4, §6, §7)."""

from __future__ import annotations

import pytest

from orchestration.cli import main


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def train_config_module():
    """The training config imports torch (~8 s on this machine): loaded once, outside the tests' time."""
    import training.train.config  # noqa: F401


@pytest.mark.usefixtures("train_config_module")
@pytest.mark.parametrize("text, named", [
    ("not json at all", "JSON"),
    ('{"ae_epochs": 2}', "name"),  # a TypeError traceback about __init__ before
    ("[1, 2]", "JSON object"),
])
def test_train_config_file_that_is_not_a_config_is_one_line(tmp_path, capsys, text, named):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(text)
    code = main(["train", "--data", str(tmp_path / "data"), "--config", str(cfg), "--out", str(tmp_path / "m")])
    err = one_line(capsys)
    assert code == 2 and named in err and "TrainConfig.__init__" not in err, err
    assert not (tmp_path / "m").exists() and not (tmp_path / "m.work").exists()


@pytest.mark.parametrize("workers", ["-3", "0"])  # -3: a traceback and a started folder; 0: all CPUs
def test_dataset_workers_below_one_is_refused_before_any_folder(tmp_path, capsys, workers):
    code = main(["dataset", "--preset", "small", "--out", str(tmp_path / "d"), "--workers", workers,
                 "--no-progress"])
    err = one_line(capsys)
    assert code == 2 and "--workers" in err and "≥ 1" in err, err
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("command", [["dataset", "--preset", "small", "--no-progress"],
                                     ["experiments", "metrics"]])
def test_an_output_folder_that_cannot_be_made_is_refused_before_any_work(tmp_path, capsys, command):
    blocker = tmp_path / "a-file"
    blocker.write_text("a file where the output folder would go")
    code = main([*command, "--out", str(blocker / "out")])
    err = one_line(capsys)
    assert code == 2 and "--out" in err and "a-file is a file" in err, err
    assert blocker.read_text() == "a file where the output folder would go"


# -- Ctrl-C / SIGTERM of cosim (§4, §6) ------------------------------------------------------------
@pytest.fixture()
def dummy(tmp_path):
    """A model folder and FMU files never opened (the run is replaced)."""
    import shutil
    from pathlib import Path

    model = tmp_path / "model"
    shutil.copytree(Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny", model)
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for n in ("LatentGustSolver", "LatentGustEstimator"):
        (fmus / f"{n}.fmu").write_bytes(b"never opened")
    return model, fmus, tmp_path


@pytest.mark.parametrize("signum, code, word, in_fmu", [(2, 130, "interrupted", True), (15, 143, "terminated", True),
                                                        (15, 143, "terminated", False)])
def test_a_signal_during_cosim_says_so_and_leaves_nothing(dummy, monkeypatch, capsys, signum, code, word, in_fmu):
    """The signal arrives inside an FMU call, which (as pythonfmu does) reports it as fmi2Error, or
    between calls: the command says 'interrupted' / 'terminated', exits 128 + N and leaves no staging
    file (a SIGTERM killed the process before, leaving .run.tmp-*)."""
    import os

    from orchestration import master
    from orchestration.errors import FMUCallError

    model, fmus, tmp = dummy
    out = tmp / "runs"
    out.mkdir()

    def fake_run(solver, est, case, model_path=None, recorder=None, progress=None, **kw):
        if not in_fmu:
            os.kill(os.getpid(), signum)
        try:
            os.kill(os.getpid(), signum)
        except KeyboardInterrupt:
            pass  # swallowed by the FMU's wrapper
        raise FMUCallError("solver", "fmi2DoStep", 3, ["KeyboardInterrupt"])

    monkeypatch.setattr(master, "run", fake_run)
    got = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(out / "run")])
    err = one_line(capsys)
    assert got == code and word in err and "fmi2Error" not in err, err
    assert list(out.iterdir()) == []  # no .tmp-* staging folder, no partial output


def test_only_dead_runs_work_folders_are_swept(tmp_path):
    import os
    import subprocess
    import sys

    from orchestration.outputs import new_work_folder, sweep_work_folders

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    gone = tmp_path / "cosim-killed"
    gone.mkdir()
    (gone / "pid").write_text(dead.stdout.strip())  # a run killed with SIGKILL
    live = tmp_path / "cosim-live"
    live.mkdir()
    (live / "pid").write_text(str(os.getppid()))  # another run, still going
    foreign = tmp_path / "cosim-foreign"
    foreign.mkdir()  # records no PID: not ours
    work = new_work_folder(tmp_path)  # a new run sweeps first
    assert not gone.exists() and live.is_dir() and foreign.is_dir() and work.is_dir()
    assert (work / "pid").read_text() == str(os.getpid()) and work.name.startswith(f"cosim-{os.getpid()}-")
    assert sweep_work_folders(tmp_path) == []  # our own folder stays while we live


def test_cl_error_of_a_run_too_short_for_a_range_is_not_a_percentage():
    """A run whose truth C_L barely moves printed '164059.6 % of its range'."""
    from types import SimpleNamespace

    import numpy as np

    from orchestration.master import LOADS, errors

    n = 4
    truth = {q: np.full(n, 0.3) for q in LOADS}
    truth["C_L"] = 0.3 + 1e-6 * np.arange(n)
    est = {**{f"{q}_mean": np.full(n, 0.35) for q in LOADS}, **{f"{q}_std": np.full(n, 0.1) for q in LOADS}}
    e = errors(SimpleNamespace(t=0.024 * np.arange(n), case=SimpleNamespace(t0=0.5), truth=truth, estimate=est,
                                          true_fields=[], est_fields=[]))
    assert np.isnan(e["rmse_C_L_rel_range"]) and e["C_L_range"] < 1e-5, e

    from orchestration.outputs import range_text

    text = range_text(e)
    assert "%" not in text and "no range" in text, text
    truth["C_L"] = 0.3 + 0.5 * np.arange(n)  # a real range: the percentage is given
    res = SimpleNamespace(t=0.024 * np.arange(n), case=SimpleNamespace(t0=0.5), truth=truth, estimate=est,
                          true_fields=[], est_fields=[])
    assert range_text(errors(res)).endswith("% of its range")


def test_fmu_build_refuses_a_missing_model_before_building_anything(tmp_path, capsys):
    out = tmp_path / "fmus"
    assert main(["fmu", "build", "--model", str(tmp_path / "no-model"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("latentgust fmu build: error: --model: got ") and "card.json" in err, err
    assert "\n" not in err and not out.exists()  # nothing built, no folder made


def test_fmu_build_builds_what_it_is_asked_for(tmp_path, capsys):
    """The same build as ``python -m orchestration.fmubuild``: here the solver FMU alone."""
    from fmpy import read_model_description

    assert main(["fmu", "build", "--only", "solver", "--out", str(tmp_path)]) == 0
    fmu = tmp_path / "LatentGustSolver.fmu"
    assert f"built {fmu}" in capsys.readouterr().out
    assert read_model_description(str(fmu)).coSimulation.modelIdentifier == "LatentGustSolver"
