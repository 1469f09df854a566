"""The foraging tree as data and its schemas' decisions, without ROS."""
import math

import pytest

from schema_nodes.schema import Context
from paper_trees import foraging
from experiment_harness import runconfig
from paper_trees.shared import ApproachObject, ObstacleSense, TurnAway, TurnToward, feeder_position
from strategy_trees.tree import TreeError

TREE = foraging.TREE
CLOCKWISE = ["north_west", "north_east", "south_east", "south_west"]
STRATEGIES = ["random_wandering", "structured_exploration",
              "approach_visible_feeder_position", "approach_general_feeder_position"]


@pytest.fixture(scope="module")
def cfg():
    return runconfig.load("foraging")


def ctx_for(schema, percepts=None, levels=None, tick=10):
    return Context(tick=tick, levels=levels or {}, weights={k: 1.0 for k in (levels or {})},
                   level=sum((levels or {}).values()), params=schema.params, name=schema.name,
                   percepts=percepts or {})


def test_tree_is_consistent_and_bottom_up():
    TREE.check()
    assert TREE.names() == STRATEGIES
    assert TREE.predecessor("random_wandering") is None
    assert TREE.predecessor("approach_general_feeder_position") == "approach_visible_feeder_position"
    for name in STRATEGIES:
        for sup in TREE.strategy(name).supporting:
            assert sup in TREE.names()


def test_random_wandering_has_its_four_basic_layers():
    layers = [layer.name for layer in TREE.layers("random_wandering")]
    assert layers == ["move", "avoid_obstacles", "approach_full_feeders", "touch_full_feeders"]


def test_inhibitions_follow_section_5_2():
    def inhibitors_of(drive):
        return {layer.drive for s in TREE.strategies for layer in s.layers if drive in layer.inhibits}

    general = "approach_general_feeder_position_drive"
    general_layer = foraging.LAYERS["approach_general_feeder_position"]
    # General feeder approach inhibits the search strategies...
    assert {"structured_exploration_drive", "move_drive"} <= set(general_layer.inhibits)
    # ... and is inhibited by feeder approach, visible-position approach and obstacle avoidance.
    assert {"approach_full_feeders_drive", "approach_visible_feeder_position_drive",
            "avoid_obstacles_drive"} <= inhibitors_of(general)
    assert "structured_exploration_drive" in foraging.LAYERS["approach_visible_feeder_position"].inhibits
    assert {"approach_full_feeders_drive", "avoid_obstacles_drive"} <= inhibitors_of("structured_exploration_drive")


def test_unknown_strategy_is_refused_with_the_valid_names():
    with pytest.raises(TreeError) as err:
        TREE.strategy("wander_randomly")
    assert "random_wandering" in str(err.value) and "approach_general_feeder_position" in str(err.value)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_composes_into_a_valid_graph(cfg, strategy):
    (graph,) = runconfig.build_graphs("foraging", strategy, cfg)
    graph.validate()
    drives = set(graph.names("drive"))
    expected = {layer.drive for layer in TREE.layers(strategy)}
    assert drives == expected
    # Shared schemas exist once, whichever layers use them.
    assert graph.names().count("approach_object") == 1


def test_lower_strategies_do_not_carry_upper_schemas(cfg):
    (graph,) = runconfig.build_graphs("foraging", "random_wandering", cfg)
    names = set(graph.names())
    assert "position_sense" not in names and "feeder_position_memory" not in names
    (graph,) = runconfig.build_graphs("foraging", "approach_general_feeder_position", cfg)
    assert {"position_sense", "feeder_position_memory", "low_energy_sense", "turn_toward"} <= set(graph.names())


def test_obstacle_sense_fires_on_short_ranges_and_turn_away_turns_away():
    sense = ObstacleSense("obstacle_sense", params={"near": 0.03, "side_near": 0.012})
    clear = {"ir_sensor": {"ranges": [None, 0.05, None, None, 0.045, 0.04], "max_range": 0.05}}
    assert sense.evaluate(ctx_for(sense, clear, {"ir_sensor": 1.0})) is None
    left_wall = {"ir_sensor": {"ranges": [0.02, 0.01, 0.02, None, None, None], "max_range": 0.05}}
    obstacle = sense.evaluate(ctx_for(sense, left_wall, {"ir_sensor": 1.0}))
    assert obstacle and obstacle["left"] > obstacle["right"]
    turn = TurnAway("turn_away", params={"turn_rate": 2.0})
    cmd = turn.evaluate(ctx_for(turn, {"obstacle_sense": obstacle}, {"avoid_obstacles_drive": 1.0}))
    assert cmd == {"linear": 0.0, "angular": -2.0}  # obstacle on the left: turn right


