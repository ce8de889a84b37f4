"""The pressure loop in one file: an SSP 1.0 package (``LatentGust.ssp``) of the solver, sensor and
estimator FMUs, their connections (solver ``Cp[i]`` → sensor ``Cp_true[i]``, sensor ``Cp[i]`` →
estimator ``Cp[i]``), units, and the case's parameter set (Real, Integer and Boolean values only:
``fmpy.ssp`` cannot set Strings, so the solver keeps its String defaults — ``start`` steady,
``motion`` ramp, ``wake`` buffer — and the estimator must bundle its model).

Both SSP importers used here step every unit from the previous point's values and then pass values
(a one-step lag per link); :func:`orchestration.master.run` with ``order="jacobi-chain"``
reproduces that. The lag-free loop (the reading of t_k in the cycle ending at t_k) needs the fmpy
master's Gauss–Seidel order. ``fmpy.ssp`` starts every connected input at 0 on the first step;
libcosim passes the units' initial outputs instead (:data:`FIRST_INPUTS`).

* :func:`build_ssp` writes the archive; :func:`parameter_set` is the set it holds.
* :func:`simulate_fmpy` runs it in ``fmpy.ssp.simulate_ssp`` (which ignores the SSD's parameter
  bindings unless given them: this passes them, prefixed with the component name);
* :func:`simulate_libcosim` runs it in libcosimpy (``CosimExecution.from_ssp_file``, which takes the
  archive as well as an unpacked folder or its ``.ssd``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

N = 11
COMPONENTS = ("solver", "sensor", "estimator")  # the SSD's order: the order the importers step them
SOURCES = {"solver": "LatentGustSolver.fmu", "sensor": "LatentGustSensor.fmu", "estimator": "LatentGustEstimator.fmu"}
#: recorded outputs per unit (the SSD's output connectors besides the connected ones)
OUTPUTS = {"solver": ["C_L", "alpha"], "sensor": [], "estimator": ["C_L_mean", "C_L_std", "alpha_mean", "alpha_std"]}
#: what each importer feeds the units on the first step: fmpy.ssp zeros, libcosim the initial outputs
FIRST_INPUTS = {"fmpy": "zeros", "libcosim": "initial"}
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
UNITS = {"1": {}, "rad": {"rad": "1"}, "rad/s": {"rad": "1", "s": "-1"}}


class SSPError(ValueError):
    """The case cannot be written as the SSP package (the message says why)."""


def connections() -> list[tuple[str, str, str, str]]:
    cp = [f"Cp[{i}]" for i in range(1, N + 1)]
    return ([("solver", c, "sensor", f"Cp_true[{i}]") for i, c in enumerate(cp, 1)]
            + [("sensor", c, "estimator", c) for c in cp])


def parameter_set(case, card: dict, h: float, fmus: dict[str, Path]) -> dict[str, dict[str, object]]:
    """{component: {variable: value}} of ``case`` (a :class:`~orchestration.master.CosimCase`), the
    Real/Integer/Boolean parameters only; what the master would set, less the Strings. ``card`` is the
    estimator's ``card_summary``, ``h`` its ``model_dt``."""
    from fmpy import read_model_description

    from .master import estimator_parameters, solver_parameters
    from .sensor_fmu.unit import sensor_parameters

    values = {"solver": solver_parameters(case, card, h, ""), "sensor": sensor_parameters(case, card),
              "estimator": estimator_parameters(case, None, {"estimate": "", "std": "", "piv": ""}, ())}
    out = {}
    for unit, params in values.items():
        md = {v.name: v for v in read_model_description(str(fmus[unit])).modelVariables}
        out[unit] = {}
        for k, v in params.items():
            typ = md[k].type if k in md else None
            if typ == "String":  # not settable in fmpy.ssp: the FMU's own start must already be the case's
                if not _same_text(k, v, md[k].start):
                    raise SSPError(f"{unit}.{k} = {v!r} differs from the FMU's start {md[k].start!r}, and fmpy.ssp "
                                   "cannot set Strings: this case cannot be written as an SSP")
                continue
            if typ == "Boolean" and not v:
                # fmpy.ssp sets a Boolean to `value != 0.0` on the XML text: "false" becomes true
                if str(md[k].start).lower() in ("true", "1"):
                    raise SSPError(f"{unit}.{k} = false differs from the FMU's start (true), and fmpy.ssp sets "
                                   "every Boolean parameter true: this case cannot be written as an SSP for it")
                continue  # false = the start value: left out
            if typ in ("Real", "Integer", "Boolean"):
                out[unit][k] = v
    return out


