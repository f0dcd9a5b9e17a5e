"""Configuration of a Monte Carlo campaign over plants (``montecarlo.yaml``, issue 15).

The envelope is where the simulated plants' truth is drawn from: each range is ``[low, high]``,
drawn uniformly and independently (per valve or per cylinder where the field says so). Only the
plant's truth is perturbed (``valve_plant``, ``friction_plant``, ``simulation.command_delay``,
``plant_truth``, the carried load); what a controller is told (``valve``, ``cylinder``, ``air``,
``sensors``, the told load) stays as ``platform.yaml`` has it. ``limits`` says what counts as a
limit cycle, ``targets`` the issue's acceptance figures (relative to the trajectory's amplitude,
the paper's definition); a campaign reports against them, it does not tune anything to them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .schema import ConfigError, load_config, quantity

DEFAULT_MONTECARLO_YAML = Path(__file__).with_name("montecarlo.yaml")

# (field, what is drawn) for the [low, high] ranges, in the order the sampler draws them
RANGES = ("valve_null_offset", "valve_dead_zone", "valve_area_scale", "valve_area_exponent",
          "spool_frequency", "friction_scale", "supply_pressure", "dead_volume_scale",
          "cylinder_area_scale", "sensor_noise_scale", "command_delay", "occupant_mass")


@dataclass(frozen=True)
class EnvelopeConfig:
    """The plants' truth, as ranges [low, high] drawn uniformly."""
    valve_null_offset: tuple[float, ...] = quantity(unit="V", lo=-2.0, hi=2.0,
                                                    doc="per valve, added to the told valve.null_voltage")
    valve_dead_zone: tuple[float, ...] = quantity(unit="V", lo=0.0, hi=2.0, doc="per valve, half width")
    valve_area_scale: tuple[float, ...] = quantity(unit="1", lo=0.1, hi=3.0,
                                                   doc="per valve, x the told valve.max_area")
    valve_area_exponent: tuple[float, ...] = quantity(unit="1", lo=0.5, hi=3.0,
                                                      doc="area-curve exponent, all valves")
    spool_frequency: tuple[float, ...] = quantity(unit="Hz", lo=1.0, hi=2000.0,
                                                  doc="spool natural frequency, all valves")
    friction_scale: tuple[float, ...] = quantity(unit="1", lo=0.0, hi=20.0,
                                                 doc="per cylinder, x friction_plant's Coulomb, "
                                                     "static and viscous forces")
    supply_pressure: tuple[float, ...] = quantity(unit="Pa", lo=1.5e5, hi=1.2e6, doc="absolute")
    dead_volume_scale: tuple[float, ...] = quantity(unit="1", lo=0.1, hi=10.0,
                                                    doc="x the told cylinder.dead_volume")
    cylinder_area_scale: tuple[float, ...] = quantity(unit="1", lo=0.5, hi=1.5,
                                                      doc="x the told bore and annulus areas")
    sensor_noise_scale: tuple[float, ...] = quantity(unit="1", lo=0.0, hi=20.0,
                                                     doc="x sensors' rod and pressure noise")
    command_delay: tuple[float, ...] = quantity(unit="s", lo=0.0, hi=0.02,
                                                doc="drawn on the plant's substep grid (0.1 ms)")
    occupant_mass: tuple[float, ...] = quantity(unit="kg", lo=0.0, hi=300.0,
                                                doc="the untold occupant (seat + person)")
    occupant_com_low: tuple[float, ...] = quantity(unit="m", lo=-1.0, hi=1.0,
                                                   doc="box of the occupant's centre of mass in "
                                                       "O_B: lower corner x y z")
    occupant_com_high: tuple[float, ...] = quantity(unit="m", lo=-1.0, hi=1.0, doc="upper corner")
    occupant_radius_of_gyration: tuple[float, ...] = quantity(unit="m", lo=0.0, hi=1.0,
                                                              doc="about its own COM, x y z (fixed)")

    def validate(self, where: str) -> None:
        for name in RANGES:
            value = getattr(self, name)
            if len(value) != 2:
                raise ConfigError(f"{where}.{name}: expected [low, high], got {len(value)} values")
            if value[0] > value[1]:
                raise ConfigError(f"{where}.{name} = [{value[0]:g}, {value[1]:g}]: low must be <= high")
        for name in ("occupant_com_low", "occupant_com_high", "occupant_radius_of_gyration"):
            if len(getattr(self, name)) != 3:
                raise ConfigError(f"{where}.{name}: expected 3 values (x y z)")
        for i, (lo, hi) in enumerate(zip(self.occupant_com_low, self.occupant_com_high)):
            if lo > hi:
                raise ConfigError(f"{where}.occupant_com_low[{i}] = {lo:g} m: must be <= "
                                  f"occupant_com_high[{i}] = {hi:g} m")


