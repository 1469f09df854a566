"""schema_nodes: schema networks (paper section 4) as ROS 2 nodes.

Six schema kinds (:mod:`.schema`), ready-made sensors and the wheel actuator
(:mod:`.schemas`), graphs as data with validation (:mod:`.graph`), the tick protocol
(:mod:`.tick`), the ROS wrapper (:mod:`.node`), hosting in one or many processes
(:mod:`.hosting`), display (:mod:`.display`) and the message codec (:mod:`.codec`).
ROS-dependent names are imported lazily, so graph building and unit tests need no ROS.
"""
from .graph import Graph, GraphError, Layer
from .schema import Actuator, Competence, Context, Drive, Memory, Schema, SchemaStateError, Sense, Sensor

__all__ = ["Actuator", "Competence", "Context", "Drive", "Graph", "GraphError", "Layer", "Memory", "Schema",
           "SchemaStateError", "Sense", "Sensor", "SchemaNode", "Host", "Supervisor", "ChildFailed",
           "RangeRingSensor", "CameraSensor", "EnergySensor", "InjurySensor", "WheelActuator"]

_LAZY = {"SchemaNode": "node", "Host": "hosting", "Supervisor": "hosting", "ChildFailed": "hosting",
         "RangeRingSensor": "schemas", "CameraSensor": "schemas", "EnergySensor": "schemas",
         "InjurySensor": "schemas", "WheelActuator": "schemas", "LOCKSTEP_QOS": "qos"}


def __getattr__(name):
    # Why lazy: importing rclpy costs ~0.3 s and is not needed to describe or validate graphs.
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(name)
