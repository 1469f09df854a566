"""Recording (issue 6): no message lost, bags readable by rosbags and mcap, clean shutdown on
SIGINT/SIGTERM, SIGKILL leaves a bag whose flushed part is readable and repairable."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.experimental import EventsExecutor  # noqa: E402

from recording.recorder import Recorder, RecorderError, run_info, type_info  # noqa: E402
from recording.synthetic import (SCHEMAS, TICK_NS, Responder, SyntheticSim,  # noqa: E402
                                 run_lockstep)

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "scripts" / "record.py"
# Names of our own: other processes on this machine may share the ROS domain by chance.
P = f"/t{os.getpid()}"
ROBOTS = [f"kh{os.getpid()}a", f"kh{os.getpid()}b"]


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


_names = iter(range(10_000))


def _run(context, bag, ticks, storage="mcap", take="poll", feed=(), info=None, topics=None):
    """In-process lockstep run with a Recorder in the same EventsExecutor."""
    n = next(_names)
    ex = EventsExecutor(context=context)
    sim = SyntheticSim(ticks=ticks, robots=ROBOTS, feed_ticks=feed, name=f"sim{n}",
                       context=context, prefix=P)
    resp = Responder(robots=ROBOTS, name=f"resp{n}", context=context, prefix=P)
    rec = Recorder(bag, topics=topics, all=topics is None, storage=storage, take=take,
                   node_name=f"rec{n}",
                   run_info=info or run_info(seed=7, tree="foraging", strategy="wander",
                                             hosting="one_process"), context=context)
    for node in (sim, resp, rec):
        ex.add_node(node)
    try:
        if topics is not None:
            import fnmatch
            names = [t for t in [*sim.topics, *resp.published]
                     if any(fnmatch.fnmatchcase(t, p) for p in topics)]
            assert rec.wait_for_topics(names, ex, timeout=30)
        run_lockstep(ex, sim, resp, timeout=30, min_subscribers=0 if topics else 1)
        expected = dict(sim.published, **resp.published)
        end = time.monotonic() + 3
        while time.monotonic() < end and any(rec.counts.get(t, 0) < c
                                             for t, c in expected.items()
                                             if topics is None or t in rec.counts):
            ex.spin_once(timeout_sec=0.02)
        rec.close()
        return expected, dict(rec.counts), dict(rec.gaps), sim.topics
    finally:
        ex.shutdown()
        for node in (sim, resp, rec):
            node.destroy_node()


def _streamed_counts(mcap_file):
    """Messages per topic in an MCAP file read as a stream (a killed writer's file too)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    counts, channels = {}, {}
    if not Path(mcap_file).exists():
        return counts
    with open(mcap_file, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if type(record).__name__ == "Channel":
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels[record.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
        except Exception:  # noqa: BLE001 - the unfinished tail
            pass
    return counts


def _bag_counts(bag):
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(bag)]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


@pytest.mark.timeout(240)
@pytest.mark.parametrize("take", ["poll", "callback"])
def test_lockstep_full_speed_nothing_lost(context, tmp_path, take):
    bag = tmp_path / "bag"
    expected, counts, gaps, topics = _run(context, bag, ticks=300, take=take, feed=[30])
    assert {t: counts.get(t) for t in expected} == expected
    assert not gaps
    on_disk = _bag_counts(bag)
    assert {t: on_disk.get(t) for t in expected} == expected
    assert on_disk["/run/config"] == 1


@pytest.mark.timeout(240)
def test_bag_contents_rosbags_and_mcap(context, tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from ruamel.yaml import YAML

    bag = tmp_path / "bag"
    info = run_info(seed=11, tree="foraging", strategy="structured_exploration",
                    hosting="one_process", config_files=[ROOT / "src" / "khepera_sim" / "defaults" / "world.yaml"])
    expected, _, _, topics = _run(context, bag, ticks=50, feed=[15], info=info)
    topics = dict(topics, **{f"/{ROBOTS[0]}/cmd_vel": "geometry_msgs/msg/TwistStamped",
                             "/run/config": "std_msgs/msg/String"})

    # metadata.yaml: version 9, mcap, Jazzy hashes, custom_data with the run config
    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    by_topic = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    for topic, msgtype in topics.items():
        assert by_topic[topic]["topic_metadata"]["type"] == msgtype
        assert by_topic[topic]["topic_metadata"]["type_description_hash"] == \
            type_info(msgtype)[1]
    assert by_topic[f"/{ROBOTS[0]}/pose"]["topic_metadata"]["type_description_hash"] == \
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
    stored = json.loads(meta["custom_data"]["run_config"])
    assert stored["seed"] == 11 and stored["strategy"] == "structured_exploration"
    assert "feeder:" in stored["config_files"][str(ROOT / "src" / "khepera_sim" / "defaults" / "world.yaml")]
    assert meta["custom_data"]["seed"] == "11"

    # rosbags AnyReader: types, contents, log time = sim time of the tick
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgtype for c in reader.connections if c.topic in topics} == topics
        poses, events, config = [], [], None
        for conn, log_time, raw in reader.messages():
            if conn.topic == f"/{ROBOTS[0]}/pose":
                msg = reader.deserialize(raw, conn.msgtype)
                k = round((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) / TICK_NS)
                assert log_time == k * TICK_NS
                assert msg.header.frame_id == "arena"
                poses.append((k, msg.pose.position.x))
            elif conn.topic == P + "/sim/events":
                events.append(json.loads(reader.deserialize(raw, conn.msgtype).data))
            elif conn.topic == "/run/config":
                config = json.loads(reader.deserialize(raw, conn.msgtype).data)
            elif conn.topic == f"/{ROBOTS[1]}/camera/image_raw":
                img = reader.deserialize(raw, conn.msgtype)
                assert (img.height, img.width, img.encoding) == (1, 50, "rgb8")
    assert [k for k, _ in poses] == list(range(10, 60))
    assert poses[0][1] == pytest.approx(0.5)
    assert [e["type"] for e in events] == ["trial_start", "feeding", "trial_end"]
    assert events[1]["tick"] == 15 and config["seed"] == 11

    # mcap library (seeking reader, summary): same channels, schemas and counts
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: summary.schemas[c.schema_id].name
                    for c in summary.channels.values()}
        assert {t: channels[t] for t in topics} == topics
        assert all(summary.schemas[c.schema_id].encoding == "ros2msg"
                   for c in summary.channels.values())
        n = {}
        for _schema, channel, message in reader.iter_messages():
            n[channel.topic] = n.get(channel.topic, 0) + 1
        assert {t: n.get(t) for t in expected} == expected


@pytest.mark.timeout(240)
def test_sqlite3_storage(context, tmp_path):
    from rosbags.highlevel import AnyReader
    bag = tmp_path / "bag"
    expected, counts, _, _ = _run(context, bag, ticks=100, storage="sqlite3")
    assert (bag / "bag.db3").exists()
    on_disk = _bag_counts(bag)
    assert {t: on_disk.get(t) for t in expected} == expected
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == f"/{ROBOTS[1]}/energy"]
        charges = [reader.deserialize(raw, c.msgtype).charge
                   for c, _, raw in reader.messages(connections=conns)]
    assert len(charges) == 100 and charges[0] == pytest.approx(0.999)


