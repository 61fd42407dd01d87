"""A plain Luenberger fault observer on eq. 3's nominal model, as a plug-in.

Per joint the state is the position, the velocity and an actuator fault torque delta
(motor N*m, applied minus commanded) modelled as constant:

    q'     = v                                  + l1 e
    v'     = I(y)^-1 (F_c(y) (u + delta) - N - G) + l2 e
    delta' =                                      l3 e,      e = y - q_hat

with the encoder reading y as the only output. The gains put the three poles of each
joint's linearised error dynamics at -w (w = 2 pi bandwidth_hz): l1 = 3 w, l2 = 3 w^2,
l3 = w^3 / b with b = (I^-1 F_c)_jj, the joint's acceleration per motor N*m at the
current reading. Explicit Euler at the period dt (w dt = 0.1 at 8 Hz and 500 Hz).

It satisfies `sinus_fdi_observer.plugins.ObserverBank`; `settings` is its section of
the diagnosis settings (threshold minimums from healthy runs of the batch engine, see
the README), used unless the settings file has an ``observers.luenberger`` section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sinus_common.params import param
from sinus_fdi_observer.observers import ObserverOutput
from sinus_fdi_observer.plugins import ObserverContext
from sinus_robot_sim.dynamics import dynamics_terms


@dataclass(frozen=True)
class LuenbergerParams:
    bandwidth_hz: float = param(
        8.0,
        "Observer bandwidth: all three poles of each joint at -2 pi f [Hz].",
        low=0.1,
        high=40.0,
    )


class LuenbergerObserver:
    """The `ObserverBank` of four decoupled third-order Luenberger observers."""

    Params = LuenbergerParams
    needs_model = False  # the nominal physical model only, not the identified one
    # Threshold minimums: 2 x the largest healthy magnitude per channel over normal runs
    # (20 s, FLC, batch engine) on seeds 100-104, the rule `make calibrate` applies to
    # the built-ins (`analysis.calibrate_fdi.peaks`, blind pass).
    settings: ClassVar[dict[str, list[float]]] = {
        "encoder_std": [2.0e-06, 0.0002, 0.0002, 0.0002],
        "model_std": [2.0e-06, 0.0002, 0.0002, 0.0002],
        "fault_rate": [0.08, 0.04, 0.02, 0.02],
        "position_threshold": [5.168e-05, 0.0108, 0.003455, 0.004124],
        "sensor_threshold": [6.177e-05, 0.01035, 0.004164, 0.00423],
        "fault_threshold": [0.0004754, 0.00011, 0.0001397, 3.127e-05],
    }

    def __init__(self, context: ObserverContext, params: LuenbergerParams) -> None:
        if context.nominal is None:
            raise ValueError("needs the nominal plant parameters")
        self.nominal = context.nominal
        self.dt = float(context.dt)
        self.w = 2.0 * math.pi * params.bandwidth_hz
        self.q = np.zeros(4)
        self.v = np.zeros(4)
        self.fault = np.zeros(4)

    def start(self, y0: np.ndarray, v0: np.ndarray, u0: np.ndarray) -> None:
        self.q = np.array(y0, dtype=float)
        self.v = np.array(v0, dtype=float)
        self.fault = np.zeros(4)

    def step(
        self,
        y: np.ndarray,
        v: np.ndarray,
        u: np.ndarray,
        torque_z: np.ndarray,
        torque_raw_z: np.ndarray | None = None,
    ) -> ObserverOutput:
        w, dt = self.w, self.dt
        inertia, velocity_terms, gravity, fc = dynamics_terms(y, self.v, self.nominal)
        drive = fc @ (u + self.fault) - velocity_terms - gravity
        accel = np.linalg.solve(inertia, drive)
        gain = np.diag(np.linalg.solve(inertia, fc))  # joint acceleration per motor N*m
        e = y - self.q
        q_next = self.q + dt * (self.v + 3.0 * w * e)
        v_next = self.v + dt * (accel + 3.0 * w * w * e)
        fault_next = self.fault + dt * (w**3 / gain) * e
        self.q, self.v, self.fault = q_next, v_next, fault_next
        return ObserverOutput(e, q_next.copy(), v_next.copy(), fault_next.copy())
