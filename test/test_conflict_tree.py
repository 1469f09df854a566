"""The conflict tree (paper section 6, Figure VII) as data and its schemas' decisions, without ROS."""
import pytest

from schema_nodes import Memory
from schema_nodes.schema import Context, thaw
from paper_trees import conflict
from experiment_harness import runconfig
from paper_trees.conflict import (
    AdherenceDrive,
    DisplayDrive,
    FightDrive,
    FightMemory,
    KheperaSense,
    OpponentMemory,
    WeakMemory,
    WeakSense,
    YieldDrive,
)

TREE = conflict.TREE
STRATEGIES = ["uncritical_fighting", "reactive_yielding", "pecking_order_adherence", "stylized_hierarchy_formation"]
TICK = 0.064


@pytest.fixture(scope="module")
def cfg():
    return runconfig.load("conflict")


def ctx_for(schema, percepts=None, levels=None, tick=10):
    levels = levels or {k: 1.0 for k, v in (percepts or {}).items() if v is not None}
    return Context(tick=tick, levels=levels, weights={k: 1.0 for k in levels}, level=sum(levels.values()),
                   params=schema.params, name=schema.name, percepts=percepts or {})


def run_memory(memory, percepts_per_tick, state=None, start=0):
    """Feed a memory tick by tick as the framework does; returns the states after each tick."""
    states = []
    for i, percepts in enumerate(percepts_per_tick):
        new = memory.evaluate(ctx_for(memory, percepts, tick=start + i), state)
        if new == Memory.FORGET:
            state = None
        elif new is not None:
            state = thaw(new)
        states.append(state)
    return states


def suppressed(graph, active):
    """Drives suppressed when the drives in `active` want to fire (framework rule: a
    suppressed drive is not active and suppresses nobody), evaluated top-down."""
    out = set()
    # Fixed point over the suppression relation (it is acyclic).
    changed = True
    while changed:
        changed = False
        live = {d for d in active if d not in out}
        new = {v for d in live for v in graph.suppresses(d)}
        if new != out:
            out, changed = new, True
    return out


# ------------------------------------------------------------------- the tree as data

def test_tree_is_consistent_and_bottom_up():
    # The conflict layers inhibit the foraging drives below them: known through built_on.
    from paper_trees import foraging

    assert TREE.built_on is foraging.TREE and TREE.base_strategy == "approach_general_feeder_position"
    TREE.check()
    assert TREE.names() == STRATEGIES
    assert TREE.predecessor("reactive_yielding") == "uncritical_fighting"
    assert TREE.predecessor("stylized_hierarchy_formation") == "pecking_order_adherence"


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_is_a_valid_graph_per_robot_on_top_of_foraging(cfg, strategy):
    graphs = runconfig.build_graphs("conflict", strategy, cfg)
    assert [g.robot for g in graphs] == ["khepera1", "khepera2"]
    for graph in graphs:
        graph.validate()
        drives = set(graph.names("drive"))
        assert "approach_general_feeder_position_drive" in drives and "fight_drive" in drives
        assert {layer.drive for layer in TREE.layers(strategy)} <= drives
        assert graph.names().count("khepera_sense") == 1 and graph.names().count("approach_object") == 1


def test_lower_strategies_do_not_carry_upper_schemas(cfg):
    (graph, _) = runconfig.build_graphs("conflict", "uncritical_fighting", cfg)
    assert not {"weak_sense", "weak_memory", "opponent_memory"} & set(graph.names())
    (graph, _) = runconfig.build_graphs("conflict", "pecking_order_adherence", cfg)
    assert {"weak_sense", "weak_memory"} <= set(graph.names()) and "opponent_memory" not in graph.names()
    # Only the stylized layer feeds the display interpretation into the weak memory.
    assert "opponent_memory" not in graph.sources("weak_memory")
    (graph, _) = runconfig.build_graphs("conflict", "stylized_hierarchy_formation", cfg)
    assert "opponent_memory" in graph.sources("weak_memory")


