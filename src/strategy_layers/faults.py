"""Fault injection: named, scheduled faults for bringup.py and evaluate.py (no ROS here).

Spec grammar (``--fault``, repeatable)::

    kill:<schema>@<t>        the schema node dies at trial time t [s] (its process in
                             per-node/per-layer hosting, the node itself in single hosting)
    blind:camera@<t>         the camera publishes black images from t on
    stuck:ir_<i>@<t>         IR sensor i repeats its last value from t on
    noise:ir@<t>:x<k>        IR noise multiplied by k from t on (also noise:camera)

``t`` is simulated seconds since the trial start (an optional trailing ``s`` is allowed).
:func:`parse` checks the syntax, :func:`validate` the names against the run's graphs;
both raise :class:`FaultSpecError` with a one-line message that lists the valid names.

:class:`FaultInjector` carries a list of faults out on a running session: it gives the
sensor faults to the simulator (``khepera_sim.faults``) and kills schema nodes from the
simulator's ``on_tick_start`` hook, i.e. before the first tick at or after ``t`` is
sensed, so the kill lands on a tick boundary. On every reset killed nodes are revived
(each trial starts healthy and fails again at ``t``).
"""
from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass

KINDS = ("kill", "blind", "stuck", "noise")
SENSOR_KINDS = ("blind", "stuck", "noise")
N_IR = 6

_SPEC = re.compile(r"^(?P<kind>[a-z]+):(?P<target>[A-Za-z0-9_/]+)@(?P<at>[^:@]+?)s?(?::x(?P<factor>[^:@]+))?$")
USAGE = "kill:<schema>@<t>, blind:camera@<t>, stuck:ir_<i>@<t>, noise:ir@<t>:x<factor> (t in sim seconds)"


class FaultSpecError(ValueError):
    """A malformed or unknown fault spec; the message is one line for the user."""


@dataclass(frozen=True)
class Fault:
    kind: str
    target: str
    at: float
    factor: float = 1.0

    @property
    def spec(self) -> str:
        """The canonical spec text (round-trips through :func:`parse`)."""
        text = f"{self.kind}:{self.target}@{self.at:g}"
        return text + (f":x{self.factor:g}" if self.kind == "noise" else "")

    def to_dict(self) -> dict:
        return {"spec": self.spec, "kind": self.kind, "target": self.target, "at": self.at,
                "factor": self.factor}


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultSpecError(f"fault {spec!r}: {what} {text!r} is not a number; expected {USAGE}") from None
    if not math.isfinite(value) or value < 0:
        raise FaultSpecError(f"fault {spec!r}: {what} must be a finite number >= 0, got {text!r}")
    return value


def sensor_names(kind: str) -> list[str]:
    """Valid targets of a sensor fault kind."""
    if kind == "blind":
        return ["camera"]
    if kind == "stuck":
        return [f"ir_{i}" for i in range(N_IR)]
    return ["ir", "camera"]


def parse(spec: str) -> Fault:
    """One fault from its spec text; FaultSpecError if malformed (names of schemas unchecked)."""
    text = spec.strip()
    m = _SPEC.match(text)
    if not m:
        raise FaultSpecError(f"fault {spec!r}: malformed; expected {USAGE}")
    kind, target = m["kind"], m["target"]
    if kind not in KINDS:
        raise FaultSpecError(f"fault {spec!r}: unknown kind {kind!r}; valid: {', '.join(KINDS)}")
    at = _number(m["at"], "time", spec)
    factor = 1.0
    if kind == "noise":
        if m["factor"] is None:
            raise FaultSpecError(f"fault {spec!r}: noise needs a factor, e.g. noise:ir@0:x3")
        factor = _number(m["factor"], "factor", spec)
    elif m["factor"] is not None:
        raise FaultSpecError(f"fault {spec!r}: only noise faults take a factor (:x<k>)")
    if kind in SENSOR_KINDS and target not in sensor_names(kind):
        raise FaultSpecError(f"fault {spec!r}: unknown sensor {target!r} for {kind}; "
                             f"valid: {', '.join(sensor_names(kind))}")
    return Fault(kind, target, at, factor)


