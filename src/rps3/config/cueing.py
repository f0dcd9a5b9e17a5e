"""Configuration of the motion cueing (issue 16): washout channels, tilt coordination, soft limits,
the final smoothing and the input guard. ``cueing.yaml`` next to this file holds the values and
says where each comes from.

Besides the per-field ranges (:mod:`rps3.config.schema`), :meth:`CueingConfig.validate` refuses
filter orders too low for the washout to return to neutral, and :func:`check_against_platform`
refuses a soft-limit box that, enlarged by the rate limiter's stopping allowance, does not fit the
platform's strokes (with margin), comes near a singular pose, or asks the rods for more than
``limits.rod_speed``. Every refusal is one line naming the field and the limit.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .schema import ConfigError, load_config, quantity

DEFAULT_CUEING_YAML = Path(__file__).with_name("cueing.yaml")

#: high-pass channels and how often their output is integrated to a displacement: heave is a
#: specific force (m/s^2 -> m: twice), roll and pitch are angular rates (rad/s -> rad: once)
INTEGRATIONS = {"heave": 2, "roll": 1, "pitch": 1}


@dataclass(frozen=True)
class HighPassConfig:
    """One washout channel: gain, then a high-pass of ``order`` (2nd-order sections at ``cutoff``
    with ``damping``; an odd order adds one 1st-order section at ``first_order_cutoff``)."""
    gain: float = quantity(unit="1", lo=0.0, hi=5.0, doc="scale of the vehicle's motion")
    order: int = quantity(unit="1", lo=1, hi=4, doc="order of the high-pass")
    cutoff: float = quantity(unit="Hz", lo=0.005, hi=5.0, doc="natural frequency of the 2nd-order sections")
    damping: float = quantity(unit="1", lo=0.3, hi=2.0, doc="damping ratio of the 2nd-order sections")
    first_order_cutoff: float = quantity(unit="Hz", lo=0.005, hi=5.0,
                                         doc="break frequency of the 1st-order section (odd orders)")


@dataclass(frozen=True)
class TranslationalConfig:
    """Translational washout. Only heave exists on a 3-RPS platform: surge and sway are cued by
    tilt coordination alone."""
    heave: HighPassConfig


@dataclass(frozen=True)
class RotationalConfig:
    """Rotational washout of the vehicle's roll and pitch rates (body frame)."""
    roll: HighPassConfig
    pitch: HighPassConfig


@dataclass(frozen=True)
class TiltConfig:
    """Tilt coordination: low-passed longitudinal / lateral specific force -> pitch / roll."""
    longitudinal_gain: float = quantity(unit="1", lo=0.0, hi=2.0, doc="surge specific force -> pitch")
    lateral_gain: float = quantity(unit="1", lo=0.0, hi=2.0, doc="sway specific force -> roll")
    cutoff: float = quantity(unit="Hz", lo=0.01, hi=2.0, doc="2nd-order low-pass natural frequency")
    damping: float = quantity(unit="1", lo=0.5, hi=2.0, doc="low-pass damping ratio")
    # 3 deg/s = 0.05236 rad/s: the perception threshold of a rotation (Reid & Nahon 1985)
    rate_limit: float = quantity(unit="rad/s", lo=0.0, hi=0.05236, lo_open=True,
                                 doc="largest tilt rate of the coordination channel (< 3 deg/s)")
    rate_gain: float = quantity(unit="1/s", lo=0.1, hi=50.0,
                                doc="gain of the tanh rate limiter in its linear range")
    max_tilt: float = quantity(unit="rad", lo=0.0, hi=0.5, lo_open=True,
                               doc="soft limit of the coordination tilt")


