"""The run's middleware set-up (schema_nodes.middleware): every process of a run loads the
packaged Fast DDS profile (UDPv4 only, discovery announced to every participant id of the
domain), unless the user configured Fast DDS."""
import os
import time
from pathlib import Path

import pytest

from schema_nodes import middleware

pytestmark = pytest.mark.timeout(120)


def test_the_profile_unless_the_user_configured_fast_dds():
    mine = middleware.profile_path()
    assert middleware.transport_env({})["FASTRTPS_DEFAULT_PROFILES_FILE"] == mine
    assert middleware.transport_env({"FASTRTPS_DEFAULT_PROFILES_FILE": ""})["FASTRTPS_DEFAULT_PROFILES_FILE"] == mine
    for name, value in (("FASTRTPS_DEFAULT_PROFILES_FILE", "/etc/my.xml"), ("FASTDDS_DEFAULT_PROFILES_FILE", "/etc/my.xml"),
                        ("FASTDDS_BUILTIN_TRANSPORTS", "SHM")):
        assert middleware.transport_env({name: value}) == {name: value}


def test_the_profile_is_udp_only_and_announces_to_every_participant_id_of_a_domain():
    """A domain's ports hold participant ids 0-119 (7400 + 250 domain + 10 + 2 id < the next
    domain's); with LOCALHOST discovery only announced ids can be found."""
    import xml.etree.ElementTree as ET
    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(middleware.profile_path()).getroot()
    (transport,) = root.findall(".//d:transport_descriptor", ns)
    assert transport.findtext("d:type", namespaces=ns) == "UDPv4"
    assert int(transport.findtext("d:maxInitialPeersRange", namespaces=ns)) == (250 - 10) // 2
    (participant,) = root.findall(".//d:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext("d:rtps/d:useBuiltinTransports", namespaces=ns) == "false"
    assert participant.findtext("d:rtps/d:userTransports/d:transport_id", namespaces=ns) == \
        transport.findtext("d:transport_id", namespaces=ns)


def _environ(pid: int) -> dict:
    raw = Path(f"/proc/{pid}/environ").read_bytes()
    return dict(item.split("=", 1) for item in raw.decode(errors="replace").split("\0") if "=" in item)


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads /proc/<pid>/environ (Linux)")
def test_a_multi_process_host_and_its_children_talk_over_udp_only(monkeypatch):
    """Host (per-layer) sets the profile for its own context before creating it and hands it
    to every child: no process of the run opens Fast DDS's shared-memory ports (whose
    mutexes a killed process can leave locked for every later run on the machine), and
    the run's children discover each other however many there are."""
    pytest.importorskip("rclpy")
    from schema_nodes.examples import toy_graph
    from schema_nodes.hosting import Host
    for name in middleware.USER_CHOICES:
        monkeypatch.delenv(name, raising=False)
    with Host(toy_graph(), mode="per-layer") as host:
        assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == middleware.profile_path()
        pids = host.pids()
        assert pids
        for pid in pids:
            _wait_for_exec(pid)
            assert _environ(pid).get("FASTRTPS_DEFAULT_PROFILES_FILE") == middleware.profile_path(), pid


def _wait_for_exec(pid: int, limit: float = 60.0) -> None:
    """Until child ``pid`` runs the host program: between fork and exec (a loaded machine can
    hold it there for a while) /proc shows the environment this process started with."""
    deadline = time.monotonic() + limit
    while b"schema_nodes.host" not in Path(f"/proc/{pid}/cmdline").read_bytes():
        assert time.monotonic() < deadline, f"child {pid} did not start the host within {limit:g} s"
        time.sleep(0.05)



# Run in a process of its own: Fast DDS reads its XML profile once per process, when the
# first participant is created, so a worker whose earlier tests made contexts would not.
DISCOVER = """
import sys, time
import rclpy
from std_msgs.msg import String
count = int(sys.argv[1])
contexts, nodes = [], []
for i in range(count):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    contexts.append(ctx)
    nodes.append(rclpy.create_node(f"participant_{i}", context=ctx, start_parameter_services=False,
                                   enable_rosout=False))
# The last two participants have the highest ids: they find each other only if announced to.
pub = nodes[-2].create_publisher(String, "/middleware_probe", 10)
sub = nodes[-1].create_subscription(String, "/middleware_probe", lambda m: None, 10)
end = time.monotonic() + float(sys.argv[2])          # a hang guard: success ends it
while time.monotonic() < end and not (pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1):
    time.sleep(0.1)
found = pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1
for node in nodes:
    node.destroy_node()
for ctx in contexts:
    rclpy.shutdown(context=ctx)
sys.exit(0 if found else 3)
"""


@pytest.mark.timeout(240)
def test_participants_beyond_fast_dds_default_peer_range_discover_each_other():
    """40 participants on one domain (per-node conflict hosting has 73), in a process started
    with a run's environment: the two with the highest ids find each other (without the
    profile they do not: Fast DDS announces to the first few ids only)."""
    import subprocess
    import sys
    pytest.importorskip("rclpy")
    from schema_nodes.hosting import ros_env
    env = ros_env()
    for name in middleware.USER_CHOICES:
        env.pop(name, None)
    middleware.transport_env(env)
    proc = subprocess.run([sys.executable, "-c", DISCOVER, "40", "120"], env=env, capture_output=True,
                          text=True, timeout=200)
    assert proc.returncode == 0, proc.stderr[-3000:]
