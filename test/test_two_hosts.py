"""Teleoperation across two hosts: the master console in one network namespace, the slave
graph in another, joined by a veth pair with DDS between them. Needs root (network
namespaces); skipped with the reason where they cannot be created."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sinus_bringup.run.two_hosts import two_hosts, two_hosts_unavailable

REASON = two_hosts_unavailable()


@pytest.mark.skipif(REASON is not None, reason=f"two hosts: {REASON}")
def test_master_in_its_own_namespace_drives_the_slave_over_the_veth_link(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with two_hosts() as hosts:
        command = ["ip", "netns", "exec", hosts.slave, sys.executable, "-m"]
        command += ["sinus_bringup.scenario", "--scenario", "normal", "--duration", "2"]
        command += ["--master-netns", hosts.master, "--out", str(out), "--quiet"]
        result = subprocess.run(
            command, capture_output=True, text=True, timeout=600, env=dict(os.environ)
        )
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    spaces = summary["network_namespaces"]
    slave_side = {spaces[n] for n in ("plant", "bridge", "diagnosis", "controller", "recorder")}
    assert len(slave_side) == 1 and "" not in slave_side
    assert spaces["master"] and spaces["master"] not in slave_side
    # The setpoints crossed the link: the bridge (the link's slave end) and the recorder
    # got the master's, and the controller the bridge's relay.
    ends = summary["graph"]["/master/setpoint_js"]
    assert ends["publishers"] == ["master"]
    assert "bridge" in ends["subscribers"]
    assert "controller" in summary["graph"]["/slave/setpoint_js"]["subscribers"]
    assert summary["messages"]["/slave/setpoint_js"] == summary["steps"] + 1
    assert summary["lost"] == 0
    assert summary["messages"]["/master/setpoint_js"] == summary["steps"] + 1
    assert summary["tip_error_mm"]["max"] < 0.5


def test_namespaces_are_removed_afterwards() -> None:
    if REASON is not None:
        pytest.skip(f"two hosts: {REASON}")
    with two_hosts("probe") as hosts:
        listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert hosts.master in listed and hosts.slave in listed
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert hosts.master not in listed and hosts.slave not in listed