def _same_text(name: str, value, start) -> bool:
    if name == "wake":  # a WakeConfig as text: 'buffer' or its fields as JSON
        from solver_fmu.config import wake_fields

        return wake_fields(str(value)) == wake_fields(str(start))
    return str(value) == str(start if start is not None else "")


def _type_element(parent, typ: str, value=None, unit: str | None = None, ns: str = "ssc"):
    import xml.etree.ElementTree as ET

    attrs = {}
    if value is not None:
        attrs["value"] = ("true" if value else "false") if typ == "Boolean" else repr(value)
    if unit is not None:
        attrs["unit"] = unit
    return ET.SubElement(parent, f"{{{NS[ns]}}}{typ}", attrs)


def system_structure(fmus: dict[str, Path], params: dict[str, dict], stop_time: float,
                     name: str = "LatentGust") -> bytes:
    """The ``SystemStructure.ssd`` (SSP 1.0) of the loop."""
    import xml.etree.ElementTree as ET

    from fmpy import read_model_description

    for p, u in NS.items():
        ET.register_namespace(p, u)
    q = {p: (lambda tag, u=u: f"{{{u}}}{tag}") for p, u in NS.items()}
    root = ET.Element(q["ssd"]("SystemStructureDescription"), version="1.0", name=name)
    system = ET.SubElement(root, q["ssd"]("System"), name=name,
                           description="solver FMU -> sensor FMU -> estimator FMU (pressure only)")
    elements = ET.SubElement(system, q["ssd"]("Elements"))
    linked = {(a, b) for a, b, _, _ in connections()} | {(c, d) for _, _, c, d in connections()}
    used_units = set()
    for unit in COMPONENTS:
        md = read_model_description(str(fmus[unit]))
        by_name = {v.name: v for v in md.modelVariables}
        comp = ET.SubElement(elements, q["ssd"]("Component"), name=unit, source=f"resources/{SOURCES[unit]}",
                             type="application/x-fmu-sharedlibrary")
        conns = ET.SubElement(comp, q["ssd"]("Connectors"))
        names = sorted((n for (u, n) in linked if u == unit), key=lambda n: by_name[n].valueReference)
        for n in names + OUTPUTS[unit]:
            v = by_name[n]
            c = ET.SubElement(conns, q["ssd"]("Connector"), name=n, kind=v.causality)
            _type_element(c, v.type, unit=v.unit if v.type == "Real" else None)
            used_units.add(v.unit or "1")
        bindings = ET.SubElement(comp, q["ssd"]("ParameterBindings"))
        values = ET.SubElement(ET.SubElement(bindings, q["ssd"]("ParameterBinding")), q["ssd"]("ParameterValues"))
        pset = ET.SubElement(values, q["ssv"]("ParameterSet"), version="1.0", name="fig5")
        plist = ET.SubElement(pset, q["ssv"]("Parameters"))
        for k, val in params[unit].items():
            p = ET.SubElement(plist, q["ssv"]("Parameter"), name=k)
            typ = by_name[k].type
            _type_element(p, typ, float(val) if typ == "Real" else (bool(val) if typ == "Boolean" else int(val)),
                          ns="ssv")
    cs = ET.SubElement(system, q["ssd"]("Connections"))
    for a, b, c, d in connections():
        ET.SubElement(cs, q["ssd"]("Connection"), startElement=a, startConnector=b, endElement=c, endConnector=d)
    units = ET.SubElement(root, q["ssd"]("Units"))
    for u in sorted(used_units):
        ET.SubElement(ET.SubElement(units, q["ssc"]("Unit"), name=u), q["ssc"]("BaseUnit"), UNITS.get(u, {}))
    ET.SubElement(root, q["ssd"]("DefaultExperiment"), startTime="0.0", stopTime=repr(float(stop_time)))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def card_of(estimator_fmu: Path) -> tuple[dict, float]:
    """(card_summary, model_dt) of an estimator FMU that bundles its model (through FMI)."""
    from latentgust_contract.card import CardSummary

    from .fmi import FMU

    with FMU(estimator_fmu, "card") as e:
        e.initialize({"ensemble_size": 2})
        return CardSummary.from_json(e.string("card_summary")), float(e.real(["model_dt"])[0])


