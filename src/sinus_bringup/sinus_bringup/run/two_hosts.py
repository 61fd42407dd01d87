"""Two hosts on one machine: the master console's and the slave's network namespaces,
joined by a veth pair (`python -m sinus_bringup.scenario --master-netns NS`)."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from sinus_common.domains import OrchestrationError


@dataclass(frozen=True)
class TwoHosts:
    """Two network namespaces joined by a veth pair: the master console's and the slave's."""

    master: str
    slave: str
    master_address: str
    slave_address: str


def two_hosts_unavailable() -> str | None:
    """Why `two_hosts` cannot work here (None if it can): it needs root and `ip`."""
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    if not any(os.access(Path(d) / "ip", os.X_OK) for d in ("/usr/sbin", "/sbin", "/usr/bin")):
        return "the ip command (iproute2) is not installed"
    return None


def _ip(*args: str) -> None:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise OrchestrationError(f"ip {' '.join(args)}: {result.stderr.strip()}")


@contextlib.contextmanager
def two_hosts(tag: str | None = None) -> Iterator[TwoHosts]:
    """Create two network namespaces with a veth pair between them (10.77.x.1 and .2/24,
    a default route each, so DDS multicast discovery crosses), and delete them after."""
    reason = two_hosts_unavailable()
    if reason is not None:
        raise OrchestrationError(f"two hosts: {reason}")
    tag = tag or str(os.getpid() % 100000)
    hosts = TwoHosts(f"sinus_master_{tag}", f"sinus_slave_{tag}", "10.77.0.1", "10.77.0.2")
    veth_m, veth_s = f"sm{tag}", f"ss{tag}"
    created: list[str] = []
    try:
        for ns in (hosts.master, hosts.slave):
            _ip("netns", "add", ns)
            created.append(ns)
        _ip("link", "add", veth_m, "type", "veth", "peer", "name", veth_s)
        for ns, dev, address in (
            (hosts.master, veth_m, hosts.master_address),
            (hosts.slave, veth_s, hosts.slave_address),
        ):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "default", "dev", dev)
        yield hosts
    finally:
        for ns in created:  # deleting a namespace deletes its end of the veth pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
