"""Config validation: user mistakes give one ConfigError naming file and field; CLI exits 2."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from khepera_sim.config import DEFAULT_ROBOT, DEFAULT_WORLD, ConfigError, load_config

ROOT = Path(__file__).resolve().parents[1]


def _world_with(tmp_path, edit):
    data = yaml.safe_load(DEFAULT_WORLD.read_text())
    edit(data)
    path = tmp_path / "world.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_config_is_valid():
    cfg = load_config()
    assert cfg.robot["camera"]["pixels"] == 120 and cfg.robot["camera"]["fov_deg"] == 120.0
    assert cfg.robot["tick_period"] == 0.064
    assert len(cfg.world["landmarks"]) == 4 and len(cfg.world["obstacles"]) == 2


@pytest.mark.parametrize("edit, field, message", [
    (lambda d: d["feeder"].update(radius=-0.1), "feeder.radius", "must be > 0, got -0.1"),
    (lambda d: d["feeder"].pop("radius"), "feeder.radius", "missing field"),
    (lambda d: d["feeder"].update(radius_mm=3), "feeder.radius_mm", "unknown field"),
    (lambda d: d["arena"].update(size="big"), "arena.size", "must be a number, got 'big'"),
    (lambda d: d["obstacles"][1].update(size=[0.1, -0.2]), "obstacles[1].size[1]", "must be > 0"),
    (lambda d: d["landmarks"][0].update(colour=[1, 2, 300]), "landmarks[0].colour[2]", "0..255"),
    (lambda d: d["robots"][0].update(pose=[0.3, 0.1]), "robots[0].pose", "list of 3"),
    (lambda d: d.update(robots=[]), "robots", "entries"),
    (lambda d: d["arena"]["shading"].update(north=True), "arena.shading.north", "must be a number"),
])
def test_world_errors_name_file_and_field(tmp_path, edit, field, message):
    path = _world_with(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_config(world_path=path)
    text = str(info.value)
    assert text.startswith(f"{path}: {field}: ") and message in text
    assert "\n" not in text


def test_exact_message_for_negative_radius(tmp_path, monkeypatch):
    cfg_dir = tmp_path / "config"
    cfg_dir.mkdir()
    data = yaml.safe_load(DEFAULT_WORLD.read_text())
    data["feeder"]["radius"] = -0.1
    (cfg_dir / "world.yaml").write_text(yaml.safe_dump(data))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^config/world\.yaml: feeder\.radius: must be > 0, got -0\.1$"):
        load_config(world_path="config/world.yaml")


def test_malformed_yaml_and_robot_file_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("arena: {size: 1.5\nfeeder: [")
    with pytest.raises(ConfigError, match=r"bad\.yaml: malformed YAML at line \d+"):
        load_config(world_path=bad)
    with pytest.raises(ConfigError, match=r"\(top level\): must be a mapping"):
        bad.write_text("- 1\n- 2\n")
        load_config(world_path=bad)
    robot = yaml.safe_load(DEFAULT_ROBOT.read_text())
    robot["camera"]["pixels"] = 60.5
    path = tmp_path / "khepera.yaml"
    path.write_text(yaml.safe_dump(robot))
    with pytest.raises(ConfigError, match=r"khepera\.yaml: camera\.pixels: must be an integer"):
        load_config(robot_path=path)
    with pytest.raises(ConfigError, match=r"energy\.decay_per_tick: must be >= 0"):
        load_config(robot_overrides={"energy": {"decay_per_tick": -1}})


def test_cli_bad_config_exits_2_with_one_line(tmp_path):
    path = _world_with(tmp_path, lambda d: d["feeder"].update(radius=-0.1))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "sim.py"), "--world", str(path)],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0] == f"sim.py: error: {path}: feeder.radius: must be > 0, got -0.1"
