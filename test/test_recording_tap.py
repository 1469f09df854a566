"""Recording from the in-process schema bus (Recorder local_taps) gives the bag recording
over DDS gives; the storage writers (mcap library, sqlite3) write bags rosbags reads back,
and a flushed MCAP file is readable without its summary."""
import re
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from recording import recorder as rec_mod  # noqa: E402
from recording.recorder import Recorder, string_cdr, type_info  # noqa: E402
from recording.storage import STORAGE_CLASSES  # noqa: E402

STRATEGY = "approach_general_feeder_position"


@pytest.mark.parametrize("text", ["", "a", "ab", "abc", "abcd", '{"tick":3,"level":0.5}', "é€" * 7])
def test_string_cdr_is_what_rclpy_serializes(text):
    assert string_cdr(text) == serialize_message(String(data=text))


def _write_storage(bag, storage, close=True):
    """3000 messages on three topics straight into a storage file, flushed now and then;
    closed with its metadata.yaml (as the Recorder writes it) unless ``close`` is False."""
    import yaml
    bag.mkdir()
    cls = STORAGE_CLASSES[storage]
    st = cls(bag / f"{bag.name}{cls.suffix}")
    qos = rec_mod.qos_dicts(rec_mod.PROJECT_QOS)
    topics = []
    for i, msgtype in enumerate(["std_msgs/msg/String", "geometry_msgs/msg/TwistStamped", "std_msgs/msg/String"]):
        msgdef, rihs01, _ = type_info(msgtype)
        topics.append((st.add_connection(f"/t{i}", msgtype, msgdef, rihs01, qos), f"/t{i}", msgtype, rihs01))
    sent = []
    for k in range(3000):
        cid, topic, _, _ = topics[k % 3]
        item = (cid, 1000 + k, string_cdr("x" * (k % 50)))
        if k % 2:
            st.write(*item)
        else:
            st.write_many([item])
        sent.append((topic, 1000 + k, item[2]))
        if k % 777 == 0:
            st.flush()
    st.flush()
    if close:
        meta = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": storage, "relative_file_paths": [st.path.name],
            "duration": {"nanoseconds": 2999}, "starting_time": {"nanoseconds_since_epoch": 1000},
            "message_count": 3000, "compression_format": "", "compression_mode": "",
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": m, "serialization_format": "cdr",
                                    "offered_qos_profiles": qos, "type_description_hash": h},
                 "message_count": 1000} for _, t, m, h in topics],
            "files": [], "custom_data": None, "ros_distro": "jazzy"}}
        text = yaml.safe_dump(meta, sort_keys=False)
        st.close(text)
        (bag / "metadata.yaml").write_text(text)
    return sent


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_storage_files_read_back_with_rosbags(tmp_path, storage):
    sent = _write_storage(tmp_path / "bag", storage)
    with AnyReader([tmp_path / "bag"]) as reader:
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        assert {c.topic: c.msgtype for c in reader.connections}["/t1"] == "geometry_msgs/msg/TwistStamped"
    assert got == sent


def test_flushed_mcap_is_readable_without_close(tmp_path):
    """What a killed recorder leaves: every flushed chunk, for a streaming reader and reindex."""
    from recording.repair import read_mcap_stream
    sent = _write_storage(tmp_path / "bag", "mcap", close=False)
    schemas, channels, messages, complete = read_mcap_stream(tmp_path / "bag" / "bag.mcap")
    assert not complete and len(messages) == len(sent)
    topic = {cid: ch.topic for cid, ch in channels.items()}
    assert [(topic[cid], t, data) for cid, t, data in messages] == sent


def _record(tmp_path, name, local_taps, topics, seed=2, duration=4.0):
    """A seeded foraging trial, single-process hosting, recorded by an embedded Recorder.
    Returns (bag path, recorder, {topic: messages the schema nodes sent}, trajectory hash)."""
    from schema_nodes.node import local_buses
    from experiment_harness import recording_setup
    from experiment_harness import runconfig
    from experiment_harness.session import Session
    cfg = runconfig.load("foraging")
    bag = tmp_path / name
    box = {}

    def make(context):
        box["rec"] = Recorder(bag, topics=topics or list(recording_setup.RUN_TOPICS), context=context,
                              run_info={"test": name}, local_taps=local_taps,
                              node_name=f"rec_{name}")
        return box["rec"]
    sent = {}

    def count(topic, text):
        sent[topic] = sent.get(topic, 0) + 1
    with Session("foraging", STRATEGY, cfg, duration=duration, seed=seed, extra_nodes=[make]) as session:
        buses = local_buses(session.host.context)
        assert len(buses) == 1
        buses[0].taps.append(count)          # an independent count of what the nodes sent
        summary = session.run_trial()
        box["rec"].close()
    return bag, box["rec"], sent, summary["trajectory_sha256"]


