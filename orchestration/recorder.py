"""MCAP recording of a co-simulation (``mcap`` writer, JSON messages with JSON schemas).

Log and publish times are the **simulated** time in nanoseconds from a fixed epoch (t = 0 ↦ 0 ns),
so two recordings of one case line up in Foxglove. Channels:

=====================  =========================  ================================================
topic                  schema                     content
=====================  =========================  ================================================
/truth/loads           latentgust.Loads           C_L, C_D, alpha, alpha_dot (solver FMU)
/truth/cp              latentgust.Pressure        Cp[1..11] (solver FMU)
/sensors/cp            latentgust.Pressure        readings (sensor model; null = dropped)
/estimate/loads        latentgust.LoadsEstimate   per quantity: mean, std, lower/upper = mean ∓ 2σ
/estimate/cp           latentgust.PressureEstimate Cp mean and std
/estimate/health       latentgust.Health          innovation_rms, spread, n_assimilated, n_rejected, ensemble_status,
                                                    recoveries
/truth/vorticity       foxglove.Grid              crop, float32, every ``field_every`` steps
/estimate/vorticity    foxglove.Grid              decoded mean vorticity, same times
/truth/slices          latentgust.Slices          solver vorticity on the slices (runs with slices)
/sensors/slices        latentgust.Slices          their readings (null = dropped)
/sensors/piv           foxglove.Grid              the PIV field the estimator assimilated: noise,
                                                  NaN on the body and its shadow (runs with PIV)
=====================  =========================  ================================================

``/estimate/health`` also carries ``n_assimilated``, the observations the analysis used (Cp sensors
plus slice or PIV nodes).

A metadata record ``latentgust`` holds the case, the model-card digest and summary, the
software versions and the wall-clock start time. The file is written under a temporary name
and renamed when complete.
"""

from __future__ import annotations

import base64
import json
import os
import platform
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from latentgust_contract.signals import HEALTH_COUNTS
from solver_fmu.files import temporary_sibling

_NUM = {"type": "number"}
_EST = {"type": "object", "properties": {k: _NUM for k in ("mean", "std", "lower", "upper")}}
SCHEMAS = {
    "latentgust.Loads": {"type": "object", "properties": {"t": _NUM, "C_L": _NUM, "C_D": _NUM, "alpha": _NUM,
                                                          "alpha_dot": _NUM}},
    "latentgust.Pressure": {"type": "object", "properties": {  # null: a missing reading
        "t": _NUM, "Cp": {"type": "array", "items": {"type": ["number", "null"]}}}},
    "latentgust.LoadsEstimate": {"type": "object", "properties": {"t": _NUM, **{q: _EST for q in
                                                                                ("C_L", "C_D", "alpha", "alpha_dot")}}},
    "latentgust.PressureEstimate": {"type": "object", "properties": {"t": _NUM, "mean": {"type": "array"},
                                                                     "std": {"type": "array"}}},
    "latentgust.Health": {"type": "object", "properties": {"t": _NUM, "innovation_rms": {"type": ["number", "null"]},
                                                           "spread": _NUM,
                                                           **{h: {"type": "integer"} for h in HEALTH_COUNTS}}},
    # vorticity on vertical slices: x of each slice, y of its nodes (the crop's rows), values[slice][node]
    "latentgust.Slices": {"type": "object", "properties": {
        "t": _NUM, "x": {"type": "array", "items": _NUM}, "y": {"type": "array", "items": _NUM},
        "values": {"type": "array", "items": {"type": "array", "items": {"type": ["number", "null"]}}}}},
    # Foxglove's well-known Grid schema (the fields this recorder fills)
    "foxglove.Grid": {"type": "object", "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "pose": {"type": "object"}, "column_count": {"type": "integer"},
        "cell_size": {"type": "object", "properties": {"x": _NUM, "y": _NUM}},
        "row_stride": {"type": "integer"}, "cell_stride": {"type": "integer"},
        "fields": {"type": "array"}, "data": {"type": "string", "contentEncoding": "base64"}}},
}
TOPICS = {"/truth/loads": "latentgust.Loads", "/truth/cp": "latentgust.Pressure", "/sensors/cp": "latentgust.Pressure",
          "/estimate/loads": "latentgust.LoadsEstimate", "/estimate/cp": "latentgust.PressureEstimate",
          "/estimate/health": "latentgust.Health", "/truth/vorticity": "foxglove.Grid",
          "/estimate/vorticity": "foxglove.Grid"}
#: registered only when the run has slices / PIV
SLICE_TOPICS = {"/truth/slices": "latentgust.Slices", "/sensors/slices": "latentgust.Slices"}
PIV_TOPICS = {"/sensors/piv": "foxglove.Grid"}
LOADS = ("C_L", "C_D", "alpha", "alpha_dot")


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("latentgust")
    except PackageNotFoundError:
        return "unknown"


def sim_ns(t: float) -> int:
    return int(round(t * 1e9))


