"""The QoS profiles of the project's topics (docs/interfaces.md, "QoS").

Per-tick streams are reliable and volatile: a late subscriber (``ros2 topic echo``) gets
the next message, not replayed history, and a default-QoS publisher or subscriber
(reliable, volatile, depth 10: what ``ros2 topic pub/echo`` and rclpy use) matches them.
The lockstep start-up does not need history: a node acknowledges a trial only once its
publishers have matched every reader that needs them (SchemaNode.matched). Latched
state (the current trial, deaths announced in it) is transient-local with depth 1.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Reliable + volatile; depth 100 absorbs bursts (6 IR ranges + camera + ... per tick) and
# keeps a reliable writer's samples until slow readers have them.
STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)

# Latched state: a late subscriber with this profile gets the latest value at once.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
)

# The former name of the stream profile (users' code imports it).
LOCKSTEP_QOS = STREAM_QOS
