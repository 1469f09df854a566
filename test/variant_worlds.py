"""Variants of config/world.yaml's layout, in today's world format, for testing that the
foraging tree holds up in arenas it was not tuned for (issue 14).

    python test/variant_worlds.py DIR     # writes DIR/<name>.yaml for every variant

Each variant changes the default world: the feeder in another corner, obstacles
elsewhere, landmark colours exchanged and landmarks renamed, arenas of 1.2 and 2.0 m
with the landmarks in the corners, the robot's start elsewhere.
"""
from __future__ import annotations

import copy
import os
import sys

import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT = os.path.join(HERE, "..", "src", "khepera_sim", "defaults", "world.yaml")


def default_world() -> dict:
    with open(DEFAULT) as handle:
        return yaml.safe_load(handle)


def _scaled(world: dict, side: float) -> dict:
    """The world with a square arena of `side`, landmarks in its corners, everything else
    (feeder, obstacles, starts) scaled about the centre; panel extents and sizes kept."""
    out = copy.deepcopy(world)
    k = side / float(world["arena"]["size"])
    out["arena"]["size"] = side
    for lm in out["landmarks"]:
        lm["corner"] = [c * k for c in lm["corner"]]
    # The feeder keeps its distance from the walls (0.17 m): near the boundary.
    half = side / 2.0
    out["feeder"]["position"] = [_keep_gap(c, half, world) for c in world["feeder"]["position"]]
    for ob in out["obstacles"]:
        ob["centre"] = [round(c * k, 3) for c in ob["centre"]]
    for rb in out["robots"]:
        rb["pose"] = [round(rb["pose"][0] * k, 3), round(rb["pose"][1] * k, 3), rb["pose"][2]]
    return out


def _keep_gap(c: float, half: float, world: dict) -> float:
    gap = float(world["arena"]["size"]) / 2.0 - abs(c)
    return round((half - gap) * (1 if c > 0 else -1), 3)


def _feeder_at(world: dict, sx: int, sy: int) -> dict:
    out = copy.deepcopy(world)
    x, y = world["feeder"]["position"]
    out["feeder"]["position"] = [sx * abs(x), sy * abs(y)]
    return out


def variants() -> dict[str, dict]:
    """name -> world mapping (each a valid world of today's format)."""
    w = default_world()
    out = {}
    # Feeder in the north-east corner; obstacles mirrored east-west (the east box stays
    # clear of the feeder's corner).
    ne = _feeder_at(w, 1, 1)
    for ob in ne["obstacles"]:
        ob["centre"] = [-ob["centre"][0], ob["centre"][1]]
        ob["yaw"] = -ob["yaw"]
    ne["obstacles"][1]["centre"] = [0.0, -0.2]
    out["feeder_ne"] = ne
    # Feeder south-east, obstacles elsewhere, robot starting north-west.
    se = _feeder_at(w, 1, -1)
    se["obstacles"][0]["centre"] = [-0.3, 0.3]
    se["obstacles"][1]["centre"] = [0.15, 0.1]
    se["robots"][0]["pose"] = [-0.3, -0.4, 0.0]
    out["feeder_se"] = se
    # Feeder south-west, colours exchanged between panels and landmarks renamed.
    sw = _feeder_at(w, -1, -1)
    colours = [lm["colour"] for lm in sw["landmarks"]]
    for i, lm in enumerate(sw["landmarks"]):
        lm["colour"] = colours[(i + 1) % len(colours)]
        lm["name"] = f"panel_{chr(ord('a') + i)}"
    sw["obstacles"][1]["centre"] = [0.2, -0.3]
    sw["robots"][0]["pose"] = [0.4, 0.4, 3.1416]
    out["feeder_sw_renamed"] = sw
    # Default feeder (north-west), colours exchanged diagonally, obstacles moved, start east.
    nw = copy.deepcopy(w)
    by = {lm["name"]: lm for lm in nw["landmarks"]}
    by["north_west"]["colour"], by["south_east"]["colour"] = by["south_east"]["colour"], by["north_west"]["colour"]
    nw["obstacles"][0]["centre"] = [0.0, 0.3]
    nw["obstacles"][1]["centre"] = [0.3, -0.2]
    nw["robots"][0]["pose"] = [0.45, 0.2, 3.1416]
    out["colours_swapped"] = nw
    # Small and large arenas, feeder in another corner each.
    small = _scaled(_feeder_at(w, 1, -1), 1.2)
    small["robots"][0]["pose"] = [-0.25, 0.3, 0.0]
    out["arena_1.2"] = small
    large = _scaled(_feeder_at(w, -1, -1), 2.0)
    out["arena_2.0"] = large
    return {name: free_second_start(world) for name, world in out.items()}


def free_second_start(world: dict) -> dict:
    """The world with the second robot (unused by foraging, validated all the same) moved to
    the first start on a grid that the world loader accepts, if its own is not."""
    from khepera_sim.config import ConfigError, DEFAULT_ROBOT, validate_world
    radius = yaml.safe_load(open(DEFAULT_ROBOT))["body"]["diameter"] / 2.0
    try:
        validate_world(world, "variant", radius)
        return world
    except ConfigError:
        pass
    size = world["arena"]["size"]
    half = (size[0] if isinstance(size, list) else size) / 2.0 - 0.2
    steps = [-half + i * (2 * half) / 8 for i in range(9)]
    for x in steps:
        for y in steps:
            candidate = copy.deepcopy(world)
            candidate["robots"][1]["pose"] = [round(x, 3), round(y, 3), candidate["robots"][1]["pose"][2]]
            try:
                validate_world(candidate, "variant", radius)
                return candidate
            except ConfigError:
                continue
    raise ValueError("no free start for the second robot")


def write(directory: str) -> list[str]:
    os.makedirs(directory, exist_ok=True)
    paths = []
    for name, world in variants().items():
        path = os.path.join(directory, f"{name}.yaml")
        with open(path, "w") as handle:
            yaml.safe_dump(world, handle, sort_keys=False)
        paths.append(path)
    return paths


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python test/variant_worlds.py DIR")
    print("\n".join(write(sys.argv[1])))
