"""A trivial wandering controller for checking the world (scripts/sim.py), not a schema.

Per robot: once all six IR ranges of tick k are in, answer cmd_vel for tick k: forward,
or turn in place away from the nearer side when a front range is short.
"""
from __future__ import annotations

from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import Range

from .qos import LOCKSTEP_QOS


class WanderNode(Node):
    """Answers every tick of the given robots; parameters from khepera.yaml `wander`."""

    def __init__(self, robots, cfg: dict, n_ir: int = 6, node_name: str = "wander", **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        self.speed, self.turn_rate, self.obstacle = cfg["speed"], cfg["turn_rate"], cfg["obstacle_range"]
        self.n_ir = n_ir
        self._ranges = {}   # (robot, stamp_ns) -> {i: range}
        self._pubs = {}
        for name in robots:
            self._pubs[name] = self.create_publisher(TwistStamped, f"/{name}/cmd_vel", LOCKSTEP_QOS)
            for i in range(n_ir):
                self.create_subscription(Range, f"/{name}/ir_{i}",
                                         lambda msg, n=name, i=i: self._on_ir(n, i, msg), LOCKSTEP_QOS)

    def _on_ir(self, name, i, msg):
        key = (name, msg.header.stamp.sec, msg.header.stamp.nanosec)
        got = self._ranges.setdefault(key, {})
        got[i] = msg.range
        if len(got) < self.n_ir:
            return
        del self._ranges[key]
        for old in [k for k in self._ranges if k[0] == name]:  # a skipped tick never completes
            del self._ranges[old]
        r = [got[j] for j in range(self.n_ir)]
        left, right = min(r[: self.n_ir // 2]), min(r[self.n_ir // 2:])
        cmd = TwistStamped()
        cmd.header.stamp = msg.header.stamp
        if min(r[1:-1]) < self.obstacle:
            # Turn away from the nearer side (inf compares larger than any finite range).
            cmd.twist.angular.z = -self.turn_rate if left < right else self.turn_rate
        else:
            cmd.twist.linear.x = self.speed
        self._pubs[name].publish(cmd)
