"""The simulator's hand-packed CDR (khepera_sim.cdr) is the message rclpy reads back and,
byte for byte, what the rosbags serialiser writes (which zero-fills padding too)."""
import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped, Vector3Stamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import BatteryState, Image, Range  # noqa: E402

from khepera_sim import cdr  # noqa: E402

STORE = get_typestore(Stores.ROS2_JAZZY)
RNG = np.random.default_rng(7)


def f32(v):
    return float(np.float32(v))


def _same_as_rosbags(data, typename):
    """rosbags deserialises our bytes and serialises them back to the same bytes."""
    msg = STORE.deserialize_cdr(data, typename)
    assert STORE.serialize_cdr(msg, typename) == data
    return msg


@pytest.mark.parametrize("frame", ["khepera1/ir_0", "k/ir_12", "abc", "abcd"])
def test_range(frame):
    for _ in range(20):
        sec, nsec, value = int(RNG.integers(0, 2**31)), int(RNG.integers(0, 10**9)), f32(RNG.uniform(0, 0.1))
        data = cdr.range_packer(frame, Range.INFRARED, 0.0, f32(0.005), f32(0.06))(sec, nsec, value)
        m = deserialize_message(data, Range)
        assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (sec, nsec, frame)
        assert (m.radiation_type, m.range, m.min_range, m.max_range) == (Range.INFRARED, value, f32(0.005), f32(0.06))
        assert len(data) == len(serialize_message(m))
        _same_as_rosbags(data, "sensor_msgs/msg/Range")
    inf = cdr.range_packer(frame, Range.INFRARED, 0.0, 0.0, 1.0)(0, 0, math.inf)
    assert deserialize_message(inf, Range).range == math.inf        # REP-117: nothing in range


@pytest.mark.parametrize("width", [1, 3, 120])
def test_image(width):
    data = RNG.integers(0, 256, 3 * width, dtype=np.uint8).tobytes()
    out = cdr.image_packer("khepera2/camera", 1, width, "rgb8", 3 * width, 3 * width)(5, 64_000_000, data)
    m = deserialize_message(out, Image)
    assert (m.height, m.width, m.encoding, m.step, bytes(m.data)) == (1, width, "rgb8", 3 * width, data)
    assert m.header.frame_id == "khepera2/camera" and m.header.stamp.nanosec == 64_000_000
    _same_as_rosbags(out, "sensor_msgs/msg/Image")
    with pytest.raises(ValueError):
        cdr.image_packer("c", 1, width, "rgb8", 3 * width, 3 * width)(0, 0, data + b"x")


def test_pose_vector_battery_clock():
    x, y, qz, qw = RNG.uniform(-1, 1, 4).tolist()
    data = cdr.pose_stamped_packer("arena")(1, 2, x, y, 0.0, 0.0, 0.0, qz, qw)
    m = deserialize_message(data, PoseStamped)
    assert (m.pose.position.x, m.pose.position.y, m.pose.orientation.z, m.pose.orientation.w) == (x, y, qz, qw)
    _same_as_rosbags(data, "geometry_msgs/msg/PoseStamped")

    data = cdr.vector3_stamped_packer("khepera1")(1, 2, 0.5, 0.001, 2.0)
    v = deserialize_message(data, Vector3Stamped).vector
    assert (v.x, v.y, v.z) == (0.5, 0.001, 2.0)
    _same_as_rosbags(data, "geometry_msgs/msg/Vector3Stamped")

    nan = float("nan")
    pack = cdr.battery_state_packer("khepera1", nan, nan, nan, 2.0, 2.0, 0, BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN)
    data = pack(3, 4, f32(1.37), f32(0.685), BatteryState.POWER_SUPPLY_STATUS_CHARGING, True)
    b = deserialize_message(data, BatteryState)
    assert (b.charge, b.percentage, b.capacity, b.design_capacity) == (f32(1.37), f32(0.685), 2.0, 2.0)
    assert b.power_supply_status == BatteryState.POWER_SUPPLY_STATUS_CHARGING and b.present
    assert math.isnan(b.voltage) and list(b.cell_voltage) == [] and b.location == "" and b.serial_number == ""
    _same_as_rosbags(data, "sensor_msgs/msg/BatteryState")
    dead = deserialize_message(pack(3, 4, 0.0, 0.0, BatteryState.POWER_SUPPLY_STATUS_DISCHARGING, False), BatteryState)
    assert not dead.present

    c = Clock()
    c.clock.sec, c.clock.nanosec = 9, 640_000_000
    assert cdr.pack_clock(9, 640_000_000) == serialize_message(c)     # no padding: exactly rclpy's
