"""The foraging and mapping strategy tree (paper section 5, Figures IV and V).

Bottom-up: random wandering (four basic layers: move, avoid obstacles, approach full
feeders, touch full feeders), structured exploration, approach visible feeder position,
approach general feeder position. Each strategy is a self-contained controller made of
its own layer plus the layers of the strategies supporting it; shared schemas exist once.
"""
from __future__ import annotations

import math
from types import MappingProxyType

from schema_nodes import Drive, Memory
from schema_nodes.schema import thaw

from . import localization
from .shared import (
    ApproachObject,
    FeederPositionMemory,
    FeederSightingMemory,
    FullFeederSense,
    LowEnergySense,
    MoveForward,
    ObstacleSense,
    PositionSense,
    TurnAway,
    ObstacleMemory,
    TurnMemory,
    TurnToward,
    bearing_from,
    feeder_position,
    wrap,
)
from strategy_trees import Layer, SchemaSpec, Strategy, StrategyTree

# --------------------------------------------------------------------------- the world as known
# The landmark map and the arena's size are fair knowledge (the world file); the feeder's
# position is not: the robot learns it by feeding. The geometry is read through these two
# functions only, so that the world format may grow without touching the strategies.


def landmark_point(world, name) -> tuple[float, float]:
    """The reference point of landmark `name` (x, y): where the robot is "at" it (a corner
    panel's corner, a wall panel's centre)."""
    known = _WorldMap.of(world)
    if known is not None and name in known.points:
        return known.points[name]
    for landmark in world["landmarks"]:
        if landmark["name"] == name:
            return localization.landmark_point(landmark, world)
    raise KeyError(f"unknown landmark {name!r}")


class _WorldMap:
    """What the strategies derive from a read-only world (a schema's frozen parameter, the
    same object every tick; they ask for the landmarks' points ~10 times a tick), made once:
    the landmarks' reference points, their directions from the centre (landmark_angle) and
    the landmarks that define remembered positions (location_landmarks)."""

    _KNOWN: dict = {}                    # id(world) -> _WorldMap (holding the world keeps its id unique)

    def __init__(self, world):
        self.world = world
        self.points: dict = {}
        for landmark in world["landmarks"]:
            self.points.setdefault(landmark["name"], localization.landmark_point(landmark, world))  # the first, as the loop
        self.angles: dict = {}
        self.places: dict = {}

    @classmethod
    def of(cls, world):
        """The map of ``world``; None for a world that may change (a plain dict)."""
        if type(world) is not MappingProxyType:
            return None
        known = cls._KNOWN.get(id(world))
        if known is None or known.world is not world:
            if len(cls._KNOWN) > 32:
                cls._KNOWN.clear()
            known = cls._KNOWN[id(world)] = cls(world)
        return known


def arena_extent(world) -> tuple[float, float, float, float]:
    """The arena as (centre x, centre y, width, height) [m]: a rectangle centred at the origin."""
    hx, hy = localization.arena_half(world["arena"])
    return 0.0, 0.0, 2.0 * hx, 2.0 * hy


def centre_angle(world, x, y) -> float:
    """The direction of the point (x, y) from the arena centre [rad]."""
    cx, cy, _, _ = arena_extent(world)
    return math.atan2(y - cy, x - cx)


def landmark_angle(world, name) -> float:
    """The direction of landmark `name`'s reference point from the arena centre [rad]."""
    known = _WorldMap.of(world)
    if known is not None and name in known.points:
        if name not in known.angles:
            known.angles[name] = centre_angle(world, *known.points[name])
        return known.angles[name]
    return centre_angle(world, *landmark_point(world, name))


def boundary_sequence(world) -> list[str]:
    """The landmarks clockwise around the arena centre (a right turn at each): the paper's
    pre-defined sequence along the boundary (Figure V), starting clockwise from due west
    (the start is arbitrary: the sequence is a cycle)."""
    return sorted((l["name"] for l in world["landmarks"]), key=lambda name: landmark_angle(world, name),
                  reverse=True)


