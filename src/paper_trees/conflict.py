"""The conflict resolution strategy tree (paper section 6, Figure VII).

Two robots of different, fixed strength share the arena. Bottom-up: uncritical
fighting, reactive yielding, pecking order adherence, stylized hierarchy formation. The
conflict layers are added on top of the approach-general-feeder-position controller of
the foraging tree, whose layers (and shared schemas) are reused as they are.
"""
from __future__ import annotations

from schema_nodes import Competence, Drive, Memory, Sense
from schema_nodes.schema import thaw

from . import foraging, vision
from .shared import image_of, wrap
from strategy_trees import Layer, SchemaSpec, Strategy, StrategyTree

# ------------------------------------------------------------------- senses and memories


class KheperaSense(Sense):
    """Recognises the other Khepera in the camera image by its colour; percept = where it is."""

    defaults = {"max_distance": 1.5, "world": None, "camera": None}

    def warm_up(self):
        vision.load_kernels()

    def evaluate(self, ctx):
        image = image_of(ctx.percept("camera_sensor"))
        if image is None:
            return None
        world = ctx.params["world"]
        best = None
        for other in world["robots"]:
            if other["name"] == ctx.robot:
                continue
            seen = vision.find_robot(image, world, ctx.params["camera"], other["colour"])
            if seen and seen["distance_estimate"] <= ctx.params["max_distance"] and (
                    best is None or seen["distance_estimate"] < best["distance"]):
                best = {"robot": other["name"], "bearing": seen["bearing"], "width": seen["width"],
                        "distance": seen["distance_estimate"]}
        return best


class FightMemory(Memory):
    """Remembers the injury at the start of the current fight (contact with the opponent).

    A fight starts with the first tick of injury received and ends once the robot has been
    unhurt for `pause` s (contact flickers at the edge of the injury range). State:
    {"start_injury", "since", "last_hurt"}. It lets the weak sense judge this fight alone.
    """

    defaults = {"pause": 1.0}

    def evaluate(self, ctx, state):
        injury = ctx.percept("injury_sensor")
        if not injury:
            return None if state is None else thaw(state)
        hurt = injury["received"] > 0
        if state is None:
            if not hurt:
                return None
            return {"start_injury": injury["injury"] - injury["received"], "since": ctx.time,
                    "last_hurt": ctx.time}
        state = thaw(state)
        if hurt:
            state["last_hurt"] = ctx.time
        elif ctx.time - state["last_hurt"] > ctx.params["pause"]:
            return Memory.FORGET
        return state


class WeakSense(Sense):
    """Senses, while being hurt in a fight, that the opponent is the stronger (paper 6.2).

    What the robot feels of a fight is its injury sensor: injury so far, injury received
    in the last tick and its own strength. Injury per tick is the simulator's rate x the
    opponent's strength, and the rate is no knowledge of the robot: one tick's injury
    compared with one's own strength would need it (an opponent twice as strong under half
    the rate feels the same), and dividing by it would give the opponent's exact strength.

    The scale the robot does know is its own body: the injury at which it dies (`life`, as
    the foraging layers know the energy model). The sense fires while the robot is hurt
    and the injury taken in this fight (since the fight memory's start) exceeds
    `tolerance` x own strength x life: a robot fights on until it has taken what its
    strength can bear (the assessment of animal contests). In a fight from its start the
    weaker robot reaches its limit first, after (own / opponent strength)^2 of the stronger
    one's time, whatever the rate. The stronger has taken at most weak / strong strength x
    life when the weaker dies, so it never yields while that stays below tolerance x its
    strength (default strengths 0.6 and 1.0: 0.6 < 0.65); closer strengths make both
    yield. Each fight is judged anew: what was learnt in earlier fights is the pecking
    order's weak memory, not this reactive sense's.
    """

    defaults = {"tolerance": 0.65, "life": 1.0}

    def evaluate(self, ctx):
        injury = ctx.percept("injury_sensor")
        if not injury or injury["received"] <= 0:
            return None
        fight = ctx.percept("fight_memory")
        start = fight["start_injury"] if fight else injury["injury"] - injury["received"]
        taken = injury["injury"] - start
        limit = ctx.params["tolerance"] * injury["strength"] * ctx.params["life"]
        if taken <= limit:
            return None
        return {"taken": taken, "limit": limit, "own_strength": injury["strength"]}


def display_duration(strength: float, params) -> float:
    """How long a robot of this strength displays (remains motionless): proportional to strength."""
    return params["seconds_per_strength"] * strength


def opponent_moved(seen, ref, params) -> bool:
    """Whether the opponent moved between the reference percept and this one.

    While this robot stands still (it displays), a change of the opponent's bearing or
    apparent width in the image, or losing sight of it, can only come from the opponent.
    """
    if not seen or not ref:
        return True
    width_tol = params["width_tolerance"] * max(ref["width"], seen["width"]) + params["width_slack"]
    return (abs(wrap(seen["bearing"] - ref["bearing"])) > params["bearing_tolerance"]
            or abs(seen["width"] - ref["width"]) > width_tol)


