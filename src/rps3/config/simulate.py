"""Configuration of ``rps3 simulate`` (``simulate.yaml``): the demo trajectory and open-loop command."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import ConfigError, load_section, quantity, read_yaml

DEFAULT_SIMULATE_YAML = Path(__file__).with_name("simulate.yaml")


@dataclass(frozen=True)
class DemoConfig:
    """posture_d(t) = s(t) * amplitude * sin(2 pi frequency t), s a smoothstep over ramp_time.

    Attributes
    ----------
    amplitude : tuple of float
        roll rad, pitch rad, heave m ([-1, 1]).
    frequency : tuple of float
        Frequency per axis (Hz; [0, 5]).
    ramp_time : float
        Ramp time of the smoothstep (s; [0, 60]).
    open_loop_voltage : float
        Voltage held on every valve in open loop (V; [0, 10]).
    """
    amplitude: tuple[float, ...] = quantity(unit="1", lo=-1.0, hi=1.0, doc="roll rad, pitch rad, heave m")
    frequency: tuple[float, ...] = quantity(unit="Hz", lo=0.0, hi=5.0)
    ramp_time: float = quantity(unit="s", lo=0.0, hi=60.0)
    open_loop_voltage: float = quantity(unit="V", lo=0.0, hi=10.0)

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
        for name in ("amplitude", "frequency"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (roll, pitch, heave)")


def load_demo_config(path: str | Path | None = None) -> DemoConfig:
    """Read and validate ``simulate.yaml`` (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A YAML file in the same format.

    Returns
    -------
    DemoConfig
        Its ``demo`` section.
    """
    data = read_yaml(path or DEFAULT_SIMULATE_YAML)
    unknown = sorted(set(data) - {"demo"})
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section in simulate.yaml (known: demo)")
    return load_section(DemoConfig, data.get("demo", {}), "demo")
