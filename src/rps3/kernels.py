"""Compile every numba kernel of the 1 kHz path into numba's on-disk cache, ahead of any run.

A kernel found in the cache loads in well under a second; one that is not compiles in 10-40 s
on this 2-core machine, and in a node that compile lands in the first control periods of a
real-time episode (the plant's watchdog holds the valves at null meanwhile, and a supervisor
waiting for the node to take up its episode may judge it dead). ``scripts/bootstrap`` runs
``python -m rps3.kernels`` whenever the core's sources change, so that no node compiles.

It drives each step of the one loop (rps3.loop) once per controller, the plant, and the
trajectory's reference model, with the argument types the nodes use.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def warm(log=None) -> float:
    """Load or compile every kernel; returns the seconds it took."""
    from .config.scenario import load_scenario
    from .experiment import Settings, run_tracking, trajectory_for
    from .loop import CONTROLLERS, ADAPTIVE, ControllerStep, EstimatorStep, Identified, nominal_body

    started = time.perf_counter()
    settings = Settings.default()
    scenario = load_scenario("compound")
    trajectory = trajectory_for(settings, scenario.trajectory, 0.2)
    identified = Identified(nominal_body(settings), np.tile([300.0, 20.0, -200.0], (3, 1)))
    for name in CONTROLLERS:
        ControllerStep(name, settings, trajectory, identified).warm_up()
        if name in ADAPTIVE:
            EstimatorStep(name, settings, trajectory, identified).warm_up()
        kwargs = {"body": identified.body, "theta0": identified.theta0} if name == "ARCPI" else {}
        run_tracking(name, settings, trajectory, scenario.load, 0, **kwargs)   # plant and loop
        if log is not None:
            log(f"{name} ready ({time.perf_counter() - started:.1f} s)")
    return time.perf_counter() - started


def main() -> int:
    seconds = warm(lambda text: print(f"rps3 kernels: {text}", file=sys.stderr, flush=True))
    print(f"rps3 kernels: every kernel of the 1 kHz path is in the cache ({seconds:.1f} s)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
