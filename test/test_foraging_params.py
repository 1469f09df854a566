"""The foraging tree's derived parameters: from the world's landmark map and arena size and
the robot's speed, camera, body and energy model, never from the default layout (issue 14)."""
import copy
import math

import pytest
import yaml

from experiment_harness import runconfig
from schema_nodes.schema import thaw
from paper_trees import foraging

import variant_worlds

TREE = foraging.TREE
ROOT = "approach_general_feeder_position"


def world_with(points, side=1.5):
    """A minimal world for the derivations: landmarks at the given reference points."""
    return {"arena": {"size": side},
            "landmarks": [{"name": name, "corner": list(p)} for name, p in points.items()],
            "feeder": {"radius": 0.03}}


def robot(decay_per_tick=0.0016, tick=0.064, energy_max=2.0):
    return {"tick_period": tick, "energy": {"max": energy_max, "decay_per_tick": decay_per_tick},
            "body": {"diameter": 0.055}, "camera": {"fov_deg": 120.0, "pixels": 120}}


def schema_params(cfg, name):
    graph = TREE.build_graphs(ROOT, cfg)[0]
    return graph.schemas[name].params


def test_sequence_runs_clockwise_around_the_arena_from_any_names_and_order():
    points = {"b": (0.6, -0.6), "top": (0.0, 0.6), "d": (-0.6, -0.6), "a": (0.6, 0.6), "w": (-0.6, 0.1)}
    seq = foraging.boundary_sequence(world_with(points, side=1.2))
    assert seq == ["w", "top", "a", "b", "d"]  # clockwise: a right turn at each landmark
    # The sequence is a cycle: the next landmark is always the clockwise neighbour.
    assert foraging.exploration_target(seq, "d", {}) == "w"


def test_sequence_of_the_default_map_is_the_papers_square():
    cfg = runconfig.load("foraging")
    derived = TREE.derive_params(cfg)["structured_exploration"]["sequence"]
    assert derived == ["north_west", "north_east", "south_east", "south_west"]


def test_low_energy_threshold_follows_energy_model_camera_and_speed_not_the_arena():
    points = {"a": (0.5, 0.5), "b": (-0.5, -0.5)}
    cfg = {"world": world_with(points, side=1.0), "robot": robot()}
    threshold = TREE.derive_params(cfg)["low_energy"]["threshold"]
    # The feeder (radius 0.03) spans 4 of the 120 pixels of a 120-degree camera at
    # 0.03 / sin(2 deg) = 0.86 m; at 0.12 m/s the robot can be that far from it after
    # 7.2 s, at 0.025 energy per second, spent from the energy after a feeding (2.0).
    seeing = 0.03 / math.sin(math.radians(2.0))
    spent = seeing / 0.12 * (0.0016 / 0.064)
    assert threshold == pytest.approx(2.0 - spent)
    assert TREE.derive_params(cfg)["approach_full_feeders"]["max_distance"] == pytest.approx(seeing)
    # Faster decay: the same time costs more energy, the sense fires at a lower level.
    faster = TREE.derive_params({"world": world_with(points, 1.0), "robot": robot(0.0024)})
    assert faster["low_energy"]["threshold"] == pytest.approx(2.0 - 1.5 * spent)
    # The arena's size does not enter: a 2.0 m square or a rectangle fire at the same level.
    large = TREE.derive_params({"world": world_with(points, 2.0), "robot": robot()})
    assert large["low_energy"]["threshold"] == pytest.approx(threshold)
    rect = {"world": {**world_with(points), "arena": {"size": [2.0, 1.0]}}, "robot": robot()}
    assert TREE.derive_params(rect)["low_energy"]["threshold"] == pytest.approx(threshold)
    # A larger feeder is recognised farther away: the robot explores on longer.
    big = {"world": {**world_with(points), "feeder": {"radius": 0.06}}, "robot": robot()}
    assert TREE.derive_params(big)["low_energy"]["threshold"] == pytest.approx(2.0 - 2.0 * spent, rel=1e-3)
    # The cruising speed is the fastest of the layers': only raising all of them halves the time.
    slow = {"world": world_with(points, 1.0), "robot": robot(),
            "params": {"structured_exploration": {"speed": 0.06}}}
    assert TREE.derive_params(slow)["low_energy"]["threshold"] == pytest.approx(threshold)
    fast = {"world": world_with(points, 1.0), "robot": robot(),
            "params": {"move": {"speed": 0.24}}}
    assert TREE.derive_params(fast)["low_energy"]["threshold"] == pytest.approx(2.0 - 0.5 * spent)
    # Never below zero (the feeder out of sight only after a full charge is spent).
    huge = TREE.derive_params({"world": world_with(points, 1.0), "robot": robot(0.05)})
    assert huge["low_energy"]["threshold"] == 0.0


def test_nothing_derived_reads_the_feeder_position_or_refill_time():
    cfg = runconfig.load("foraging")
    moved = copy.deepcopy(cfg)
    moved["world"]["feeder"]["position"] = [0.58, -0.58]
    moved["world"]["feeder"]["refill_time"] = 60.0
    assert TREE.derive_params(moved) == TREE.derive_params(cfg)