# Rules of the derived parameters (docs/parameters.md gives each its reason).
# The exploration's corners count as reached this fraction of the arena's shorter side away.
REACH_FRACTION = 0.25
# A feeder narrower than this many camera pixels is not trusted: its two edge pixels are
# mixed with the background, and fewer than two pure pixels cannot tell full from empty.
FEEDER_MIN_PIXELS = 4.0


def derive_params(cfg: dict) -> dict:
    """Strategy parameters from the world file's landmark map and arena size and from the
    robot (khepera_sim/defaults/khepera.yaml: speed, camera, body, energy model; the speeds and turn rates
    of foraging.yaml in cfg["params"]). Derived parameters are not knobs: a parameter file
    that sets one is refused (experiment_harness.runconfig), and they override the file."""
    world, robot = cfg["world"], cfg["robot"]
    given = cfg.get("params") or {}

    def param(section, key, default):
        return (given.get(section) or {}).get(key, default)

    _, _, width, height = arena_extent(world)
    speed = param("structured_exploration", "speed", StructuredExplorationDrive.defaults["speed"])
    reach = REACH_FRACTION * min(width, height)
    visible = ApproachVisibleFeederPositionDrive.defaults
    visible_speed = param("approach_visible_feeder_position", "speed", visible["speed"])
    arrived = param("approach_visible_feeder_position", "arrived", visible["arrived"])
    cruising = max(speed, visible_speed, param("move", "speed", MoveDrive.defaults["speed"]),
                   param("approach_full_feeders", "speed", ApproachFullFeedersDrive.defaults["speed"]))
    seeing = feeder_range(world, robot["camera"])
    return {
        "structured_exploration": {
            "sequence": boundary_sequence(world),
            "reach_distance": reach,
            "follow_avoidance": follow_avoidance(robot, speed, param("approach_object", "max_turn", 2.5)),
        },
        "low_energy": {"threshold": low_energy_threshold(robot, seeing, cruising)},
        "approach_full_feeders": {"max_distance": seeing},
        "approach_visible_feeder_position": {
            "landmark_radius": reach,
            "skirt": skirt_time(robot, visible_speed),
        },
        # cruising: the fastest forward speed the tree's layers command
        "feeder_position_memory": {"settle": settle_time(arrived, cruising)},
    }


def settle_time(arrived, speed) -> float:
    """[s] How long after a contact with the feeder the robot is still within `arrived` of
    where it fed, at `speed` at most: a fix that soon places a feeding that had none."""
    return arrived / speed


def low_energy_threshold(robot, seeing, speed) -> float:
    """The energy left a full charge once the robot, moving straight away at its cruising
    `speed`, can have left the distance `seeing` at which it recognises the feeder
    (approach_full_feeders.max_distance): until then a full feeder may still bring it back
    by sight; from then on only the remembered position can. Measured on generated worlds
    (docs/parameters.md), returning then beats returning a quarter lap after feeding: the
    robot is back near the feeder as it refills, also in small arenas, where a quarter lap
    brought it back after the refill; the arena's size does not enter."""
    per_second = robot["energy"]["decay_per_tick"] / robot["tick_period"]
    return max(0.0, float(robot["energy"]["max"]) - seeing / speed * per_second)


def follow_avoidance(robot, speed, max_turn) -> float:
    """[s] A full search turn at `max_turn` plus the time to move one body diameter clear."""
    return 2.0 * math.pi / max_turn + robot["body"]["diameter"] / speed


def skirt_time(robot, speed) -> float:
    """[s] The time to move one body diameter at `speed`: after each obstacle the visible
    approach goes on straight this long before it turns back toward the position, working
    its way round the obstacle a body length at a time."""
    return robot["body"]["diameter"] / speed


def feeder_range(world, camera) -> float:
    """[m] The distance at which the feeder spans FEEDER_MIN_PIXELS camera pixels."""
    pixel = math.radians(camera["fov_deg"]) / camera["pixels"]
    return float(world["feeder"]["radius"]) / math.sin(0.5 * FEEDER_MIN_PIXELS * pixel)


# --------------------------------------------------------------------------- drives
# Drives are listed from the highest priority down; each inhibits every drive below it
# that can reach the wheels (the paper's black dot: "inhibition of all underlying drives").


