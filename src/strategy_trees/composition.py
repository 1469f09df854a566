"""Composing behavioural layers into one robot's schema graph (the implementation phase).

`compose` takes the layers of one self-contained controller (`StrategyTree.controller_layers`)
and pulls in exactly the schemas they need, transitively, each once. Inhibitions of drives
that are not part of the controller are dropped: a lower strategy runs without the layers
above it. The graph is validated here, and a problem is reported with the file and line of
the declarations it names.
"""
from __future__ import annotations

import re

from schema_nodes import Graph, GraphError
from schema_nodes.schemas import CameraSensor, EnergySensor, InjurySensor, RangeRingSensor, WheelActuator

from .layer import Layer
from .tree import StrategyTree, TreeError

# The framework's sensor and actuator schemas, wrapping the simulator's topics.
SENSORS = {
    "ir_sensor": RangeRingSensor,
    "camera_sensor": CameraSensor,
    "energy_sensor": EnergySensor,
    "injury_sensor": InjurySensor,
}
ACTUATOR = "wheels"
# Given to every schema whose class declares them (world and camera are fair knowledge).
INJECTED = ("world", "camera")


def _params_for(cls, section, params: dict, common: dict) -> dict:
    """The section's values this class knows (several schemas share a section), plus the
    world/camera for schemas that declare them."""
    known = getattr(cls, "defaults", {})
    values = {k: v for k, v in (params.get(section) or {}).items() if k in known} if section else {}
    values.update({k: v for k, v in common.items() if k in known})
    return values


class _Composer:
    """Builds one graph: each schema once, its sources and percept providers first."""

    def __init__(self, tree: StrategyTree, robot: str, params: dict, common: dict):
        self.schemas = tree.all_schemas()
        self.graph = Graph(robot)
        self.params, self.common = params, common
        self.added: set[str] = set()

    def need(self, name: str, by: str) -> None:
        if name in self.added:
            return
        if name in SENSORS:
            self.graph.add(SENSORS[name](name))
            self.added.add(name)
            return
        spec = self.schemas.get(name)
        if spec is None:
            raise TreeError(f"{by}: unknown schema {name!r}")
        self.graph.add(spec.cls(name, threshold=spec.threshold,
                                params=_params_for(spec.cls, spec.params, self.params, self.common)))
        self.added.add(name)  # before recursing: a memory may read back a schema that feeds it
        for source, _ in spec.sources:
            self.need(source, spec.origin)
        for provider in spec.reads:
            self.need(provider, spec.origin)
        for source, weight in spec.sources:
            self.graph.connect(source, name, weight=weight)
        for provider in spec.reads:
            self.graph.request(name, provider)

    def add_layer_schemas(self, layer: Layer) -> None:
        where = f"{layer.origin}: layer {layer.name}"
        for name in [s for s, _ in layer.sources] + list(layer.competences):
            self.need(name, where)

    def add_drive(self, layer: Layer, layers) -> None:
        drive = layer.drive_class(layer.drive, threshold=layer.threshold,
                                  params=_params_for(layer.drive_class, layer.params, self.params, self.common))
        self.graph.layer(layer.name, drive=drive, suppresses=suppressed_by(layer, layers))
        for source, weight in layer.sources:
            self.graph.connect(source, layer.drive, weight=weight)
            self.graph.request(layer.drive, source)
        for memory in layer.memories:
            self.need(memory, f"{layer.origin}: layer {layer.name}")
            self.graph.request(layer.drive, memory)
        for competence in layer.competences:
            self.graph.connect(layer.drive, competence, weight=1.0)
            self.graph.request(competence, layer.drive)

    def assign_owners(self, layers) -> None:
        """Each layer owns what it brought into this graph, its memories included (set once
        every schema is in: a memory may enter the graph after its layer's drive)."""
        for layer in layers:
            self.graph.layers[layer.name].schemas = [s for s in layer.owns if s in self.added]

    def add_conditional_edges(self) -> None:
        """Edges from schemas that only some controllers have (SchemaSpec.if_present)."""
        for name in list(self.added):
            spec = self.schemas.get(name)
            for source, weight in (spec.if_present if spec else ()):
                if source in self.added:
                    self.graph.connect(source, name, weight=weight)
                    self.graph.request(name, source)


def suppressed_by(layer: Layer, layers) -> list[str]:
    """The drives of this controller that `layer`'s drive suppresses: those it inhibits, and
    those of layers that name it in their `inhibited_by`."""
    present = {other.drive for other in layers}
    named = [d for d in layer.inhibits if d in present]
    return named + [other.drive for other in layers
                    if layer.drive in other.inhibited_by and other.drive not in named]


def compose(tree: StrategyTree, strategy: str, robot: str, params: dict, world: dict, camera: dict) -> Graph:
    """The validated graph of `strategy`'s controller on `robot`: drives, schemas, sensors, wheels."""
    layers = tree.controller_layers(strategy)
    composer = _Composer(tree, robot, params, {"world": world, "camera": camera})
    users: dict[str, list[str]] = {}
    for layer in layers:
        composer.add_layer_schemas(layer)
        for competence in layer.competences:
            users.setdefault(competence, []).append(layer.drive)
    composer.graph.add(WheelActuator(ACTUATOR))
    for layer in layers:
        composer.add_drive(layer, layers)
    composer.assign_owners(layers)
    composer.add_conditional_edges()
    for competence in users:
        composer.graph.connect(competence, ACTUATOR, weight=1.0)
        composer.graph.request(ACTUATOR, competence)
    try:
        return composer.graph.validate()
    except GraphError as err:
        raise TreeError(located(tree, strategy, err)) from None


def located(tree: StrategyTree, strategy: str, err: GraphError) -> str:
    """The graph's problems, each followed by where the schemas it names were declared."""
    origins = {layer.drive: layer.origin for layer in tree.all_layers().values()}
    origins.update({name: spec.origin for name, spec in tree.all_schemas().items()})
    lines = [f"{tree.name} tree, strategy {strategy}: invalid schema graph:"]
    for problem in err.problems:
        named = [n for n in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", problem) if n in origins]
        where = sorted({origins[n] for n in named})
        lines.append(f"  - {problem}" + (f"  [declared at {', '.join(where)}]" if where else ""))
    return "\n".join(lines)


def effective_params(tree: StrategyTree, cfg: dict) -> dict:
    """The parameters the schemas get: the derived ones (StrategyTree.derived_params), with
    every value given in a parameter file overriding the derived one."""
    params = dict(cfg["params"])
    for section, values in tree.derive_params(cfg).items():
        params[section] = {**values, **(params.get(section) or {})}
    return params


def build_graphs(tree: StrategyTree, strategy: str, cfg: dict) -> list:
    """One graph per robot of the world (the first `tree.robots`), all running `strategy`."""
    tree.strategy(strategy)  # refuses unknown names with the list of valid ones
    world, camera = cfg["world"], cfg["robot"]["camera"]
    params = effective_params(tree, cfg)
    return [compose(tree, strategy, r["name"], params, world, camera) for r in world["robots"][:tree.robots]]
