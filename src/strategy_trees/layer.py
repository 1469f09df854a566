"""Declarations of schemas and layers: the one source of truth for both the strategy tree and
the schema graph composed from it.

A :class:`SchemaSpec` says how a tree uses a schema (its class, the section of the tree's
parameter file it reads, what activates it, whose percepts it reads); a :class:`Layer`
says which drive represents a behavioural layer, what activates that drive, which
competences it activates, which drives it inhibits and which schemas the layer brings into
the tree. Both remember where they were declared, so that a mistake in a user's tree is
reported with the user's file and line.
"""
from __future__ import annotations

import inspect
import os
from dataclasses import dataclass, field

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def declared_at() -> str:
    """'file:line' of the first caller outside this package (where a declaration was written)."""
    frame = inspect.currentframe()
    try:
        while frame is not None:
            filename = frame.f_code.co_filename
            # "<string>": the __init__ that dataclasses generate; skip it like our own frames.
            if not filename.startswith("<") and os.path.dirname(os.path.abspath(filename)) != _PACKAGE_DIR:
                return f"{filename}:{frame.f_lineno}"
            frame = frame.f_back
        return "<unknown>"
    finally:
        del frame  # frames hold references to every local of the stack


def _edges(value, what: str, origin: str) -> tuple:
    """(name, weight) pairs from a list of pairs or of bare names (weight 1.0)."""
    out = []
    for item in value:
        name, weight = (item, 1.0) if isinstance(item, str) else tuple(item)
        if not isinstance(name, str) or isinstance(weight, bool) or not isinstance(weight, (int, float)):
            raise TypeError(f"{origin}: {what}: expected (schema name, weight), got {item!r}")
        out.append((name, float(weight)))
    return tuple(out)


def _names(value, what: str, origin: str) -> tuple:
    if isinstance(value, str):
        value = (value,)
    out = tuple(value)
    for name in out:
        if not isinstance(name, str):
            raise TypeError(f"{origin}: {what}: expected schema names, got {name!r}")
    return out


@dataclass(frozen=True)
class SchemaSpec:
    """How a tree uses one schema (a sense, memory or competence; drives belong to layers).

    name: the schema's name in every graph (its ROS node name).
    cls: its class, derived from one of the six kinds of `schema_nodes`.
    params: the section of the tree's parameter file holding its parameters (or None).
    sources: activation edges into it, (schema, weight) or bare names (weight 1.0).
    threshold: the weighted activation at which it evaluates.
    reads: schemas whose percepts it fetches when activated.
    if_present: (schema, weight) edges that exist only in controllers that contain that
        schema (activation and percept both): a memory that a higher layer feeds.
    """

    name: str
    cls: type
    params: str | None = None
    sources: tuple = ()
    threshold: float = 1.0
    reads: tuple = ()
    if_present: tuple = ()
    origin: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        origin = self.origin or declared_at()
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "sources", _edges(self.sources, f"schema {self.name}: sources", origin))
        object.__setattr__(self, "reads", _names(self.reads, f"schema {self.name}: reads", origin))
        object.__setattr__(self, "if_present", _edges(self.if_present, f"schema {self.name}: if_present", origin))


@dataclass(frozen=True)
class Layer:
    """One behavioural layer, represented by its drive (paper section 4).

    drive, drive_class, params: the drive's name, class and parameter section.
    sources: activation edges into the drive; the drive also reads each source's percept.
    competences: the competences the drive activates (they read its percept, the command).
    inhibits: drives this layer suppresses while its drive fires (drives of layers that are
        not part of a controller are ignored there: a lower strategy runs without them).
    inhibited_by: drives of other layers that suppress this one while they fire: a new
        layer that ranks below some existing layers (a reflex such as touching a full
        feeder) says so here, without editing those layers' declarations.
    threshold: the drive's activation threshold.
    owns: the schemas this layer brings into the tree (drawn and hosted with it); later
        layers may use them too.
    memories: memories the drive reads without being activated by them.
    """

    name: str
    drive: str
    drive_class: type
    params: str | None = None
    sources: tuple = ()
    competences: tuple = ()
    inhibits: tuple = ()
    inhibited_by: tuple = ()
    threshold: float = 1.0
    owns: tuple = ()
    memories: tuple = ()
    origin: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        origin = self.origin or declared_at()
        object.__setattr__(self, "origin", origin)
        what = f"layer {self.name}"
        object.__setattr__(self, "sources", _edges(self.sources, f"{what}: sources", origin))
        for attr in ("competences", "inhibits", "inhibited_by", "owns", "memories"):
            object.__setattr__(self, attr, _names(getattr(self, attr), f"{what}: {attr}", origin))

    def uses(self) -> list[str]:
        """Every schema this layer names (besides its drive)."""
        return [s for s, _ in self.sources] + list(self.competences) + list(self.owns) + list(self.memories)