class TouchFullFeedersDrive(Drive):
    """Touch a full feeder that is close ahead, overriding obstacle avoidance."""

    defaults = {"distance": 0.12, "max_bearing": 0.5, "speed": 0.08}

    def evaluate(self, ctx):
        feeder = ctx.percept("full_feeder_sense")
        p = ctx.params
        if not feeder or feeder["distance"] > p["distance"] or abs(feeder["bearing"]) > p["max_bearing"]:
            return None
        return {"bearing": feeder["bearing"], "speed": p["speed"]}


class AvoidObstaclesDrive(Drive):
    """Turn away whenever the obstacle sense fires."""

    def evaluate(self, ctx):
        obstacle = ctx.percept("obstacle_sense")
        return None if obstacle is None else thaw(obstacle)


class ApproachFullFeedersDrive(Drive):
    """Head for a full feeder whenever one is visible."""

    defaults = {"speed": 0.12}

    def evaluate(self, ctx):
        feeder = ctx.percept("full_feeder_sense")
        if not feeder:
            return None
        return {"bearing": feeder["bearing"], "speed": ctx.params["speed"]}


class ApproachVisibleFeederPositionDrive(Drive):
    """With low energy, head for the remembered feeding position when it is in view.

    A location is defined by the visible landmarks (paper 5.2): the position is in view
    when a landmark that defines its location is in view (`location_landmarks`: the
    landmark it is at, or the two between which it lies along the boundary), or when its
    own bearing lies in the field of view (with a fix), or where the feeder view memory
    put it relative to a landmark still in view (without one: most headings give no fix).
    Once in view, the approach goes on straight ahead for `recall` seconds when the
    landmarks stop giving a bearing (no fix, no landmark of the last fix in view), unless
    an obstacle turned the robot away since: then the exploration takes over.

    After an obstacle, for `skirt` seconds (one body diameter at `speed`), the approach
    skirts it (`skirt`): it does not turn back toward the side the avoidance turned away
    from, but goes straight on, unless the robot may be at the position (`near_position`:
    there the obstacle is the feeder or the wall beside it). Each new contact starts this
    again, so the robot works its way round the obstacle a body length at a time. Turning
    straight back, the approach and the avoidance alternated on the spot in front of a box
    between robot and position for up to 18 s.
    """

    # landmark_radius, skirt: derived (derive_params).
    defaults = {"speed": 0.12, "visible_margin": 0.1, "arrived": 0.15, "landmark_radius": None,
                "recall": 3.0, "skirt": None, "camera": None, "world": None}

    def evaluate(self, ctx):
        feeder = feeder_position(ctx.percept("feeder_position_memory"))
        if not (ctx.percept("low_energy_sense") and feeder):
            return None
        p = ctx.params
        position = ctx.percept("position_sense")
        view = ctx.percept("feeder_view_memory")
        blocked = ctx.percept("obstacle_memory")
        bearing = visible_bearing(position, feeder, view, ctx.time, p)
        if bearing is not None:
            if not near_position(view, ctx.time, p):
                bearing = skirt(bearing, blocked, ctx.time, p["skirt"])
            return {"bearing": bearing, "speed": p["speed"]}
        if (view and view.get("seen") is not None and ctx.time - view["seen"] <= p["recall"]
                and not (position and position["pose"])
                and not (blocked and blocked["time"] >= view["seen"])):
            return {"bearing": 0.0, "speed": p["speed"]}
        return None


def skirt(bearing, blocked, now, follow):
    """The bearing to steer, `follow` s after an obstacle: never back toward the side the
    avoidance turned away from (straight on instead), so that the approach skirts the
    obstacle rather than alternating with the avoidance on the spot."""
    if blocked and now - blocked["time"] < follow and bearing * blocked["turn"] < 0.0:
        return 0.0
    return bearing


def near_position(view, now, p):
    """Whether the robot may be within `arrived` of the remembered position: the distance at
    the view memory's last fix, less how far the robot can have moved since at `speed`.
    An obstacle there is the feeder or the wall beside it, not one to skirt."""
    if not view or view.get("distance") is None:
        return False
    return view["distance"] - p["speed"] * (now - view["time"]) < p["arrived"]