@dataclass(frozen=True)
class LimitsConfig:
    """Soft limits: a box in (roll, pitch, heave) approached by a tanh knee, and the rate limiter's
    velocity and acceleration bounds (the posture's, per axis)."""
    roll: float = quantity(unit="rad", lo=0.0, hi=0.5, lo_open=True, doc="soft box half-width")
    pitch: float = quantity(unit="rad", lo=0.0, hi=0.5, lo_open=True, doc="soft box half-width")
    heave: float = quantity(unit="m", lo=0.0, hi=0.2, lo_open=True, doc="soft box half-width")
    knee: float = quantity(unit="1", lo=0.2, hi=0.95, doc="share of the box passed linearly")
    roll_velocity: float = quantity(unit="rad/s", lo=0.0, hi=3.0, lo_open=True)
    pitch_velocity: float = quantity(unit="rad/s", lo=0.0, hi=3.0, lo_open=True)
    heave_velocity: float = quantity(unit="m/s", lo=0.0, hi=1.0, lo_open=True)
    roll_acceleration: float = quantity(unit="1", lo=0.0, hi=50.0, lo_open=True, doc="rad/s^2")
    pitch_acceleration: float = quantity(unit="1", lo=0.0, hi=50.0, lo_open=True, doc="rad/s^2")
    heave_acceleration: float = quantity(unit="m/s^2", lo=0.0, hi=20.0, lo_open=True)
    stroke_margin: float = quantity(unit="m", lo=0.0, hi=0.05,
                                    doc="beyond geometry.stroke_margin, kept free at every pose of the box")
    max_condition: float = quantity(unit="1", lo=1.0, hi=1e4, doc="largest cond(J) in the box")
    rod_speed: float = quantity(unit="m/s", lo=0.0, hi=2.0, lo_open=True,
                                doc="largest rod speed the velocity bounds may ask for anywhere in the box")

    def box(self) -> np.ndarray:
        return np.array([self.roll, self.pitch, self.heave])

    def velocity(self) -> np.ndarray:
        return np.array([self.roll_velocity, self.pitch_velocity, self.heave_velocity])

    def acceleration(self) -> np.ndarray:
        return np.array([self.roll_acceleration, self.pitch_acceleration, self.heave_acceleration])

    def allowance(self) -> np.ndarray:
        """Per axis V^2 / (2 A): how far the rate limiter may run past the box while it brakes."""
        return self.velocity() ** 2 / (2.0 * self.acceleration())


@dataclass(frozen=True)
class SmoothingConfig:
    limiter_bandwidth: float = quantity(unit="Hz", lo=0.1, hi=20.0,
                                        doc="natural frequency of the (critically damped) rate limiter")
    bandwidth: float = quantity(unit="Hz", lo=0.5, hi=50.0,
                                doc="corner of the final 4th-order critically damped filter")


@dataclass(frozen=True)
class InputConfig:
    """The input guard (rps3.cueing_input.InputGuard): what is refused, how a loss decays."""
    hold_time: float = quantity(unit="s", lo=0.0, hi=2.0, doc="last sample held this long")
    decay_time: float = quantity(unit="s", lo=0.01, hi=30.0, lo_open=True,
                                 doc="then faded to the neutral input (at rest, level) over this")
    resume_time: float = quantity(unit="s", lo=0.0, hi=10.0,
                                  doc="blend from the faded input onto live data after a loss")
    max_specific_force: float = quantity(unit="m/s^2", lo=100.0, hi=1e5,
                                         doc="a sample beyond this is refused as implausible")
    max_angular_rate: float = quantity(unit="rad/s", lo=10.0, hi=1e4,
                                       doc="a sample beyond this is refused as implausible")


@dataclass(frozen=True)
class OccupantConfig:
    """Where the occupant's vestibular system sits, for the quality figures (rps3.cueing_quality)."""
    head_height: float = quantity(unit="m", lo=0.0, hi=2.0,
                                  doc="head above O_B (board frame z): rotations accelerate it")