def test_side_sensor_ignores_a_wall_alongside():
    sense = ObstacleSense("obstacle_sense", params={"near": 0.03, "side_near": 0.012})
    alongside = {"ir_sensor": {"ranges": [0.02, None, None, None, None, None], "max_range": 0.05}}
    assert sense.evaluate(ctx_for(sense, alongside, {"ir_sensor": 1.0})) is None


def test_approach_object_steers_toward_the_bearing_of_the_active_drive():
    comp = ApproachObject("approach_object", params={"gain": 2.0, "max_turn": 2.5})
    percepts = {"approach_full_feeders_drive": {"bearing": 0.3, "speed": 0.1},
                "structured_exploration_drive": {"bearing": -1.0, "speed": 0.1}}
    # Only the drive that fired (level > 0) is followed.
    cmd = comp.evaluate(ctx_for(comp, percepts, {"approach_full_feeders_drive": 1.0,
                                                 "structured_exploration_drive": 0.0}))
    assert cmd["angular"] == pytest.approx(0.6)
    assert 0 < cmd["linear"] < 0.1


def test_turn_toward_turns_toward_the_location_or_searches_without_a_fix():
    comp = TurnToward("turn_toward", params={"gain": 3.0, "max_turn": 2.5, "search_turn": 1.5})
    order = {"approach_general_feeder_position_drive": {"x": -0.6, "y": 0.6}}
    levels = {"approach_general_feeder_position_drive": 1.0}
    # Robot at the south-east facing east: the feeder (north-west) is to its left, behind.
    fix = {"pose": {"x": 0.5, "y": -0.5, "yaw": 0.0}, "landmarks": {}}
    cmd = comp.evaluate(ctx_for(comp, {**order, "position_sense": fix}, levels))
    assert cmd["linear"] == 0.0 and cmd["angular"] == 2.5
    facing = {"pose": {"x": 0.5, "y": -0.5, "yaw": math.atan2(1.1, -1.1) - 0.1}, "landmarks": {}}
    cmd = comp.evaluate(ctx_for(comp, {**order, "position_sense": facing}, levels))
    assert cmd["angular"] == pytest.approx(0.3, abs=1e-6)
    cmd = comp.evaluate(ctx_for(comp, order, levels))
    assert cmd["angular"] == 1.5


def test_exploration_targets_follow_the_square_clockwise():
    seq = ["north_west", "north_east", "south_east", "south_west"]
    assert foraging.exploration_target(seq, "north_west", {}) == "north_east"
    assert foraging.exploration_target(seq, "south_west", {}) == "north_west"
    # Before any corner is reached: the nearest visible landmark.
    seen = {"south_east": {"bearing": 0.1, "width": 0.2}, "south_west": {"bearing": 0.5, "width": 0.6}}
    assert foraging.exploration_target(seq, None, seen) == "south_west"
    assert foraging.exploration_target(seq, None, {}) is None


def test_visible_feeder_drive_needs_the_remembered_position_in_view(cfg):
    drive = foraging.ApproachVisibleFeederPositionDrive(
        "approach_visible_feeder_position_drive", threshold=3.0,
        params={"speed": 0.1, "visible_margin": 0.1, "landmark_radius": 0.35, "recall": 3.0, "arrived": 0.15,
                "camera": cfg["robot"]["camera"], "world": cfg["world"]})
    levels = {"low_energy_sense": 1.0, "feeder_position_memory": 1.0, "position_sense": 1.0}
    memory = {"x": -0.55, "y": 0.55}
    ahead = {"pose": {"x": 0.0, "y": 0.0, "yaw": math.atan2(0.55, -0.55)}, "landmarks": {}}
    behind = {"pose": {"x": 0.0, "y": 0.0, "yaw": math.atan2(-0.55, 0.55)}, "landmarks": {}}
    base = {"low_energy_sense": {"energy": 1.0}, "feeder_position_memory": memory}
    fired = drive.evaluate(ctx_for(drive, {**base, "position_sense": ahead}, levels))
    assert fired and abs(fired["bearing"]) < 1e-9
    assert drive.evaluate(ctx_for(drive, {**base, "position_sense": behind}, levels)) is None
    # No fix: the position next to the north-west corner is seen where that corner's panel is.
    unfixed = {"pose": None, "landmarks": {"north_west": {"bearing": 0.3, "width": 0.2, "clipped": False},
                                           "south_west": {"bearing": 0.9, "width": 0.2, "clipped": False}}}
    fired = drive.evaluate(ctx_for(drive, {**base, "position_sense": unfixed}, levels))
    assert fired == {"bearing": 0.3, "speed": 0.1}
    other = {"pose": None, "landmarks": {"south_west": unfixed["landmarks"]["south_west"]}}
    assert drive.evaluate(ctx_for(drive, {**base, "position_sense": other}, levels)) is None
    # A position far from every landmark is in view only with a fix.
    centre = {**base, "feeder_position_memory": {"x": 0.0, "y": 0.1}, "position_sense": unfixed}
    assert drive.evaluate(ctx_for(drive, centre, levels)) is None


