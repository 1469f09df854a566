"""CDR bytes of the simulator's per-tick messages, packed directly (one struct call each).

The simulator publishes these bytes (rclpy publishes serialized messages as they are) and
hands the same bytes to in-process recorders, so both see one serialisation. Why by hand:
rclpy converts a message object field by field into C before DDS serialises it (~10 us
for a Range); with the layout fixed per publisher (frame id, encoding and image size do
not change) one ``struct.pack`` of the changing values does it in ~1 us.

Layout: little-endian CDR (XCDR1, what rmw_fastrtps writes for ROS 2): a 4-byte
encapsulation header, then the fields in order, each primitive aligned to its size (at
most 8) from the end of that header; strings are a uint32 length including the NUL, the
bytes and the NUL; sequences a uint32 count and the elements. Padding bytes are zero.
"""
from __future__ import annotations

import struct

_ENCAPSULATION = b"\x00\x01\x00\x00"   # CDR, little endian


class Layout:
    """A struct format for one fixed-size CDR message, built field by field."""

    def __init__(self):
        self._fmt = ["<4s"]
        self.offset = 0                    # from the end of the encapsulation header

    def _align(self, size: int) -> None:
        pad = -self.offset % size
        if pad:
            self._fmt.append(f"{pad}x")
            self.offset += pad

    def prim(self, code: str) -> "Layout":
        """One primitive field (struct code: i I f d B ?)."""
        size = struct.calcsize("<" + code)
        self._align(size)
        self._fmt.append(code)
        self.offset += size
        return self

    def string(self, n_bytes: int) -> "Layout":
        """A string of ``n_bytes`` UTF-8 bytes: packed from (length + 1, bytes)."""
        self.prim("I")
        self._fmt.append(f"{n_bytes + 1}s")  # struct zero-fills the NUL
        self.offset += n_bytes + 1
        return self

    def octets(self, n: int) -> "Layout":
        """A sequence<uint8> of ``n`` bytes: packed from (n, bytes)."""
        self.prim("I")
        self._fmt.append(f"{n}s")
        self.offset += n
        return self

    def header(self, frame_id: bytes) -> "Layout":
        """std_msgs/Header: stamp (sec, nanosec), frame_id."""
        return self.prim("i").prim("I").string(len(frame_id))

    def struct(self) -> struct.Struct:
        return struct.Struct("".join(self._fmt))


def _utf8(text: str) -> bytes:
    return text.encode("utf-8")


def range_packer(frame_id: str, radiation_type: int, field_of_view: float, min_range: float,
                 max_range: float):
    """sensor_msgs/Range: ``pack(sec, nanosec, range)`` (variance 0)."""
    frame = _utf8(frame_id)
    s = Layout().header(frame).prim("B").prim("f").prim("f").prim("f").prim("f").prim("f").struct()
    pack, n = s.pack, len(frame) + 1

    def pack_range(sec, nanosec, value):
        return pack(_ENCAPSULATION, sec, nanosec, n, frame, radiation_type, field_of_view, min_range,
                    max_range, value, 0.0)
    return pack_range


def image_packer(frame_id: str, height: int, width: int, encoding: str, step: int, size: int):
    """sensor_msgs/Image: ``pack(sec, nanosec, data)`` (``size`` bytes, little endian)."""
    frame, enc = _utf8(frame_id), _utf8(encoding)
    s = (Layout().header(frame).prim("I").prim("I").string(len(enc)).prim("B").prim("I")
         .octets(size).struct())
    pack, n, ne = s.pack, len(frame) + 1, len(enc) + 1

    def pack_image(sec, nanosec, data):
        if len(data) != size:
            raise ValueError(f"image of {len(data)} bytes, the layout has {size}")
        return pack(_ENCAPSULATION, sec, nanosec, n, frame, height, width, ne, enc, 0, step, size, data)
    return pack_image


def pose_stamped_packer(frame_id: str):
    """geometry_msgs/PoseStamped: ``pack(sec, nanosec, x, y, z, qx, qy, qz, qw)``."""
    frame = _utf8(frame_id)
    layout = Layout().header(frame)
    for _ in range(7):
        layout.prim("d")
    pack, n = layout.struct().pack, len(frame) + 1

    def pack_pose(sec, nanosec, x, y, z, qx, qy, qz, qw):
        return pack(_ENCAPSULATION, sec, nanosec, n, frame, x, y, z, qx, qy, qz, qw)
    return pack_pose


def vector3_stamped_packer(frame_id: str):
    """geometry_msgs/Vector3Stamped: ``pack(sec, nanosec, x, y, z)``."""
    frame = _utf8(frame_id)
    s = Layout().header(frame).prim("d").prim("d").prim("d").struct()
    pack, n = s.pack, len(frame) + 1

    def pack_vector(sec, nanosec, x, y, z):
        return pack(_ENCAPSULATION, sec, nanosec, n, frame, x, y, z)
    return pack_vector


def battery_state_packer(frame_id: str, voltage: float, temperature: float, current: float,
                         capacity: float, design_capacity: float, health: int, technology: int):
    """sensor_msgs/BatteryState: ``pack(sec, nanosec, charge, percentage, status, present)``
    (no cells, empty location and serial number)."""
    frame = _utf8(frame_id)
    layout = Layout().header(frame)
    for _ in range(7):
        layout.prim("f")
    layout.prim("B").prim("B").prim("B").prim("?")
    layout.prim("I").prim("I")             # cell_voltage, cell_temperature: empty sequences
    layout.string(0).string(0)             # location, serial_number: ""
    pack, n = layout.struct().pack, len(frame) + 1

    def pack_battery(sec, nanosec, charge, percentage, status, present):
        return pack(_ENCAPSULATION, sec, nanosec, n, frame, voltage, temperature, current, charge, capacity,
                    design_capacity, percentage, status, health, technology, present, 0, 0, 1, b"", 1, b"")
    return pack_battery


_CLOCK = struct.Struct("<4siI").pack


def pack_clock(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return _CLOCK(_ENCAPSULATION, sec, nanosec)