def visible_bearing(position, feeder, view, now, p):
    """The remembered position's bearing when it is in view, else None (the drive's rule).

    A location is defined by landmarks (`location_landmarks`), and a location is in view
    when one of the landmarks that define it is (paper 5.2: "the information available in
    a position percept also indicated which locations were currently visible"), or when
    the position's own bearing lies in the field of view. The bearing returned is the
    position's: from the fix; without one, from its offset to a landmark in view (the
    view memory's), or where the landmarks that define it are."""
    if not position:
        return None
    pose = position["pose"]
    landmarks = position["landmarks"]
    half_fov = math.radians(p["camera"]["fov_deg"]) / 2.0 - p["visible_margin"]
    marked = [name for name in location_landmarks(p["world"], feeder, p["landmark_radius"]) if name in landmarks]
    if not pose:
        bearing = unfixed_bearing(landmarks, view, now, p["recall"],
                                  landmark_near(p["world"], feeder, p["landmark_radius"]))
        if bearing is not None and (abs(bearing) <= half_fov or marked):
            return bearing
        if marked:
            return circular_mean([landmarks[name]["bearing"] for name in marked])
        return None
    bearing = bearing_from(pose, feeder["x"], feeder["y"])
    # Standing at the position counts as seeing it: the robot stays there (turning on
    # the spot) until the feeder shows up full, instead of exploring on.
    here = math.hypot(feeder["x"] - pose["x"], feeder["y"] - pose["y"]) < p["arrived"]
    return bearing if abs(bearing) <= half_fov or here or marked else None


def location_landmarks(world, point, radius) -> tuple:
    """The landmarks that define the location of `point` (a position on the robot's map):
    the landmark it is at (within `radius` of its reference point), else, for a point on
    the lap (within `radius` of the walls), the two between which it lies along the
    boundary: the nearest counter-clockwise and the nearest clockwise by direction from
    the arena centre (the lap passes the first, then the point, then the second). A point
    in the interior is defined by no landmark: it is in view only by its own bearing."""
    known = _WorldMap.of(world)
    if known is None:
        return _location_landmarks(world, point, radius)
    # A read-only world: remembered per point (the remembered feeding position changes
    # seldom, and two schemas ask each tick).
    places = known.places
    key = (point["x"], point["y"], radius)
    known = places.get(key)
    if known is None:
        if len(places) > 64:
            places.clear()
        known = places[key] = _location_landmarks(world, point, radius)
    return known


def _location_landmarks(world, point, radius) -> tuple:
    near = landmark_near(world, point, radius)
    if near:
        return (near,)
    if not near_boundary(point, world, radius):
        return ()
    names = [l["name"] for l in world["landmarks"]]
    before = landmark_passed(names, point, world)
    here = centre_angle(world, point["x"], point["y"])
    after = min(names, key=lambda n: ((here - landmark_angle(world, n)) % (2.0 * math.pi), n))
    return tuple(sorted({before, after}))


def circular_mean(angles) -> float:
    return math.atan2(sum(math.sin(a) for a in angles), sum(math.cos(a) for a in angles))


def unfixed_bearing(landmarks, view, now, recall, near):
    """Without a fix: the remembered position's bearing from the landmarks in view.

    The view memory's offset from a landmark still in view (the one closest to the
    position in bearing), if the memory's fix is at most `recall` s old; else the bearing
    of the landmark `near` the position, if in view; else None."""
    if view and view.get("time") is not None and now - view["time"] <= recall:
        offsets = view["offsets"]
        common = [name for name in offsets if name in landmarks]
        if common:
            name = min(common, key=lambda n: (abs(offsets[n]), n))
            return wrap(landmarks[name]["bearing"] + offsets[name])
    seen = landmarks.get(near) if near else None
    return seen["bearing"] if seen else None


