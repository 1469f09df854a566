"""Load and validate the simulator's YAML files (khepera_sim/defaults/world.yaml, khepera_sim/defaults/khepera.yaml).

World geometry is checked too (arena.py): everything inside the arena, nothing overlapping,
landmarks on the walls, every start a seed can draw in free space.

Validation is declarative: a spec is a dict of field -> validator (nested dicts for
sub-mappings, `ListOf` for lists). Every mistake raises `ConfigError` naming the file and the
dotted field path, e.g. "khepera_sim/defaults/world.yaml: feeder.radius: must be > 0, got -0.1", so the
CLI can print one line instead of a traceback.
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import yaml

from .arena import (WALL_NAMES, box_corners, corner_walls, half_extents, landmark_panels,
                    point_polygon_distance, polygon_distance, square)

# The default files ship inside the package (found the same way in a checkout and in an
# installed wheel); a user passes their own with --world / --robot-config.
CONFIG_DIR = Path(str(resources.files("khepera_sim") / "defaults"))
DEFAULT_WORLD = CONFIG_DIR / "world.yaml"
DEFAULT_ROBOT = CONFIG_DIR / "khepera.yaml"


class ConfigError(ValueError):
    """A user mistake in a config file; the message names the file and the field path."""


class _FieldError(Exception):
    """Internal: a validation failure at a field path, turned into ConfigError with the file."""

    def __init__(self, path: str, message: str):
        super().__init__(message)
        self.path = path
        self.message = message


# ---------------------------------------------------------------- leaf validators

def _number(value, path):
    # bool is an int in Python: "true" must not pass as a size.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _FieldError(path, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise _FieldError(path, f"must be finite, got {value!r}")
    return float(value)


def num(value, path):
    """Any finite number."""
    return _number(value, path)


def pos(value, path):
    """A number > 0 (sizes, periods)."""
    value = _number(value, path)
    if value <= 0:
        raise _FieldError(path, f"must be > 0, got {value:g}")
    return value


def nonneg(value, path):
    """A number >= 0 (noise levels, rates, jitter)."""
    value = _number(value, path)
    if value < 0:
        raise _FieldError(path, f"must be >= 0, got {value:g}")
    return value


def fraction(value, path):
    """A number in [0, 1] (shading factors)."""
    value = _number(value, path)
    if not 0.0 <= value <= 1.0:
        raise _FieldError(path, f"must be within [0, 1], got {value:g}")
    return value


def pos_int(value, path):
    """An integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise _FieldError(path, f"must be an integer, got {value!r}")
    if value < 1:
        raise _FieldError(path, f"must be >= 1, got {value}")
    return value


def string(value, path):
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise _FieldError(path, f"must be a non-empty string, got {value!r}")
    return value


def vec(n, item=num):
    """A list of exactly n items, each checked by `item`."""
    def check(value, path):
        if not isinstance(value, list) or len(value) != n:
            raise _FieldError(path, f"must be a list of {n} numbers, got {value!r}")
        return [item(v, f"{path}[{i}]") for i, v in enumerate(value)]
    return check


def colour(value, path):
    """An rgb8 triple of integers 0..255."""
    if not isinstance(value, list) or len(value) != 3:
        raise _FieldError(path, f"must be a list of 3 integers 0..255, got {value!r}")
    for i, c in enumerate(value):
        if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c <= 255:
            raise _FieldError(f"{path}[{i}]", f"must be an integer 0..255, got {c!r}")
    return list(value)


class ListOf:
    """A list whose items all match one spec; min/max length."""

    def __init__(self, spec, min_len=0, max_len=None):
        self.spec, self.min_len, self.max_len = spec, min_len, max_len

    def __call__(self, value, path):
        if not isinstance(value, list):
            raise _FieldError(path, f"must be a list, got {value!r}")
        if len(value) < self.min_len or (self.max_len is not None and len(value) > self.max_len):
            bound = f"{self.min_len}..{self.max_len}" if self.max_len is not None else f">= {self.min_len}"
            raise _FieldError(path, f"must have {bound} entries, got {len(value)}")
        return [_check(self.spec, v, f"{path}[{i}]") for i, v in enumerate(value)]


