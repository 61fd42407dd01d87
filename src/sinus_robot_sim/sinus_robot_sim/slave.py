"""The seeded slave of one run: its true (perturbed) plant and its sensors (pure core).

The plant node and the batch engine (`sinus_bringup.engine`) both build the slave here, so
a seed gives the same true parameters and the same sensor noise in the graph and in
process: one `numpy.random.SeedSequence(seed)` spawns two streams, the first perturbs
the nominal parameters (`dynamics.perturbed`), the second draws the sensor noise
(`plant_noise.SensorNoise`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sinus_robot_sim.dynamics import PlantParams, SlavePlant, load_plant_params, perturbed
from sinus_robot_sim.plant_noise import SensorNoise

if TYPE_CHECKING:
    from sinus_robot_sim.params import PlantConfig

#: The plant node's defaults (parameters initial_position, encoder_noise_std,
#: torque_noise_std, perturbation, substeps), SI units in JOINT_NAMES order.
DEFAULT_INITIAL_POSITION: tuple[float, ...] = (0.002, 0.0, 0.05, 0.9)
DEFAULT_ENCODER_NOISE_STD: tuple[float, ...] = (2.0e-6, 2.0e-4, 2.0e-4, 2.0e-4)
DEFAULT_TORQUE_NOISE_STD: tuple[float, ...] = (1.0e-4, 1.0e-5, 1.0e-5, 1.0e-5)
DEFAULT_PERTURBATION = 0.15
DEFAULT_SUBSTEPS = 10


def default_plant_path() -> Path:
    """The installed share/sinus_robot_sim/config/plant.yaml, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory("sinus_robot_sim")) / "config" / "plant.yaml"
        if installed.is_file():
            return installed
    except (ImportError, LookupError, ValueError):
        pass
    return Path(__file__).resolve().parent.parent / "config" / "plant.yaml"


def default_plant_file() -> str:
    """`default_plant_path` as the string a node parameter holds."""
    return str(default_plant_path())


def step_period_ns(rate_hz: float) -> int:
    """The lock-step period [integer ns] at `rate_hz`: step k is stamped k times this."""
    return round(1e9 / float(rate_hz))


def seeded_slave(
    nominal: PlantParams,
    seed: int,
    *,
    perturbation: float = DEFAULT_PERTURBATION,
    initial_position: npt.ArrayLike = DEFAULT_INITIAL_POSITION,
    encoder_noise_std: npt.ArrayLike = DEFAULT_ENCODER_NOISE_STD,
    torque_noise_std: npt.ArrayLike = DEFAULT_TORQUE_NOISE_STD,
    substeps: int = DEFAULT_SUBSTEPS,
) -> tuple[SlavePlant, SensorNoise]:
    """The true plant (nominal parameters perturbed by up to `perturbation`) and its
    sensors, both drawn from `seed`."""
    param_seq, noise_seq = np.random.SeedSequence(int(seed)).spawn(2)
    true_params = perturbed(nominal, np.random.default_rng(param_seq), float(perturbation))
    plant = SlavePlant(
        true_params, np.asarray(initial_position, dtype=float), substeps=int(substeps)
    )
    noise = SensorNoise(
        np.random.default_rng(noise_seq),
        np.asarray(encoder_noise_std, dtype=float),
        np.asarray(torque_noise_std, dtype=float),
    )
    return plant, noise


def seeded_slave_from(
    config: PlantConfig, nominal: PlantParams | None = None
) -> tuple[SlavePlant, SensorNoise]:
    """`seeded_slave` as the plant node calls it with its parameters `config`; `nominal`
    (None: read from `config.plant_file()`) are the nominal plant parameters.

    Raises ConfigError or OSError for a plant parameter file that cannot be read."""
    if nominal is None:
        nominal = load_plant_params(config.plant_file())
    return seeded_slave(
        nominal,
        config.seed,
        perturbation=config.perturbation,
        initial_position=config.initial_position,
        encoder_noise_std=config.encoder_noise_std,
        torque_noise_std=config.torque_noise_std,
        substeps=config.substeps,
    )