class FeederViewMemory(Memory):
    """Where the remembered feeding position lies relative to the landmarks in view, and
    when it was last in view.

    With a fix: the position's bearing minus each visible landmark's bearing ("offsets",
    at "time"); without one the last offsets are kept (the landmarks' directions change
    slowly as the robot moves); "distance": the position's distance at that fix. "seen": the
    last time the position was in view by the visible approach's rule (its parameters: this
    memory reads the same section).
    """

    defaults = {"visible_margin": 0.1, "arrived": 0.15, "landmark_radius": None, "recall": 3.0,
                "camera": None, "world": None}

    def evaluate(self, ctx, state):
        position = ctx.percept("position_sense")
        feeder = feeder_position(ctx.percept("feeder_position_memory"))
        if not feeder:
            return None if state is None else thaw(state)
        new = {"offsets": {}, "time": None, "distance": None, "seen": None} if state is None else thaw(state)
        pose = position.get("pose") if position else None
        if pose:
            bearing = bearing_from(pose, feeder["x"], feeder["y"])
            new["offsets"] = {name: wrap(bearing - seen["bearing"])
                              for name, seen in sorted(position["landmarks"].items())}
            new["time"] = ctx.time
            new["distance"] = math.hypot(feeder["x"] - pose["x"], feeder["y"] - pose["y"])
        if visible_bearing(position, feeder, new, ctx.time, ctx.params) is not None:
            new["seen"] = ctx.time
        return new


def landmark_near(world, point, radius):
    """The landmark whose reference point lies within `radius` of the point (the nearest), or None."""
    dist, name = min((math.dist(landmark_point(world, l["name"]), (point["x"], point["y"])), l["name"])
                     for l in world["landmarks"])
    return name if dist < radius else None


class ApproachGeneralFeederPositionDrive(Drive):
    """With low energy, turn toward the remembered feeding position from anywhere.

    Turning toward a place needs to know where one is: the drive fires with a position
    fix, or shortly after one (the turn memory), and otherwise leaves control to the
    exploration below, whose movement brings new views. After an obstacle it detours:
    for `give_way` seconds the robot goes straight on in the direction the avoidance
    turned it to, instead of turning straight back into the obstacle (a convex box
    between robot and feeder is otherwise a trap).
    """

    defaults = {"recall": 2.0, "give_way": 4.0}

    def evaluate(self, ctx):
        feeder = feeder_position(ctx.percept("feeder_position_memory"))
        if not (ctx.percept("low_energy_sense") and feeder):
            return None
        blocked = ctx.percept("obstacle_memory")
        if blocked and ctx.time - blocked["time"] < ctx.params["give_way"]:
            return {"x": feeder["x"], "y": feeder["y"], "detour": True}
        position = ctx.percept("position_sense")
        reckoned = ctx.percept("turn_memory")
        fixed = bool(position and position["pose"])
        if not fixed and not (reckoned and ctx.time - reckoned["fix_time"] <= ctx.params["recall"]):
            return None
        return {"x": feeder["x"], "y": feeder["y"]}


def exploration_target(sequence, reached, landmarks):
    """The landmark to head for: the one after the last reached, in the sequence.

    Before any corner has been reached, the nearest visible landmark (widest in view).
    """
    if reached in sequence:
        return sequence[(sequence.index(reached) + 1) % len(sequence)]
    visible = [name for name in sequence if name in landmarks]
    if not visible:
        return None
    return max(visible, key=lambda name: landmarks[name]["width"])


def corner_reached(name, position, world, params) -> bool:
    """Whether the robot is at the corner of landmark `name`."""
    if position.get("pose"):
        corner = landmark_point(world, name)
        pose = position["pose"]
        if math.hypot(corner[0] - pose["x"], corner[1] - pose["y"]) < params["reach_distance"]:
            return True
    seen = position["landmarks"].get(name)
    return bool(seen) and seen["width"] > params["reach_width"]


def landmark_passed(sequence, pose, world):
    """The landmark of the (clockwise) sequence the robot at `pose` has passed last: the
    first one counter-clockwise of the robot's direction from the arena centre, so that
    the one after it in the sequence is the first landmark clockwise ahead."""
    here = centre_angle(world, pose["x"], pose["y"])

    def behind(name):  # the angle from the robot counter-clockwise to the landmark, in [0, 2 pi)
        return (landmark_angle(world, name) - here) % (2.0 * math.pi)

    return min(sequence, key=lambda name: (behind(name), name))


