"""CLI layer and the response decomposition (fake runner)."""

from __future__ import annotations

import argparse
import json

import pytest

from tests.training import fakes
from training.dataset import decompose, generate, load_dataset
from training.dataset.cli import add_subparser, main
from training.dataset.decompose import COMPONENTS, SNAPSHOT_TIMES, decomposition_plan


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "small"
    generate("small", out, runner=fakes.instant, workers=1, progress=False)
    return out


def test_info_prints_cases_ranges_sizes_split(small, capsys):
    assert main(["info", str(small)]) == 0
    text = capsys.readouterr().out
    assert "cases: 3/3 done" in text and "split: test 1, train 2" in text
    assert "MB per case" in text and "K:" in text and "[0.5, 1.25]" in text
    assert main(["info", str(small), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cases"]["done"] == 3


def test_validate_and_named_errors_exit_codes(small, tmp_path, capsys):
    assert main(["validate", str(small)]) == 0
    assert "valid (3 cases" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "nothing")]) == 2
    assert "no dataset here" in capsys.readouterr().err
    assert main(["info"]) == 2


def test_add_subparser_wires_into_a_parent_cli(small, capsys):
    parser = argparse.ArgumentParser(prog="latentgust")
    add_subparser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["dataset", "info", str(small)])
    assert args.func(args) == 0
    args = parser.parse_args(["dataset", "--preset", "small", "--out", "x", "--workers", "3",
                              "--scheduler", "tcp://h:8786", "--limit", "2"])
    assert (args.action, args.preset, args.workers, args.scheduler, args.limit) == (
        "generate", "small", 3, "tcp://h:8786", 2)


def test_decompose_runs_three_components_and_draws_the_figure(tmp_path):
    rep = decompose(tmp_path / "dec", runner=fakes.instant, workers=1, progress=False, dx=0.024,
                    t_final=1.0)
    assert rep.generation.ok and rep.figure.exists() and rep.figure.stat().st_size > 10_000
    ds = load_dataset(tmp_path / "dec")
    assert ds.case_ids == sorted(COMPONENTS)
    gust, ramp, both = (ds.case(n).attrs["config"] for n in COMPONENTS)
    assert '"gust": null' in ramp and '"kind": "fixed"' in gust and '"kind": "ramp"' in both


def test_the_experiment_and_the_dataset_factory_run_one_decomposition(tmp_path):
    """One definition (solver_fmu.cases.decomposition): the same runs, names and instants."""
    from orchestration.experiments import decomposition as experiment
    from orchestration.experiments.common import Settings
    from solver_fmu.cases import DECOMPOSITION_INSTANTS

    runs = experiment.configs(Settings(model=tmp_path / "no-model", t_final=6.0, start="steady"))
    plan = decomposition_plan(t_final=6.0)
    assert {j.job_id: j.config for j in plan.jobs} == runs
    assert tuple(runs) == experiment.RUNS == COMPONENTS
    assert experiment.INSTANTS == SNAPSHOT_TIMES == DECOMPOSITION_INSTANTS == (1.1, 1.8, 2.8, 3.1)
