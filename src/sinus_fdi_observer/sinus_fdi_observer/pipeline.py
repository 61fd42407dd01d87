"""Building a diagnosis core from files, pairing measurements with commands, and replay.

The node, the offline replay (benchmarks, re-analysis of bags) and the batch engine share
`build_core` and one pairing rule (`paired_command`, applied by `StepPairer` in the node
and the engine, by `replay` offline), so an observer scored offline on recorded inputs
computes exactly what it would have computed in the graph.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_fdi_observer.diagnosis import DiagnosisCore, DiagnosisStep
from sinus_fdi_observer.model import IdentifiedModel, load_model
from sinus_fdi_observer.observers import OutputCorrector, StateSpaceModel
from sinus_fdi_observer.plugins import needs_model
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
    observer_params: Any = None,
) -> DiagnosisCore:
    """The diagnosis core of `observer` (a built-in or an installed plug-in, with its
    checked parameter struct `observer_params`) on the settings and model files; the
    model is read only for observers that run on it (`plugins.needs_model`)."""
    config = diagnosis_config(settings_path, observer)
    model: StateSpaceModel | None = None
    corrector: OutputCorrector | None = None
    if needs_model(observer):
        if identified is None:
            if model_path is None:
                raise ValueError("a model file is needed for this observer")
            identified = load_model(model_path)
        model, corrector = select_model(identified, variant)
    return DiagnosisCore(
        config, model, nominal=nominal, corrector=corrector, observer_params=observer_params
    )


@dataclass(frozen=True)
class Measurement:
    t_ns: int
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray


def paired_command(
    prev_stamp: int | None,
    effort: FloatArray,
    commands: Mapping[int, FloatArray],
    latest_before: Callable[[int], int | None],
) -> FloatArray:
    """The command that led to a measurement: the pairing rule of the node (`StepPairer`),
    the offline replay (`replay`) and the batch engine (through `StepPairer`).

    In lock-step the command that drove the plant to the state stamped t(k) is the one
    stamped t(k-1) = `prev_stamp` (the controller's answer to the previous state). The
    first measurement (`prev_stamp` None) has no command before it: its own torque
    sensor reading `effort` stands in (the torque channel starts at zero). Without the
    command stamped `prev_stamp` in `commands`, the latest one stamped before it stands
    in (`latest_before(prev_stamp)`: its stamp, None if there is none), else `effort`.
    """
    if prev_stamp is None:
        return effort
    exact = commands.get(prev_stamp)
    if exact is not None:
        return exact
    earlier = latest_before(prev_stamp)
    return effort if earlier is None else commands[earlier]


class StepPairer:
    """Releases each measurement with the command that led to it (`paired_command`), in
    stamp order.

    A measurement waits for the command stamped at the one before it (lock-step). With
    ``wait=False`` (real time) the latest command received so far is used at once
    instead.

    A command newer than the awaited one means the awaited one will never come (commands
    arrive in order): a node started late, whose transient-local history of commands
    begins after that of the measurements, or a lost message. Then the latest command
    stamped before stands in (the torque sensor's reading if there is none), as in
    `replay`, so the node goes on instead of waiting for ever. Commands stamped before
    the previous measurement's predecessor are forgotten.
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

    def _latest_before(self, t_ns: int) -> int | None:
        return max((k for k in self.commands if k < t_ns), default=None)

    def _command_for(self, m: Measurement) -> FloatArray | None:
        """The command to pair `m` with now, None to wait for it."""
        prev = self.prev_stamp
        if prev is not None and prev not in self.commands:
            if not self.wait and self.latest_command is not None:
                return self.latest_command  # real time: the latest so far
            if not (self.commands and max(self.commands) > prev):
                return None  # the awaited command may still come
        return paired_command(prev, m.effort, self.commands, self._latest_before)

    def ready(self) -> Iterator[tuple[Measurement, FloatArray]]:
        while self.pending:
            m = self.pending[0]
            u = self._command_for(m)
            if u is None:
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

    Each measurement is paired as the node pairs it (`paired_command`): with the command
    stamped at the previous measurement, the torque sensor's reading for the first one.
    A recording can lack that command (a real-time run answers only some states, a
    damaged bag loses some): then the latest command stamped before stands in, as the
    real-time node would have used it, and every measurement is processed.
    """
    by_stamp = np.array(sorted(commands), dtype=np.int64)

    def latest_before(t_ns: int) -> int | None:
        i = int(np.searchsorted(by_stamp, t_ns, side="right")) - 1
        return int(by_stamp[i]) if i >= 0 else None

    out: list[DiagnosisStep] = []
    for k, t in enumerate(stamps):
        prev = None if k == 0 else int(stamps[k - 1])
        u = paired_command(prev, effort[k], commands, latest_before)
        out.append(core.step(int(t), position[k], velocity[k], effort[k], u))
    return out