def near_boundary(pose, world, distance) -> bool:
    """Whether the robot at `pose` is within `distance` of the arena's walls (on the lap)."""
    cx, cy, width, height = arena_extent(world)
    return min(0.5 * width - abs(pose["x"] - cx), 0.5 * height - abs(pose["y"] - cy)) < distance


class ExplorationMemory(Memory):
    """Remembers the last landmark of the exploration sequence the robot reached or passed,
    so that the lap resumes from where the robot is after a higher layer or an obstacle
    led it elsewhere.

    Reached: any landmark of the sequence, not only the target (a higher layer may have led
    the robot to another one). Passed: with a fix near the walls (within `reach_distance`,
    where the lap runs), once the robot's direction from the arena centre is no longer
    between the last landmark reached and the next (a feeding, a detour round an
    obstacle), the memory takes the landmark the robot has passed last
    (`landmark_passed`): the lap goes on clockwise from there instead of back to a target
    behind the robot. In the interior (a higher layer crossing the arena) the direction
    from the centre says little about the place on the lap, and the memory is kept.
    """

    # sequence, reach_distance: derived from the landmark map and the arena (derive_params).
    defaults = {"sequence": [], "reach_distance": None, "reach_width": 1.2, "world": None}

    def evaluate(self, ctx, state):
        position = ctx.percept("position_sense")
        if not position:
            return state
        sequence = ctx.params["sequence"]
        reached = state["reached"] if state else None
        target = exploration_target(sequence, reached, position["landmarks"])
        # Any corner of the sequence counts, not only the target: a higher layer may have
        # led the robot elsewhere (to the feeder), and the square goes on from where it is.
        for name in [target] + [n for n in sequence if n not in (target, reached)]:
            if name and corner_reached(name, position, ctx.params["world"], ctx.params):
                return {"reached": name}
        pose = position.get("pose")
        if reached in sequence and pose and near_boundary(pose, ctx.params["world"], ctx.params["reach_distance"]):
            passed = landmark_passed(sequence, pose, ctx.params["world"])
            ahead = sequence[(sequence.index(passed) + 1) % len(sequence)]
            if ahead not in (reached, target):
                return {"reached": passed}
        return None if state is None else thaw(state)


class StructuredExplorationDrive(Drive):
    """Follow the pre-defined landmark sequence with the approach-object competence.

    The next landmark not in view: turn right, as at every corner of the square; but for
    `follow_avoidance` seconds after an obstacle, turn the way the avoidance turned. Turning
    back toward the obstacle (the feeder in its corner, right after a feeding) only hands
    control back to the avoidance, and the two alternate on the spot.
    """

    # sequence, follow_avoidance: derived (derive_params).
    defaults = {"sequence": [], "speed": 0.12, "search_bearing": -1.2, "follow_avoidance": None}

    def evaluate(self, ctx):
        position = ctx.percept("position_sense")
        if not position:
            return None  # no landmark in view (or no position sense): let the move layer wander
        memory = ctx.percept("exploration_memory")
        landmarks = position["landmarks"]
        target = exploration_target(ctx.params["sequence"], memory and memory["reached"], landmarks)
        p = ctx.params
        if target in landmarks:
            return {"bearing": landmarks[target]["bearing"], "speed": p["speed"], "target": target}
        search = p["search_bearing"]
        blocked = ctx.percept("obstacle_memory")
        if blocked and ctx.time - blocked["time"] < p["follow_avoidance"]:
            search = math.copysign(search, blocked["turn"])
        return {"bearing": search, "speed": p["speed"], "target": target}


class MoveDrive(Drive):
    """Keep moving: the lowest layer, active whenever the robot is alive."""

    defaults = {"speed": 0.12}

    def evaluate(self, ctx):
        return {"speed": ctx.params["speed"]}


# --------------------------------------------------------------------------- layers

SEARCH_DRIVES = ("approach_general_feeder_position_drive", "structured_exploration_drive", "move_drive")

