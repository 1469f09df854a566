"""The one QoS profile of every project topic (docs/interfaces.md, "QoS")."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Transient-local: a late subscriber still gets the current tick's messages (no discovery
# race at start-up); depth 100 keeps a whole tick of every topic even for slow readers.
LOCKSTEP_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)
