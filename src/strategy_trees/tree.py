"""Strategy trees as data: the design phase of the paper's methodology (section 3.1).

A strategy tree connects a root strategy to leaf strategies. Every node is a
self-contained controller: its own behavioural layers plus the layers of the strategies
that support it. For each strategy the tree records the four design rules of the paper:
skills, support, interaction (inhibitions and shared schemas) and evaluation.
"""
from __future__ import annotations

from dataclasses import dataclass, field


class TreeError(ValueError):
    """A strategy tree that is inconsistent (unknown strategy, drive or cycle)."""


@dataclass(frozen=True)
class Layer:
    """One behavioural layer: a drive that represents it and the drives it inhibits."""

    name: str
    drive: str
    inhibits: tuple[str, ...] = ()
    schemas: tuple[str, ...] = ()


@dataclass(frozen=True)
class Strategy:
    """A node of a strategy tree: a self-contained solution to the tree's problem."""

    name: str
    description: str
    skills: tuple[str, ...]
    layers: tuple[Layer, ...]
    supporting: tuple[str, ...] = ()
    shared_schemas: tuple[str, ...] = ()
    evaluation: str = ""


@dataclass(frozen=True)
class StrategyTree:
    """A tree of strategies, listed bottom-up (leaves first, root last)."""

    name: str
    problem: str
    metric: str
    unit: str  # may name the trial length as "{duration}" (a count per trial)
    strategies: tuple[Strategy, ...]
    paper: dict = field(default_factory=dict)  # strategy -> (mean, std) reported by the paper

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
        """All behavioural layers of the self-contained controller for `name`."""
        return [layer for s in self.closure(name) for layer in s.layers]

    def drives(self) -> set[str]:
        return {layer.drive for s in self.strategies for layer in s.layers}

    def check(self, base_drives=()) -> None:
        """Raise TreeError unless every reference in the tree resolves.

        base_drives: drives of the trees this one is built on (which its layers may inhibit).
        """
        seen: set[str] = set()
        for s in self.strategies:
            for sup in s.supporting:
                if sup not in seen:
                    raise TreeError(
                        f"{self.name} tree: {s.name} is supported by {sup!r}, "
                        "which is not a strategy listed before it"
                    )
            seen.add(s.name)
            self.closure(s.name)
        drives = self.drives() | set(base_drives)
        owners: dict[str, str] = {}
        for s in self.strategies:
            for layer in s.layers:
                if layer.drive in owners:
                    raise TreeError(
                        f"{self.name} tree: drive {layer.drive} belongs to two layers "
                        f"({owners[layer.drive]} and {layer.name}); a drive cannot be shared"
                    )
                owners[layer.drive] = layer.name
                for target in layer.inhibits:
                    if target not in drives:
                        raise TreeError(
                            f"{self.name} tree: layer {layer.name} inhibits unknown drive {target!r}"
                        )
        if set(self.paper) - set(self.names()):
            raise TreeError(f"{self.name} tree: paper figures for unknown strategies")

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
                own = f"; own schemas {', '.join(layer.schemas)}" if layer.schemas else ""
                lines.append(f"{pad}    layer {layer.name}: drive {layer.drive}{own}{inh}")
            if s.shared_schemas:
                lines.append(f"{pad}    presents shared schemas: {', '.join(s.shared_schemas)}")
            if s.evaluation:
                lines.append(f"{pad}    evaluation: {s.evaluation}")
            for sup in s.supporting:
                show(sup, depth + 1, seen)

        show(self.root.name, 0, set())
        return "\n".join(lines)
