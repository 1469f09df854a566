"""The simulator node `/khepera_sim`: dispatches between a `World` and ROS topics.

Protocol (docs/interfaces.md): publish every sensor topic of tick k for every live robot,
then /clock, then wait for each live robot's cmd_vel stamped t_k (or command_timeout wall
seconds), then step the world. The node never spins itself: it is driven by subscription
callbacks and timers, so it can share any executor (EventsExecutor intended) with other
nodes in one process.
"""
from __future__ import annotations

import json
import math
import time
import weakref

import numpy as np

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock as WallClock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Image, Range
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from . import cdr
from .config import load_config
from .control import ControlGuard
from .markers import build_markers, build_scenery
from .qos import CLOCK_QOS, LATCHED_QOS, STREAM_QOS
from .world import World


def f32(value) -> float:
    """``value`` as the float32 a message field carries (what a subscriber reads back).

    Float32 fields are rounded when the message is written, so an in-process reader of
    the very message object must see the rounded value too (see attach_local_inputs)."""
    return float(np.float32(value))


def parse_rate(rate) -> float | None:
    """'max' -> None (as fast as controllers answer); a number > 0 -> multiple of real time."""
    if rate is None or (isinstance(rate, str) and rate.strip().lower() == "max"):
        return None
    value = float(rate)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"rate must be 'max' or a number > 0, got {rate!r}")
    return value


class SensorOutput:
    """One per-tick topic of the simulator: its publisher, the CDR packer of its messages,
    and whether a DDS write has a reader.

    ``local``: delivered in-process (attach_local_inputs). ``gated``: written to DDS only
    while a subscriber is matched - every topic of a simulator that delivers in-process,
    whose lockstep readers are then in its own process (an observer, ``ros2 topic echo`` or
    a recorder, and a schema node in another process are matched by a trial's start: the
    counts are re-read then). Without in-process delivery every topic is always written
    (readers in other processes may match at any time; a trial's first tick waits until
    the writer has matched its lockstep readers, KheperaSimNode.expect_readers).
    """

    __slots__ = ("topic", "msgtype", "pub", "write", "pack", "count", "local", "gated", "_events", "__weakref__")

    def __init__(self, node: Node, msg_type, topic: str, qos, pack):
        self.topic, self.pack = topic, pack
        self.msgtype = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"   # "sensor_msgs/msg/Range"
        self.count, self.local, self.gated, self._events = 0, False, False, True
        ref = weakref.ref(self)

        def on_matched(info, ref=ref):      # weak: the publisher must not keep us alive
            me = ref()
            if me is not None:
                me.count = info.current_count
        try:
            self.pub = node.create_publisher(msg_type, topic, qos,
                                             event_callbacks=PublisherEventCallbacks(matched=on_matched))
        except UnsupportedEventTypeError:    # an RMW without matched events: always write
            self.pub = node.create_publisher(msg_type, topic, qos)
            self._events = False
        self.write = self.pub.publish     # serialized bytes (rclpy writes bytes as they are)
        self.refresh()

    def refresh(self) -> None:
        """Re-read the subscription count from DDS (matched events keep it up to date)."""
        self.count = self.pub.get_subscription_count()

    @property
    def needed(self) -> bool:
        """Whether a DDS write of this tick's message can reach anyone."""
        return not self.gated or self.count > 0 or not self._events


