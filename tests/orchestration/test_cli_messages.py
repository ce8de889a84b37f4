"""Messages in the user's words and Ctrl-C of ``simulate`` (issue 31 §6, §7)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

import solver_fmu.io  # noqa: F401 — imported once at collection (matplotlib, the solver: not the tests' time)
import solver_fmu.plotting  # noqa: F401
import solver_fmu.run
from estimator_fmu.errors import ConfigError
from estimator_fmu.observations import slice_mask
from latentgust_contract.case import CosimCase, add_flags
from latentgust_contract.errors import ContractError
from orchestration.cli import build_config, main, make_parser

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


def test_simulate_ctrl_c_is_one_line_and_exit_130(monkeypatch, capsys):
    def interrupted(cfg, progress=True):
        raise KeyboardInterrupt

    monkeypatch.setattr(solver_fmu.run, "simulate", interrupted)
    try:
        code = main(["simulate", "--quiet"])
    except KeyboardInterrupt:
        pytest.fail("KeyboardInterrupt escaped main (37 lines of traceback)")
    err = capsys.readouterr().err.strip()
    assert code == 130 and err == "latentgust simulate: interrupted", err


def test_alpha_table_takes_the_header_its_help_describes(tmp_path):
    table = tmp_path / "alpha.csv"
    table.write_text("t,alpha_deg\n0,0\n1,5\n2,5\n")
    cfg = build_config(make_parser().parse_args(["simulate", "--alpha-table", str(table)]))
    assert cfg.motion.kind == "table" and cfg.motion.table_t == (0.0, 1.0, 2.0)
    assert np.allclose(np.degrees(cfg.motion.table_alpha), (0, 5, 5))


@pytest.mark.parametrize("flags, flag", [(["--sigma", "0"], "--sigma"), (["--re", "0"], "--re"),
                                         (["--body-size", "nan"], "--body-size")])
def test_simulate_errors_name_the_flag(capsys, flags, flag):
    code = main(["simulate", "--quiet", *flags])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith(f"latentgust: error: {flag}") and "\n" not in err, err
    assert "gust." not in err and "reynolds" not in err and "body." not in err, err


def test_a_bad_forecast_dt_is_named_without_the_whole_entry():
    from latentgust_contract.card import Card
    from latentgust_contract.errors import ContractError

    card = json.loads((FIXTURE / "card.json").read_text())
    card["forecast"]["dt"] = 0
    card["forecast"]["history"] = list(range(600))  # a real card's entry holds ~3 kB
    with pytest.raises(ContractError) as err:
        Card.from_dict(card)
    assert "forecast.dt = 0" in str(err.value) and len(str(err.value)) < 200, str(err.value)


def test_values_in_messages_are_plain_numbers():
    from latentgust_contract.case import CosimCase
    from latentgust_contract.errors import ContractError

    with pytest.raises(ContractError) as err:
        CosimCase(K=np.float64("nan"))
    assert "np.float64" not in str(err.value) and "got nan" in str(err.value), str(err.value)


def test_numpy_values_inside_a_list_are_plain_numbers():
    """A list or array of NumPy scalars (an FMU's ``initial_latent``) prints as the numbers it holds."""
    from estimator_fmu.errors import ConfigError as EstimatorConfigError

    err = EstimatorConfigError("initial_latent", [np.float64(1.0), np.float64(2.5)], "4 finite numbers")
    assert str(err) == "initial_latent: got [1.0, 2.5], expected 4 finite numbers", str(err)
    assert "got [[1, 2]]" in str(ContractError("xs", np.array([[1, 2]]), "…"))
    assert "got (0.5, nan)" in str(ContractError("pair", (np.float32(0.5), np.float64("nan")), "…"))
    assert "got <class 'numpy.int32'>" in str(ContractError("dtype", np.int32, "…"))  # a class stays as it is


def test_integer_ranges_print_their_bounds_exactly():
    """``--seed -1``: the bound is 2147483647 (the FMI Integer's), not 2.14748e+09; the help text too."""
    with pytest.raises(ContractError) as err:
        CosimCase(filter_seed=-1)
    assert str(err.value).endswith("expected an integer in [0, 2147483647]"), str(err.value)
    parser = argparse.ArgumentParser()
    add_flags(parser, "--seed")
    text = parser.format_help()
    assert "2147483647" in text and "e+09" not in text, text


def test_a_slice_outside_the_crop_is_named_as_the_user_knows_it():
    with pytest.raises(ConfigError) as err:
        slice_mask(np.linspace(-1, 1, 5), np.linspace(-1, 1, 4), [7.0])
    assert "slice x" in str(err.value) and not str(err.value).startswith("xs"), str(err.value)


def test_an_incomplete_dataset_names_the_command_line_flag(tmp_path):
    from training.dataset.errors import IncompleteDatasetError

    text = str(IncompleteDatasetError(tmp_path, ["case-003"], {}))
    assert "--allow-incomplete" in text, text


# -- issue 30: every argument says what it is -------------------------------------------------
NUMERIC_WORDS = ("chord", "c/U∞", "convective", "U∞", "degree", "dimensionless", "probability", "count",
                 "integer", "Δx", "Δt", "N ", "seconds", "1/", "number", "variance", "fraction", "cells", "every")


def _arguments():
    import argparse

    sub = next(a for a in make_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command, parser in sub.choices.items():
        for action in parser._actions:
            if not isinstance(action, argparse._HelpAction):
                yield command, "/".join(action.option_strings) or action.dest, action


def test_every_cli_argument_has_help():
    missing = [f"{c} {name}" for c, name, a in _arguments() if not (a.help or "").strip()]
    assert not missing, f"arguments without help: {missing}"


def test_every_real_valued_argument_names_its_unit():
    bare = [f"{c} {name}: {a.help}" for c, name, a in _arguments()
            if a.type is float and not any(w in (a.help or "") for w in NUMERIC_WORDS)]
    assert not bare, "real-valued arguments whose help names no unit: " + "; ".join(bare)
