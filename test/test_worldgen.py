"""The world family (khepera_sim.worldgen, scripts/worlds.py): reproducible, valid, varied."""
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from khepera_sim.arena import box_corners, half_extents, landmark_panels, point_polygon_distance
from khepera_sim.config import load_config
from khepera_sim.world import World
from khepera_sim.worldgen import MIN_COLOUR_ANGLE, colour_angle, reachable, write_family

ROOT = Path(__file__).resolve().parents[1]
RADIUS = load_config().robot["body"]["diameter"] / 2


@pytest.fixture(scope="module")
def family(tmp_path_factory):
    """World 0 and 1 of seeds 0..9, and seed 0's first 4 worlds."""
    out = tmp_path_factory.mktemp("family")
    paths = []
    for seed in range(10):
        paths += write_family(seed, 2, str(out / f"s{seed}"))
    return paths + write_family(0, 4, str(out / "s0_more"))


def test_same_seed_same_bytes_and_a_longer_family_extends_a_shorter_one(tmp_path, family):
    again = write_family(3, 2, str(tmp_path / "again"))
    first = [p for p in family if "/s3/" in p]
    assert [Path(p).read_bytes() for p in again] == [Path(p).read_bytes() for p in first]
    longer = [p for p in family if "/s0_more/" in p]
    assert [Path(p).read_bytes() for p in longer[:2]] == [Path(p).read_bytes() for p in family[:2]]
    assert Path(family[0]).read_bytes() != Path(family[2]).read_bytes()   # seed 1 differs from seed 0


def _world_colours(w):
    cols = [w["arena"]["wall_colour"], w["feeder"]["colour_full"], w["feeder"]["colour_empty"]]
    return cols + [o["colour"] for o in w["obstacles"]] + [r["colour"] for r in w["robots"]]


def test_every_world_is_valid_and_keeps_the_premises(family):
    for path in family:
        w = load_config(world_path=path).world       # the loader's checks (test_world_validation)
        hx, hy = half_extents(w["arena"])
        assert all(1.0 <= 2 * h <= 2.5 for h in (hx, hy)), path
        assert len(w["landmarks"]) >= 4 and len(w["robots"]) == 2 and 0 <= len(w["obstacles"]) <= 4
        colours = [lm["colour"] for lm in w["landmarks"]]
        for i, c in enumerate(colours):
            others = colours[:i] + colours[i + 1:] + _world_colours(w)
            assert min(colour_angle(c, o) for o in others) >= MIN_COLOUR_ANGLE, (path, c)
        fx, fy = w["feeder"]["position"]
        assert min(hx - abs(fx), hy - abs(fy)) <= 0.22 + 1e-9, path   # near the boundary
        assert reachable(w, RADIUS), path


def test_the_family_varies(family):
    worlds = [load_config(world_path=p).world for p in family[:20]]
    assert len({tuple(w["arena"]["size"]) for w in worlds}) == 20
    assert len({abs(w["arena"]["size"][0] - w["arena"]["size"][1]) > 0.2 for w in worlds}) == 2   # squarish and long
    assert len({len(w["landmarks"]) for w in worlds}) >= 3
    kinds = {("corner" in lm) for w in worlds for lm in w["landmarks"]}
    assert kinds == {True, False}                   # corner panels and wall panels
    assert len({tuple(w["feeder"]["position"]) for w in worlds}) == 20
    in_corner = [min(*[h - abs(c) for h, c in zip(half_extents(w["arena"]), w["feeder"]["position"])]) > 0
                 and max(h - abs(c) for h, c in zip(half_extents(w["arena"]), w["feeder"]["position"])) <= 0.22 + 1e-9
                 for w in worlds]
    assert any(in_corner) and not all(in_corner)   # feeders in corners and along walls
    assert len({len(w["obstacles"]) for w in worlds}) >= 3
    sides = {q for w in worlds for q in ("north", "east", "south", "west")
             if any(lm.get("wall") == q for lm in w["landmarks"])}
    assert len(sides) == 4


def test_reachability_fails_when_an_obstacle_cuts_the_feeder_off():
    w = load_config().world
    barrier = {"name": "barrier", "centre": [-0.3, 0.0], "size": [0.04, 1.5], "yaw": 0.0, "colour": [235, 235, 235]}
    assert reachable(w, RADIUS)
    assert not reachable(dict(w, obstacles=[barrier]), RADIUS)
    gap = dict(barrier, size=[0.04, 1.3])            # 0.1 m at each end: a Khepera (0.055 m) passes
    assert reachable(dict(w, obstacles=[gap]), RADIUS)
    narrow = dict(barrier, size=[0.04, 1.41])        # 0.045 m: it does not
    assert not reachable(dict(w, obstacles=[narrow]), RADIUS)


def test_a_short_run_on_generated_worlds_stays_in_free_space(family):
    for path in family[:6:2]:
        cfg = load_config(world_path=path)
        w = cfg.world
        hx, hy = half_extents(w["arena"])
        boxes = [box_corners(o["centre"], o["size"], o["yaw"]) for o in w["obstacles"]]
        world = World(cfg, robots=2, seed=1)
        for _ in range(400):                          # 25.6 s of wandering: forward, turn at obstacles
            readings = world.sense()
            cmds = {}
            for name, r in readings.items():
                front = min(r.ir_range[1:5])
                cmds[name] = (0.0, 2.0) if front < 0.04 else (0.12, 0.0)
            world.step(cmds)
            for robot in world.live_robots():
                x, y, _ = robot.pose
                assert abs(x) <= hx - RADIUS + 0.003 and abs(y) <= hy - RADIUS + 0.003, path
                assert all(point_polygon_distance((x, y), b) >= RADIUS - 0.003 for b in boxes), path
        assert len(landmark_panels(w)) >= 4


def test_script_help_describes_the_family_and_bad_count_is_one_line(tmp_path):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    script = str(ROOT / "scripts" / "worlds.py")
    help_text = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True,
                               timeout=60, env=env).stdout
    for word in ("rectangle", "landmarks", "feeder", "obstacles", "reach"):
        assert word in help_text
    proc = subprocess.run([sys.executable, script, "--count", "0", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2 and proc.stderr.strip() == "worlds.py: error: --count must be >= 1, got 0"
    proc = subprocess.run([sys.executable, script, "--seed", "5", "--count", "2", "--out", str(tmp_path / "w")],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0 and sorted(os.listdir(tmp_path / "w")) == ["world_s5_000.yaml", "world_s5_001.yaml"]
