"""Composing behavioural layers into one robot's schema graph.

A strategy tree module declares its layers (`LayerSpec`) and its shared schemas as data;
`compose` takes the layers of one self-contained controller and pulls in exactly the
shared schemas they need, transitively, each once. Inhibitions of drives that are not
part of the controller are dropped: a lower strategy runs without the layers above it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from schema_nodes import Graph
from schema_nodes.schemas import CameraSensor, EnergySensor, InjurySensor, RangeRingSensor, WheelActuator

from .tree import Layer

# The framework's sensor and actuator schemas, wrapping the simulator's topics.
SENSORS = {
    "ir_sensor": RangeRingSensor,
    "camera_sensor": CameraSensor,
    "energy_sensor": EnergySensor,
    "injury_sensor": InjurySensor,
}
ACTUATOR = "wheels"


@dataclass
class LayerSpec:
    """One behavioural layer: its drive, what activates it, what it commands, what it inhibits.

    drive: (schema name, Drive class, params section or None)
    sources: activation edges into the drive, (schema, weight); the drive also requests
        the percept of every source.
    competences: the competences the drive activates (and that request its percept).
    own: schemas owned by this layer (not shared), for the drawings.
    memories: memories the drive reads without being activated by them (as of the tick
        before, when they do not precede it).
    """

    drive: tuple
    sources: list
    competences: list
    inhibits: list
    threshold: float = 1.0
    own: list = field(default_factory=list)
    memories: list = field(default_factory=list)


def tree_layer(layers: dict, name: str, schemas=()) -> Layer:
    """The strategy tree's record of layer `name`: its drive and inhibitions come from the
    LayerSpec, so the tree and the composed graphs cannot disagree."""
    spec = layers[name]
    return Layer(name, spec.drive[0], tuple(spec.inhibits), tuple(schemas))


def compose(robot: str, layer_names, layers: dict, schemas: dict, params: dict, world: dict, camera: dict) -> Graph:
    """Build the graph of the given layers: drives, shared schemas, sensors and the actuator."""
    graph = Graph(robot)
    common = {"world": world, "camera": camera}
    added: set[str] = set()

    def params_for(cls, name):
        """The YAML section's values this class knows (several schemas share a section),
        plus the world/camera for schemas that need them."""
        known = getattr(cls, "defaults", {})
        values = {k: v for k, v in (params.get(name) or {}).items() if k in known} if name else {}
        values.update({k: v for k, v in common.items() if k in known})
        return values

    def need(name: str) -> None:
        """Add schema `name` and, first, everything it depends on."""
        if name in added:
            return
        if name in SENSORS:
            graph.add(SENSORS[name](name))
            added.add(name)
            return
        cls, sect, sources, threshold, providers = schemas[name]
        graph.add(cls(name, threshold=threshold, params=params_for(cls, sect)))
        added.add(name)  # before recursing: a memory may read back a schema that feeds it
        for source, _ in sources:
            need(source)
        for provider in providers:
            need(provider)
        for source, weight in sources:
            graph.connect(source, name, weight=weight)
        for provider in providers:
            graph.request(name, provider)

    present_drives = {layers[n].drive[0] for n in layer_names}
    users: dict[str, list[str]] = {}
    for lname in layer_names:
        spec = layers[lname]
        for source, _ in spec.sources:
            need(source)
        for competence in spec.competences:
            need(competence)
            users.setdefault(competence, []).append(spec.drive[0])
    graph.add(WheelActuator(ACTUATOR))

    for lname in layer_names:
        spec = layers[lname]
        dname, dcls, sect = spec.drive
        drive = dcls(dname, threshold=spec.threshold, params=params_for(dcls, sect))
        own = [s for s in spec.own if s in added]
        graph.layer(lname, drive=drive, schemas=own,
                    suppresses=[d for d in spec.inhibits if d in present_drives])
        for source, weight in spec.sources:
            graph.connect(source, dname, weight=weight)
            graph.request(dname, source)
        for memory in spec.memories:
            need(memory)
            graph.request(dname, memory)
        for competence in spec.competences:
            graph.connect(dname, competence, weight=1.0)
            graph.request(competence, dname)

    for competence in users:
        graph.connect(competence, ACTUATOR, weight=1.0)
        graph.request(ACTUATOR, competence)
    return graph
