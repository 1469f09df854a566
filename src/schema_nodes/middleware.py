"""How a run's processes set up the ROS middleware (Fast DDS, through rmw_fastrtps_cpp).

Every process of a run loads the Fast DDS participant profile ``fastdds_profile.xml`` of
this package (through ``FASTRTPS_DEFAULT_PROFILES_FILE``), which changes two defaults:

- **UDPv4 only**, on the loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), not Fast
  DDS's shared-memory transport, which it otherwise adds for processes on one host. Its
  ports keep inter-process mutexes in ``/dev/shm``. A process that dies holding one - a
  child killed by its SIGKILL after the grace period or by a teardown limit, a crashed
  node, a pipe closed under a run - or a port lock given up under heavy start-up load
  (eProsima/Fast-DDS#6117) leaves a port whose next writer waits for that mutex forever
  inside the middleware, holding Python's GIL: the run hangs and ignores SIGTERM, and so
  does every later run on the machine until ``/dev/shm`` is cleaned (seen here after one
  such kill). UDP over the loopback keeps nothing between processes; it costs the
  multi-process hostings about a tenth of their speed (docs/benchmarks.md), while single
  hosting hands its messages over in-process.
- **Discovery reaches every participant of the domain.** With the LOCALHOST range,
  rmw_fastrtps discovers by unicast announcements to 127.0.0.1 only, at the ports of the
  first ``maxInitialPeersRange`` participant ids; participants beyond that range never
  discover one another. Per-node conflict hosting has 73 participants (72 schema
  processes and the run's own): with the default range 31 of its 72 schema nodes acked
  a trial and the rest waited for ever. The profile announces to all 120 ids a domain's
  port range holds.

A user who configures Fast DDS (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
``FASTDDS_DEFAULT_PROFILES_FILE``, or ``FASTDDS_BUILTIN_TRANSPORTS``) keeps that choice:
nothing is changed then. Other middlewares ignore the variable.
"""
import os
from importlib import resources
from typing import MutableMapping

PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"       # what Fast DDS 2.x (Jazzy) reads
USER_CHOICES = (PROFILE_VARIABLE, "FASTDDS_DEFAULT_PROFILES_FILE", "FASTDDS_BUILTIN_TRANSPORTS")


def profile_path() -> str:
    """The packaged Fast DDS profile (a file of the installed package)."""
    return os.fspath(resources.files("schema_nodes").joinpath("fastdds_profile.xml"))


def transport_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Point Fast DDS at the run's profile in ``env`` unless the user configured Fast DDS
    there; returns ``env``."""
    if not any(env.get(name) for name in USER_CHOICES):
        env[PROFILE_VARIABLE] = profile_path()
    return env


def configure_process() -> None:
    """The same for this process: call before its first rclpy context is initialised. Fast
    DDS reads its XML profile once per process, at the first participant: a process that
    made a context before this call keeps Fast DDS's defaults for all of them."""
    transport_env(os.environ)
