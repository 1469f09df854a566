"""The methodology: trees of self-contained strategies, their layers, and viability tests.

`tree` declares strategy trees as data (design phase), `composition` turns a strategy's
layers into one robot's schema graph (implementation phase), `viability` compares a
strategy with its predecessor (evaluation phase), `registry` finds trees by name or file,
`display` draws trees and graphs.
"""
from .layer import Layer, SchemaSpec
from .tree import Strategy, StrategyTree, TreeError

__all__ = ["Layer", "SchemaSpec", "Strategy", "StrategyTree", "TreeError", "compose", "build_graphs",
           "load_tree", "available_trees", "UnknownTree"]


def __getattr__(name):
    # Why lazy: composition imports the framework's sensor schemas (and their ROS message
    # types); declaring a tree needs neither.
    if name in ("compose", "build_graphs"):
        from . import composition
        return getattr(composition, name)
    if name in ("load_tree", "available_trees", "UnknownTree"):
        from . import registry
        return getattr(registry, name)
    raise AttributeError(name)
