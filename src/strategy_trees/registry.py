"""Finding strategy trees: by name among the installed ones, or as a Python file.

A package makes a tree available by name through the entry-point group `ENTRY_POINT_GROUP`
(`pyproject.toml`: `[project.entry-points."khepera_schemas.trees"] mytree =
"my_package.my_module:TREE"`); a file `path/to/my_tree.py` that defines `TREE` works
without any installing. Every script takes either (`bringup.py path/to/my_tree.py`).
A mistake in a user's file is reported with that file and line, without a traceback.
"""
from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import sys
import traceback

from .tree import StrategyTree, TreeError

ENTRY_POINT_GROUP = "khepera_schemas.trees"
# The paper's trees, known even without an installed distribution (a plain checkout).
BUILTIN = {
    "foraging": "paper_trees.foraging:TREE",
    "conflict": "paper_trees.conflict:TREE",
}


class UnknownTree(ValueError):
    """A tree name that is neither installed nor a file."""


def available_trees() -> dict[str, str]:
    """Tree name -> 'module:attribute', the built-in trees and every installed plug-in."""
    out = dict(BUILTIN)
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(entry.name, entry.value)
    return out


def is_file(spec: str) -> bool:
    return spec.endswith(".py") or os.sep in spec


def load_tree(spec: str) -> StrategyTree:
    """The tree named `spec`, or defined as TREE by the Python file `spec`; checked."""
    tree = _load_file(spec) if is_file(spec) else _load_named(spec)
    tree.check()
    return tree


def _load_named(name: str) -> StrategyTree:
    # A built-in name wins over any plug-in of that name (available_trees), so it needs no
    # scan of the installed distributions' entry points (~50 ms, once per Session).
    trees = {name: BUILTIN[name]} if name in BUILTIN else available_trees()
    if name not in trees:
        raise UnknownTree(f"unknown strategy tree {name!r}; valid trees: {', '.join(trees)} "
                          "(or a path to a Python file that defines TREE)")
    module_name, _, attr = trees[name].partition(":")
    tree = getattr(importlib.import_module(module_name), attr or "TREE")
    return _checked_type(tree, trees[name])


def _load_file(path: str) -> StrategyTree:
    """Import a user's tree file as a module named after the file.

    Its folder goes on sys.path and on PYTHONPATH, so that child processes (per-node
    hosting, evaluation workers) import the same schema classes by module name.
    """
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise UnknownTree(f"{path}: no such tree file")
    folder, module_name = os.path.dirname(path), os.path.splitext(os.path.basename(path))[0]
    if not module_name.isidentifier():
        raise UnknownTree(f"{path}: the file name must be a Python identifier (it becomes a module name)")
    loaded = sys.modules.get(module_name)
    if loaded is not None:
        if os.path.abspath(getattr(loaded, "__file__", "") or "") != path:
            raise UnknownTree(f"{path}: a module named {module_name!r} is already imported "
                              f"({getattr(loaded, '__file__', 'built in')}); rename the file")
        return _checked_type(getattr(loaded, "TREE", None), path)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if folder not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([folder] + parts)
    try:
        module = importlib.import_module(module_name)
    except SyntaxError as err:
        raise TreeError(f"{err.filename}:{err.lineno}: syntax error: {err.msg}") from None
    except TreeError:
        raise
    except Exception as err:  # noqa: BLE001 - any mistake in user code, reported at its line
        raise TreeError(f"{user_frame(err, folder)}: {type(err).__name__}: {err}") from None
    return _checked_type(getattr(module, "TREE", None), path)


def user_frame(err: BaseException, folder: str) -> str:
    """'file:line' of the innermost traceback frame in `folder` (else the innermost)."""
    frames = traceback.extract_tb(err.__traceback__)
    mine = [f for f in frames if os.path.abspath(f.filename).startswith(folder + os.sep)]
    frame = (mine or frames)[-1] if frames else None
    return f"{frame.filename}:{frame.lineno}" if frame else "<unknown>"


def _checked_type(tree, where: str) -> StrategyTree:
    if not isinstance(tree, StrategyTree):
        raise TreeError(f"{where}: TREE must be a strategy_trees.StrategyTree, got {type(tree).__name__}")
    return tree
