"""In-process delivery between the nodes of one process (`sinus_common.node.link_local`
wires it; the static executor brackets each callback with `hold` and `release`)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

#: A local reader: called with a message and its publisher's sequence number (1, 2, ...).
LocalReader = Callable[[Any, int], None]


class LocalDelivery:
    """Messages between the nodes of one process, handed over by direct call.

    A message published by one node of the process to a topic another node of the
    process reads is queued for that reader. The queue is delivered in publication order
    once the callback that published it has returned (the executor brackets each callback
    with `hold` and `release`), and each reader's own publications wait until it has
    returned in turn: as over the middleware, a node's callback runs to its end before
    any other node sees what it published (the bridge's input counts of a lock-step step
    stay what they are with a process per node), and nothing recurses (in lock-step the
    plant's next state comes out of the command that answers the last one). Outside any
    callback a send delivers at once. The message object is the published one: readers
    must not change it (none of the graph's nodes do; they build new messages). The
    recorder, in its own process, and any other process still get every message through
    the middleware.
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[LocalReader, Any, int]] = deque()
        self._busy = 0  # callbacks running (hold) and the delivery loop itself

    def send(self, readers: Sequence[LocalReader], msg: Any, seq: int) -> None:
        queue = self._queue
        for reader in readers:
            queue.append((reader, msg, seq))
        if not self._busy:
            self._deliver()

    def hold(self) -> None:
        """A callback begins: what it publishes waits until `release`."""
        self._busy += 1

    def release(self) -> None:
        """The callback has returned: deliver what it (and what that wakes) published."""
        self._busy -= 1
        if not self._busy and self._queue:
            self._deliver()

    def _deliver(self) -> None:
        queue = self._queue
        self._busy += 1
        try:
            while queue:
                reader, queued, number = queue.popleft()
                reader(queued, number)
        except BaseException:
            queue.clear()
            raise
        finally:
            self._busy -= 1


#: The process's delivery (one thread runs all of a process's callbacks).
LOCAL_DELIVERY = LocalDelivery()
