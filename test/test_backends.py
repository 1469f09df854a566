"""Where evaluation jobs run: the Ray backend gives the local backend's trials (the same
trajectory hashes), its local cluster listens on the loopback address only, each job runs
on the ROS domain it was given, and a stopped job's worker process goes too.

The Ray tests run where the optional extra is installed (`pip install .[ray]`; the
Makefile's venv, and so CI, installs it)."""
import importlib.util
import ipaddress
import json
import os
import socket
import subprocess
import sys
import time

import pytest

from experiment_harness import backends
from processes import alive

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray (the optional extra) not installed")


def test_an_address_needs_the_ray_backend():
    with pytest.raises(backends.BackendError, match="--backend ray"):
        backends.make("local", "127.0.0.1:6379")
    assert backends.make("local") is None


def _evaluate(out, *extra):
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), "foraging",
                           "--strategies", "random_wandering,approach_general_feeder_position",
                           "--trials", "2", "--duration", "8", "--seed", "3", "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=400, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    return {(t["strategy"], t["seed"]): t["summary"]["trajectory_sha256"] for t in trials}


@pytest.fixture(scope="module")
def cluster():
    """One local cluster for the module (its start is the slow part): a RayBackend as
    evaluate.py makes it without --address, with the loopback-only settings it makes itself."""
    with pytest.MonkeyPatch.context() as patch:
        for key in backends.LOOPBACK_ONLY:
            patch.delenv(key, raising=False)          # restored after the module
        backend = backends.RayBackend(num_cpus=2)
        try:
            backend.warm_up(2)                          # two empty jobs, both exit 0
            yield backend
        finally:
            backend.close()


@needs_ray
@pytest.mark.timeout(900)  # two evaluations and a cluster's start on a busy 2-core machine
def test_the_ray_backend_runs_the_local_backends_trials(tmp_path, cluster):
    local = _evaluate(tmp_path / "local")
    # Another driver joining the running cluster, as on a cluster of machines (--address).
    on_ray = _evaluate(tmp_path / "ray", "--backend", "ray", "--address", cluster.cluster_address)
    assert sorted(local) == [(s, k) for s in ("approach_general_feeder_position", "random_wandering") for k in (3, 4)]
    assert on_ray == local                                       # bit-identical trajectories, trial by trial
    assert len(set(local.values())) == 4


# ------------------------------------------------------------------ the local cluster itself

def _descendants(root: int) -> set[int]:
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    parents[int(entry)] = int(handle.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= frontier
    return found


def _address(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # /proc prints host-order words
    return socket.inet_ntop(socket.AF_INET if len(raw) == 4 else socket.AF_INET6, raw)


def _bound_sockets(pids) -> list[tuple[str, str, int]]:
    """(protocol, local address, pid) of every listening TCP and every UDP socket of `pids`."""
    inodes = {}
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes[int(target[8:-1])] = pid
        except OSError:
            continue
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{proto}") as handle:
            for line in handle.readlines()[1:]:
                fields = line.split()
                inode, state = int(fields[9]), fields[3]
                if inode in inodes and (proto.startswith("udp") or state == "0A"):  # 0A: LISTEN
                    found.append((proto, _address(fields[1].split(":")[0]), inodes[inode]))
    return found


def _is_loopback(text: str) -> bool:
    address = ipaddress.ip_address(text)
    mapped = getattr(address, "ipv4_mapped", None)
    return address.is_loopback or (mapped is not None and mapped.is_loopback)


JOB = ("import json, os, sys, time; print(json.dumps({'domain': os.environ['ROS_DOMAIN_ID'], "
       "'range': os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], 'pid': os.getpid()}), flush=True); "
       "print('to stderr', file=sys.stderr, flush=True); time.sleep(float(sys.argv[1])); sys.exit(int(sys.argv[2]))")


@needs_ray
@pytest.mark.timeout(600)
def test_the_local_cluster_listens_on_loopback_only_and_jobs_keep_their_domains(cluster):
    backend = cluster
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    jobs = [backend.launch([sys.executable, "-c", JOB, "4", str(code)], dict(env, ROS_DOMAIN_ID=str(domain)))
            for domain, code in ((121, 0), (122, 3))]
    starts = [json.loads(job.stdout.readline()) for job in jobs]
    sockets = _bound_sockets(_descendants(os.getpid()))       # while both jobs run
    assert [job.wait(timeout=120) for job in jobs] == [0, 3]
    assert [s["domain"] for s in starts] == ["121", "122"]
    assert {s["range"] for s in starts} == {"LOCALHOST"}
    assert jobs[1].stderr.read() == "to stderr\n"
    assert any(proto.startswith("tcp") for proto, _, _ in sockets)      # the cluster's servers were seen
    assert [s for s in sockets if not _is_loopback(s[1])] == []

    sleeper = backend.launch([sys.executable, "-c", JOB, "300", "0"], dict(env, ROS_DOMAIN_ID="123"))
    pid = json.loads(sleeper.stdout.readline())["pid"]
    backend.stop([sleeper])
    assert sleeper.poll() is not None
    # The cancelled task stops its worker process (it would sleep 300 s) as it unwinds.
    deadline = time.monotonic() + 120
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not alive(pid)