@pytest.mark.timeout(240)
def test_topic_list_and_patterns(context, tmp_path):
    bag = tmp_path / "bag"
    wanted = [f"/{ROBOTS[0]}/pose", P + "/clock"]
    expected, counts, _, _ = _run(context, bag, ticks=60, take="callback",
                                  topics=["/kh*/energy", "/*/hunger/activation", *wanted])
    recorded = {t for t, c in _bag_counts(bag).items()}
    assert recorded == {*wanted, "/run/config", *(f"/{r}/energy" for r in ROBOTS),
                        *(f"/{r}/hunger/activation" for r in ROBOTS)}
    assert all(counts[t] == expected[t] for t in recorded - {"/run/config"})


def test_recorder_argument_errors(context, tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(RecorderError, match="exists already"):
        Recorder(tmp_path / "exists", all=True, context=context)
    with pytest.raises(RecorderError, match="mcap, sqlite3"):
        Recorder(tmp_path / "new", all=True, storage="bogus", context=context)
    assert not (tmp_path / "new").exists()


# ------------------------------------------------------------------ scripts/record.py
def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _start_recorder(bag, *extra):
    return subprocess.Popen([sys.executable, str(RECORD), "-o", str(bag), "--all",
                             "--set", "seed=3", *extra], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _stop(proc, sig=signal.SIGKILL):
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


# History of the writers the recorder process reads in these tests: more than they publish
# per topic before the recorder stops, so none is dropped however far it lags (the default
# of 100 loses samples across processes when the machine is busy: publisher sequence gaps).
CROSS_PROCESS_DEPTH = 5000


def _external_run(context, ticks, stop_after=None):
    """Lockstep run in this process; the recorder subprocess is the only other subscriber.
    With ``stop_after``, returns after that many ticks while the run goes on."""
    n = next(_names)
    ex = EventsExecutor(context=context)
    # paced (2 ms per tick), and writers deep enough (CROSS_PROCESS_DEPTH) that a recorder
    # process a loaded machine lets fall behind still finds every sample in their history;
    # the full-speed no-loss tests run the recorder in-process (the supported way)
    sim = SyntheticSim(ticks=ticks, robots=ROBOTS[:1], feed_ticks=[12], name=f"xsim{n}",
                       context=context, prefix=P, pace=0.002, depth=CROSS_PROCESS_DEPTH)
    resp = Responder(robots=ROBOTS[:1], name=f"xresp{n}", context=context, prefix=P,
                     depth=CROSS_PROCESS_DEPTH)
    ex.add_node(sim)
    ex.add_node(resp)
    try:
        deadline = time.monotonic() + 60   # a recorder process starting on a loaded machine
        while not (sim.matched(1) and resp.matched()):
            assert time.monotonic() < deadline, "recorder never subscribed"
            ex.spin_once(timeout_sec=0.05)
        # the recorder subscribed to cmd_vel too (sim.matched counts only sim publishers)
        while resp._pubs[ROBOTS[0]].get_subscription_count() < 2:
            assert time.monotonic() < deadline, "recorder never subscribed to cmd_vel"
            ex.spin_once(timeout_sec=0.05)
        sim.start()
        deadline = time.monotonic() + 120
        while not sim.done and (stop_after is None or sim.tick - sim.start_tick < stop_after):
            assert time.monotonic() < deadline
            ex.spin_once(timeout_sec=0.05)
        # the recorder in its process has acknowledged everything (DDS repairs a sample lost
        # in transport on the next heartbeat: the publishers must live until then)
        if stop_after is None:
            assert sim.wait_for_all_acked(30.0) and resp.wait_for_all_acked(30.0)
        return dict(sim.published, **resp.published)
    finally:
        ex.shutdown()
        sim.destroy_node()
        resp.destroy_node()


@pytest.mark.timeout(240)
@pytest.mark.parametrize("sig", [signal.SIGINT])     # SIGTERM: the mid-run test below
def test_record_script_clean_shutdown(context, tmp_path, sig):
    bag = tmp_path / "bag"
    proc = _start_recorder(bag)
    try:
        expected = _external_run(context, ticks=150)
        time.sleep(0.1)
        os.killpg(proc.pid, sig)
        out, _ = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    assert proc.returncode == 0, out
    assert "closed" in out
    on_disk = _bag_counts(bag)
    assert {t: on_disk.get(t) for t in expected} == expected, out
    assert on_disk["/run/config"] == 1


@pytest.mark.timeout(240)
def test_record_script_on_a_full_disk_stops_with_one_line_and_a_repairable_bag(context, tmp_path):
    import resource

    def limit():   # files may not grow past 300 kB: EFBIG, as a full disk gives ENOSPC
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, str(RECORD), "-o", str(bag), "--all", "--set", "seed=3"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=limit)
    try:
        _external_run(context, ticks=3000, stop_after=2000)   # far more than 300 kB of messages
        out, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
    assert proc.returncode == 1, out + err
    assert [line for line in err.splitlines() if line.strip()] == [
        f"record.py: {bag}: File too large; recording stopped. The bag holds what was flushed before: "
        f"`python scripts/record.py --reindex {bag}` makes it a complete bag once there is room"], err
    assert "closed" in out
    rep = subprocess.run([sys.executable, str(RECORD), "--reindex", str(bag)], env=_env(),
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    # what the recorder flushed before the failure (on a loaded machine maybe not even the
    # first chunk) now opens with the standard reader
    assert isinstance(_bag_counts(bag), dict)


@pytest.mark.timeout(240)
def test_record_script_sigterm_mid_run_leaves_readable_bag(context, tmp_path):
    bag = tmp_path / "bag"
    proc = _start_recorder(bag)
    try:
        n = next(_names)
        ex = EventsExecutor(context=context)
        sim = SyntheticSim(ticks=100_000, robots=ROBOTS[:1], name=f"msim{n}", context=context,
                           prefix=P, pace=0.002, depth=CROSS_PROCESS_DEPTH)
        resp = Responder(robots=ROBOTS[:1], name=f"mresp{n}", context=context, prefix=P,
                         depth=CROSS_PROCESS_DEPTH)
        ex.add_node(sim)
        ex.add_node(resp)
        deadline = time.monotonic() + 60   # a recorder process starting on a loaded machine
        while not (sim.matched(1) and resp.matched()):
            assert time.monotonic() < deadline
            ex.spin_once(timeout_sec=0.05)
        sim.start()
        while sim.tick - sim.start_tick < 200:
            ex.spin_once(timeout_sec=0.05)
        # The recorder has every sample of those ticks (its reader acknowledged them), however
        # far a loaded machine let its process fall behind; the run goes on after the signal.
        assert sim.wait_for_all_acked(60.0)
        os.killpg(proc.pid, signal.SIGTERM)       # while messages are streaming in
        while proc.poll() is None and time.monotonic() < deadline + 60:
            ex.spin_once(timeout_sec=0.01)
        out = proc.communicate(timeout=60)[0]
        ex.shutdown()
        sim.destroy_node()
        resp.destroy_node()
    finally:
        _stop(proc)
    assert proc.returncode == 0, out
    on_disk = _bag_counts(bag)
    assert on_disk[f"/{ROBOTS[0]}/pose"] >= 200
    # in order, without holes: the recorder loses nothing before it stops
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == P + "/clock"]
        ticks = [round(reader.deserialize(raw, c.msgtype).clock.sec * 1e9 / TICK_NS
                       + reader.deserialize(raw, c.msgtype).clock.nanosec / TICK_NS)
                 for c, _, raw in reader.messages(connections=conns)]
    assert ticks == list(range(10, 10 + len(ticks)))


@pytest.mark.timeout(240)
def test_record_script_sigkill_then_reindex(context, tmp_path):
    from rosbags.highlevel import AnyReader

    from recording.bagreader import load_run

    bag = tmp_path / "bag"
    proc = _start_recorder(bag, "--flush-period", "0.2")
    try:
        expected = _external_run(context, ticks=150)
        # Kill once everything is on disk (the flush period is 0.2 s of the recorder's
        # time; a loaded machine may give it less than that of ours), bounded for a hang.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            counts = _streamed_counts(bag / "bag.mcap")
            if {t: counts.get(t) for t in expected} == expected:
                break
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        _stop(proc)
    mcap_file = bag / "bag.mcap"
    # the killed bag: no footer, rosbags refuses it, a streaming reader reads it all
    with pytest.raises(Exception):
        with AnyReader([bag]):
            pass
    counts = _streamed_counts(mcap_file)
    assert {t: counts.get(t) for t in expected} == expected
    # the analysis reads it as it is (streaming fallback)
    run = load_run(bag)
    assert len(run.pose[ROBOTS[0]]["ticks"]) == 150
    assert run.run_config["seed"] == 3
    # repair, then rosbags reads the complete bag with the right counts and metadata
    rep = subprocess.run([sys.executable, str(RECORD), "--reindex", str(bag)], env=_env(),
                         capture_output=True, text=True, timeout=60)
    assert rep.returncode == 0, rep.stderr
    on_disk = _bag_counts(bag)
    assert {t: on_disk.get(t) for t in expected} == expected
    assert (bag / "bag.mcap.truncated").exists()
    from recording.bagreader import metadata
    assert json.loads(metadata(bag)["custom_data"]["run_config"])["seed"] == 3


@pytest.mark.timeout(120)
def test_record_script_errors_and_help(tmp_path):
    (tmp_path / "exists").mkdir()
    run = lambda *a: subprocess.run([sys.executable, str(RECORD), *a], env=_env(),  # noqa: E731
                                    capture_output=True, text=True, timeout=30)
    r = run("-o", str(tmp_path / "exists"), "--all")
    assert r.returncode == 2 and "exists already" in r.stderr
    r = run("-o", str(tmp_path / "x"), "--storage", "rosbag1", "--all")
    assert r.returncode == 2 and "mcap, sqlite3" in r.stderr
    r = run("-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "--all" in r.stderr
    r = run("--help")
    assert r.returncode == 0 and "SIGKILL" in r.stdout and "--reindex" in r.stdout
    assert not (tmp_path / "x").exists()


def test_stamped_detection():
    assert type_info("geometry_msgs/msg/PoseStamped")[2]
    assert type_info("rosgraph_msgs/msg/Clock")[2]
    assert type_info("sensor_msgs/msg/Range")[2]
    assert not type_info("std_msgs/msg/String")[2]
    assert not type_info("visualization_msgs/msg/MarkerArray")[2]
    assert SCHEMAS
