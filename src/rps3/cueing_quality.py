"""How good is the cueing: a sample drive the project generates itself, the platform's motion as the
occupant feels it, and the figures (issue 16, "Quality, measured").

* :func:`sample_drive`: 60 s of a road vehicle, deterministic: accelerate, brake hard, a left and a
  right corner (lateral acceleration with body roll and yaw rate), three bumps, a rough-road
  stretch (band-limited noise on vertical acceleration and on roll / pitch rate). Returned as
  kinematic acceleration, body rate and attitude at 100 Hz (what a game's telemetry gives), and
  as the occupant's specific force (acceleration + gravity through the attitude).
* :func:`platform_motion`: the occupant's specific force and angular rate on the platform, from
  the posture series: the head's position (``occupant.head_height`` above O_B, O_B by Eqs. (1)-(3)
  with the parasitic x, y and yaw), its acceleration by differences, rotated into the board frame,
  with gravity; the board's angular velocity from the twist Jacobian.
* :func:`cueing_quality`: vehicle and platform through the same vestibular models
  (rps3.vestibular: Young & Meiry otolith, Fernandez & Goldberg / Telban & Cardullo canals), then
  per channel the correlation and the RMS error of the perceived signals, the shares of false and
  missed cues at the perception thresholds of Reid & Nahon 1985, and the workspace use
  (largest rod excursion against the rod limit, share of time beyond 80 % of it, largest posture
  velocity / acceleration against the limits).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config.cueing import CueingConfig
from .cueing_input import specific_force_of

CHANNELS = ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")


@dataclass
class Drive:
    time: np.ndarray            # (N,) s
    acceleration: np.ndarray    # (N, 3) m/s^2, body frame, gravity excluded
    angular_rate: np.ndarray    # (N, 3) rad/s
    attitude: np.ndarray        # (N, 3) rad
    specific_force: np.ndarray  # (N, 3) m/s^2: acceleration + R^T g

    def samples(self) -> list:
        """The drive as telemetry samples (rps3.cueing_input.VehicleSample), numbered from 0."""
        from .cueing_input import VehicleSample
        return [VehicleSample(float(t), tuple(f), tuple(w), tuple(a), k) for k, (t, f, w, a) in
                enumerate(zip(self.time, self.specific_force, self.angular_rate, self.attitude))]


def _pulse(t, start, rise, hold, fall):
    """0 -> 1 -> 0 with cosine edges (C1)."""
    out = np.zeros_like(t)
    up = (t >= start) & (t < start + rise)
    out[up] = 0.5 - 0.5 * np.cos(np.pi * (t[up] - start) / rise)
    out[(t >= start + rise) & (t < start + rise + hold)] = 1.0
    down = (t >= start + rise + hold) & (t < start + rise + hold + fall)
    out[down] = 0.5 + 0.5 * np.cos(np.pi * (t[down] - start - rise - hold) / fall)
    return out


def sample_drive(duration: float = 60.0, rate: float = 100.0, seed: int = 16,
                 gravity: float = 9.80665) -> Drive:
    """The sample drive (module doc); deterministic for a seed."""
    from scipy.signal import butter, sosfiltfilt
    t = np.arange(0.0, duration, 1.0 / rate)
    a = np.zeros((t.size, 3))
    w = np.zeros((t.size, 3))
    # longitudinal: accelerate 3 m/s^2 (2-8 s), brake 7 m/s^2 (12-15 s), accelerate again (40-46 s)
    a[:, 0] += 3.0 * _pulse(t, 2.0, 0.5, 5.0, 0.5) - 7.0 * _pulse(t, 12.0, 0.3, 2.7, 0.4) \
        + 2.0 * _pulse(t, 40.0, 0.5, 5.0, 0.5)
    # braking pitches the body nose-down: pitch rate pulse out and back
    dive = _pulse(t, 12.0, 0.3, 0.0, 0.3) - _pulse(t, 15.0, 0.3, 0.0, 0.3)
    w[:, 1] += 0.08 * dive
    # corners: left (18-24 s, 5 m/s^2), right (26-31 s, 4 m/s^2), with yaw rate and body roll
    for start, hold, lat in ((18.0, 5.0, 5.0), (26.0, 4.0, -4.0)):
        shape = _pulse(t, start, 0.7, hold, 0.7)
        a[:, 1] += lat * shape
        w[:, 2] += lat / 15.0 * shape                       # v = 15 m/s: yaw rate = a / v
        roll_in = _pulse(t, start, 0.7, 0.0, 0.7) - _pulse(t, start + 0.7 + hold - 0.7, 0.7, 0.0, 0.7)
        w[:, 0] -= 0.02 * lat / 5.0 * roll_in               # the body rolls out of the corner
    # bumps: 0.15 s vertical pulses with a pitch kick, at 34, 35.2, 36.5 s
    for start, size in ((34.0, 6.0), (35.2, 4.0), (36.5, 8.0)):
        bump = _pulse(t, start, 0.05, 0.05, 0.05) - _pulse(t, start + 0.15, 0.05, 0.05, 0.05)
        a[:, 2] += size * bump
        w[:, 1] += 0.05 * size / 6.0 * (_pulse(t, start, 0.1, 0.0, 0.1) - _pulse(t, start + 0.2, 0.1, 0.0, 0.1))
    # rough road 48-58 s: band-limited noise 1-8 Hz
    rng = np.random.default_rng(seed)
    sos = butter(2, [1.0, 8.0], btype="band", fs=rate, output="sos")
    rough = _pulse(t, 48.0, 1.0, 8.0, 1.0)
    a[:, 2] += 1.5 * rough * sosfiltfilt(sos, rng.standard_normal(t.size)) / 0.35
    w[:, 0] += 0.04 * rough * sosfiltfilt(sos, rng.standard_normal(t.size)) / 0.35
    w[:, 1] += 0.04 * rough * sosfiltfilt(sos, rng.standard_normal(t.size)) / 0.35
    attitude = np.cumsum(w, axis=0) / rate                  # small angles: Euler rates = body rates
    f = np.array([specific_force_of(a[k], attitude[k], gravity) for k in range(t.size)])
    return Drive(t, a, w, attitude, f)


def resample(time, values, dt: float, duration: float) -> np.ndarray:
    """Zero-order hold of a series onto the control grid 0, dt, ... duration (as the guard holds)."""
    grid = np.arange(int(round(duration / dt)) + 1) * dt
    idx = np.clip(np.searchsorted(time - time[0], grid + 1e-12, side="right") - 1, 0, len(time) - 1)
    return np.asarray(values)[idx]


def platform_motion(geom, posture, posture_dot, dt: float, gravity: float, head_height: float = 0.0):
    """The occupant's specific force (N,3) and angular rate (N,3) on the board, board frame, at
    the head ``head_height`` above O_B (the board's rotations accelerate it)."""
    from .trajectory import _batch_pose, batch_twist_jacobian
    position, rot, _, _ = _batch_pose(geom, posture, partials=False)
    head = position + head_height * rot[:, :, 2]                       # O_B + R [0, 0, h]
    acc = np.gradient(np.gradient(head, dt, axis=0), dt, axis=0)
    f_base = acc + np.array([0.0, 0.0, gravity])
    f_board = np.einsum("nji,nj->ni", rot, f_base)                  # R^T f
    twist = np.einsum("nij,nj->ni", batch_twist_jacobian(geom, posture), posture_dot)
    w_board = np.einsum("nji,nj->ni", rot, twist[:, 3:])
    return f_board, w_board


def _correlation(a, b) -> float:
    a, b = a - a.mean(), b - b.mean()
    den = np.sqrt(np.sum(a * a) * np.sum(b * b))
    return float(np.sum(a * b) / den) if den > 0 else float("nan")


def perceived_channels(geom, cfg: CueingConfig, dt: float, vehicle_force, vehicle_rate, posture,
                       posture_dot) -> dict:
    """Per channel, vehicle against platform, raw and through the vestibular model (module doc),
    for the platform's ``posture`` and its rate (N, 3 each, on the vehicle's grid): the cued
    reference's, or the posture the platform reached (rps3 analyze)."""
    from .vestibular import THRESHOLDS, cue_errors, perceive
    f_p, w_p = platform_motion(geom, posture, posture_dot, dt, cfg.gravity, cfg.occupant.head_height)
    pv_f, pv_w = perceive(vehicle_force, vehicle_rate, dt)
    pp_f, pp_w = perceive(f_p, w_p, dt)
    vehicle = np.hstack([pv_f, pv_w])
    platform = np.hstack([pp_f, pp_w])
    raw_v, raw_p = np.hstack([vehicle_force, vehicle_rate]), np.hstack([f_p, w_p])
    channels = {}
    for i, name in enumerate(CHANNELS):
        channels[name] = {
            "perceived_correlation": _correlation(vehicle[:, i], platform[:, i]),
            "perceived_rms_error": float(np.sqrt(np.mean((vehicle[:, i] - platform[:, i]) ** 2))),
            "perceived_rms_vehicle": float(np.sqrt(np.mean((vehicle[:, i] - vehicle[:, i].mean()) ** 2))),
            "correlation": _correlation(raw_v[:, i], raw_p[:, i]),
            "rms_error": float(np.sqrt(np.mean((raw_v[:, i] - raw_p[:, i]) ** 2))),
        }
        # the otolith's static gain scales the sustained force; judge its deviation from upright
        # rest (0.4 g on z) against the threshold
        rest = 0.4 * cfg.gravity if name == "f_z" else 0.0
        channels[name].update(cue_errors(vehicle[:, i] - rest, platform[:, i] - rest, THRESHOLDS[i]))
    return channels


def cueing_quality(geom, cfg: CueingConfig, dt: float, vehicle_force, vehicle_rate, series) -> dict:
    """The figures (module doc) for a cueing ``series`` (rps3.cueing.CueingSeries) driven by the
    vehicle's specific force and rate on the same grid (N, 3 each)."""
    from .trajectory import batch_rod_positions
    channels = perceived_channels(geom, cfg, dt, vehicle_force, vehicle_rate, series.posture,
                                  series.posture_dot)
    rods = batch_rod_positions(geom, series.posture)
    limit = geom.rod_limit
    lim = cfg.limits
    workspace = {
        "max_rod_mm": float(np.max(np.abs(rods)) * 1e3),
        "rod_limit_mm": float(limit * 1e3),
        "rod_use": float(np.max(np.abs(rods)) / limit),
        "time_beyond_80pct": float(np.mean(np.max(np.abs(rods), axis=1) > 0.8 * limit)),
        "posture_max": np.max(np.abs(series.posture), axis=0).tolist(),
        "box_use": (np.max(np.abs(series.posture), axis=0) / lim.box()).tolist(),
        "velocity_use": (np.max(np.abs(series.posture_dot), axis=0) / lim.velocity()).tolist(),
        "acceleration_use": (np.max(np.abs(series.posture_ddot), axis=0) / lim.acceleration()).tolist(),
        "max_jerk": np.max(np.abs(series.posture_dddot), axis=0).tolist(),
    }
    if series.tilt_rate is not None:        # None: a recorded reference, the tilt channel not in it
        workspace["max_tilt_rate_deg_s"] = float(np.degrees(np.max(np.abs(series.tilt_rate))))
    return {"channels": channels, "workspace": workspace}


def format_quality(report: dict) -> str:
    """The figures as a short table."""
    lines = ["channel  perceived corr  perceived rms err (vehicle rms)  raw corr  raw rms err"
             "  false cues  missed cues"]
    for name, c in report["channels"].items():
        lines.append(f"{name:7s}  {c['perceived_correlation']:14.3f}  {c['perceived_rms_error']:9.4f} "
                     f"({c['perceived_rms_vehicle']:.4f}){'':12s}  {c['correlation']:8.3f}  {c['rms_error']:11.4f}"
                     f"  {100 * c['false_cue_share']:9.1f}%  {100 * c['missed_cue_share']:10.1f}%")
    w = report["workspace"]
    lines.append(f"workspace: max rod {w['max_rod_mm']:.1f} mm of {w['rod_limit_mm']:.1f} mm "
                 f"({100 * w['rod_use']:.0f} %), beyond 80 %: {100 * w['time_beyond_80pct']:.1f} % of the time")
    lines.append("box use roll/pitch/heave: " + " / ".join(f"{100 * v:.0f} %" for v in w["box_use"]))
    lines.append("velocity use: " + " / ".join(f"{100 * v:.0f} %" for v in w["velocity_use"])
                 + "; acceleration use: " + " / ".join(f"{100 * v:.0f} %" for v in w["acceleration_use"]))
    if "max_tilt_rate_deg_s" in w:
        lines.append(f"largest tilt-coordination rate: {w['max_tilt_rate_deg_s']:.2f} deg/s")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m rps3.cueing_quality [--csv OUT]``: the sample drive's figures (and its CSV)."""
    import argparse
    from .config import load_platform_config
    from .config.cueing import check_against_platform, load_cueing_config
    from .cueing import cue_series
    from .kinematics import PlatformGeometry
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--csv", help="also write the sample drive as telemetry CSV here")
    args = parser.parse_args(argv)
    platform = load_platform_config()
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    cfg = load_cueing_config()
    check_against_platform(cfg, geom)
    dt = platform.simulation.control_period
    drive = sample_drive(gravity=cfg.gravity)
    if args.csv:
        from .cueing_input import write_csv
        write_csv(args.csv, drive.time, drive.acceleration, drive.angular_rate, drive.attitude)
    duration = float(drive.time[-1])
    f = resample(drive.time, drive.specific_force, dt, duration)
    w = resample(drive.time, drive.angular_rate, dt, duration)
    series = cue_series(cfg, f, w, dt)
    print(format_quality(cueing_quality(geom, cfg, dt, f, w, series)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