def _check(spec, value, path):
    if isinstance(spec, dict):
        if not isinstance(value, dict):
            raise _FieldError(path or "(top level)", f"must be a mapping, got {value!r}")
        unknown = sorted(set(value) - set(spec), key=str)
        if unknown:
            where = f"{path}.{unknown[0]}" if path else str(unknown[0])
            raise _FieldError(where, f"unknown field (known: {', '.join(spec)})")
        out = {}
        for key, sub in spec.items():
            where = f"{path}.{key}" if path else key
            if key not in value:
                raise _FieldError(where, "missing field")
            out[key] = _check(sub, value[key], where)
        return out
    return spec(value, path)


# ---------------------------------------------------------------- specs

def arena_size(value, path):
    """A square's side (a number > 0) or a rectangle's [width, height]."""
    if isinstance(value, list):
        return vec(2, pos)(value, path)
    return pos(value, path)


def one_of(*choices):
    """A string among `choices`."""
    def check(value, path):
        if value not in choices:
            raise _FieldError(path, f"must be one of {', '.join(choices)}, got {value!r}")
        return value
    return check


_CORNER_PANEL = {"name": string, "corner": vec(2), "colour": colour, "extent": pos}
_WALL_PANEL = {"name": string, "wall": one_of(*WALL_NAMES), "at": num, "colour": colour, "extent": pos}


def landmark(value, path):
    """A corner panel ({name, corner, extent, colour}) or a wall panel ({name, wall, at, extent, colour})."""
    if isinstance(value, dict) and "wall" in value:
        return _check(_WALL_PANEL, value, path)
    if isinstance(value, dict) and "corner" not in value:
        raise _FieldError(path, "needs `corner: [x, y]` (a corner panel) or `wall: north|east|south|west` "
                                "with `at` (a wall panel)")
    return _check(_CORNER_PANEL, value, path)


WORLD_SPEC = {
    "arena": {
        "size": arena_size,
        "wall_thickness": pos,
        "wall_colour": colour,
        "shading": {"north": fraction, "east": fraction, "south": fraction, "west": fraction},
    },
    "landmarks": ListOf(landmark),
    "feeder": {
        "position": vec(2),
        "radius": pos,
        "colour_full": colour,
        "colour_empty": colour,
        "contact_distance": nonneg,
        "refill_time": nonneg,
    },
    "obstacles": ListOf({"name": string, "centre": vec(2), "size": vec(2, pos), "yaw": num, "colour": colour}),
    "robots": ListOf({"name": string, "pose": vec(3), "jitter_xy": nonneg, "jitter_yaw": nonneg,
                      "strength": nonneg, "colour": colour}, min_len=1, max_len=2),
}

ROBOT_SPEC = {
    "tick_period": pos,
    "physics_substeps": pos_int,
    "physics_iterations": pos_int,
    "collision_slop": nonneg,
    "collision_bias": fraction,
    "command_timeout": pos,
    "start_timeout": pos,
    "watchdog_period": pos,
    "body": {"diameter": pos, "mass": pos},
    "wheels": {"base": pos, "radius": pos, "max_speed": pos, "noise_sd": nonneg},
    "ir": {"source": string, "angles_deg": vec(6), "max_range": pos, "amplitude": pos, "offset": nonneg,
           "scale": pos, "max_value": pos, "noise_sd": nonneg},
    "camera": {"pixels": pos_int, "fov_deg": pos, "noise_sd": nonneg},
    "energy": {"initial": pos, "max": pos, "decay_per_tick": nonneg},
    "injury": {"proximity": nonneg, "rate": nonneg, "threshold": pos},
    "node": {"markers_every_ticks": pos_int, "warn_throttle": pos, "teleop_hold_ticks": pos_int},
    "wander": {"speed": num, "turn_rate": num, "obstacle_range": pos},
}


# ---------------------------------------------------------------- semantic checks

def _check_world(cfg, robot_radius: float = 0.0):
    """Geometry a world must have: everything inside the arena, nothing overlapping, landmarks
    on the walls, start boxes (pose +/- jitter_xy, plus the robot's radius) in free space."""
    hx, hy = half_extents(cfg["arena"])
    _check_landmarks(cfg, hx, hy)
    boxes = [box_corners(ob["centre"], ob["size"], ob["yaw"]) for ob in cfg["obstacles"]]
    _check_obstacles(cfg, boxes, hx, hy)
    _check_feeder(cfg, boxes, hx, hy)
    _check_starts(cfg, boxes, hx, hy, robot_radius)


def _unique_names(items, field):
    names = [it["name"] for it in items]
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise _FieldError(f"{field}[{i}].name", f"duplicate name {name!r}")


