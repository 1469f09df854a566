"""The QoS profiles of the simulator's topics (docs/interfaces.md, "QoS"); the same as
schema_nodes.qos (kept apart: the simulator does not depend on the schema framework)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Per-tick streams (sensors, cmd_vel, events, acks): reliable and volatile, so default-QoS
# tools match them and a late subscriber is not handed the past; depth 100 absorbs bursts.
STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)

# Latched state (/sim/trial, /sim/markers): a late transient-local subscriber gets the latest.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
)

# /clock: volatile, depth 1 (only the present time matters). Reliable, so it matches both
# rclpy's TimeSource subscription (best effort, depth 1) and reliable lockstep readers.
CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
)

# The former name of the stream profile (users' code imports it).
LOCKSTEP_QOS = STREAM_QOS
