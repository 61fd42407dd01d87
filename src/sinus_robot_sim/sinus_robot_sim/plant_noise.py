"""Seeded sensor noise of the slave: encoders and joint torque sensors."""

from __future__ import annotations

import numpy as np


class SensorNoise:
    """Adds zero-mean Gaussian noise to position, velocity and torque readings.

    Velocity is what a real drive gives: the encoder's finite difference is noisier than
    the position by about sqrt(2)/dt, but drives filter it, so its noise is modelled as
    `velocity_noise_factor` times the encoder noise per second.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        encoder_std: np.ndarray,
        torque_std: np.ndarray,
        *,
        velocity_noise_factor: float = 20.0,
    ) -> None:
        self._rng = rng
        self._encoder_std = np.asarray(encoder_std, dtype=float)
        self._velocity_std = self._encoder_std * velocity_noise_factor
        self._torque_std = np.asarray(torque_std, dtype=float)

    def measure(
        self, q: np.ndarray, qd: np.ndarray, torque: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy (position, velocity, joint torque), each (4,)."""
        noise = self._rng.standard_normal((3, q.shape[0]))
        return (
            q + noise[0] * self._encoder_std,
            qd + noise[1] * self._velocity_std,
            torque + noise[2] * self._torque_std,
        )
