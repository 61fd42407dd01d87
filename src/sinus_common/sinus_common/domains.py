"""An isolated ROS domain for each run and each test: a ROS_DOMAIN_ID nobody else on the
machine holds (a lock file per id) and localhost-only discovery, so two runs, or a run
and a test, never see each other.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path


class OrchestrationError(RuntimeError):
    """A run that could not be carried out; the message says which node or step failed."""


LOCK_DIR = Path(os.environ.get("SINUS_DOMAIN_LOCK_DIR", "/tmp/sinus_ros_domains"))
# Fast DDS maps domain ids to ports; 1..100 keeps well inside the valid range.
DOMAIN_IDS = range(1, 101)


@contextlib.contextmanager
def isolated_domain() -> Iterator[int]:
    """Hold a ROS_DOMAIN_ID that no other run on this machine holds, while in the block."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for domain in DOMAIN_IDS:
        handle = (LOCK_DIR / f"{domain}.lock").open("w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    raise OrchestrationError(f"no free ROS_DOMAIN_ID in {DOMAIN_IDS}: too many runs at once")


def ros_environment(domain: int, *, discovery: str = "LOCALHOST") -> dict[str, str]:
    """The environment of a run's processes: its own domain, localhost-only discovery
    (SUBNET across the veth link of `two_hosts`, whose namespaces hold nothing else)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env