def test_a_feeding_without_a_fix_imprints_the_feeder_sighted_with_one():
    from schema_nodes.codec import TICK_S
    from paper_trees.shared import FeederPositionMemory, FeederSightingMemory
    sighting = FeederSightingMemory("feeder_sighting_memory")
    pose = {"x": 0.1, "y": -0.2, "yaw": math.pi / 2}
    seen = sighting.evaluate(ctx_for(sighting, {"full_feeder_sense": {"bearing": 0.0, "distance": 0.5},
                                                "position_sense": {"pose": pose, "landmarks": {}}}, tick=100), None)
    assert seen["x"] == pytest.approx(0.1) and seen["y"] == pytest.approx(0.3) and seen["time"] == 100 * TICK_S
    # Without a fix (or without the feeder in view) the last sighting is kept.
    blind = {"full_feeder_sense": {"bearing": 0.0, "distance": 0.3}, "position_sense": {"pose": None, "landmarks": {}}}
    assert sighting.evaluate(ctx_for(sighting, blind, tick=110), seen) == seen
    memory = FeederPositionMemory("feeder_position_memory", params={"recall": 5.0, "settle": 1.25})
    feeding = {"energy_sensor": {"energy": 2.0, "charging": True}, "position_sense": {"pose": None, "landmarks": {}},
               "feeder_sighting_memory": seen}
    assert memory.evaluate(ctx_for(memory, feeding, tick=150), None) == {"x": seen["x"], "y": seen["y"]}
    # A sighting older than `recall` belongs to another approach: the feeding is not placed.
    late = 100 + int(6.0 / TICK_S)
    unplaced = memory.evaluate(ctx_for(memory, feeding, tick=late), None)
    assert unplaced == {"unplaced": late * TICK_S} and feeder_position(unplaced) is None
    # A fix in the feeding tick wins; no feeding, no change.
    fixed = {**feeding, "position_sense": {"pose": pose, "landmarks": {}}}
    assert memory.evaluate(ctx_for(memory, fixed, tick=150), None) == {"x": 0.1, "y": -0.2}
    idle = {**fixed, "energy_sensor": {"energy": 1.5, "charging": False}}
    assert memory.evaluate(ctx_for(memory, idle, tick=150), {"x": 1.0, "y": 1.0}) == {"x": 1.0, "y": 1.0}


def test_a_first_feeding_without_a_fix_is_placed_by_the_first_fix_right_after_it():
    from schema_nodes.codec import TICK_S
    from paper_trees.shared import FeederPositionMemory
    memory = FeederPositionMemory("feeder_position_memory", params={"recall": 5.0, "settle": 1.25})
    blind = {"pose": None, "landmarks": {}}
    after = {"pose": {"x": 0.3, "y": -0.6, "yaw": 1.0}, "landmarks": {}}
    contact = {"energy_sensor": {"energy": 2.0, "charging": True}, "position_sense": blind,
               "feeder_sighting_memory": None}
    left = {**contact, "energy_sensor": {"energy": 2.0, "charging": False}}
    # Two ticks in contact without a fix or a sighting, nothing remembered yet: the feeding is
    # unplaced (no position for the approaches), marked at the contact's last tick.
    state = memory.evaluate(ctx_for(memory, contact, tick=500), None)
    state = memory.evaluate(ctx_for(memory, contact, tick=501), state)
    assert state == {"unplaced": 501 * TICK_S} and feeder_position(state) is None
    # No fix yet after the contact: unchanged; the first fix within `settle` places the feeding.
    assert memory.evaluate(ctx_for(memory, left, tick=505), state) == state
    placed = memory.evaluate(ctx_for(memory, {**left, "position_sense": after}, tick=515), state)
    assert placed == {"x": 0.3, "y": -0.6} and feeder_position(placed) == placed
    # A fix later than `settle` after the contact does not: the robot may have left the feeder.
    too_late = 501 + int(1.3 / TICK_S)
    assert memory.evaluate(ctx_for(memory, {**left, "position_sense": after}, tick=too_late), state) == state
    # With a position remembered, a feeding placed by neither leaves it, and a fix after it too.
    earlier = {"x": -0.5, "y": 0.5}
    assert memory.evaluate(ctx_for(memory, contact, tick=600), earlier) == earlier
    assert memory.evaluate(ctx_for(memory, {**left, "position_sense": after}, tick=605), earlier) == earlier


