"""A third strategy tree, built on the foraging tree through the public API only.

Problem: feed as often as possible. The feeder refills a fixed time after every feeding,
but the robot is not told that time, nor where the feeder is. The foraging tree's root
(approach_general_feeder_position) leaves the feeder after every feeding and comes back
when its energy runs low; the strategies here stay:

- keep_near_feeder: once the robot has fed, stay near the remembered feeding position,
  watching the feeder from a standoff distance (so obstacle avoidance keeps working),
  and approach and touch it as soon as it shows full (the foraging layers do that).
- anticipate_refill: learn the refill interval from what the robot sees (when its own
  feeding emptied the feeder, when the feeder showed full again) and press against the
  empty feeder just before the refill is due, overriding obstacle avoidance, so that the
  feeding happens the moment the feeder refills.

    python scripts/tree.py examples/feeder_keeping.py
    python scripts/bringup.py examples/feeder_keeping.py --rate max --duration 60
    python scripts/evaluate.py examples/feeder_keeping.py
"""
from __future__ import annotations

import math

from schema_nodes import Drive, Memory, Sense
from schema_nodes.schema import thaw

from paper_trees import foraging, vision
from paper_trees.shared import bearing_from, clip, feeder_position, image_of, wrap
from strategy_trees import Layer, SchemaSpec, Strategy, StrategyTree


# ----------------------------------------------------------------- a sense and a memory

class FeederSense(Sense):
    """Fires when the feeder is in view, full or empty; percept = where it is and its state.

    (The foraging tree's full_feeder_sense only sees full feeders.)
    """

    defaults = {"max_distance": 1.0, "world": None, "camera": None}

    def evaluate(self, ctx):
        image = image_of(ctx.percept("camera_sensor"))
        if image is None:
            return None
        feeder = vision.find_feeder(image, ctx.params["world"], ctx.params["camera"])
        if not feeder or feeder["distance_estimate"] > ctx.params["max_distance"]:
            return None
        return {"full": feeder["full"], "bearing": round(feeder["bearing"], 4),
                "distance": round(feeder["distance_estimate"], 4)}


class RefillMemory(Memory):
    """Learns how long the feeder stays empty after a feeding.

    A feeding is sensed as a rise of the energy level. Each observation bounds the refill
    interval from above: the feeder was full again by the time it was first seen full, or
    by the next feeding. The interval is the smallest bound so far (None until the first
    observation). State: {"energy", "emptied" (time of the last feeding), "interval",
    "seen_full" (the feeder has been seen full since the last feeding)}.
    """

    def evaluate(self, ctx, state):
        energy = ctx.percept("energy_sensor")
        if not energy:
            return None
        s = thaw(state) if state else {"energy": energy["energy"], "emptied": None,
                                       "interval": None, "seen_full": False}
        if energy["energy"] > s["energy"] + 1e-6:  # fed this tick
            if s["emptied"] is not None and not s["seen_full"]:
                s["interval"] = shorter(s["interval"], ctx.time - s["emptied"])
            s["emptied"], s["seen_full"] = ctx.time, False
        feeder = ctx.percept("feeder_sense")
        if feeder and feeder["full"] and s["emptied"] is not None and not s["seen_full"]:
            s["interval"] = shorter(s["interval"], ctx.time - s["emptied"])
            s["seen_full"] = True
        s["energy"] = energy["energy"]
        return s


def shorter(interval, bound):
    return bound if interval is None else min(interval, bound)


# ----------------------------------------------------------------- drives

class KeepNearFeederDrive(Drive):
    """Once a feeding position is known, wait `standoff` from the feeder, facing it.

    It does not touch the feeder: like any obstacle, the feeder is left to the avoidance
    layer at close range, and the robot watches it from the standoff. With the feeder in
    view: close in or back off to the standoff (by its distance estimate). Out of view,
    with a position fix: go toward the remembered position from farther than
    `standoff + band`, away from it from nearer than `standoff`, else turn to face it.
    Without either: turn on the spot until the feeder or the landmarks come into view.
    """

    defaults = {"standoff": 0.2, "band": 0.1, "speed": 0.1, "gain": 1.0, "search_bearing": 1.2}

    def evaluate(self, ctx):
        target = feeder_position(ctx.percept("feeder_position_memory"))
        if not target:
            return None
        p = ctx.params
        feeder = ctx.percept("feeder_sense")
        if feeder:
            speed = clip(p["gain"] * (feeder["distance"] - p["standoff"]), p["speed"])
            return {"bearing": feeder["bearing"], "speed": speed}
        position = ctx.percept("position_sense")
        pose = position["pose"] if position else None
        if not pose:
            return {"bearing": p["search_bearing"], "speed": 0.0}
        bearing = bearing_from(pose, target["x"], target["y"])
        distance = math.hypot(target["x"] - pose["x"], target["y"] - pose["y"])
        if distance < p["standoff"]:
            return {"bearing": wrap(bearing + math.pi), "speed": p["speed"]}
        return {"bearing": bearing, "speed": p["speed"] if distance > p["standoff"] + p["band"] else 0.0}


