"""The closed loop, written once (no ROS): read, update, write.

Per sample k (1 kHz), in this order, wherever the loop runs:

1. ``driver.read()`` gives measurement(k) (the simulated :class:`~rps3.plant.Plant`, or a hardware
   driver);
2. :class:`ControllerStep` computes u(k) from measurement(k), desired(k) and the newest estimate
   it holds (the estimate after sample k-1 when nothing is lost);
3. ``driver.write(u)`` applies u(k) until the next sample;
4. :class:`EstimatorStep` folds in sample k with the voltage applied over the last period, u(k-1):
   the estimator never sees u(k) before it acts.

:class:`Loop` is this order over a :class:`Driver`. The in-process runner
(:func:`rps3.experiment.run_tracking`) is a Loop over the simulated plant; the controller and
estimator nodes hold the same step objects and call them as their samples arrive, so the graph in
lockstep computes what the runner computes because it runs the same objects in the same order.
In real time the driver owns the period: the controller answers each measurement with the newest
estimate it holds, and the estimator lags by as much as it must (the estimate moves slowly).

Which model each controller knows (docs/equations.md, "What each controller knows"): ARCPI the
identified rigid body and theta_0 (Eq. 51); ARC and SMC the empty board of Table 2; PID no model.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Callable, Protocol

import numpy as np

from .control.nominal import H_P, RigidBodyModel
from .control.pid import JointPID
from .control.valve_model import estimator_inputs
from .estimation import LoadEstimator, OnlineEstimator
from .plant import Measurement, Plant
from .supervisor import ControllerGuard, GuardDecision, MeasurementMonitor, RejoinReference
from .velocity import RodVelocityObserver

CONTROLLERS = ("PID", "SMC", "SMC-integral", "ARC", "ARCPI")
MODEL_BASED = ("SMC", "SMC-integral", "ARC", "ARCPI")
ADAPTIVE = ("ARC", "ARCPI")


@dataclass(frozen=True)
class Estimate:
    """The online estimate in force: theta (3, 3), rows per axis [b N s/m, A_f N, theta_3 N]
    (Eq. 11), theta_b (3,) bar/s (Eq. 12), and the load's deviation from the controller's model
    pi (4,) [kg, kg m, kg m, kg m] (rps3.estimation.LoadEstimator; None: not adapted)."""
    theta: np.ndarray
    theta_b: np.ndarray
    load: np.ndarray | None = None


@dataclass(frozen=True)
class Identified:
    """What the one-shot identification hands to ARCPI (Eqs. 50-51): the rigid-body model of board
    and load, and theta_0 (3, 3) about home, rows [b, A_f, theta_3]."""
    body: RigidBodyModel
    theta0: np.ndarray

    @classmethod
    def from_parameters(cls, parameters: dict | None) -> "Identified | None":
        """From the dict of rps3_msgs_py.convert.initial_parameters (None stays None)."""
        if parameters is None:
            return None
        body = RigidBodyModel(parameters["mass"], np.array(parameters["first_moment"], float),
                              np.array(parameters["inertia"], float))
        return cls(body, np.asarray(parameters["theta0"], float).reshape(3, 3))


def measurement_at(k: int, dt: float, rods, p_a, p_b, p_s) -> Measurement:
    """measurement(k) from its parts (rods m, chamber pressures Pa, supply Pa), at time k dt."""
    return Measurement(k * dt, np.asarray(rods, float), np.asarray(p_a, float),
                       np.asarray(p_b, float), float(p_s))


def nominal_body(settings) -> RigidBodyModel:
    """What ARC and SMC know: the board of Table 2 (plus control.yaml's nominal_load, if any)."""
    name = settings.control.nominal_load
    load = None if name == "none" else settings.platform.load(name)
    return RigidBodyModel.from_config(settings.platform.board, load)


def build_controller(name: str, settings, body: RigidBodyModel):
    """The model-based controller ``name`` (SMC, SMC-integral, ARC, ARCPI) knowing ``body``."""
    from .control.arc import ArcController
    from .control.smc import SmcController
    from .kinematics import PlatformGeometry

    platform = settings.platform
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    if name in ("SMC", "SMC-integral"):
        ctl = SmcController(settings.control, platform, geom, body, settings.rigid_body,
                            integral=(name == "SMC-integral"))
    elif name in ADAPTIVE:
        adaptation = settings.estimation.load_adaptation
        ctl = ArcController(settings.control, platform, geom, body, settings.rigid_body,
                            adaptation.inertia_per_mass if adaptation.adapts(name) else None)
    else:
        raise ValueError(f"controller {name!r}: unknown (known: {', '.join(CONTROLLERS)})")
    ctl.name = name
    return ctl


def residual_theta0(theta0, dynamics) -> np.ndarray:
    """theta_0 of Eq. (51) for a controller whose model already carries F_static.

    theta_3 = -F_L + f_n is the whole static load at home; with the rigid-body model the estimator
    sees p_L - F_static / A_a_bar, so its theta_3 starts at theta_3 + F_static(home).
    """
    theta = np.array(theta0, float, copy=True)
    theta[:, 2] += dynamics.static_force[0]
    return theta


def _known_body(name: str, settings, identified: Identified | None) -> RigidBodyModel:
    if name == "ARCPI":
        if identified is None:
            raise ValueError("ARCPI needs the identification's result (Identified)")
        return identified.body
    return nominal_body(settings)


class ControllerStep:
    """The controller's side of the loop: u(k) from measurement(k), desired(k) and an estimate.

    Holds the controller (PID, SMC, SMC-integral, ARC or ARCPI), its velocity observer and the
    plan's precomputed reference model (rps3.control.nominal.ReferenceDynamics).
    """

    def __init__(self, name: str, settings, trajectory, identified: Identified | None = None):
        platform = settings.platform
        self.name, self.settings, self.trajectory = name, settings, trajectory
        self.dt = platform.simulation.control_period
        self.k_area = platform.cylinder.annulus_area / platform.cylinder.bore_area
        self.adaptive = name in ADAPTIVE
        self.pid = self.controller = self.observer = self.dynamics = None
        if name == "PID":
            self.pid = JointPID(settings.pid, platform.valve.null_voltage, platform.valve.voltage_min,
                                platform.valve.voltage_max).reset()
        else:
            self.controller = build_controller(name, settings, _known_body(name, settings, identified))
            self.dynamics = self.controller.reference_model.prepare(trajectory)
            self.observer = RodVelocityObserver(platform, settings.control.velocity)
        self.last_k: int | None = None

    def update(self, k: int, measurement: Measurement, estimate: Estimate | None = None,
               first: bool = False, reference=None, velocity=None) -> np.ndarray:
        """u(k) (3,) V, a copy.

        Parameters
        ----------
        k : int
            Sample index in the episode.
        measurement : Measurement
            measurement(k).
        estimate : Estimate or None
            The estimate in force (ARC, ARCPI); ignored by the other controllers.
        first : bool
            The first sample this controller acts on (k = 0, or after a hold or a restart): the
            observer starts there, at rest or at ``velocity`` (3,) m/s, and the controller state
            re-initialises, bumpless (ARC.reset).
        reference : rps3.trajectory.JointReference or None
            None follows the plan's desired(k); otherwise the reference to follow instead (the
            rejoin blend of rps3.supervisor.RejoinReference).
        velocity : array_like or None
            (3,) m/s, the rods' known motion at a ``first`` sample.
        """
        restart = k == 0 or first
        if restart and self.observer is not None:
            self.observer.reset(measurement, velocity)
            self.controller.reset(measurement, bumpless=True)
        if restart and self.pid is not None:
            self.pid.reset()       # an integral from before a hold would jump the valves off null
        # samples skipped (real time): integrate over the time that really passed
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
            xdot_hat = self.observer.update(measurement, missed)
            if self.adaptive and estimate is not None:
                theta, theta_b, load = estimate.theta, estimate.theta_b, estimate.load
            else:
                theta = theta_b = load = None
            if reference is None:
                u = self.controller.step_at(measurement, xdot_hat, traj, k, theta, theta_b, dt,
                                            load)
            else:
                u = self.controller.step(measurement, xdot_hat, reference, theta, theta_b, dt,
                                         load)
        return np.array(u, dtype=float, copy=True)

    def warm_up(self) -> None:
        """Two steps of a throwaway copy, so that numba loads (or compiles) the controller's kernels
        now and not in the first control period that acts (0.3 s from the cache on this 2-core
        machine, tens of seconds to compile); this step's own state is untouched."""
        if self.controller is None:
            return
        m = _any_valid_measurement(self.settings, self.trajectory.position[0])
        load = (np.zeros(4) if self.adaptive
                and self.controller.reference_model.load_regressor(self.trajectory) is not None
                else None)
        estimate = (Estimate(self.controller.initial_theta, np.zeros(3), load) if self.adaptive
                    else None)
        warm = copy.deepcopy(self)
        warm.update(0, m, estimate, first=True)
        plan = self.trajectory.reference(0)          # and a reference off the plan (a rejoin)
        warm.update(1, m, estimate, reference=replace(plan, position=plan.position + 1e-4))


class EstimatorStep:
    """The online estimator's side of the loop (ARC, ARCPI): folds in sample k with u(k-1)
    (Eqs. 13-21), with a velocity observer of its own (the same one the controller holds), and
    the carried load beside theta when estimation.yaml ``load_adaptation`` is on."""

    def __init__(self, name: str, settings, trajectory, identified: Identified | None = None):
        if name not in ADAPTIVE:
            raise ValueError(f"controller {name!r}: only {' and '.join(ADAPTIVE)} estimate online")
        platform = settings.platform
        self.settings = settings
        self.dt = platform.simulation.control_period
        controller = build_controller(name, settings, _known_body(name, settings, identified))
        dynamics = controller.reference_model.prepare(trajectory)
        self.observer = RodVelocityObserver(platform, settings.control.velocity)
        if name == "ARCPI":
            theta0 = identified.theta0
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
        # the load beside theta (docs/equations.md, "Load adaptation"), as the model's deviation
        self.load_regressor = controller.reference_model.load_regressor(trajectory)
        self.load: LoadEstimator | None = None
        if self.load_regressor is not None:
            board = RigidBodyModel.from_config(platform.board)
            body = controller.reference_model.body
            self.load = LoadEstimator(settings.estimation, self.dt, body.mass - board.mass,
                                      body.first_moment - board.first_moment)
        self.u_applied = np.full(3, platform.valve.null_voltage)
        self.p_l, self.q_l, self.f_p = np.zeros(3), np.zeros(3), np.zeros(3)
        self.last_k: int | None = None

    @property
    def estimate(self) -> Estimate:
        """The estimate in force (copies)."""
        return Estimate(self.estimator.theta.copy(), self.estimator.theta_b.copy(),
                        None if self.load is None else self.load.estimate)

    def update(self, k: int, measurement: Measurement, u_previous=None,
               first: bool = False) -> Estimate:
        """Fold in sample k.

        Parameters
        ----------
        k : int
            Sample index in the episode.
        measurement : Measurement
            measurement(k), already validated (rps3.supervisor.MeasurementMonitor or a simulated
            plant): the estimator's own per-argument checks would only repeat that.
        u_previous : array_like or None
            (3,) V applied over the last period, u(k-1); None: the last one known is still
            applied, as a real-time driver holds it.
        first : bool
            The first sample (k = 0, or after a restart): the observer starts there at rest.
        """
        restart = k == 0 or first
        if restart:
            self.observer.reset(measurement)
        elif u_previous is not None:
            self.u_applied[:] = u_previous
        missed = 0 if restart or self.last_k is None else max(k - self.last_k - 1, 0)
        self.last_k = k
        velocity = self.observer.update(measurement, missed)
        estimator_inputs(self.model, self.u_applied, measurement.rod_position, velocity,
                         measurement.pressure_a, measurement.pressure_b, self.static[k],
                         self.p_l, self.q_l, self.f_p)
        # G_f is discretised for one period: a skipped sample costs the regressor one period of
        # filtering, not a wrong velocity
        explained = None if self.load is None else self.load.explained(self.load_regressor.force[k])
        self.estimator.update_validated(measurement.rod_position, velocity, self.p_l, self.q_l,
                                        self.f_p, self.dt, explained)
        if self.load is not None:
            self.load.adapt(self.estimator.prediction_error_view, self.dt)
        return self.estimate

    def warm_up(self) -> None:
        """Two updates of a throwaway copy (ControllerStep.warm_up says why)."""
        m = _any_valid_measurement(self.settings, np.zeros(3))
        warm = copy.deepcopy(self)
        warm.update(0, m, first=True)
        warm.update(1, m)


@dataclass(frozen=True)
class SupervisedCommand:
    """What the supervised controller sends for one sample: ``voltages`` (3,) V (the null voltage
    while it holds) under the guard's ``decision`` (its epoch goes with the command);
    ``reference`` the reference it followed (None: the plan's desired(k)); ``accepted`` whether
    the monitor took measurement(k) (a rejected one is for no one to use)."""
    voltages: list[float]
    decision: GuardDecision
    reference: object = None
    accepted: bool = True


class SupervisedControllerStep:
    """A :class:`ControllerStep` behind the controller's own safety layer, one call per sample.

    The measurement monitor judges measurement(k) (malformed, saturated or frozen sensors, the
    pressure envelope, the tracking error); the input watchdogs (state, trajectory and, for ARC and
    ARCPI, the estimate) decide whether the controller acts or holds the null voltage; the first
    step after a hold (or at joining) re-initialises the controller under a new epoch, with the
    rejoin blend starting from where the rods are and how they move. Every harness that closes
    the loop with the safety layer calls this: the controller node, in lockstep and in real time,
    and the fault suite (rps3.fault_suite). ``safety``: rps3.config.safety.SafetyConfig;
    ``initial_epoch``: the epoch before the first command's (a new process passes one above its
    predecessor's: rps3.supervisor.ControllerGuard).
    """

    def __init__(self, step: ControllerStep, safety, initial_epoch: int = 0):
        platform = step.settings.platform
        self.step = step
        null_voltage = [platform.valve.null_voltage] * 3
        inputs = ("state", "trajectory") + (("estimate",) if step.adaptive else ())
        self.guard = ControllerGuard(safety.watchdog, null_voltage, inputs, initial_epoch=initial_epoch)
        self.monitor = MeasurementMonitor(safety, platform)
        self.rejoin = RejoinReference(safety.resume.rejoin_time, safety.resume.motion_time)
        self.first = True

    def update(self, k: int, measurement: Measurement, estimate: Estimate | None, *,
               reference=None, judge: bool = True, hold: str = "", trajectory_time: float | None = None,
               estimate_time: float | None = None, received_before: float | None = None,
               rod_motion: Callable[[], tuple | None] | None = None) -> SupervisedCommand:
        """u(k), or the null voltage while holding.

        Parameters
        ----------
        k : int
            Sample index in the episode; the sample time is ``measurement.time`` (s).
        measurement : Measurement
            measurement(k), not yet judged.
        estimate : Estimate or None
            The estimate in force (ARC, ARCPI).
        reference : rps3.trajectory.JointReference or None
            The reference to follow (live telemetry); None follows the plan's desired(k).
        judge : bool
            Check the rods against the reference (the tracking-error limit): a tracking episode.
        hold : str
            Why something outside this step holds the loop ('' for nothing): the plant/driver
            holding null for an e-stop.
        trajectory_time, estimate_time : float or None
            Sample time (s, on ``measurement.time``'s clock, as every time here) of the newest
            desired sample and of the newest estimate held: the watchdogs judge their age (None:
            none yet).
        received_before : float or None
            Real time: sample time (s) of the newest complete measurement that came after the last
            step and before this one (this step skipped it to act on the newest). The state was
            fresh then: the state watchdog judges that sample, not the gap since the last step,
            so a controller that fell behind for a few periods acts at once on the newest sample
            (integrating over the gap) instead of holding null and re-initialising, which cost
            the rods millimetres each time.
        rod_motion : callable or None
            Returns the rods' (velocity, acceleration) (3,) m/s, m/s^2 at this sample, or None
            (at rest); asked only when a re-initialisation after sample 0 needs it.
        """
        now = measurement.time
        guard, rejoin = self.guard, self.rejoin
        state = guard.dogs["state"]
        if received_before is not None and state.last_feed is not None \
                and received_before > state.last_feed:
            guard.feed("state", received_before)
        plan = reference
        if rejoin.active:
            reference = rejoin.apply(plan if plan is not None else self.step.trajectory.reference(k), now)
        desired_rod = None       # unobservable while held (the valves, not the controller, decide)
        if judge and guard.answering(now) and not hold:
            desired_rod = self.step.trajectory.position[k] if reference is None else reference.position
        verdict = self.monitor.check(measurement, desired_rod)
        reasons = (f"measurement rejected: {verdict.rejection}" if not verdict.accepted
                   else verdict.reason if verdict.safe else "")
        if hold:
            reasons = f"{reasons}; {hold}" if reasons else hold
        if trajectory_time is not None:
            guard.feed("trajectory", trajectory_time)
        if estimate_time is not None and "estimate" in guard.dogs:
            guard.feed("estimate", estimate_time)
        if state.last_feed is None:
            guard.feed("state", now)
        decision = guard.update(now, reasons)
        if verdict.accepted:
            guard.feed("state", now)      # the state is judged on the gap since the last step
        u = None
        if decision.act:
            velocity = None
            if decision.reinitialise and k > 0:
                # after a hold (or joining mid-episode): start where the rods are, as they move
                motion = rod_motion() if rod_motion is not None else None
                velocity, acceleration = motion if motion is not None else (None, None)
                start = plan if plan is not None else self.step.trajectory.reference(k)
                rejoin.start(now, start, measurement.rod_position, velocity, acceleration)
                reference = rejoin.apply(start, now)
            u = self.step.update(k, measurement, estimate, first=self.first or decision.reinitialise,
                                 reference=reference, velocity=velocity)
            self.first = False
        return SupervisedCommand(guard.command(decision, u), decision, reference, verdict.accepted)


def _any_valid_measurement(settings, rods) -> Measurement:
    air = settings.platform.air
    p_mid = 0.5 * (air.supply_pressure + air.atmospheric_pressure)
    return measurement_at(0, settings.platform.simulation.control_period, rods,
                          np.full(3, p_mid), np.full(3, p_mid), air.supply_pressure)


class Driver(Protocol):
    """The platform's side of the loop: the simulated plant, or a hardware driver."""

    def read(self) -> Measurement:
        """measurement(k), the sensors at the current sample."""

    def write(self, u: np.ndarray) -> None:
        """Apply u(k) (3,) V until the next sample."""


class SimulatedDriver:
    """The simulated :class:`~rps3.plant.Plant` as a :class:`Driver`: ``write`` advances it one
    control period under u(k)."""

    def __init__(self, plant: Plant, initial_posture=None):
        self.plant = plant
        self.measurement = plant.reset(initial_posture)

    def read(self) -> Measurement:
        return self.measurement

    def write(self, u) -> None:
        self.measurement = self.plant.step(u)


class Loop:
    """read -> ControllerStep -> write -> EstimatorStep, once per sample (module docstring)."""

    def __init__(self, driver: Driver, controller: ControllerStep,
                 estimator: EstimatorStep | None = None):
        self.driver, self.controller, self.estimator = driver, controller, estimator
        self.estimate = estimator.estimate if estimator is not None else None
        self.u_previous: np.ndarray | None = None

    def step(self, k: int, last: bool = False) -> np.ndarray:
        """Sample k: u(k) computed and applied (``last``: the episode's final sample, whose
        command is computed and recorded but nothing follows it, so the driver is not written)."""
        measurement = self.driver.read()
        u = self.controller.update(k, measurement, self.estimate)
        if not last:
            self.driver.write(u)
        if self.estimator is not None:
            self.estimate = self.estimator.update(k, measurement, self.u_previous)
        self.u_previous = u
        return u

    def run(self, samples: int, observe: Callable[[int, Measurement], None] | None = None,
            after: Callable[[int, np.ndarray, Estimate | None], None] | None = None) -> None:
        """Samples 0..samples-1; ``observe(k, measurement)`` before each step, ``after(k, u,
        estimate)`` after it."""
        for k in range(samples):
            if observe is not None:
                observe(k, self.driver.read())
            u = self.step(k, last=k == samples - 1)
            if after is not None:
                after(k, u, self.estimate)
