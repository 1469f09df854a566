"""A family of worlds: the paper's premises kept, everything else drawn from a seed.

    python scripts/worlds.py --seed S --count N --out DIR

World i of seed S is drawn from its own random stream (S, i): the same seed gives
byte-identical files, and --count 5 writes the first five files of --count 10. A candidate
is written only if the loader accepts it (khepera_sim.config.validate_world, on the YAML
text as written) and the feeder can be reached (`reachable`); otherwise it is drawn again
from the same stream. docs/worlds.md describes the family.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np
import yaml
from scipy import ndimage

from .arena import (WALL_NAMES, box_corners, half_extents, landmark_panels, point_polygon_distance,
                    polygon_distance, square)
from .config import DEFAULT_ROBOT, DEFAULT_WORLD, ConfigError, load_config, validate_world

FAMILY_HELP = """\
The family (paper sections 5.1 and 6.1; everything not listed is khepera_sim/defaults/world.yaml's):
  arena       a rectangle, each side 1.0-2.5 m; the four walls' shading factors are
              khepera_sim/defaults/world.yaml's, assigned to the walls in a random order
  landmarks   4-7 coloured panels 0.2-0.4 m long: corner panels (any of the four corners)
              and panels along any wall, >= 0.12 m of bare wall between neighbours; every
              colour saturated and >= 18 degrees (rgb direction) from every other colour
              of the world (walls, obstacles, feeder full/empty, robots, other panels), as
              the colour classifier needs
  feeder      near the boundary: in a corner or along a wall, 0.12-0.22 m from the walls
  obstacles   0-4 boxes, sides 0.08-0.25 m, any yaw, >= 0.2 m from the walls (the
              boundary stays passable), >= 0.15 m from the feeder and 0.12 m from each other
  robots      both robots (conflict uses 2) start anywhere free: start box (pose +/-
              jitter_xy 0.1 m) clear of everything by the body radius, >= 0.25 m from the
              feeder and from the other robot's box; any heading
Never written: worlds the loader refuses, and worlds whose feeder a robot cannot reach
(a free path for the robot's body on a 1 cm grid from each start to feeder contact)."""

SIDE = (1.0, 2.5)
N_LANDMARKS = (4, 7)
EXTENT = (0.2, 0.4)
PANEL_GAP = 0.12          # bare wall between panels and at wall ends: their edges are known points
MIN_COLOUR_ANGLE = 18.0   # degrees between rgb directions (the classifier needs ~10 in the darkest shading)
FEEDER_INSET = (0.12, 0.22)
N_OBSTACLES = (0, 4)
OBSTACLE_SIDE = (0.08, 0.25)
OBSTACLE_WALL_GAP = 0.2
OBSTACLE_FEEDER_GAP = 0.15
OBSTACLE_GAP = 0.12
JITTER_XY = 0.1
START_FEEDER_GAP = 0.25
GRID = 0.01               # [m] cell of the reachability grid
CORNERS = ((1, 1), (1, -1), (-1, -1), (-1, 1))   # NE, SE, SW, NW (khepera_sim/defaults/world.yaml's order)
CORNER_NAMES = {(1, 1): "north_east", (1, -1): "south_east", (-1, -1): "south_west", (-1, 1): "north_west"}


class Rejected(Exception):
    """A candidate that breaks a premise (drawn again)."""


def _r(x: float) -> float:
    return round(float(x), 3)


# ---------------------------------------------------------------- drawing

def colour_angle(a, b) -> float:
    """Angle [deg] between two rgb directions (what tells colours apart under any shading)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-9)
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _hsv(h, s, v):
    i = int(h * 6) % 6
    f = h * 6 - math.floor(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return [int(round(255 * c)) for c in rgb]


def _colours(rng, n, taken, candidates=400):
    """n saturated colours, each >= MIN_COLOUR_ANGLE from the others and from `taken`."""
    hsv = zip(rng.uniform(size=candidates), rng.uniform(0.7, 1.0, candidates), rng.uniform(0.8, 0.95, candidates))
    cand = [_hsv(h, s, v) for h, s, v in hsv]
    unit = np.array(cand, float)
    unit /= np.linalg.norm(unit, axis=1)[:, None]
    chosen = np.array(taken, float)
    chosen /= np.linalg.norm(chosen, axis=1)[:, None]
    limit = math.cos(math.radians(MIN_COLOUR_ANGLE))
    out = []
    for c, u in zip(cand, unit):
        if np.max(chosen @ u) < limit:
            out.append(c)
            chosen = np.vstack((chosen, u))
            if len(out) == n:
                return out
    raise Rejected("no distinct colours")


def _landmarks(rng, hx, hy, taken):
    n = int(rng.integers(N_LANDMARKS[0], N_LANDMARKS[1] + 1))
    k = int(rng.integers(0, min(4, n) + 1))
    corners = [CORNERS[i] for i in sorted(rng.choice(4, size=k, replace=False))]
    colours = _colours(rng, n, taken)
    lms = [{"name": CORNER_NAMES[c], "corner": [_r(c[0] * hx), _r(c[1] * hy)], "colour": colours[i],
            "extent": _r(rng.uniform(*EXTENT))} for i, c in enumerate(corners)]
    walls = []
    lengths = [2 * hx, 2 * hy, 2 * hx, 2 * hy]     # north, east, south, west
    for i in range(n - k):
        for _ in range(100):
            wall = WALL_NAMES[int(rng.choice(4, p=np.array(lengths) / sum(lengths)))]
            half = hx if wall in ("north", "south") else hy
            ext = _r(rng.uniform(*EXTENT))
            room = half - PANEL_GAP - ext / 2       # the centre's range, bare wall kept at both ends
            if room <= 0:
                continue
            at = _r(rng.uniform(-room, room))
            cand = {"name": "", "wall": wall, "at": at, "extent": ext, "colour": colours[k + i]}
            if _panel_fits(cand, lms + walls, hx, hy):
                walls.append(cand)
                break
        else:
            raise Rejected("no room for a wall panel")
    walls.sort(key=lambda lm: (WALL_NAMES.index(lm["wall"]), _along(lm, hx, hy)))
    for wall in WALL_NAMES:
        for j, lm in enumerate([w for w in walls if w["wall"] == wall]):
            lm["name"] = f"{wall}_{j + 1}"
    return lms + walls


def _along(lm, hx, hy):
    return next(p.d0 for p in landmark_panels({"arena": {"size": [2 * hx, 2 * hy]}, "landmarks": [lm]}))


def _panel_fits(cand, placed, hx, hy) -> bool:
    world = {"arena": {"size": [2 * hx, 2 * hy]}, "landmarks": placed + [cand]}
    panels = landmark_panels(world)
    new = panels[-1]
    return all(p.wall != new.wall or new.d0 >= p.d1 + PANEL_GAP or p.d0 >= new.d1 + PANEL_GAP
               for p in panels[:-1])


def _feeder(rng, hx, hy):
    def inset():
        return rng.uniform(*FEEDER_INSET)
    if rng.uniform() < 0.5:
        sx, sy = CORNERS[int(rng.integers(4))]
        return [_r(sx * (hx - inset())), _r(sy * (hy - inset()))]
    wall = WALL_NAMES[int(rng.integers(4))]
    half_along = (hx if wall in ("north", "south") else hy) - FEEDER_INSET[1] - 0.05
    along, off = rng.uniform(-half_along, half_along), inset()
    return {"north": lambda: [_r(along), _r(hy - off)], "south": lambda: [_r(along), _r(-hy + off)],
            "east": lambda: [_r(hx - off), _r(along)], "west": lambda: [_r(-hx + off), _r(along)]}[wall]()


def _obstacles(rng, hx, hy, feeder, colour):
    out, boxes = [], []
    for i in range(int(rng.integers(N_OBSTACLES[0], N_OBSTACLES[1] + 1))):
        for _ in range(100):
            size = [_r(rng.uniform(*OBSTACLE_SIDE)), _r(rng.uniform(*OBSTACLE_SIDE))]
            centre = [_r(rng.uniform(-hx, hx)), _r(rng.uniform(-hy, hy))]
            yaw = _r(rng.uniform(-math.pi / 2, math.pi / 2))
            box = box_corners(centre, size, yaw)
            if (all(abs(x) + OBSTACLE_WALL_GAP <= hx and abs(y) + OBSTACLE_WALL_GAP <= hy for x, y in box)
                    and point_polygon_distance(feeder, box) >= OBSTACLE_FEEDER_GAP
                    and all(polygon_distance(box, b) >= OBSTACLE_GAP for b in boxes)):
                boxes.append(box)
                out.append({"name": f"obstacle_{i + 1}", "centre": centre, "size": size, "yaw": yaw,
                            "colour": list(colour)})
                break
        else:
            raise Rejected("no room for an obstacle")
    return out


def _robots(rng, hx, hy, template, world, radius):
    boxes = [box_corners(o["centre"], o["size"], o["yaw"]) for o in world["obstacles"]]
    feeder = world["feeder"]["position"]
    out, starts = [], []
    for spec in template:
        for _ in range(200):
            x = _r(rng.uniform(-hx + JITTER_XY + radius, hx - JITTER_XY - radius))
            y = _r(rng.uniform(-hy + JITTER_XY + radius, hy - JITTER_XY - radius))
            box = square(x, y, JITTER_XY)
            if (point_polygon_distance(feeder, box) >= START_FEEDER_GAP
                    and all(polygon_distance(box, b) >= radius + 0.01 for b in boxes)
                    and all(polygon_distance(box, s) >= START_FEEDER_GAP for s in starts)):
                starts.append(box)
                yaw = _r(rng.uniform(-math.pi, math.pi))
                out.append({**spec, "pose": [x, y, yaw], "jitter_xy": JITTER_XY})
                break
        else:
            raise Rejected("no free start")
    return out


def draw_world(rng, template: dict, radius: float) -> dict:
    """One candidate world (not yet validated) from `rng`; `template`: khepera_sim/defaults/world.yaml's dict."""
    hx, hy = (_r(rng.uniform(*SIDE)) / 2 for _ in range(2))
    arena = dict(template["arena"])
    arena["size"] = [_r(2 * hx), _r(2 * hy)]
    levels = [template["arena"]["shading"][w] for w in WALL_NAMES]
    arena["shading"] = {w: levels[i] for w, i in zip(WALL_NAMES, rng.permutation(4).tolist())}
    f = template["feeder"]
    taken = [arena["wall_colour"], f["colour_full"], f["colour_empty"]]
    taken += [o["colour"] for o in template["obstacles"]] + [r["colour"] for r in template["robots"]]
    landmarks = _landmarks(rng, hx, hy, taken)
    feeder = dict(f, position=_feeder(rng, hx, hy))
    obstacle_colour = template["obstacles"][0]["colour"] if template["obstacles"] else [235, 235, 235]
    world = {"arena": arena, "landmarks": landmarks, "feeder": feeder,
             "obstacles": _obstacles(rng, hx, hy, feeder["position"], obstacle_colour)}
    world["robots"] = _robots(rng, hx, hy, template["robots"], world, radius)
    return world


# ---------------------------------------------------------------- premises

def free_grid(world: dict, radius: float, cell: float = GRID):
    """(free (ny, nx) bool, xs, ys): cell centres where the robot's body touches nothing."""
    hx, hy = half_extents(world["arena"])
    xs = np.arange(-hx + cell / 2, hx, cell)
    ys = np.arange(-hy + cell / 2, hy, cell)
    X, Y = np.meshgrid(xs, ys)
    free = (np.abs(X) <= hx - radius) & (np.abs(Y) <= hy - radius)
    f = world["feeder"]
    free &= np.hypot(X - f["position"][0], Y - f["position"][1]) > radius + f["radius"]
    for ob in world["obstacles"]:
        free &= _polygon_distance_grid(X, Y, box_corners(ob["centre"], ob["size"], ob["yaw"])) > radius
    return free, xs, ys


def _polygon_distance_grid(X, Y, poly):
    inside = np.ones(X.shape, dtype=bool)
    dist = np.full(X.shape, np.inf)
    for (ax, ay), (bx, by) in zip(poly, poly[1:] + poly[:1]):
        ex, ey = bx - ax, by - ay
        inside &= ex * (Y - ay) - ey * (X - ax) >= 0
        t = np.clip(((X - ax) * ex + (Y - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        dist = np.minimum(dist, np.hypot(X - ax - t * ex, Y - ay - t * ey))
    return np.where(inside, 0.0, dist)


def reachable(world: dict, radius: float) -> bool:
    """True if every robot's start cell connects to a cell touching the feeder (4-neighbour
    paths through cells where the body is free)."""
    free, xs, ys = free_grid(world, radius)
    f = world["feeder"]
    X, Y = np.meshgrid(xs, ys)
    goal = free & (np.hypot(X - f["position"][0], Y - f["position"][1])
                   <= radius + f["radius"] + f["contact_distance"] + 2 * GRID)
    # Connected regions of free cells (4-neighbour, scipy's default cross structure).
    regions, _ = ndimage.label(free)
    reached = set(np.unique(regions[goal]).tolist()) - {0}
    for rb in world["robots"]:
        i = int(np.argmin(np.abs(ys - rb["pose"][1])))
        j = int(np.argmin(np.abs(xs - rb["pose"][0])))
        if regions[i, j] not in reached:
            return False
    return True


# ---------------------------------------------------------------- writing

def _flow(value) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def world_text(world: dict, seed: int, index: int) -> str:
    """The world as YAML in khepera_sim/defaults/world.yaml's layout, with a header naming its origin."""
    w, h = world["arena"]["size"]
    lines = [f"# World {index} of the family of seed {seed} (python scripts/worlds.py --seed {seed}; "
             "docs/worlds.md).",
             f"# {w:g} x {h:g} m, {len(world['landmarks'])} landmarks, feeder at {world['feeder']['position']}, "
             f"{len(world['obstacles'])} obstacles.",
             "arena:"]
    lines += [f"  {k}: {_flow(v)}" for k, v in world["arena"].items()]
    lines.append("landmarks:")
    lines += [f"  - {_flow(lm)}" for lm in world["landmarks"]]
    lines.append("feeder:")
    lines += [f"  {k}: {_flow(v)}" for k, v in world["feeder"].items()]
    lines.append("obstacles:" + ("" if world["obstacles"] else " []"))
    lines += [f"  - {_flow(ob)}" for ob in world["obstacles"]]
    lines.append("robots:")
    lines += [f"  - {_flow(rb)}" for rb in world["robots"]]
    return "\n".join(lines) + "\n"


def generate(seed: int, index: int, template: dict, radius: float, attempts: int = 1000) -> str:
    """The YAML text of world `index` of the family of `seed` (valid and reachable)."""
    rng = np.random.default_rng([seed, index])
    for _ in range(attempts):
        try:
            world = draw_world(rng, template, radius)
        except Rejected:
            continue
        text = world_text(world, seed, index)
        try:
            checked = validate_world(yaml.safe_load(text), f"world {index} of seed {seed}", radius)
        except ConfigError:
            continue
        if reachable(checked, radius):
            return text
    raise RuntimeError(f"no valid world {index} of seed {seed} in {attempts} attempts")


def file_name(seed: int, index: int) -> str:
    return f"world_s{seed}_{index:03d}.yaml"


def write_family(seed: int, count: int, out: str, robot_path=None) -> list:
    """Write worlds 0..count-1 of `seed` into directory `out`; returns their paths."""
    cfg = load_config(DEFAULT_WORLD, robot_path or DEFAULT_ROBOT)
    radius = cfg.robot["body"]["diameter"] / 2.0
    os.makedirs(out, exist_ok=True)
    paths = []
    for i in range(count):
        path = os.path.join(out, file_name(seed, i))
        with open(path, "w") as handle:
            handle.write(generate(seed, i, cfg.world, radius))
        paths.append(path)
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="worlds.py", formatter_class=argparse.RawDescriptionHelpFormatter,
                                     description="Write N valid world files of the world family, reproducibly "
                                                 "(same seed, byte-identical files).", epilog=FAMILY_HELP)
    parser.add_argument("--seed", type=int, default=0, help="family seed (>= 0; default 0)")
    parser.add_argument("--count", type=int, default=10, help="number of worlds (default 10)")
    parser.add_argument("--out", required=True, help="directory to write world_s<seed>_<i>.yaml into")
    parser.add_argument("--robot-config", default="", help="robot YAML whose body size the checks use "
                                                           "(default khepera_sim/defaults/khepera.yaml)")
    args = parser.parse_args(argv)
    try:
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        if args.count < 1:
            raise ValueError(f"--count must be >= 1, got {args.count}")
        paths = write_family(args.seed, args.count, args.out, args.robot_config or None)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"worlds.py: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