class AnticipateRefillDrive(Drive):
    """Press against the empty feeder from `lead` s before the learned refill is due."""

    defaults = {"lead": 3.0, "reach": 0.4, "speed": 0.06}

    def evaluate(self, ctx):
        memory = ctx.percept("refill_memory")
        feeder = ctx.percept("feeder_sense")
        if not (memory and memory["interval"] is not None and memory["emptied"] is not None):
            return None
        p = ctx.params
        if not feeder or feeder["full"] or feeder["distance"] > p["reach"]:
            return None  # a full feeder is the touch layer's; a far one, keep_near's
        if ctx.time < memory["emptied"] + memory["interval"] - p["lead"]:
            return None
        return {"bearing": feeder["bearing"], "speed": p["speed"]}


# ----------------------------------------------------------------- layers

# The foraging layers that rank above the new ones: touching and approaching a full feeder
# (and, for keep_near_feeder, obstacle avoidance).
REFLEXES = ("touch_full_feeders_drive", "approach_full_feeders_drive")
BELOW = ("approach_visible_feeder_position_drive",) + foraging.SEARCH_DRIVES

KEEP_NEAR_FEEDER = Layer(
    "keep_near_feeder", drive="keep_near_feeder_drive", drive_class=KeepNearFeederDrive,
    params="keep_near_feeder",
    sources=[("feeder_position_memory", 1.0), ("position_sense", 0.0), ("feeder_sense", 0.0)],
    competences=["approach_object"], inhibits=BELOW,
    inhibited_by=REFLEXES + ("avoid_obstacles_drive",), owns=["feeder_sense"],
)
ANTICIPATE_REFILL = Layer(
    "anticipate_refill", drive="anticipate_refill_drive", drive_class=AnticipateRefillDrive,
    params="anticipate_refill", sources=[("refill_memory", 1.0), ("feeder_sense", 1.0)], threshold=2.0,
    # Ranks below touching a full feeder only: it fires for an empty feeder alone, so it
    # never competes with the full-feeder approach, which obstacle avoidance outranks.
    competences=["approach_object"],
    inhibits=("avoid_obstacles_drive", "approach_full_feeders_drive", "keep_near_feeder_drive") + BELOW,
    inhibited_by=("touch_full_feeders_drive",), owns=["refill_memory"],
)

SCHEMAS = [
    SchemaSpec("feeder_sense", FeederSense, "feeder_sense", [("camera_sensor", 1.0)], reads=["camera_sensor"]),
    SchemaSpec("refill_memory", RefillMemory, None, [("energy_sensor", 1.0), ("feeder_sense", 0.0)],
               reads=["energy_sensor", "feeder_sense"]),
]

TREE = StrategyTree(
    name="feeder_keeping",
    problem="feed as often as possible from a feeder that refills a fixed, unknown time after a feeding",
    metric="feeding_rate",
    unit="feedings per {duration} s",
    built_on=foraging.TREE,
    base_strategy="approach_general_feeder_position",
    strategies=(
        Strategy(
            name="approach_general_feeder_position",
            description="The foraging tree's root as it is: leave after feeding, come back on low energy.",
            skills=("the foraging tree's root",),
            evaluation="the predecessor of the new strategies",
        ),
        Strategy(
            name="keep_near_feeder",
            description="Stay near the remembered feeding position, watching the feeder; touch it when it shows full.",
            skills=("sense the feeder full or empty", "keep a standoff from a place"),
            layers=(KEEP_NEAR_FEEDER,),
            supporting=("approach_general_feeder_position",),
            shared_schemas=("feeder_sense",),
            evaluation="no time lost exploring between feedings",
        ),
        Strategy(
            name="anticipate_refill",
            description="Learn the refill interval and press against the empty feeder just before it refills.",
            skills=("learn the refill interval",),
            layers=(ANTICIPATE_REFILL,),
            supporting=("keep_near_feeder",),
            shared_schemas=("refill_memory",),
            evaluation="the feeding happens the moment the feeder refills, not after the approach from the standoff",
        ),
    ),
    schemas=SCHEMAS,
    params_file="feeder_keeping.yaml",
)
