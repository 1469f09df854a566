"""bringup.py --record, analyze.py and replay.py end to end, on a short real run."""
import json
import os
import subprocess
import sys

import pytest

# One pytest-xdist worker runs this module (--dist loadgroup): its module fixture is made once.
# Hang guards, not speed limits: at load 50 on 2 cores (four evaluations beside the suite)
# one replay took over 120 s.
pytestmark = [pytest.mark.xdist_group('recorded_run'), pytest.mark.timeout(900)]

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(REPO, "scripts")
DURATION = 12.0


def run(script, *args, timeout=480):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, os.path.join(SCRIPTS, script), *args], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=REPO)
    return proc


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    base = tmp_path_factory.mktemp("rec")
    bag, summary = str(base / "bag"), str(base / "summary.json")
    proc = run("bringup.py", "foraging", "--rate", "max", "--duration", str(DURATION), "--seed", "4",
               "--record", bag, "--summary", summary, "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(summary) as handle:
        return bag, json.load(handle), base


def test_the_bag_is_a_rosbag2_directory_that_independent_readers_open(recorded):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag, summary, _ = recorded
    ticks = round(DURATION / 0.064) + 1
    with AnyReader([__import__("pathlib").Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        counts = {}
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        assert topics["/khepera1/pose"] == "geometry_msgs/msg/PoseStamped"
        assert topics["/khepera1/ir_0"] == "sensor_msgs/msg/Range"
        assert topics["/khepera1/camera/image_raw"] == "sensor_msgs/msg/Image"
        assert topics["/khepera1/obstacle_sense/activation"] == "std_msgs/msg/String"
        assert topics["/khepera1/avoid_obstacles_drive/suppression"] == "std_msgs/msg/String"
        # Lockstep: one message per tick on every per-tick topic, none lost.
        for topic in ("/clock", "/khepera1/pose", "/khepera1/ir_3", "/khepera1/camera/image_raw",
                      "/khepera1/position_sense/activation", "/khepera1/wheels/activation",
                      "/khepera1/drive_in_control", "/khepera1/cmd_vel"):
            assert counts[topic] in (ticks - 1, ticks), (topic, counts[topic])
        drives = [n[:-len("/activation")] for n in topics if n.endswith("_drive/activation")]
        for drive in drives:             # one report per tick on each drive's suppression topic
            assert counts[f"{drive}/suppression"] == counts["/khepera1/drive_in_control"], drive
        for conn, _, raw in reader.messages(connections=[c for c in reader.connections if c.topic == "/khepera1/pose"]):
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.header.frame_id == "arena"
            break
    # The mcap library reads the same file without rosbags.
    from mcap.reader import make_reader
    path = [os.path.join(bag, f) for f in os.listdir(bag) if f.endswith(".mcap")][0]
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        channels = {c.topic for c in reader.get_summary().channels.values()}
        assert "/khepera1/position_sense/activation" in channels and "/clock" in channels
        schema = next(s for s in reader.get_summary().schemas.values() if s.name == "geometry_msgs/msg/PoseStamped")
        assert schema.encoding == "ros2msg" and b"Pose pose" in schema.data


def test_analyze_recomputes_the_live_metric_from_the_bag(recorded):
    bag, summary, base = recorded
    out = str(base / "analysis")
    proc = run("analyze.py", bag, "--out", out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(os.path.join(out, "metrics.json")) as handle:
        metrics = json.load(handle)
    trial = metrics["trials"][0] if isinstance(metrics.get("trials"), list) else metrics
    text = json.dumps(trial)
    assert f'"khepera1": {summary["feedings"]}' in text
    for name in os.listdir(out):
        assert os.path.getsize(os.path.join(out, name)) > 0


def test_replay_reports_identical_then_the_first_divergent_tick(recorded):
    bag, summary, _ = recorded
    same = run("replay.py", bag)
    assert same.returncode == 0, same.stdout + same.stderr[-2000:]
    assert "identical" in same.stdout and summary["trajectory_sha256"] in same.stdout
    changed = run("replay.py", bag, "--set", "params:move.speed=0.11", "--set",
                  "params:structured_exploration.speed=0.1")
    assert changed.returncode == 1, changed.stdout + changed.stderr[-2000:]
    assert "diverged at tick" in changed.stdout
    bad = run("replay.py", bag, "--set", "params:move.sped=0.1")
    assert bad.returncode == 2 and "no field 'sped'" in bad.stderr


def test_a_replay_whose_bag_runs_out_of_room_says_so_in_one_line(recorded, tmp_path):
    import resource
    import signal

    def limit():   # files may not grow past 200 kB: EFBIG, as a full disk gives ENOSPC
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
    bag, _, _ = recorded
    keep = tmp_path / "replayed"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, os.path.join(SCRIPTS, "replay.py"), bag, "--keep", str(keep)],
                          capture_output=True, text=True, timeout=480, env=env, cwd=REPO, preexec_fn=limit)
    assert proc.returncode == 3, proc.stdout + proc.stderr[-2000:]
    assert [line for line in proc.stderr.splitlines() if line.strip()] == [
        f"replay: {keep}: File too large; the replay's bag could not be written"], proc.stderr
    assert "identical" not in proc.stdout and "diverged" not in proc.stdout
