"""``rps3 bench loop``: real-time factor of the in-process closed loop (plant + velocity observer +
online estimator + controller + recording) over a 40 s experiment, and the cost of each part.

The figure printed is simulated time / wall time of the 1 kHz loop (target: 10x). Setup (the
trajectory's checked IK and the controller's reference model, both once per run) is printed
separately. Per-part costs are measured on the same objects by repeating one step. Beside the wall
time, the process's CPU time for the same run (setup included) is printed: on a shared machine the
wall figure drops with the other processes' load, the CPU figure is what one free core gives.
"""
from __future__ import annotations

import time
import timeit

import numpy as np


def register(subparsers) -> None:
    p = subparsers.add_parser("loop", help="real-time factor of the in-process closed loop",
                              description=__doc__)
    p.add_argument("--controller", nargs="+", default=["ARCPI"], choices=("PID", "SMC", "ARC", "ARCPI"))
    p.add_argument("--duration", type=float, default=40.0, help="simulated seconds (default 40)")
    p.add_argument("--scenario", default="compound")
    p.add_argument("--load", default="50kg")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..config.scenario import load_scenario
    from ..control.nominal import RigidBodyModel
    from ..experiment import Settings, run_tracking, trajectory_for

    settings = Settings.default()
    scenario = load_scenario(args.scenario).with_options(load=args.load)
    # Warm-up: numba kernels load from their cache (or compile once) outside the timing.
    warm = trajectory_for(settings, scenario.trajectory, 10.0)
    for name in ("PID", "SMC", "ARC"):
        run_tracking(name, settings, warm, args.load, 0)
    started = time.perf_counter()
    trajectory = trajectory_for(settings, scenario.trajectory, args.duration)
    setup = time.perf_counter() - started
    platform = settings.platform
    body = RigidBodyModel.from_config(platform.board, platform.load(args.load))
    print(f"closed loop, {scenario.name} {args.load}, {args.duration:g} s simulated at "
          f"{1.0 / platform.simulation.control_period:g} Hz; trajectory setup {setup:.2f} s")
    for name in args.controller:
        kwargs = {}
        if name == "ARCPI":
            # The identified model is stood in for by the configured one: the loop's cost is the same.
            kwargs = {"body": body, "theta0": np.tile([360.0, 20.0, -300.0], (3, 1))}
        t0, c0 = time.perf_counter(), time.process_time()
        record = run_tracking(name, settings, trajectory, args.load, 0, **kwargs)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        loop = record.wall_time
        print(f"  {name:6s} loop {loop:6.2f} s -> {args.duration / loop:5.1f}x real time "
              f"({1e6 * loop / len(trajectory):5.1f} us/step); with its setup {total:6.2f} s -> "
              f"{args.duration / total:5.1f}x; CPU {cpu:6.2f} s -> {args.duration / cpu:5.1f}x")
    _parts(settings, trajectory, args.load, body)
    return 0


def _parts(settings, trajectory, load, body) -> None:
    from ..control.valve_model import estimator_inputs
    from ..estimation import OnlineEstimator
    from ..loop import build_controller
    from ..control.nominal import H_P
    from ..plant import Plant
    from ..velocity import RodVelocityObserver

    platform = settings.platform
    controller = build_controller("ARC", settings, body)
    dyn = controller.reference_model.prepare(trajectory)
    plant = Plant(platform, load)
    m = plant.reset()
    observer = RodVelocityObserver(platform, settings.control.velocity)
    observer.reset(m)
    estimator = OnlineEstimator(settings.estimation, dyn.equivalent_mass,
                                H_P * platform.cylinder.bore_area, controller.initial_theta,
                                np.zeros(3), dt=platform.simulation.control_period)
    ref = trajectory.reference(1000)
    u = np.full(3, platform.valve.null_voltage)
    a, b, c = np.zeros(3), np.zeros(3), np.zeros(3)
    dt = platform.simulation.control_period
    v = observer.velocity
    parts = {
        "plant.step": lambda: plant.step(u),
        "velocity observer": lambda: observer.update(m),
        "trajectory.reference": lambda: trajectory.reference(1000),
        "ARC controller step": lambda: controller.step(m, v, ref, estimator.theta, estimator.theta_b, dt),
        "estimator inputs (q_L, F_p)": lambda: estimator_inputs(controller.model, u, m.rod_position, v,
                                                                m.pressure_a, m.pressure_b,
                                                                dyn.static_force[1000], a, b, c),
        "OnlineEstimator.update": lambda: estimator.update(m.rod_position, v, a, b, c, dt),
    }
    print("per step (median of 5 x 2000 calls):")
    for label, fn in parts.items():
        runs = timeit.repeat(fn, number=2000, repeat=5)
        print(f"  {label:30s} {1e6 * sorted(runs)[2] / 2000:7.1f} us")
