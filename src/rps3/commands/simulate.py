"""``rps3 simulate``: the simulated platform following a demo trajectory, open loop or under a PID.

The demo trajectory is a sine in roll, pitch and heave (``config/simulate.yaml``), ramped from rest
and mapped to rod positions with the inverse kinematics (parasitic motion included). The controller
sees only the plant's measurements (quantised, noisy rods and pressures); tracking is judged on the
posture recovered from the *measured* rods by forward kinematics, as on the real machine, and on the
plant's true posture for comparison.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

AXES = ("roll", "pitch", "heave")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate", help="simulate the platform following a demo trajectory and report tracking",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", choices=("open", "pid"), default="pid",
                        help="open: fixed valve voltages (demo.open_loop_voltage or --voltage); "
                             "pid: joint-space PID (config/pid.yaml). Default: pid")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    parser.add_argument("--load", default="50kg", help="seat load: none, 20kg, 50kg or 75kg (default 50kg)")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    parser.add_argument("--voltage", type=float, default=None,
                        help="open loop: the voltage held on every valve (0-10 V)")
    parser.set_defaults(func=run)


def _demo_posture(demo, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Desired posture and its time derivative at t (smoothstep-ramped sines)."""
    amplitude = np.asarray(demo.amplitude)
    omega = 2.0 * np.pi * np.asarray(demo.frequency)
    if demo.ramp_time > 0.0 and t < demo.ramp_time:
        s = t / demo.ramp_time
        ramp, ramp_rate = s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s) / demo.ramp_time
    else:
        ramp, ramp_rate = 1.0, 0.0
    sine, cosine = np.sin(omega * t), np.cos(omega * t)
    return ramp * amplitude * sine, amplitude * (ramp_rate * sine + ramp * omega * cosine)


def run(args) -> int:
    from ..config.pid import load_pid_config
    from ..config.platform import load_platform_config
    from ..config.simulate import load_demo_config
    from ..control.pid import JointPID
    from ..kinematics import KinematicsError, forward_kinematics, inverse_kinematics, velocity_jacobian
    from ..plant import Plant

    if not args.duration > 0.0:
        raise SystemExit(f"rps3 simulate: --duration = {args.duration}: must be > 0 s")
    platform = load_platform_config()
    demo = load_demo_config()
    try:
        load = platform.load(args.load)
    except ValueError as exc:
        raise SystemExit(f"rps3 simulate: --load {args.load}: {exc}") from None
    lo, hi = platform.valve.voltage_min, platform.valve.voltage_max
    hold = demo.open_loop_voltage if args.voltage is None else args.voltage
    if not lo <= hold <= hi:
        raise SystemExit(f"rps3 simulate: --voltage = {hold}: must be within {lo:g}-{hi:g} V")

    compile_start = time.perf_counter()
    plant = Plant(platform, load, seed=args.seed)
    geom = plant.model.geometry
    plant.step(np.full(3, platform.valve.null_voltage))   # compiles the kernel (cached after)
    compile_time = time.perf_counter() - compile_start
    measurement = plant.reset()
    pid = JointPID(load_pid_config(), platform.valve.null_voltage, lo, hi).reset()
    dt = plant.model.control_period
    steps = int(round(args.duration / dt))

    desired = np.empty((steps, 3))
    measured = np.full((steps, 3), np.nan)
    true_posture = np.empty((steps, 3))
    pressures = np.empty((steps, 6))
    commands = np.empty((steps, 3))
    guess = np.zeros(3)
    fk_failures = 0
    plant_cpu = 0.0
    wall_start = time.perf_counter()
    report_every = max(1, int(round(1.0 / dt)))
    for k in range(steps):
        t_next = plant.time + dt
        posture_d, posture_rate = _demo_posture(demo, t_next)
        rods_d = inverse_kinematics(geom, posture_d)
        if args.controller == "pid":
            rods_rate = velocity_jacobian(geom, posture_d) @ posture_rate
            u = pid.step(measurement.rod_position, rods_d, rods_rate, dt)
        else:
            u = np.full(3, hold)
        cpu = time.process_time()
        measurement = plant.step(u)
        plant_cpu += time.process_time() - cpu
        truth = plant.ground_truth()
        desired[k], true_posture[k], commands[k] = posture_d, truth.posture, u
        pressures[k] = np.concatenate([measurement.pressure_a, measurement.pressure_b])
        try:
            guess = forward_kinematics(geom, measurement.rod_position, guess=guess)
            measured[k] = guess
        except (KinematicsError, ValueError):
            fk_failures += 1   # measured rods outside the kinematics' stroke window (end stop)
        if (k + 1) % report_every == 0 or k + 1 == steps:
            print(f"\rrps3 simulate: t = {plant.time:6.2f} / {args.duration:.2f} s", end="",
                  file=sys.stderr, flush=True)
    wall = time.perf_counter() - wall_start
    print(file=sys.stderr)
    _report(args, demo, desired, measured, true_posture, pressures, commands, fk_failures,
            wall, plant_cpu, compile_time, dt, lo, hi)
    return 0


def _report(args, demo, desired, measured, true_posture, pressures, commands, fk_failures, wall,
            plant_cpu, compile_time, dt, lo, hi) -> None:
    steps = desired.shape[0]
    start = min(int(round(demo.ramp_time / dt)), steps - 1)
    window = slice(start, steps)
    print(f"rps3 simulate: controller {args.controller}, load {args.load}, seed {args.seed}, "
          f"{steps * dt:.2f} s simulated ({steps} steps of {dt * 1e3:g} ms)")
    print(f"tracking after the {demo.ramp_time:g} s ramp (posture from measured rods by forward "
          f"kinematics; 'true' from the plant's ground truth):")
    units = ("mrad", "mrad", "mm")
    for i, axis in enumerate(AXES):
        err = measured[window, i] - desired[window, i]
        err = err[np.isfinite(err)]
        true_err = true_posture[window, i] - desired[window, i]
        amp = abs(demo.amplitude[i])
        rms = float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan")
        peak = float(np.max(np.abs(err))) if err.size else float("nan")
        true_rms = float(np.sqrt(np.mean(true_err ** 2)))
        rel = f"{100 * rms / amp:6.2f} % of amplitude" if amp > 0 else ""
        print(f"  {axis:5s}: RMS {rms * 1e3:8.3f} {units[i]:4s}  max {peak * 1e3:8.3f} {units[i]:4s}  "
              f"true RMS {true_rms * 1e3:8.3f} {units[i]:4s}  {rel}")
    if fk_failures:
        print(f"  forward kinematics refused {fk_failures} samples (rods beyond the stroke window)")
    print("pressures measured (bar abs, min-max):")
    for i in range(3):
        pa, pb = pressures[:, i] / 1e5, pressures[:, 3 + i] / 1e5
        print(f"  cylinder {i + 1}: a {pa.min():5.2f}-{pa.max():5.2f}   b {pb.min():5.2f}-{pb.max():5.2f}")
    rails = np.mean((commands <= lo) | (commands >= hi), axis=0)
    print("valve rail share (fraction of samples at 0 V or 10 V): "
          + ", ".join(f"{r * 100:.1f} %" for r in rails))
    simulated = steps * dt
    print(f"real-time factor: {simulated / wall:.1f}x for the whole loop (plant, controller, "
          f"kinematics); plant step {plant_cpu / steps * 1e6:.1f} us CPU "
          f"({simulated / max(plant_cpu, 1e-12):.0f}x real time); set-up and compile {compile_time:.2f} s")
