"""A library of small ready-made schemas: sensors for the simulator topics, the wheel actuator."""
import base64
import math

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from sensor_msgs.msg import BatteryState, Image, Range

from . import codec
from .schema import Actuator, Sensor

IR_COUNT = 6


def _finite_or_none(value: float):
    # JSON has no infinity: "nothing within max_range" (+inf, REP-117) becomes null.
    value = float(value)
    return value if math.isfinite(value) else None


class RangeRingSensor(Sensor):
    """The six ``ir/<i>`` Range topics of one robot as one sensor; settles when all six of tick k arrived.

    Percept: ``{"ranges": [6 x metres or null (nothing in range)], "max_range": m}``,
    sensor order left to right (+85 ... -85 degrees).
    """

    # ROS 2 refuses topic tokens that start with a digit ("ir/0"), so the topic is a
    # template parameter; the default "ir_{i}" gives /<robot>/ir_0 ... /<robot>/ir_5.
    defaults = {"topic": "ir_{i}"}
    inputs = {f"ir{i}": ("ir_{i}", Range) for i in range(IR_COUNT)}

    def input_topics(self):
        return {f"ir{i}": (self.params["topic"].format(i=i), Range) for i in range(IR_COUNT)}

    def evaluate(self, ctx):
        msgs = [ctx.inputs[f"ir{i}"] for i in range(IR_COUNT)]
        return {"ranges": [_finite_or_none(m.range) for m in msgs],
                "max_range": float(msgs[0].max_range)}


class CameraSensor(Sensor):
    """``camera/image_raw`` (rgb8, one row) -> ``{"width", "encoding": "rgb8", "data"}``:
    ``data`` is the row's bytes (r, g, b per pixel) in base64, as rosbridge writes uint8
    arrays in JSON (a list of 3 x width numbers costs ~20x more to encode and decode)."""

    inputs = {"image": ("camera/image_raw", Image)}

    def evaluate(self, ctx):
        img = ctx.inputs["image"]
        if img.encoding != "rgb8":
            ctx.warn(f"{ctx.name}: camera encoding {img.encoding!r} is not rgb8; not firing")
            return None
        data = bytes(img.data)
        width = int(img.width)
        n = min(len(data), 3 * width) // 3 * 3     # a trailing partial pixel is dropped
        return {"width": width, "encoding": "rgb8", "data": base64.b64encode(data[:n]).decode("ascii")}


class EnergySensor(Sensor):
    """``energy`` (BatteryState) -> ``{"energy": charge, "charging": bool}``."""

    inputs = {"battery": ("energy", BatteryState)}

    def evaluate(self, ctx):
        msg = ctx.inputs["battery"]
        return {"energy": float(msg.charge),
                "charging": msg.power_supply_status == BatteryState.POWER_SUPPLY_STATUS_CHARGING}


class InjurySensor(Sensor):
    """``injury`` (Vector3Stamped) -> ``{"injury": x, "received": y, "strength": z}``:
    injury so far, injury received during the last tick, own strength."""

    inputs = {"injury": ("injury", Vector3Stamped)}

    def evaluate(self, ctx):
        v = ctx.inputs["injury"].vector
        return {"injury": float(v.x), "received": float(v.y), "strength": float(v.z)}


def valid_command(percept) -> bool:
    """True for a wheel command ``{"linear": finite, "angular": finite}``."""
    if not hasattr(percept, "get"):
        return False
    values = [percept.get("linear"), percept.get("angular")]
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)


class WheelActuator(Actuator):
    """Publishes ``cmd_vel`` (TwistStamped, stamped with the tick) from the winning competence.

    The winner is the firing competence with the highest weighted activation (ties: name
    order); no winner -> zero command. A winner whose percept is not a valid finite
    ``{linear, angular}`` is logged and gives a zero command.
    """

    defaults = {"frame_id": ""}

    def outputs(self):
        return {"cmd_vel": TwistStamped}

    def evaluate(self, ctx):
        name = self.winner(ctx)
        if name is None:
            return {"linear": 0.0, "angular": 0.0, "competence": None}
        percept = ctx.percept(name)
        if not valid_command(percept):
            ctx.warn(f"{ctx.name}: competence {name} sent an invalid wheel command {percept!r:.80}; "
                     "using a zero command")
            return {"linear": 0.0, "angular": 0.0, "competence": None}
        return {"linear": float(percept["linear"]), "angular": float(percept["angular"]), "competence": name}

    def messages(self, command, tick):
        msg = TwistStamped()
        msg.header.stamp = codec.to_time_msg(tick)
        msg.header.frame_id = self.params["frame_id"]
        if command:
            msg.twist.linear.x = float(command["linear"])
            msg.twist.angular.z = float(command["angular"])
        return {"cmd_vel": msg}
