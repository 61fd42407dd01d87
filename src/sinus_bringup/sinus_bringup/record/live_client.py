"""A minimal client of the live view (the Foxglove WebSocket protocol), for checks.

    ./env.sh python -m sinus_bringup.record.live_client [--port 8765] [--topics T ...]
        [--seconds S]

prints, per topic, how many messages came in S seconds (a quick check that a run
started with `--live` serves what the Foxglove app would show). `LiveClient` is what
the tests and `benchmark perf` use: it connects, waits for the channels it wants to be
advertised, subscribes, and (unless told to stall) collects every message in a thread
of its own as (topic, log time, CDR). Uses `websockets` (pinned, tests and tools only);
the server is `record.live`.
"""

from __future__ import annotations

import argparse
import json
import struct
import threading
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01  # server binary opcode: u32 subscription id, u64 log time, payload


@dataclass
class Received:
    """What a client collected: per topic, (log time, CDR) in the order received."""

    by_topic: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    schemas: dict[str, tuple[str, str]] = field(default_factory=dict)  # (name, encoding)


class LiveClient:
    """Connect to ws://host:port, subscribe to `topics` once advertised (within
    `timeout_s`); `read=False` subscribes and then never reads (a stalled client)."""

    def __init__(
        self,
        port: int,
        topics: Sequence[str],
        *,
        host: str = "127.0.0.1",
        timeout_s: float = 20.0,
        read: bool = True,
    ) -> None:
        from websockets.sync.client import connect

        self.received = Received()
        self._subscriptions: dict[int, str] = {}
        self._stop = threading.Event()
        deadline = time.monotonic() + timeout_s
        self.ws: Any = connect(
            f"ws://{host}:{port}",
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            open_timeout=timeout_s,
            max_size=None,
        )
        channels: dict[str, int] = {}
        while not set(topics) <= set(channels):
            left = deadline - time.monotonic()
            if left <= 0:
                self.ws.close()
                missing = sorted(set(topics) - set(channels))
                raise TimeoutError(f"live view: {', '.join(missing)} not advertised")
            frame = self.ws.recv(timeout=left)
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    for ch in message["channels"]:
                        channels[ch["topic"]] = int(ch["id"])
                        self.received.schemas[ch["topic"]] = (
                            ch["schemaName"],
                            ch["schemaEncoding"],
                        )
        subscriptions = []
        for i, topic in enumerate(topics, start=1):
            self._subscriptions[i] = topic
            self.received.by_topic[topic] = []
            subscriptions.append({"id": i, "channelId": channels[topic]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        self._thread: threading.Thread | None = None
        if read:
            self._thread = threading.Thread(target=self._read, name="live-client", daemon=True)
            self._thread.start()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        while not self._stop.is_set():
            try:
                frame = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(frame, bytes) and frame and frame[0] == OP_MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subscriptions.get(sub)
                if topic is not None:
                    self.received.by_topic[topic].append((log_time, frame[13:]))

    def count(self, topic: str) -> int:
        return len(self.received.by_topic.get(topic, ()))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.ws.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.record.live_client")
    parser.add_argument("--port", type=int, default=8765)
    parser.add_argument("--topics", nargs="+", default=["/slave/measured_js", "/diagnostics"])
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args(argv)
    client = LiveClient(args.port, args.topics)
    time.sleep(args.seconds)  # a tool's observation window, not a synchronisation
    client.close()
    counts = Counter({t: client.count(t) for t in args.topics})
    for topic in args.topics:
        name, encoding = client.received.schemas[topic]
        print(f"{topic}: {counts[topic]} messages ({name}, {encoding})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
