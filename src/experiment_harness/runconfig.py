"""Configuration of a run: world, robot and tree parameters, loaded and checked in one place.

Every error names the file and the field, so a user can fix a YAML mistake without a
traceback. The loaded text of every file is kept, so that a recording carries what is
needed to reproduce its run.
"""
from __future__ import annotations

import math
import os

import yaml

from khepera_sim import config as sim_config

from strategy_trees.registry import load_tree

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The defaults ship inside the packages: the simulator's files with the simulator, the
# experiment settings here, each tree's parameters beside the tree (StrategyTree.params_file).
DEFAULTS = {
    "world.yaml": sim_config.DEFAULT_WORLD,
    "khepera.yaml": sim_config.DEFAULT_ROBOT,
    "experiments.yaml": os.path.join(os.path.dirname(os.path.abspath(__file__)), "experiments.yaml"),
}


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file and field."""


def default_path(name: str) -> str:
    """The packaged default file `name` (world.yaml, khepera.yaml, experiments.yaml)."""
    return str(DEFAULTS[name])


def _read_yaml(path: str):
    try:
        with open(path) as handle:
            text = handle.read()
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    try:
        return yaml.safe_load(text), text
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None


def _sections_of(tree, derived: dict) -> dict[str, set[str]]:
    """Which parameters each section of the tree's YAML may hold: the schemas' defaults."""
    allowed: dict[str, set[str]] = {}
    users = [(layer.drive_class, layer.params) for layer in tree.all_layers().values()]
    users += [(spec.cls, spec.params) for spec in tree.all_schemas().values()]
    for cls, section in users:
        if section:
            allowed.setdefault(section, set()).update(getattr(cls, "defaults", {}))
    # These are given to the schemas by the composition (from the world and robot files).
    injected = {"world", "camera"}
    # Derived parameters (StrategyTree.derived_params) may be given too: a file's value wins.
    return {section: keys - injected for section, keys in allowed.items()}


def check_tree_params(path: str, data, tree, world: dict, derived: dict) -> dict:
    """Refuse unknown sections/fields, non-finite numbers and unknown landmark names."""
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    allowed = _sections_of(tree, derived)
    landmark_names = {lm["name"] for lm in world.get("landmarks", [])}
    for section, values in data.items():
        if section not in allowed:
            raise ConfigError(f"{path}: {section}: unknown section; valid: {', '.join(sorted(allowed))}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {section}: expected a mapping of parameters")
        for key, value in values.items():
            field = f"{section}.{key}"
            if key not in allowed[section]:
                raise ConfigError(f"{path}: {field}: unknown field; valid: {', '.join(sorted(allowed[section]))}")
            if key == "sequence":
                if not isinstance(value, list) or not value or not all(v in landmark_names for v in value):
                    raise ConfigError(
                        f"{path}: {field}: must be a list of landmark names of the world "
                        f"({', '.join(sorted(landmark_names))}), got {value!r}"
                    )
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{path}: {field}: must be a finite number, got {value!r}")
    return data


def load(tree: str, world_file: str | None = None, robot_file: str | None = None,
         params_file: str | None = None, robot_overrides: dict | None = None,
         base_param_files: list | None = None) -> dict:
    """Load and check everything a run of `tree` needs.

    base_param_files replaces the parameter files of the trees this one is built on
    (replay uses the recorded copies). Returns {"world", "robot", "params", "files":
    {role: {"path", "text"}}, ...}.
    """
    spec = load_tree(tree)
    world_file = world_file or default_path("world.yaml")
    robot_file = robot_file or default_path("khepera.yaml")
    # A tree's parameters: those of the trees it is built on, then its own file.
    below = spec.built_on.param_files() if spec.built_on else []
    own = params_file or spec.params_file
    param_files = (list(base_param_files) if base_param_files is not None else below) + ([own] if own else [])
    overrides = {**_overrides_of(spec), **(robot_overrides or {})}
    try:
        sim = sim_config.load_config(world_file, robot_file, robot_overrides=overrides or None)
    except sim_config.ConfigError as err:
        raise ConfigError(str(err)) from None
    world, robot = sim.world, sim.robot
    derived = spec.derive_params({"world": world, "robot": robot})
    params: dict = {}
    files = {"world": world_file, "robot": robot_file}
    for i, path in enumerate(param_files):
        data, _ = _read_yaml(path)
        params.update(check_tree_params(path, data, spec, world, derived))
        files[f"params{i}" if i < len(param_files) - 1 else "params"] = path
    texts = {}
    for role, path in files.items():
        with open(path) as handle:
            texts[role] = {"path": _recorded_path(path), "text": handle.read()}
    return {"tree": tree, "world": world, "robot": robot, "params": params, "files": texts,
            "robot_overrides": overrides}


def _overrides_of(tree) -> dict:
    """Robot-file changes of the tree and of the trees it is built on (its own win)."""
    below = _overrides_of(tree.built_on) if tree.built_on else {}
    return {**below, **tree.robot_overrides}


def _recorded_path(path: str) -> str:
    """Paths inside the checkout are kept relative to it (a recording stays portable)."""
    path = os.path.abspath(path)
    return os.path.relpath(path, REPO) if path.startswith(REPO + os.sep) else path


def build_graphs(tree: str, strategy: str, cfg: dict) -> list:
    """One schema graph per robot of the world, for the given strategy of the tree."""
    return load_tree(tree).build_graphs(strategy, cfg)


def abs_path(path: str) -> str:
    """A path from the config's `files` (relative to the repository) as an absolute path."""
    return path if os.path.isabs(path) else os.path.join(REPO, path)
