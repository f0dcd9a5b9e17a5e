"""Configuration of the safety layer (issue 5): watchdog timeouts and measurement limits.

``safety.yaml`` next to this file holds the values and says where each comes from. The limits are
checked against the platform they guard (:func:`check_against_platform`): an envelope that reaches
the transducers' full scale, a minimum supply above the nominal supply, or a frozen-sensor window
too short to be told apart from a live sensor at rest is refused, naming the field and the limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from .schema import ConfigError, load_config, quantity

DEFAULT_SAFETY_YAML = Path(__file__).with_name("safety.yaml")


@dataclass(frozen=True)
class WatchdogConfig:
    """How old an input may get before its consumer stops acting on it (simulation time).

    Attributes
    ----------
    command_timeout : float
        plant/driver: no valid valve command -> valves at null (s; (0, 1]).
    state_timeout : float
        controller: no fresh valid measurement -> command null (s; (0, 1]).
    estimate_timeout : float
        controller: no fresh parameter estimate -> command null (s; (0, 1]).
    trajectory_timeout : float
        controller: no fresh reference sample -> command null (s; (0, 1]).
    """
    command_timeout: float = quantity(unit="s", lo=0.0, hi=1.0, lo_open=True,
                                      doc="plant/driver: no valid valve command -> valves at null")
    state_timeout: float = quantity(unit="s", lo=0.0, hi=1.0, lo_open=True,
                                    doc="controller: no fresh valid measurement -> command null")
    estimate_timeout: float = quantity(unit="s", lo=0.0, hi=1.0, lo_open=True,
                                       doc="controller: no fresh parameter estimate -> command null")
    trajectory_timeout: float = quantity(unit="s", lo=0.0, hi=1.0, lo_open=True,
                                         doc="controller: no fresh reference sample -> command null")


@dataclass(frozen=True)
class MonitorConfig:
    """What a measurement must satisfy for the platform to keep moving (supervisor.MeasurementMonitor).

    Attributes
    ----------
    rod_tolerance : float
        a rod reading beyond half stroke + this is impossible: rejected (m; [0, 0.02]).
    pressure_min : float
        pressure envelope, lower bound (absolute) (Pa; >= 0).
    pressure_max : float
        pressure envelope, upper bound (absolute), below full scale (Pa; > 0).
    supply_min : float
        below this supply the platform stops (Pa; >= 100000).
    frozen_window : float
        bit-identical rod readings for this long = frozen sensor (s; (0, 5]).
    frozen_false_alarm : float
        largest accepted chance that a live sensor at rest repeats itself over the whole window ((0,
        0.001]).
    tracking_error_limit : float
        |x - x_d| of any rod beyond this (latched): stuck valve (m; (0, 0.1]).
    recovery_time : float
        a cleared condition must stay clear this long to resume (s; [0, 10]).
    """
    rod_tolerance: float = quantity(unit="m", lo=0.0, hi=0.02,
                                    doc="a rod reading beyond half stroke + this is impossible: rejected")
    pressure_min: float = quantity(unit="Pa", lo=0.0,
                                   doc="pressure envelope, lower bound (absolute)")
    pressure_max: float = quantity(unit="Pa", lo=0.0, lo_open=True,
                                   doc="pressure envelope, upper bound (absolute), below full scale")
    supply_min: float = quantity(unit="Pa", lo=1e5, doc="below this supply the platform stops")
    frozen_window: float = quantity(unit="s", lo=0.0, hi=5.0, lo_open=True,
                                    doc="bit-identical rod readings for this long = frozen sensor")
    frozen_false_alarm: float = quantity(unit="1", lo=0.0, hi=1e-3, lo_open=True,
                                         doc="largest accepted chance that a live sensor at rest "
                                             "repeats itself over the whole window")
    tracking_error_limit: float = quantity(unit="m", lo=0.0, lo_open=True, hi=0.1,
                                           doc="|x - x_d| of any rod beyond this (latched): stuck valve")
    recovery_time: float = quantity(unit="s", lo=0.0, hi=10.0,
                                    doc="a cleared condition must stay clear this long to resume")

    def validate(self, where: str) -> None:
        """Cross-field checks that the per-field ranges cannot express.

        Parameters
        ----------
        where : str
            Dotted path of this section in its file, for the error message.

        Raises
        ------
        ConfigError
            Naming the field and the limit.
        """
        if self.pressure_max <= self.pressure_min:
            raise ConfigError(f"{where}.pressure_max = {self.pressure_max:g} Pa: must be > "
                              f"pressure_min = {self.pressure_min:g} Pa")


@dataclass(frozen=True)
class ResumeConfig:
    """How the controller rejoins its trajectory after a safe-state hold (supervisor.RejoinReference).

    Attributes
    ----------
    rejoin_time : float
        C3 blend from where the rods stopped back onto the trajectory (s; [0, 30]).
    motion_window : float
        rod samples the rods' velocity and acceleration at the rejoin are fitted to (s; [0.003, 1]).
    motion_time : float
        how long the reference carries on the rods' motion at the rejoin before it turns to the
        trajectory (s; [0.001, 1]).
    """
    rejoin_time: float = quantity(unit="s", lo=0.0, hi=30.0,
                                  doc="C3 blend from where the rods stopped back onto the trajectory")
    motion_window: float = quantity(unit="s", lo=0.003, hi=1.0,
                                    doc="rod samples the rods' velocity and acceleration at the rejoin are fitted to")
    motion_time: float = quantity(unit="s", lo=0.001, hi=1.0,
                                  doc="how long the reference carries on the rods' motion at the rejoin "
                                      "before it turns to the trajectory")


@dataclass(frozen=True)
class ShutoffConfig:
    """When the supply shut-off valve closes besides an e-stop (rps3.safety.SupplyShutoff): a valve
    that does not close.

    Attributes
    ----------
    settle_time : float
        every valve at null this long before a moving rod counts (s; [0.05, 10]).
    motion_at_null : float
        a rod faster than this after settle_time: a valve does not close (m/s; > 0).
    speed_window : float
        the rods' speed is measured over this (s; [0.005, 1]).
    drift_time : float
        a rod faster than motion_at_null one way for this long drifts (a bounce turns sooner) (s;
        [0.01, 10]).
    """
    settle_time: float = quantity(0.5, unit="s", lo=0.05, hi=10.0,
                                  doc="every valve at null this long before a moving rod counts")
    motion_at_null: float = quantity(0.01, unit="m/s", lo=0.0, lo_open=True,
                                     doc="a rod faster than this after settle_time: a valve does not close")
    speed_window: float = quantity(0.05, unit="s", lo=0.005, hi=1.0,
                                   doc="the rods' speed is measured over this")
    drift_time: float = quantity(0.2, unit="s", lo=0.01, hi=10.0,
                                 doc="a rod faster than motion_at_null one way for this long drifts "
                                     "(a bounce turns sooner)")


@dataclass(frozen=True)
class SafetyConfig:
    """SafetyConfig

    Attributes
    ----------
    watchdog : WatchdogConfig
        safety.yaml ``watchdog``.
    monitor : MonitorConfig
        safety.yaml ``monitor``.
    resume : ResumeConfig
        safety.yaml ``resume``.
    shutoff : ShutoffConfig
        safety.yaml ``shutoff``.
    """
    watchdog: WatchdogConfig
    monitor: MonitorConfig
    resume: ResumeConfig
    shutoff: ShutoffConfig = field(default_factory=ShutoffConfig)


def load_safety_config(path: str | Path | None = None, overrides: dict | None = None) -> SafetyConfig:
    """Read and validate ``safety.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    SafetyConfig
        The validated configuration.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    return load_config(SafetyConfig, DEFAULT_SAFETY_YAML, path, overrides)


