"""The recorder's parameters as a struct (`sinus_common.params`); no rclpy."""

from __future__ import annotations

from dataclasses import dataclass

from sinus_common.params import param


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder node's parameters."""

    bag_path: str = param("", "rosbag2 directory to create (must not exist).")
    progress_period_s: float = param(
        0.2, "Wall-time period of the progress file [s].", low=0.01, high=60.0
    )
    live_port: int = param(
        0,
        "Serve every recorded topic at ws://localhost:PORT (Foxglove WebSocket, ros2msg "
        "schemas, CDR as received; record.live); 0: no live view.",
        low=0,
        high=65535,
    )
