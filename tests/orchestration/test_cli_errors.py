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
