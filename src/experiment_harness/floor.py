"""A trial with no ROS at all: the simulator's World and each robot's schemas in one plain loop.

Each tick: the world senses, the readings become the sensor messages the simulator node
would hand its in-process readers (same types, same float32 rounding), every robot's
graph settles the tick (schema_nodes.plain.PlainGraph) and its cmd_vel drives the world.
No nodes, executor, DDS or JSON between schemas: the floor of what a trial costs
(``bench.py stack`` prints it beside single hosting), and a reference trajectory: the
protocol makes every hosting mode reach the same one (test/test_plain_loop.py).
"""
from __future__ import annotations

import math
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from sensor_msgs.msg import BatteryState, Image, Range

from khepera_sim.config import load_config
from khepera_sim.control import REFUSED_KINDS
from khepera_sim.world import World
from schema_nodes.plain import PlainGraph

from . import runconfig
from .session import trial_summary, weakest_robot
from strategy_trees.registry import load_tree


def _f32(value) -> float:
    return float(np.float32(value))


class SensorMessages:
    """One robot's sensor messages, refilled each tick from its World reading (what
    khepera_sim.node hands in-process readers; docs/interfaces.md lists the topics)."""

    def __init__(self, world: World, name: str):
        ir, cam = world.ir, world.camera
        self.name = name
        self._bat_max = float(world.metabolism.max)
        self.ranges = []
        for i in range(len(ir.angles)):
            m = Range()
            m.header.frame_id = f"{name}/ir_{i}"
            m.radiation_type = Range.INFRARED
            m.field_of_view = 0.0  # single ray
            m.min_range, m.max_range = _f32(ir.min_range), _f32(ir.max_range)
            self.ranges.append(m)
        self.image = Image()
        self.image.header.frame_id = f"{name}/camera"
        self.image.height, self.image.width, self.image.encoding = 1, cam.pixels, "rgb8"
        self.image.is_bigendian, self.image.step = 0, 3 * cam.pixels
        self.pose = PoseStamped()
        self.pose.header.frame_id = "arena"
        self.battery = BatteryState()
        self.battery.header.frame_id = name
        self.battery.capacity = self.battery.design_capacity = _f32(self._bat_max)
        self.battery.voltage = self.battery.current = self.battery.temperature = float("nan")
        self.battery.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN
        self.injury = Vector3Stamped()
        self.injury.header.frame_id = name
        self.by_topic = {f"/{name}/ir_{i}": m for i, m in enumerate(self.ranges)}
        self.by_topic.update({f"/{name}/camera/image_raw": self.image, f"/{name}/pose": self.pose,
                              f"/{name}/energy": self.battery, f"/{name}/injury": self.injury})

    def fill(self, reading, stamp: Time) -> dict:
        """This tick's messages {absolute topic: message} from ``reading`` (a World Reading)."""
        for m, value in zip(self.ranges, reading.ir_range.astype(np.float32).tolist()):
            m.header.stamp = stamp
            m.range = value
        self.image.header.stamp = stamp
        self.image.data = reading.image.tobytes()
        x, y, yaw = reading.pose
        p = self.pose
        p.header.stamp = stamp
        p.pose.position.x, p.pose.position.y = x, y
        p.pose.orientation.z, p.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        b = self.battery
        b.header.stamp = stamp
        b.charge, b.percentage = _f32(reading.energy), _f32(float(reading.energy) / self._bat_max)
        b.present = True
        b.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_CHARGING if reading.charging
                                 else BatteryState.POWER_SUPPLY_STATUS_DISCHARGING)
        v = self.injury
        v.header.stamp = stamp
        v.vector.x, v.vector.y, v.vector.z = reading.injury, reading.injury_received, reading.strength
        return self.by_topic


def _wheels(msg) -> tuple:
    """(linear, angular) of a cmd_vel TwistStamped; non-finite -> zero (as the simulator does)."""
    v, w = msg.twist.linear.x, msg.twist.angular.z
    return (v, w) if math.isfinite(v) and math.isfinite(w) else (0.0, 0.0)