def _check_landmarks(cfg, hx, hy):
    _unique_names(cfg["landmarks"], "landmarks")
    for i, lm in enumerate(cfg["landmarks"]):
        if "corner" in lm:
            if corner_walls(lm["corner"], hx, hy) is None:
                raise _FieldError(f"landmarks[{i}].corner",
                                  f"must be an arena corner (+/-{hx:g}, +/-{hy:g}), got {lm['corner']}")
            if lm["extent"] > 2 * min(hx, hy):
                raise _FieldError(f"landmarks[{i}].extent",
                                  f"must be <= the shorter wall ({2 * min(hx, hy):g} m), got {lm['extent']:g}")
        else:
            half_wall = hx if lm["wall"] in ("north", "south") else hy
            if abs(lm["at"]) + lm["extent"] / 2 > half_wall + 1e-9:
                raise _FieldError(f"landmarks[{i}].at", f"panel ({lm['at']:g} +/- {lm['extent'] / 2:g} m) must lie "
                                  f"on the {lm['wall']} wall (+/-{half_wall:g} m)")
    by_wall = {}
    for p in landmark_panels(cfg):
        by_wall.setdefault(p.wall, []).append(p)
    for wall, panels in by_wall.items():
        panels.sort(key=lambda p: p.d0)
        for a, b in zip(panels, panels[1:]):
            if b.d0 < a.d1 - 1e-9:
                later, first = (a, b) if a.landmark > b.landmark else (b, a)   # name the later entry
                raise _FieldError(f"landmarks[{later.landmark}]", f"overlaps landmark {first.name!r} on the {wall} wall")


def _inside(points, hx, hy, margin=0.0):
    return all(abs(x) + margin <= hx and abs(y) + margin <= hy for x, y in points)


def _check_obstacles(cfg, boxes, hx, hy):
    for i, box in enumerate(boxes):
        if not _inside(box, hx, hy):
            raise _FieldError(f"obstacles[{i}].centre", "obstacle must lie inside the arena "
                              f"(+/-{hx:g}, +/-{hy:g}); its corners reach {_furthest(box)}")
        for j in range(i):
            if polygon_distance(box, boxes[j]) <= 0.0:
                raise _FieldError(f"obstacles[{i}]", f"overlaps obstacle {cfg['obstacles'][j]['name']!r}")


def _furthest(points):
    x, y = max(points, key=lambda p: max(abs(p[0]), abs(p[1])))
    return f"({x:.3f}, {y:.3f})"


def _check_feeder(cfg, boxes, hx, hy):
    f = cfg["feeder"]
    if not _inside([f["position"]], hx, hy, f["radius"]):
        raise _FieldError("feeder.position", f"feeder must lie inside the arena, got {f['position']}")
    for j, box in enumerate(boxes):
        if point_polygon_distance(f["position"], box) <= f["radius"]:
            raise _FieldError("feeder.position", f"feeder overlaps obstacle {cfg['obstacles'][j]['name']!r}")


def _check_starts(cfg, boxes, hx, hy, r):
    """Every start a trial can draw (pose +/- jitter_xy) must leave the robot's body free."""
    _unique_names(cfg["robots"], "robots")
    f = cfg["feeder"]
    starts = []
    for i, rb in enumerate(cfg["robots"]):
        x, y = rb["pose"][0], rb["pose"][1]
        if not _inside([(x, y)], hx, hy, r):
            raise _FieldError(f"robots[{i}].pose", f"must lie inside the arena, got {rb['pose']}")
        for j, box in enumerate(boxes):
            if point_polygon_distance((x, y), box) < r:
                raise _FieldError(f"robots[{i}].pose", f"start inside obstacle {cfg['obstacles'][j]['name']!r}")
        if math.hypot(x - f["position"][0], y - f["position"][1]) < r + f["radius"]:
            raise _FieldError(f"robots[{i}].pose", "start inside the feeder")
        j_xy = rb["jitter_xy"]
        box = square(x, y, j_xy)
        if not _inside(box, hx, hy, r):
            raise _FieldError(f"robots[{i}].jitter_xy", f"a start within +/-{j_xy:g} m of {rb['pose'][:2]} "
                              "puts the robot past a wall")
        for j, ob in enumerate(boxes):
            if polygon_distance(box, ob) < r:
                raise _FieldError(f"robots[{i}].jitter_xy", f"a start within +/-{j_xy:g} m of {rb['pose'][:2]} "
                                  f"puts the robot into obstacle {cfg['obstacles'][j]['name']!r}")
        if point_polygon_distance(f["position"], box) < r + f["radius"]:
            raise _FieldError(f"robots[{i}].jitter_xy", f"a start within +/-{j_xy:g} m of {rb['pose'][:2]} "
                              "puts the robot into the feeder")
        for k, other in enumerate(starts):
            if polygon_distance(box, other) < 2 * r:
                raise _FieldError(f"robots[{i}].jitter_xy", f"its start box lets it start overlapping robot "
                                  f"{cfg['robots'][k]['name']!r}")
        starts.append(box)


