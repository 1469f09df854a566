"""How a run's processes set up the ROS middleware (Fast DDS, through rmw_fastrtps_cpp).

Every process of a run talks over Fast DDS's UDPv4 transport only (on the loopback, with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), not over its shared-memory transport, which
Fast DDS otherwise adds for processes on one host. Why: the shared-memory ports keep
inter-process mutexes in ``/dev/shm``. A process that dies holding one - a child killed by
its SIGKILL after the grace period or by a teardown limit, a crashed node, a pipe closed
under a run - or a port lock given up under heavy start-up load (eProsima/Fast-DDS#6117)
leaves a port whose next writer waits for that mutex forever inside the middleware,
holding Python's GIL: the run hangs and ignores SIGTERM, and so does every later run on
the machine until ``/dev/shm`` is cleaned (seen here: per-node conflict hosting, 72
processes, after one such kill). UDP over the loopback keeps nothing between processes.
It costs the multi-process hostings about a tenth of their speed (docs/benchmarks.md);
single hosting hands its messages over in-process and does not use a transport.

A user who configures Fast DDS's transports (``FASTDDS_BUILTIN_TRANSPORTS``) or gives it an
XML profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, ``FASTDDS_DEFAULT_PROFILES_FILE``) keeps that
choice: nothing is changed then. Other middlewares ignore the variable.
"""
import os
from typing import MutableMapping

TRANSPORTS = "FASTDDS_BUILTIN_TRANSPORTS"
USER_CHOICES = (TRANSPORTS, "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
CHOICE = "UDPv4"


def transport_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Set UDPv4 as Fast DDS's only transport in ``env`` unless the user chose transports or
    a profile there; returns ``env``."""
    if not any(env.get(name) for name in USER_CHOICES):
        env[TRANSPORTS] = CHOICE
    return env


def configure_process() -> None:
    """The same for this process: call before its first rclpy context is initialised (Fast
    DDS reads the variable when a context's participant is created)."""
    transport_env(os.environ)