MOVE = Layer(
    "move", drive="move_drive", drive_class=MoveDrive, params="move",
    sources=[("energy_sensor", 1.0)], competences=["move_forward"], owns=["move_forward"],
)
AVOID_OBSTACLES = Layer(
    "avoid_obstacles", drive="avoid_obstacles_drive", drive_class=AvoidObstaclesDrive,
    sources=[("obstacle_sense", 1.0)], competences=["turn_away"],
    inhibits=("approach_full_feeders_drive", "approach_visible_feeder_position_drive") + SEARCH_DRIVES,
    owns=["obstacle_sense", "turn_away"],
)
APPROACH_FULL_FEEDERS = Layer(
    "approach_full_feeders", drive="approach_full_feeders_drive", drive_class=ApproachFullFeedersDrive,
    params="approach_full_feeders", sources=[("full_feeder_sense", 1.0)], competences=["approach_object"],
    inhibits=("approach_visible_feeder_position_drive",) + SEARCH_DRIVES,
    owns=["full_feeder_sense", "approach_object"],
)
TOUCH_FULL_FEEDERS = Layer(
    "touch_full_feeders", drive="touch_full_feeders_drive", drive_class=TouchFullFeedersDrive,
    params="touch_full_feeders", sources=[("full_feeder_sense", 1.0)], competences=["approach_object"],
    inhibits=("avoid_obstacles_drive", "approach_full_feeders_drive",
              "approach_visible_feeder_position_drive") + SEARCH_DRIVES,
)
STRUCTURED_EXPLORATION = Layer(
    "structured_exploration", drive="structured_exploration_drive", drive_class=StructuredExplorationDrive,
    params="structured_exploration",
    sources=[("energy_sensor", 1.0), ("position_sense", 0.0), ("exploration_memory", 0.0)],
    competences=["approach_object"], memories=["obstacle_memory"], inhibits=["move_drive"],
    owns=["position_sense", "exploration_memory", "obstacle_memory"],
)
APPROACH_VISIBLE_FEEDER_POSITION = Layer(
    "approach_visible_feeder_position", drive="approach_visible_feeder_position_drive",
    drive_class=ApproachVisibleFeederPositionDrive, params="approach_visible_feeder_position",
    sources=[("low_energy_sense", 1.0), ("feeder_position_memory", 1.0), ("position_sense", 1.0)],
    threshold=3.0, competences=["approach_object"], memories=["feeder_view_memory", "obstacle_memory"],
    inhibits=SEARCH_DRIVES,
    owns=["low_energy_sense", "feeder_position_memory", "feeder_sighting_memory", "feeder_view_memory"],
)
APPROACH_GENERAL_FEEDER_POSITION = Layer(
    "approach_general_feeder_position", drive="approach_general_feeder_position_drive",
    drive_class=ApproachGeneralFeederPositionDrive, params="turn_toward",
    sources=[("low_energy_sense", 1.0), ("feeder_position_memory", 1.0), ("position_sense", 0.0)],
    memories=["turn_memory", "obstacle_memory"], threshold=2.0, competences=["turn_toward"],
    inhibits=["structured_exploration_drive", "move_drive"], owns=["turn_toward", "turn_memory"],
)