# ------------------------------------------------------------------- uncritical fighting

SEEN = {"robot": "khepera1", "bearing": 0.2, "width": 0.3, "distance": 0.2}


def test_khepera_sense_finds_the_other_robot_by_colour(cfg):
    import numpy as np

    world, camera = cfg["world"], cfg["robot"]["camera"]
    sense = KheperaSense("khepera_sense", params={"world": world, "camera": camera})
    width = camera["pixels"]
    pixels = np.tile(np.array(world["arena"]["wall_colour"], dtype=np.uint8), (width, 1))
    pixels[20:26] = world["robots"][0]["colour"]  # khepera1 left of the centre
    percept = {"camera_sensor": {"width": width, "pixels": pixels.tolist()}}
    ctx = Context(tick=1, level=1.0, levels={"camera_sensor": 1.0}, params=sense.params, robot="khepera2",
                  name="khepera_sense", percepts=percept)
    seen = sense.evaluate(ctx)
    assert seen["robot"] == "khepera1" and seen["bearing"] > 0 and seen["width"] > 0
    # A robot does not recognise itself.
    ctx = Context(tick=1, level=1.0, levels={"camera_sensor": 1.0}, params=sense.params, robot="khepera1",
                  name="khepera_sense", percepts=percept)
    assert sense.evaluate(ctx) is None


def test_fight_drive_attacks_on_sight_with_the_approach_object_competence():
    drive = FightDrive("fight_drive", params={"speed": 0.14})
    assert drive.evaluate(ctx_for(drive, {"khepera_sense": None})) is None
    assert drive.evaluate(ctx_for(drive, {"khepera_sense": SEEN})) == {"bearing": 0.2, "speed": 0.14}
    assert conflict.LAYERS["uncritical_fighting"].competences == ("approach_object",)
    # Fighting overrides every foraging layer (also obstacle avoidance: contact is the fight).
    assert set(conflict.FORAGING_DRIVES) <= set(conflict.LAYERS["uncritical_fighting"].inhibits)


# ------------------------------------------------------------------- reactive yielding

def injury(received, strength, total=0.1):
    return {"injury_sensor": {"injury": total, "received": received, "strength": strength}}


def fight(strengths, rate, sense, life=1.0, ticks=100000, start=(0.0, 0.0)):
    """Two robots in contact, tick by tick as the simulator's injury rule (each gets rate x
    the other's strength), each with its own fight memory. Returns, per robot, the first
    tick its weak sense fired (None: never) and the tick the first one died."""
    memories = [FightMemory("fight_memory", params={"pause": 1.0}) for _ in (0, 1)]
    states = [None, None]
    injured = list(start)
    fired = [None, None]
    for tick in range(ticks):
        received = [rate * strengths[1], rate * strengths[0]]
        injured = [i + r for i, r in zip(injured, received)]
        if max(injured) > life:
            return fired, tick
        for k in (0, 1):
            percepts = {"injury_sensor": {"injury": injured[k], "received": received[k], "strength": strengths[k]}}
            states[k] = thaw(memories[k].evaluate(ctx_for(memories[k], percepts, tick=tick), states[k]))
            percepts["fight_memory"] = states[k]
            if fired[k] is None and sense.evaluate(ctx_for(sense, percepts)):
                fired[k] = tick
    raise AssertionError("nobody died")


