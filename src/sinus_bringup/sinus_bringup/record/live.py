"""The live view: the graph's topics served over the Foxglove WebSocket protocol.

`LiveView(port)` starts the Foxglove SDK's WebSocket server (`foxglove-sdk`, a Rust core
with Python bindings) at ws://localhost:PORT and advertises every topic of the contract
at once, each with its ``ros2msg`` schema (the message definition the bag's MCAP holds
too) and ``cdr`` encoding, so the Foxglove app (Open connection -> Foxglove WebSocket)
and the shipped layout see the run as they see its bag. `log(topic, t_ns, cdr)` hands
the bytes the recorder received to the server: nothing is deserialised or copied into
Python objects, and no second subscription is made on the graph (the recorder's raw
subscriptions feed it; the player feeds it what it publishes).

Never blocking: `log` queues the message for each subscribed client and returns; each
client has its own queue of `backlog` messages, and when a client does not read (lags,
stalls, went away without closing) the server drops its oldest queued messages, and
disconnects it when its control queue fills. So a client can cost the recorder a queue
push per message it subscribed to, never a wait, and the bag never loses a message to
it. Pure Python around the SDK: no rclpy.
"""

from __future__ import annotations

import argparse
import atexit
import threading
from collections.abc import Iterable
from typing import Any

from sinus_bringup.record.bag_io import TYPESTORE
from sinus_common import contract

DEFAULT_PORT = 8765


def live_port(text: str) -> int:
    """A --live value: a TCP port 1-65535, or 0 for no live view."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a port 1 .. 65535 (0: none)")
    return value


def add_live_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """`--live [PORT]`, as scenario, demo and play take it: `what` is served there."""
    parser.add_argument(
        "--live",
        metavar="PORT",
        type=live_port,
        nargs="?",
        const=DEFAULT_PORT,
        default=0,
        help=f"serve {what} at ws://localhost:PORT (default {DEFAULT_PORT}) for the "
        "Foxglove app (Open connection, Foxglove WebSocket)",
    )


#: Per client, the messages queued before the oldest are dropped: a few seconds of the
#: topics a layout shows, in lock-step at a few hundred steps a second.
DEFAULT_BACKLOG = 16384
#: How long `close` waits for the server to stop: it waits for every client to take
#: what was queued for it, which a stalled client never does.
CLOSE_WAIT_S = 1.0


class LiveError(RuntimeError):
    """The live view cannot be served (the port is taken, the SDK is missing)."""


def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` definition of `msgtype` with its dependencies, as MCAP holds it."""
    text, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return str(text)


class LiveView:
    """A Foxglove WebSocket server with one channel per topic (module docstring)."""

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        *,
        host: str = "127.0.0.1",
        topics: Iterable[contract.Topic] = contract.ALL_TOPICS,
        backlog: int = DEFAULT_BACKLOG,
        name: str = "sinus teleoperation",
    ) -> None:
        try:
            import foxglove
        except ImportError as exc:  # pinned in requirements.txt
            raise LiveError(f"the live view needs foxglove-sdk: {exc}") from None
        self._foxglove = foxglove
        # The SDK stops its servers at exit, and a server's stop waits for each client
        # to read what was queued for it: a stalled client would hold the process at
        # exit forever. `close` stops it with a bounded wait instead; nothing of the
        # live view needs flushing (the bag is the record).
        atexit.unregister(foxglove._foxglove.shutdown)
        self.context = foxglove.Context()
        try:
            self.server: Any = foxglove.start_server(
                name=name,
                host=host,
                port=int(port),
                context=self.context,
                message_backlog_size=int(backlog),
            )
        except Exception as exc:  # the SDK's own error for a taken port
            text = " ".join(str(exc).split())
            raise LiveError(f"cannot serve ws://{host}:{port}: {text}") from None
        self.port = int(self.server.port)
        self.channels: dict[str, Any] = {}
        for topic in topics:
            self.add_topic(topic.name, topic.msgtype)

    @property
    def url(self) -> str:
        return f"ws://localhost:{self.port}"

    def add_topic(self, name: str, msgtype: str) -> None:
        """Advertise `name` (if not yet) with `msgtype`'s ros2msg schema, CDR payloads."""
        if name in self.channels:
            return
        foxglove = self._foxglove
        schema = foxglove.Schema(
            name=msgtype, encoding="ros2msg", data=schema_text(msgtype).encode()
        )
        self.channels[name] = foxglove.Channel(
            name, schema=schema, message_encoding="cdr", context=self.context
        )

    def log(self, name: str, t_ns: int, cdr: bytes) -> None:
        """One message of `name` at log time `t_ns` (the bag's), as received: queued for
        the clients subscribed to it, dropped for none (never a wait)."""
        channel = self.channels.get(name)
        if channel is not None:
            channel.log(cdr if type(cdr) is bytes else bytes(cdr), log_time=int(t_ns))

    def close(self, wait_s: float = CLOSE_WAIT_S) -> bool:
        """Stop serving: clients are disconnected. The stop waits for the clients to
        read what was queued for them; after `wait_s` it is left to finish in the
        background (a stalled client never reads). True when it finished in time."""
        server, self.server = getattr(self, "server", None), None
        if server is None:
            return True
        stopper = threading.Thread(target=server.stop, name="live-view-stop", daemon=True)
        stopper.start()
        stopper.join(wait_s)
        return not stopper.is_alive()