def _messages(bag):
    out = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
    return out


_AUTH = re.compile(rb'"auth": "[0-9a-f]+"')


def _unsigned(cdr: bytes):
    """A TwistStamped's content without the run token's signature."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message
    msg = deserialize_message(cdr, TwistStamped)
    t, a = msg.twist.linear, msg.twist.angular
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id.split("#")[0],
            t.x, t.y, t.z, a.x, a.y, a.z)


@pytest.mark.timeout(240)
def test_tapped_bag_has_the_counts_and_bytes_of_the_dds_bag(tmp_path):
    bag_tap, rec_tap, sent_tap, sha_tap = _record(tmp_path, "tap", True, None)
    # The DDS recorder subscribes every topic of the first bag (with its type) at once, so
    # that it receives the first ticks live too: a topic it discovered only after the
    # simulator started would arrive as TRANSIENT_LOCAL history, logged late.
    with AnyReader([Path(bag_tap)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections if c.topic != "/run/config"}
    bag_dds, rec_dds, sent_dds, sha_dds = _record(tmp_path, "dds", False, types)
    assert sha_tap == sha_dds                    # recording does not change the run
    assert sent_tap == sent_dds
    # the tap recorder took the schema topics from the bus, the other one everything over DDS
    tapped = set(rec_tap.tapped_topics)
    assert rec_dds.tapped_topics == []
    assert {"/khepera1/drive_in_control", "/khepera1/avoid_obstacles_drive/suppression", "/khepera1/wheels/activation",
            "/khepera1/camera_sensor/percept"} <= tapped
    # ... and the simulator's per-tick topics from its taps (the CDR it writes to DDS); /sim/*
    # and non-String outputs of schema nodes (cmd_vel: rclpy's padded CDR) stay on DDS
    assert {"/clock", "/khepera1/pose", "/khepera1/ir_0", "/khepera1/camera/image_raw",
            "/khepera1/energy", "/khepera1/injury"} <= tapped
    assert not [t for t in tapped if t.startswith("/sim/") or t.endswith("/cmd_vel")]
    a, b = _messages(bag_tap), _messages(bag_dds)
    a.pop("/run/config"), b.pop("/run/config")   # the run information names the recorder
    assert set(a) == set(b)
    for topic in a:
        if topic == "/sim/markers":
            # Two writers (the latched scenery, the per-tick updates): what a recorder gets
            # of the latched one depends on when it subscribed. The updates must agree.
            updates = [lambda bag: [m for _, m in bag[topic] if b"arena" not in m[:64]]]
            assert updates[0](a) == updates[0](b)
            continue
        if topic.endswith("/cmd_vel"):
            # The actuator signs each command with the run's fresh token (frame_id
            # "<frame>#<auth>", docs/interfaces.md "Run token"): two runs differ there only.
            assert [_unsigned(m) for _, m in a[topic]] == [_unsigned(m) for _, m in b[topic]], topic
            assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]], topic
            continue
        # same messages, same CDR bytes, same order (the run token's signatures aside: each
        # run makes its own, docs/interfaces.md "Run token")
        assert [_AUTH.sub(b"", m) for _, m in a[topic]] == [_AUTH.sub(b"", m) for _, m in b[topic]], topic
        # and the same log times (the sim time of the message's tick) - except for what the
        # simulator publishes before the trial begins (/sim/trial, the first markers): each
        # recorder gets that as TRANSIENT_LOCAL history whenever it subscribed
        if topic not in ("/sim/trial", "/sim/markers"):
            assert [t for t, _ in a[topic]] == [t for t, _ in b[topic]], topic
    # every message a schema node sent is in the bag once; the metadata counts agree
    for topic in set(sent_tap) & set(a):
        assert len(a[topic]) == sent_tap[topic] == rec_tap.counts[topic], topic
    for topic, msgs in a.items():
        assert rec_tap.counts[topic] == len(msgs)
    assert sum(len(m) for m in a.values()) > 2000
