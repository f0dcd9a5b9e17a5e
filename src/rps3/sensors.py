"""Sensors of the simulated platform: rod position and chamber/supply pressures (velocity is not measured).

Each reading is the true value plus Gaussian noise, quantised to the sensor's resolution and clipped to
its range (pressures: 0 to the transducer's full scale, absolute). The noise comes from a seeded
``numpy.random.Generator``, drawn in blocks of fixed size, so a run is a pure function of its seed.
The per-reading arithmetic is a small numba kernel: done with NumPy it cost a quarter of the plant's
step budget.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config.platform import SensorConfig

_BLOCK = 1024          # readings of noise drawn at once
_CHANNELS = 10         # 3 rods, 3 chambers a, 3 chambers b, supply


@njit(cache=True, error_model="numpy")
def quantise(value: float, resolution: float) -> float:
    """Round to the nearest multiple of ``resolution`` (unchanged when resolution is 0).

    Parameters
    ----------
    value : float
        The reading (any unit).
    resolution : float
        The quantum, same unit.

    Returns
    -------
    float
        The quantised reading.
    """
    if resolution <= 0.0:
        return value
    return math.floor(value / resolution + 0.5) * resolution


@njit(cache=True, error_model="numpy")
def _sense(rods, pressure_a, pressure_b, supply, noise, params, out):
    position_noise, position_resolution, pressure_noise, pressure_resolution, full_scale = (
        params[0], params[1], params[2], params[3], params[4])
    for i in range(3):
        out[i] = quantise(rods[i] + position_noise * noise[i], position_resolution)
    for i in range(7):
        if i < 3:
            true = pressure_a[i]
        elif i < 6:
            true = pressure_b[i - 3]
        else:
            true = supply
        reading = quantise(true + pressure_noise * noise[3 + i], pressure_resolution)
        out[3 + i] = min(max(reading, 0.0), full_scale)


class Sensors:
    """Noise, quantisation and saturation of the platform's transducers (config ``sensors``).

    Parameters
    ----------
    cfg : SensorConfig
        platform.yaml ``sensors``: resolutions, noise levels, pressure range.
    seed : int
        Seed of the noise generator: a run is a pure function of it.
    """

    def __init__(self, cfg: SensorConfig, seed: int):
        self._rng = np.random.default_rng(seed)
        self._params = np.array([cfg.position_noise, cfg.position_resolution, cfg.pressure_noise,
                                 cfg.pressure_resolution, cfg.pressure_range])
        self._noise = np.empty((_BLOCK, _CHANNELS))
        self._row = _BLOCK

    def read(self, rod_position, pressure_a, pressure_b, supply_pressure):
        """One reading of every transducer.

        Parameters
        ----------
        rod_position : array_like, shape (3,)
            True rod positions (m).
        pressure_a, pressure_b : array_like, shape (3,)
            True chamber pressures (Pa, absolute).
        supply_pressure : float
            True supply pressure (Pa, absolute).

        Returns
        -------
        rod_position : ndarray, shape (3,)
            Measured rods (m).
        pressure_a, pressure_b : ndarray, shape (3,)
            Measured chamber pressures (Pa), within 0 and the transducer range.
        supply_pressure : float
            Measured supply pressure (Pa).
        """
        if self._row == _BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._row = 0
        out = np.empty(_CHANNELS)
        _sense(rod_position, pressure_a, pressure_b, float(supply_pressure), self._noise[self._row],
               self._params, out)
        self._row += 1
        return out[0:3], out[3:6], out[6:9], float(out[9])
