"""Small example schemas and graphs (used by the tests, the benchmark and as a template),
plus :class:`LockstepDriver`, a stand-in simulator that publishes IR ranges tick by tick.

Example classes live in the package (not in test files) so that child processes can
import them by dotted path when a graph is hosted one process per node.
"""
import json
import math
import time
from typing import List, Optional, Sequence

from .graph import Graph
from .schema import Competence, Drive, Memory, Sense
from .schemas import IR_COUNT, RangeRingSensor, WheelActuator

FREE = [math.inf] * IR_COUNT


class ObstacleSense(Sense):
    """Fires when an IR range is short; percept = which side the obstacle is on."""

    defaults = {"near": 0.03}

    def evaluate(self, ctx):
        ir = ctx.percept("ir_sensor")
        if ir is None:
            return None
        ranges = [r if r is not None else math.inf for r in ir["ranges"]]
        near = [i for i, r in enumerate(ranges) if r < ctx.params["near"]]
        if not near:
            return None
        left = sum(1 for i in near if i < IR_COUNT // 2)
        return {"side": "left" if left * 2 >= len(near) else "right", "closest": min(ranges)}


class SideMemory(Memory):
    """Imprints the side of the last obstacle seen (a deictic variable)."""

    def evaluate(self, ctx, state):
        seen = ctx.percept("obstacle_sense")
        if seen is None:
            return None                          # keep the old state
        return {"side": seen["side"], "tick": ctx.tick}


class TickCounter(Memory):
    """Counts the ticks it was activated (state between ticks: memories only)."""

    def evaluate(self, ctx, state):
        return {"count": (state or {}).get("count", 0) + 1}


class AlwaysDrive(Drive):
    """Active whenever it is reached and not suppressed (use threshold 0)."""

    def evaluate(self, ctx):
        return {}


class TurnAway(Competence):
    """Turns away from the obstacle side reported by obstacle_sense."""

    defaults = {"rate": 1.0}

    def evaluate(self, ctx):
        seen = ctx.percept("obstacle_sense")
        if seen is None:
            return None
        rate = ctx.params["rate"]
        return {"linear": 0.0, "angular": -rate if seen["side"] == "left" else rate}


class MoveForward(Competence):
    """Moves ahead, bending away from the remembered obstacle side (side_memory, previous tick)."""

    defaults = {"speed": 0.1, "bend": 0.2}

    def evaluate(self, ctx):
        last = ctx.percept("side_memory")
        bend = 0.0
        if last is not None:
            bend = -ctx.params["bend"] if last["side"] == "left" else ctx.params["bend"]
        return {"linear": ctx.params["speed"], "angular": bend}


class PassThrough(Sense):
    """Fires iff its activation reached the threshold; percept = tick (benchmark filler)."""

    def evaluate(self, ctx):
        return {"tick": ctx.tick, "level": ctx.level}


def toy_graph(robot: str = "toy") -> Graph:
    """ir_sensor -> obstacle_sense -> avoid_drive -> turn_away -> wheels, and a wander layer
    (move_drive -> move_forward -> wheels) that avoid_drive suppresses; side_memory imprints
    the obstacle side and move_forward reads it (previous tick: it does not precede it)."""
    g = Graph(robot)
    g.add(RangeRingSensor("ir_sensor"))
    g.add(ObstacleSense("obstacle_sense", params={"near": 0.03}))
    g.add(SideMemory("side_memory"))
    g.add(WheelActuator("wheels"))
    g.layer("avoid_obstacles", drive=AlwaysDrive("avoid_drive"), schemas=[TurnAway("turn_away")],
            suppresses=["move_drive"])
    g.layer("wander", drive=AlwaysDrive("move_drive", threshold=0.0), schemas=[MoveForward("move_forward")])
    g.connect("ir_sensor", "obstacle_sense")
    g.request("obstacle_sense", "ir_sensor")
    g.connect("obstacle_sense", "side_memory")
    g.request("side_memory", "obstacle_sense")
    g.connect("obstacle_sense", "avoid_drive")
    g.connect("avoid_drive", "turn_away")
    g.request("turn_away", "obstacle_sense")
    g.connect("ir_sensor", "move_drive", weight=0.0)   # reached every tick, contributes no level
    g.connect("move_drive", "move_forward")
    g.request("move_forward", "side_memory")
    g.connect("turn_away", "wheels")
    g.connect("move_forward", "wheels")
    return g.validate()


def toy_script() -> List[list]:
    """IR ranges per tick: free, free, obstacle left x2, free, obstacle right, free x2."""
    left = [0.02, 0.04] + [math.inf] * 4
    right = [math.inf] * 4 + [0.04, 0.01]
    return [FREE, FREE, left, left, FREE, right, FREE, FREE]


def toy_expected() -> List[tuple]:
    """(linear, angular, drive, competence) the toy graph must command for :func:`toy_script`."""
    fwd = ("move_drive", "move_forward")
    return [(0.1, 0.0) + fwd, (0.1, 0.0) + fwd,
            (0.0, -1.0, "avoid_drive", "turn_away"), (0.0, -1.0, "avoid_drive", "turn_away"),
            (0.1, -0.2) + fwd, (0.0, 1.0, "avoid_drive", "turn_away"),
            (0.1, 0.2) + fwd, (0.1, 0.2) + fwd]


def bench_graph(robot: str = "bench") -> Graph:
    """A 20-schema graph: 1 sensor, 9 senses, 2 memories, 3 drives (a suppression chain),
    4 competences, 1 actuator; depth sensor -> sense -> sense -> drive -> competence -> actuator."""
    g = Graph(robot)
    g.add(RangeRingSensor("ir_sensor"))
    g.add(ObstacleSense("obstacle_sense"))
    g.connect("ir_sensor", "obstacle_sense")
    g.request("obstacle_sense", "ir_sensor")
    for i in range(8):                                   # senses in two ranks
        name = f"sense_{i}"
        g.add(PassThrough(name, threshold=0.5))
        src = "ir_sensor" if i < 4 else f"sense_{i - 4}"
        g.connect(src, name)
        g.request(name, src)
    g.add(SideMemory("side_memory"))
    g.connect("obstacle_sense", "side_memory")
    g.request("side_memory", "obstacle_sense")
    g.add(TickCounter("tick_counter", threshold=0.5))
    g.connect("sense_4", "tick_counter")
    g.add(WheelActuator("wheels"))
    g.layer("avoid", drive=AlwaysDrive("avoid_drive"), schemas=[TurnAway("turn_away")],
            suppresses=["explore_drive", "wander_drive"])
    g.layer("explore", drive=AlwaysDrive("explore_drive", threshold=0.5), schemas=[MoveForward("explore_forward")],
            suppresses=["wander_drive"])
    g.layer("wander", drive=AlwaysDrive("wander_drive", threshold=0.0), schemas=[MoveForward("move_forward")])
    g.add(MoveForward("cruise", params={"speed": 0.05}))
    g.connect("obstacle_sense", "avoid_drive")
    g.connect("sense_5", "explore_drive")
    g.connect("sense_6", "wander_drive", weight=0.0)
    g.connect("avoid_drive", "turn_away")
    g.request("turn_away", "obstacle_sense")
    g.connect("explore_drive", "explore_forward")
    g.request("explore_forward", "side_memory")
    g.connect("wander_drive", "move_forward")
    g.request("move_forward", "side_memory")
    g.connect("wander_drive", "cruise", weight=0.5)
    g.connect("sense_7", "cruise", weight=0.5)
    g.request("cruise", "side_memory")
    for comp in ("turn_away", "explore_forward", "move_forward", "cruise"):
        g.connect(comp, "wheels", weight={"turn_away": 3.0, "explore_forward": 2.0}.get(comp, 1.0))
    assert g.schema_count() == 20, g.schema_count()
    return g.validate()


IR_TOPIC = "ir_{i}"          # RangeRingSensor's default topic template


def make_range(tick: int, robot: str, index: int, value: float):
    """A sensor_msgs/Range of ``tick`` for IR ``index``."""
    from sensor_msgs.msg import Range
    from . import codec
    msg = Range()
    msg.header.stamp = codec.to_time_msg(tick)
    msg.header.frame_id = f"{robot}/ir_{index}"
    msg.radiation_type = Range.INFRARED
    msg.field_of_view = 0.5
    msg.min_range = 0.0
    msg.max_range = 0.05
    msg.range = float(value)
    return msg


def LockstepDriver(context, robot: str, script: Sequence[Sequence[float]], start_tick: int = 0,
                   expected_acks: int = 0, trial=1, command_timeout: float = 5.0, node_name: Optional[str] = None):
    """A stand-in simulator node: publishes /sim/trial, waits for ``expected_acks`` acks, then for
    each tick of ``script`` publishes the six IR ranges and /clock and waits for the robot's
    ``cmd_vel`` of that tick before the next. ``node.commands`` collects (tick, linear, angular);
    ``node.done`` turns true after the last tick; ``node.timing`` holds (first, last) wall times.
    ``node.new_trial(trial, start_tick)`` runs the script again as a new trial (as a reset of
    the simulator does: same writers, a new /sim/trial).
    """
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Range
    from std_msgs.msg import String
    from . import codec
    from .qos import LATCHED_QOS, LOCKSTEP_QOS

    class _Driver(Node):
        """Fake lockstep simulator for one robot (see LockstepDriver)."""

        def __init__(self):
            super().__init__(node_name or f"lockstep_driver_{robot}", context=context,
                             start_parameter_services=False, enable_rosout=False)
            self.script = [list(r) for r in script]
            self.drive_in_control, self.timeouts = [], 0
            self.ir = [self.create_publisher(Range, f"/{robot}/" + IR_TOPIC.format(i=i), LOCKSTEP_QOS) for i in range(IR_COUNT)]
            self.clock = self.create_publisher(Clock, "/clock", LOCKSTEP_QOS)
            self.trial_pub = self.create_publisher(String, "/sim/trial", LATCHED_QOS)
            self.create_subscription(TwistStamped, f"/{robot}/cmd_vel", self._on_cmd, LOCKSTEP_QOS)
            self.create_subscription(String, f"/{robot}/drive_in_control", self._on_dic, LOCKSTEP_QOS)
            self.create_subscription(String, "/sim/trial_ack", self._on_ack, LOCKSTEP_QOS)
            self._sent_at = 0.0
            self.new_trial(trial, start_tick)
            self.create_timer(0.05, self._on_timer)

        def new_trial(self, trial, start_tick: int) -> None:
            """Announce trial ``trial`` starting at ``start_tick`` and run the script again."""
            self.trial, self.start_tick = trial, start_tick
            self.tick = None
            self.commands, self.acks = [], set()
            self.done = False
            self.timing = [None, None]
            self.trial_pub.publish(String(data=json.dumps({"trial": trial, "seed": 0, "start_tick": start_tick,
                                                           "robots": [robot]})))

        def _on_ack(self, msg):
            data = json.loads(msg.data)
            if data.get("trial") == self.trial and "waiting" not in data:    # not a progress note
                self.acks.add(data["node"])
            if self.tick is None and len(self.acks) >= expected_acks and self._matched():
                self._publish(self.start_tick)

        def _on_timer(self):
            if self.tick is None and len(self.acks) >= expected_acks and self._matched():
                self._publish(self.start_tick)
            elif self.tick is not None and not self.done and time.monotonic() - self._sent_at > command_timeout:
                self.timeouts += 1
                self.get_logger().warning(f"no cmd_vel for tick {self.tick}; advancing")
                self.commands.append((self.tick, 0.0, 0.0))
                self._next()

        def _matched(self):
            # Volatile streams: the first tick waits until every sensor reader is matched.
            return all(pub.get_subscription_count() >= self.count_subscribers(pub.topic_name) for pub in self.ir)

        def _publish(self, tick):
            if self.timing[0] is None:
                self.timing[0] = time.monotonic()
            self.tick = tick
            self._sent_at = time.monotonic()
            ranges = self.script[tick - self.start_tick]
            for i, pub in enumerate(self.ir):
                pub.publish(make_range(tick, robot, i, ranges[i]))
            clock = Clock()
            clock.clock = codec.to_time_msg(tick)
            self.clock.publish(clock)

        def _next(self):
            if self.tick - self.start_tick + 1 >= len(self.script):
                self.done = True
                self.timing[1] = time.monotonic()
            else:
                self._publish(self.tick + 1)

        def _on_cmd(self, msg):
            tick = codec.tick_of(msg.header.stamp)
            if self.done or tick != self.tick:
                return
            self.commands.append((tick, msg.twist.linear.x, msg.twist.angular.z))
            self._next()

        def _on_dic(self, msg):
            self.drive_in_control.append(codec.decode_drive_in_control(msg.data))

    return _Driver()
