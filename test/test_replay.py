"""A recorded fault run played back into a diagnosis node started alone.

The run (actuator + encoder bias on the deflection joint, FLC, T-S fuzzy RFLO) is
recorded through the graph; then the diagnosis node runs by itself in a domain of its
own, with use_sim_time and the run's params.yaml, and the player feeds it the bag's
/slave/measured_js and /slave/servo_jf with /clock from the bag's time, slower and faster
than recorded. It pairs measurement and command by stamp, so it must reach the recorded
run's detections and identifications (and the same per-step estimates) at either rate.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from scenario_runs import SEED, finished_run
from sensor_msgs.msg import JointState

from sinus_bringup.analysis.fdi_score import JointEvents, events_from_diagnostics
from sinus_bringup.record.bag_io import inspect_bag, read_messages, read_raw_messages
from sinus_bringup.run.processes import NodeProcess, executable, isolated_domain, ros_environment
from sinus_common import contract
from sinus_common.testing import Listening

INPUTS = [contract.MEASURED_JS.name, contract.SERVO_JF.name]
LISTEN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "actuator_sensor"
    finished_run(
        out,
        *("--scenario", "actuator_sensor", "--controller", "flc", "--observer", "ts_rflo"),
        *("--duration", "3", "--seed", str(SEED)),
    )
    return out


class Listener(Listening):
    """What the diagnosis node publishes: /diagnostics and its per-step estimates."""

    def __init__(self, context: Any) -> None:
        super().__init__(context, "replay_listener")
        self.diagnostics: list[DiagnosticArray] = []
        self.estimates: list[bytes] = []
        self.node.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS.name, self.diagnostics.append, LISTEN_QOS
        )
        self.node.create_subscription(
            JointState,
            contract.FDI_STATE_ESTIMATE.name,
            lambda cdr: self.estimates.append(bytes(cdr)),
            LISTEN_QOS,
            raw=True,
        )

    def hears_the_node(self) -> bool:
        return all(
            self.node.count_publishers(t) > 0
            for t in (contract.DIAGNOSTICS.name, contract.FDI_STATE_ESTIMATE.name)
        )


@pytest.fixture
def domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with isolated_domain() as domain_id:
        yield domain_id


@pytest.fixture
def listener(domain: int) -> Iterator[Listener]:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    made = Listener(ctx)
    yield made
    made.close()
    ctx.try_shutdown()


def recorded_events(run: Path) -> list[JointEvents]:
    diagnostics = read_messages(run / "bag", [contract.DIAGNOSTICS.name])
    return events_from_diagnostics(msg for _topic, _t, msg in diagnostics)


def verdicts(events: list[JointEvents]) -> list[tuple[list[int], int | None, str]]:
    return [(ev.detections, ev.identified_ns, ev.identified_as) for ev in events]


@pytest.mark.parametrize("rate", [0.5, 3.0])
def test_diagnosis_node_alone_reaches_the_recorded_verdicts_from_the_bag(
    recorded_run: Path, rate: float, domain: int, listener: Listener, tmp_path: Path
) -> None:
    bag = recorded_run / "bag"
    steps = inspect_bag(bag).counts[contract.MEASURED_JS.name]
    env = ros_environment(domain)
    node = NodeProcess(
        "diagnosis",
        [
            str(executable("sinus_fdi_observer", "diagnosis_node")),
            *("--ros-args", "-r", "__node:=diagnosis"),
            *("--params-file", str(recorded_run / "params.yaml")),
            *("-p", "use_sim_time:=true", "-p", f"stats_dir:={tmp_path}"),
        ],
        tmp_path / "diagnosis.log",
        env,
    )
    player: subprocess.Popen[str] | None = None
    node.start()
    try:
        assert listener.spin_until(listener.hears_the_node, 60.0), node.log_tail()
        player = subprocess.Popen(
            [
                *(sys.executable, "-m", "sinus_bringup.play", str(bag)),
                *("--rate", str(rate), "--clock", "--topics", *INPUTS),
                "--wait-for-subscribers",  # starts once the node's subscriptions are matched
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert listener.spin_until(lambda: len(listener.estimates) >= steps, 60.0 + 3.0 / rate), (
            f"{len(listener.estimates)} of {steps} steps; {node.log_tail()}"
        )
        out, err = player.communicate(timeout=60)
        assert player.returncode == 0, err
        assert f"played {2 * steps} messages of 2 topics" in out
    finally:
        if player is not None and player.poll() is None:
            player.kill()
            player.communicate()
        node.interrupt()
        node.wait(15.0)

    assert verdicts(events_from_diagnostics(listener.diagnostics)) == verdicts(
        recorded_events(recorded_run)
    )
    deflection = events_from_diagnostics(listener.diagnostics)[2]
    assert deflection.identified_as == "actuator_sensor" and deflection.detections
    recorded_estimates = [
        m.data for m in read_raw_messages(bag, [contract.FDI_STATE_ESTIMATE.name])
    ]
    assert listener.estimates == recorded_estimates  # step for step, bit for bit
