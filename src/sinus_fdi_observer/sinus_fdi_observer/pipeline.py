"""Building a diagnosis core from files, pairing measurements with commands, and replay.

The node and the offline replay (benchmarks, re-analysis of bags) share `StepPairer` and
`build_core`, so an observer scored offline on recorded inputs computes exactly what it
would have computed in the graph.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sinus_fdi_observer.diagnosis import DiagnosisCore, DiagnosisStep
from sinus_fdi_observer.model import IdentifiedModel, load_model
from sinus_fdi_observer.observers import OutputCorrector, StateSpaceModel
from sinus_fdi_observer.settings import diagnosis_config
from sinus_robot_sim.dynamics import PlantParams

FloatArray = npt.NDArray[np.float64]

MODELS = ("fuzzy_arx_laguerre", "arx_laguerre", "arx")


def select_model(
    identified: IdentifiedModel, variant: str
) -> tuple[StateSpaceModel, OutputCorrector | None]:
    if variant not in MODELS:
        raise ValueError(f"model '{variant}' is not one of {', '.join(MODELS)}")
    if variant == "arx":
        return identified.arx, None
    if variant == "arx_laguerre":
        return identified.arx_laguerre, None
    return identified.arx_laguerre, identified.fuzzy


def build_core(
    observer: str,
    settings_path: str | os.PathLike[str],
    model_path: str | os.PathLike[str] | None,
    nominal: PlantParams,
    variant: str = "fuzzy_arx_laguerre",
    identified: IdentifiedModel | None = None,
) -> DiagnosisCore:
    config = diagnosis_config(settings_path, observer)
    model: StateSpaceModel | None = None
    corrector: OutputCorrector | None = None
    if observer != "gmo":
        if identified is None:
            if model_path is None:
                raise ValueError("a model file is needed for this observer")
            identified = load_model(model_path)
        model, corrector = select_model(identified, variant)
    return DiagnosisCore(config, model, nominal=nominal, corrector=corrector)


@dataclass(frozen=True)
class Measurement:
    t_ns: int
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray


class StepPairer:
    """Releases each measurement with the command that led to it, in stamp order.

    In lock-step the command that drove the plant to the state stamped t(k) is the one
    stamped t(k-1) (the controller's answer to the previous state); a measurement waits
    for it. The first measurement has no command before it: the torque sensor's reading
    stands in (the torque channel starts at zero). With ``wait=False`` (real time) the
    latest command received so far is used at once.

    A command newer than the awaited one means the awaited one will never come (commands
    arrive in order): a node started late, whose transient-local history of commands
    begins after that of the measurements, or a lost message. Then the latest command
    stamped before stands in (the torque sensor's reading if there is none), as in
    `replay`, so the node goes on instead of waiting for ever.
    """

    def __init__(self, *, wait: bool = True) -> None:
        self.wait = wait
        self.pending: list[Measurement] = []
        self.commands: dict[int, FloatArray] = {}
        self.latest_command: FloatArray | None = None
        self.prev_stamp: int | None = None

    def add_command(self, t_ns: int, effort: FloatArray) -> None:
        self.commands[t_ns] = effort
        self.latest_command = effort

    def add_measurement(self, m: Measurement) -> None:
        self.pending.append(m)

    def ready(self) -> Iterator[tuple[Measurement, FloatArray]]:
        while self.pending:
            m = self.pending[0]
            if self.prev_stamp is None:
                u = m.effort
            elif self.prev_stamp in self.commands:
                u = self.commands[self.prev_stamp]
            elif not self.wait and self.latest_command is not None:
                u = self.latest_command
            elif self.commands and max(self.commands) > self.prev_stamp:
                earlier = [k for k in self.commands if k < self.prev_stamp]
                u = self.commands[max(earlier)] if earlier else m.effort
            else:
                return
            self.pending.pop(0)
            for old in [
                k for k in self.commands if self.prev_stamp is not None and k < self.prev_stamp
            ]:
                del self.commands[old]
            self.prev_stamp = m.t_ns
            yield m, u


def replay(
    core: DiagnosisCore,
    stamps: npt.NDArray[np.int64],
    position: FloatArray,
    velocity: FloatArray,
    effort: FloatArray,
    commands: dict[int, FloatArray],
) -> list[DiagnosisStep]:
    """Run `core` over a recorded run: measurements (T,4) stamped `stamps`, commands by stamp.

    Each measurement is paired as the node pairs it (`StepPairer`): with the command
    stamped at the previous measurement, the torque sensor's reading for the first one.
    A recording can lack that command (a real-time run answers only some states, a
    damaged bag loses some): then the latest command stamped before stands in, as the
    real-time node would have used it, and every measurement is processed.
    """
    by_stamp = np.array(sorted(commands), dtype=np.int64)
    out: list[DiagnosisStep] = []
    for k, t in enumerate(stamps):
        if k == 0:
            u = effort[0]
        else:
            prev = int(stamps[k - 1])
            exact = commands.get(prev)
            if exact is not None:
                u = exact
            else:
                i = int(np.searchsorted(by_stamp, prev, side="right")) - 1
                u = commands[int(by_stamp[i])] if i >= 0 else effort[k]
        out.append(core.step(int(t), position[k], velocity[k], effort[k], u))
    return out