class McapRecorder:
    """Write one run to ``path`` (``begin`` → ``step`` per communication point → ``end``)."""

    def __init__(self, path: str | Path, dx: float | None = None):
        self.path = Path(path)
        self.dx = dx
        self._writer = None

    def begin(self, meta: dict) -> None:
        from mcap.writer import Writer

        __version__ = software_version()

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = temporary_sibling(self.path)
        self._f = open(self._tmp, "wb")
        w = self._writer = Writer(self._f)
        w.start(profile="", library=f"latentgust {__version__}")
        schema_ids = {name: w.register_schema(name=name, encoding="jsonschema", data=json.dumps(s).encode())
                      for name, s in SCHEMAS.items()}
        self._slice_x = [float(x) for x in meta.get("slice_x", ())]
        self._slice_y = [float(y) for y in meta["card"].get("crop_y", ())]
        topics = {**TOPICS, **(SLICE_TOPICS if self._slice_x else {}),
                  **(PIV_TOPICS if meta.get("piv", "none") != "none" else {})}
        self._ch = {topic: w.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[s])
                    for topic, s in topics.items()}
        self._crop = meta["card"]["crop"]
        self.dx = self.dx or meta["card"]["dx"]
        versions = {"latentgust": __version__, "python": platform.python_version()}
        for mod in ("numpy", "fmpy", "mcap"):
            try:
                versions[mod] = __import__(mod).__version__
            except (ImportError, AttributeError):
                pass
        w.add_metadata("latentgust", {"case": json.dumps(meta["case"]), "card_digest": meta["card_digest"],
                                      "card": json.dumps(meta["card"]), "dt": repr(meta["dt"]),
                                      "versions": json.dumps(versions),
                                      "wall_clock_start": datetime.now(UTC).isoformat(timespec="seconds"),
                                      "time_base": "log_time = simulated time in ns (t = 0 -> 0)"})
        self._seq = 0

    def _put(self, topic: str, t: float, msg: dict) -> None:
        ns = sim_ns(t)
        self._writer.add_message(self._ch[topic], log_time=ns, publish_time=ns, sequence=self._seq,
                                 data=json.dumps(msg, allow_nan=False).encode())
        self._seq += 1

    def _grid(self, t: float, field: np.ndarray) -> dict:
        ns = sim_ns(t)
        a = np.ascontiguousarray(field, dtype="<f4")
        return {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9}, "frame_id": "inertial",
                "pose": {"position": {"x": self._crop[0], "y": self._crop[2], "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                "column_count": int(a.shape[1]), "cell_size": {"x": self.dx, "y": self.dx},
                "row_stride": int(a.shape[1] * 4), "cell_stride": 4,
                "fields": [{"name": "vorticity", "offset": 0, "type": 7}],  # 7 = FLOAT32
                "data": base64.b64encode(a.tobytes()).decode()}

    def _slices(self, t: float, values: np.ndarray) -> dict:
        return {"t": t, "x": self._slice_x, "y": self._slice_y,
                "values": [[_num(v) for v in column] for column in np.asarray(values, float)]}

    def step(self, t: float, truth: dict, reading: np.ndarray, est: dict, fields=None, slices=None,
             piv: np.ndarray | None = None) -> None:
        """One communication point. ``fields``: (true crop, estimated crop or None) on snapshot steps;
        ``slices``: (truth, reading), each (slices, nodes), when the run has slices; ``piv``: the
        PIV field assimilated at this step."""
        self._put("/truth/loads", t, {"t": t, **{q: float(truth[q]) for q in LOADS}})
        self._put("/truth/cp", t, {"t": t, "Cp": [_num(v) for v in truth["Cp"]]})  # null: missing (a recording)
        if np.isfinite(reading).any() or t > 0:
            self._put("/sensors/cp", t, {"t": t, "Cp": [_num(v) for v in reading]})
        self._put("/estimate/loads", t, {"t": t, **{q: {"mean": est[f"{q}_mean"], "std": est[f"{q}_std"],
                                                        "lower": est[f"{q}_mean"] - 2 * est[f"{q}_std"],
                                                        "upper": est[f"{q}_mean"] + 2 * est[f"{q}_std"]}
                                                    for q in LOADS}})
        self._put("/estimate/cp", t, {"t": t, "mean": [float(v) for v in est["Cp_mean"]],
                                      "std": [float(v) for v in est["Cp_std"]]})
        self._put("/estimate/health", t, {"t": t, "innovation_rms": _num(est["innovation_rms"]),
                                          "spread": float(est["spread"]),
                                          **{h: int(est[h]) for h in HEALTH_COUNTS if h in est}})
        if slices is not None and self._slice_x:
            self._put("/truth/slices", t, self._slices(t, slices[0]))
            if t > 0:  # no reading before the first step, as for the Cp
                self._put("/sensors/slices", t, self._slices(t, slices[1]))
        if piv is not None:
            self._put("/sensors/piv", t, self._grid(t, piv))
        if fields is not None:
            true, estimated = fields
            self._put("/truth/vorticity", t, self._grid(t, true))
            if estimated is not None:
                self._put("/estimate/vorticity", t, self._grid(t, estimated))

    def end(self) -> None:
        """Finish the file and move it into place."""
        if self._writer is None:
            return
        self._writer.finish()
        self._f.close()
        os.replace(self._tmp, self.path)
        self._writer = None

    def abort(self) -> None:
        """Drop the partial file (a failed run leaves nothing half-written)."""
        if self._writer is None:
            return
        self._f.close()
        self._tmp.unlink(missing_ok=True)
        self._writer = None
