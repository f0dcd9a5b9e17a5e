"""The run every node of one platform shares: configuration -> scenario, settings, episodes.

ROS-free (the launcher and the analysis use it too). Every node receives the same common
parameters (:func:`rps3_graph.node.declare_common`) and derives from them, deterministically, the
same scenario, settings and trajectories, so that the graph reproduces the in-process runner of
:mod:`rps3.experiment` sample for sample.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from rps3_msgs_py import contract as c

FIRST_EPISODE_NS = 1_000_000_000    # sim time 0 means "no clock yet" to ROS; start at 1 s
EPISODE_GAP_NS = 1_000_000_000


@dataclass(frozen=True)
class RunOptions:
    scenario: str = "compound"
    platform_config: str = ""
    clock_mode: str = "lockstep"
    duration: float = 0.0               # 0: the scenario's
    identification_duration: float = 0.0
    rigid_body: bool = True
    load: str = ""                      # "": the scenario's
    seed: int = -1                      # -1: the scenario's
    cueing: str = ""                    # a telemetry file (.csv, or a bag of sensor_msgs/Imu) whose
                                        # motion cueing the tracking episodes follow ("": the scenario's)

    @classmethod
    def from_parameters(cls, values: dict) -> "RunOptions":
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in values.items() if k in known})

    def ros_parameters(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def scenario_of(options: RunOptions):
    """The scenario with the run's overrides applied (overrides skip the scenario file's >= 10 s
    rule on purpose: integration tests run a few simulated seconds)."""
    from rps3.config.scenario import load_scenario
    scenario = load_scenario(options.scenario)
    changes = {}
    if options.duration > 0.0:
        changes["duration"] = float(options.duration)
    if options.load:
        changes["load"] = options.load
    if options.seed >= 0:
        changes["seed"] = int(options.seed)
    if options.cueing:
        from rps3.cueing_input import parse_source, telemetry_duration
        changes["cueing"] = options.cueing
        live = parse_source(options.cueing)[0] == "udp"
        if live and options.duration <= 0.0:
            raise ValueError(f"cueing = {options.cueing!r}: live telemetry needs a duration (> 0 s)")
        if options.duration <= 0.0:
            changes["duration"] = telemetry_duration(options.cueing)
    if options.identification_duration > 0.0:
        ident = scenario.identification
        changes["identification"] = replace(ident, duration=float(options.identification_duration),
                                            settle_time=min(ident.settle_time,
                                                            0.5 * options.identification_duration))
    return scenario.with_options(**changes) if changes else scenario


def settings_of(options: RunOptions, configuration: dict | None = None):
    """The run's Settings: the platform from ``options``; control, estimation and pid from
    ``configuration`` (a node's declared parameters, rps3_graph.node.declare_configuration) or
    the packaged YAML files."""
    from rps3.config.control import load_control_config
    from rps3.config.estimation import load_estimation_config
    from rps3.config.pid import load_pid_config
    from rps3.config.platform import load_platform_config
    from rps3.experiment import Settings
    platform = load_platform_config(options.platform_config or None)
    period_ns = round(platform.simulation.control_period * 1e9)
    if period_ns != c.CONTROL_PERIOD_NS:
        raise ValueError(f"simulation.control_period = {platform.simulation.control_period:g} s: the "
                         f"graph's contract runs at {c.CONTROL_PERIOD_NS / 1e6:g} ms")
    if configuration is None:
        configuration = {"control": load_control_config(), "estimation": load_estimation_config(),
                         "pid": load_pid_config()}
    return Settings(platform, configuration["control"], configuration["estimation"],
                    configuration["pid"], bool(options.rigid_body))


def samples_of(duration: float, dt: float) -> int:
    """Samples of a trajectory of ``duration`` (as rps3.trajectory.build_joint_trajectory counts)."""
    return int(round(duration / dt)) + 1


def episodes(scenario, settings, controllers) -> list[c.Episode]:
    """The run's schedule: identification under PID (when ARCPI is asked for and enabled), then
    one tracking episode per controller, as :func:`rps3.experiment.run_experiment` runs them."""
    dt = settings.platform.simulation.control_period
    out: list[c.Episode] = []
    start = FIRST_EPISODE_NS
    ident_index = -1
    if "ARCPI" in controllers and scenario.identification.enabled:
        n = samples_of(scenario.identification.duration, dt)
        out.append(c.Episode(0, "identification", "PID", scenario.told_load, scenario.seed + 1000,
                             n, start))
        ident_index = 0
        start = _next_start(out[-1])
    for name in controllers:
        n = samples_of(scenario.duration, dt)
        out.append(c.Episode(len(out), "tracking", name, scenario.load, scenario.seed, n, start,
                             identification=ident_index if name == "ARCPI" else -1))
        start = _next_start(out[-1])
    if out:
        out[-1] = replace(out[-1], final=True)
    return [replace(e, initial_posture=tuple(float(v) for v in
                                             trajectory_of(e, scenario, settings).posture[0]))
            for e in out]


def _next_start(episode: c.Episode) -> int:
    end = episode.end_ns + EPISODE_GAP_NS
    return -(-end // 1_000_000_000) * 1_000_000_000      # next whole second


def live_cueing(scenario) -> bool:
    """The tracking follows live telemetry (``udp:PORT``): desired(k) is known only as it comes."""
    return scenario.cueing.startswith("udp:")


def trajectory_of(episode: c.Episode, scenario, settings):
    """The episode's checked joint trajectory (cached per process): identification's excitation,
    the scenario's trajectory, or the motion cueing of its telemetry file."""
    from rps3.experiment import trajectory_for
    if episode.phase == "identification":
        trajectory = trajectory_for(settings, scenario.identification.trajectory, scenario.identification.duration)
    elif live_cueing(scenario):
        # the reference arrives as the telemetry does (the cueing node): the plan is rest at the
        # neutral posture, where the cueing starts (the estimator's static load is taken there)
        from rps3.config.scenario import TrajectoryConfig
        trajectory = trajectory_for(settings, TrajectoryConfig(), scenario.duration)
    elif scenario.cueing:
        from rps3.cueing_input import cued_trajectory
        trajectory = cued_trajectory(scenario.cueing, settings, episode.samples)
    else:
        trajectory = trajectory_for(settings, scenario.trajectory, scenario.duration)
    if len(trajectory) != episode.samples:
        raise ValueError(f"episode {episode.index}: {episode.samples} samples announced, the "
                         f"trajectory has {len(trajectory)} (different configuration?)")
    return trajectory
