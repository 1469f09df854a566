"""One robot's schema graph as data: schemas, layers, activation/percept/suppression edges.

A :class:`Graph` only describes; it never runs anything. :meth:`Graph.validate` refuses
graphs that would break the tick protocol (docs/interfaces.md) with a :class:`GraphError`
naming the schemas involved; :meth:`Graph.to_dict` / :meth:`Graph.from_dict` let a child
process rebuild any subset of it.
"""
from collections import OrderedDict
from typing import Dict, Iterable, List, Optional, Set

from .schema import Schema, kind_of


class GraphError(ValueError):
    """A graph the tick protocol cannot run; ``problems`` lists each reason."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("invalid schema graph:\n  - " + "\n  - ".join(self.problems))


class Layer:
    """A behavioural layer: exactly one drive, the schemas it owns, the drives it suppresses."""

    __slots__ = ("name", "drive", "schemas", "suppresses")

    def __init__(self, name: str, drive: Optional[str], schemas: Iterable[str] = (), suppresses: Iterable[str] = ()):
        self.name = name
        self.drive = drive
        self.schemas = list(schemas)
        self.suppresses = list(suppresses)

    def to_dict(self) -> dict:
        """This layer as data."""
        return {"name": self.name, "drive": self.drive, "schemas": list(self.schemas),
                "suppresses": list(self.suppresses)}


class Graph:
    """One robot's graph: ``add`` schemas, group them into ``layer``s, ``connect`` and ``request``."""

    def __init__(self, robot: str):
        if not isinstance(robot, str) or not robot.isidentifier():
            raise ValueError(f"robot name {robot!r} must be an identifier (it is a ROS namespace)")
        self.robot = robot
        self.schemas: "OrderedDict[str, Schema]" = OrderedDict()
        self.layers: "OrderedDict[str, Layer]" = OrderedDict()
        self.edges: List[tuple] = []          # (source, receiver, weight): activation
        self.requests: List[tuple] = []       # (requester, provider): percept

    # ------------------------------------------------------------------ building
    def add(self, schema: Schema) -> Schema:
        """Add a schema (shared unless a layer lists it); returns it."""
        if not isinstance(schema, Schema):
            raise TypeError(f"{schema!r} is not a Schema")
        kind_of(schema)
        if schema.name in self.schemas:
            raise GraphError([f"two schemas named '{schema.name}'"])
        self.schemas[schema.name] = schema
        return schema

    def layer(self, name: str, drive=None, schemas: Iterable = (), suppresses: Iterable[str] = ()) -> Layer:
        """Add layer ``name`` owning ``drive`` (a Drive or its name) and ``schemas``.

        Schema instances are added to the graph on the way; ``suppresses`` names drives
        (or layers, meaning their drive) this layer's drive suppresses.
        """
        if name in self.layers:
            raise GraphError([f"two layers named '{name}'"])
        drive_name = None
        if drive is not None:
            drive_name = drive.name if isinstance(drive, Schema) else drive
            if isinstance(drive, Schema) and drive.name not in self.schemas:
                self.add(drive)
        owned = []
        for item in schemas:
            if isinstance(item, Schema):
                if item.name not in self.schemas:
                    self.add(item)
                item = item.name
            owned.append(item)
        layer = Layer(name, drive_name, owned, suppresses)
        self.layers[name] = layer
        return layer

    def connect(self, source: str, receiver: str, weight: float = 1.0) -> None:
        """Activation edge: ``receiver`` gets ``weight * level`` of ``source`` every tick."""
        self.edges.append((self._name(source), self._name(receiver), float(weight)))

    def request(self, requester: str, provider: str) -> None:
        """Percept edge: ``requester`` fetches ``provider``'s percept when activated."""
        self.requests.append((self._name(requester), self._name(provider)))

    @staticmethod
    def _name(item) -> str:
        return item.name if isinstance(item, Schema) else item

    # ------------------------------------------------------------------ queries
    def kind(self, name: str) -> str:
        """Kind of schema ``name``."""
        return kind_of(self.schemas[name])

    def names(self, kind: Optional[str] = None) -> List[str]:
        """Schema names in insertion order, optionally of one kind."""
        return [n for n, s in self.schemas.items() if kind is None or kind_of(s) == kind]

    def schema_count(self) -> int:
        """Number of schema nodes (= trial acks this graph sends per trial)."""
        return len(self.schemas)

    def sources(self, name: str) -> "OrderedDict[str, float]":
        """Activation sources of ``name`` -> summed edge weight."""
        out = OrderedDict()
        for src, dst, weight in self.edges:
            if dst == name:
                out[src] = out.get(src, 0.0) + weight
        return out

    def receivers(self, name: str) -> List[str]:
        """Schemas that get activation from ``name``."""
        return sorted({dst for src, dst, _ in self.edges if src == name})

    def providers(self, name: str) -> List[str]:
        """Schemas whose percepts ``name`` requests (actuators: implicitly all sources)."""
        out = [p for r, p in self.requests if r == name]
        if name in self.schemas and self.kind(name) == "actuator":
            out += list(self.sources(name))
        return list(OrderedDict.fromkeys(out))

    def requesters(self, name: str) -> List[str]:
        """Schemas that request ``name``'s percept."""
        return sorted({r for r in self.schemas if name in self.providers(r)})

    def ancestors(self, name: str) -> Set[str]:
        """Every schema that precedes ``name`` in the activation graph."""
        seen, stack = set(), [name]
        while stack:
            for src in self.sources(stack.pop()):
                if src not in seen:
                    seen.add(src)
                    stack.append(src)
        seen.discard(name)
        return seen

    def precedes(self, a: str, b: str) -> bool:
        """True if ``a`` is an ancestor of ``b`` in the activation graph."""
        return a in self.ancestors(b)

    def sinks(self) -> List[str]:
        """Schemas with no activation receivers."""
        return [n for n in self.schemas if not self.receivers(n)]

    def owner(self, name: str) -> Optional[str]:
        """The layer owning ``name`` (its drive or listed schema), None if shared."""
        for layer in self.layers.values():
            if layer.drive == name or name in layer.schemas:
                return layer.name
        return None

    def drive_of(self, layer: str) -> Optional[str]:
        """Drive of a layer."""
        return self.layers[layer].drive

    def suppresses(self, drive: str) -> List[str]:
        """Drives that ``drive`` suppresses directly (layer names resolved to their drive)."""
        out = []
        for layer in self.layers.values():
            if layer.drive == drive:
                for target in layer.suppresses:
                    target = self.layers[target].drive if target in self.layers else target
                    out.append(target)
        return sorted(set(out))

    def suppressors(self, drive: str) -> List[str]:
        """Drives that can suppress ``drive`` directly."""
        return sorted(d for d in self.names("drive") if drive in self.suppresses(d))

    def suppression_reach(self, drive: str) -> Set[str]:
        """Drives ``drive`` suppresses directly or transitively."""
        seen, stack = set(), [drive]
        while stack:
            for target in self.suppresses(stack.pop()):
                if target not in seen and target in self.schemas:
                    seen.add(target)
                    stack.append(target)
        return seen

    def descendants(self, name: str) -> Set[str]:
        """Every schema reachable from ``name`` along activation edges."""
        seen, stack = set(), [name]
        while stack:
            for dst in self.receivers(stack.pop()):
                if dst not in seen:
                    seen.add(dst)
                    stack.append(dst)
        return seen

    def topological(self) -> List[str]:
        """Schemas in activation order (sources first; ties: insertion order)."""
        order, done = [], set()
        pending = list(self.schemas)
        while pending:
            progressed = False
            for name in list(pending):
                if all(s in done for s in self.sources(name) if s in self.schemas):
                    order.append(name)
                    done.add(name)
                    pending.remove(name)
                    progressed = True
            if not progressed:           # a cycle: validate() reports it
                order.extend(pending)
                break
        return order

    # ------------------------------------------------------------------ validation
    def validate(self) -> "Graph":
        """Raise :class:`GraphError` listing every problem (each naming its schemas); returns self."""
        problems = []
        known = set(self.schemas)
        # Dangling names first: the other checks assume every name exists.
        for src, dst, _ in self.edges:
            for n in (src, dst):
                if n not in known:
                    problems.append(f"activation edge {src} -> {dst} names unknown schema '{n}'")
        for req, prov in self.requests:
            for n in (req, prov):
                if n not in known:
                    problems.append(f"percept request {req} -> {prov} names unknown schema '{n}'")
        for layer in self.layers.values():
            for n in layer.schemas:
                if n not in known:
                    problems.append(f"layer '{layer.name}' owns unknown schema '{n}'")
            for target in layer.suppresses:
                if target not in known and target not in self.layers:
                    problems.append(f"layer '{layer.name}' suppresses unknown drive '{target}'")
                elif target in known and self.kind(target) != "drive":
                    problems.append(f"layer '{layer.name}' suppresses '{target}', which is a {self.kind(target)}, not a drive")
            if layer.drive is not None and layer.drive not in known:
                problems.append(f"layer '{layer.name}' has unknown drive '{layer.drive}'")
        if problems:
            raise GraphError(problems)

        # Layers and drives: one drive per layer, never shared.
        owners: Dict[str, List[str]] = {}
        for layer in self.layers.values():
            if layer.drive is None:
                problems.append(f"layer '{layer.name}' has no drive (a layer owns exactly one drive)")
            elif self.kind(layer.drive) != "drive":
                problems.append(f"layer '{layer.name}': its drive '{layer.drive}' is a {self.kind(layer.drive)}, not a drive")
            else:
                owners.setdefault(layer.drive, []).append(layer.name)
            extra = [n for n in layer.schemas if self.kind(n) == "drive" and n != layer.drive]
            if extra:
                problems.append(f"layer '{layer.name}' has more than one drive: '{layer.drive}' and {extra} "
                                "(a layer owns exactly one drive)")
                for n in extra:
                    owners.setdefault(n, []).append(layer.name)
        for drive, layers in owners.items():
            if len(layers) > 1:
                problems.append(f"drive '{drive}' is shared by layers {sorted(layers)} (drives cannot be shared)")
        for drive in self.names("drive"):
            if drive not in owners:
                problems.append(f"drive '{drive}' belongs to no layer")

        # Activation inputs.
        for name, schema in self.schemas.items():
            srcs = self.sources(name)
            if kind_of(schema) == "sensor" and srcs:
                problems.append(f"sensor '{name}' receives activation from {sorted(srcs)}; sensors are triggered by simulator topics")
            if kind_of(schema) != "sensor" and not srcs:
                problems.append(f"{kind_of(schema)} '{name}' has no activation source (it would never run)")

        cycle = self._cycle({n: self.receivers(n) for n in self.schemas})
        if cycle:
            problems.append("activation cycle: " + " -> ".join(cycle))
        cycle = self._cycle({d: self.suppresses(d) for d in self.names("drive")})
        if cycle:
            problems.append("suppression cycle: " + " -> ".join(cycle))

        if not any("activation cycle" in p for p in problems):
            for req, prov in OrderedDict.fromkeys(self.requests):
                if req == prov:
                    problems.append(f"'{req}' requests its own percept")
                elif self.kind(prov) != "memory" and not self.precedes(prov, req):
                    problems.append(f"'{req}' requests the percept of '{prov}', which neither precedes it "
                                    "in the activation graph nor is a memory (its answer would depend on timing)")
            # Two drives reaching one actuator must be ordered by suppression.
            drives = self.names("drive")
            for actuator in self.names("actuator"):
                reaching = [d for d in drives if actuator in self.descendants(d)]
                for i, a in enumerate(reaching):
                    for b in reaching[i + 1:]:
                        if b not in self.suppression_reach(a) and a not in self.suppression_reach(b):
                            problems.append(f"drives '{a}' and '{b}' can both be active and both reach actuator "
                                            f"'{actuator}', but neither suppresses the other (directly or transitively)")
        if problems:
            raise GraphError(problems)
        return self

    @staticmethod
    def _cycle(adjacency: Dict[str, List[str]]) -> Optional[List[str]]:
        """One cycle as a closed list of names, or None (iterative DFS, deterministic order)."""
        state = {}
        for root in adjacency:
            if state.get(root):
                continue
            stack = [(root, iter(adjacency.get(root, ())))]
            path = [root]
            state[root] = 1
            while stack:
                node, it = stack[-1]
                nxt = next(it, None)
                if nxt is None:
                    state[node] = 2
                    stack.pop()
                    path.pop()
                elif state.get(nxt) == 1:
                    return path[path.index(nxt):] + [nxt]
                elif not state.get(nxt):
                    state[nxt] = 1
                    stack.append((nxt, iter(adjacency.get(nxt, ()))))
                    path.append(nxt)
        return None

    # ------------------------------------------------------------------ data form
    def to_dict(self) -> dict:
        """The graph as JSON-able data (schemas by class dotted path)."""
        return {"robot": self.robot,
                "schemas": [s.to_dict() for s in self.schemas.values()],
                "layers": [layer.to_dict() for layer in self.layers.values()],
                "edges": [list(e) for e in self.edges],
                "requests": [list(r) for r in self.requests]}

    @classmethod
    def from_dict(cls, data: dict) -> "Graph":
        """Rebuild a graph written by :meth:`to_dict`."""
        graph = cls(data["robot"])
        for item in data["schemas"]:
            graph.add(Schema.from_dict(item))
        for layer in data.get("layers", ()):
            graph.layer(layer["name"], drive=layer.get("drive"), schemas=layer.get("schemas", ()),
                        suppresses=layer.get("suppresses", ()))
        for src, dst, weight in data.get("edges", ()):
            graph.connect(src, dst, weight)
        for req, prov in data.get("requests", ()):
            graph.request(req, prov)
        return graph

    # ------------------------------------------------------------------ display
    def describe(self) -> str:
        """ASCII description: layers, drives, schemas, edges, ownership."""
        from .display import describe
        return describe(self)

    def draw(self, path: str, title: Optional[str] = None) -> str:
        """Draw the graph to ``path`` (PNG) in the style of the paper's figures."""
        from .display import draw
        return draw(self, path, title=title)

    def __repr__(self):
        return f"Graph({self.robot!r}, {len(self.schemas)} schemas, {len(self.layers)} layers)"
