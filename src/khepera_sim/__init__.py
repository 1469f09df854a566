"""khepera_sim: a 2-D Khepera simulator (pymunk physics, numpy + numba sensing) and its ROS 2 node.

Modules: config (YAML loading/validation, ConfigError), world (World: arena, physics,
sensing, metabolism), robot, ir, camera, raycast, noise, metabolism, markers, qos,
node (KheperaSimNode), wander (trivial controller), cli (scripts/sim.py), bench.

Without ROS:   World(load_config(), robots=1, seed=0); world.sense(); world.step({...})
With ROS:      KheperaSimNode(seed=0, rate="max", duration=120.0, robots=1, ...)
`KheperaSimNode` is imported lazily so that World users do not need rclpy.
"""
from .config import ConfigError, SimConfig, load_config
from .world import Reading, World

__all__ = ["ConfigError", "SimConfig", "load_config", "World", "Reading", "KheperaSimNode"]


def __getattr__(name):
    if name == "KheperaSimNode":
        from .node import KheperaSimNode
        return KheperaSimNode
    raise AttributeError(name)
