"""One FMU base for both units (pythonfmu 0.7): the FMI 2 co-simulation state machine, one guard,
and the variables registered from a signal table — as the Modelica Reference-FMUs do for all
their models. An adapter subclasses :class:`ContractSlave`, names its ``signals`` and ``package``,
and supplies only the hooks:

* ``setup()`` — fill ``self.values`` (every non-parameter signal: a scalar, or an array/list
  indexed 0-based like its ``dims``) before registration; constants must hold their value here;
* ``initialise()`` — at fmi2ExitInitializationMode, from the parameters ``self.p``;
* ``step(t, h)`` — one fmi2DoStep, reading the inputs and writing the outputs in ``self.values``.

A hook raises :class:`Refused` for a call it refuses (logged as fmi2Error, the state is kept) and
any other exception for a failure (logged as fmi2Error; the state becomes 'failed': only
fmi2Terminate and fmi2FreeInstance remain). Nothing raises through pythonfmu: pythonfmu 0.7 turns an
exception into fmi2Fatal and its exception path corrupts reference counts (a later garbage
collection crashed the host); the status shim of the build (``orchestration/fmubuild/fmi2_shim.c``)
returns fmi2Error for a call that logged one. The only module of the contract that imports
something outside the standard library (pythonfmu, which every FMU carries).
"""

from __future__ import annotations

import traceback

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from .signals import CALCULATED, CONSTANT, INPUT, LOCAL, OUTPUT, PARAMETER, Signal

#: the FMU's states
INSTANTIATED, INITIALISING, STEPPING, TERMINATED, FAILED = ("instantiated", "initialisation mode", "step mode",
                                                          "terminated", "failed")
#: FMI call → (states it is allowed in, the state it leads to, what the message says is expected)
TRANSITIONS = {
    "fmi2EnterInitializationMode": ((INSTANTIATED,), INITIALISING, "'instantiated'"),
    "fmi2ExitInitializationMode": ((INITIALISING,), STEPPING, "initialisation mode"),
    "fmi2DoStep": ((STEPPING,), STEPPING, "step mode (after fmi2ExitInitializationMode, before fmi2Terminate)"),
    "fmi2SetParameter": ((INSTANTIATED, INITIALISING), None, "before fmi2ExitInitializationMode"),
}
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class Refused(Exception):
    """A hook refuses this call (bad input or step): fmi2Error with the message, state unchanged."""


