"""Per-episode core objects, built exactly as :func:`rps3.experiment.run_tracking` builds them.

The controller node and the estimator node each hold one of these halves; given the same
configuration, samples and order (controller at k: measurement(k), desired(k), estimate(k-1);
estimator at k: measurement(k), u(k-1)), they compute what the in-process loop computes, to the
last digit. No ROS here: the nodes only move the numbers.
"""
from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from rps3.control.nominal import H_P, RigidBodyModel
from rps3.control.pid import JointPID
from rps3.control.valve_model import estimator_inputs
from rps3.estimation import OnlineEstimator
from rps3.experiment import (ADAPTIVE, build_controller, nominal_body, residual_theta0)
from rps3.plant import Measurement
from rps3.velocity import RodVelocityObserver

from rps3_msgs_py import contract as c


def measurement_of(k: int, dt: float, rods, p_a, p_b, p_s) -> Measurement:
    return Measurement(k * dt, np.asarray(rods, float), np.asarray(p_a, float),
                       np.asarray(p_b, float), float(p_s))


def body_of(parameters: dict | None) -> RigidBodyModel | None:
    if parameters is None:
        return None
    return RigidBodyModel(parameters["mass"], np.array(parameters["first_moment"], float),
                          np.array(parameters["inertia"], float))


def needs_identification(episode: c.Episode) -> bool:
    return episode.controller == "ARCPI"


class ControllerCore:
    """The controller's side of one episode (PID, SMC, ARC or ARCPI)."""

    def __init__(self, episode: c.Episode, settings, trajectory, identified: dict | None):
        self.episode, self.settings, self.trajectory = episode, settings, trajectory
        platform = settings.platform
        self.dt = platform.simulation.control_period
        self.name = episode.controller
        self.k_area = platform.cylinder.annulus_area / platform.cylinder.bore_area
        self.pid = self.controller = self.observer = None
        if self.name == "PID":
            self.pid = JointPID(settings.pid, platform.valve.null_voltage, platform.valve.voltage_min,
                                platform.valve.voltage_max).reset()
        else:
            body = body_of(identified) if self.name == "ARCPI" else nominal_body(settings)
            self.controller = build_controller(self.name, settings, body)
            self.dynamics = self.controller.reference_model.prepare(trajectory)
            self.observer = RodVelocityObserver(platform, settings.control.velocity,
                                                self.dynamics.home_mass)
        self.adaptive = self.name in ADAPTIVE
        self.last_k: int | None = None       # the sample of the previous step

    def warm_up(self) -> None:
        """One step of a throwaway copy, so numba loads (or compiles) the controller's kernels now
        and not in the first control period that acts: measured 0.3 s on the loaded 2-core VM, 15x
        the plant's command watchdog. Real time only (lockstep waits anyway); this core's own state
        is untouched."""
        if self.controller is None:
            return
        air = self.settings.platform.air
        p_mid = 0.5 * (air.supply_pressure + air.atmospheric_pressure)    # any valid chamber state
        m = measurement_of(0, self.dt, self.trajectory.position[0], np.full(3, p_mid), np.full(3, p_mid),
                           air.supply_pressure)
        theta = self.controller.initial_theta if self.adaptive else None
        theta_b = np.zeros(3) if self.adaptive else None
        warm = copy.deepcopy(self)
        warm.step(0, m, theta, theta_b, first=True)
        # and the kernel of a reference off the plan (the rejoin after a hold)
        plan = self.trajectory.reference(0)
        warm.step(1, m, theta, theta_b, reference=replace(plan, position=plan.position + 1e-4))

    def step(self, k: int, measurement: Measurement, theta=None, theta_b=None,
             first: bool = False, reference=None, velocity=None) -> np.ndarray:
        """u(k) (a copy) from measurement(k), desired(k) and the estimate of step k-1.
        ``first``: the first sample this controller sees (k = 0, or later in real time); the
        observer starts there at rest, or at ``velocity`` (m/s, the rods' known motion).
        ``reference``: None to follow the plan's desired(k) (the precomputed model, as the
        in-process loop), or the reference to follow instead, e.g. the blend of
        supervisor.RejoinReference after a hold or a restart: PID and the model-based controllers
        follow it (SMC/ARC/ARCPI evaluate their model for it, arc.ReferenceModelCache.feedforward)."""
        restart = k == 0 or first
        if restart and self.observer is not None:
            self.observer.reset(measurement, velocity)
            self.controller.reset(measurement, bumpless=k > 0)     # mid-episode: a hold, a restart
        if restart and self.pid is not None:
            self.pid.reset()       # an integral from before a hold would jump the valves off null
        # Real time skips samples that came late: integrate over the time that really passed.
        missed = 0 if restart or self.last_k is None else max(k - self.last_k - 1, 0)
        self.last_k = k
        dt = self.dt * (missed + 1)
        traj = self.trajectory
        if self.pid is not None:
            x_d, v_d = ((traj.position[k], traj.velocity[k]) if reference is None
                        else (reference.position, reference.velocity))
            u = self.pid.step(measurement.rod_position, x_d, v_d, dt,
                              (measurement.pressure_a - self.k_area * measurement.pressure_b) / H_P)
        else:
            velocity = self.observer.update(measurement, missed)
            theta_a, theta_b = (theta, theta_b) if self.adaptive else (None, None)
            if reference is None:
                u = self.controller.step_at(measurement, velocity, traj, k, theta_a, theta_b, dt)
            else:
                u = self.controller.step(measurement, velocity, reference, theta_a, theta_b, dt)
        return np.array(u, dtype=float, copy=True)


