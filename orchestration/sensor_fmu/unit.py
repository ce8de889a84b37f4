"""The master's side of the sensor FMU: :class:`SensorUnit` reads the pressure like
:class:`orchestration.sensors.SensorModel` (``read(cp, rng)``, ``n_sensors``), but through the
native unit's FMI calls — set ``Cp_true``, ``doStep`` at its own clock, get ``Cp``. The generator
argument is ignored: the unit draws from its Philox counter (``seed``, step index)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

N = 11
CP_TRUE = [f"Cp_true[{i}]" for i in range(1, N + 1)]
CP = [f"Cp[{i}]" for i in range(1, N + 1)]


def sensor_parameters(case, card) -> dict:
    """The sensor FMU's start values for ``case`` (noise in the card's normalised Cp units, the card's
    per-sensor std; none without ``case.sensor_noise``)."""
    cp_std = card.cp_std if hasattr(card, "cp_std") else card["cp_std"]
    return {"noise_variance": float(case.noise_variance) if case.sensor_noise else 0.0,
            "bias": float(case.sensor_bias), "dropout": float(case.dropout), "seed": int(case.sensor_seed),
            **{f"cp_std[{i}]": float(s) for i, s in enumerate(cp_std, 1)}}


class SensorUnit:
    """One instance of ``LatentGustSensor.fmu``, initialised for ``case``; steps ``h`` per read."""

    n_sensors = N

    def __init__(self, path: str | Path, case, card, h: float):
        from ..fmi import FMU

        self.fmu = FMU(path, "sensor")
        self.h, self.t = float(h), 0.0
        try:
            self.fmu.initialize(sensor_parameters(case, card))
        except BaseException:
            self.fmu.close()
            raise
        self._in, self._out = self.fmu.vr(CP_TRUE), self.fmu.vr(CP)

    def generator(self) -> None:
        """No generator: the unit's draws are its own (Philox counter); ``read`` ignores ``rng``."""
        return None

    def read(self, cp: np.ndarray, rng=None) -> np.ndarray:
        """One reading of the (11,) true Cp: the unit samples it in a doStep of ``h``."""
        self.fmu.call("setReal", self._in, [float(v) for v in cp])
        self.fmu.do_step(self.t, self.h)
        self.t += self.h
        return np.asarray(self.fmu.call("getReal", self._out), float)

    def close(self) -> None:
        self.fmu.close()