def test_visible_approach_without_a_fix_sees_the_position_relative_to_the_landmarks(cfg):
    from schema_nodes.codec import TICK_S
    params = {"speed": 0.1, "visible_margin": 0.1, "landmark_radius": 0.35, "recall": 3.0, "arrived": 0.15,
              "camera": cfg["robot"]["camera"], "world": cfg["world"]}
    view = foraging.FeederViewMemory("feeder_view_memory", params={k: v for k, v in params.items() if k != "speed"})
    drive = foraging.ApproachVisibleFeederPositionDrive("approach_visible_feeder_position_drive", threshold=3.0,
                                                        params=params)
    feeder = {"x": 0.0, "y": 0.1}          # far from every landmark of the default map
    fixed = {"pose": {"x": 0.0, "y": -0.5, "yaw": math.pi / 2},
             "landmarks": {"north_east": {"bearing": -0.6, "width": 0.1}}}
    state = view.evaluate(ctx_for(view, {"position_sense": fixed, "feeder_position_memory": feeder}, tick=100), None)
    assert state["offsets"] == {"north_east": pytest.approx(0.6)} and state["seen"] == state["time"] == 100 * TICK_S
    levels = {"low_energy_sense": 1.0, "feeder_position_memory": 1.0, "position_sense": 1.0}
    base = {"low_energy_sense": {"energy": 1.0}, "feeder_position_memory": feeder, "feeder_view_memory": state}
    # No fix a moment later: the position is 0.6 rad left of the panel, wherever that is now.
    unfixed = {"pose": None, "landmarks": {"north_east": {"bearing": -0.4, "width": 0.1}}}
    order = drive.evaluate(ctx_for(drive, {**base, "position_sense": unfixed}, levels, tick=110))
    assert order == {"bearing": pytest.approx(0.2), "speed": 0.1}
    # No landmark of the last fix in view: straight on for `recall` seconds, then not any more.
    bare = {"pose": None, "landmarks": {}}
    assert drive.evaluate(ctx_for(drive, {**base, "position_sense": bare}, levels, tick=110)) == \
        {"bearing": 0.0, "speed": 0.1}
    late = 100 + int(3.5 / TICK_S)
    assert drive.evaluate(ctx_for(drive, {**base, "position_sense": bare}, levels, tick=late)) is None
    # ... nor after an obstacle turned the robot away: the exploration takes over.
    blocked = {**base, "position_sense": bare, "obstacle_memory": {"time": 105 * TICK_S, "turn": 1.0}}
    assert drive.evaluate(ctx_for(drive, blocked, levels, tick=110)) is None
    # Not low on energy: nothing.
    assert drive.evaluate(ctx_for(drive, {**base, "low_energy_sense": None, "position_sense": unfixed},
                                  levels, tick=110)) is None


def test_malformed_tree_params_are_refused_naming_file_and_field(tmp_path):
    bad = tmp_path / "foraging.yaml"
    bad.write_text("move:\n  speed: .nan\n")
    with pytest.raises(runconfig.ConfigError, match=r"foraging.yaml: move.speed: must be a finite number"):
        runconfig.load("foraging", params_file=str(bad))
    bad.write_text("move:\n  sped: 0.1\n")
    with pytest.raises(runconfig.ConfigError, match=r"move.sped: unknown field"):
        runconfig.load("foraging", params_file=str(bad))
    bad.write_text("structured_exploration:\n  sequence: [north_west, nowhere]\n")
    with pytest.raises(runconfig.ConfigError, match=r"structured_exploration.sequence"):
        runconfig.load("foraging", params_file=str(bad))
    bad.write_text("move: [1, 2\n")
    with pytest.raises(runconfig.ConfigError, match=r"not valid YAML"):
        runconfig.load("foraging", params_file=str(bad))


