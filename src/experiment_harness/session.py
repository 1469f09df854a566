"""A session: the simulator plus one strategy's controllers, hosted and run trial by trial.

`bringup.py` runs one trial of a session; `evaluate.py` runs many trials of a session per
strategy, reusing the running nodes through the simulator's reset. Everything ROS lives
here or below; the scripts only parse arguments and print.
"""
from __future__ import annotations

import gc
import json
import math
import sys
import time
from collections import Counter

from khepera_sim.node import KheperaSimNode
from schema_nodes.hosting import Host
from schema_nodes.runtoken import RunToken

from . import faults as fault_mod
from . import runconfig
from strategy_trees.registry import load_tree

# [wall s] the last resort of Session.hear_out (no healthy run reaches it).
HEAR_OUT_TIMEOUT = 60.0


class TrialTimeout(RuntimeError):
    """A trial did not finish within its wall-clock budget (a hung controller)."""


class Session:
    """Hosts the simulator and the graphs of `strategy` of `tree`, one robot graph each.

    hosting: "single" (every node in this process, one executor), "per-layer" or
    "per-node" (schema nodes in child processes, the simulator here). extra_nodes:
    factories f(context) -> Node added to this process's executor (monitors, recorders).
    local_inputs (single hosting): the simulator hands its sensor messages to the sensor
    nodes in-process (writing them to DDS only for DDS subscribers) instead of a DDS hop
    each; False: over DDS. Each session is a run with a fresh token (schema_nodes.runtoken):
    its simulator takes trials, acks and wheel commands from this run only. teleop: the
    simulator honours /<robot>/cmd_vel_teleop over the controller (twist_mux style).
    """

    def __init__(self, tree: str, strategy: str, cfg: dict, *, hosting: str = "single", rate="max",
                 duration: float = 120.0, seed: int = 0, extra_nodes=(), record_poses: bool = False,
                 child_log=None, install_signal_handlers: bool = False, faults=(), local_inputs: bool = True,
                 teleop: bool = False):
        self.tree, self.strategy, self.cfg = tree, strategy, cfg
        self.spec = load_tree(tree)
        self.graphs = runconfig.build_graphs(tree, strategy, cfg)
        self.duration = duration
        self.hosting = hosting
        self.rate = rate
        self.poses: list = []  # (t, robot, x, y, yaw) of the current trial, when record_poses
        self._record_poses = record_poses
        self._sim: KheperaSimNode | None = None
        token = RunToken.new()            # fresh per run: nobody else can start or steer its trials
        acking = [f"/{g.robot}/{name}" for g in self.graphs for name in g.names()]   # the trial acks
        files = cfg["files"]

        # Conflict: the trial is over once the weak robot (the metric's subject) is dead.
        names = [r["name"] for r in cfg["world"]["robots"][:self.spec.robots]]
        end_when_dead = (weakest_robot(cfg["world"], names),) if self.spec.metric == "survival_time" else ()

        def simulator(context):
            sim = KheperaSimNode(seed=seed, rate=rate, duration=duration, expected_nodes=acking, end_when_dead=end_when_dead,
                                 robots=self.spec.robots, world=runconfig.abs_path(files["world"]["path"]),
                                 robot_config=runconfig.abs_path(files["robot"]["path"]),
                                 robot_overrides=cfg.get("robot_overrides") or None, context=context,
                                 run_token=token, teleop=teleop)
            if record_poses:
                sim.on_tick.append(self._on_tick)
            self._sim = sim
            return sim

        # Fault injection (experiment_harness.faults): a killed node gets a process of its own.
        faults = fault_mod.validate(list(faults), self.graphs)
        # The simulator last: its wait for the trial acks starts once everything else exists.
        # Single hosting: the simulator hands the sensor messages to the sensor nodes
        # in-process (and to DDS only for DDS subscribers), saving a DDS hop per message.
        self.host = Host(self.graphs, mode=hosting, extra_nodes=[*extra_nodes, simulator],
                         child_log=child_log, install_signal_handlers=install_signal_handlers,
                         isolate=fault_mod.kill_targets(faults, self.graphs), local_inputs=local_inputs,
                         run_token=token)
        self.injector = fault_mod.FaultInjector(faults, self.graphs, self.host, self._sim) if faults else None
        self._sim.expect_readers(self._sensor_readers())
        self._degraded: list = []      # schema nodes' last-resort timeouts (DEGRADED_TOPIC)
        from schema_nodes.node import DEGRADED_TOPIC
        from schema_nodes.qos import STREAM_QOS
        from std_msgs.msg import String
        self._sim.create_subscription(String, DEGRADED_TOPIC, self._on_degraded, STREAM_QOS)
        # What start-up made (rclpy, numba, the nodes) lives as long as the process: out of
        # the collector's sight, a full collection during a trial takes ~1 ms, not ~100 ms.
        gc.freeze()
        self.wall_start = time.monotonic()
        self._degraded_mark = self._degraded_written()

    @property
    def sim(self) -> KheperaSimNode:
        return self._sim

    def _sensor_readers(self) -> Counter:
        """{sensor topic: sensor nodes reading it over DDS}: the simulator's first tick of a
        trial waits until its writers have matched them (volatile streams replay nothing)."""
        bus = self.host.bus
        counts = Counter()
        for graph in self.graphs:
            for name, schema in graph.schemas.items():
                if graph.kind(name) != "sensor":
                    continue
                for topic, _ in schema.input_topics().values():
                    topic = f"/{graph.robot}/{topic}"
                    if bus is None or not bus.takes_local(topic):
                        counts[topic] += 1
        return counts

    def _on_degraded(self, msg) -> None:
        try:
            report = json.loads(msg.data)
            if report["trial"] == self.sim.trial:
                self._degraded.append({k: report[k] for k in ("node", "tick", "reason")})
        except (ValueError, KeyError, TypeError):
            pass                          # not ours to judge: the reporting node logged it

    def _on_tick(self, world) -> None:
        for robot in world.robots:
            if robot.alive:
                x, y, yaw = robot.pose
                self.poses.append((world.time, robot.name, x, y, yaw))

    def reset(self, seed: int) -> dict:
        """Start a new trial with `seed` on the running nodes."""
        self.poses = []
        self._degraded = []
        if self.injector is not None:
            self.injector.revive()  # every trial starts healthy
        self.wall_start = time.monotonic()
        self._degraded_mark = self._degraded_written()
        return self.sim.reset(seed)

    def run_trial(self, timeout: float | None = None, on_progress=None, progress_every: float = 0.25,
                  stop_when=None) -> dict:
        """Spin until the current trial ends; returns its summary.

        timeout: wall seconds (default: generous for the duration at the given rate).
        on_progress: called with the session every `progress_every` wall seconds.
        stop_when: a callable; once it returns true the trial is left unfinished and its
        summary so far returned (Ctrl-C: a flag set by a signal handler, so no exception is
        raised from inside a node's callback).
        """
        stopped = stop_when or (lambda: False)
        if timeout is None:
            pace = 1.0 if self.rate == "max" else 1.0 / float(self.rate)
            timeout = 120.0 + 20.0 * self.duration * pace
        deadline = time.monotonic() + timeout
        next_progress = time.monotonic()
        while not self.sim.finished and not stopped():
            now = time.monotonic()
            if now > deadline:
                raise TrialTimeout(f"trial did not finish within {timeout:.0f} s of wall time "
                                   f"(sim time {self.sim.trial_time:.1f} s)")
            self.host.spin_until(lambda: self.sim.finished or stopped(), timeout=min(progress_every, deadline - now))
            if on_progress and time.monotonic() >= next_progress:
                on_progress(self)
                next_progress = time.monotonic() + progress_every
        # Degraded reports of the last ticks may still be on their way (they only matter
        # when a last-resort timeout fired): take what has arrived. Not needed when every
        # schema node is one of ours and none has written one: nothing can be on its way
        # (saves 50 ms of idle wall time per trial).
        written = self._degraded_written()
        if written is None or written != self._degraded_mark:
            self.host.spin_until(lambda: False, 0.05)
        return self.summary()

    def hear_out(self, monitor, stopped=None) -> bool:
        """After a finished trial, spin until ``monitor`` (a :class:`ControlMonitor`) has heard
        every robot's report of the last tick its actuator commanded (or ``stopped()``): the
        messages of a trial's last ticks are still on their way when the simulator ends it,
        the later the busier the machine, and what the monitor counts must not depend on
        that. False, with a warning, if the last resort (HEAR_OUT_TIMEOUT wall seconds) ran
        out; the monitor matched every actuator before the trial began, so in a healthy run
        it never does."""
        stopped = stopped or (lambda: False)
        ticks = dict(self.sim.command_ticks)
        if self.host.spin_until(lambda: stopped() or monitor.caught_up(ticks), timeout=HEAR_OUT_TIMEOUT):
            return True
        print(f"session: the drive_in_control reports of the trial's last ticks did not all arrive within "
              f"{HEAR_OUT_TIMEOUT:g} s", file=sys.stderr)
        return False

    def _degraded_written(self):
        """How many degraded reports this process's schema nodes have written, or None when
        some schema node is not ours to count (other processes, fault injection)."""
        if self.host.supervisor is not None or self.injector is not None:
            return None
        return sum(getattr(node, "degraded_reports", 0) for node in self.host.nodes)

    def summary(self) -> dict:
        """The trial's results in the --summary JSON form (plus per-robot detail)."""
        stats = self.sim.stats()
        degraded_by = stats["degraded"] + sorted(self._degraded, key=lambda d: (d["tick"], d["node"]))
        return trial_summary(self.tree, self.strategy, self.hosting, stats, time.monotonic() - self.wall_start,
                             self.spec.metric, self.cfg["world"], degraded_by=degraded_by,
                             faults=self.injector.summary() if self.injector is not None else [])

    def close(self) -> int:
        return self.host.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def weakest_robot(world: dict, names) -> str:
    """The robot with the lowest strength among `names` (the conflict metric's subject)."""
    strengths = {r["name"]: r["strength"] for r in world["robots"]}
    return min(names, key=lambda n: (strengths[n], n))


