"""Re-running a recorded run from its bag alone, and finding where two runs diverge.

A bag written by `bringup.py --record` carries the run's configuration files (by role:
world, robot, params...), tree, strategy, seed, duration, hosting and faults. `rebuild`
writes those files back, applies `--set` changes, and `replay` runs the same
configuration again while recording it, then compares the pose traces tick by tick.
"""
from __future__ import annotations

import math
import os
import tempfile

import yaml

from recording.bagreader import load_run

from . import runconfig


class ReplayError(ValueError):
    """A bag that cannot be replayed (no run configuration) or a malformed --set."""


def parse_set(text: str):
    """'params:move.speed=0.1' -> ("params", ["move", "speed"], 0.1)."""
    try:
        target, value = text.split("=", 1)
        role, path = target.split(":", 1)
    except ValueError:
        raise ReplayError(f"--set {text!r}: expected ROLE:field.path=value, e.g. params:move.speed=0.1") from None
    keys = [k for k in path.split(".") if k]
    if not keys:
        raise ReplayError(f"--set {text!r}: empty field path")
    return role, keys, yaml.safe_load(value)


def _apply(data, keys, value, where):
    node = data
    for key in keys[:-1]:
        if isinstance(node, list) and key.isdigit() and int(key) < len(node):
            node = node[int(key)]
        elif isinstance(node, dict) and key in node:
            node = node[key]
        else:
            raise ReplayError(f"--set {where}: no field {key!r}")
    last = keys[-1]
    if isinstance(node, list) and last.isdigit() and int(last) < len(node):
        node[int(last)] = value
    elif isinstance(node, dict) and last in node:
        node[last] = value
    else:
        raise ReplayError(f"--set {where}: no field {last!r}")


def rebuild(run_config: dict, changes=(), directory: str | None = None) -> tuple[dict, dict]:
    """Write the recorded configuration files (with `changes` applied) into `directory`.

    Returns (cfg as runconfig.load gives it, the run description).
    """
    texts = run_config.get("config_by_role")
    if not texts or "tree" not in run_config:
        raise ReplayError("the bag carries no run configuration (was it recorded with bringup.py --record?)")
    directory = directory or tempfile.mkdtemp(prefix="replay_")
    os.makedirs(directory, exist_ok=True)
    data = {role: yaml.safe_load(text) for role, text in texts.items()}
    for role, keys, value in changes:
        if role not in data:
            raise ReplayError(f"--set: unknown file role {role!r}; recorded: {', '.join(sorted(data))}")
        _apply(data[role], keys, value, f"{role}:{'.'.join(keys)}")
    paths = {}
    for role, content in data.items():
        paths[role] = os.path.join(directory, f"{role}.yaml")
        with open(paths[role], "w") as handle:
            if any(c[0] == role for c in changes):
                yaml.safe_dump(content, handle, sort_keys=False)
            else:
                handle.write(texts[role])  # untouched: byte for byte what was recorded
    bases = sorted((r for r in paths if r.startswith("params") and r != "params"), key=lambda r: int(r[6:] or 0))
    cfg = runconfig.load(run_config["tree"], world_file=paths["world"], robot_file=paths["robot"],
                         params_file=paths["params"], base_param_files=[paths[r] for r in bases])
    return cfg, run_config


def first_divergence(recorded, replayed, tolerance: float = 0.0):
    """The first trial tick at which a robot's pose differs, or None when the traces agree.

    recorded/replayed: bagreader Run objects. Ticks are compared relative to each run's
    trial start. Returns {"tick", "time", "robot", "recorded", "replayed"} or, when one
    trace is shorter, the first tick missing in one of them.
    """
    def trace(run, robot):
        start = run.trials[0]["start_tick"] if run.trials else 0
        p = run.pose.get(robot)
        if p is None:
            return {}
        return {int(k) - start: (float(x), float(y), float(a)) for k, x, y, a in zip(p["ticks"], p["x"], p["y"], p["yaw"])}

    best = None
    for robot in sorted(set(recorded.pose) | set(replayed.pose)):
        a, b = trace(recorded, robot), trace(replayed, robot)
        for k in sorted(set(a) | set(b)):
            pa, pb = a.get(k), b.get(k)
            same = pa is not None and pb is not None and all(
                abs(u - v) <= tolerance for u, v in zip(pa, pb))
            if not same:
                if best is None or k < best["tick"]:
                    best = {"tick": k, "time": round(k * 0.064, 3), "robot": robot, "recorded": pa, "replayed": pb}
                break
    return best


def trajectory_hash(run) -> str | None:
    """The trajectory sha256 the simulator announced at the end of the run's trial."""
    for ev in reversed(run.events):
        if ev.get("type") == "trial_end" and ev.get("trajectory_sha256"):
            return ev["trajectory_sha256"]
    return None


def load(bag: str):
    """The recorded Run (with its run configuration) or ReplayError."""
    try:
        run = load_run(bag)
    except Exception as err:  # noqa: BLE001 - a missing or broken bag: say so in one line
        raise ReplayError(f"{bag}: cannot read the bag: {err}") from None
    if not run.run_config:
        raise ReplayError(f"{bag}: the bag carries no run configuration (record with bringup.py --record)")
    return run


def is_finite_pose(p) -> bool:
    return p is not None and all(math.isfinite(v) for v in p)