@dataclass(frozen=True)
class LimitCycleConfig:
    """A run limit-cycles when either bound is exceeded (on any valve / cylinder)."""
    rail_share: float = quantity(0.01, unit="1", lo=0.0, hi=1.0,
                                 doc="share of the last 10 s with a valve command on a rail")
    ripple: float = quantity(2000.0, unit="Pa", lo=0.0, doc="RMS of p_L above 20 Hz")


@dataclass(frozen=True)
class TargetsConfig:
    """The issue's acceptance figures for ARCPI across the envelope (fractions of the amplitude)."""
    e_rms_median: float = quantity(0.0025, unit="1", lo=0.0, doc="per axis")
    e_rms_p95: float = quantity(0.005, unit="1", lo=0.0, doc="per axis")
    e_rms_worst: float = quantity(0.008, unit="1", lo=0.0, doc="per axis")
    e_F_p95: float = quantity(0.015, unit="1", lo=0.0, doc="per axis")
    controller: str = "ARCPI"


@dataclass(frozen=True)
class MonteCarloConfig:
    """One campaign: how many plants, which seed, which experiment on each."""
    plants: int = quantity(100, unit="1", lo=1, hi=100000)
    seed: int = quantity(0, unit="1", lo=0, hi=2 ** 31 - 1, doc="plant i is drawn from (seed, i)")
    scenario: str = "compound"
    told_load: str = "50kg"
    controllers: tuple[str, ...] = ("PID", "SMC", "ARC", "ARCPI")
    duration: float = quantity(40.0, unit="s", lo=10.0, hi=3600.0, doc="tracking (Eq. 52: last 10 s)")
    identification_duration: float = quantity(30.0, unit="s", lo=5.0, hi=600.0,
                                              doc="PID excitation before identify()")
    load_step_mass: float = quantity(0.0, unit="kg", lo=-300.0, hi=300.0,
                                     doc="mid-run load change on every plant (0: none); + an "
                                         "occupant of this mass sits down, - one stands up")
    load_step_time: float = quantity(25.0, unit="s", lo=0.0, hi=3600.0,
                                     doc="when, from the start of tracking")
    recovery_time: float = quantity(2.0, unit="s", lo=0.0, hi=60.0,
                                    doc="target: back to the pre-step error within this")
    envelope: EnvelopeConfig = None
    limit_cycle: LimitCycleConfig = None
    targets: TargetsConfig = None

    def validate(self, where: str) -> None:
        from .scenario import ALL_CONTROLLERS
        if self.envelope is None:
            raise ConfigError(f"{where}.envelope: required section is missing")
        if self.load_step_mass and self.load_step_time >= self.duration:
            raise ConfigError(f"{where}.load_step_time = {self.load_step_time:g} s: must be < "
                              f"duration = {self.duration:g} s")
        if not self.controllers:
            raise ConfigError(f"{where}.controllers: name at least one controller")
        for name in self.controllers:
            if name not in ALL_CONTROLLERS:
                raise ConfigError(f"{where}.controllers: {name!r} unknown "
                                  f"(known: {', '.join(ALL_CONTROLLERS)})")


def load_montecarlo_config(path: str | Path | None = None, overrides: dict | None = None) -> MonteCarloConfig:
    """Read and validate ``montecarlo.yaml`` (the packaged one when ``path`` is None)."""
    from dataclasses import replace
    cfg = load_config(MonteCarloConfig, DEFAULT_MONTECARLO_YAML, path, overrides)
    return replace(cfg, limit_cycle=cfg.limit_cycle or LimitCycleConfig(),
                   targets=cfg.targets or TargetsConfig())
