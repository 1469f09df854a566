"""The run's middleware transport (schema_nodes.middleware): Fast DDS over UDPv4 only, in
every process of a run, unless the user configured Fast DDS's transports or a profile."""
import os
from pathlib import Path

import pytest

from schema_nodes import middleware

pytestmark = pytest.mark.timeout(120)


def test_udp_only_unless_the_user_chose_transports_or_a_profile():
    assert middleware.transport_env({})["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert middleware.transport_env({"FASTDDS_BUILTIN_TRANSPORTS": ""})["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert middleware.transport_env({"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}) == {"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}
    for profile in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        assert middleware.transport_env({profile: "/etc/my.xml"}) == {profile: "/etc/my.xml"}


def _environ(pid: int) -> dict:
    raw = Path(f"/proc/{pid}/environ").read_bytes()
    return dict(item.split("=", 1) for item in raw.decode(errors="replace").split("\0") if "=" in item)


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads /proc/<pid>/environ (Linux)")
def test_a_multi_process_host_and_its_children_talk_over_udp_only(monkeypatch):
    """Host (per-layer) sets the transport for its own context before creating it and hands
    it to every child: no process of the run opens Fast DDS's shared-memory ports, whose
    mutexes a killed process can leave locked for every later run on the machine."""
    pytest.importorskip("rclpy")
    from schema_nodes.examples import toy_graph
    from schema_nodes.hosting import Host
    monkeypatch.delenv("FASTDDS_BUILTIN_TRANSPORTS", raising=False)
    for name in middleware.USER_CHOICES:
        monkeypatch.delenv(name, raising=False)
    with Host(toy_graph(), mode="per-layer") as host:
        assert os.environ["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
        pids = host.pids()
        assert pids
        for pid in pids:
            assert _environ(pid).get("FASTDDS_BUILTIN_TRANSPORTS") == "UDPv4", pid