@pytest.mark.parametrize("rate", [0.0004, 0.0016, 0.01])
@pytest.mark.parametrize("strengths", [(0.6, 1.0), (0.4, 1.0), (1.2, 2.0), (0.3, 0.8)])
def test_weak_sense_fires_for_the_weaker_robot_first_whatever_the_injury_rate(rate, strengths):
    # The sense is given no rate: the same sense serves every rate.
    sense = WeakSense("weak_sense", params={"tolerance": 0.65, "life": 1.0})
    assert not any("rate" in key for key in sense.params)
    fired, died = fight(strengths, rate, sense)
    weak_fired, strong_fired = fired
    # The weaker yields before it dies, after it has taken tolerance x its strength ...
    assert weak_fired is not None and weak_fired < died
    felt = rate * strengths[1]
    assert abs(felt * (weak_fired + 1) - 0.65 * strengths[0]) <= felt + 1e-9
    # ... and the stronger never yields: when the weaker dies it has taken weak / strong
    # strength x life, less than its own limit, tolerance x its strength x life.
    assert strengths[0] / strengths[1] < 0.65 * strengths[1]
    assert strong_fired is None


@pytest.mark.parametrize("strengths", [(0.8, 1.0), (0.3, 0.5)])
def test_weak_sense_fires_for_both_robots_when_the_stronger_cannot_bear_the_fight(strengths):
    # Its documented limit: weak / strong strength >= tolerance x strong strength, so the
    # stronger robot also reaches its limit before the weaker dies (the weaker still first).
    sense = WeakSense("weak_sense", params={"tolerance": 0.65, "life": 1.0})
    (weak_fired, strong_fired), died = fight(strengths, 0.0016, sense)
    assert weak_fired < strong_fired < died


def test_weak_sense_fires_only_while_hurt_and_past_its_own_strength_limit_in_this_fight():
    sense = WeakSense("weak_sense", params={"tolerance": 0.5, "life": 2.0})
    # Limit: 0.5 x strength 0.6 x life 2.0 = 0.6 taken in this fight (it began at 0.2).
    fight_ = {"fight_memory": {"start_injury": 0.2, "since": 1.0, "last_hurt": 5.0}}
    assert sense.evaluate(ctx_for(sense, {**injury(0.002, 0.6, total=0.79), **fight_})) is None
    fired = sense.evaluate(ctx_for(sense, {**injury(0.002, 0.6, total=0.81), **fight_}))
    assert fired["limit"] == pytest.approx(0.6) and fired["taken"] == pytest.approx(0.61)
    # Not hurt now: nothing to sense. A stronger body bears more.
    assert sense.evaluate(ctx_for(sense, {**injury(0.0, 0.6, total=0.9), **fight_})) is None
    assert sense.evaluate(ctx_for(sense, {**injury(0.002, 1.0, total=0.9), **fight_})) is None
    assert sense.evaluate(ctx_for(sense, {"injury_sensor": None})) is None
    # The first tick of a fight (no memory yet): only that tick's injury is this fight's.
    assert sense.evaluate(ctx_for(sense, injury(0.002, 0.6, total=0.95))) is None


def test_each_fight_is_judged_anew():
    # The weak robot got away from a first fight with injury 0.45; in the next fight it
    # fights on until it has taken its limit (0.39) again: the reactive sense does not
    # remember earlier fights (that is the pecking order's weak memory).
    sense = WeakSense("weak_sense", params={"tolerance": 0.65, "life": 1.0})
    (weak_fired, strong_fired), died = fight((0.6, 1.0), 0.0016, sense, start=(0.45, 0.27))
    assert strong_fired is None and weak_fired is not None and weak_fired < died
    assert 0.0016 * (weak_fired + 1) == pytest.approx(0.39, abs=0.0016)


def test_fight_memory_spans_a_contact_and_forgets_it_after_a_pause():
    memory = FightMemory("fight_memory", params={"pause": 1.0})
    hurt = {"injury_sensor": {"injury": 0.5, "received": 0.0016, "strength": 0.6}}
    calm = {"injury_sensor": {"injury": 0.5, "received": 0.0, "strength": 0.6}}
    states = run_memory(memory, [calm] * 3 + [hurt] * 5 + [calm] * ticks(0.5) + [hurt] + [calm] * ticks(1.5))
    assert states[2] is None
    assert states[3]["start_injury"] == pytest.approx(0.5 - 0.0016)
    # A gap shorter than the pause is the same fight ...
    start = 3 + 5 + ticks(0.5)
    assert states[start]["start_injury"] == states[3]["start_injury"]
    # ... a longer one ends it: the next contact is a new fight.
    assert states[-1] is None