def validate_world(data, shown: str, robot_radius: float) -> dict:
    """Validate a world mapping (as parsed from YAML); ConfigError naming `shown` and the field."""
    try:
        cfg = _check(WORLD_SPEC, data, "")
        _check_world(cfg, robot_radius)
    except _FieldError as exc:
        raise ConfigError(f"{shown}: {exc.path}: {exc.message}") from None
    return cfg

def _check_robot(cfg):
    ir = cfg["ir"]
    if ir["max_value"] > ir["amplitude"] * math.exp(ir["offset"] / ir["scale"]):
        raise _FieldError("ir.max_value", "must be <= the curve's value at distance 0")
    if cfg["energy"]["initial"] > cfg["energy"]["max"]:
        raise _FieldError("energy.initial", f"must be <= energy.max ({cfg['energy']['max']:g})")
    if cfg["camera"]["fov_deg"] >= 360:
        raise _FieldError("camera.fov_deg", f"must be < 360, got {cfg['camera']['fov_deg']:g}")


# ---------------------------------------------------------------- loading

def _display(path: Path) -> str:
    # Relative to the working directory when possible: "khepera_sim/defaults/world.yaml" reads best.
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if rel.startswith("..") else rel


def _merge(base, overrides, path=""):
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _merge(base[key], value, f"{path}{key}.")
        else:
            base[key] = value
    return base


# text -> what yaml.safe_load made of it: a process loads the same two files for every
# session (the runner's configuration, then each session's simulator), and parsing them is
# most of the cost (~40 ms each); each caller gets its own copy.
_PARSED: dict = {}


def _parsed(text: str):
    raw = _PARSED.get(text)
    if raw is None:
        raw = _PARSED[text] = yaml.safe_load(text)
        if len(_PARSED) > 32:              # a bounded cache: tests load many files
            del _PARSED[next(iter(_PARSED))]
    return copy.deepcopy(raw)


def load_yaml(path, spec, semantic=None, overrides=None) -> dict:
    """Read `path`, apply `overrides` (nested dict), validate against `spec`; ConfigError on failure."""
    path = Path(path)
    shown = _display(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{shown}: cannot read file: {exc.strerror}") from None
    try:
        raw = _parsed(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{shown}: malformed YAML{where}: {problem}") from None
    if raw is None:
        raw = {}
    try:
        if overrides:
            if not isinstance(raw, dict):
                raise _FieldError("(top level)", f"must be a mapping, got {raw!r}")
            raw = _merge(copy.deepcopy(raw), overrides)
        cfg = _check(spec, raw, "")
        if semantic:
            semantic(cfg)
    except _FieldError as exc:
        raise ConfigError(f"{shown}: {exc.path}: {exc.message}") from None
    return cfg


@dataclass(frozen=True)
class SimConfig:
    """Both validated config files: `world` (arena etc.) and `robot` (Khepera and timing)."""

    world: dict
    robot: dict
    world_path: str
    robot_path: str


def load_config(world_path=None, robot_path=None, robot_overrides=None, world_overrides=None) -> SimConfig:
    """Load khepera_sim/defaults/world.yaml and khepera_sim/defaults/khepera.yaml (or the given files) into a SimConfig.

    `robot_overrides` / `world_overrides` are nested dicts merged over the file before
    validation, e.g. {"energy": {"decay_per_tick": 0.0}} for the conflict experiment.
    """
    world_path = Path(world_path) if world_path else DEFAULT_WORLD
    robot_path = Path(robot_path) if robot_path else DEFAULT_ROBOT
    robot = load_yaml(robot_path, ROBOT_SPEC, _check_robot, robot_overrides)
    radius = robot["body"]["diameter"] / 2.0   # start poses must leave the body free
    world = load_yaml(world_path, WORLD_SPEC, lambda cfg: _check_world(cfg, radius), world_overrides)
    return SimConfig(world, robot, str(world_path), str(robot_path))