def parse_all(specs) -> list[Fault]:
    """Every spec of a repeated --fault flag, in order."""
    return [parse(s) for s in (specs or [])]


def schema_names(graphs) -> list[str]:
    """The schema names a kill fault may name (those of every robot's graph)."""
    return sorted({name for g in graphs for name in g.schemas})


def validate(faults, graphs) -> list[Fault]:
    """Refuse kill faults naming a schema that is not in the run's graphs."""
    names = schema_names(graphs)
    for f in faults:
        if f.kind == "kill":
            schema = f.target.split("/")[-1]
            robots = {g.robot for g in graphs}
            if "/" in f.target and f.target.split("/")[0] not in robots:
                raise FaultSpecError(f"fault {f.spec!r}: unknown robot {f.target.split('/')[0]!r}; "
                                     f"valid: {', '.join(sorted(robots))}")
            if schema not in names:
                raise FaultSpecError(f"fault {f.spec!r}: unknown schema {schema!r}; valid: {', '.join(names)}")
    return list(faults)


def kill_targets(faults, graphs) -> list[tuple[str, str]]:
    """(robot, schema) pairs that some kill fault names (``schema`` = every robot having it)."""
    out = []
    for f in faults:
        if f.kind != "kill":
            continue
        robot, _, schema = f.target.rpartition("/")
        for g in graphs:
            if (not robot or g.robot == robot) and schema in g.schemas and (g.robot, schema) not in out:
                out.append((g.robot, schema))
    return out


def sensor_faults(faults) -> list:
    """The simulator-side faults as khepera_sim.faults.SensorFault objects."""
    from khepera_sim.faults import SensorFault
    return [SensorFault(f.kind, f.target, f.at, f.factor) for f in faults if f.kind in SENSOR_KINDS]


class FaultInjector:
    """Carries ``faults`` out on a running session (its ``host`` and simulator ``sim``)."""

    def __init__(self, faults, graphs, host, sim, log=None):
        from khepera_sim.faults import SensorFaults
        self.faults = list(faults)
        self.graphs = graphs
        self.host = host
        self.sim = sim
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        sensor = sensor_faults(self.faults)
        if sensor:
            sim.world.faults = SensorFaults(sensor, n_ir=len(sim.world.ir.angles))
        self._kills = sorted(((f.at, robot, schema) for f in self.faults if f.kind == "kill"
                              for robot, schema in kill_targets([f], graphs)))
        self.killed: list[tuple[str, str]] = []
        self.events: list[dict] = []
        self._trial_key = None
        if self._kills:
            sim.on_tick_start.append(self._on_tick_start)

    def _on_tick_start(self, world) -> None:
        key = (world.seed, world.start_tick)
        if key != self._trial_key:
            self._trial_key = key
            self._next = 0
        while self._next < len(self._kills) and world.time >= self._kills[self._next][0] - 1e-9:
            at, robot, schema = self._kills[self._next]
            self._next += 1
            if (robot, schema) in self.killed:
                continue
            self.host.kill(robot, schema)
            self.killed.append((robot, schema))
            self.events.append({"time": world.time, "tick": world.tick, "kill": f"{robot}/{schema}"})
            self.log(f"fault: killed {robot}/{schema} at t={world.time:.3f} s (tick {world.tick})")

    def revive(self) -> None:
        """Bring every killed node back (before a reset: each trial starts healthy)."""
        for robot, schema in self.killed:
            self.host.revive(robot, schema)
        self.killed = []
        self.events = []

    def summary(self) -> list[dict]:
        """The --summary JSON's "faults" list."""
        out = []
        for f in self.faults:
            entry = f.to_dict()
            if f.kind == "kill":
                entry["killed_at"] = [e for e in self.events if e["kill"].split("/")[-1] == f.target.split("/")[-1]]
            out.append(entry)
        return out
