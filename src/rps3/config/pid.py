"""Configuration of the joint-space PID baseline (``pid.yaml``, section ``joint_pid``).

Gains are in volts of valve command per metre of rod-position error (and per m/s, per m s); the
schema's unit table has no V/m, so they are declared dimensionless and their unit is in ``doc``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import load_section, quantity, read_yaml

DEFAULT_PID_YAML = Path(__file__).with_name("pid.yaml")


@dataclass(frozen=True)
class JointPIDConfig:
    """Per-axis PID on rod position with a filtered-velocity derivative and anti-windup.

    Attributes
    ----------
    proportional : float
        K_p in V/m ([0, 100000]).
    integral : float
        K_i in V/(m s) ([0, 1e+06]).
    derivative : float
        K_d in V s/m ([0, 1000]).
    velocity_feedforward : float
        K_ff in V s/m, times the desired rod velocity ([0, 1000]).
    velocity_cutoff : float
        first-order low-pass of the differenced position (Hz; (0.1, 500]).
    integral_limit : float
        |K_i * integral| <= this (V; [0, 10]).
    dead_zone_compensation : float
        added with the sign of the PID output (V; [0, 2]).
    compensation_width : float
        tanh width of that sign (V; (0, 1]).
    pressure_feedback : float
        K_pL in V/bar, times the high-passed load pressure p_L ([0, 100]).
    pressure_highpass : float
        corner of the first-order high pass on p_L (Hz; [0.01, 50]).
    position_only_proportional : float
        K_p in V/m when no pressures are given ([0, 100000]).
    """
    proportional: float = quantity(unit="1", lo=0.0, hi=1e5, doc="K_p in V/m")
    integral: float = quantity(unit="1", lo=0.0, hi=1e6, doc="K_i in V/(m s)")
    derivative: float = quantity(unit="1", lo=0.0, hi=1e3, doc="K_d in V s/m")
    velocity_feedforward: float = quantity(unit="1", lo=0.0, hi=1e3,
                                           doc="K_ff in V s/m, times the desired rod velocity")
    velocity_cutoff: float = quantity(unit="Hz", lo=0.1, hi=500.0, lo_open=True,
                                      doc="first-order low-pass of the differenced position")
    integral_limit: float = quantity(unit="V", lo=0.0, hi=10.0, doc="|K_i * integral| <= this")
    dead_zone_compensation: float = quantity(0.0, unit="V", lo=0.0, hi=2.0,
                                             doc="added with the sign of the PID output")
    compensation_width: float = quantity(0.03, unit="V", lo=0.0, hi=1.0, lo_open=True,
                                         doc="tanh width of that sign")
    pressure_feedback: float = quantity(0.0, unit="1", lo=0.0, hi=100.0,
                                        doc="K_pL in V/bar, times the high-passed load pressure p_L")
    pressure_highpass: float = quantity(0.5, unit="Hz", lo=0.01, hi=50.0,
                                        doc="corner of the first-order high pass on p_L")
    position_only_proportional: float = quantity(20.0, unit="1", lo=0.0, hi=1e5,
                                                 doc="K_p in V/m when no pressures are given")


def load_pid_config(path: str | Path | None = None, overrides: dict | None = None) -> JointPIDConfig:
    """Read and validate ``pid.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.
    overrides : dict, optional
        A nested mapping merged over the file (scenarios, tests, node parameters).

    Returns
    -------
    JointPIDConfig
        The validated configuration.

    Raises
    ------
    ConfigError
        Naming the field and the limit.
    """
    data = read_yaml(path or DEFAULT_PID_YAML)
    section = dict(data.get("joint_pid", {}))
    if overrides:
        section.update(overrides)
    unknown = sorted(set(data) - {"joint_pid"})
    if unknown:
        from .schema import ConfigError
        raise ConfigError(f"{unknown[0]}: unknown section in pid.yaml (known: joint_pid)")
    return load_section(JointPIDConfig, section, "joint_pid")
