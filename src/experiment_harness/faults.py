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
sensed, so the kill lands on a tick boundary. Once the node is gone (its process reaped
by the supervisor) the death is announced with that tick on ``/sim/dead`` (latched), and
the other schema nodes count it as not firing from that tick on: no wall-clock timeout
decides when (a killed actuator: the simulator takes a zero command at once). On every
reset killed nodes are revived (each trial starts healthy and fails again at ``t``).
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
        self._dead_pub = None
        if self._kills:
            from schema_nodes.node import DEAD_TOPIC
            from schema_nodes.qos import LATCHED_QOS
            from std_msgs.msg import String
            self._string = String
            self._dead_pub = sim.create_publisher(String, DEAD_TOPIC, LATCHED_QOS)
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
            self._announce(robot, schema)

    def _announce(self, robot: str, schema: str) -> None:
        """Tell the other nodes (and the simulator, for an actuator) who is gone from which tick."""
        import json
        graph = next(g for g in self.graphs if g.robot == robot)
        if graph.kind(schema) == "actuator":
            self.sim.silent_robots.add(robot)
        dead = [{"robot": e["kill"].split("/")[0], "schema": e["kill"].split("/")[1], "tick": e["tick"]}
                for e in self.events]
        self._dead_pub.publish(self._string(data=json.dumps({"trial": self.sim.trial, "dead": dead})))

    def revive(self) -> None:
        """Bring every killed node back (before a reset: each trial starts healthy)."""
        for robot, schema in self.killed:
            self.host.revive(robot, schema)
        self.killed = []
        self.events = []
        self.sim.silent_robots.clear()

    def summary(self) -> list[dict]:
        """The --summary JSON's "faults" list."""
        out = []
        for f in self.faults:
            entry = f.to_dict()
            if f.kind == "kill":
                entry["killed_at"] = [e for e in self.events if e["kill"].split("/")[-1] == f.target.split("/")[-1]]
            out.append(entry)
        return out


# --------------------------------------------------------------------------- degradation study
# evaluate.py --degradation: the top strategy under each single fault of DEGRADATION_PARTS,
# killed (or blinded) at t = 0 and at t = DEGRADATION_LATE, next to the lower strategies that
# do not contain the failed part (run fault-free: the fault cannot touch them).

DEGRADATION_PARTS = ("position_sense", "full_feeder_sense", "feeder_position_memory", "camera", "low_energy_sense")
DEGRADATION_LATE = 60.0


def part_fault(part: str, at: float) -> Fault:
    """The fault that takes ``part`` out: the camera goes blind, a schema is killed."""
    return Fault("blind", "camera", at) if part == "camera" else Fault("kill", part, at)


def needs(graph, part: str) -> bool:
    """True if a strategy's graph contains the part (the camera: its camera sensor)."""
    if part == "camera":
        return any(type(s).__name__ == "CameraSensor" or name == "camera_sensor" for name, s in graph.schemas.items())
    return part in graph.schemas


def degradation_plan(tree, graphs_of, parts=DEGRADATION_PARTS, late=DEGRADATION_LATE) -> dict:
    """{"top", "conditions": [(label, strategy, [Fault])], "lower": {part: [strategies without it]}}.

    ``graphs_of(strategy)`` -> that strategy's graphs (one per robot).
    """
    names = tree.names()
    top = names[-1]
    conditions = [("no fault", top, [])]
    for part in parts:
        for at in (0.0, late):
            f = part_fault(part, at)
            conditions.append((f.spec, top, [f]))
    lower_all = names[:-1]
    for s in lower_all:
        conditions.append((f"{s} (no fault)", s, []))
    lower = {part: [s for s in lower_all if not any(needs(g, part) for g in graphs_of(s))] for part in parts}
    return {"top": top, "conditions": conditions, "lower": lower}


def _stats(values):
    n = len(values)
    mean = sum(values) / n if n else float("nan")
    sd = (sum((v - mean) ** 2 for v in values) / (n - 1)) ** 0.5 if n > 1 else 0.0
    return {"n": n, "mean": mean, "sd": sd, "values": values}


def degradation_report(plan: dict, values: dict, out: str, trials: int, duration: float) -> dict:
    """Write degradation.json/.md/.png into ``out``; ``values``: condition label -> feedings list."""
    import json
    import os
    os.makedirs(out, exist_ok=True)
    top = plan["top"]
    stats = {label: _stats(values.get(label, [])) for label, _, _ in plan["conditions"]}
    rows = []
    for label, strategy, fs in plan["conditions"]:
        if strategy != top or not fs:
            continue
        part = "camera" if fs[0].kind == "blind" else fs[0].target
        lower = plan["lower"].get(part, [])
        best = max(lower, key=lambda s: stats[f"{s} (no fault)"]["mean"]) if lower else None
        best_mean = stats[f"{best} (no fault)"]["mean"] if best else None
        rows.append({"fault": label, "part": part, "at": fs[0].at, **{k: stats[label][k] for k in ("n", "mean", "sd")},
                     "lower_without_part": lower, "best_lower": best, "best_lower_mean": best_mean,
                     "claim_holds": None if best is None else stats[label]["mean"] >= best_mean})
    result = {"top": top, "trials": trials, "duration": duration, "conditions": stats, "rows": rows,
              "lower": plan["lower"]}
    with open(os.path.join(out, "degradation.json"), "w") as handle:
        json.dump(result, handle, indent=2)
    lines = [f"# Degradation of {top} under single faults ({trials} trials x {duration:g} s per condition)", "",
             f"No fault: {stats['no fault']['mean']:.2f} +/- {stats['no fault']['sd']:.2f} feedings", "",
             "| fault | feedings (mean +/- sd) | lower strategies without the part (no fault) | best lower | claim: top >= best lower |",
             "|---|---|---|---|---|"]
    for r in rows:
        lower = ", ".join(f"{s} {stats[f'{s} (no fault)']['mean']:.2f}" for s in r["lower_without_part"]) or "none"
        claim = "n/a (no lower strategy works without it)" if r["claim_holds"] is None else \
            ("yes" if r["claim_holds"] else "NO")
        lines.append(f"| {r['fault']} | {r['mean']:.2f} +/- {r['sd']:.2f} | {lower} | {r['best_lower'] or '-'} | {claim} |")
    with open(os.path.join(out, "degradation.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        labels = [label for label, _, _ in plan["conditions"]]
        means = [stats[l]["mean"] for l in labels]
        sds = [stats[l]["sd"] for l in labels]
        colours = ["tab:blue" if s == top and not fs else "tab:red" if s == top else "tab:gray"
                   for _, s, fs in plan["conditions"]]
        fig, ax = plt.subplots(figsize=(10, 4.5))
        ax.bar(range(len(labels)), means, yerr=sds, color=colours, capsize=3)
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel(f"feedings per {duration:g} s")
        ax.set_title(f"{top}: single faults (red) vs fault-free lower strategies (grey), {trials} trials")
        fig.tight_layout()
        fig.savefig(os.path.join(out, "degradation.png"), dpi=110)
        plt.close(fig)
    except ImportError:
        pass
    return result