def test_turn_toward_dead_reckons_from_the_last_fix_through_headings_without_one():
    from schema_nodes.codec import TICK_S
    from paper_trees.shared import TurnMemory
    comp = TurnToward("turn_toward", params={"gain": 3.0, "max_turn": 2.5, "search_turn": 1.5, "recall": 2.0})
    memory = TurnMemory("turn_memory")
    order = {"approach_general_feeder_position_drive": {"x": -0.6, "y": 0.6}}
    levels = {"approach_general_feeder_position_drive": 1.0}
    fix = {"pose": {"x": 0.5, "y": -0.5, "yaw": 0.0}, "landmarks": {}}
    cmd = comp.evaluate(ctx_for(comp, {**order, "position_sense": fix}, levels, tick=100))
    assert cmd["angular"] == 2.5 and cmd["fix_time"] == pytest.approx(100 * TICK_S)
    state = memory.evaluate(ctx_for(memory, {"turn_toward": cmd}, {"turn_toward": 1.0}, tick=100), None)
    assert state["pose"]["yaw"] == pytest.approx(2.5 * TICK_S)  # one tick of the commanded turn
    # Next tick without a fix: the reckoned pose is used, and the turn slows as it nears the goal.
    target_yaw = math.atan2(1.1, -1.1)
    state = {"pose": {"x": 0.5, "y": -0.5, "yaw": target_yaw - 0.1}, "fix_time": 100 * TICK_S}
    later = comp.evaluate(ctx_for(comp, {**order, "turn_memory": state}, levels, tick=110))
    assert later["angular"] == pytest.approx(0.3, abs=1e-6)
    # A reckoning older than `recall` seconds is not trusted: search turn.
    stale = comp.evaluate(ctx_for(comp, {**order, "turn_memory": state}, levels, tick=200))
    assert stale["angular"] == 1.5 and stale["pose"] is None
    # The memory forgets when the competence is not in use.
    from schema_nodes import Memory
    assert memory.evaluate(ctx_for(memory, {}, {}, tick=201), state) == Memory.FORGET


def test_both_trees_check_and_print_and_draw(tmp_path):
    import subprocess
    import sys
    from strategy_trees.registry import load_tree
    load_tree("foraging").check()
    load_tree("conflict").check()  # its layers inhibit foraging drives: known through built_on
    png = tmp_path / "tree.png"
    out = subprocess.run([sys.executable, "scripts/tree.py", "conflict", "--draw", str(png)],
                         capture_output=True, text=True, timeout=120, cwd=str(__import__("pathlib").Path(__file__).parents[1]))
    assert out.returncode == 0, out.stderr
    assert "stylized_hierarchy_formation" in out.stdout and "pecking_order_adherence" in out.stdout
    assert png.stat().st_size > 10_000
    bad = subprocess.run([sys.executable, "scripts/tree.py", "nonsense"], capture_output=True, text=True,
                         timeout=120, cwd=str(__import__("pathlib").Path(__file__).parents[1]))
    assert bad.returncode == 2 and "valid trees: foraging, conflict" in bad.stderr and "Traceback" not in bad.stderr


def test_general_approach_detours_straight_on_after_an_obstacle():
    from schema_nodes.codec import TICK_S
    drive = foraging.ApproachGeneralFeederPositionDrive("approach_general_feeder_position_drive",
                                                        params={"recall": 2.0, "give_way": 4.0})
    hungry = {"low_energy_sense": {"energy": 1.2}, "feeder_position_memory": {"x": -0.6, "y": 0.6},
              "position_sense": {"pose": {"x": 0.5, "y": -0.5, "yaw": 0.0}, "landmarks": {}}}
    levels = {"low_energy_sense": 1.0, "feeder_position_memory": 1.0}
    tick = 1000
    free = drive.evaluate(ctx_for(drive, hungry, levels, tick=tick))
    assert free == {"x": -0.6, "y": 0.6}
    just_blocked = {**hungry, "obstacle_memory": {"time": (tick - 10) * TICK_S}}
    assert drive.evaluate(ctx_for(drive, just_blocked, levels, tick=tick))["detour"] is True
    long_ago = {**hungry, "obstacle_memory": {"time": (tick - 100) * TICK_S}}
    assert "detour" not in drive.evaluate(ctx_for(drive, long_ago, levels, tick=tick))
    # The competence goes straight on during a detour, whatever the bearing of the goal.
    comp = TurnToward("turn_toward", params={"speed": 0.1})
    order = {"approach_general_feeder_position_drive": {"x": -0.6, "y": 0.6, "detour": True}}
    cmd = comp.evaluate(ctx_for(comp, {**order, "position_sense": hungry["position_sense"]},
                                {"approach_general_feeder_position_drive": 1.0}, tick=tick))
    assert cmd["linear"] == 0.1 and cmd["angular"] == 0.0 and cmd["pose"] is not None


