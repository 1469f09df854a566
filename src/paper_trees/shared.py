"""The shared schemas of Figure IV: senses, memories and competences used by several layers.

They exist once per robot and are reused by every layer that needs them, as in the
paper: a layer that needs a percept delegates to the schema that produces it. Sensor and
actuator schemas are the framework's ready ones (`schema_nodes.schemas`).

Percepts (JSON):
- obstacle_sense: {"left": proximity, "right": proximity, "min_range": m}
- full_feeder_sense: {"bearing", "distance"}
- position_sense: {"pose": {"x", "y", "yaw"} | null, "landmarks": {name: {"bearing", "width"}}}
- low_energy_sense: {"energy"}
- feeder_sighting_memory: {"x", "y", "time"} where the full feeder last seen with a fix stands
- feeder_position_memory: {"x", "y"} where the robot last fed, or {"unplaced": time} after a
  first feeding it could not place yet (read it through `feeder_position`)
- competences: wheel commands {"linear", "angular"}
"""
from __future__ import annotations

import base64
import math
from itertools import chain
from types import MappingProxyType

import numpy as np

from schema_nodes import Competence, Memory, Sense
from schema_nodes.codec import TICK_S
from schema_nodes.schema import thaw

from . import localization
from . import vision


# The last percept converted by image_of and its image. A camera percept is frozen once by
# the framework and shared by every in-process reader of the tick (feeder, position and
# Khepera senses), so they convert it once. Holding the percept keeps the identity check sound.
_LAST_IMAGE: list = [None, None]


def image_of(camera_percept) -> np.ndarray | None:
    """The camera sensor's percept as an H=1 x W x 3 uint8 image (read-only).

    Reads the sensor's ``"data"`` (base64 rgb8) or, for hand-made percepts, ``"pixels"``
    ([[r, g, b], ...]). ValueError for data that is no whole number of pixels."""
    if not camera_percept:
        return None
    last = _LAST_IMAGE
    if last[0] is camera_percept:
        return last[1]
    data = camera_percept.get("data")
    if data is not None:
        raw = base64.b64decode(data, validate=True)
        if len(raw) % 3:
            raise ValueError(f"camera data of {len(raw)} bytes is no whole number of rgb8 pixels")
        pixels = np.frombuffer(raw, dtype=np.uint8).reshape(1, -1, 3)
        rows = None
    else:
        rows = camera_percept["pixels"]
        pixels = None
        if type(rows) is tuple:
            # Frozen (r, g, b) triples: one C pass through bytes (anything odd: the general way).
            try:
                if set(map(len, rows)) <= {3}:
                    pixels = np.frombuffer(bytes(chain.from_iterable(rows)), dtype=np.uint8).reshape(1, -1, 3)
            except (TypeError, ValueError):
                pixels = None
        if pixels is None:
            pixels = np.asarray(rows, dtype=np.uint8).reshape(1, -1, 3)
            pixels.setflags(write=False)
    # Only frozen percepts (a mapping proxy over immutable values) are remembered: a plain
    # dict may be changed in place by its owner between two calls.
    if type(camera_percept) is MappingProxyType and (rows is None or type(rows) is tuple):
        last[0], last[1] = camera_percept, pixels
    return pixels


def wrap(angle: float) -> float:
    """An angle folded into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def bearing_from(pose: dict, x: float, y: float) -> float:
    """Bearing of the point (x, y) relative to the robot's heading, counter-clockwise."""
    return wrap(math.atan2(y - pose["y"], x - pose["x"]) - pose["yaw"])


# --------------------------------------------------------------------------- senses

class ObstacleSense(Sense):
    """Fires when an IR range is short: an obstacle (wall, box, robot, feeder) is near.

    The outermost side sensors look sideways and use a shorter range, so that a wall
    alongside is not taken for an obstacle ahead.
    """

    defaults = {"near": 0.03, "side_near": 0.012}

    def evaluate(self, ctx):
        ir = ctx.percept("ir_sensor")
        if not ir:
            return None
        # Left to right: +85 .. -85 deg; None = nothing within range.
        ranges = [math.inf if r is None else float(r) for r in ir["ranges"]]
        near, side = ctx.params["near"], ctx.params["side_near"]
        limits = [side] + [near] * (len(ranges) - 2) + [side]
        hits = [r < lim for r, lim in zip(ranges, limits)]
        if not any(hits):
            return None
        proximity = [max(0.0, 1.0 - r / near) if math.isfinite(r) else 0.0 for r in ranges]
        half = len(ranges) // 2
        return {
            "left": round(sum(proximity[:half]), 6),
            "right": round(sum(proximity[half:]), 6),
            "min_range": min(ranges),
        }