def trial_summary(tree: str, strategy: str, hosting: str, stats: dict, wall: float, metric: str,
                  world_cfg: dict, degraded_by=(), faults=()) -> dict:
    """A trial's results in the --summary JSON form from ``stats`` (KheperaSimNode.stats():
    World.stats() with the node's counters), for a Session and for the plain loop alike."""
    sim_time = stats["trial_time"]
    robots = list(stats["feedings"])
    summary = {
        "tree": tree,
        "strategy": strategy,
        "seed": stats["seed"],
        "hosting": hosting,
        "sim_time": sim_time,
        "wall_time": wall,
        "rtf": sim_time / wall if wall > 0 else math.inf,
        "feedings": stats["feedings"][robots[0]] if len(robots) == 1 else stats["feedings"],
        "alive": stats["alive"][robots[0]] if len(robots) == 1 else stats["alive"],
        "trajectory_sha256": stats["trajectory_sha256"],
        "robots": {r: {"feedings": stats["feedings"][r], "feeding_times": stats["feeding_times"][r],
                       "alive": stats["alive"][r],
                       "death_time": stats["death_time"][r], "energy": stats["energy"][r],
                       "injury": stats["injury"][r]} for r in robots},
        "command_timeouts": stats["command_timeouts"],
        # Input from outside the run during this trial: refused (changed nothing) or a
        # teleoperator's commands (docs/interfaces.md, "Run token").
        "disturbed": stats["disturbed"],
        "interference": stats["interference"],
        # A last-resort wall-clock timeout changed this trial (empty list: it did not).
        "degraded": bool(degraded_by),
        "degraded_by": list(degraded_by),
        "faults": list(faults),
    }
    if metric == "survival_time":
        weak = weakest_robot(world_cfg, robots)
        death = stats["death_time"][weak]
        summary["weak_robot"] = weak
        summary["survival_time"] = sim_time if death is None else death
        summary["censored"] = death is None
    return summary
