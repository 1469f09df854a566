"""How a run's processes set up the ROS middleware (Fast DDS, through rmw_fastrtps_cpp).

Every process of a run loads the Fast DDS participant profile ``fastdds_profile.xml`` of
this package (through ``FASTRTPS_DEFAULT_PROFILES_FILE``), which changes two defaults:

- **UDPv4 on the loopback** (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) instead of Fast
  DDS's built-in transports. This does not keep runs off shared memory: under the LOCALHOST
  range rmw_fastrtps_cpp (Jazzy) adds a shared-memory transport of its own to every
  participant, after the profile is read, so each process still opens ports and segments in
  ``/dev/shm``. A process that ends without closing them - a child SIGKILLed after its grace
  period or by fault injection, a crashed node - leaves their files behind, and a port's
  next writer may wait on a mutex the dead process held (eProsima/Fast-DDS#6117); after
  about 1700 such files a fresh run here failed to open its ports ("RTPS_TRANSPORT_SHM
  Error: Failed init_port"). ``clean_shared_memory`` removes the files of dead processes
  with Fast DDS's own ``fastdds shm clean``: those whose lock files remain (a killed
  process's). Port files left without their lock files it does not see; a participant
  that opens such a port later takes it over (seen here). The test suite runs it before
  and after its tests; nothing runs it while other runs may be starting: a participant's
  lock file exists for a moment before it is locked, and a clean in that moment would take
  a live participant's files.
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
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import MutableMapping, Optional, Sequence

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


def shm_clean_command() -> Optional[Sequence[str]]:
    """The command line of Fast DDS's ``fastdds shm clean`` (removes the shared-memory ports
    and segments whose owner died: their lock files are no longer held), or None without
    the tool. The PyPI wheels install it under this interpreter's prefix
    (``tools/fastdds/fastdds.py``), an apt install of Jazzy as ``fastdds`` on the PATH."""
    script = Path(sys.prefix) / "tools" / "fastdds" / "fastdds.py"
    if script.is_file():
        return [sys.executable, os.fspath(script), "shm", "clean"]
    tool = shutil.which("fastdds")
    return [tool, "shm", "clean"] if tool else None


def clean_shared_memory(timeout: float = 60.0) -> Optional[str]:
    """Remove the Fast DDS shared-memory files left by processes that died (files of live
    processes stay: the tool only removes those whose locks nobody holds). Returns the
    tool's report, or None if there is no tool or it failed; never raises - cleaning up
    after others must not end a run."""
    argv = shm_clean_command()
    if argv is None:
        return None
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                              stdin=subprocess.DEVNULL, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None