def test_weak_sense_knows_the_robots_own_death_threshold_never_the_injury_rate(cfg):
    import copy

    def weak_params(config):
        graph = runconfig.build_graphs("conflict", "reactive_yielding", config)[1]
        return dict(graph.schemas["weak_sense"].params)

    params = weak_params(cfg)
    assert params["life"] == cfg["robot"]["injury"]["threshold"]
    assert not any("rate" in key for key in params)
    other = copy.deepcopy(cfg)
    other["robot"]["injury"]["rate"] *= 7.0
    assert weak_params(other) == params
    other["robot"]["injury"]["threshold"] = 3.0
    assert weak_params(other)["life"] == 3.0


def test_reactive_yielding_stops_a_fight_when_the_weak_sense_fires(cfg):
    (graph, _) = runconfig.build_graphs("conflict", "reactive_yielding", cfg)
    drive = YieldDrive("yield_drive")
    weak = {"taken": 0.4, "limit": 0.39, "own_strength": 0.6}
    assert drive.evaluate(ctx_for(drive, {"weak_sense": weak})) == weak
    assert drive.evaluate(ctx_for(drive, {"weak_sense": None})) is None
    # Fighting (the opponent in view) and the weak sense at once: the fight drive is
    # suppressed, so the foraging layers (obstacle avoidance: the opponent is an
    # obstacle) are no longer suppressed by it.
    off = suppressed(graph, {"fight_drive", "yield_drive", "avoid_obstacles_drive", "move_drive"})
    assert "fight_drive" in off and "avoid_obstacles_drive" not in off
    off = suppressed(graph, {"fight_drive", "avoid_obstacles_drive", "move_drive"})
    assert "avoid_obstacles_drive" in off


# ------------------------------------------------------------------- pecking order adherence

def test_weak_memory_is_imprinted_by_the_weak_sense_and_persists():
    memory = WeakMemory("weak_memory")
    weak = {"taken": 0.4, "limit": 0.39, "own_strength": 0.6}
    states = run_memory(memory, [{"weak_sense": None}, {"weak_sense": weak}] + [{"weak_sense": None}] * 50)
    assert states[0] is None
    assert states[1]["weaker"] and states[1]["learnt_by"] == "fight"
    assert all(s == states[1] for s in states[1:])  # one-shot: never forgotten


def test_pecking_order_adherence_only_inhibits_fighting_while_remembering_weakness(cfg):
    drive = AdherenceDrive("adherence_drive")
    memory = {"weaker": True, "learnt_by": "fight", "time": 3.0}
    assert drive.evaluate(ctx_for(drive, {"weak_memory": memory})) == {"weaker": True, "learnt_by": "fight"}
    assert drive.evaluate(ctx_for(drive, {"weak_memory": None})) is None
    layer = conflict.LAYERS["pecking_order_adherence"]
    # No competence of its own: the foraging layers below avoid the opponent by default.
    assert layer.competences == () and layer.inhibits == ("fight_drive",)
    (graph, _) = runconfig.build_graphs("conflict", "pecking_order_adherence", cfg)
    # The opponent in view (the fight drive wants to attack) while remembering weakness:
    # no attack, and obstacle avoidance and foraging run as without an opponent.
    off = suppressed(graph, {"adherence_drive", "fight_drive", "avoid_obstacles_drive",
                             "structured_exploration_drive", "move_drive"})
    assert "fight_drive" in off and "avoid_obstacles_drive" not in off
    assert off == suppressed(graph, {"avoid_obstacles_drive", "structured_exploration_drive", "move_drive"}) | {"fight_drive"}
    # The memory is all the layer needs: it holds between fights, with nobody in view.
    assert graph.sources("adherence_drive") == {"weak_memory": 1.0}


