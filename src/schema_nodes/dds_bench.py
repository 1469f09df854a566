"""Benchmark: what one DDS delivery between processes costs in CPU, with this project's
middleware set-up (rclpy's EventsExecutor, Fast DDS through ``middleware.py``, the stream
profile of the schema topics, a std_msgs/String the size of an activation report).

Why: in a multi-process hosting most of a tick's CPU goes into the DDS deliveries of its
tick protocol. ``bench.py stack --hosting ...`` counts the deliveries of a trial and shows
what they cost at this rate, measured round a ring of as many processes as the hosting has.

A message goes round a ring of ``processes`` processes (each one writes what it hears to the
next) ``laps`` times, ``burst`` messages at a time (what a receiver gets when a schema
reports several streams at once). ``cpu_us_per_delivery`` = the CPU time (user + system,
every process of the ring, all their threads) per message delivered: one write and one
callback. With more processes a delivery costs more here (docs/benchmarks.md, "DDS
deliveries"), which is why the ring has the hosting's size.

    python -m schema_nodes.dds_bench --member K --processes N    a member of the ring
"""
import argparse
import os
import sys
import time

import rclpy
from std_msgs.msg import String

from . import middleware
from .hosting import Supervisor, default_executor, process_cpu
from .qos import STREAM_QOS

# An activation report as the codec writes it (the size matters little below a kilobyte).
PAYLOAD = '{"tick":1234,"sender":"approach_general_feeder_position_drive","level":1.0}'
START_LIMIT = 120.0     # [wall s] for the ring to connect (a hang guard only)
SETTLE = 2.0            # [wall s] after connecting: the members' discovery traffic calms down
STALL_LIMIT = 60.0      # [wall s] without a message coming round: a hang guard only


def _refuse_impossible(processes: int = 2, laps: int = 1, burst: int = 1) -> None:
    if processes < 2 or laps < 1 or burst < 1:
        raise ValueError("a ring needs >= 2 processes, >= 1 lap and >= 1 message per lap")


def _topic(member: int) -> str:
    return f"/dds_bench/ring_{member}"


def _member(k: int, processes: int):
    """rclpy context, node and executor of ring member ``k``, writing to member k + 1."""
    middleware.configure_process()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(f"dds_bench_{k}", context=context)
    executor = default_executor(context)
    executor.add_node(node)
    pub = node.create_publisher(String, _topic((k + 1) % processes), STREAM_QOS)
    return context, node, executor, pub


def member(k: int, processes: int) -> int:
    """A member other than the first: passes on every message, until its parent is gone."""
    parent = os.getppid()
    context, node, executor, pub = _member(k, processes)
    node.create_subscription(String, _topic(k), pub.publish, STREAM_QOS)
    while context.ok() and os.getppid() == parent:
        executor.spin_once(timeout_sec=0.5)
    return 0


def _spin_for(executor, seconds: float, done) -> bool:
    """Spin until ``done()`` or ``seconds`` have passed; returns ``done()``."""
    end = time.monotonic() + seconds
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return bool(done())