def build_ssp(out: Path, fmus: dict[str, Path], case) -> Path:
    """Write ``out`` (e.g. ``build/LatentGust.ssp``) for ``case`` with the FMUs ``fmus``
    ({'solver', 'sensor', 'estimator'}; the estimator must bundle its model)."""
    import os

    with zipfile.ZipFile(fmus["estimator"]) as z:
        if "resources/model/card.json" not in z.namelist():
            raise SSPError(f"{fmus['estimator']}: the SSP needs an estimator FMU that bundles its model "
                             "(fmpy.ssp cannot set the String model_path); build it with --model")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(f".{out.name}.{os.getpid()}.part")
    card, h = card_of(fmus["estimator"])
    ssd = system_structure(fmus, parameter_set(case, card, h, fmus), case.t_final)
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        for unit in COMPONENTS:
            z.write(fmus[unit], f"resources/{SOURCES[unit]}")
    os.replace(part, out)
    return out


def _prefixed_parameter_set(ssp: Path):
    """The SSD's per-component parameter sets as one fmpy ParameterSet with 'component.variable' names."""
    from fmpy.ssp.ssd import ParameterSet, find_components, read_ssd

    merged = ParameterSet(name="fig5")
    for comp in find_components(read_ssd(str(ssp)).system):
        for binding in comp.parameterBindings:
            for ps in binding.parameterValues:
                for p in ps.parameters:
                    p.name = f"{comp.name}.{p.name}"
                    merged.parameters.append(p)
    return merged


def simulate_fmpy(ssp: Path, h: float, n_steps: int) -> dict[str, np.ndarray]:
    """``fmpy.ssp.simulate_ssp`` over ``n_steps`` of ``h``: {'unit.variable': (n_steps,) values after
    each step} (fmpy stamps them with the step's start time; here row k is the value at t_{k+1})."""
    from fmpy.ssp.simulation import simulate_ssp

    res = simulate_ssp(str(ssp), stop_time=(n_steps - 0.5) * h, step_size=h, parameter_set=_prefixed_parameter_set(ssp))
    if len(res) != n_steps:
        raise RuntimeError(f"fmpy.ssp made {len(res)} steps, expected {n_steps}")
    return {n: np.asarray(res[n], float) for n in res.dtype.names if n != "time"}


def simulate_libcosim(ssp: Path, h: float, n_steps: int, first: str = "initial") -> dict[str, np.ndarray]:
    """libcosimpy on ``ssp`` (the archive, or an unpacked folder's ``SystemStructure.ssd``), fixed
    step ``h``: the same keys and rows as :func:`simulate_fmpy`. ``first`` 'initial' (libcosim's
    own: the units' initial outputs feed the first step) or 'zeros' (the connected inputs are held
    at 0 for the first step through an override manipulator: fmpy.ssp's start)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    if first not in FIRST_INPUTS.values():
        raise ValueError(f"first = {first!r}: expected one of {sorted(FIRST_INPUTS.values())}")
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(h * 1e9)))
    slaves = {s.name.decode(): s.index for s in ex.slave_infos()}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    held = {}
    if first == "zeros":
        manip = CosimManipulator.create_override()
        ex.add_manipulator(manip)
        for _, _, u, n in connections():
            held.setdefault(u, []).append(n)
    want = {u: [n for (a, n, _, _) in connections() if a == u] + OUTPUTS[u] for u in COMPONENTS}
    refs = {u: {v.name.decode(): v.reference for v in ex.slave_variables(slaves[u])} for u in COMPONENTS}
    rows: dict[str, list] = {f"{u}.{n}": [] for u in COMPONENTS for n in want[u]}
    for u, names in held.items():
        manip.slave_real_values(slaves[u], [refs[u][n] for n in names], [0.0] * len(names))
    for k in range(n_steps):
        if not ex.step():
            raise RuntimeError("libcosim: step failed (see the FMU log above)")
        if k == 0:
            for u, names in held.items():
                manip.reset_variables(slaves[u], CosimVariableType.REAL, [refs[u][n] for n in names])
        for u in COMPONENTS:
            vals = obs.last_real_values(slaves[u], [refs[u][n] for n in want[u]])
            for n, v in zip(want[u], vals, strict=True):
                rows[f"{u}.{n}"].append(v)
    return {k: np.asarray(v, float) for k, v in rows.items()}
