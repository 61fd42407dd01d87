"""The graph's QoS profiles as rclpy objects, for nodes and tools that speak ROS."""

from __future__ import annotations

from sinus_common.contract import DIAGNOSTICS_SPEC, STREAM, qos_profile

STREAM_QOS = qos_profile(STREAM)
DIAGNOSTICS_QOS = qos_profile(DIAGNOSTICS_SPEC)