# The senses, memories and competences the layers use, each with its parameter section of
# foraging.yaml, its activation sources (name, weight), threshold and percept providers.
SCHEMAS = [
    SchemaSpec("obstacle_sense", ObstacleSense, "avoid_obstacles", [("ir_sensor", 1.0)], reads=["ir_sensor"]),
    SchemaSpec("full_feeder_sense", FullFeederSense, "approach_full_feeders", [("camera_sensor", 1.0)],
               reads=["camera_sensor"]),
    SchemaSpec("position_sense", PositionSense, None, [("camera_sensor", 1.0)], reads=["camera_sensor"]),
    SchemaSpec("low_energy_sense", LowEnergySense, "low_energy", [("energy_sensor", 1.0)],
               reads=["energy_sensor"]),
    SchemaSpec("feeder_sighting_memory", FeederSightingMemory, None,
               [("energy_sensor", 1.0), ("position_sense", 0.0), ("full_feeder_sense", 0.0)],
               reads=["position_sense", "full_feeder_sense"]),
    SchemaSpec("feeder_position_memory", FeederPositionMemory, "feeder_position_memory",
               [("energy_sensor", 1.0), ("position_sense", 0.0), ("feeder_sighting_memory", 0.0)],
               reads=["energy_sensor", "position_sense", "feeder_sighting_memory"]),
    SchemaSpec("feeder_view_memory", FeederViewMemory, "approach_visible_feeder_position",
               [("energy_sensor", 1.0), ("position_sense", 0.0), ("feeder_position_memory", 0.0)],
               reads=["position_sense", "feeder_position_memory"]),
    SchemaSpec("exploration_memory", ExplorationMemory, "structured_exploration",
               [("energy_sensor", 1.0), ("position_sense", 0.0)], reads=["position_sense"]),
    SchemaSpec("move_forward", MoveForward, "move"),
    SchemaSpec("turn_away", TurnAway, "avoid_obstacles", reads=["obstacle_sense"]),
    SchemaSpec("approach_object", ApproachObject, "approach_object"),
    SchemaSpec("turn_toward", TurnToward, "turn_toward", reads=["position_sense", "turn_memory"]),
    # Follows turn_toward (so it reads this tick's command); turn_toward reads it back as of
    # the tick before, which the framework allows for memories only.
    SchemaSpec("obstacle_memory", ObstacleMemory, None, [("energy_sensor", 1.0), ("obstacle_sense", 0.0)],
               reads=["obstacle_sense"]),
    SchemaSpec("turn_memory", TurnMemory, None, [("energy_sensor", 1.0), ("turn_toward", 0.0)],
               reads=["turn_toward"]),
]

# --------------------------------------------------------------------------- the tree

TREE = StrategyTree(
    name="foraging",
    problem="foraging and mapping: find the feeder often enough to stay alive",
    metric="feeding_rate",
    unit="feedings per {duration} s",
    strategies=(
        Strategy(
            name="random_wandering",
            description="Go forward until an obstacle, then turn away; approach and touch full feeders on sight.",
            skills=("obstacle avoidance", "feeder recognition", "approach object", "move"),
            layers=(MOVE, AVOID_OBSTACLES, APPROACH_FULL_FEEDERS, TOUCH_FULL_FEEDERS),
            shared_schemas=("obstacle_sense", "full_feeder_sense", "approach_object"),
            evaluation="baseline: feeding relies on chance",
        ),
        Strategy(
            name="structured_exploration",
            description="Localise from the landmarks and follow a square along the boundary, right turn at every corner.",
            skills=("localisation", "follow a landmark sequence"),
            layers=(STRUCTURED_EXPLORATION,),
            supporting=("random_wandering",),
            shared_schemas=("position_sense", "obstacle_memory"),
            evaluation="a structured search passes the feeder at regular intervals",
        ),
        Strategy(
            name="approach_visible_feeder_position",
            description="With low energy, head for the remembered feeding position when it is in view.",
            skills=("sense low energy", "remember feeder positions"),
            layers=(APPROACH_VISIBLE_FEEDER_POSITION,),
            supporting=("structured_exploration", "random_wandering"),
            shared_schemas=("low_energy_sense", "feeder_position_memory"),
            evaluation="returning to a known feeder when energy is low beats exploring on",
        ),
        Strategy(
            name="approach_general_feeder_position",
            description="With low energy, turn toward the remembered feeding position from anywhere.",
            skills=("turn toward a location",),
            layers=(APPROACH_GENERAL_FEEDER_POSITION,),
            supporting=("approach_visible_feeder_position", "structured_exploration"),
            evaluation="orienting toward the feeder at once cuts the return path short",
        ),
    ),
    schemas=SCHEMAS,
    params_file="foraging.yaml",
    derived_params=derive_params,
    paper={
        "random_wandering": (1.5, 0.95),
        "structured_exploration": (2.7, 0.5),
        "approach_visible_feeder_position": (3.0, 0.5),
        "approach_general_feeder_position": (3.6, 0.5),
    },
)


# Every layer by name.
LAYERS = TREE.all_layers()
