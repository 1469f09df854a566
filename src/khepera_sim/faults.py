"""Sensor faults injected into the simulated readings (issue 7: graceful degradation).

A :class:`SensorFaults` is attached to a :class:`~khepera_sim.world.World` as
``world.faults``; ``World.sense`` calls :meth:`SensorFaults.scale_noise` on the tick's
standard-normal draws and :meth:`SensorFaults.apply` on the finished readings. Each fault
starts at a trial time (simulated seconds since the reset) and lasts to the trial's end;
every reset starts fault-free until the fault's time comes again.

Kinds (``SensorFault(kind, sensor, at, factor)``):

- ``blind``  sensor ``camera``: black images (all pixels 0) from ``at`` on.
- ``stuck``  sensor ``ir_<i>``: that IR sensor repeats its last reading before ``at``
  (a fault from t = 0 repeats the first reading of the trial).
- ``noise``  sensor ``ir`` or ``camera``: the noise of that sensor multiplied by ``factor``
  (the same seeded draws, scaled: a run stays reproducible).

The noise draws are taken exactly as without faults, so a fault changes nothing before
its time: a faulty trial and a fault-free trial with the same seed agree up to ``at``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

KINDS = ("blind", "stuck", "noise")


class FaultError(ValueError):
    """A sensor fault that the simulator cannot apply (message lists the valid names)."""


@dataclass(frozen=True)
class SensorFault:
    kind: str          # blind | stuck | noise
    sensor: str        # camera | ir_<i> | ir
    at: float = 0.0    # trial time [s] from which the fault is active
    factor: float = 1.0


def valid_sensors(kind: str, n_ir: int = 6) -> list[str]:
    """The sensor names a fault kind accepts."""
    if kind == "blind":
        return ["camera"]
    if kind == "stuck":
        return [f"ir_{i}" for i in range(n_ir)]
    if kind == "noise":
        return ["ir", "camera"]
    raise FaultError(f"unknown sensor fault kind {kind!r}; valid: {', '.join(KINDS)}")


def check(fault: SensorFault, n_ir: int = 6) -> SensorFault:
    """Raise FaultError unless the fault names a valid kind, sensor, time and factor."""
    names = valid_sensors(fault.kind, n_ir)
    if fault.sensor not in names:
        raise FaultError(f"{fault.kind}: unknown sensor {fault.sensor!r}; valid: {', '.join(names)}")
    if not (np.isfinite(fault.at) and fault.at >= 0):
        raise FaultError(f"{fault.kind}:{fault.sensor}: time must be a finite number >= 0, got {fault.at!r}")
    if not (np.isfinite(fault.factor) and fault.factor >= 0):
        raise FaultError(f"{fault.kind}:{fault.sensor}: factor must be a finite number >= 0, got {fault.factor!r}")
    return fault


class SensorFaults:
    """The active sensor faults of a world (applies to every robot)."""

    def __init__(self, faults, n_ir: int = 6):
        self.faults = [check(f, n_ir) for f in faults]
        self._trial = None
        self._stuck: dict = {}     # (robot, index) -> (value, range, distance) held

    def _new_trial(self, world) -> None:
        key = (world.seed, world.start_tick)
        if key != self._trial:
            self._trial = key
            self._stuck = {}

    @staticmethod
    def _active(fault: SensorFault, world) -> bool:
        return world.time >= fault.at - 1e-9

    def scale_noise(self, world, ir_noise: np.ndarray, cam_noise: np.ndarray):
        """(ir_noise, cam_noise) with the active noise faults applied (new arrays if changed)."""
        for f in self.faults:
            if f.kind == "noise" and self._active(f, world):
                if f.sensor == "ir":
                    ir_noise = ir_noise * f.factor
                else:
                    cam_noise = cam_noise * f.factor
        return ir_noise, cam_noise

    def apply(self, world, readings: dict) -> dict:
        """Readings {robot: Reading} with blind and stuck faults applied."""
        self._new_trial(world)
        out = {}
        for name, r in readings.items():
            changes = {}
            for f in self.faults:
                if f.kind == "blind" and self._active(f, world):
                    changes["image"] = np.zeros_like(r.image)
                elif f.kind == "stuck":
                    i = int(f.sensor.split("_", 1)[1])
                    key = (name, i)
                    if not self._active(f, world) or key not in self._stuck:
                        # Remember the latest healthy value (the one repeated once stuck).
                        self._stuck[key] = (float(r.ir_value[i]), float(r.ir_range[i]), float(r.ir_distance[i]))
                    if self._active(f, world):
                        for field, value in zip(("ir_value", "ir_range", "ir_distance"), self._stuck[key]):
                            arr = changes.get(field)
                            if arr is None:
                                arr = changes[field] = np.array(getattr(r, field), dtype=float)
                            arr[i] = value
            out[name] = replace(r, **changes) if changes else r
        return out
