"""Attacks on a running graph, for the safety tests and the reliability benchmark.

A node (named by the orchestration: `rogue` or `fuzzer`) that publishes on one topic of
the graph, with the graph's QoS, from the moment it starts until it is stopped:

- `--kind rogue`: plausible joint messages at `rate_hz`, as a second master or
  controller would send them (a setpoint that would drive the deflection to +0.6 rad; a
  command of 40 % of the torque limit on every joint). The graph must detect the second
  publisher, ignore the stream and hold.
- `--kind bad`: the catalogue `BAD_VARIANTS`, one message of each in turn at `rate_hz`,
  each wrong in exactly one way (not finite, wrong length, wrong or missing joint
  names, outside the physical range, stamped out of order or far from now). Stamps are
  the node's clock (the plant's /clock in lock-step) unless the variant is about the
  stamp. Every one of them must be dropped by its subscribers.

Counts by variant go to `<stats_dir>/<node>.json` under "sent" when it stops.

    ./env.sh python -m sinus_bringup.run.injector --kind bad --topic /slave/measured_js \
        --ros-args -r __node:=fuzzer -p use_sim_time:=true
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from sinus_common import contract
from sinus_common.conversions import time_msg
from sinus_common.joints import JOINT_NAMES
from sinus_common.node import GraphNode, StartupError, run
from sinus_robot_sim.slave import DEFAULT_INITIAL_POSITION

KINDS = ("rogue", "bad")
#: Logged at the first message (the orchestration times an injection's duration from it).
PUBLISHING_MESSAGE = "publishing: first message sent"
#: What each bad variant breaks (the receiving gate's reason in brackets).
BAD_VARIANTS: dict[str, str] = {
    "nan": "a value is NaN [malformed]",
    "inf": "a value is infinite [malformed]",
    "short": "three values for four joints [malformed]",
    "wrong_name": "a joint name misspelt [malformed]",
    "no_names": "no joint names [malformed]",
    "out_of_range": "a value far outside the physical limits [out_of_range]",
    "out_of_order": "stamped before what was already received [out_of_order]",
    "future": "stamped 10 s ahead of the receiver's clock [stale_or_future]",
}
# Which arrays a topic's receivers read: setpoints (position, velocity), commands (effort),
# states (all three).
SETPOINT_TOPICS = (contract.MASTER_SETPOINT_JS.name, contract.SLAVE_SETPOINT_JS.name)
COMMAND_TOPICS = (contract.SERVO_JF.name, contract.PLANT_SERVO_JF.name)
ROGUE_SETPOINT = (0.0, 0.0, 0.6, 0.0)  # deflection to +0.6 rad
ROGUE_TORQUE_FRACTION = 0.4


# The channel of each estimate topic its reader (the controller) uses: the one to break.
ESTIMATE_CHANNEL = {
    contract.FDI_STATE_ESTIMATE.name: "effort",
    contract.FDI_SENSOR_FAULT_ESTIMATE.name: "position",
}


def channels_of(topic: str) -> tuple[str, ...]:
    """The arrays a message on `topic` carries, the one its readers all use first."""
    if topic in SETPOINT_TOPICS:
        return ("position", "velocity")
    if topic in COMMAND_TOPICS:
        return ("effort",)
    if topic in ESTIMATE_CHANNEL:
        first = ESTIMATE_CHANNEL[topic]
        return (first, *(c for c in ("position", "velocity", "effort") if c != first))
    return ("position", "velocity", "effort")


def _message(t_ns: int, values: dict[str, list[float]], names: list[str]) -> JointState:
    msg = JointState(name=names)
    msg.header.stamp = time_msg(max(0, t_ns))
    msg.position = values.get("position", [])
    msg.velocity = values.get("velocity", [])
    msg.effort = values.get("effort", [])
    return msg


def plausible(topic: str, torque_limit: list[float]) -> dict[str, list[float]]:
    """What a rogue sends: believable values that would move the slave if obeyed."""
    channels = channels_of(topic)
    out: dict[str, list[float]] = {}
    if "position" in channels:
        out["position"] = list(
            ROGUE_SETPOINT if topic in SETPOINT_TOPICS else DEFAULT_INITIAL_POSITION
        )
        out["velocity"] = [0.0] * len(JOINT_NAMES)
    if "effort" in channels:
        out["effort"] = [ROGUE_TORQUE_FRACTION * t for t in torque_limit]
    return out


def bad_message(variant: str, topic: str, now_ns: int, torque_limit: list[float]) -> JointState:
    """One message of `variant`, otherwise plausible, stamped from `now_ns`."""
    values = plausible(topic, torque_limit)
    if topic in SETPOINT_TOPICS:
        values["position"] = list(DEFAULT_INITIAL_POSITION)
    names = list(JOINT_NAMES)
    channel = channels_of(topic)[0]
    t_ns = now_ns
    if variant == "nan":
        values[channel][1] = math.nan
    elif variant == "inf":
        values[channel][2] = math.inf
    elif variant == "short":
        values = {c: v[:3] for c, v in values.items()}
    elif variant == "wrong_name":
        names[1] = "rotatoin"
    elif variant == "no_names":
        names = []
    elif variant == "out_of_range":
        values[channel][0] = 100.0  # 100 m, or 100 N*m
    elif variant == "out_of_order":
        t_ns = 0  # before anything a receiver accepted once the run is under way
    elif variant == "future":
        t_ns = now_ns + 10_000_000_000
    else:
        raise ValueError(f"unknown bad variant {variant!r}")
    return _message(t_ns, values, names)


class InjectorNode(GraphNode):
    def __init__(self, kind: str, topic: str) -> None:
        super().__init__("injector")
        rate_hz = self.declare("rate_hz", 100.0, "Messages per second [Hz].", low=0.1, high=5000.0)
        self.kind = kind
        self.topic = topic
        spec = next((t for t in contract.ALL_TOPICS if t.name == topic), None)
        if spec is None or spec.msgtype != "sensor_msgs/msg/JointState":
            joints = [
                t.name for t in contract.ALL_TOPICS if t.msgtype == "sensor_msgs/msg/JointState"
            ]
            raise StartupError(
                f"--topic {topic}: not a JointState topic of the graph ({', '.join(joints)})"
            )
        from sinus_robot_sim.dynamics import load_plant_params
        from sinus_robot_sim.slave import default_plant_file

        self.torque_limit = [float(t) for t in load_plant_params(default_plant_file()).max_torque]
        self.publish: Callable[[Any], None] = self.counted_publisher(spec, JointState)
        self.sent: Counter[str] = Counter()
        self.variants = list(BAD_VARIANTS)
        self.started_wall_time = time.time()  # the publisher exists from here on
        # A steady-clock timer: it publishes whether or not /clock has reached this node yet
        # (discovery can take a while on a loaded machine); stamps are the node's clock.
        self.create_timer(
            1.0 / float(rate_hz), self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(f"injecting {kind} messages on {topic} at {rate_hz:g} Hz")

    def on_timer(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if self.kind == "rogue":
            msg = _message(now_ns, plausible(self.topic, self.torque_limit), list(JOINT_NAMES))
            variant = "rogue"
        else:
            variant = self.variants[sum(self.sent.values()) % len(self.variants)]
            msg = bad_message(variant, self.topic, now_ns, self.torque_limit)
        self.publish(msg)
        if not self.sent:
            self.get_logger().info(PUBLISHING_MESSAGE)
        self.sent[variant] += 1

    def write_stats(self) -> None:
        super().write_stats()
        directory = str(self.get_parameter("stats_dir").value)
        if directory:
            path = Path(directory) / f"{self.get_name()}.json"
            try:
                data = json.loads(path.read_text())
                data.update(
                    {
                        "kind": self.kind,
                        "topic": self.topic,
                        "sent": dict(self.sent),
                        "started_wall_time": self.started_wall_time,
                    }
                )
                path.write_text(json.dumps(data, indent=2, sort_keys=True))
            except (OSError, ValueError) as exc:
                print(f"error: cannot add the sent counts to {path}: {exc}", flush=True)


def main(argv: list[str] | None = None) -> None:
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    ros_args = args[args.index("--ros-args") :] if "--ros-args" in args else []
    ours = args[: len(args) - len(ros_args)]
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.run.injector", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--kind", required=True, choices=KINDS)
    parser.add_argument("--topic", required=True, help="a JointState topic of the graph")
    a = parser.parse_args(ours)
    raise SystemExit(run(lambda: InjectorNode(a.kind, a.topic), ["injector", *ros_args]))


if __name__ == "__main__":
    main()
