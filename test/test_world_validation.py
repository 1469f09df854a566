"""World geometry the loader refuses (khepera_sim.config): one line naming the file and the field.

Each case is a small edit of config/world.yaml that today's file format accepts but that
breaks the world: objects outside the arena or inside each other, starts a seed can draw
outside free space, landmark panels off the walls.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from khepera_sim.config import DEFAULT_WORLD, ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]


def _world_with(tmp_path, edit):
    data = yaml.safe_load(DEFAULT_WORLD.read_text())
    edit(data)
    path = tmp_path / "world.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _robot(i, **fields):
    return lambda d: d["robots"][i].update(fields)


def _rect(d):
    d["arena"]["size"] = [2.0, 1.2]
    for lm in d["landmarks"]:
        lm["corner"] = [1.0 if lm["corner"][0] > 0 else -1.0, 0.6 if lm["corner"][1] > 0 else -0.6]


BAD = {
    "obstacle outside": (lambda d: d["obstacles"][0].update(centre=[0.72, 0.15]),
                         "obstacles[0].centre", "must lie inside the arena"),
    "obstacles overlap": (lambda d: d["obstacles"][1].update(centre=[0.3, 0.2]),
                          "obstacles[1]", "overlaps obstacle 'obstacle_east'"),
    "feeder in obstacle": (lambda d: d["feeder"].update(position=[0.25, 0.23]),
                           "feeder.position", "overlaps obstacle 'obstacle_east'"),
    "feeder outside rectangle": (lambda d: (_rect(d), d["feeder"].update(position=[0.0, 0.59])),
                                 "feeder.position", "must lie inside the arena"),
    "start in obstacle": (_robot(0, pose=[0.25, 0.15, 0.0]), "robots[0].pose", "inside obstacle 'obstacle_east'"),
    "start in wall": (_robot(0, pose=[0.74, 0.0, 0.0], jitter_xy=0.0), "robots[0].pose", "must lie inside"),
    "start in feeder": (_robot(0, pose=[-0.58, 0.6, 0.0], jitter_xy=0.0), "robots[0].pose", "inside the feeder"),
    "jitter past wall": (_robot(0, pose=[0.6, -0.45, 0.0], jitter_xy=0.2), "robots[0].jitter_xy", "past a wall"),
    "jitter into obstacle": (_robot(0, pose=[0.25, -0.1, 0.0], jitter_xy=0.15), "robots[0].jitter_xy",
                             "into obstacle 'obstacle_east'"),
    "jitter into feeder": (_robot(1, pose=[-0.45, 0.45, 0.0]), "robots[1].jitter_xy", "into the feeder"),
    "starts overlap": (_robot(1, pose=[0.35, -0.3, 0.0]), "robots[1].jitter_xy", "overlapping robot 'khepera1'"),
    "corner panel off corner": (lambda d: d["landmarks"][0].update(corner=[0.75, 0.7]),
                                "landmarks[0].corner", "must be an arena corner"),
    "wall panel off wall": (lambda d: d["landmarks"].append(
        {"name": "north_mid", "wall": "north", "at": 0.7, "extent": 0.2, "colour": [20, 200, 200]}),
        "landmarks[4].at", "must lie on the north wall"),
    "panels overlap": (lambda d: d["landmarks"].append(
        {"name": "north_mid", "wall": "north", "at": 0.4, "extent": 0.2, "colour": [20, 200, 200]}),
        "landmarks[4]", "overlaps landmark 'north_east' on the north wall"),
    "corner panel longer than a wall": (lambda d: (_rect(d), d["landmarks"][0].update(extent=1.3)),
                                        "landmarks[0].extent", "must be <= the shorter wall"),
    "landmark names repeat": (lambda d: d["landmarks"][1].update(name="north_east"),
                              "landmarks[1].name", "duplicate name"),
    "neither corner nor wall": (lambda d: d["landmarks"][0].pop("corner"), "landmarks[0]", "needs `corner"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_geometry_is_refused_naming_file_and_field(tmp_path, case):
    edit, field, message = BAD[case]
    path = _world_with(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_config(world_path=path)
    text = str(info.value)
    assert text.startswith(f"{path}: {field}: "), text
    assert message in text and "\n" not in text


def test_a_start_that_fits_only_without_jitter_is_refused_once_jitter_reaches_the_wall(tmp_path):
    # The case of the issue: the pose is inside, but some seeds draw a start past the wall.
    load_config(world_path=_world_with(tmp_path, _robot(0, pose=[0.6, -0.45, 0.0], jitter_xy=0.1)))
    with pytest.raises(ConfigError, match=r"robots\[0\]\.jitter_xy: .*past a wall"):
        load_config(world_path=_world_with(tmp_path, _robot(0, pose=[0.6, -0.45, 0.0], jitter_xy=0.13)))


def test_shipped_world_and_rectangles_with_wall_panels_load(tmp_path):
    load_config()
    def edit(d):
        _rect(d)
        d["feeder"]["position"] = [-0.8, 0.4]
        d["landmarks"].append({"name": "south_mid", "wall": "south", "at": 0.0, "extent": 0.4,
                               "colour": [20, 200, 200]})
    cfg = load_config(world_path=_world_with(tmp_path, edit))
    assert cfg.world["arena"]["size"] == [2.0, 1.2] and cfg.world["landmarks"][4]["wall"] == "south"


def test_sim_script_prints_one_line_for_bad_geometry(tmp_path):
    path = _world_with(tmp_path, BAD["jitter past wall"][0])
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "sim.py"), "--world", str(path)],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sim.py: error: {path}: robots[0].jitter_xy: ")
