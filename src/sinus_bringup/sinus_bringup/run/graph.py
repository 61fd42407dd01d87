"""The graph a run starts and what "connected" means for it (plain data, no rclpy)."""

from __future__ import annotations

from sinus_common import contract

# (node name, package, executable), in start order: the recorder first, so it is there
# before anything publishes; the plant starts stepping only when asked.
NODES = (
    ("recorder", "sinus_bringup", "recorder"),
    ("plant", "sinus_robot_sim", "plant_node"),
    ("bridge", "sinus_robot_sim", "bridge_node"),
    ("diagnosis", "sinus_fdi_observer", "diagnosis_node"),
    ("controller", "sinus_ftc_controller", "controller_node"),
    ("master", "sinus_master_input", "master_node"),
)
NODE_NAMES = tuple(name for name, _, _ in NODES)
# Each node's class, for processes that hold several (`compose`): "module:Class".
NODE_CLASSES = {
    "recorder": "sinus_bringup.record.recorder:RecorderNode",
    "plant": "sinus_robot_sim.plant_node:PlantNode",
    "bridge": "sinus_robot_sim.bridge_node:BridgeNode",
    "diagnosis": "sinus_fdi_observer.diagnosis_node:DiagnosisNode",
    "controller": "sinus_ftc_controller.controller_node:ControllerNode",
    "master": "sinus_master_input.master_node:MasterNode",
}
# Process layouts: (process name, its nodes), in start order. The same nodes, names,
# parameters and topics in each; only which nodes share a process (and so one executor
# thread and one DDS participant) differs. The recorder is alone in every layout: it is
# stopped last, once it has recorded everything the others say they published.
LAYOUTS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "per-node": tuple((name, (name,)) for name in NODE_NAMES),
    "composed": (
        ("recorder", ("recorder",)),
        ("slave", ("plant", "bridge")),
        ("control", ("diagnosis", "controller")),
        ("master", ("master",)),
    ),
    "loop": (
        ("recorder", ("recorder",)),
        ("loop", ("plant", "bridge", "diagnosis", "controller")),
        ("master", ("master",)),
    ),
}
DEFAULT_LAYOUT = "per-node"


def process_of(layout: str, node: str) -> tuple[str, tuple[str, ...]]:
    """(process name, its nodes) of the process that holds `node` in `layout`."""
    return next(group for group in LAYOUTS[layout] if node in group[1])


# What "connected" means: per topic, at least this many publishers and subscriptions.
EXPECTED_GRAPH = {
    contract.CLOCK.name: (1, 2),
    contract.MASTER_SETPOINT_JS.name: (1, 2),  # bridge, recorder
    contract.SLAVE_SETPOINT_JS.name: (1, 2),  # bridge -> controller, recorder
    contract.MASTER_SETPOINT_CP.name: (1, 1),
    contract.PLANT_MEASURED_JS.name: (1, 2),
    contract.MEASURED_JS.name: (1, 3),
    contract.SERVO_JF.name: (1, 3),
    contract.PLANT_SERVO_JF.name: (1, 2),
    contract.PLANT_MEASURED_CP.name: (1, 1),
    contract.PLANT_BACKBONE.name: (1, 1),
    contract.DIAGNOSTICS.name: (3, 1),
    contract.FAULT_TRUTH.name: (1, 1),
    contract.FDI_STATE_ESTIMATE.name: (1, 1),
    contract.FDI_SENSOR_FAULT_ESTIMATE.name: (1, 1),
    contract.FDI_RESIDUALS.name: (1, 1),
    contract.FDI_THRESHOLDS.name: (1, 1),
    contract.FTC_GAINS.name: (1, 1),
}


# The loop's inputs (`GraphNode.subscribe_input`): per topic, the node writing it and the
# nodes reading it. In a process holding the writer, a reader reads it in-process
# (`sinus_common.node.link_local`): no DDS subscription of its own.
LOOP_INPUTS: dict[str, tuple[str, tuple[str, ...]]] = {
    contract.PLANT_MEASURED_JS.name: ("plant", ("bridge",)),
    contract.MEASURED_JS.name: ("bridge", ("diagnosis", "controller")),
    contract.SERVO_JF.name: ("controller", ("bridge", "diagnosis", "plant")),
    contract.PLANT_SERVO_JF.name: ("bridge", ("plant",)),
    contract.SLAVE_SETPOINT_JS.name: ("bridge", ("controller",)),
    contract.MASTER_SETPOINT_JS.name: ("master", ("bridge", "controller")),
    contract.FDI_STATE_ESTIMATE.name: ("diagnosis", ("controller",)),
    contract.FDI_SENSOR_FAULT_ESTIMATE.name: ("diagnosis", ("controller",)),
}


def in_process_readers(layout: str, topic: str) -> tuple[str, ...]:
    """The nodes reading `topic` in-process in `layout` (sharing its writer's process)."""
    if topic not in LOOP_INPUTS:
        return ()
    writer, readers = LOOP_INPUTS[topic]
    beside = process_of(layout, writer)[1]
    return tuple(r for r in readers if r in beside)


def expected_graph(
    *, lockstep: bool, observer_based: bool, layout: str = DEFAULT_LAYOUT
) -> dict[str, tuple[int, int]]:
    """EXPECTED_GRAPH for a run in this mode with this kind of controller, less the
    subscriptions that `layout` replaces by in-process delivery (the recorder's stays)."""
    expected = dict(EXPECTED_GRAPH)
    if not lockstep:
        del expected[contract.CLOCK.name]  # real time runs on the system clock
    if observer_based:
        # oflc / adaptive read the estimates: the controller must be matched to them
        # (besides the recorder) before step 0, or it answers step 0 without them.
        for topic in (contract.FDI_STATE_ESTIMATE.name, contract.FDI_SENSOR_FAULT_ESTIMATE.name):
            publishers, subscribers = expected[topic]
            expected[topic] = (publishers, max(subscribers, 2))
    for topic, (publishers, subscribers) in expected.items():
        local = len(in_process_readers(layout, topic))
        expected[topic] = (publishers, max(1, subscribers - local))
    return expected