def test_reach_distance_and_landmark_radius_scale_with_the_arena():
    for side in (1.0, 2.0):
        h = side / 2
        pts = {"ne": (h, h), "se": (h, -h), "sw": (-h, -h), "nw": (-h, h)}
        derived = TREE.derive_params({"world": world_with(pts, side), "robot": robot()})
        assert derived["structured_exploration"]["reach_distance"] == pytest.approx(side / 4)
        assert derived["approach_visible_feeder_position"]["landmark_radius"] == pytest.approx(side / 4)


def test_feeder_range_and_follow_avoidance_come_from_the_robot():
    derived = TREE.derive_params({"world": world_with({"a": (0.7, 0.7)}), "robot": robot()})
    # The 6 cm feeder spans 4 one-degree pixels 0.86 m away.
    assert derived["approach_full_feeders"]["max_distance"] == pytest.approx(0.03 / math.sin(math.radians(2.0)))
    coarse = robot()
    coarse["camera"]["pixels"] = 60
    assert TREE.derive_params({"world": world_with({"a": (0.7, 0.7)}), "robot": coarse})[
        "approach_full_feeders"]["max_distance"] == pytest.approx(0.03 / math.sin(math.radians(4.0)))
    # A full turn at max_turn 2.5 rad/s plus one body diameter at 0.12 m/s.
    assert derived["structured_exploration"]["follow_avoidance"] == pytest.approx(2 * math.pi / 2.5 + 0.055 / 0.12)
    # The visible approach skirts an obstacle for one body diameter at its speed (0.12 m/s).
    assert derived["approach_visible_feeder_position"]["skirt"] == pytest.approx(0.055 / 0.12)
    # A fix places an unplaced feeding while the robot, at its cruising speed (0.12 m/s), can
    # still be within `arrived` (0.15 m) of the feeder; a faster layer shortens it.
    assert derived["feeder_position_memory"]["settle"] == pytest.approx(0.15 / 0.12)
    fast = TREE.derive_params({"world": world_with({"a": (0.7, 0.7)}), "robot": robot(),
                               "params": {"move": {"speed": 0.15}}})
    assert fast["feeder_position_memory"]["settle"] == pytest.approx(0.15 / 0.15)


@pytest.mark.parametrize("section,key,value", [("low_energy", "threshold", 1.6),
                                               ("structured_exploration", "reach_distance", 0.5),
                                               ("structured_exploration", "sequence", ["north_west"])])
def test_a_parameter_file_overrides_a_derived_parameter(tmp_path, section, key, value):
    with open(TREE.params_file) as handle:
        params = yaml.safe_load(handle)
    params.setdefault(section, {})[key] = value
    path = tmp_path / "foraging.yaml"
    path.write_text(yaml.safe_dump(params))
    cfg = runconfig.load("foraging", params_file=str(path))
    assert value != TREE.derive_params(cfg)[section][key]
    (graph,) = TREE.build_graphs("approach_general_feeder_position", cfg)
    in_section = {n for n, spec in TREE.all_schemas().items() if spec.params == section}
    in_section |= {layer.drive for layer in TREE.all_layers().values() if layer.params == section}
    users = [graph.schemas[n] for n in in_section if n in graph.schemas and key in type(graph.schemas[n]).defaults]
    assert users and all(thaw(u.params[key]) == value for u in users)


def test_the_composed_schemas_get_the_derived_values():
    cfg = runconfig.load("foraging")
    derived = TREE.derive_params(cfg)
    memory = schema_params(cfg, "exploration_memory")
    assert list(memory["sequence"]) == derived["structured_exploration"]["sequence"]
    assert memory["reach_distance"] == derived["structured_exploration"]["reach_distance"]
    assert schema_params(cfg, "low_energy_sense")["threshold"] == derived["low_energy"]["threshold"]
    assert schema_params(cfg, "full_feeder_sense")["max_distance"] == derived["approach_full_feeders"]["max_distance"]
    assert schema_params(cfg, "structured_exploration_drive")["follow_avoidance"] == \
        derived["structured_exploration"]["follow_avoidance"]
    assert schema_params(cfg, "approach_visible_feeder_position_drive")["skirt"] == \
        derived["approach_visible_feeder_position"]["skirt"]
    assert schema_params(cfg, "feeder_position_memory")["settle"] == derived["feeder_position_memory"]["settle"]


@pytest.mark.parametrize("name", sorted(variant_worlds.variants()))
def test_the_tree_loads_on_variant_worlds_without_default_names(tmp_path, name):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(variant_worlds.variants()[name]))
    cfg = runconfig.load("foraging", world_file=str(path))
    names = [lm["name"] for lm in cfg["world"]["landmarks"]]
    memory = schema_params(cfg, "exploration_memory")
    assert sorted(memory["sequence"]) == sorted(names)
    side = float(cfg["world"]["arena"]["size"])
    assert memory["reach_distance"] == pytest.approx(side / 4)
    # Consecutive landmarks of the sequence are neighbours along the boundary, clockwise.
    pts = [foraging.landmark_point(cfg["world"], n) for n in memory["sequence"]]
    turns = [math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]) for a, b in zip(pts, pts[1:] + pts[:1])]
    assert all(math.remainder(t, 2 * math.pi) < 0 for t in turns)


def test_renamed_landmarks_need_no_default_name():
    world = variant_worlds.variants()["feeder_sw_renamed"]
    assert not {"north_west", "north_east", "south_east", "south_west"} & {lm["name"] for lm in world["landmarks"]}
    assert foraging.boundary_sequence(world)[0].startswith("panel_")