class FullFeederSense(Sense):
    """Fires when a full feeder is visible in the camera image; percept = where it is."""

    defaults = {"max_distance": 1.0, "world": None, "camera": None}

    def warm_up(self):
        vision.load_kernels()

    def evaluate(self, ctx):
        image = image_of(ctx.percept("camera_sensor"))
        if image is None:
            return None
        feeder = vision.find_feeder(image, ctx.params["world"], ctx.params["camera"])
        if not feeder or not feeder["full"]:
            return None
        if feeder["distance_estimate"] > ctx.params["max_distance"]:
            return None
        return {"bearing": feeder["bearing"], "distance": feeder["distance_estimate"]}


class PositionSense(Sense):
    """Localisation from the landmarks in the camera image (stateless: one image at a time).

    The percept says where the robot is when at least three known landmark points are
    visible, and in any case which landmarks are visible and where: as in the paper, a
    location is defined in terms of the visible landmarks.
    """

    defaults = {"world": None, "camera": None}

    def warm_up(self):
        localization.load_kernels()

    def evaluate(self, ctx):
        image = image_of(ctx.percept("camera_sensor"))
        if image is None:
            return None
        world, camera = ctx.params["world"], ctx.params["camera"]
        landmarks = vision.visible_landmarks(image, world, camera)
        fix = localization.localize(image, world, camera)
        if fix is None and not landmarks:
            return None
        pose = None if fix is None else {k: fix[k] for k in ("x", "y", "yaw")}
        return {"pose": pose, "landmarks": landmarks}


class LowEnergySense(Sense):
    """Fires when the energy level is below a threshold: time to head for a feeder."""

    defaults = {"threshold": 1.5}

    def evaluate(self, ctx):
        energy = ctx.percept("energy_sensor")
        if not energy or energy["energy"] >= ctx.params["threshold"]:
            return None
        return {"energy": energy["energy"]}


# --------------------------------------------------------------------------- memories

class FeederSightingMemory(Memory):
    """Where the full feeder stood when the robot last saw it with a position fix.

    The fix's pose plus the feeder's estimated distance and bearing. A feeding mostly
    happens facing a wall, where the landmarks seldom give a fix, while the approach that
    led there had views: the feeder position memory imprints this sighting when the
    feeding itself gives no fix.
    """

    def evaluate(self, ctx, state):
        feeder = ctx.percept("full_feeder_sense")
        position = ctx.percept("position_sense")
        if not (feeder and position and position.get("pose")):
            return None if state is None else thaw(state)
        pose = position["pose"]
        heading = pose["yaw"] + feeder["bearing"]
        return {"x": pose["x"] + feeder["distance"] * math.cos(heading),
                "y": pose["y"] + feeder["distance"] * math.sin(heading), "time": ctx.time}


class FeederPositionMemory(Memory):
    """Imprints the position where a feeding took place (a deictic variable).

    Feeding is sensed as the energy sensor's charging flag; the position is the position
    sense's fix of that tick or, without one, the feeder sighting (feeder_sighting_memory)
    of at most `recall` seconds before: the approach that ended in this feeding. The last
    feeding position wins; a feeding placed by neither leaves the position remembered.
    Before any position is remembered such a feeding (no fix at the feeder nor on the way
    to it: a feeder by a wall the landmarks do not fix) is marked "unplaced", and the first
    fix within `settle` seconds after the contact places it: the robot, at its cruising
    speed, cannot be farther from where it fed than `approach_visible_feeder_position.arrived`
    (it is still "at" the position).
    """

    # settle: derived (paper_trees.foraging.derive_params).
    defaults = {"recall": 5.0, "settle": None}

    def evaluate(self, ctx, state):
        energy = ctx.percept("energy_sensor")
        position = ctx.percept("position_sense")
        pose = position.get("pose") if position else None
        if energy and energy.get("charging"):
            return self._feeding(ctx, pose, state)
        if state and "x" not in state and pose and ctx.time - state["unplaced"] <= ctx.params["settle"]:
            return {"x": pose["x"], "y": pose["y"]}
        return state

    def _feeding(self, ctx, pose, state):
        """The state after a tick in contact with the feeder."""
        if pose:
            return {"x": pose["x"], "y": pose["y"]}
        sighting = ctx.percept("feeder_sighting_memory")
        if sighting and ctx.time - sighting["time"] <= ctx.params["recall"]:
            return {"x": sighting["x"], "y": sighting["y"]}
        if state and "x" in state:
            return state
        return {"unplaced": ctx.time}


def feeder_position(percept) -> dict | None:
    """The feeder position memory's percept if it holds a position (not a first unplaced feeding)."""
    return percept if percept and "x" in percept else None


# --------------------------------------------------------------------------- competences

