"""The one QoS profile of the project (docs/interfaces.md, "QoS")."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Reliable + transient-local: a late subscriber still gets the current tick, so start-up
# has no discovery race; depth 100 absorbs bursts (6 IR ranges + camera + ... per tick).
LOCKSTEP_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)
