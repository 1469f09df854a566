"""A watcher node: which drive is in control of each robot, for the live status line."""
from __future__ import annotations

from collections import Counter

from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from schema_nodes import codec
from schema_nodes.qos import LOCKSTEP_QOS


class ControlMonitor(Node):
    """Subscribes to every robot's `drive_in_control` topic and keeps the latest winner
    plus how many ticks each drive was in control (the run's subsumption picture)."""

    def __init__(self, robots, context=None, node_name: str = "control_monitor"):
        super().__init__(node_name, context=context,
                         parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.latest: dict[str, str | None] = {r: None for r in robots}
        self.ticks: dict[str, Counter] = {r: Counter() for r in robots}
        self.history: dict[str, list] = {r: [] for r in robots}  # (tick, drive) in arrival order
        self._subs = [
            self.create_subscription(String, f"/{r}/drive_in_control",
                                     lambda msg, r=r: self.on_control(r, msg.data), LOCKSTEP_QOS)
            for r in robots
        ]

    def on_control(self, robot: str, text: str) -> None:
        try:
            control = codec.decode_drive_in_control(text)
        except codec.CodecError as err:
            self.get_logger().warning(f"ignored drive_in_control on {robot}: {err}", throttle_duration_sec=5.0)
            return
        self.latest[robot] = control.drive
        self.ticks[robot][control.drive or "none"] += 1
        self.history[robot].append((control.tick, control.drive))

    def caught_up(self, command_ticks: dict) -> bool:
        """True once every robot's report of the last tick its actuator commanded
        ({robot: tick}, the simulator's ``command_ticks``) has arrived: the messages of a
        trial's last ticks may still be on their way when the trial ends, later the busier
        the machine, and the counts must not depend on that."""
        return all(max((t for t, _ in self.history[r]), default=-1) >= tick
                   for r, tick in command_ticks.items() if r in self.history)

    def reset(self) -> None:
        for robot in self.ticks:
            self.latest[robot] = None
            self.ticks[robot].clear()
            self.history[robot].clear()