class Ring:
    """This process as the first member of a ring of ``processes`` (the others started as
    children, stopped by :meth:`close`): :meth:`lap` times messages going round it."""

    def __init__(self, processes: int):
        _refuse_impossible(processes)
        self.processes = processes
        self.context, self.node, self.executor, self.pub = _member(0, processes)
        # The run's own supervisor: process groups, SIGTERM when this process dies, stop_all.
        self.members = Supervisor()
        self.heard, self.total, self.burst, self.timing = 0, 0, 1, False
        self.msg = String(data=PAYLOAD)
        try:
            for k in range(1, processes):
                self.members.start(f"member {k}", [sys.executable, "-m", "schema_nodes.dds_bench",
                                                   "--member", str(k), "--processes", str(processes)])
            self.node.create_subscription(String, _topic(0), self._back, STREAM_QOS)
            self._connect()
        except BaseException:
            self.close()
            raise

    def _back(self, _) -> None:
        self.heard += 1
        if self.timing and self.heard % self.burst == 0 and self.heard < self.total:
            for _ in range(self.burst):
                self.pub.publish(self.msg)

    def _check(self) -> None:
        if self.members.check():
            raise RuntimeError(f"dds_bench: {'; '.join(self.members.failures)}")

    def _connect(self) -> None:
        # Connected once a probe has gone round (a probe sent before a member's writer matched
        # the next reader is lost: volatile; another goes then).
        deadline = time.monotonic() + START_LIMIT
        while not self.heard:
            self._check()
            if time.monotonic() > deadline:
                raise RuntimeError(f"dds_bench: the ring of {self.processes} processes did not connect")
            self.pub.publish(self.msg)
            _spin_for(self.executor, 1.0, lambda: self.heard)
        _spin_for(self.executor, SETTLE, lambda: False)

    def lap(self, laps: int, burst: int = 1) -> dict:
        """``laps`` laps of ``burst`` messages at a time; CPU and wall time per delivery."""
        _refuse_impossible(laps=laps, burst=burst)
        self.heard, self.total, self.burst, self.timing = 0, laps * burst, burst, True
        pids = [os.getpid()] + self.members.pids()
        cpu0, wall0 = process_cpu(pids), time.perf_counter()
        for _ in range(burst):
            self.pub.publish(self.msg)
        while self.heard < self.total:
            before = self.heard
            if not _spin_for(self.executor, STALL_LIMIT, lambda: self.heard > before):
                raise RuntimeError(f"dds_bench: no message came round in {STALL_LIMIT:g} s")
            self._check()
        wall = time.perf_counter() - wall0
        cpu = process_cpu(pids) - cpu0
        self.timing = False
        deliveries = self.processes * self.total
        return {"processes": self.processes, "laps": laps, "burst": burst, "deliveries": deliveries,
                "cpu_us_per_delivery": round(1e6 * cpu / deliveries, 1),
                "wall_us_per_delivery": round(1e6 * wall / deliveries, 1)}

    def close(self) -> None:
        self.members.stop_all()
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def measure(processes: int = 2, laps: int = 3000, burst: int = 1) -> dict:
    """``laps`` laps of ``burst`` messages round a new ring of ``processes``."""
    _refuse_impossible(processes, laps, burst)         # before any process starts
    ring = Ring(processes)
    try:
        return ring.lap(laps, burst)
    finally:
        ring.close()


def cheapest(processes: int, deliveries: int = 6000, repeats: int = 2) -> dict:
    """The cheapest per delivery of ``repeats`` rounds one message at a time and as many in
    bursts of 2 (about ``deliveries`` messages each), round one ring of ``processes``: what a
    delivery costs with that many processes here, in the least disturbed round."""
    laps = max(1, deliveries // processes)
    ring = Ring(processes)
    try:
        rounds = [ring.lap(laps, 1) for _ in range(repeats)]
        rounds += [ring.lap(max(1, laps // 2), 2) for _ in range(repeats)]
    finally:
        ring.close()
    return min(rounds, key=lambda r: r["cpu_us_per_delivery"])


def run(repeats: int = 2) -> dict:
    """Rings of 2, 8 and 26 processes (per-layer hosting of the top foraging strategy has 9
    with the run's own, per-node 26; ``bench.py stack --hosting`` measures a ring of the
    hosting's own size): the cheapest round of each."""
    return {"repeats": repeats, "loadavg": [round(x, 2) for x in os.getloadavg()],
            "rings": [cheapest(n, repeats=repeats) for n in (2, 8, 26)]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--member", type=int, help="be member K (>= 1) of a ring")
    parser.add_argument("--processes", type=int, default=2, help="the ring's size")
    args = parser.parse_args()
    if args.member is not None:
        sys.exit(member(args.member, args.processes))
    import json
    print(json.dumps(run()))