@dataclass(frozen=True)
class CueingConfig:
    translational: TranslationalConfig
    rotational: RotationalConfig
    tilt: TiltConfig
    limits: LimitsConfig
    smoothing: SmoothingConfig
    input: InputConfig
    occupant: OccupantConfig
    gravity: float = quantity(9.80665, unit="m/s^2", lo=9.0, hi=10.5)

    def channels(self) -> dict[str, HighPassConfig]:
        return {"heave": self.translational.heave, "roll": self.rotational.roll,
                "pitch": self.rotational.pitch}

    def validate(self, where: str) -> None:
        paths = {"heave": "translational.heave", "roll": "rotational.roll", "pitch": "rotational.pitch"}
        for name, channel in self.channels().items():
            need = INTEGRATIONS[name] + 1
            if channel.order < need:
                raise ConfigError(
                    f"{paths[name]}.order = {channel.order}: must be >= {need} (its output is "
                    f"integrated {INTEGRATIONS[name]}x; a lower order leaves a sustained input a "
                    f"sustained offset, the washout would not return to neutral)")
        if self.tilt.max_tilt > min(self.limits.roll, self.limits.pitch):
            raise ConfigError(f"tilt.max_tilt = {self.tilt.max_tilt:g} rad: must be <= the soft box "
                              f"min(limits.roll, limits.pitch) = {min(self.limits.roll, self.limits.pitch):g} rad")


def load_cueing_config(path: str | Path | None = None, overrides: dict | None = None) -> CueingConfig:
    """Read and validate ``cueing.yaml`` (the packaged default when ``path`` is None)."""
    return load_config(CueingConfig, DEFAULT_CUEING_YAML, path, overrides)


def check_against_platform(cfg: CueingConfig, geom, points: int = 11) -> dict:
    """Refuse a soft box the platform cannot hold; returns what the box uses (for reports).

    The region checked is the box enlarged by the rate limiter's allowance (LimitsConfig.allowance)
    on a ``points``^3 grid: every rod within rod_limit - limits.stroke_margin, cond(J) within
    limits.max_condition, and sum_j |J_ij| V_j (the fastest rod the velocity bounds allow) within
    limits.rod_speed. ``geom`` a rps3.kinematics.PlatformGeometry.
    """
    from ..trajectory import batch_rod_positions, batch_velocity_jacobian
    lim = cfg.limits
    region = lim.box() + lim.allowance()
    for i, name in enumerate(("roll", "pitch")):
        if region[i] > geom.max_tilt:
            raise ConfigError(f"limits.{name} = {lim.box()[i]:g} rad: with the limiter's allowance "
                              f"{lim.allowance()[i]:g} rad it exceeds geometry.max_tilt = {geom.max_tilt:g} rad")
    grid = np.array(list(itertools.product(*[np.linspace(-r, r, points) for r in region])))
    rods = batch_rod_positions(geom, grid)
    limit = geom.rod_limit - lim.stroke_margin
    worst = float(np.max(np.abs(rods)))
    if not worst <= limit:
        k = int(np.argmax(np.max(np.abs(rods), axis=1)))
        raise ConfigError(
            f"limits: the soft box (roll {lim.roll:g} rad, pitch {lim.pitch:g} rad, heave {lim.heave:g} m) "
            f"plus the limiter's allowance reaches a rod position of {worst * 1e3:.1f} mm at "
            f"{np.round(grid[k], 4).tolist()}: beyond the stroke limit {limit * 1e3:.1f} mm "
            f"(rod limit minus limits.stroke_margin)")
    jac = batch_velocity_jacobian(geom, grid)
    cond = float(np.max(np.linalg.cond(jac)))
    if not cond <= lim.max_condition:
        raise ConfigError(f"limits: cond(J) reaches {cond:.1f} inside the soft box: must be <= "
                          f"limits.max_condition = {lim.max_condition:g} (near a singular pose)")
    speed = float(np.max(np.abs(jac) @ lim.velocity()))
    if speed > lim.rod_speed:
        raise ConfigError(f"limits.roll_velocity/pitch_velocity/heave_velocity: together they may ask a "
                          f"rod for {speed:.3f} m/s inside the box: must be <= limits.rod_speed = "
                          f"{lim.rod_speed:g} m/s")
    return {"max_rod": worst, "rod_limit": limit, "max_condition": cond, "max_rod_speed": speed,
            "region": region.tolist()}

