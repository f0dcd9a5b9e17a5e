"""``rps3 cueing [SOURCE]``: motion cueing of a telemetry file, offline, with its quality figures.

SOURCE is a telemetry CSV or a bag directory holding sensor_msgs/Imu (rps3.cueing_input); without
one, the project's own sample drive (rps3.cueing_quality.sample_drive: braking, corners, bumps, a
rough road). The telemetry goes through the input guard and the cueing exactly as the cueing node
runs them; printed: the guard's counters, perceived specific force and angular rate (Young & Meiry
otolith, Fernandez & Goldberg / Telban & Cardullo canals) of vehicle against platform per channel
(correlation, RMS error), raw correlation / RMS error, and the workspace use. Written to --out:
``cueing.json`` and ``cueing.png`` (vehicle against platform, perceived included, and the posture
against its soft box).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def register(subparsers) -> None:
    p = subparsers.add_parser("cueing", help="motion cueing of a telemetry file and its quality figures",
                              description=__doc__)
    _arguments(p)
    p.set_defaults(func=main)


def _arguments(p) -> None:
    p.add_argument("source", nargs="?", default=None, help="telemetry .csv or Imu bag directory "
                   "(default: the sample drive)")
    p.add_argument("--config", default=None, help="cueing.yaml (default: the packaged one)")
    p.add_argument("--out", type=Path, default=Path("out/cueing"), help="output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figure")
    p.add_argument("--write-sample", type=Path, default=None,
                   help="write the sample drive as telemetry CSV to this path and stop")
    p.add_argument("--send", default=None, metavar="udp:[HOST:]PORT",
                   help="instead of cueing: play SOURCE (or the sample drive) as UDP packets, in real time")
    p.add_argument("--speed", type=float, default=1.0, help="--send: playback speed (x real time)")


def main(args) -> int:
    from ..config import ConfigError, load_platform_config
    from ..config.cueing import check_against_platform, load_cueing_config
    from ..cueing_input import TelemetryError, load_telemetry, run_telemetry, write_csv
    from ..cueing_quality import cueing_quality, format_quality, sample_drive
    from ..kinematics import PlatformGeometry
    try:
        cfg = load_cueing_config(args.config)
        platform = load_platform_config()
        geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
        check_against_platform(cfg, geom)
    except ConfigError as exc:
        print(f"rps3 cueing: {exc}", file=sys.stderr)
        return 2
    dt = platform.simulation.control_period
    if args.write_sample is not None:
        drive = sample_drive(gravity=cfg.gravity)
        write_csv(args.write_sample, drive.time, drive.acceleration, drive.angular_rate, drive.attitude)
        print(f"sample drive: {drive.time.size} samples written to {args.write_sample}")
        return 0
    reader_counts = {}
    if args.source is None:
        drive = sample_drive(gravity=cfg.gravity)
        samples = drive.samples()
        name = "sample drive"
    else:
        try:
            samples, reader_counts = load_telemetry(args.source, cfg.gravity)
        except TelemetryError as exc:
            print(f"rps3 cueing: {exc}", file=sys.stderr)
            return 2
        name = args.source
    if not samples:
        print(f"rps3 cueing: {name}: no samples", file=sys.stderr)
        return 2
    if args.send is not None:
        from ..cueing_input import parse_source, send_telemetry
        try:
            kind, (host, port) = parse_source(args.send)
        except (TelemetryError, TypeError, ValueError):
            kind = None
        if kind != "udp":
            print(f"rps3 cueing: --send {args.send!r}: expected udp:[HOST:]PORT", file=sys.stderr)
            return 2
        sent = send_telemetry(samples, host, port, args.speed)
        print(f"{name}: {sent} packets sent to {host}:{port}")
        return 0
    run = run_telemetry(samples, cfg, dt)
    counts = {**run.counts, **reader_counts}
    report = cueing_quality(geom, cfg, dt, run.specific_force, run.angular_rate, run.series)
    report["input"] = counts
    report["source"] = name
    print(f"{name}: {len(samples)} samples, {run.series.time[-1]:.2f} s cued at {1 / dt:.0f} Hz")
    print("input: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print(format_quality(report))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "cueing.json").write_text(json.dumps(report, indent=2))
    if not args.no_figures:
        plot(args.out / "cueing.png", geom, cfg, dt, run)
        print(f"figures: {args.out / 'cueing.png'}")
    return 0


def plot(path: Path, geom, cfg, dt: float, run, posture=None) -> Path:
    """Vehicle against platform per channel (raw and perceived), and the posture in its box: the
    cued reference's, or ``posture`` (N, 3), the posture the platform reached."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..cueing_quality import platform_motion
    from ..vestibular import perceive
    s = run.series
    shown = s.posture if posture is None else posture
    rate = s.posture_dot if posture is None else np.gradient(posture, dt, axis=0)
    f_p, w_p = platform_motion(geom, shown, rate, dt, cfg.gravity, cfg.occupant.head_height)
    pv_f, pv_w = perceive(run.specific_force, run.angular_rate, dt)
    pp_f, pp_w = perceive(f_p, w_p, dt)
    t = s.time
    rows = [("f_x (m/s^2)", run.specific_force[:, 0], f_p[:, 0], pv_f[:, 0], pp_f[:, 0]),
            ("f_y (m/s^2)", run.specific_force[:, 1], f_p[:, 1], pv_f[:, 1], pp_f[:, 1]),
            ("f_z (m/s^2)", run.specific_force[:, 2], f_p[:, 2], pv_f[:, 2], pp_f[:, 2]),
            ("w_x (rad/s)", run.angular_rate[:, 0], w_p[:, 0], pv_w[:, 0], pp_w[:, 0]),
            ("w_y (rad/s)", run.angular_rate[:, 1], w_p[:, 1], pv_w[:, 1], pp_w[:, 1])]
    fig, axes = plt.subplots(len(rows) + 1, 1, figsize=(11, 2.0 * (len(rows) + 1)), sharex=True)
    for ax, (label, vehicle, platform, p_vehicle, p_platform) in zip(axes, rows):
        ax.plot(t, vehicle, color="0.6", lw=0.8, label="vehicle")
        ax.plot(t, platform, color="C0", lw=0.8, label="platform")
        ax.plot(t, p_vehicle, color="k", lw=1.2, ls="--", label="vehicle, perceived")
        ax.plot(t, p_platform, color="C3", lw=1.2, ls="--", label="platform, perceived")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=4, fontsize=8)
    ax = axes[-1]
    box = cfg.limits.box()
    for j, name in enumerate(("roll", "pitch", "heave")):
        ax.plot(t, shown[:, j] / box[j], lw=1.0, label=f"{name} / box")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.axhline(-1.0, color="k", lw=0.6)
    ax.set_ylabel("posture / soft box")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right", ncol=3, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(prog="python -m rps3.commands.cueing", description=__doc__)
    _arguments(parser)
    sys.exit(main(parser.parse_args()))
