"""Experiment settings (experiment_harness/experiments.yaml): trials and trial length per tree."""
from __future__ import annotations

import math

import yaml

from .runconfig import ConfigError, default_path
from strategy_trees.registry import available_trees

FIELDS = {"trials": int, "duration": float}


def settings(name: str, tree, path: str | None = None) -> dict:
    """Trials and duration for tree `name`: experiments.yaml's entry, else the tree's defaults."""
    return load(path).get(name) or {"trials": tree.trials, "duration": tree.duration}


def load(path: str | None = None) -> dict:
    """{tree: {"trials": int, "duration": float}}, checked; errors name file and field."""
    path = path or default_path("experiments.yaml")
    try:
        with open(path) as handle:
            data = yaml.safe_load(handle)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of trees")
    out = {}
    for tree, values in data.items():
        if tree not in available_trees():
            raise ConfigError(f"{path}: {tree}: unknown tree; valid: {', '.join(available_trees())}")
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {tree}: expected a mapping")
        for key in values:
            if key not in FIELDS:
                raise ConfigError(f"{path}: {tree}.{key}: unknown field; valid: {', '.join(FIELDS)}")
        entry = {}
        for key, kind in FIELDS.items():
            value = values.get(key)
            if value is None:
                raise ConfigError(f"{path}: {tree}.{key}: missing field")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{path}: {tree}.{key}: must be a positive number, got {value!r}")
            if kind is int and int(value) != value:
                raise ConfigError(f"{path}: {tree}.{key}: must be a whole number, got {value!r}")
            entry[key] = kind(value)
        out[tree] = entry
    return out
