"""The paper's experiment protocol, in process (no ROS): identification, tracking, error analysis.

:func:`run_experiment` is a pure function of a :class:`~rps3.config.scenario.Scenario` (and the
configurations): the plant's sensor noise is seeded from ``scenario.seed``, everything else is
deterministic, so the same scenario gives the same tables to the last digit.

Per step k of the tracking loop (1 kHz), in this order (the ROS graph reproduces it):

1. measurement(k) from the plant; the velocity observer folds it in;
2. the controller computes u(k) from measurement(k), desired(k) and the estimate of step k-1;
3. the online estimator folds in sample k: x(k), xdot_hat(k), p_L(k) and the nominal q_L of the
   voltage applied over the last period, u(k-1) (the estimator never sees u(k) before it acts);
4. the plant advances one period under u(k).

Step 1 of the paper's protocol (Sec. 4): the platform carrying the load the controller is told
about (``scenario.told_load``) follows a compound-sine excitation under the PID; the samples go to
:func:`rps3.identification.identify`, whose Phi_c gives ARCPI its rigid-body model (M_e, gravity
moments) and theta_0 (Eq. 51). ARC starts from theta_hat(0) = [100, 20, 10] with the empty board's
model; SMC (and SMC-integral, its integral-surface variant) uses the empty board's model with fixed
nominal parameters; PID knows no model (it feeds back rod positions and high-passed load
pressures). Every model-based controller uses the empty board's mass matrix where M_e acts as a
feedback gain (control.yaml ``feedback_mass``; arc.py, "Feedback mass").

Controller names with the suffix "-paper-model" (``ARC-paper-model``, ``ARCPI-paper-model``, ...)
run the same controller with the paper's model: constant diagonal M_e, theta_3 carrying the whole
load (``Settings.rigid_body = False``), beside the rigid-body ones in the same tables.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, replace

import numpy as np

from .config.control import ControlConfig, load_control_config
from .config.estimation import EstimationConfig, load_estimation_config
from .config.pid import JointPIDConfig, load_pid_config
from .config.platform import PlatformConfig, load_platform_config
from .config.scenario import Scenario, TrajectoryConfig, split_controller
from .control.nominal import RigidBodyModel
from .kinematics import PlatformGeometry
from .loop import ADAPTIVE, ControllerStep, EstimatorStep, Identified, Loop, SimulatedDriver
from .metrics import pressure_ripple, rail_share, tracking_errors
from .plant import Plant
from .trajectory import JointTrajectory, build_joint_trajectory


@dataclass(frozen=True)
class Settings:
    """Every configuration an experiment reads (defaults: the packaged YAML files)."""
    platform: PlatformConfig
    control: ControlConfig
    estimation: EstimationConfig
    pid: JointPIDConfig
    rigid_body: bool = True          # False: the paper's constant diagonal M_e, theta_3 = whole load

    @classmethod
    def default(cls, rigid_body: bool = True) -> "Settings":
        return cls(load_platform_config(), load_control_config(), load_estimation_config(),
                   load_pid_config(), rigid_body)


@dataclass
class TrackingRecord:
    """Time series of one tracking run (1 kHz), enough for the tables and the figures."""
    controller: str
    time: np.ndarray                 # (N,) s
    posture_desired: np.ndarray      # (N,3) roll rad, pitch rad, heave m
    posture: np.ndarray              # (N,3) the plant's true posture
    rod_desired: np.ndarray          # (N,3) m
    rod_measured: np.ndarray         # (N,3) m
    voltage: np.ndarray              # (N,3) V commanded
    load_pressure: np.ndarray        # (N,3) Pa, true p_a - k p_b
    pressure_a_measured: np.ndarray  # (N,3) Pa, as the sensors gave them
    pressure_b_measured: np.ndarray
    theta: np.ndarray | None = None  # (N,3,3) estimates [b, A_f, theta_3] per axis
    theta_b: np.ndarray | None = None
    load: np.ndarray | None = None   # (N,4) load deviation [kg, kg m x3] (when the load is adapted)
    wall_time: float = 0.0

    @property
    def error(self) -> np.ndarray:
        return self.posture - self.posture_desired

    def decimated(self, step: int) -> "TrackingRecord":
        """Every ``step``-th sample (for figures; the tables use the full 1 kHz record)."""
        pick = slice(None, None, step)
        sub = lambda a: None if a is None else a[pick].copy()
        return TrackingRecord(self.controller, sub(self.time), sub(self.posture_desired),
                              sub(self.posture), sub(self.rod_desired), sub(self.rod_measured),
                              sub(self.voltage), sub(self.load_pressure),
                              sub(self.pressure_a_measured), sub(self.pressure_b_measured),
                              sub(self.theta), sub(self.theta_b), sub(self.load), self.wall_time)


@dataclass
class ControllerResult:
    name: str
    errors: dict                     # metrics.tracking_errors
    rail_share: list                 # per valve
    ripple: list                     # Pa per cylinder, > 20 Hz
    record: TrackingRecord | None = None


@dataclass
class IdentificationOutcome:
    estimated: dict
    true: dict
    theta0: np.ndarray               # (3,3) rows [b, A_f, theta_3] (Eq. 51, about home)
    body: RigidBodyModel
    condition_number: float
    relative_errors: dict = field(default_factory=dict)


@dataclass
class ExperimentResult:
    scenario: Scenario
    load: str
    load_kg: float
    seed: int
    controllers: dict                # name -> ControllerResult
    identification: IdentificationOutcome | None
    peak_to_peak: np.ndarray


# ------------------------------------------------------------------------------------------------

def geometry_of(platform: PlatformConfig) -> PlatformGeometry:
    return PlatformGeometry.from_config(platform.geometry, platform.cylinder)


_TRAJECTORY_CACHE: dict = {}


def trajectory_for(settings: Settings, spec: TrajectoryConfig, duration: float) -> JointTrajectory:
    """The checked joint trajectory (cached per process: every controller follows the same one).

    Keyed by the identity of the configuration objects (kept alive in the cache, so an id cannot
    be reused) and the trajectory's value.
    """
    key = (id(settings.platform), id(settings.control), spec, float(duration))
    hit = _TRAJECTORY_CACHE.get(key)
    if hit is None:
        if len(_TRAJECTORY_CACHE) >= 8:
            _TRAJECTORY_CACHE.pop(next(iter(_TRAJECTORY_CACHE)))
        traj = build_joint_trajectory(geometry_of(settings.platform), spec, float(duration),
                                      settings.platform.simulation.control_period,
                                      settings.control.trajectory)
        hit = (traj, settings.platform, settings.control)
        _TRAJECTORY_CACHE[key] = hit
    return hit[0]


def run_tracking(name: str, settings: Settings, trajectory: JointTrajectory, load: str, seed: int,
                 body: RigidBodyModel | None = None, theta0=None, record_theta: bool = True,
                 progress=None, plant: Plant | None = None) -> TrackingRecord:
    """Closed loop of one controller on the plant carrying ``load`` along ``trajectory``: the
    :class:`rps3.loop.Loop` over the simulated plant, recorded. ``body`` and ``theta0``: what the
    identification gave ARCPI (Eq. 51)."""
    platform = settings.platform
    n = len(trajectory)
    plant = plant if plant is not None else Plant(platform, load, seed=seed)
    driver = SimulatedDriver(plant, trajectory.posture[0])
    identified = None
    if name == "ARCPI":
        if body is None or theta0 is None:
            raise ValueError("ARCPI needs the identified body and theta0")
        identified = Identified(body, np.asarray(theta0, float))
    elif body is not None or theta0 is not None:
        raise ValueError(f"{name}: body and theta0 are what ARCPI is told; {name} knows its own model")
    controller = ControllerStep(name, settings, trajectory, identified)
    estimator = EstimatorStep(name, settings, trajectory, identified) if name in ADAPTIVE else None
    loop = Loop(driver, controller, estimator)
    home = plant.model.geometry.home_height
    k_area = platform.cylinder.annulus_area / platform.cylinder.bore_area
    state = plant.state
    rec_posture, rec_rod, rec_u, rec_pl, rec_pa, rec_pb = (np.empty((n, 3)) for _ in range(6))
    keep_theta = record_theta and estimator is not None
    rec_theta = np.empty((n, 3, 3)) if keep_theta else None
    rec_theta_b = np.empty((n, 3)) if keep_theta else None
    rec_load = np.empty((n, 4)) if keep_theta and estimator.load is not None else None
    report_every = max(1, n // 20)

    def observe(k, measurement):
        rec_posture[k, 0] = state.angles[0]
        rec_posture[k, 1] = state.angles[1]
        rec_posture[k, 2] = state.position[2] - home
        rec_pl[k] = state.pressure_a - k_area * state.pressure_b
        rec_rod[k] = measurement.rod_position
        rec_pa[k] = measurement.pressure_a
        rec_pb[k] = measurement.pressure_b

    def after(k, u, estimate):
        rec_u[k] = u
        if keep_theta:
            rec_theta[k] = estimate.theta
            rec_theta_b[k] = estimate.theta_b
            if rec_load is not None:
                rec_load[k] = estimate.load
        if progress is not None and k % report_every == 0:
            progress(k / n)

    t_start = _time.perf_counter()
    loop.run(n, observe, after)
    wall = _time.perf_counter() - t_start
    return TrackingRecord(name, trajectory.time.copy(), trajectory.posture, rec_posture,
                          trajectory.position, rec_rod, rec_u, rec_pl, rec_pa, rec_pb, rec_theta,
                          rec_theta_b, rec_load, wall)


def analyse(record: TrackingRecord, peak_to_peak, platform: PlatformConfig,
            keep_record: bool | int = True) -> ControllerResult:
    """Eq. (52) per axis plus rail share and > 20 Hz ripple (metrics.py).

    ``keep_record``: True keeps the full record, an int n > 1 keeps every n-th sample, False none.
    """
    errors = tracking_errors(record.time, record.error, peak_to_peak)
    rails = rail_share(record.time, record.voltage, platform.valve.voltage_min, platform.valve.voltage_max)
    ripple = pressure_ripple(record.time, record.load_pressure)
    if keep_record is True or keep_record == 1:
        kept = record
    elif keep_record:
        kept = record.decimated(int(keep_record))
    else:
        kept = None
    return ControllerResult(record.controller, errors, rails.tolist(), ripple.tolist(), kept)


# ------------------------------------------------------------------------------------------------
# Identification (Sec. 3.2 and 4)

def run_identification(settings: Settings, scenario: Scenario, progress=None) -> IdentificationOutcome:
    """PID on the compound excitation carrying the told load, then identify() (Eqs. 28-33, 50-51).

    The samples are what the sensors gave (quantised, noisy rod positions and pressures) after
    ``identification.settle_time``; the plant's truth is read only to report how close it got.
    """
    from .identification import IdentificationSamples, identify

    platform = settings.platform
    spec = scenario.identification
    trajectory = trajectory_for(settings, spec.trajectory, spec.duration)
    plant = Plant(platform, scenario.told_load, seed=scenario.seed + 1000)
    record = run_tracking("PID", settings, trajectory, scenario.told_load, scenario.seed + 1000,
                          progress=progress, plant=plant)
    keep = record.time >= spec.settle_time
    samples = IdentificationSamples(time=record.time[keep], rod_position=record.rod_measured[keep],
                                    pressure_a=record.pressure_a_measured[keep],
                                    pressure_b=record.pressure_b_measured[keep])
    result = identify(samples, geometry_of(platform), platform, settings.estimation)
    truth = plant.true_parameters()
    estimated = {"mass": result.mass, "first_moment": result.first_moment.tolist(),
                 "inertia": result.inertia.tolist(), "viscous": result.viscous.tolist(),
                 "coulomb": result.coulomb.tolist(), "theta0": result.theta0.tolist(),
                 "equivalent_mass": result.equivalent_mass.tolist(),
                 "condition_number": result.condition_number, "residual_rms": result.residual_rms,
                 "n_rows": result.n_rows}
    true = {"mass": truth["mass"], "first_moment": np.asarray(truth["first_moment"]).tolist(),
            "inertia": np.asarray(truth["inertia"]).tolist(),
            "viscous": np.asarray(truth["viscous"]).tolist(),
            "coulomb": np.asarray(truth["coulomb"]).tolist(), "load": scenario.told_load}
    relative = {}
    for key in ("mass", "first_moment", "inertia", "viscous", "coulomb"):
        est, tru = np.atleast_1d(estimated[key]).astype(float), np.atleast_1d(true[key]).astype(float)
        relative[key] = (np.abs(est - tru) / np.maximum(np.abs(tru), 1e-12)).tolist()
    relative["first_moment_vector"] = float(np.linalg.norm(np.subtract(estimated["first_moment"],
                                                                       true["first_moment"]))
                                            / np.linalg.norm(true["first_moment"]))
    body = RigidBodyModel(result.mass, result.first_moment.copy(), result.inertia.copy())
    return IdentificationOutcome(estimated, true, result.theta0.copy(), body,
                                 result.condition_number, relative)


# ------------------------------------------------------------------------------------------------

def run_experiment(scenario: Scenario, settings: Settings | None = None, keep_records: bool = True,
                   progress=None) -> ExperimentResult:
    """Identification (if ARCPI is asked for and enabled), tracking per controller, error analysis."""
    settings = settings or Settings.default()
    platform = settings.platform
    trajectory = trajectory_for(settings, scenario.trajectory, scenario.duration)
    identification = None
    if _needs_identification(scenario):
        identification = run_identification(settings, scenario, progress=progress)
    results = {}
    for name in scenario.controllers:
        results[name] = run_controller(name, settings, scenario, trajectory, identification,
                                       keep_records, progress)
    return ExperimentResult(scenario, scenario.load, _load_mass(platform, scenario.load),
                            scenario.seed, results, identification, trajectory.peak_to_peak)


def run_controller(name: str, settings: Settings, scenario: Scenario, trajectory=None,
                   identification: IdentificationOutcome | None = None, keep_record: bool = True,
                   progress=None) -> ControllerResult:
    """One controller's tracking run; ``name`` may carry the "-paper-model" suffix (scenario.py)."""
    trajectory = trajectory or trajectory_for(settings, scenario.trajectory, scenario.duration)
    base, paper_model = split_controller(name)
    if paper_model and settings.rigid_body:
        settings = replace(settings, rigid_body=False)
    body, theta0 = None, None
    if base == "ARCPI":
        if identification is None:
            raise ValueError("ARCPI needs an identification result (scenario.identification.enabled)")
        body, theta0 = identification.body, identification.theta0
    record = run_tracking(base, settings, trajectory, scenario.load, scenario.seed, body, theta0,
                          progress=progress)
    record.controller = name
    return analyse(record, trajectory.peak_to_peak, settings.platform, keep_record)


