"""Strategy trees as data: the design phase of the paper's methodology (section 3.1).

A strategy tree connects a root strategy to leaf strategies. Every node is a
self-contained controller: its own behavioural layers plus the layers of the strategies
that support it. For each strategy the tree records the four design rules of the paper:
skills, support, interaction (inhibitions and shared schemas) and evaluation.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Mapping, Optional

from .layer import Layer, SchemaSpec, declared_at

# The metrics a viability test can compare: name -> the trial summary's field holding it.
METRICS = {"feeding_rate": "feedings", "survival_time": "survival_time"}

# The framework's sensors and actuator (schema_nodes.schemas), known to every tree by name.
FRAMEWORK_SCHEMAS = ("ir_sensor", "camera_sensor", "energy_sensor", "injury_sensor", "wheels")


class TreeError(ValueError):
    """A strategy tree that is inconsistent (unknown strategy, schema or drive, or a cycle).

    The message starts with the file and line of the declaration at fault.
    """


@dataclass(frozen=True)
class Strategy:
    """A node of a strategy tree: a self-contained solution to the tree's problem.

    The paper's four design rules: `skills` (what it adds), `supporting` (the strategies
    whose layers it builds on), interaction (its `layers`' inhibitions and the
    `shared_schemas` it presents to strategies above it) and `evaluation` (why it should
    beat its predecessor).
    """

    name: str
    description: str
    skills: tuple = ()
    layers: tuple = ()
    supporting: tuple = ()
    shared_schemas: tuple = ()
    evaluation: str = ""
    origin: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "origin", self.origin or declared_at())
        for attr in ("skills", "layers", "supporting", "shared_schemas"):
            value = getattr(self, attr)
            object.__setattr__(self, attr, (value,) if isinstance(value, (str, Layer)) else tuple(value))
        for layer in self.layers:
            if not isinstance(layer, Layer):
                raise TreeError(f"{self.origin}: strategy {self.name}: layers must be Layer "
                                f"declarations, got {layer!r}")


@dataclass(frozen=True)
class StrategyTree:
    """A tree of strategies, listed bottom-up (leaves first, root last), with its schemas.

    schemas: the senses, memories and competences its layers use ({name: SchemaSpec} or a
        list of SchemaSpec); the framework's sensors and the wheels need no declaration.
    metric / unit: what the viability test compares ("feeding_rate", "survival_time");
        unit may name the trial length as "{duration}" (a count per trial).
    robots: how many robots of the world run the controller (each its own graph).
    built_on, base_strategy: a tree whose layers run below every strategy of this one
        (the conflict tree runs on top of the foraging tree's root): its schemas, layers
        and parameter files are part of every controller of this tree.
    params_file: this tree's parameter file (YAML, one section per `params` name), relative
        to the file that declares the tree; None for a tree without parameters.
    robot_overrides: changes to the robot file for this tree's experiments.
    trials, duration: the viability experiment's default size (experiments.yaml may override).
    derived_params: cfg -> {section: {key: value}}, parameters computed from the loaded
        world and robot files; a value given in a parameter file overrides the derived one.
    paper: strategy -> (mean, std) the paper reports, shown beside measured figures.
    """

    name: str
    problem: str
    metric: str
    unit: str
    strategies: tuple
    schemas: Mapping = field(default_factory=dict)
    paper: dict = field(default_factory=dict)
    robots: int = 1
    built_on: Optional["StrategyTree"] = None
    base_strategy: Optional[str] = None
    params_file: Optional[str] = None
    robot_overrides: dict = field(default_factory=dict)
    derived_params: Optional[Callable[[dict], dict]] = None
    trials: int = 20
    duration: float = 120.0
    origin: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        origin = self.origin or declared_at()
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "strategies", tuple(self.strategies))
        if self.metric not in METRICS:
            raise TreeError(f"{origin}: tree {self.name}: unknown metric {self.metric!r}; "
                            f"valid: {', '.join(METRICS)}")
        if not self.strategies:
            raise TreeError(f"{origin}: tree {self.name}: no strategies")
        schemas = self.schemas
        if not isinstance(schemas, Mapping):
            schemas = {spec.name: spec for spec in schemas}
        for key, spec in schemas.items():
            if not isinstance(spec, SchemaSpec) or spec.name != key:
                raise TreeError(f"{origin}: tree {self.name}: schemas must be SchemaSpec "
                                f"declarations under their own names, got {key!r}: {spec!r}")
        object.__setattr__(self, "schemas", dict(schemas))
        if (self.built_on is None) != (self.base_strategy is None):
            raise TreeError(f"{origin}: tree {self.name}: built_on and base_strategy go together")
        if self.params_file and not os.path.isabs(self.params_file):
            here = os.path.dirname(origin.rsplit(":", 1)[0])
            object.__setattr__(self, "params_file", os.path.join(here, self.params_file))

    @property
    def metric_field(self) -> str:
        """The field of a trial's summary that holds this tree's metric."""
        return METRICS[self.metric]

    def unit_for(self, duration: float = 120.0) -> str:
        """The metric's unit for trials of `duration` seconds (default: the paper's 120 s)."""
        return self.unit.format(duration=f"{duration:g}")

    def names(self) -> list[str]:
        return [s.name for s in self.strategies]

    def strategy(self, name: str) -> Strategy:
        for s in self.strategies:
            if s.name == name:
                return s
        raise TreeError(
            f"unknown {self.name} strategy {name!r}; valid strategies: {', '.join(self.names())}"
        )

    @property
    def root(self) -> Strategy:
        return self.strategies[-1]

    def predecessor(self, name: str) -> str | None:
        """The strategy a new one is compared with in the viability test: the one before it."""
        names = self.names()
        i = names.index(self.strategy(name).name)
        return names[i - 1] if i > 0 else None

    def closure(self, name: str) -> list[Strategy]:
        """The strategy and everything that supports it, transitively, bottom-up."""
        wanted: set[str] = set()

        def visit(n: str, path: tuple[str, ...]) -> None:
            if n in path:
                raise TreeError(f"{self.name} tree: support cycle {' -> '.join(path + (n,))}")
            s = self.strategy(n)
            wanted.add(n)
            for sup in s.supporting:
                visit(sup, path + (n,))

        visit(name, ())
        return [s for s in self.strategies if s.name in wanted]

    def layers(self, name: str) -> list[Layer]:
        """The layers of `name` and of the strategies supporting it, bottom-up (this tree only)."""
        return [layer for s in self.closure(name) for layer in s.layers]

    def controller_layers(self, name: str) -> list[Layer]:
        """Every layer of the self-contained controller for `name`: the base tree's first."""
        base = self.built_on.controller_layers(self.base_strategy) if self.built_on else []
        return base + self.layers(name)

    def all_schemas(self) -> dict[str, SchemaSpec]:
        """Schema declarations of this tree and of the trees it is built on (its own win)."""
        return {**(self.built_on.all_schemas() if self.built_on else {}), **self.schemas}

    def all_layers(self) -> dict[str, Layer]:
        """Layer declarations of this tree and of the trees it is built on, by name."""
        out = dict(self.built_on.all_layers()) if self.built_on else {}
        for s in self.strategies:
            out.update({layer.name: layer for layer in s.layers})
        return out

    def param_files(self) -> list[str]:
        """Parameter files of the trees below, then this tree's own (later files win)."""
        below = self.built_on.param_files() if self.built_on else []
        return below + ([self.params_file] if self.params_file else [])

    def derive_params(self, cfg: dict) -> dict:
        """Parameters computed from the loaded world and robot files, base trees' first."""
        out = self.built_on.derive_params(cfg) if self.built_on else {}
        for section, values in (self.derived_params(cfg) if self.derived_params else {}).items():
            out[section] = {**out.get(section, {}), **values}
        return out

    def drives(self) -> set[str]:
        return {layer.drive for s in self.strategies for layer in s.layers}

    def build_graphs(self, strategy: str, cfg: dict) -> list:
        """One schema graph per robot of the world, for `strategy` (see `composition`)."""
        from .composition import build_graphs
        return build_graphs(self, strategy, cfg)

    def check(self) -> None:
        """Raise TreeError, naming the declaration's file and line, unless everything resolves.

        Checks the strategies' support order, the layers' drives (each in one layer) and
        every schema name a layer or schema declaration uses. Graph-level problems
        (cycles, percept order, two drives on the wheels without an inhibition) are found
        when a controller is composed (`composition.compose`), with the same file:line.
        """
        if self.built_on:
            self.built_on.check()
            self.built_on.strategy(self.base_strategy)
        seen: set[str] = set()
        for s in self.strategies:
            for sup in s.supporting:
                if sup not in seen:
                    raise TreeError(f"{s.origin}: {self.name} tree: {s.name} is supported by {sup!r}, "
                                    "which is not a strategy listed before it")
            seen.add(s.name)
        if len(seen) != len(self.strategies):
            raise TreeError(f"{self.origin}: {self.name} tree: two strategies with the same name")
        self._check_layers()
        if set(self.paper) - seen:
            raise TreeError(f"{self.origin}: {self.name} tree: paper figures for unknown strategies "
                            f"{sorted(set(self.paper) - seen)}")

    def _check_layers(self) -> None:
        layers = self.all_layers()
        schemas = self.all_schemas()
        drives = {layer.drive for layer in layers.values()}
        known = set(schemas) | drives | set(FRAMEWORK_SCHEMAS)
        owners: dict[str, Layer] = {}
        for layer in (layer for s in self.strategies for layer in s.layers):
            where = f"{layer.origin}: {self.name} tree: layer {layer.name}"
            if layer.drive in owners:
                raise TreeError(f"{where}: drive {layer.drive} belongs to two layers "
                                f"({owners[layer.drive].name} and {layer.name}); a drive cannot be shared")
            owners[layer.drive] = layer
            for target in layer.inhibits + layer.inhibited_by:
                if target not in drives:
                    verb = "inhibits" if target in layer.inhibits else "inhibited_by names"
                    raise TreeError(f"{where}: {verb} unknown drive {target!r}; "
                                    f"drives: {', '.join(sorted(drives))}")
            for name in layer.uses():
                if name not in known:
                    raise TreeError(f"{where}: unknown schema {name!r} (declare it in the tree's schemas)")
        for spec in self.schemas.values():
            for name in [n for n, _ in spec.sources + spec.if_present] + list(spec.reads):
                if name not in known:
                    raise TreeError(f"{spec.origin}: {self.name} tree: schema {spec.name}: "
                                    f"unknown schema {name!r}")

    def describe(self) -> str:
        """A plain-text rendering of the tree, root first, for `scripts/tree.py`."""
        lines = [f"{self.name} tree - {self.problem}", f"metric: {self.metric} ({self.unit_for()})", ""]

        def show(name: str, depth: int, seen: set[str]) -> None:
            s = self.strategy(name)
            pad = "    " * depth
            again = " (see above)" if name in seen else ""
            paper = self.paper.get(name)
            fig = f"  [paper: {paper[0]} +/- {paper[1]}]" if paper else ""
            lines.append(f"{pad}* {s.name}{again}{fig}")
            if again:
                return
            seen.add(name)
            lines.append(f"{pad}    {s.description}")
            lines.append(f"{pad}    skills: {', '.join(s.skills)}")
            for layer in s.layers:
                inh = f"; inhibits {', '.join(layer.inhibits)}" if layer.inhibits else ""
                inh += f"; inhibited by {', '.join(layer.inhibited_by)}" if layer.inhibited_by else ""
                own = f"; own schemas {', '.join(layer.owns)}" if layer.owns else ""
                lines.append(f"{pad}    layer {layer.name}: drive {layer.drive}{own}{inh}")
            if s.shared_schemas:
                lines.append(f"{pad}    presents shared schemas: {', '.join(s.shared_schemas)}")
            if s.evaluation:
                lines.append(f"{pad}    evaluation: {s.evaluation}")
            for sup in s.supporting:
                show(sup, depth + 1, seen)

        show(self.root.name, 0, set())
        return "\n".join(lines)
