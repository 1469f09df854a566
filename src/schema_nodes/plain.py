"""A robot's schema graph evaluated in a plain Python loop: no ROS, no messages between schemas.

The reference of the tick protocol (tick.py) and of what the nodes compute: each tick,
every schema settles in an order where everything it waits for came first (its
activation sources, the sinks an actuator waits for, the drives that can suppress it, the
providers it reads this tick's percept from), with :class:`~schema_nodes.settle.SchemaCore`
as in a :class:`~schema_nodes.node.SchemaNode`. Because the protocol makes every answer
independent of timing, a trial run this way has the same trajectory as in any hosting
mode (test/test_plain_loop.py); ``bench.py stack`` runs it as the floor of a trial's cost.
"""
from types import MappingProxyType
from typing import Dict, List

from .settle import SchemaCore
from .tick import MEMORY_CURRENT, MEMORY_PREVIOUS, Evaluate, ProtocolSpec

_NO_REPORTS = MappingProxyType({})


class PlainGraph:
    """One robot's graph, settled tick by tick: :meth:`step` takes the tick's sensor
    messages ({absolute topic: message}) and returns the actuators' output messages
    ({absolute topic: message}). ``warn(message)``: where warnings go (default: print)."""

    def __init__(self, graph, warn=None):
        self.graph = graph.validate()
        self.robot = graph.robot
        say = warn or (lambda message: print("warning:", message))
        self._specs: Dict[str, ProtocolSpec] = {}
        self._cores: Dict[str, SchemaCore] = {}
        self._inputs: Dict[str, tuple] = {}         # sensor -> ((key, absolute topic), ...)
        for name, schema in graph.schemas.items():
            topics = schema.input_topics() if graph.kind(name) == "sensor" else {}
            self._inputs[name] = tuple((k, f"/{self.robot}/{t}") for k, (t, _) in topics.items())
            self._specs[name] = ProtocolSpec.from_graph(graph, name, inputs=topics, percept_topics=False)
            self._cores[name] = SchemaCore(schema, self.robot, self._specs[name].sources, say,
                                           lambda key, message: say(message))
        self.order = self._settling_order()
        self._actuators = [n for n in self.order if graph.kind(n) == "actuator"]
        self._suppresses = {d: tuple(graph.suppresses(d)) for d in graph.names("drive")}
        self._memories = [(n, c) for n, c in self._cores.items() if c.kind == "memory"]
        # Per schema in settling order: what its evaluation reads of its spec.
        self._plan = [(name, self._specs[name], self._cores[name], self._specs[name].kind,
                       tuple(self._specs[name].sources.items()), self._inputs[name],
                       self._suppresses.get(name)) for name in self.order]
        self.reset(0)

    def _settling_order(self) -> List[str]:
        """Schemas so that each comes after every schema whose report of the same tick it needs."""
        needs = {}
        for name, sp in self._specs.items():
            same_tick = [p for p, mode in sp.providers.items() if mode != MEMORY_PREVIOUS]
            needs[name] = set(sp.sources) | set(sp.waits) | set(sp.suppressors) | set(same_tick)
        order, done = [], set()
        while len(order) < len(needs):
            ready = [n for n in needs if n not in done and needs[n] <= done]
            if not ready:
                raise ValueError(f"graph of {self.robot}: no settling order (the protocol would wait forever)")
            order.extend(ready)
            done.update(ready)
        return order

    def input_topics(self) -> set:
        """Absolute topics the sensors read."""
        return {topic for pairs in self._inputs.values() for _, topic in pairs}

    def reset(self, start_tick: int) -> None:
        """A new trial from ``start_tick``."""
        for core in self._cores.values():
            core.reset(start_tick)

    def step(self, tick: int, messages) -> dict:
        """Settle ``tick`` for every schema; the actuators' messages for it."""
        cores = self._cores
        before = {n: c.answer for n, c in self._memories}   # states at the end of tick-1
        levels_of, reports, results = {}, {}, {}
        percepts_of = self._percepts
        for name, sp, core, kind, weights, inputs_of, suppresses in self._plan:
            # What the tick protocol would hand the node of this schema for `tick`.
            inputs, suppressed = {}, False
            levels = {s: levels_of[s] for s, _ in weights}
            if kind == "sensor":
                inputs = {key: messages.get(topic) for key, topic in inputs_of}
                run = all(v is not None for v in inputs.values())
                level = 1.0 if run else 0.0
            else:
                level = 0                 # summed in the sources' order, as the protocol does
                for s, weight in weights:
                    level += weight * levels[s]
                suppressors = sp.suppressors
                if suppressors:
                    suppressed = kind == "drive" and any(reports[d][0] and name in reports[d][1] for d in suppressors)
                run = not suppressed and level >= sp.threshold
            percepts = percepts_of(sp, levels, before) if run else {}
            out = core.settle(Evaluate(tick, run, level, levels, percepts, inputs, suppressed,
                                       {d: reports[d] for d in sp.suppressors} if sp.suppressors else _NO_REPORTS))
            levels_of[name] = out.level
            results[name] = out.result
            if kind == "drive":
                reports[name] = (out.fired, suppresses)
        commands = {}
        for name in self._actuators:
            for topic, msg in cores[name].schema.messages(results[name], tick).items():
                commands[f"/{self.robot}/{topic}"] = msg
        return commands

    def _percepts(self, sp, levels, before) -> dict:
        """The percepts ``sp``'s schema reads this tick (the double-buffering rules of tick.py)."""
        percepts = {}
        for prov, mode in sp.providers.items():
            answer = self._cores[prov].answer
            if mode == MEMORY_PREVIOUS:
                percepts[prov] = before[prov].percept          # its state at the end of the last tick
            elif mode == MEMORY_CURRENT:
                percepts[prov] = answer.percept                # its state at the end of this tick
            elif levels.get(prov, 1.0) == 0.0 or not answer.fired:
                percepts[prov] = None                          # a source that did not fire
            else:
                percepts[prov] = answer.percept
        return percepts