class PlainTrial:
    """``tree``/``strategy`` with ``cfg`` (runconfig.load) for ``duration`` simulated s from ``seed``.

    ``record_poses``: keep (t, robot, x, y, yaw) of every live robot per tick in ``poses``,
    as a Session does for the evaluation's path figures."""

    def __init__(self, tree: str, strategy: str, cfg: dict, *, duration: float = 120.0, seed: int = 0,
                 record_poses: bool = False):
        spec = load_tree(tree)
        self.tree, self.strategy, self.cfg, self.spec = tree, strategy, cfg, spec
        self.poses: list = []
        self._record_poses = record_poses
        files = cfg["files"]
        config = load_config(runconfig.abs_path(files["world"]["path"]), runconfig.abs_path(files["robot"]["path"]),
                             cfg.get("robot_overrides") or None)
        self.world = World(config, robots=spec.robots, seed=int(seed), start_tick=0)
        self.duration = float(duration)
        self.graphs = {g.robot: PlainGraph(g) for g in runconfig.build_graphs(tree, strategy, cfg)}
        self._messages = {name: SensorMessages(self.world, name) for name in self.world.names}
        offered = {t for m in self._messages.values() for t in m.by_topic}
        for graph in self.graphs.values():
            unknown = graph.input_topics() - offered
            if unknown:
                raise ValueError(f"sensors of {graph.robot} read {sorted(unknown)}, which the simulator does not publish")
        names = list(self.world.names)
        self._end_when_dead = ({weakest_robot(cfg["world"], names)} if spec.metric == "survival_time" else set())
        self.ticks = 0

    def run(self) -> dict:
        """Run the trial to its end (duration, every robot dead, or the conflict's weak robot
        dead, as the simulator node ends it); returns a summary with trajectory_sha256."""
        world = self.world
        for graph in self.graphs.values():
            graph.reset(world.start_tick)
        wall0 = time.perf_counter()
        while True:
            ns = world.stamp_ns
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            commands = {}
            for name, reading in world.sense().items():
                out = self.graphs[name].step(world.tick, self._messages[name].fill(reading, stamp))
                cmd = out.get(f"/{name}/cmd_vel")
                commands[name] = (0.0, 0.0) if cmd is None else _wheels(cmd)
            if self._record_poses:           # the pose the tick was sensed at, as a Session keeps it
                for robot in world.robots:
                    if robot.alive:
                        x, y, yaw = robot.pose
                        self.poses.append((world.time, robot.name, x, y, yaw))
            world.step(commands)
            self.ticks += 1
            if world.time >= self.duration - 1e-9 or not world.live_robots():
                break
            if any(not r.alive for r in world.robots if r.name in self._end_when_dead):
                break
        wall = time.perf_counter() - wall0
        stats = world.stats()
        self._wall = wall
        return {"sim_time": stats["trial_time"], "wall_time": wall, "rtf": stats["trial_time"] / wall,
                "ticks": self.ticks, "ms_per_tick": 1e3 * wall / self.ticks,
                "trajectory_sha256": world.trajectory_sha256(), "feedings": stats["feedings"],
                "alive": stats["alive"]}

    def summary(self) -> dict:
        """After :meth:`run`: the trial's results in the form of Session.summary (the
        --summary JSON), hosting "plain"; nothing from outside can reach a plain loop, and
        no wall-clock timeout exists in it (never disturbed, never degraded)."""
        stats = dict(self.world.stats(), trajectory_sha256=self.world.trajectory_sha256(), command_timeouts=0,
                     disturbed=False, interference={"refused": {kind: 0 for kind in REFUSED_KINDS}, "teleop_ticks": {}})
        return trial_summary(self.tree, self.strategy, "plain", stats, self._wall, self.spec.metric, self.cfg["world"])