def test_exploration_resumes_the_square_from_any_corner_it_reaches():
    cfg = runconfig.load("foraging")
    params = {**cfg["params"]["structured_exploration"],
              **foraging.TREE.derive_params(cfg)["structured_exploration"], "world": cfg["world"]}
    params = {k: v for k, v in params.items() if k in foraging.ExplorationMemory.defaults}
    memory = foraging.ExplorationMemory("exploration_memory", params=params)
    # Last corner reached: north_east, so the target is south_east; a higher layer took the
    # robot to the north-west corner instead (to the feeder).
    near_nw = {"pose": {"x": -0.6, "y": 0.55, "yaw": 2.4}, "landmarks": {}}
    state = memory.evaluate(ctx_for(memory, {"position_sense": near_nw}), {"reached": "north_east"})
    assert state == {"reached": "north_west"}
    assert foraging.exploration_target(params["sequence"], state["reached"], {}) == "north_east"
    # Between the last corner reached and the target (east of the centre, between the
    # north-east and the south-east corner), nothing is reached: the memory keeps its corner.
    between = {"pose": {"x": 0.3, "y": 0.0, "yaw": 0.0}, "landmarks": {}}
    assert memory.evaluate(ctx_for(memory, {"position_sense": between}), {"reached": "north_east"}) == \
        {"reached": "north_east"}
    # Without a fix the memory keeps its corner wherever the robot is.
    unfixed = {"pose": None, "landmarks": {}}
    assert memory.evaluate(ctx_for(memory, {"position_sense": unfixed}), {"reached": "north_east"}) == \
        {"reached": "north_east"}


def test_exploration_resumes_from_where_a_detour_left_the_robot():
    """A higher layer (or an obstacle) took the robot past the target without reaching it:
    the lap goes on from the landmark the robot has passed last, clockwise around the arena
    centre, not back to the stale target behind it."""
    cfg = runconfig.load("foraging")
    params = {**cfg["params"]["structured_exploration"],
              **foraging.TREE.derive_params(cfg)["structured_exploration"], "world": cfg["world"]}
    params = {k: v for k, v in params.items() if k in foraging.ExplorationMemory.defaults}
    memory = foraging.ExplorationMemory("exploration_memory", params=params)
    # Last reached: north_east (target south_east); the robot now stands in the south-west
    # quarter, past south_east and short of south_west, beyond reach of both.
    south = {"pose": {"x": -0.2, "y": -0.45, "yaw": 3.0}, "landmarks": {}}
    state = memory.evaluate(ctx_for(memory, {"position_sense": south}), {"reached": "north_east"})
    assert state == {"reached": "south_east"}
    assert foraging.exploration_target(params["sequence"], state["reached"], {}) == "south_west"
    # The same direction from the centre, but in the interior (a higher layer crossing the
    # arena): the place on the lap is unclear, and the memory is kept.
    inside = {"pose": {"x": -0.2, "y": -0.3, "yaw": 3.0}, "landmarks": {}}
    assert memory.evaluate(ctx_for(memory, {"position_sense": inside}), {"reached": "north_east"}) == \
        {"reached": "north_east"}
    # Not yet at the last corner reached (short of it, clockwise): nothing changes.
    short = {"pose": {"x": -0.2, "y": 0.45, "yaw": 0.0}, "landmarks": {}}
    assert memory.evaluate(ctx_for(memory, {"position_sense": short}), {"reached": "north_east"}) == \
        {"reached": "north_east"}


def test_landmark_passed_follows_the_boundary_clockwise_on_any_layout():
    # A 2 m x 1 m arena with landmarks along its walls, not in its corners.
    world = {"arena": {"size": [2.0, 1.0]},
             "landmarks": [{"name": "n", "wall": "north", "at": 0.5, "extent": 0.2},
                           {"name": "e", "wall": "east", "at": 0.0, "extent": 0.2},
                           {"name": "s", "wall": "south", "at": -0.3, "extent": 0.2},
                           {"name": "w", "wall": "west", "at": 0.1, "extent": 0.2}]}
    sequence = foraging.boundary_sequence(world)
    assert sequence == ["w", "n", "e", "s"]
    cases = {(-0.9, 0.45): "w", (0.7, 0.45): "n", (0.9, -0.3): "e", (0.0, -0.45): "e", (-0.5, -0.45): "s",
             (-0.9, -0.2): "s"}
    for (x, y), passed in cases.items():
        assert foraging.landmark_passed(sequence, {"x": x, "y": y, "yaw": 0.0}, world) == passed, (x, y)


