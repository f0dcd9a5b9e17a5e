"""Configuration of ``rps3 simulate`` (``simulate.yaml``): the demo trajectory and open-loop command."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import ConfigError, load_section, quantity, read_yaml

DEFAULT_SIMULATE_YAML = Path(__file__).with_name("simulate.yaml")


@dataclass(frozen=True)
class DemoConfig:
    """posture_d(t) = s(t) * amplitude * sin(2 pi frequency t), s a smoothstep over ramp_time."""
    amplitude: tuple[float, ...] = quantity(unit="1", lo=-1.0, hi=1.0, doc="roll rad, pitch rad, heave m")
    frequency: tuple[float, ...] = quantity(unit="Hz", lo=0.0, hi=5.0)
    ramp_time: float = quantity(unit="s", lo=0.0, hi=60.0)
    open_loop_voltage: float = quantity(unit="V", lo=0.0, hi=10.0)

    def validate(self, where: str) -> None:
        for name in ("amplitude", "frequency"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (roll, pitch, heave)")


def load_demo_config(path: str | Path | None = None) -> DemoConfig:
    data = read_yaml(path or DEFAULT_SIMULATE_YAML)
    unknown = sorted(set(data) - {"demo"})
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section in simulate.yaml (known: demo)")
    return load_section(DemoConfig, data.get("demo", {}), "demo")
