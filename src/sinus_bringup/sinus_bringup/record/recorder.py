"""The recorder: every topic of the graph into a rosbag2 MCAP bag, as raw CDR.

Subscriptions are raw (the payload is never deserialised) and use the graph's QoS; each
topic's connection is added at its first message with the QoS its publishers offer, as
ros2 bag record does. Counts go to <stats_dir>/recorder.json every `progress_period_s`
of wall time and at the end, so the orchestration can tell when everything arrived.

With `live_port` the same raw messages also go to the live view (`record.live`): the
Foxglove WebSocket server queues them for its clients after each is written to the bag,
and never waits for one, so no client can stall the recorder or cost the bag a message.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.clock import Clock, ClockType

from sinus_bringup.record.bag_io import BagWriter, message_class
from sinus_bringup.record.live import LiveError, LiveView
from sinus_bringup.record.params import RecorderConfig
from sinus_common import contract
from sinus_common.node import GraphNode, StartupError, run


class RecorderNode(GraphNode):
    def __init__(self) -> None:
        super().__init__("recorder")
        config = self.declare_struct(RecorderConfig)
        bag, period = config.bag_path, config.progress_period_s
        if not bag:
            raise StartupError("parameter bag_path: empty; say where the bag goes")
        if Path(bag).exists():
            raise StartupError(
                f"parameter bag_path: {bag} exists already; a bag is never overwritten"
            )
        self.live: LiveView | None = None
        if config.live_port:
            try:
                self.live = LiveView(config.live_port)
            except LiveError as exc:
                raise StartupError(f"parameter live_port: {exc}") from None
            self.get_logger().info(f"live view at {self.live.url}")
        self.writer = BagWriter(Path(bag))
        self.writer.__enter__()
        self.subscriptions_ = []
        for topic in contract.ALL_TOPICS:
            self.subscriptions_.append(
                self.create_subscription(
                    message_class(topic.msgtype),
                    topic.name,
                    self._callback(topic),
                    topic.qos,
                    raw=True,
                )
            )
        self.create_timer(
            float(period), self.write_stats, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _callback(self, topic: contract.Topic):  # type: ignore[no-untyped-def]
        writer = self.writer
        name = topic.name
        clock = self.get_clock()
        live = self.live

        def on_message(cdr: bytes) -> None:
            if not writer.has_topic(name):
                offered = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
                writer.add_topic(name, topic.msgtype, offered or [topic.qos])
            t_ns = clock.now().nanoseconds
            writer.write(name, t_ns, cdr)
            self.published[name] += 1  # "published" here: what this node recorded
            if live is not None:
                live.log(name, t_ns, cdr)  # queued for its clients, never a wait

        return on_message

    def destroy_node(self) -> None:
        self.writer.close()
        if self.live is not None:
            self.live.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(RecorderNode, args))


if __name__ == "__main__":
    main()
