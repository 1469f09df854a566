"""Rectangular arenas and landmark panels anywhere along the walls, in the simulator."""
import math

import numpy as np
import pytest
import yaml

from khepera_sim.arena import landmark_panels
from khepera_sim.config import DEFAULT_WORLD, load_config
from khepera_sim.world import World

PANEL = [20, 200, 200]


def _rect_world(tmp_path):
    d = yaml.safe_load(DEFAULT_WORLD.read_text())
    d["arena"]["size"] = [2.0, 1.2]
    for lm in d["landmarks"]:
        lm["corner"] = [math.copysign(1.0, lm["corner"][0]), math.copysign(0.6, lm["corner"][1])]
    d["landmarks"].append({"name": "south_mid", "wall": "south", "at": 0.3, "extent": 0.4, "colour": PANEL})
    d["landmarks"].append({"name": "east_mid", "wall": "east", "at": -0.1, "extent": 0.3, "colour": [230, 120, 20]})
    d["feeder"]["position"] = [-0.8, 0.4]
    path = tmp_path / "rect.yaml"
    path.write_text(yaml.safe_dump(d))
    return load_config(world_path=path, robot_overrides={"camera": {"noise_sd": 0.0}, "wheels": {"noise_sd": 0.0}})


def _seen(world, x, y, yaw, point):
    """The noise-free pixel looking at world `point` from pose (x, y, yaw)."""
    name = world.names[0]
    world.set_pose(name, x, y, yaw)
    bearing = math.atan2(point[1] - y, point[0] - x) - yaw
    col = world.camera.column_of((bearing + math.pi) % (2 * math.pi) - math.pi)
    return world.sense()[name].image[0, col].astype(int)


def test_wall_panel_is_seen_where_it_is_and_only_there(tmp_path):
    cfg = _rect_world(tmp_path)
    world = World(cfg, robots=1, seed=0)
    shade = cfg.world["arena"]["shading"]
    grey = np.array(cfg.world["arena"]["wall_colour"]) * shade["south"]
    panel = np.array(PANEL) * shade["south"]
    # Facing the south wall (y = -0.6) from (0.3, -0.2): the panel spans x in [0.1, 0.5].
    for x_wall, expected in ((0.3, panel), (0.15, panel), (0.45, panel), (0.02, grey), (0.6, grey)):
        assert np.abs(_seen(world, 0.3, -0.2, -math.pi / 2, (x_wall, -0.6)) - expected).max() <= 1, x_wall
    east = np.array([230, 120, 20]) * shade["east"]
    assert np.abs(_seen(world, 0.6, -0.1, 0.0, (1.0, -0.1)) - east).max() <= 1
    # The corner panels of the rectangle run along both walls from its corners.
    ne = np.array(cfg.world["landmarks"][0]["colour"]) * shade["north"]
    assert np.abs(_seen(world, 0.5, 0.0, math.pi / 2, (0.85, 0.6)) - ne).max() <= 1


def test_rectangle_walls_stop_the_robot(tmp_path):
    cfg = _rect_world(tmp_path)
    world = World(cfg, robots=1, seed=0)
    name = world.names[0]
    radius = cfg.robot["body"]["diameter"] / 2
    world.set_pose(name, 0.6, 0.0, 0.0)
    for _ in range(150):                      # 0.12 m/s for 9.6 s: far past the east wall at x = 1.0
        world.sense()
        world.step({name: (0.12, 0.0)})
    assert 1.0 - radius - 0.005 < world.robot(name).pose[0] <= 1.0 - radius + 0.002
    world.set_pose(name, 0.0, 0.3, math.pi / 2)
    for _ in range(100):                      # north wall at y = 0.6, not the square's 0.75
        world.sense()
        world.step({name: (0.12, 0.0)})
    assert world.robot(name).pose[1] == pytest.approx(0.6 - radius, abs=0.005)


def test_panels_become_markers(tmp_path):
    from builtin_interfaces.msg import Time

    from khepera_sim.markers import build_scenery
    cfg = _rect_world(tmp_path)
    world = World(cfg, robots=1, seed=0)
    markers = [m for m in build_scenery(world, Time()) if m.ns == "landmarks"]
    assert len(markers) == len(landmark_panels(cfg.world)) == 2 * 4 + 2
    south = [m for m in markers if m.pose.position.y < -0.59 and m.scale.x == pytest.approx(0.4)]
    assert len(south) == 1 and south[0].pose.position.x == pytest.approx(0.3)