class KheperaSimNode(Node):
    """ROS 2 node of the Khepera simulator (one World, 1-2 robots, lockstep ticks).

    Options (also ROS parameters of the same name): seed, rate ('max' or float),
    duration (sim s per trial, 0 = unlimited), expected_acks, robots (count), world and
    robot_config (YAML paths, '' = the packaged defaults). `robot_overrides` (nested dict) is merged
    over khepera.yaml, e.g. {"energy": {"decay_per_tick": 0.0}} for the conflict domain.
    `expected_readers` ({topic: n}): see expect_readers. `expected_nodes`: the names of the
    nodes that ack (then expected_acks is their number); a start that times out names the
    ones it did not hear.
    Raises config.ConfigError for bad config files.

    Embedder API: reset(seed) -> trial dict, stats(), trajectory_sha256(), trial_time,
    finished, on_trial_end (list of callables(stats dict)), on_tick (callables(world)),
    attach_local_inputs(sink) (in-process delivery of the sensor topics, see there).

    ``run_token`` (schema_nodes.runtoken.RunToken): the run that owns this simulator; only
    its signed acks and commands count and the reset service is refused (see
    control.ControlGuard). ``teleop`` (read-only parameter): honour ``/<robot>/cmd_vel_teleop``.
    """

    def __init__(self, *, seed: int = 0, rate="max", duration: float = 0.0, expected_acks: int = 0,
                 robots: int = 1, world: str = "", robot_config: str = "", robot_overrides=None,
                 end_when_dead=(), node_name: str = "khepera_sim", run_token=None, teleop: bool = False,
                 expected_readers=None, expected_nodes=(),
                 **node_kwargs):
        # The simulator is the source of /clock, so its own clock is not driven by it
        # (use_sim_time stays false here; every other node of a run has it true).
        super().__init__(node_name, **node_kwargs)
        p = self.declare_parameter
        self._seed_param = p("seed", int(seed), ParameterDescriptor(description="seed of the next reset"))
        rate_s = p("rate", str(rate), ParameterDescriptor(description="'max' or multiple of real time")).value
        duration = p("duration", float(duration or 0.0)).value
        expected = p("expected_acks", int(expected_acks)).value
        n_robots = p("robots", int(robots)).value
        world_file = p("world", str(world or "")).value
        robot_file = p("robot_config", str(robot_config or "")).value
        # Read-only: enabling the override is the run owner's choice, not any caller's.
        teleop = p("teleop", bool(teleop), ParameterDescriptor(
            description="honour /<robot>/cmd_vel_teleop over the controller", read_only=True)).value
        self.rate = parse_rate(rate_s)
        self.duration = float(duration) if duration and duration > 0 else None
        self.expected_nodes = tuple(expected_nodes or ())
        self.expected_acks = len(self.expected_nodes) if self.expected_nodes else int(expected)
        self.config = load_config(world_file or None, robot_file or None, robot_overrides)
        rc = self.config.robot
        self.command_timeout = rc["command_timeout"]
        self.start_timeout = rc["start_timeout"]
        self._markers_every = rc["node"]["markers_every_ticks"]
        self._throttle = rc["node"]["warn_throttle"]
        self.guard = ControlGuard(run_token, self.get_logger(), self._throttle, teleop=teleop,
                                  hold_ticks=rc["node"]["teleop_hold_ticks"])
        self.world = World(self.config, robots=n_robots, seed=int(self._seed_param.value), start_tick=0)
        self.trial = 0
        self.finished = False
        # End a trial as soon as one of these robots is dead (the conflict metric's subject):
        # nothing after that changes the trial's result.
        self.end_when_dead = frozenset(end_when_dead or ())
        self.on_trial_end = []
        self.on_tick = []
        self.on_tick_start = []    # callables(world) before tick k is sensed and published (fault injection)
        self.timeouts = 0          # command timeouts so far (all trials)
        self.bad_commands = 0      # NaN/inf or unknown-robot commands so far
        self._state = "idle"       # idle -> acks -> wait_cmd <-> pace ... -> finished
        self._pending = set()
        self._cmds = {}
        self.command_ticks = {}   # robot -> the last tick of this trial its actuator commanded
        self._acks = set()
        self._readers = {}         # topic -> lockstep readers to match before a trial starts
        # Robots whose actuator is known to be gone (a killed node, announced by the fault
        # injector): their command is zero at once, not after command_timeout.
        self.silent_robots = set()
        self.degraded = []         # last-resort timeouts of the current trial (stats()["degraded"])
        self._reported = set()     # robots with a bad_command event this trial
        self._tick_wall = 0.0
        self._ack_deadline = 0.0
        self._start_progress = None       # (acks, readers matched, notes) at the last look (a trial start)
        # Nodes still matching: node -> (ready, waiting) of its best progress note this trial
        # (see _on_ack), and how many notes showed more readiness than the node's one before.
        self._start_notes = {}
        self._start_note_count = 0
        self._pace_t0 = 0.0
        self._pace_k0 = 0
        self._local = None         # attach_local_inputs: the sink, if it takes any topic
        self._local_clock = False  # ... and whether it takes /clock (sink.set_clock)
        # In-process observers of the per-tick topics, called as tap(topic, CDR bytes)
        # with every message (also those not written to DDS); see tapped_types().
        self.taps = []
        self._scenery = None       # (trial, its scenery markers), made once per trial
        self._build_ros_interfaces()
        self.expect_readers(expected_readers or {})
        # Wall-clock timers: the watchdog must fire while /clock stands still.
        steady = WallClock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(rc["watchdog_period"], self._on_watchdog, clock=steady)
        self._pacer = None
        if self.rate is not None:
            self._pacer = self.create_timer(self.world.tick_period / self.rate / 4.0, self._on_pacer, clock=steady)
        self._start_trial()

    # ------------------------------------------------------------ ROS plumbing

    def _build_ros_interfaces(self):
        q = STREAM_QOS
        ir = self.world.ir
        self._outs = {}
        self._msgs = {}
        self._sensors = {}         # robot -> [(output, message object)] in publishing order
        for name in self.world.names:
            # docs/interfaces.md says ir/<i>, but ROS 2 refuses name tokens starting with a
            # digit; ir_<i> is what schema_nodes' RangeRingSensor subscribes to.
            min_r, max_r = f32(ir.min_range), f32(ir.max_range)
            cam = self.world.camera
            bat_max = f32(self.world.metabolism.max)
            nan = float("nan")
            outs = {
                "ir": [SensorOutput(self, Range, f"/{name}/ir_{i}", q,
                                    cdr.range_packer(f"{name}/ir_{i}", Range.INFRARED, 0.0, min_r, max_r))
                       for i in range(len(ir.angles))],
                "camera": SensorOutput(self, Image, f"/{name}/camera/image_raw", q,
                                       cdr.image_packer(f"{name}/camera", 1, cam.pixels, "rgb8", 3 * cam.pixels,
                                                        3 * cam.pixels)),
                "pose": SensorOutput(self, PoseStamped, f"/{name}/pose", q, cdr.pose_stamped_packer("arena")),
                "energy": SensorOutput(self, BatteryState, f"/{name}/energy", q,
                                       cdr.battery_state_packer(name, nan, nan, nan, bat_max, bat_max, 0,
                                                                BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN)),
                "injury": SensorOutput(self, Vector3Stamped, f"/{name}/injury", q, cdr.vector3_stamped_packer(name)),
            }
            self._outs[name] = outs
            # Message objects for the in-process delivery (attach_local_inputs), reused tick
            # after tick; static fields once. They carry what the CDR bytes carry.
            ranges = []
            for i in range(len(ir.angles)):
                m = Range()
                m.header.frame_id = f"{name}/ir_{i}"
                m.radiation_type = Range.INFRARED
                m.field_of_view = 0.0  # single ray
                m.min_range = min_r
                m.max_range = max_r
                ranges.append(m)
            img = Image()
            img.header.frame_id = f"{name}/camera"
            img.height, img.width, img.encoding = 1, cam.pixels, "rgb8"
            img.is_bigendian, img.step = 0, 3 * cam.pixels
            pose = PoseStamped()
            pose.header.frame_id = "arena"
            bat = BatteryState()
            bat.header.frame_id = name
            bat.capacity = bat.design_capacity = bat_max
            bat.voltage = bat.current = bat.temperature = nan
            bat.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN
            inj = Vector3Stamped()
            inj.header.frame_id = name
            self._msgs[name] = {"ir": ranges, "camera": img, "pose": pose, "energy": bat, "injury": inj}
            self._sensors[name] = list(zip([*outs["ir"], outs["camera"], outs["pose"], outs["energy"], outs["injury"]],
                                           [*ranges, img, pose, bat, inj]))
        # Subscribe every robot of world.yaml: commands for a robot not in this run are
        # reported, not silently lost.
        for spec in self.config.world["robots"]:
            n = spec["name"]
            self.create_subscription(TwistStamped, f"/{n}/cmd_vel", lambda msg, n=n: self._on_cmd(n, msg), q)
            self.create_subscription(Twist, f"/{n}/cmd_vel_teleop",
                                     lambda msg, n=n: self.guard.on_teleop(n, msg, self.world.tick), q)
        self._clock_out = SensorOutput(self, Clock, "/clock", CLOCK_QOS, cdr.pack_clock)
        self._events_pub = self.create_publisher(String, "/sim/events", q)
        self._trial_pub = self.create_publisher(String, "/sim/trial", LATCHED_QOS)
        # Two writers on /sim/markers: the full scenery latched (a late RViz gets it), the
        # feeder and robots in between as a stream.
        self._scenery_pub = self.create_publisher(MarkerArray, "/sim/markers", LATCHED_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, "/sim/markers", q)
        self.create_subscription(String, "/sim/trial_ack", self._on_ack, q)
        # Our own trials come back here too; anybody else's are counted and logged.
        self.create_subscription(String, "/sim/trial", self._on_trial_seen, q)
        self.create_service(Trigger, "~/reset", self._on_reset_srv)

    def local_topics(self) -> set:
        """The per-robot sensor topics of this run and /clock (what attach_local_inputs can deliver)."""
        return {out.topic for pairs in self._sensors.values() for out, _ in pairs} | {self._clock_out.topic}

    def attach_local_inputs(self, sink) -> None:
        """Also hand each tick's sensor messages to ``sink`` in-process (single hosting).

        ``sink.local_input_topics(topics)`` says which of our topics it takes (its sensors
        then stop subscribing to them over DDS); ``sink.deliver_inputs([(topic, msg), ...])``
        gets them, in publishing order, once the tick is published; if it takes /clock,
        ``sink.set_clock(stamp)`` gets each tick's time first (before its sensor
        messages, so the readers' clocks show the tick they settle). Those topics are written
        to DDS only while a DDS subscriber is matched (``ros2 topic echo``, a recorder in
        another process): nothing else can read them. So are the other per-tick topics
        (poses, injuries that no sensor here reads): their readers are observers, or
        schema nodes of another process that a trial's start matched. The message objects are reused next
        tick: the sink must be done with them by then (lockstep sensors settle within the
        tick). If the sink has ``add_source``, it is called with this node: in-process
        observers (an embedded recorder) may then add themselves to :attr:`taps`. Attach
        before the first tick is published.

        If the sink has ``take_commands``, it is called with ``{cmd_vel topic: callable(msg)}``
        (:meth:`local_command`, which its actuators call instead of a DDS write when no
        one else subscribes) and ``readers``, the DDS subscriptions we keep on each topic
        (commands from other processes still come that way).
        """
        topics = sink.local_input_topics(self.local_topics())
        self._local = sink if topics else None
        self._local_clock = self._clock_out.topic in topics
        for out in self._all_outputs():
            out.local = out.topic in topics
            out.gated = bool(topics)
        take = getattr(sink, "take_commands", None)
        if take is not None:
            # Every robot of world.yaml, as the DDS subscriptions (one each: ``readers``).
            take({f"/{n}/cmd_vel": (lambda msg, n=n: self.local_command(n, msg))
                  for n in (r["name"] for r in self.config.world["robots"])}, readers=1)
        add_source = getattr(sink, "add_source", None)
        if add_source is not None:
            add_source(self)

    def _all_outputs(self):
        yield self._clock_out
        for pairs in self._sensors.values():
            for out, _ in pairs:
                yield out

    def tapped_types(self) -> dict:
        """{topic: message type name} of what :attr:`taps` see: every per-tick topic."""
        return {out.topic: out.msgtype for out in self._all_outputs()}

    def _stamp(self) -> Time:
        ns = self.world.stamp_ns
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _event(self, kind: str, **fields):
        ev = {"type": kind, "tick": self.world.tick, "time": self.world.time, "trial": self.trial}
        ev.update(fields)
        self._events_pub.publish(String(data=json.dumps(ev)))

    # ------------------------------------------------------------ trial protocol

    def _start_trial(self):
        self.finished = False
        self._reported = set()
        self.degraded = []
        self.guard.new_trial()
        info = self.trial_info()
        if self.guard.token is not None:
            info = self.guard.token.sign(info)
        self._trial_pub.publish(String(data=json.dumps(info)))
        self._publish_markers(self._stamp(), always=True)
        self._acks = set()
        self._start_notes = {}
        self._start_note_count = 0
        if self.expected_acks > 0 or self._readers:
            self._state = "acks"
            self._start_progress = None
            self._ack_deadline = time.monotonic() + self.start_timeout
            self._try_begin()
        else:
            self._begin()

    def expect_readers(self, counts: dict) -> None:
        """Before publishing a trial's first tick, also wait until the writer of each topic in
        ``counts`` ({topic: lockstep readers}) has matched that many subscriptions: the streams
        are volatile, so a reader the writer has not matched yet would miss the tick."""
        known = {out.topic for out in self._all_outputs()}
        self._readers = {t: int(n) for t, n in counts.items() if t in known and n > 0}

    def _unmatched_readers(self) -> list:
        """[(topic, readers matched, readers needed)] of the writers still short of their
        lockstep readers."""
        short = []
        for out in self._all_outputs():
            need = self._readers.get(out.topic)
            if need:
                have = out.pub.get_subscription_count()
                if have < need:
                    short.append((out.topic, have, need))
        return short

    def _readers_matched(self) -> bool:
        return not self._unmatched_readers()

    def _try_begin(self) -> None:
        if len(self._acks) >= self.expected_acks and self._readers_matched():
            self._begin()

    def trial_info(self) -> dict:
        """The /sim/trial JSON of the current trial."""
        info = {"trial": self.trial}
        info.update(self.world.trial_info())
        return info

    def _begin(self):
        # Subscribers that came since the matched events were last handled get tick 0 too.
        for out in self._all_outputs():
            out.refresh()
        self._event("trial_start", seed=self.world.seed, start_tick=self.world.start_tick,
                    robots=list(self.world.names), acks=sorted(self._acks))
        self._pace_t0 = time.monotonic()
        self._pace_k0 = self.world.tick
        self._publish_tick()

    def _end_trial(self, reason: str):
        self._state = "finished"
        self.finished = True
        stats = self.stats()
        self._event("trial_end", reason=reason, feedings=stats["feedings"], alive=stats["alive"],
                    death_time=stats["death_time"], trajectory_sha256=stats["trajectory_sha256"])
        self._publish_markers(self._stamp(), always=True)
        for hook in list(self.on_trial_end):
            hook(stats)

    def reset(self, seed: int | None = None) -> dict:
        """Start a new trial (seed: given, else parameter `seed`) at last tick + 1; trial dict."""
        if seed is None:
            seed = int(self.get_parameter("seed").value)
        if self._state not in ("finished", "idle"):
            self._end_trial("reset")
        self.world.reset(int(seed))
        self.trial += 1
        self._pending, self._cmds = set(), {}
        self.command_ticks = {}
        self._start_trial()
        return self.trial_info()

    def _on_reset_srv(self, request, response):
        refused = self.guard.reset_refusal()
        if refused is not None:
            response.success = False
            response.message = f"refused: {refused}"
            return response
        info = self.reset()
        response.success = True
        response.message = json.dumps(info)
        return response

    def _on_ack(self, msg: String):
        try:
            ack = json.loads(msg.data)
            trial, node = int(ack["trial"]), str(ack["node"])
            if not self.guard.json_ok("trial_ack", "/sim/trial_ack", ack):
                return
        except (ValueError, KeyError, TypeError, OverflowError, RecursionError):
            self.get_logger().warning(f"malformed /sim/trial_ack ignored: {msg.data[:200]!r}",
                                      throttle_duration_sec=self._throttle)
            return
        if trial != self.trial:
            return  # stale ack of an earlier trial
        if "waiting" in ack:
            self._on_start_note(node, ack)
            return
        self._acks.add(node)
        if self._state == "acks":
            self._try_begin()

    def _on_start_note(self, node: str, note: dict) -> None:
        """A node's progress note (``"ready"``: how many of its start conditions hold, never
        fewer in one trial; ``"waiting"``: what it still waits for): more readiness than the
        node showed before is progress of the start (``_start_progressed``), so a node that a
        busy machine's discovery slows down is waited for like a late ack. The same or less
        is not: a start that is stuck still times out, and then names what it waited for."""
        ready, waiting = note.get("ready"), note.get("waiting")
        if isinstance(ready, bool) or not isinstance(ready, int) or not isinstance(waiting, str):
            self.get_logger().warning(f"malformed /sim/trial_ack progress note ignored: {str(note)[:200]!r}",
                                      throttle_duration_sec=self._throttle)
            return
        if node in self._acks:
            return
        best = self._start_notes.get(node)
        if best is None or ready > best[0]:
            self._start_notes[node] = (ready, waiting[:300])
            self._start_note_count += 1

    def _on_trial_seen(self, msg: String):
        if self.guard.token is None:
            return
        try:
            data = json.loads(msg.data)
        except (ValueError, RecursionError):
            data = None
        self.guard.json_ok("trial", "/sim/trial", data)

    # ------------------------------------------------------------ ticks

    def _emit(self, out: SensorOutput, *fields) -> None:
        """Write ``out``'s message of this tick (``out.pack(*fields)``) to DDS and the taps,
        packed only if one of them takes it (in-process readers get the message objects)."""
        needed, taps = out.needed, self.taps
        if needed or taps:
            data = out.pack(*fields)
            if needed:
                out.write(data)
            for tap in taps:
                tap(out.topic, data)

    def _publish_tick(self):
        world = self.world
        for hook in list(self.on_tick_start):
            hook(world)
        readings = world.sense()
        stamp = self._stamp()
        sec, nsec = stamp.sec, stamp.nanosec
        emit = self._emit
        local = [] if self._local is not None else None
        for name, r in readings.items():
            outs, msgs = self._outs[name], self._msgs[name]
            # float32 as the messages carry them (the in-process readers see the same values)
            for out, m, value in zip(outs["ir"], msgs["ir"], r.ir_range.astype(np.float32).tolist()):
                emit(out, sec, nsec, value)
                if out.local:
                    m.header.stamp = stamp
                    m.range = value
            out, data = outs["camera"], r.image.tobytes()
            emit(out, sec, nsec, data)
            if out.local:
                img = msgs["camera"]
                img.header.stamp = stamp
                img.data = data
            out, (x, y, yaw) = outs["pose"], r.pose
            qz, qw = math.sin(yaw / 2), math.cos(yaw / 2)
            emit(out, sec, nsec, x, y, 0.0, 0.0, 0.0, qz, qw)
            if out.local:
                m = msgs["pose"]
                m.header.stamp = stamp
                m.pose.position.x, m.pose.position.y = x, y
                m.pose.orientation.z, m.pose.orientation.w = qz, qw
            self._publish_energy(name, r.energy, True, r.charging, stamp)
            # x: injury so far, y: injury received in the last tick, z: own strength.
            out = outs["injury"]
            emit(out, sec, nsec, r.injury, r.injury_received, r.strength)
            if out.local:
                inj = msgs["injury"]
                inj.header.stamp = stamp
                inj.vector.x, inj.vector.y, inj.vector.z = r.injury, r.injury_received, r.strength
            if local is not None:
                local.extend((out.topic, msg) for out, msg in self._sensors[name] if out.local)
        emit(self._clock_out, sec, nsec)
        if world.trial_tick % self._markers_every == 0:
            # The scenery every 8th time only (markers stay in RViz until replaced).
            self._publish_markers(stamp, static=world.trial_tick % (8 * self._markers_every) == 0)
        for hook in list(self.on_tick):
            hook(world)
        self._pending = set(readings) - self.silent_robots
        self._cmds = {name: (0.0, 0.0) for name in readings if name in self.silent_robots}
        self._tick_wall = time.monotonic()
        self._state = "wait_cmd"
        if self._local_clock:
            self._local.set_clock(stamp)
        if local:
            # Last, as the DDS callbacks ran after this method: the tick is fully published
            # and we wait for its commands when the sensors see it.
            self._local.deliver_inputs(local)

    def _publish_markers(self, stamp, static: bool = True, always: bool = False) -> None:
        # ~1 ms to build and write the full set: during a trial skipped while nobody
        # subscribes (at its start and end written anyway, for TRANSIENT_LOCAL late joiners).
        pub = self._scenery_pub if static else self._markers_pub
        if always or pub.get_subscription_count() > 0:
            if static and (self._scenery is None or self._scenery[0] != self.trial):
                self._scenery = (self.trial, build_scenery(self.world, stamp))
            pub.publish(build_markers(self.world, stamp, static=static,
                                      scenery=self._scenery[1] if static else None))

    def _publish_energy(self, name, energy, alive, charging, stamp):
        out = self._outs[name]["energy"]
        charge = f32(energy)
        percentage = f32(float(energy) / float(self.world.metabolism.max))
        status = (BatteryState.POWER_SUPPLY_STATUS_CHARGING if charging
                  else BatteryState.POWER_SUPPLY_STATUS_DISCHARGING)
        self._emit(out, stamp.sec, stamp.nanosec, charge, percentage, status, alive)
        if out.local:
            bat = self._msgs[name]["energy"]
            bat.header.stamp = stamp
            bat.charge, bat.percentage = charge, percentage
            bat.present, bat.power_supply_status = alive, status

    def _on_cmd(self, name: str, msg: TwistStamped):
        if not self.guard.command_ok(name, f"/{name}/cmd_vel", msg):
            return
        if self._take_cmd(name, msg):
            self._advance()

    def local_command(self, name: str, msg: TwistStamped) -> None:
        """Robot ``name``'s cmd_vel from an actuator in this process (attach_local_inputs):
        taken as from DDS, without the run token check (nothing outside the process can
        call this). It completes a tick inside a schema node's callback, so the world
        advances in a task of the executor instead (timers, services and DDS readers run
        between ticks, as with a DDS command; a task is queued in this thread, where a
        timer would wait for the executor's timer thread, milliseconds on a busy machine)."""
        if self._take_cmd(name, msg):
            executor = self.executor
            if executor is not None:
                executor.create_task(self._on_next_tick)
            else:                      # not spun by any executor: nothing else can run anyway
                self._advance()

    def _on_next_tick(self) -> None:
        if self._state == "wait_cmd" and not self._pending:   # (the watchdog may have advanced)
            self._advance()

    def _take_cmd(self, name: str, msg: TwistStamped) -> bool:
        """Record ``name``'s command if it is for the current tick; True if it was the
        last one the tick waited for."""
        tick = round((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) / self.world.tick_ns)
        log = self.get_logger()
        if name not in self.world.names or not self.world.robots[self.world.names.index(name)].alive:
            self.bad_commands += 1
            what = "not in this trial" if name not in self.world.names else "dead"
            log.warning(f"cmd_vel for robot {name!r} ignored: robot {what}", throttle_duration_sec=self._throttle)
            if name not in self._reported:  # one event per robot and trial, not one per message
                self._reported.add(name)
                self._event("bad_command", robot=name, reason=f"robot {what}")
            return False
        if self._state != "wait_cmd" or tick != self.world.tick:
            log.debug(f"cmd_vel of {name} for tick {tick} ignored (current tick {self.world.tick}, {self._state})")
            return False
        if name not in self._pending:
            log.debug(f"duplicate cmd_vel of {name} for tick {tick} ignored")
            return False
        v, w = msg.twist.linear.x, msg.twist.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.bad_commands += 1
            log.warning(f"cmd_vel of {name} for tick {tick} not finite (linear {v}, angular {w}): zero command",
                        throttle_duration_sec=self._throttle)
            self._event("bad_command", robot=name, reason="not finite", linear=str(v), angular=str(w))
            v = w = 0.0
        self._cmds[name] = (v, w)
        self.command_ticks[name] = tick
        self._pending.discard(name)
        return not self._pending

    def _advance(self):
        world = self.world
        for ev in world.step(self.guard.override(self._cmds, world.tick)):
            kind = ev.pop("type")
            self._event(kind, **ev)
            if kind == "death":
                # Last energy message: present = False (the robot left the arena).
                robot = world.robots[world.names.index(ev["robot"])]
                self._publish_energy(robot.name, robot.energy, False, False, self._stamp())
                out = self._outs[robot.name]["energy"]
                if out.local:
                    self._local.deliver_inputs([(out.topic, self._msgs[robot.name]["energy"])])
        if self.duration is not None and world.time >= self.duration - 1e-9:
            self._end_trial("duration")
        elif not world.live_robots():
            self._end_trial("all_dead")
        elif self.end_when_dead and any(not r.alive for r in world.robots if r.name in self.end_when_dead):
            self._end_trial("robot_dead")
        elif self.rate is None:
            # No recursion: publishing only queues messages; the next cmd_vel arrives
            # through the executor after this callback has returned.
            self._publish_tick()
        else:
            self._state = "pace"
            self._on_pacer()

    def _on_pacer(self):
        if self._state != "pace":
            return
        due = self._pace_t0 + (self.world.tick - self._pace_k0) * self.world.tick_period / self.rate
        if time.monotonic() >= due:
            self._publish_tick()

    def _on_watchdog(self):
        now = time.monotonic()
        if self._state == "wait_cmd" and not self._pending:
            self._advance()                   # every robot's actuator is gone
        elif self._state == "wait_cmd" and now - self._tick_wall > self.command_timeout:
            for name in sorted(self._pending):
                self.timeouts += 1
                self.degraded.append({"node": f"/{name}/cmd_vel", "tick": self.world.tick,
                                      "reason": f"no command within command_timeout {self.command_timeout:g} s"})
                self.get_logger().warning(
                    f"no cmd_vel from {name} for tick {self.world.tick} within {self.command_timeout:g} s: zero command",
                    throttle_duration_sec=self._throttle)
                self._event("command_timeout", robot=name)
                self._cmds[name] = (0.0, 0.0)
            self._pending = set()
            self._advance()
        elif self._state == "acks" and len(self._acks) >= self.expected_acks and self._readers_matched():
            self._begin()
        elif self._state == "acks" and self._start_progressed():
            self._ack_deadline = now + self.start_timeout
        elif self._state == "acks" and now > self._ack_deadline:
            missing = self._start_missing()
            self.get_logger().warning(
                f"trial {self.trial}: {len(self._acks)}/{self.expected_acks} acks after {self.start_timeout:g} s "
                f"({missing}): starting")
            self.degraded.append({"node": self.get_fully_qualified_name(), "tick": self.world.tick,
                                  "reason": f"{len(self._acks)}/{self.expected_acks} acks after start_timeout "
                                            f"{self.start_timeout:g} s ({missing})"})
            self._begin()

    def _start_progressed(self) -> bool:
        """True when a trial start has come closer since the last look (another ack, another
        lockstep reader matched, a node's note of more readiness): start_timeout counts from the last progress, so a start
        that a busy machine only slows down is waited for, and only a stuck one gives up."""
        progress = (len(self._acks), sum(have for _, have, _ in self._unmatched_readers()), self._start_note_count)
        if progress == self._start_progress:
            return False
        first = self._start_progress is None
        self._start_progress = progress
        return not first

    def _start_missing(self) -> str:
        """What a trial start still waits for, in words."""
        parts = []
        if self.expected_nodes:
            unheard = sorted(set(self.expected_nodes) - self._acks)
            if unheard:
                parts.append("no ack from " + ", ".join(
                    f"{n} (waiting for {self._start_notes[n][1]})" if n in self._start_notes else n
                    for n in unheard))
        elif len(self._acks) < self.expected_acks:
            parts.append(f"{self.expected_acks - len(self._acks)} acks missing")
        parts += [f"{topic}: {have}/{need} readers matched" for topic, have, need in self._unmatched_readers()]
        return "; ".join(parts) or "nothing missing"

    # ------------------------------------------------------------ results

    @property
    def trial_time(self) -> float:
        """Seconds of simulated time since the current trial started."""
        return self.world.time

    def trajectory_sha256(self) -> str:
        """sha256 of the current trial's pose trace (see World.trajectory_sha256)."""
        return self.world.trajectory_sha256()

    def stats(self) -> dict:
        """World.stats() plus trial number, hash and counters."""
        s = self.world.stats()
        s.update(trial=self.trial, trajectory_sha256=self.trajectory_sha256(), finished=self.finished,
                 command_timeouts=self.timeouts, bad_commands=self.bad_commands,
                 interference=self.guard.summary(), disturbed=self.guard.disturbed(),
                 degraded=list(self.degraded))
        return s
