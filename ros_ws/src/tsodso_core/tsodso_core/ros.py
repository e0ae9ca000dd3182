"""What every tsodso node shares on the ROS side: QoS profiles and typed parameter declaration.

The one module of tsodso_core that imports rclpy; only ``node.py`` files import it.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Per-tick streams (/clock, /dso/grid_state, /ev/dispatch): reliable, volatile, room for a
# slow subscriber to fall 100 ticks behind without losing one.
QOS_STREAM = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
# The day-ahead schedule: latched, so late joiners (a restarted host, the CLI) get it.
QOS_LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)

# name -> (ParameterType, default, description)
ParameterTable = dict[str, tuple[int, Any, str]]


def declare_parameters(node: Node, table: ParameterTable) -> dict[str, Any]:
    """Declare every parameter with its type and description; return their values."""
    for name, (ptype, default, doc) in table.items():
        node.declare_parameter(name, default, ParameterDescriptor(type=ptype, description=doc))
    return {name: node.get_parameter(name).value for name in table}