class OpponentMemory(Memory):
    """Memories of the Khepera percept over time: the display interpretation.

    State: {"first_seen", "ref" (the opponent's percept when it last became still),
    "still_since", "last_seen", "resolved"}. On first sight of an unknown robot this robot
    starts its own display (see DisplayDrive), so every change in the percept is the
    opponent's doing:
    - the opponent stayed still for at least `min_display` s and then moves while we still
      display: it ended its display first -> resolved "stronger" (we are the stronger);
    - our display time (proportional to our strength) is over and the opponent has been
      still for at least `min_display` s and still is: it outlasts us -> "weaker";
    - our display is over and the opponent did not display (it kept moving): "no_display",
      forgotten once the opponent is out of view for `forget_after` s, so the next
      sighting starts a new display.
    "stronger"/"weaker" are final (one-shot learning of the hierarchy).
    """

    defaults = {"seconds_per_strength": 6.0, "min_display": 1.0, "bearing_tolerance": 0.06,
                "width_tolerance": 0.25, "width_slack": 0.03, "forget_after": 3.0}

    def evaluate(self, ctx, state):
        seen = ctx.percept("khepera_sense")
        injury = ctx.percept("injury_sensor")
        p = ctx.params
        now = ctx.time
        if state is None:
            if not seen:
                return None
            ref = {"bearing": seen["bearing"], "width": seen["width"]}
            return {"first_seen": now, "ref": ref, "still_since": now, "last_seen": now, "resolved": None}
        state = thaw(state)
        if seen:
            state["last_seen"] = now
        if state["resolved"] in ("stronger", "weaker"):
            return state
        if state["resolved"] == "no_display":
            return Memory.FORGET if now - state["last_seen"] > p["forget_after"] else state
        if not injury:
            return state
        over = now - state["first_seen"] >= display_duration(injury["strength"], p)
        still_for = now - state["still_since"]
        if opponent_moved(seen, state["ref"], p):
            if still_for >= p["min_display"]:
                state["resolved"] = "stronger"   # the opponent gave up its display first
                return state
            state["ref"] = None if not seen else {"bearing": seen["bearing"], "width": seen["width"]}
            state["still_since"] = now
            still_for = 0.0
        if over:
            state["resolved"] = "weaker" if still_for >= p["min_display"] else "no_display"
        return state


class WeakMemory(Memory):
    """Remembers being the weaker robot: imprinted by the weak sense (a fight) or by the
    interpretation of a display (no fight). One-shot learning: it is never forgotten."""

    def evaluate(self, ctx, state):
        if state:
            return thaw(state)
        if ctx.percept("weak_sense"):
            return {"weaker": True, "learnt_by": "fight", "time": ctx.time}
        opponent = ctx.percept("opponent_memory")
        if opponent and opponent.get("resolved") == "weaker":
            return {"weaker": True, "learnt_by": "display", "time": ctx.time}
        return None


# ------------------------------------------------------------------- drives and competences


class FightDrive(Drive):
    """Uncritical fighting: attack the other Khepera on sight (close proximity is the fight)."""

    defaults = {"speed": 0.12}

    def evaluate(self, ctx):
        seen = ctx.percept("khepera_sense")
        if not seen:
            return None
        return {"bearing": seen["bearing"], "speed": ctx.params["speed"]}


class YieldDrive(Drive):
    """Reactive yielding: inhibits fighting while the weak sense fires; the layers below
    then treat the opponent as an obstacle and avoid it."""

    def evaluate(self, ctx):
        weak = ctx.percept("weak_sense")
        return None if weak is None else thaw(weak)


class AdherenceDrive(Drive):
    """Pecking order adherence: a robot that remembers being weaker does not fight.

    An inhibition of fighting only (paper 6.2): while the weak memory holds, the fight
    drive is suppressed, whether the opponent is in view or not, and the foraging layers
    below carry on and avoid the opponent as an obstacle by default. Unlike reactive
    yielding, the weak robot no longer approaches the strong one on sight.
    """

    def evaluate(self, ctx):
        memory = ctx.percept("weak_memory")
        return None if not memory else {"weaker": True, "learnt_by": memory.get("learnt_by")}


class DisplayDrive(Drive):
    """Stylized hierarchy formation: on meeting an unknown robot, inhibit all lower layers
    and display - remain motionless - until the opponent memory has interpreted the
    mutual display (its duration is proportional to one's strength, see OpponentMemory)."""

    def evaluate(self, ctx):
        state = ctx.percept("opponent_memory")
        if ctx.percept("weak_memory") or not state or state["resolved"] is not None:
            return None
        return {"since": state["first_seen"]}


class StandStill(Competence):
    """Remain motionless (the display)."""

    def evaluate(self, ctx):
        return {"linear": 0.0, "angular": 0.0}


# ------------------------------------------------------------------- layers

FORAGING_DRIVES = [
    "touch_full_feeders_drive", "avoid_obstacles_drive", "approach_full_feeders_drive",
    "approach_visible_feeder_position_drive", "approach_general_feeder_position_drive",
    "structured_exploration_drive", "move_drive",
]

