"""The scoring reads the joints' faults from /fault/truth as the bridge publishes it, and
passes over the master link's status (`fault truth: master link`)."""

from __future__ import annotations

from sinus_bringup.analysis import fdi_score
from sinus_robot_sim.bridge_core import BridgeCore
from sinus_robot_sim.bridge_messages import truth_array
from sinus_robot_sim.faults import FaultSpec
from sinus_robot_sim.link import LinkFault
from sinus_robot_sim.params import BridgeConfig

DT = 2_000_000  # 500 Hz lock-step stamps [ns]


def test_the_link_truth_is_an_extra_status_the_scoring_ignores() -> None:
    core = BridgeCore(
        BridgeConfig(),
        lockstep=True,
        physical=None,
        faults=(FaultSpec(0, "actuator_bias", "rotation", 0.014, magnitude=0.001),),
        link_faults=(LinkFault(0, "drop", 0.01, end_s=0.02, probability=0.5),),
        adopt_after_ns=1,
        clear_after_ns=1,
    )
    arrays = []
    for k in range(15):
        due = core.truth(k * DT)
        if due is not None:
            arrays.append(truth_array(k * DT, *due))
    assert [a.status[-1].name for a in arrays] == ["fault truth: master link"] * 4
    faults = fdi_score.truth_from_messages(arrays)
    assert [(f.kind, f.joint, f.intervals) for f in faults] == [
        ("actuator_bias", 1, [(7 * DT, None)])
    ]
