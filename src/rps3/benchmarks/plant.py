"""``rps3 bench plant``: CPU cost of one 1 ms plant step and the real-time factor of a long simulation.

Measured with ``time.process_time`` (CPU of this process, so the machine's other load and its
periodic freezes inflate wall time but not the figure), after the one-off numba compile (cached on
disk, so usually a load of the cache). The valves are driven by slow sines around their null, so the
flows, friction and rigid body all work as they do under a controller. Two figures per step:

* ``kernel``: the numba RK4 integration alone (10 substeps, 3 cylinders + rigid body);
* ``Plant.step``: what a node pays per control period (input check, kernel, sensors, Measurement).

Then the same step paced at 1 kHz (a sleep to each absolute deadline, as the real-time plant loop
runs it): its CPU on a core that idles between periods, and how often the host slows that core
(steps over SLOW_US of CPU, and the longest run of consecutive ones). Back to back those are
absent; paced, this VM slows a core about tenfold for 10-20 ms at a time (docs/real-time.md,
"Host stalls"), a floor no code of the loop can remove.
"""
from __future__ import annotations

import statistics
import sys
import time

import numpy as np

TARGET_US = 50.0      # issue 2: 20x real time
LIMIT_US = 200.0      # above this the 1 kHz graph cannot run in real time
SLOW_US = 500.0       # a paced step this costly took half the period: the host slowed the core


def register(subparsers) -> None:
    parser = subparsers.add_parser("plant", help="CPU cost of one plant step; real-time factor",
                                   description=__doc__)
    parser.add_argument("--steps", type=int, default=20000,
                        help="timed single steps for the median (default 20000)")
    parser.add_argument("--duration", type=float, default=40.0,
                        help="simulated seconds for the real-time factor (default 40)")
    parser.add_argument("--load", default="50kg", help="seat load (default 50kg)")
    parser.add_argument("--paced-seconds", type=float, default=10.0,
                        help="seconds of steps paced at 1 kHz (default 10; 0 = skip)")
    parser.set_defaults(func=run)


def _command(null: np.ndarray, t: float) -> np.ndarray:
    phase = 2.0 * np.pi * np.array([0.7, 0.9, 1.1]) * t + np.array([0.0, 2.1, 4.2])
    return np.clip(null + 1.2 * np.sin(phase), 0.0, 10.0)


def run(args) -> int:
    start = time.perf_counter()
    from .. import _plant_kernel as kern
    from ..config.platform import load_platform_config
    from ..plant import Plant

    platform = load_platform_config()
    plant = Plant(platform, args.load, seed=0)
    null = np.asarray(platform.valve_plant.null_voltage)
    plant.step(null)
    compile_s = time.perf_counter() - start
    print(f"rps3 bench plant: load {args.load}, {platform.simulation.substeps} RK4 substeps per "
          f"{platform.simulation.control_period * 1e3:g} ms step", file=sys.stderr)

    commands = [_command(null, k * 1e-3) for k in range(2000)]
    for k in range(2000):                      # warm-up: caches, branch predictors, CPU clock
        plant.step(commands[k])

    step_us, kernel_us = [], []
    work, st, model = plant._work, plant.state, plant.model
    clock = time.process_time_ns
    for k in range(args.steps):
        u = commands[k % len(commands)]
        t0 = clock()
        plant.step(u)
        t1 = clock()
        kern.advance(st.x, u, model.constants, st.environment, model.substeps, work.stages,
                     work.rot, work.arm, work.direction, work.legs, work.kkt)
        t2 = clock()
        step_us.append((t1 - t0) / 1e3)
        kernel_us.append((t2 - t1) / 1e3)
        if (k + 1) % 5000 == 0:
            print(f"\r  single steps: {k + 1}/{args.steps}", end="", file=sys.stderr, flush=True)
        if abs(plant.ground_truth().posture[2]) > 0.06 and k % 1000 == 0:
            plant.reset()   # keep it in the workspace; resets are not timed
    print(file=sys.stderr)

    plant.reset()
    steps = int(round(args.duration / plant.model.control_period))
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for k in range(steps):
        plant.step(_command(null, plant.time))
        if (k + 1) % 5000 == 0:
            print(f"\r  simulation: {plant.time:5.1f}/{args.duration:g} s", end="", file=sys.stderr,
                  flush=True)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    print(file=sys.stderr)

    median_step = statistics.median(step_us)
    median_kernel = statistics.median(kernel_us)
    p99 = float(np.percentile(step_us, 99))
    simulated = steps * plant.model.control_period
    print(f"one-off set-up + compile (or cache load): {compile_s:.2f} s")
    print(f"Plant.step (1 ms: kernel + input check + sensors), CPU median {median_step:.1f} us, "
          f"99th percentile {p99:.1f} us, over {len(step_us)} steps")
    print(f"  kernel alone (10 RK4 substeps, 3 cylinders + rigid body): median {median_kernel:.1f} us")
    print(f"  target {TARGET_US:.0f} us: ratio {median_step / TARGET_US:.2f} "
          f"({'within' if median_step <= TARGET_US else 'OVER'} target; limit {LIMIT_US:.0f} us)")
    print(f"{simulated:.0f} s simulation with the command sines computed in Python: "
          f"CPU {cpu:.2f} s -> real-time factor {simulated / cpu:.1f}x (CPU), "
          f"{simulated / wall:.1f}x (wall)")
    if args.paced_seconds > 0:
        paced = _paced_steps(plant, null, int(args.paced_seconds * 1000))
        slow = paced > SLOW_US
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], slow.astype(int), [0]]))))[::2]
        print(f"paced at 1 kHz (a sleep to each deadline) over {paced.size} steps: CPU median "
              f"{np.median(paced):.1f} us, 99th percentile {np.percentile(paced, 99):.1f} us; "
              f"{int(slow.sum())} steps over {SLOW_US:.0f} us ({100 * slow.mean():.2f} %), the "
              f"longest run of them {int(runs.max()) if runs.size else 0} consecutive steps")
    return 0


def _paced_steps(plant, null: np.ndarray, steps: int) -> np.ndarray:
    """CPU us of each of ``steps`` plant steps taken at 1 kHz, each after a sleep to its deadline."""
    plant.reset()
    out = np.empty(steps)
    period = 1_000_000
    deadline = time.monotonic_ns() + period
    for k in range(steps):
        now = time.monotonic_ns()
        if now < deadline:
            time.sleep((deadline - now) * 1e-9)
        deadline += period
        u = _command(null, plant.time)
        t0 = time.thread_time_ns()
        plant.step(u)
        out[k] = (time.thread_time_ns() - t0) / 1e3
        if abs(plant.ground_truth().posture[2]) > 0.06 and k % 1000 == 0:
            plant.reset()
    return out