def active_command(ctx) -> dict | None:
    """The percept of the drive that activated this competence (the strongest one)."""
    best = None
    for sender, level in sorted(ctx.levels.items()):
        if level > 0 and (best is None or level > ctx.levels[best]):
            percept = ctx.percept(sender)
            if percept is not None:
                best = sender
    return None if best is None else ctx.percept(best)


class MoveForward(Competence):
    """Drive straight ahead."""

    defaults = {"speed": 0.12}

    def evaluate(self, ctx):
        order = active_command(ctx) or {}
        return {"linear": float(order.get("speed", ctx.params["speed"])), "angular": 0.0}


def turn_side(obstacle) -> float:
    """The way to turn away from an obstacle percept: obstacle on the left -> right (-1)."""
    return -1.0 if obstacle["left"] >= obstacle["right"] else 1.0


class TurnAway(Competence):
    """Turn on the spot away from the side where the obstacle sense feels more."""

    defaults = {"turn_rate": 2.5}

    def evaluate(self, ctx):
        obstacle = ctx.percept("obstacle_sense")
        if not obstacle:
            return None
        return {"linear": 0.0, "angular": turn_side(obstacle) * ctx.params["turn_rate"]}


class ApproachObject(Competence):
    """Head for an object at a given bearing: the drive's percept {"bearing", "speed"}."""

    defaults = {"gain": 2.5, "max_turn": 2.5}

    def evaluate(self, ctx):
        order = active_command(ctx)
        if not order:
            return None
        bearing = float(order["bearing"])
        angular = clip(ctx.params["gain"] * bearing, ctx.params["max_turn"])
        linear = float(order.get("speed", 0.1)) * max(0.0, math.cos(bearing)) ** 2
        return {"linear": linear, "angular": angular}


class TurnToward(Competence):
    """Turn toward a location (the drive's percept {"x", "y"}), moving on once facing it.

    Needs the robot's own pose: the position sense's fix, or else the turn memory's
    dead-reckoned pose since the last fix (for `recall` seconds), or else it turns to
    bring landmarks into view. The percept carries the pose it used, for the memory.
    """

    defaults = {"gain": 3.0, "max_turn": 2.5, "search_turn": 1.5, "speed": 0.1, "recall": 2.0}

    def evaluate(self, ctx):
        order = active_command(ctx)
        if not order:
            return None
        p = ctx.params
        position = ctx.percept("position_sense")
        pose, fix_time = (position.get("pose") if position else None), ctx.time
        if pose is None:
            reckoned = ctx.percept("turn_memory")
            if not reckoned or ctx.time - reckoned["fix_time"] > p["recall"]:
                if order.get("detour"):
                    return {"linear": p["speed"], "angular": 0.0, "pose": None}
                return {"linear": 0.0, "angular": p["search_turn"], "pose": None}
            pose, fix_time = reckoned["pose"], reckoned["fix_time"]
        if order.get("detour"):
            linear, angular = p["speed"], 0.0  # straight on, past the obstacle
        else:
            bearing = bearing_from(pose, order["x"], order["y"])
            linear = p["speed"] * max(0.0, math.cos(bearing)) ** 8  # creep on only once nearly facing it
            angular = clip(p["gain"] * bearing, p["max_turn"])
        return {"linear": linear, "angular": angular,
                "pose": {"x": pose["x"], "y": pose["y"], "yaw": pose["yaw"]}, "fix_time": fix_time}


class ObstacleMemory(Memory):
    """Echoes when the obstacle sense last fired and which way the avoidance turned.

    Lets a goal-directed layer give way for a while after an obstacle, and a search go on
    turning the way the avoidance turned, instead of turning straight back into it (a
    convex box between robot and goal, or the feeder in its corner, is otherwise a trap).
    """

    def evaluate(self, ctx, state):
        obstacle = ctx.percept("obstacle_sense")
        if obstacle:
            return {"time": ctx.time, "turn": turn_side(obstacle)}
        return None if state is None else thaw(state)


class TurnMemory(Memory):
    """Dead reckoning from the last landmark fix while turning toward a location.

    Imprints the pose the turn-toward competence used and advances it by the command it
    sent, one tick ahead; forgets it when the competence is not in use. A deictic variable
    that carries the robot through the headings from which the landmarks give no fix.
    """

    def evaluate(self, ctx, state):
        command = ctx.percept("turn_toward")
        if not command or not command.get("pose"):
            return Memory.FORGET if state is not None else None
        pose, dt = command["pose"], TICK_S
        yaw = pose["yaw"] + command["angular"] * dt
        mid = pose["yaw"] + 0.5 * command["angular"] * dt
        return {"pose": {"x": pose["x"] + command["linear"] * dt * math.cos(mid),
                         "y": pose["y"] + command["linear"] * dt * math.sin(mid),
                         "yaw": wrap(yaw)},
                "fix_time": command["fix_time"]}
