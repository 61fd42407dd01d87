"""The sensor/actuator bridge between the plant and everything that diagnoses or controls.

Commands go /slave/servo_jf -> /slave/plant/servo_jf, measurements go
/slave/plant/measured_js -> /slave/measured_js. This is the pass-through stage: no faults
are injected yet, messages are relayed unchanged.
"""

from __future__ import annotations

from sensor_msgs.msg import JointState

from sinus_robot_sim import graph
from sinus_robot_sim.node_support import GraphNode, run


class BridgeNode(GraphNode):
    def __init__(self) -> None:
        super().__init__("bridge")
        self.pub_command = self.counted_publisher(graph.PLANT_SERVO_JF, JointState)
        self.pub_measured = self.counted_publisher(graph.MEASURED_JS, JointState)
        self.create_subscription(
            JointState, graph.SERVO_JF.name, self.pub_command, graph.SERVO_JF.qos
        )
        self.create_subscription(
            JointState, graph.PLANT_MEASURED_JS.name, self.pub_measured, graph.PLANT_MEASURED_JS.qos
        )


def main(args: list[str] | None = None) -> None:
    raise SystemExit(run(BridgeNode, args))


if __name__ == "__main__":
    main()