class EstimatorCore:
    """The online estimator's side of one adaptive episode (ARC or ARCPI)."""

    def __init__(self, episode: c.Episode, settings, trajectory, identified: dict | None):
        platform = settings.platform
        self.settings = settings
        self.dt = platform.simulation.control_period
        body = body_of(identified) if episode.controller == "ARCPI" else nominal_body(settings)
        controller = build_controller(episode.controller, settings, body)
        dynamics = controller.reference_model.prepare(trajectory)
        self.observer = RodVelocityObserver(platform, settings.control.velocity, dynamics.home_mass)
        if episode.controller == "ARCPI":
            theta0 = np.asarray(identified["theta0"], float).reshape(3, 3)
            if settings.rigid_body:
                theta0 = residual_theta0(theta0, dynamics)
        else:
            theta0 = controller.initial_theta
        self.estimator = OnlineEstimator(settings.estimation, dynamics.equivalent_mass,
                                         H_P * platform.cylinder.bore_area, theta0, np.zeros(3),
                                         dt=self.dt)
        self.model = controller.model
        self.static = (dynamics.static_force if settings.rigid_body
                       else np.zeros((len(trajectory), 3)))
        self.u_applied = np.full(3, platform.valve.null_voltage)
        self.p_l, self.q_l, self.f_p = np.zeros(3), np.zeros(3), np.zeros(3)
        self.last_k: int | None = None       # the sample of the previous update

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        return self.estimator.theta.copy(), self.estimator.theta_b.copy()

    def warm_up(self) -> None:
        """One step of a throwaway copy (numba loads the kernels now, not in the first sample;
        ControllerCore.warm_up says why). Real time only; this core's state is untouched."""
        air = self.settings.platform.air
        p_mid = 0.5 * (air.supply_pressure + air.atmospheric_pressure)
        m = measurement_of(0, self.dt, np.zeros(3), np.full(3, p_mid), np.full(3, p_mid), air.supply_pressure)
        warm = copy.deepcopy(self)
        warm.step(0, m, None, first=True)
        warm.step(1, m, None)           # the first sample takes update, the next update_validated

    def step(self, k: int, measurement: Measurement, u_previous,
             first: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Fold in sample k with the voltage applied over the last period, u(k-1) (None: the
        last one known is still applied, as a real-time plant holds it)."""
        restart = k == 0 or first
        if restart:
            self.observer.reset(measurement)
        elif u_previous is not None:
            self.u_applied[:] = u_previous
        missed = 0 if restart or self.last_k is None else max(k - self.last_k - 1, 0)   # real time
        self.last_k = k
        velocity = self.observer.update(measurement, missed)
        estimator_inputs(self.model, self.u_applied, measurement.rod_position, velocity,
                         measurement.pressure_a, measurement.pressure_b, self.static[k],
                         self.p_l, self.q_l, self.f_p)
        # the estimator's filter is discretised for one period (it refuses another): a skipped
        # sample costs the regressor one period of filtering, not a wrong velocity
        # the node validated the measurement and the command where they arrived (nodes_common):
        # the estimator's own per-argument checks would only repeat that
        self.estimator.update_validated(measurement.rod_position, velocity, self.p_l, self.q_l,
                                        self.f_p, self.dt)
        return self.estimator.theta.copy(), self.estimator.theta_b_state[:, 0].copy()
