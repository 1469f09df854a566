"""A synthetic lockstep run on the project's topics (docs/interfaces.md), for tests and
the recording benchmark: no physics, known content.

:class:`SyntheticSim` publishes, per tick k and robot, ``ir_0..ir_5`` (Range; the contract's ``ir/<i>`` is not a valid ROS 2 name: a token may not start with a digit), ``camera/image_raw``
(Image), ``pose`` (PoseStamped, a circle), ``energy`` (BatteryState: decay, +1 at each
feeding), ``injury`` (Vector3Stamped), the schema activations and ``drive_in_control``
that schema nodes would publish, then ``/clock``; ``/sim/trial`` at the start and
``/sim/events`` (trial_start, feeding, death, trial_end). It waits for every robot's
``cmd_vel`` stamped t_k (from :class:`Responder`) before tick k+1, so it runs as fast as
the loop allows. Every publish is counted in ``published[topic]``.

Run standalone (own process): ``python -m recording.synthetic --ticks 500``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Image, Range
from std_msgs.msg import String

TICK_NS = 64_000_000
READER_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=100)
LOCKSTEP_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL,
                          history=HistoryPolicy.KEEP_LAST, depth=100)


def writer_qos(depth: int) -> QoSProfile:
    """LOCKSTEP_QOS with a history of ``depth`` samples per writer."""
    return QoSProfile(reliability=LOCKSTEP_QOS.reliability, durability=LOCKSTEP_QOS.durability,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


SCHEMAS = ("ir_sensor", "obstacle_sense", "hunger", "wander", "approach_feeder")
DRIVES = ("hunger", "wander")


def _stamp(msg_stamp, k):
    t = k * TICK_NS
    msg_stamp.sec, msg_stamp.nanosec = divmod(t, 1_000_000_000)


class SyntheticSim(Node):
    """Lockstep publisher of the project's topics; see the module docstring."""

    def __init__(self, ticks=100, robots=("khepera1",), start_tick=10, feed_ticks=(),
                 death_ticks=None, camera_width=50, trial=1, seed=7, name="khepera_sim",
                 schemas=SCHEMAS, strengths=None, context=None, prefix="", pace=None, depth=100):
        super().__init__(name, context=context)
        # depth: each writer's history; a reader in another process that falls further
        # behind than this loses samples (KEEP_LAST), so cross-process tests pass more
        self._qos = writer_qos(depth)
        # pace: at most one tick per `pace` wall seconds (None: as fast as answered)
        self._pace_due = None
        self._pace = pace
        if pace:
            self.create_timer(pace, self._on_pace)
        self.prefix = prefix          # before the global topics: {prefix}/clock, ...
        self.ticks = int(ticks)
        self.robots = list(robots)
        self.start_tick = int(start_tick)
        self.feed_ticks = {k: r for k, r in _feed_pairs(feed_ticks, self.robots)}
        self.death_ticks = dict(death_ticks or {})
        self.camera_width = camera_width
        self.trial, self.seed = trial, seed
        self.schemas = list(schemas)
        self.strengths = strengths or {r: 1.0 - 0.4 * i for i, r in enumerate(self.robots)}
        self.published = {}
        self.done = False
        self.tick = None
        self.energy = {r: 1.0 for r in self.robots}
        self.alive = {r: True for r in self.robots}
        self._answered = set()
        self._pubs = {}
        self._make = {}
        for r in self.robots:
            for i in range(6):
                self._pub(f"/{r}/ir_{i}", Range)
            self._pub(f"/{r}/camera/image_raw", Image)
            self._pub(f"/{r}/pose", PoseStamped)
            self._pub(f"/{r}/energy", BatteryState)
            self._pub(f"/{r}/injury", Vector3Stamped)
            self._pub(f"/{r}/drive_in_control", String)
            for s in self.schemas:
                self._pub(f"/{r}/{s}/activation", String)
            self.create_subscription(TwistStamped, f"/{r}/cmd_vel",
                                     lambda m, _r=r: self._on_cmd(_r, m), self._qos)
        for topic, cls in (("/clock", Clock), ("/sim/events", String), ("/sim/trial", String)):
            self._pub(prefix + topic, cls)

    def _pub(self, topic, cls):
        self._pubs[topic] = self.create_publisher(cls, topic, self._qos)
        self.published[topic] = 0

    def publish(self, topic, msg):
        self._pubs[topic].publish(msg)
        self.published[topic] += 1

    @property
    def topics(self):
        """{topic: "pkg/msg/Type"} of every publisher."""
        return {t: p.msg_type.__module__.split(".")[0] + "/msg/" + p.msg_type.__name__
                for t, p in self._pubs.items()}

    def wait_for_all_acked(self, timeout=5.0):
        """Block until every reliable subscriber acknowledged every message (a subscriber in
        another process may still be catching up: DDS repairs a sample lost in transport
        only on the writer's next heartbeat, so do not destroy the publishers before)."""
        from rclpy.duration import Duration
        return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in self._pubs.values())

    def matched(self, min_subscribers=1):
        """True once every publisher has at least ``min_subscribers`` subscriptions."""
        return all(p.get_subscription_count() >= min_subscribers for p in self._pubs.values())

    # ------------------------------------------------------------------------ the run
    def start(self):
        """Publish the trial, then tick start_tick; the rest follows the cmd_vel answers."""
        self.publish(self.prefix + "/sim/trial", String(data=json.dumps({
            "trial": self.trial, "seed": self.seed, "start_tick": self.start_tick,
            "robots": self.robots})))
        self._event("trial_start", None, self.start_tick)
        self._publish_tick(self.start_tick)

    def _event(self, kind, robot, k, **extra):
        self.publish(self.prefix + "/sim/events", String(data=json.dumps(dict(
            {"type": kind, "robot": robot, "tick": k,
             "time": round((k - self.start_tick) * TICK_NS / 1e9, 6)}, **extra))))

    def _publish_tick(self, k):
        self.tick = k
        self._answered = set()
        i = k - self.start_tick
        for n, r in enumerate(self.robots):
            if not self.alive[r]:
                continue
            for j in range(6):
                m = Range()
                _stamp(m.header.stamp, k)
                m.header.frame_id = f"{r}/ir_{j}"
                m.radiation_type = Range.INFRARED
                m.field_of_view, m.min_range, m.max_range = 0.5, 0.0, 0.05
                m.range = float("inf") if (i + j) % 3 else 0.01 * (j + 1)
                self.publish(f"/{r}/ir_{j}", m)
            img = Image()
            _stamp(img.header.stamp, k)
            img.header.frame_id = f"{r}/camera"
            img.height, img.width, img.encoding, img.step = 1, self.camera_width, "rgb8", \
                3 * self.camera_width
            img.data = bytes((k + c) % 256 for c in range(3 * self.camera_width))
            self.publish(f"/{r}/camera/image_raw", img)
            pose = PoseStamped()
            _stamp(pose.header.stamp, k)
            pose.header.frame_id = "arena"
            a = 0.01 * i + n
            pose.pose.position.x, pose.pose.position.y = 0.5 * math.cos(a), 0.5 * math.sin(a)
            pose.pose.orientation.z, pose.pose.orientation.w = math.sin(a / 2), math.cos(a / 2)
            self.publish(f"/{r}/pose", pose)
            if self.feed_ticks.get(k) == r:
                self.energy[r] = min(2.0, self.energy[r] + 1.0)
                self._event("feeding", r, k)
            self.energy[r] = max(0.0, self.energy[r] - 0.001)
            if self.death_ticks.get(r) == k:
                self.alive[r] = False
                self._event("death", r, k, cause="injury")
            bat = BatteryState()
            _stamp(bat.header.stamp, k)
            bat.charge, bat.capacity = self.energy[r], 2.0
            bat.percentage = self.energy[r] / 2.0
            bat.present = self.alive[r]
            self.publish(f"/{r}/energy", bat)
            inj = Vector3Stamped()
            _stamp(inj.header.stamp, k)
            # x: injury so far, y: injury received in the last tick, z: own strength.
            inj.vector.x, inj.vector.y, inj.vector.z = 0.001 * i, 0.001, self.strengths[r]
            self.publish(f"/{r}/injury", inj)
            stamp = k * TICK_NS / 1e9
            for s_i, s in enumerate(self.schemas):
                level = 0.0 if (i + s_i) % 4 == 0 else round(0.25 * ((i + s_i) % 4), 3)
                self.publish(f"/{r}/{s}/activation", String(data=json.dumps(
                    {"tick": k, "stamp": stamp, "sender": s, "level": level})))
            drive = DRIVES[(i // 20) % len(DRIVES)]
            self.publish(f"/{r}/drive_in_control", String(data=json.dumps(
                {"tick": k, "stamp": stamp, "drive": drive,
                 "competence": "approach_feeder" if drive == "hunger" else "wander"})))
        clock = Clock()
        _stamp(clock.clock, k)
        self.publish(self.prefix + "/clock", clock)
        if not any(self.alive.values()):
            self._finish(k)

    def _finish(self, k):
        self._event("trial_end", None, k)
        self.done = True

    def _on_cmd(self, robot, msg):
        if self.done or self.tick is None:
            return
        k = round((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) / TICK_NS)
        if k != self.tick:
            return
        self._answered.add(robot)
        if self._answered >= {r for r in self.robots if self.alive[r]}:
            if k + 1 >= self.start_tick + self.ticks:
                self._finish(k)
            elif self._pace:
                self._pace_due = k + 1
            else:
                self._publish_tick(k + 1)

    def _on_pace(self):
        if self._pace_due is not None and not self.done:
            k, self._pace_due = self._pace_due, None
            self._publish_tick(k)


def _feed_pairs(feed_ticks, robots):
    for item in feed_ticks:
        if isinstance(item, (tuple, list)):
            yield int(item[0]), item[1]
        else:
            yield int(item), robots[0]


class Responder(Node):
    """Answers every /clock of tick k with each robot's cmd_vel stamped t_k."""

    def __init__(self, robots=("khepera1",), name="responder", context=None, prefix="", depth=100):
        super().__init__(name, context=context)
        self.published = {}
        self._pubs = {r: self.create_publisher(TwistStamped, f"/{r}/cmd_vel", writer_qos(depth))
                      for r in robots}
        for r in robots:
            self.published[f"/{r}/cmd_vel"] = 0
        # A volatile reader matches the simulator's volatile /clock and a transient-local one alike.
        self.create_subscription(Clock, prefix + "/clock", self._on_clock, READER_QOS)

    def _on_clock(self, clock):
        for r, pub in self._pubs.items():
            m = TwistStamped()
            m.header.stamp = clock.clock
            m.twist.linear.x, m.twist.angular.z = 0.05, 0.1
            pub.publish(m)
            self.published[f"/{r}/cmd_vel"] += 1

    def matched(self):
        return all(p.get_subscription_count() >= 1 for p in self._pubs.values())

    def wait_for_all_acked(self, timeout=5.0):
        from rclpy.duration import Duration
        return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in self._pubs.values())


def run_lockstep(executor, sim, responder, timeout=60.0, min_subscribers=1,
                 match_timeout=10.0):
    """Wait until every publisher is matched, then run the trial to its end.

    Returns (wall seconds of the ticking part, ticks run). Raises TimeoutError.
    """
    deadline = time.monotonic() + match_timeout
    while not (sim.matched(min_subscribers) and responder.matched()):
        if time.monotonic() > deadline:
            raise TimeoutError("publishers not matched")
        executor.spin_once(timeout_sec=0.02)
    t0 = time.perf_counter()
    sim.start()
    deadline = time.monotonic() + timeout
    while not sim.done:
        if time.monotonic() > deadline:
            raise TimeoutError(f"lockstep run stuck at tick {sim.tick}")
        executor.spin_once(timeout_sec=0.1)
    return time.perf_counter() - t0, sim.tick - sim.start_tick + 1


def main(argv=None):
    import rclpy
    from rclpy.experimental import EventsExecutor
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=100)
    parser.add_argument("--robots", nargs="+", default=["khepera1"])
    parser.add_argument("--feed", type=int, nargs="*", default=[])
    parser.add_argument("--min-subscribers", type=int, default=1,
                        help="wait for this many subscriptions on every topic first")
    parser.add_argument("--counts", help="write the published counts as JSON here")
    parser.add_argument("--linger", type=float, default=0.5,
                        help="seconds to keep spinning after the run")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    ex = EventsExecutor()
    sim = SyntheticSim(ticks=args.ticks, robots=args.robots, feed_ticks=args.feed)
    resp = Responder(robots=args.robots)
    ex.add_node(sim)
    ex.add_node(resp)
    try:
        wall, ticks = run_lockstep(ex, sim, resp, min_subscribers=args.min_subscribers)
        sim.wait_for_all_acked()
        resp.wait_for_all_acked()
        end = time.monotonic() + args.linger
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        counts = dict(sim.published, **resp.published)
        if args.counts:
            with open(args.counts, "w") as f:
                json.dump({"counts": counts, "wall": wall, "ticks": ticks}, f)
        print(json.dumps({"ticks": ticks, "wall": wall}), flush=True)
    finally:
        ex.shutdown()
        sim.destroy_node()
        resp.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