def test_exploration_search_turns_on_the_way_the_avoidance_turned():
    from schema_nodes.codec import TICK_S
    drive = foraging.StructuredExplorationDrive(
        "structured_exploration_drive",
        params={"sequence": CLOCKWISE, "search_bearing": -1.2, "follow_avoidance": 3.0})
    # Just fed at the north-west corner: the next corner (north-east) is out of view.
    position = {"pose": None, "landmarks": {"north_west": {"bearing": 0.8, "width": 0.6}}}
    memory = {"reached": "north_west"}
    levels = {"energy_sensor": 1.0, "position_sense": 1.0}
    tick = 1000

    def search(blocked):
        percepts = {"position_sense": position, "exploration_memory": memory, "obstacle_memory": blocked}
        return drive.evaluate(ctx_for(drive, percepts, levels, tick=tick))["bearing"]

    assert search(None) == -1.2  # no obstacle met: right, as at every corner
    # The avoidance just turned left (away from the feeder): the search goes on turning left
    # rather than back into the feeder, and turns right again once that has passed.
    assert search({"time": (tick - 5) * TICK_S, "turn": 1.0}) == 1.2
    assert search({"time": (tick - 5) * TICK_S, "turn": -1.0}) == -1.2
    assert search({"time": (tick - 100) * TICK_S, "turn": 1.0}) == -1.2
    # The target in view: head for it, whatever the avoidance did.
    position["landmarks"]["north_east"] = {"bearing": -0.4, "width": 0.2}
    assert search({"time": (tick - 5) * TICK_S, "turn": 1.0}) == -0.4


def test_obstacle_memory_records_the_avoidance_turn():
    from paper_trees.shared import ObstacleMemory, turn_side
    memory = ObstacleMemory("obstacle_memory")
    left = {"left": 0.8, "right": 0.1, "min_range": 0.01}
    state = memory.evaluate(ctx_for(memory, {"obstacle_sense": left}), None)
    assert state["turn"] == turn_side(left) == -1.0
    turn_away = TurnAway("turn_away", params={"turn_rate": 2.5})
    assert turn_away.evaluate(ctx_for(turn_away, {"obstacle_sense": left}))["angular"] == -2.5
    assert memory.evaluate(ctx_for(memory, {}), state) == state  # kept once the obstacle is gone


def wall_centre_world():
    """A 2 x 1 m arena with one landmark at the middle of each wall."""
    return {"arena": {"size": [2.0, 1.0]},
            "landmarks": [{"name": f"{wall}_1", "wall": wall, "at": 0.0, "extent": 0.3}
                          for wall in ("north", "east", "south", "west")]}


def test_a_location_is_defined_by_the_landmarks_at_or_around_it():
    # Wall panels at the middle of each wall of a 2 x 1 m arena.
    world = wall_centre_world()
    # Between two landmarks along the boundary: both define it (the lap passes west_1,
    # then the point, then north_1).
    assert foraging.location_landmarks(world, {"x": -0.8, "y": 0.4}, 0.25) == ("north_1", "west_1")
    assert foraging.location_landmarks(world, {"x": 0.8, "y": -0.4}, 0.25) == ("east_1", "south_1")
    # At a landmark: that landmark alone.
    assert foraging.location_landmarks(world, {"x": 0.85, "y": 0.05}, 0.25) == ("east_1",)
    # A point in the interior (farther than the radius from the walls) is defined by none.
    assert foraging.location_landmarks(world, {"x": 0.3, "y": 0.0}, 0.25) == ()


def test_the_position_is_in_view_when_a_landmark_that_defines_it_is(cfg):
    world = wall_centre_world()
    params = {"speed": 0.1, "visible_margin": 0.0, "landmark_radius": 0.25, "recall": 3.0, "arrived": 0.15,
              "camera": cfg["robot"]["camera"], "world": world}
    feeder = {"x": -0.8, "y": 0.4}           # between west_1 and north_1
    # From the south-east, heading north: the position lies 63 degrees to the left, just out of
    # the 120-degree view, but north_1, which defines it, is in view: the approach turns to it.
    pose = {"x": 0.6, "y": -0.3, "yaw": math.pi / 2}
    expected = foraging.bearing_from(pose, feeder["x"], feeder["y"])
    assert abs(expected) > math.radians(60)
    seen = {"pose": pose, "landmarks": {"north_1": {"bearing": 0.6, "width": 0.1}}}
    assert foraging.visible_bearing(seen, feeder, None, 10.0, params) == pytest.approx(expected)
    # Only landmarks that do not define it in view: not in view.
    other = {"pose": pose, "landmarks": {"east_1": {"bearing": -0.9, "width": 0.1}}}
    assert foraging.visible_bearing(other, feeder, None, 10.0, params) is None
    # Without a fix and without the view memory's offsets: where the defining landmark is.
    unfixed = {"pose": None, "landmarks": {"north_1": {"bearing": 0.6, "width": 0.1}}}
    assert foraging.visible_bearing(unfixed, feeder, None, 10.0, params) == pytest.approx(0.6)