UNCRITICAL_FIGHTING = Layer(
    "uncritical_fighting", drive="fight_drive", drive_class=FightDrive, params="uncritical_fighting",
    sources=[("khepera_sense", 1.0)], competences=["approach_object"], inhibits=FORAGING_DRIVES,
    owns=["khepera_sense"],
)
REACTIVE_YIELDING = Layer(
    "reactive_yielding", drive="yield_drive", drive_class=YieldDrive,
    sources=[("weak_sense", 1.0)], inhibits=["fight_drive"], owns=["weak_sense", "fight_memory"],
)
PECKING_ORDER_ADHERENCE = Layer(
    "pecking_order_adherence", drive="adherence_drive", drive_class=AdherenceDrive,
    sources=[("weak_memory", 1.0)], inhibits=["fight_drive"], owns=["weak_memory"],
)
STYLIZED_HIERARCHY_FORMATION = Layer(
    "stylized_hierarchy_formation", drive="display_drive", drive_class=DisplayDrive,
    params="stylized_hierarchy_formation",
    sources=[("injury_sensor", 1.0), ("opponent_memory", 0.0), ("weak_memory", 0.0)],
    competences=["stand_still"],
    inhibits=["adherence_drive", "yield_drive", "fight_drive"] + FORAGING_DRIVES,
    owns=["opponent_memory", "stand_still"],
)

SCHEMAS = [
    SchemaSpec("khepera_sense", KheperaSense, None, [("camera_sensor", 1.0)], reads=["camera_sensor"]),
    SchemaSpec("fight_memory", FightMemory, "fight_memory", [("injury_sensor", 1.0)], reads=["injury_sensor"]),
    SchemaSpec("weak_sense", WeakSense, "weak_sense", [("injury_sensor", 1.0), ("fight_memory", 0.0)],
               reads=["injury_sensor", "fight_memory"]),
    # In pecking order adherence the weak memory echoes the weak sense only; with the
    # stylized layer the opponent memory (the display read) imprints it too.
    SchemaSpec("weak_memory", WeakMemory, None, [("injury_sensor", 1.0), ("weak_sense", 0.0)],
               reads=["weak_sense"], if_present=[("opponent_memory", 0.0)]),
    SchemaSpec("opponent_memory", OpponentMemory, "stylized_hierarchy_formation",
               [("injury_sensor", 1.0), ("khepera_sense", 0.0)], reads=["khepera_sense", "injury_sensor"]),
    SchemaSpec("stand_still", StandStill, None),
]

FORAGING_ROOT = "approach_general_feeder_position"

TREE = StrategyTree(
    name="conflict",
    problem="conflict resolution between two robots of different strength",
    metric="survival_time",
    unit="s",
    strategies=(
        Strategy(
            name="uncritical_fighting",
            description="Attack the other robot on sight and keep fighting until one dies.",
            skills=("opponent recognition", "attack"),
            layers=(UNCRITICAL_FIGHTING,),
            shared_schemas=("khepera_sense", "approach_object"),
            evaluation="baseline: survival of the weak robot when everybody fights",
        ),
        Strategy(
            name="reactive_yielding",
            description="Stop fighting while sensing directly that the opponent is stronger.",
            skills=("sense weakness", "escape"),
            layers=(REACTIVE_YIELDING,),
            supporting=("uncritical_fighting",),
            shared_schemas=("weak_sense",),
            evaluation="aborting fights shortens them",
        ),
        Strategy(
            name="pecking_order_adherence",
            description="Remember being weaker and stop fighting the opponent; the foraging layers "
                        "avoid it as an obstacle.",
            skills=("remember social position", "avoid opponent"),
            layers=(PECKING_ORDER_ADHERENCE,),
            supporting=("reactive_yielding",),
            shared_schemas=("weak_memory",),
            evaluation="fewer fights once the hierarchy is known",
        ),
        Strategy(
            name="stylized_hierarchy_formation",
            description="Display (stand still for a time proportional to strength) on meeting an unknown "
                        "robot; read the opponent's display and imprint the weak memory without a fight.",
            skills=("display", "display interpretation"),
            layers=(STYLIZED_HIERARCHY_FORMATION,),
            supporting=("pecking_order_adherence", "uncritical_fighting"),
            evaluation="no physical test of strength: the weak robot starts avoiding unhurt",
        ),
    ),
    schemas=SCHEMAS,
    # Both robots of the world, each with its own full graph, on top of the foraging root.
    robots=2,
    built_on=foraging.TREE,
    base_strategy=FORAGING_ROOT,
    params_file="conflict.yaml",
    # Paper 6.1: "The energy reduction rate was for this experiment set to 0.0".
    robot_overrides={"energy": {"decay_per_tick": 0.0}},
    # The robot knows the injury at which it dies (its own body), never the injury rate.
    derived_params=lambda cfg: {"weak_sense": {"life": cfg["robot"]["injury"]["threshold"]}},
    paper={
        "uncritical_fighting": (63.4, 25.0),
        "reactive_yielding": (73.9, 37.1),
        "pecking_order_adherence": (95.4, 32.95),
        "stylized_hierarchy_formation": (104.6, 54.7),
    },
)

# Every layer by name, the foraging layers below included.
LAYERS = TREE.all_layers()