def repeat_probability(position_noise: float, position_resolution: float) -> float:
    """Largest chance that one reading of a still rod falls in the same quantisation bin as the last.

    A reading is round((x + n) / q) q with n ~ N(0, sigma^2). For a still rod at x the chance of bin
    j is P_j; N readings all alike has probability sum_j P_j^N <= (max_j P_j)^(N-1), and the largest
    P_j is the bin centred on x: erf(q / (2 sqrt(2) sigma)). With no quantisation (q = 0) a noisy
    reading never repeats; with no noise (sigma = 0) a still rod repeats for ever.

    Parameters
    ----------
    position_noise : float
        sigma of the rod sensor (m).
    position_resolution : float
        q, its quantum (m).

    Returns
    -------
    float
        The probability, in [0, 1].
    """
    if position_noise <= 0.0:
        return 1.0
    if position_resolution <= 0.0:
        return 0.0
    return math.erf(position_resolution / (2.0 * math.sqrt(2.0) * position_noise))


def frozen_false_alarm_bound(window_samples: int, position_noise: float,
                             position_resolution: float) -> float:
    """Upper bound on P(a live, still rod gives ``window_samples`` bit-identical readings).

    Parameters
    ----------
    window_samples : int
        Readings in the frozen-sensor window.
    position_noise : float
        sigma of the rod sensor (m).
    position_resolution : float
        q, its quantum (m).

    Returns
    -------
    float
        The bound, in [0, 1].
    """
    return repeat_probability(position_noise, position_resolution) ** max(window_samples - 1, 0)