def test_after_an_obstacle_the_visible_approach_skirts_it_instead_of_turning_back(cfg):
    # The position is ahead and to the right; the avoidance has just turned the robot left
    # (turn +1) away from a box in between. For `skirt` s the approach goes
    # straight on along the box instead of turning back into it; a turn further away from
    # it is kept; afterwards it heads for the position again.
    assert foraging.skirt(-0.8, {"time": 10.0, "turn": 1.0}, 11.0, 3.0) == 0.0
    assert foraging.skirt(0.4, {"time": 10.0, "turn": 1.0}, 11.0, 3.0) == 0.4
    assert foraging.skirt(-0.8, {"time": 10.0, "turn": -1.0}, 11.0, 3.0) == -0.8
    assert foraging.skirt(-0.8, {"time": 10.0, "turn": 1.0}, 13.5, 3.0) == -0.8
    assert foraging.skirt(-0.8, None, 11.0, 3.0) == -0.8
    world = wall_centre_world()
    params = {"speed": 0.1, "visible_margin": 0.0, "landmark_radius": 0.25, "recall": 3.0, "arrived": 0.15,
              "skirt": 3.0, "camera": cfg["robot"]["camera"], "world": world}
    drive = foraging.ApproachVisibleFeederPositionDrive("approach_visible_feeder_position_drive", threshold=3.0,
                                                        params=params)
    levels = {"low_energy_sense": 1.0, "feeder_position_memory": 1.0, "position_sense": 1.0}
    feeder = {"x": -0.8, "y": 0.4}
    pose = {"x": 0.2, "y": 0.0, "yaw": math.pi - 0.2}        # the position 0.18 rad to the right
    base = {"low_energy_sense": {"energy": 1.0}, "feeder_position_memory": feeder,
            "position_sense": {"pose": pose, "landmarks": {}},
            "feeder_view_memory": {"offsets": {}, "time": 9.9, "distance": 1.08, "seen": 9.9}}
    from schema_nodes.codec import TICK_S
    tick = int(10.5 / TICK_S)
    free = drive.evaluate(ctx_for(drive, base, levels, tick=tick))
    assert free["bearing"] == pytest.approx(foraging.bearing_from(pose, -0.8, 0.4)) and free["bearing"] < 0
    blocked = {**base, "obstacle_memory": {"time": 10.0, "turn": 1.0}}
    assert drive.evaluate(ctx_for(drive, blocked, levels, tick=tick)) == {"bearing": 0.0, "speed": 0.1}
    # At the position an obstacle is the feeder or the wall beside it: no detour.
    there = {**blocked, "feeder_view_memory": {**base["feeder_view_memory"], "distance": 0.1}}
    assert drive.evaluate(ctx_for(drive, there, levels, tick=tick))["bearing"] == pytest.approx(free["bearing"])


def test_the_view_memory_keeps_the_distance_at_the_last_fix():
    view = foraging.FeederViewMemory("feeder_view_memory",
                                     params={"visible_margin": 0.0, "arrived": 0.15, "landmark_radius": 0.25,
                                             "recall": 3.0, "camera": {"fov_deg": 120.0, "pixels": 120},
                                             "world": {"arena": {"size": 1.0},
                                                       "landmarks": [{"name": "a", "wall": "north", "at": 0.0,
                                                                      "extent": 0.2}]}})
    feeder = {"x": 0.3, "y": 0.4}
    fixed = {"pose": {"x": 0.0, "y": 0.0, "yaw": 0.0}, "landmarks": {}}
    state = view.evaluate(ctx_for(view, {"position_sense": fixed, "feeder_position_memory": feeder}, tick=10), None)
    assert state["distance"] == pytest.approx(0.5)
    unfixed = {"pose": None, "landmarks": {}}
    later = view.evaluate(ctx_for(view, {"position_sense": unfixed, "feeder_position_memory": feeder}, tick=20), state)
    assert later["distance"] == pytest.approx(0.5) and later["time"] == state["time"]
    # May the robot be within `arrived` of it? The distance less what `speed` covers since.
    p = {"speed": 0.1, "arrived": 0.15}
    assert not foraging.near_position(state, state["time"] + 1.0, p)
    assert foraging.near_position(state, state["time"] + 4.0, p)
    assert not foraging.near_position(None, 0.0, p)
