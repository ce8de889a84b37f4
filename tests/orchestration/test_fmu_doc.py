"""docs/fmus.md lists the variables of the FMUs this checkout builds (its generated block equals
``python -m orchestration.fmubuild.doc`` on them): the page cannot drift from the model descriptions."""

from pathlib import Path

from orchestration.fmubuild.doc import BEGIN, END, tables

PAGE = Path(__file__).resolve().parents[2] / "docs" / "fmus.md"


def test_the_fmu_page_lists_the_built_variables(fmus):
    folder = fmus["solver"].parent
    assert fmus["estimator"].parent == folder
    text = PAGE.read_text()
    block = text[text.index(BEGIN): text.index(END) + len(END)]
    assert block == tables(folder), "docs/fmus.md is stale: rerun python -m orchestration.fmubuild.doc build"