def _needs_identification(scenario: Scenario) -> bool:
    return scenario.identification.enabled and any(
        split_controller(n)[0] == "ARCPI" for n in scenario.controllers)


def _load_mass(platform: PlatformConfig, load: str) -> float:
    return float(platform.load(load).mass)


# ------------------------------------------------------------------------------------------------
# Several scenarios x loads x controllers, optionally on several processes

def _worker_settings(rigid_body: bool) -> Settings:
    global _WORKER_SETTINGS
    cached = globals().get("_WORKER_SETTINGS")
    if cached is None or cached.rigid_body != rigid_body:
        _WORKER_SETTINGS = Settings.default(rigid_body)
    return _WORKER_SETTINGS


def _task(job):
    kind, scenario, name, identification, rigid_body, keep = job
    settings = _worker_settings(rigid_body)
    if kind == "identify":
        return kind, scenario, name, run_identification(settings, scenario)
    return kind, scenario, name, run_controller(name, settings, scenario, None, identification, keep)


def run_matrix(scenarios, jobs: int = 1, rigid_body: bool = True, keep_record: bool | int = 10,
               progress=None) -> list[ExperimentResult]:
    """run_experiment for each scenario (loads etc. already applied), with independent runs spread
    over ``jobs`` processes. Results do not depend on ``jobs`` (every run is seeded by its scenario).
    """
    global _WORKER_SETTINGS
    scenarios = list(scenarios)
    # Read the configuration once, before the workers fork (they inherit it): every run of the
    # matrix sees the same settings even if a YAML file changes while it runs.
    settings = _worker_settings(rigid_body)
    _WORKER_SETTINGS = settings
    identified = lambda name: split_controller(name)[0] == "ARCPI"
    first = [("identify", sc, "", None, rigid_body, keep_record) for sc in scenarios
             if _needs_identification(sc)]
    first += [("track", sc, name, None, rigid_body, keep_record) for sc in scenarios
              for name in sc.controllers if not identified(name)]
    done = {}
    total = len(first) + sum(identified(n) for sc in scenarios for n in sc.controllers)
    count = 0

    def note(result):
        nonlocal count
        count += 1
        kind, sc, name, _ = result
        if progress is not None:
            progress(f"[{count}/{total}] {sc.name} {sc.load} {kind} {name}".rstrip())
        done[(kind, id(sc), name)] = result[3]

    def execute(batch):
        if jobs > 1 and len(batch) > 1:
            import multiprocessing as mp
            with mp.get_context("fork").Pool(min(jobs, len(batch))) as pool:
                for result in pool.imap_unordered(_task, batch):
                    note(_rekey(result, scenarios))
        else:
            for job in batch:
                note(_task(job))

    execute(first)
    second = [("track", sc, name, done.get(("identify", id(sc), "")), rigid_body, keep_record)
              for sc in scenarios for name in sc.controllers if identified(name)]
    execute(second)
    out = []
    for sc in scenarios:
        ptp = trajectory_for(settings, sc.trajectory, sc.duration).peak_to_peak
        controllers = {name: done[("track", id(sc), name)] for name in sc.controllers}
        out.append(ExperimentResult(sc, sc.load, _load_mass(settings.platform, sc.load), sc.seed,
                                    controllers, done.get(("identify", id(sc), "")), ptp))
    return out


def _rekey(result, scenarios):
    """A scenario that came back from a worker is a copy: map it to the caller's object."""
    kind, sc, name, value = result
    for original in scenarios:
        if original == sc:
            return kind, original, name, value
    return result