def _index(signal: Signal):
    """(element name, 0-based index tuple) of every element of ``signal``."""
    if not signal.dims:
        return [(signal.name, ())]
    if len(signal.dims) == 1:
        return [(n, (k,)) for k, n in enumerate(signal.names)]
    nj, ni = signal.dims
    return [(n, (k // ni, k % ni)) for k, n in enumerate(signal.names)]


class ContractSlave(Fmi2Slave):
    """FMI 2 slave whose variables are the rows of ``signals``; see the module docstring."""

    signals: tuple[Signal, ...] = ()
    package = ""  # errors of this package (and of the contract) are named: no traceback in the log
    units: dict[str, str] = {}

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls.units = {}  # unit of every variable (the build writes them into modelDescription.xml)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._state = INSTANTIATED
        self.p = {s.name: list(s.default) if s.dims else s.default for s in self.signals if s.causality == PARAMETER}
        self.values: dict = {}
        self.setup()
        for s in self.signals:
            self._register(s)

    # -- hooks ------------------------------------------------------------------------------
    def setup(self) -> None:
        """Fill ``self.values`` for every non-parameter signal."""

    def initialise(self) -> None:
        raise NotImplementedError

    def step(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    # -- registration -----------------------------------------------------------------------
    def _register(self, s: Signal) -> None:
        var = _TYPES[s.type]
        causality, variability = Fmi2Causality[s.causality], Fmi2Variability[s.variability]
        for name, idx in _index(s):
            desc = s.element_description(tuple(k + 1 for k in idx))
            if s.causality == PARAMETER:
                v = var(name, causality=causality, variability=variability, description=desc,
                        getter=lambda s=s, idx=idx: self._get(self.p, s.name, idx),
                        setter=lambda v, s=s, idx=idx: self._set_parameter(s.name, idx, v))
            elif s.causality == INPUT:
                v = var(name, causality=causality, start=s.default, description=desc,
                        getter=lambda s=s, idx=idx: self._get(self.values, s.name, idx),
                        setter=lambda v, s=s, idx=idx: self._set_input(s, idx, v))
            elif s.causality == OUTPUT:
                v = var(name, causality=causality, variability=variability, initial=Fmi2Initial.exact,
                        start=s.default, description=desc,
                        getter=lambda s=s, idx=idx: self._get(self.values, s.name, idx))
            elif s.causality == CALCULATED:
                v = var(name, causality=causality, variability=variability, initial=Fmi2Initial.calculated,
                        description=desc, getter=lambda s=s, idx=idx: self._get(self.values, s.name, idx))
            elif s.causality == LOCAL and s.variability == CONSTANT:
                start = self._get(self.values, s.name, idx)
                v = var(name, causality=causality, variability=variability, initial=Fmi2Initial.exact, start=start,
                        description=desc, getter=lambda start=start: start)
            else:
                raise ValueError(f"signal {s.name}: causality {s.causality} / {s.variability} is not supported")
            self.register_variable(v, nested=False)
            type(self).units[name] = s.unit

    @staticmethod
    def _get(store: dict, name: str, idx: tuple):
        v = store[name]
        for k in idx:
            v = v[k]
        return v

    def _set_parameter(self, name: str, idx: tuple, value) -> None:
        if not self.allowed("fmi2SetParameter", f"parameter {name!r} is fixed: it can be set only before "
                            f"fmi2ExitInitializationMode (state: {self._state}); value {value!r} ignored"):
            return
        if idx:
            self.p[name][idx[0]] = value
        else:
            self.p[name] = value

    def _set_input(self, s: Signal, idx: tuple, value) -> None:
        store = self.values[s.name]
        v = float(value) if s.type == "Real" else value
        if not idx:
            self.values[s.name] = v
        elif len(idx) == 1:
            store[idx[0]] = v
        else:
            store[idx[0]][idx[1]] = v  # list of lists; numpy arrays take [j][i] too

    # -- the guard --------------------------------------------------------------------------
    def allowed(self, call: str, message: str | None = None) -> bool:
        """True if ``call`` is allowed in the current state; else log fmi2Error naming the call and
        the state (or ``message``) and return False."""
        states, _, expected = TRANSITIONS[call]
        if self._state in states:
            return True
        self.error(message or f"{call} in state {self._state!r}: expected {expected}")
        return False

    def error(self, msg: str) -> bool:
        self.log(msg, Fmi2Status.error)
        return False

    def _run(self, call: str, hook, *args) -> bool:
        """Guard ``call``, run ``hook``, move to the call's next state; False on a refusal or failure."""
        if not self.allowed(call):
            return False
        try:
            hook(*args)
        except Refused as err:
            return self.error(str(err))
        except Exception as err:  # noqa: BLE001 — never raise through pythonfmu (see the module docstring)
            self._state = FAILED
            named = type(err).__module__.startswith((self.package or "-", "latentgust_contract"))
            detail = "" if named else "\n" + traceback.format_exc()
            return self.error(f"{type(err).__name__}: {err}{detail}")
        self._state = TRANSITIONS[call][1]
        return True

    # -- FMI calls --------------------------------------------------------------------------
    def enter_initialization_mode(self):
        self._run("fmi2EnterInitializationMode", lambda: None)

    def exit_initialization_mode(self):
        self._run("fmi2ExitInitializationMode", self.initialise)

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._run("fmi2DoStep", self.step, current_time, step_size)

    def terminate(self):
        self._state = TERMINATED
