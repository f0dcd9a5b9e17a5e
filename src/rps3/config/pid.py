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
    """Per-axis PID on rod position with a filtered-velocity derivative and anti-windup."""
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
    """Read and validate ``pid.yaml`` (section ``joint_pid``); ``overrides`` replace single keys."""
    data = read_yaml(path or DEFAULT_PID_YAML)
    section = dict(data.get("joint_pid", {}))
    if overrides:
        section.update(overrides)
    unknown = sorted(set(data) - {"joint_pid"})
    if unknown:
        from .schema import ConfigError
        raise ConfigError(f"{unknown[0]}: unknown section in pid.yaml (known: joint_pid)")
    return load_section(JointPIDConfig, section, "joint_pid")
