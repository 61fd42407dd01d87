"""The physical ranges the gates check against, from the slave's plant parameters.

What the drives can reach on a given plant (`dynamics.PlantParams`): the bounds every
`sinus_common.gates.InputGate` of the graph is built with.
"""

from __future__ import annotations

import numpy as np

from sinus_common.gates import PhysicalRange
from sinus_robot_sim.dynamics import PlantParams


def drive_speed_limit(p: PlantParams) -> np.ndarray:
    """|joint velocity| [m/s, rad/s] the slave's drives cannot exceed: every motor at its
    peak torque (`torque_limit`), through the transmission and its efficiency, against the
    nominal viscous friction alone (no stop, spring, gravity or Coulomb friction)."""
    joint_torque = np.abs(p.transmission.T * p.efficiency) @ p.torque_limit
    return np.asarray(joint_torque / p.viscous_friction, dtype=float)


def input_range(p: PlantParams) -> PhysicalRange:
    """What /slave/measured_js and /slave/servo_jf can hold on the plant `p`.

    Positions: the joint limits widened by a quarter of each joint's range, room for the
    encoder faults the diagnosis must see (biases, drifts, a +50 % scale error, a stuck
    reading). Velocities: `drive_speed_limit` (4.4 m/s, 1195, 635, 1493 rad/s on the
    shipped plant), not PhysicalRange's default of 50 rad/s: with its drive stuck the
    rotation hub spins up to 137 rad/s before it hits its stop (actuator_rotation), and a
    multisine drives the deflection at 40 rad/s. Efforts: twice the motor torque limit
    (commands saturate at 80 % of it; the torque sensor reads the applied torque plus its
    noise and faults). Over the whole scenario catalogue (19 scenarios, 3 controllers, 10
    seeds, batch engine) no position left the joint range by more than 0.2 % of the
    margin, and velocities and efforts stayed below 12 % and 41 % of their bounds.
    """
    return PhysicalRange.of_slave(
        p.limits.lower, p.limits.upper, p.torque_limit, velocity_max=drive_speed_limit(p)
    )


def estimate_range(p: PlantParams) -> PhysicalRange:
    """What the observer's fault estimates can hold: an actuator-fault estimate within 20
    times the torque limit, an encoder-fault estimate (reading minus true position) within
    one and a half times each joint's range. An estimate is an observer's output, not a
    physical quantity: over the catalogue (19 scenarios x oflc / adaptive x 3 seeds, batch
    engine) the actuator estimates reached 5.7 times the torque limit (rotation, its drive
    stuck) and the encoder estimates 2.5 % of that bound; what is refused is absurd."""
    span = 1.5 * (np.asarray(p.limits.upper, float) - np.asarray(p.limits.lower, float))
    return PhysicalRange(
        position_low=-span,
        position_high=span,
        velocity_max=drive_speed_limit(p),
        effort_max=20.0 * np.asarray(p.torque_limit, dtype=float),
    )