def check_against_platform(cfg: SafetyConfig, platform) -> None:
    """Refuse limits that contradict the platform they guard (names the field and the limit).

    Parameters
    ----------
    cfg : SafetyConfig
        The safety limits.
    platform : PlatformConfig
        The platform they guard: transducer range, supply, sensor noise, control period.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    mon, sensors, air = cfg.monitor, platform.sensors, platform.air
    dt = platform.simulation.control_period
    if mon.pressure_max >= sensors.pressure_range:
        raise ConfigError(f"monitor.pressure_max = {mon.pressure_max:g} Pa: must be below the "
                          f"transducers' full scale sensors.pressure_range = {sensors.pressure_range:g} Pa "
                          f"(a reading at full scale is a saturated sensor, not a pressure)")
    if mon.supply_min >= air.supply_pressure:
        raise ConfigError(f"monitor.supply_min = {mon.supply_min:g} Pa: must be below the nominal "
                          f"air.supply_pressure = {air.supply_pressure:g} Pa")
    samples = int(round(mon.frozen_window / dt))
    bound = frozen_false_alarm_bound(samples, sensors.position_noise, sensors.position_resolution)
    if bound > mon.frozen_false_alarm:
        p = repeat_probability(sensors.position_noise, sensors.position_resolution)
        need = ("never (a noiseless sensor repeats itself at rest)" if p >= 1.0 else
                f"{(math.log(mon.frozen_false_alarm) / math.log(p) + 1) * dt:.3f} s")
        raise ConfigError(
            f"monitor.frozen_window = {mon.frozen_window:g} s ({samples} samples): a live rod at rest "
            f"repeats its reading that long with probability up to {bound:.2g} > frozen_false_alarm = "
            f"{mon.frozen_false_alarm:g} (sensors.position_noise = {sensors.position_noise:g} m, "
            f"position_resolution = {sensors.position_resolution:g} m); the window must be at least {need}")
    for name in ("command_timeout", "state_timeout", "estimate_timeout", "trajectory_timeout"):
        timeout = getattr(cfg.watchdog, name)
        if timeout < dt:
            raise ConfigError(f"watchdog.{name} = {timeout:g} s: must be at least one control period "
                              f"({dt:g} s), or every sample would look stale")
