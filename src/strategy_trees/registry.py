"""The registry of strategy trees: name -> module with TREE and build_graph."""
from __future__ import annotations

import importlib

TREES = {
    "foraging": "paper_trees.foraging",
    "conflict": "paper_trees.conflict",
}


class UnknownTree(ValueError):
    """A tree name that is not in the registry."""


def tree_module(name: str):
    """The module implementing tree `name` (TREE, build_graph, ...)."""
    if name not in TREES:
        raise UnknownTree(f"unknown strategy tree {name!r}; valid trees: {', '.join(TREES)}")
    return importlib.import_module(TREES[name])


def check_tree(name: str) -> None:
    """Check tree `name` together with the trees it is built on (TreeError if inconsistent)."""
    module = tree_module(name)
    base = set()
    for other in getattr(module, "BUILT_ON", ()):
        base |= tree_module(other).TREE.drives()
    module.TREE.check(base_drives=base)