# ------------------------------------------------------------------- stylized hierarchy formation

PARAMS = {"seconds_per_strength": 6.0, "min_display": 1.0, "bearing_tolerance": 0.06,
          "width_tolerance": 0.25, "width_slack": 0.03, "forget_after": 3.0}


def ticks(seconds):
    return int(round(seconds / TICK))


def view(bearing=0.3, width=0.2, strength=0.6):
    seen = {"robot": "x", "bearing": bearing, "width": width, "distance": 0.3}
    return {"khepera_sense": seen, "injury_sensor": {"injury": 0.0, "received": 0.0, "strength": strength}}


def test_weak_robot_reads_the_longer_display_of_the_strong_one_and_imprints_weakness():
    memory = OpponentMemory("opponent_memory", params=PARAMS)
    # The opponent stands still (it displays) longer than our 0.6 * 6 = 3.6 s display.
    states = run_memory(memory, [view(0.3 + 0.01 * (i % 2)) for i in range(ticks(5.0))])
    own_end = ticks(3.6)
    assert all(s["resolved"] is None for s in states[:own_end - 1])
    assert states[own_end + 1]["resolved"] == "weaker"
    weak = WeakMemory("weak_memory")
    imprinted = weak.evaluate(ctx_for(weak, {"weak_sense": None, "opponent_memory": states[-1]}), None)
    assert imprinted["weaker"] and imprinted["learnt_by"] == "display"  # without a fight


def test_strong_robot_reads_the_opponent_ending_its_display_first():
    memory = OpponentMemory("opponent_memory", params=PARAMS)
    still = [view(0.3, strength=1.0)] * ticks(3.6)
    moving = [view(0.3 + 0.05 * i, strength=1.0) for i in range(1, 10)]
    states = run_memory(memory, still + moving)
    assert states[len(still) - 1]["resolved"] is None
    assert states[len(still) + 1]["resolved"] == "stronger"


def test_an_opponent_that_does_not_display_leaves_the_hierarchy_unknown_and_is_forgotten():
    memory = OpponentMemory("opponent_memory", params=PARAMS)
    moving = [view(0.3 + 0.1 * i) for i in range(ticks(4.0))]
    gone = [{"khepera_sense": None, "injury_sensor": view()["injury_sensor"]}] * ticks(4.0)
    states = run_memory(memory, moving + gone)
    assert states[len(moving) - 1]["resolved"] == "no_display"
    assert states[-1] is None  # forgotten: the next sighting is an unknown robot again


def test_during_a_display_the_robot_stays_still_and_lower_layers_are_inhibited(cfg):
    drive = DisplayDrive("display_drive")
    displaying = {"first_seen": 1.0, "ref": None, "still_since": 1.0, "last_seen": 1.0, "resolved": None}
    assert drive.evaluate(ctx_for(drive, {"opponent_memory": displaying, "weak_memory": None})) == {"since": 1.0}
    for resolved in ("weaker", "stronger", "no_display"):
        done = {**displaying, "resolved": resolved}
        assert drive.evaluate(ctx_for(drive, {"opponent_memory": done, "weak_memory": None})) is None
    assert drive.evaluate(ctx_for(drive, {"opponent_memory": None})) is None
    stand = conflict.StandStill("stand_still")
    assert stand.evaluate(ctx_for(stand, {"display_drive": {"since": 1.0}})) == {"linear": 0.0, "angular": 0.0}
    (graph, _) = runconfig.build_graphs("conflict", "stylized_hierarchy_formation", cfg)
    drives = set(graph.names("drive"))
    off = suppressed(graph, drives)
    assert off == drives - {"display_drive"}  # every lower layer is inhibited
    assert graph.receivers("display_drive") == ["stand_still"]
