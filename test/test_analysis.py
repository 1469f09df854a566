"""Analysis from the bag alone (issue 6): a bag with a known run -> known metrics, plots, CSVs."""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from khepera_sim.config import DEFAULT_WORLD

# One pytest-xdist worker runs this module (--dist loadgroup): its module fixture is made once.
pytestmark = pytest.mark.xdist_group('analysis_bag')

ROOT = Path(__file__).resolve().parents[1]
TICK = 64_000_000


def _write_bag(path, storage="mcap"):
    """Two trials, two robots, written with rosbags (no ROS needed).

    Trial 1 (start tick 100, 2000 ticks = 128 s): khepera1 feeds at +100, +900, +1800
    (all within 120 s = 1875 ticks) and +1900 (outside); khepera2 (weak, strength 0.6)
    feeds once at +50 and dies at +500 (32.0 s).
    Trial 2 (start tick 2200, 300 ticks, ends with trial_end): khepera1 feeds at +10;
    nobody dies: the weak robot's survival is censored at 299 ticks = 19.136 s.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from recording.recorder import type_info, yaml_safe_json

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    String = T["std_msgs/msg/String"]
    world = DEFAULT_WORLD.read_text()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin[storage.upper()])
    writer.set_custom_data("run_config", yaml_safe_json(
        {"seed": 5, "config_files": {"config/world.yaml": world}}))
    writer.open()
    conns = {}

    def conn(topic, msgtype):
        if topic not in conns:
            msgdef, rihs, _ = type_info(msgtype)
            conns[topic] = writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs)
        return conns[topic]

    def put(topic, msgtype, k, msg):
        writer.write(conn(topic, msgtype), k * TICK, store.serialize_cdr(msg, msgtype))

    def header(k, frame=""):
        return Header(stamp=Time(sec=k * TICK // 10**9, nanosec=k * TICK % 10**9),
                      frame_id=frame)

    def js(topic, k, obj):
        put(topic, "std_msgs/msg/String", k, String(data=json.dumps(obj)))

    P = T["geometry_msgs/msg/PoseStamped"]
    Pose, Point, Quat = (T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"],
                         T["geometry_msgs/msg/Quaternion"])
    B = T["sensor_msgs/msg/BatteryState"]
    V3S, V3 = T["geometry_msgs/msg/Vector3Stamped"], T["geometry_msgs/msg/Vector3"]
    battery_defaults = dict(voltage=0.0, temperature=0.0, current=0.0, design_capacity=2.0,
                            power_supply_status=0, power_supply_health=0,
                            power_supply_technology=0, cell_voltage=np.zeros(0, np.float32),
                            cell_temperature=np.zeros(0, np.float32),
                            location="", serial_number="")
    js("/run/config", 0, {"seed": 5, "config_files": {"config/world.yaml": world}})
    trials = [(1, 100, 2000, {100: "khepera1", 900: "khepera1", 1800: "khepera1",
                              1900: "khepera1", 50: "khepera2"}, {"khepera2": 500}, False),
              (2, 2200, 300, {10: "khepera1"}, {}, True)]
    for trial, start, n, feeds, deaths, end_event in trials:
        js("/sim/trial", start - 1, {"trial": trial, "seed": 40 + trial, "start_tick": start,
                                     "robots": ["khepera1", "khepera2"]})
        js("/sim/events", start, {"type": "trial_start", "robot": None, "tick": start,
                                  "time": 0.0})
        dead = set()
        for i in range(n):
            k = start + i
            for r_i, robot in enumerate(("khepera1", "khepera2")):
                if robot in dead:
                    continue
                a = 0.002 * i
                put(f"/{robot}/pose", "geometry_msgs/msg/PoseStamped", k, P(
                    header=header(k, "arena"),
                    pose=Pose(position=Point(x=0.4 * math.cos(a) * (r_i + 1) / 2,
                                             y=0.4 * math.sin(a), z=0.0),
                              orientation=Quat(x=0.0, y=0.0, z=math.sin(a / 2),
                                               w=math.cos(a / 2)))))
                if feeds.get(i) == robot:
                    js("/sim/events", k, {"type": "feeding", "robot": robot, "tick": k,
                                          "time": i * 0.064})
                if deaths.get(robot) == i:
                    dead.add(robot)
                    js("/sim/events", k, {"type": "death", "robot": robot, "tick": k,
                                          "time": i * 0.064, "cause": "injury"})
                put(f"/{robot}/energy", "sensor_msgs/msg/BatteryState", k, B(
                    header=header(k), charge=1.0 - 0.0004 * i, capacity=2.0,
                    percentage=0.5, present=robot not in dead, **battery_defaults))
                put(f"/{robot}/injury", "geometry_msgs/msg/Vector3Stamped", k, V3S(
                    # x: injury so far, y: received in the last tick, z: own strength.
                    header=header(k), vector=V3(x=0.0, y=0.0, z=1.0 - 0.4 * r_i)))
                js(f"/{robot}/drive_in_control", k, {
                    "tick": k, "stamp": k * 0.064,
                    "drive": "hunger" if (i // 50) % 2 else "wander", "competence": "c"})
                for s_i, schema in enumerate(("hunger", "wander", "obstacle_sense")):
                    js(f"/{robot}/{schema}/activation", k, {
                        "tick": k, "stamp": k * 0.064, "sender": schema,
                        "level": ((i + s_i) % 5) / 4})
            put("/clock", "rosgraph_msgs/msg/Clock", k,
                T["rosgraph_msgs/msg/Clock"](clock=header(k).stamp))
        if end_event:
            js("/sim/events", start + n - 1, {"type": "trial_end", "robot": None,
                                              "tick": start + n - 1, "time": (n - 1) * 0.064})
    writer.close()


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("analysis") / "bag"
    _write_bag(path)
    return path


def test_trial_metrics_from_bag(bag):
    from recording.analysis import trial_metrics
    from recording.bagreader import load_run
    run = load_run(bag)
    assert run.robots == ["khepera1", "khepera2"]
    assert run.run_config["seed"] == 5
    t1, t2 = trial_metrics(run)
    assert (t1["trial"], t1["seed"], t1["start_tick"], t1["end_tick"]) == (1, 41, 100, 2199)
    assert t1["feedings_first_120s"] == {"khepera1": 3, "khepera2": 1}
    assert t1["feedings_total"] == {"khepera1": 4, "khepera2": 1}
    assert t1["window_complete"]
    assert t1["weak_robot"] == "khepera2"
    assert t1["survival_time_s"] == pytest.approx(32.0) and not t1["censored"]
    assert (t2["start_tick"], t2["end_tick"]) == (2200, 2499)
    assert t2["feedings_first_120s"] == {"khepera1": 1, "khepera2": 0}
    # censored at the time of the trial's last tick (time = seconds since trial start)
    assert t2["survival_time_s"] == pytest.approx(299 * 0.064) and t2["censored"]
    assert t1["duration_s"] == pytest.approx(2099 * 0.064)
    assert not t2["window_complete"]


@pytest.mark.timeout(120)
def test_analyze_script_writes_plots_csvs_metrics(bag, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "analyze.py"), str(bag),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "feedings in first 120 s {'khepera1': 3, 'khepera2': 1}" in r.stdout
    for name in ("trajectory.png", "energy.png", "drive_timeline.png",
                 "activation_raster.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    metrics = json.loads((out / "metrics.json").read_text())
    assert [t["feedings_first_120s"]["khepera1"] for t in metrics["trials"]] == [3, 1]
    assert metrics["trials"][0]["survival_time_s"] == pytest.approx(32.0)
    with open(out / "pose.csv") as f:
        rows = list(csv.DictReader(f))
    # khepera1: 2000 + 300 poses; khepera2: 501 (until its death) + 300
    assert sum(r["robot"] == "khepera1" for r in rows) == 2300
    assert sum(r["robot"] == "khepera2" for r in rows) == 801
    assert float(rows[0]["time_s"]) == pytest.approx(100 * 0.064)
    with open(out / "events.csv") as f:
        events = list(csv.DictReader(f))
    assert sum(e["type"] == "feeding" for e in events) == 6
    with open(out / "energy.csv") as f:
        assert len(list(csv.DictReader(f))) == 2300 + 801


def test_sqlite3_bag_and_unclosed_mcap(tmp_path):
    """The reader handles sqlite3 bags, and MCAP bags that were never closed."""
    from recording.analysis import trial_metrics
    from recording.bagreader import load_run
    _write_bag(tmp_path / "sq", storage="sqlite3")
    assert trial_metrics(load_run(tmp_path / "sq"))[0]["feedings_first_120s"]["khepera1"] == 3
    # an MCAP whose footer/summary is missing (writer killed): cut the summary off
    _write_bag(tmp_path / "cut")
    f = tmp_path / "cut" / "cut.mcap"
    from mcap.reader import make_reader
    with open(f, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    last = max(chunks, key=lambda c: c.chunk_start_offset)
    data = f.read_bytes()[:last.chunk_start_offset + last.chunk_length]
    f.write_bytes(data + b"\x06\x00\x10")      # and a truncated record at the end
    run = load_run(tmp_path / "cut")
    assert trial_metrics(run)[0]["feedings_first_120s"]["khepera1"] == 3


def test_analyze_script_rejects_non_bag(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "analyze.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a rosbag2 directory" in r.stderr
