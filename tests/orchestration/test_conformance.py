"""Conformance of every FMU we build: fmpy's validation beside fmu-manipulation-toolbox's check of
modelDescription.xml against the FMI 2.0 XSD and its semantic rules (causality/variability/initial,
ModelStructure); each check is shown to catch a description that breaks it."""

import logging
import re
import zipfile
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

ALL = ["solver", "estimator", "sensor"]


class _Errors(logging.Handler):
    def __init__(self):
        super().__init__(logging.ERROR)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def toolbox_errors(fmu: Path) -> list[str]:
    """The XSD and semantic errors fmu-manipulation-toolbox reports for ``fmu`` (empty: conformant)."""
    from fmu_manipulation_toolbox.checker import OperationGenericCheck, OperationSemanticCheck
    from fmu_manipulation_toolbox.operations import FMU

    handler, log = _Errors(), logging.getLogger("fmu_manipulation_toolbox")
    log.addHandler(handler)
    try:
        with FMU(str(fmu)) as f:
            xsd, semantic = OperationGenericCheck(), OperationSemanticCheck()
            f.apply_operation(xsd)
            f.apply_operation(semantic)
    finally:
        log.removeHandler(handler)
    if xsd.compliant_with_version != "2.0" and not handler.messages:
        handler.messages.append("not compliant with FMI 2.0 (no message)")
    return handler.messages


@pytest.mark.parametrize("which", ALL)
def test_fmpy_and_the_fmi_xsd_accept_the_fmu(fmus, which):
    assert validate_fmu(str(fmus[which])) == []
    assert toolbox_errors(fmus[which]) == []


def _with_description(src: Path, dest: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dest


BROKEN = {  # each breaks one rule: the XSD's element order, a start value on a calculated output
    "UnitDefinitions before CoSimulation": lambda md: re.sub(
        r"(\s*<CoSimulation.*?</CoSimulation>)(\s*<UnitDefinitions>.*?</UnitDefinitions>)", r"\2\1", md, flags=re.S),
    "start on a calculated output": lambda md: md.replace(
        'initial="calculated">\n      <Real unit="1" />',
        'initial="calculated">\n      <Real unit="1" start="0.0" />', 1),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_the_toolbox_check_catches_a_broken_description(fmus, tmp_path, case):
    original = zipfile.ZipFile(fmus["sensor"]).read("modelDescription.xml").decode()
    assert BROKEN[case](original) != original, "the edit did not apply: the test would prove nothing"
    broken = _with_description(fmus["sensor"], tmp_path / "Broken.fmu", BROKEN[case])
    assert toolbox_errors(broken)


@pytest.mark.parametrize("which", ALL)
def test_archive_entries_are_readable_by_everyone(fmus, which):
    """A tool that unpacks with the stored modes (unzip, Python's shutil) must be able to read every
    file as another user, and to load the binaries: 0644, 0755 for the shared objects."""
    with zipfile.ZipFile(fmus[which]) as z:
        modes = {i.filename: (i.external_attr >> 16) & 0o777 for i in z.infolist() if not i.is_dir()}
    want = {n: 0o755 if n.endswith(".so") else 0o644 for n in modes}
    assert {n: oct(m) for n, m in modes.items()} == {n: oct(m) for n, m in want.items()}
