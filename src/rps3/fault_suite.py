"""The in-process fault-and-bad-input suite (issue 5, "What it must show").

For each fault scenario file in ``config/faults/`` (everything but ``suite.yaml``) the closed loop
of :mod:`rps3.experiment` runs with the safety layer in place, in this order per step k (1 kHz):

1. the plant's measurement(k) passes the :class:`~rps3.faults.FaultInjector`'s sensor faults
   (``None`` = the position sensor dropped out: the controller has nothing to answer and sends
   no command that period, as on the graph);
2. the controller node's :class:`~rps3.loop.SupervisedControllerStep` (measurement monitor,
   input watchdogs, rejoin blend, ARCPI with the identified model) computes u(k) or holds null;
3. the command goes through the plant/driver side's :class:`~rps3.supervisor.ValveCommandGate`
   (validation + ValveGuard), whose output is what the plant gets; when the gate holds on its
   watchdog or awaits a new epoch the controller re-initialises, as the node does on valve_gate;
4. the estimator node's :class:`~rps3.loop.EstimatorStep` folds in sample k with the voltage
   actually applied over the last period;
5. plant faults switch at their times and the plant advances one period.

``node_kill`` faults silence the controller (no commands: the ValveGuard's watchdog must act),
the estimator (no estimates: the ControllerGuard's) or the trajectory (no reference) and restart it
fresh at ``end``. SIGKILL of real processes, and of the recorder, are the ROS graph's tests:
:data:`GRAPH_LEVEL_FAULTS` lists what they must show.

Each scenario file states its expectation; bounds are sums of configuration terms (e.g.
``[watchdog.state_timeout, period]``: a dropout is seen once the state is older than its timeout,
and the null command applies in the same period), so the assertions follow from the configuration
and the physics, not from a measured run. The bad-input campaign then throws malformed values at
every validator during a live run and checks that none was accepted and that the valve output
stayed exactly what the good commands asked for.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .config.safety import SafetyConfig, load_safety_config
from .config.scenario import load_scenario
from .config.schema import ConfigError, _to_si, quantity, load_section, read_yaml
from .faults import FaultInjector, GRAPH_ONLY_NODES, load_fault_scenario
from .plant import Measurement, Plant, PlantDivergedError
from .safety import SupplyShutoff
from .supervisor import ValveCommandGate

FAULT_DIR = Path(__file__).parent / "config" / "faults"
SUITE_FILE = FAULT_DIR / "suite.yaml"

GRAPH_LEVEL_FAULTS = (
    # (node killed with SIGKILL and restarted, what the ROS graph test must show)
    ("controller", "valves at null within watchdog.command_timeout + one period (plant node's "
                   "ValveGuard); resumes only after the new process announces a higher epoch"),
    ("estimator", "controller commands null within watchdog.estimate_timeout + one period; resumes "
                  "with a re-initialised controller when estimates flow again"),
    ("trajectory", "controller commands null within watchdog.trajectory_timeout + one period"),
    ("recorder", "bag readable to within one chunk of the kill; rps3.bag_repair.repair_bag rebuilds "
                 "its index and metadata.yaml; messages lost <= one chunk"),
)


@dataclass(frozen=True)
class SuiteConfig:
    """``config/faults/suite.yaml``: what every fault scenario runs on."""
    scenario: str = "compound"
    load: str = "50kg"
    seed: int = quantity(3, lo=0)
    ramp_time: float = quantity(1.0, unit="s", lo=0.0, hi=10.0)
    identification_duration: float = quantity(12.0, unit="s", lo=5.0, hi=60.0)
    identification_settle: float = quantity(3.0, unit="s", lo=0.0, hi=10.0)
    end_stop_speed: float = quantity(0.1, unit="m/s", lo=0.0, lo_open=True,
                                      doc="a rod reaching its end stop faster than this hits it hard")
    tracking_margin: float = quantity(0.001, unit="m", lo=0.0, hi=0.01,
                                      doc="largest tracking error before a fault (reference_lag)")
    bad_input_duration: float = quantity(1.0, unit="s", lo=0.1, hi=10.0)


@dataclass(frozen=True)
class Expectation:
    """What a scenario file promises (``expect:``); bounds are lists of terms to add."""
    safe_state: bool
    safe_within: tuple = ()
    resumes: bool = False
    resume_within: tuple = ()
    # the supply shut-off closes after the safe state and the platform comes to rest: every rod
    # at most shutoff.motion_at_null (the creep healthy valves allow at null) from then on, within
    # rest_within of the fault's start
    rest_within: tuple = ()
    derivation: str = ""


@dataclass
class FaultScenario:
    name: str
    description: str
    duration: float
    faults: tuple
    expect: Expectation

    @property
    def start(self) -> float:
        return min(f.start for f in self.faults)

    @property
    def end(self) -> float:
        """When the last fault with an end is over (inf when one lasts to the end of the run)."""
        return max(f.end for f in self.faults)


@dataclass
class ScenarioOutcome:
    name: str
    description: str
    faults: list
    safe_time: float | None          # s after the first fault's start when the valves were at null
    safe_bound: float | None
    resume_time: float | None        # s after the last fault's end when tracking resumed
    resume_bound: float | None
    finite: bool
    max_end_stop_speed: float        # m/s of a rod while in contact with its end stop
    final_rod_error: float           # m, |x - x_d| worst rod (truth) at the end of the run
    reasons: list                    # what the safety layer said, in order (first occurrence)
    failures: list = field(default_factory=list)
    shutoff_time: float | None = None    # s after the first fault's start when the supply shut
    rest_time: float | None = None       # s after the first fault's start from which every rod rests
    rest_bound: float | None = None
    speed_after_shutoff: float = 0.0     # m/s, the fastest rod once the supply was shut

    @property
    def survived(self) -> bool:
        return not self.failures


@dataclass
class BadInputOutcome:
    tried: int = 0
    rejected: int = 0
    accepted: list = field(default_factory=list)      # bad inputs a validator let through
    valve_changed: int = 0                            # steps whose valve output a bad input altered
    invalid_outputs: int = 0                          # valve outputs that were not finite 0-10 V
    by_validator: dict = field(default_factory=dict)

    @property
    def reached_valve(self) -> int:
        return len(self.accepted) + self.valve_changed + self.invalid_outputs


@dataclass
class RecorderOutcome:
    """The recorder's writer stopped dead (what SIGKILL leaves on disk), then the bag repaired."""
    chunk_size: int
    written: int
    recovered: int
    seconds_lost: float          # recording time between the last recovered and the last written
    lost_bytes_bound: int        # the open chunk plus the writer's io buffer
    lost_bytes: int              # serialised bytes of the messages that did not survive
    readable: bool               # rosbags opened the repaired bag and read every recovered message

    @property
    def within_one_chunk(self) -> bool:
        return self.readable and self.lost_bytes <= self.lost_bytes_bound


@dataclass
class FaultSuiteReport:
    scenarios: list
    bad_inputs: BadInputOutcome
    cpu_time: float
    recorder: RecorderOutcome | None = None
    graph_level: tuple = GRAPH_LEVEL_FAULTS

    @property
    def passed(self) -> bool:
        recorder_ok = self.recorder is None or self.recorder.within_one_chunk
        return all(s.survived for s in self.scenarios) and self.bad_inputs.reached_valve == 0 \
            and recorder_ok

    @property
    def worst_time_to_safe(self) -> float | None:
        times = [s.safe_time for s in self.scenarios if s.safe_time is not None]
        return max(times) if times else None

    def summary(self) -> str:
        lines = ["fault suite (in process, ARCPI closed loop, 1 kHz):"]
        for s in self.scenarios:
            safe = "-" if s.safe_time is None else f"{s.safe_time * 1e3:6.1f} ms"
            bound = "" if s.safe_bound is None else f" (<= {s.safe_bound * 1e3:.0f})"
            resumed = "-" if s.resume_time is None else f"{s.resume_time * 1e3:.0f} ms"
            rbound = "" if s.resume_bound is None else f" (<= {s.resume_bound * 1e3:.0f})"
            lines.append(f"  {'ok  ' if s.survived else 'FAIL'} {s.name:20s} safe {safe}{bound:10s} "
                         f"resumed {resumed}{rbound}  end-stop {s.max_end_stop_speed * 1e3:5.1f} mm/s  "
                         f"final error {s.final_rod_error * 1e3:5.2f} mm")
            if s.shutoff_time is not None:
                rest = "-" if s.rest_time is None else f"{s.rest_time:.2f} s"
                rbound = "" if s.rest_bound is None else f" (<= {s.rest_bound:g})"
                lines.append(f"       supply shut {s.shutoff_time:.2f} s after the fault, at rest {rest}{rbound}, "
                             f"fastest rod meanwhile {s.speed_after_shutoff * 1e3:.0f} mm/s")
            for failure in s.failures:
                lines.append(f"       ! {failure}")
        bad = self.bad_inputs
        survived = sum(s.survived for s in self.scenarios)
        worst = self.worst_time_to_safe
        lines.append(f"faults injected {len(self.scenarios)}, survived {survived}")
        lines.append(f"bad inputs tried {bad.tried}, rejected {bad.rejected}, reaching a valve "
                     f"{bad.reached_valve} ({', '.join(f'{k} {v}' for k, v in bad.by_validator.items())})")
        for entry in bad.accepted[:5]:
            lines.append(f"       ! accepted: {entry}")
        rec = self.recorder
        if rec is not None:
            lines.append(f"recorder stopped dead (SIGKILL stand-in, chunk {rec.chunk_size / 1024:.0f} KiB): "
                         f"messages lost {rec.written - rec.recovered} of {rec.written} = "
                         f"{rec.seconds_lost:.2f} s of recording, {rec.lost_bytes} B "
                         f"(bound: one chunk + io buffer = {rec.lost_bytes_bound} B); repaired bag "
                         f"{'readable' if rec.readable else 'NOT readable'}")
        lines.append("worst time to safe state "
                     + ("-" if worst is None else f"{worst * 1e3:.1f} ms"))
        lines.append("graph-level faults (ROS graph tests): "
                     + ", ".join(f"SIGKILL {node}" for node, _ in self.graph_level))
        lines.append(f"suite {'PASSED' if self.passed else 'FAILED'} in {self.cpu_time:.1f} s CPU")
        return "\n".join(lines)


# ---- loading ------------------------------------------------------------------------------------

def load_suite_config(path: str | Path | None = None) -> SuiteConfig:
    return load_section(SuiteConfig, read_yaml(path or SUITE_FILE), "suite")


def available_fault_scenarios() -> list[str]:
    return sorted(p.stem for p in FAULT_DIR.glob("*.yaml") if p.stem != "suite")


def load_fault_file(name_or_path: str | Path) -> FaultScenario:
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = FAULT_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(f"fault scenario {name_or_path!r}: unknown (known: "
                              f"{', '.join(available_fault_scenarios())})")
    data = read_yaml(path)
    name = path.stem
    unknown = sorted(set(data) - {"description", "duration", "faults", "expect"})
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]}: unknown key (known: description, duration, faults, expect)")
    faults = load_fault_scenario(data=data)
    if not faults:
        raise ConfigError(f"{name}.faults: at least one fault is required")
    for i, fault in enumerate(faults):
        if fault.kind == "node_kill" and fault.node in GRAPH_ONLY_NODES:
            raise ConfigError(f"{name}.faults[{i}].node = {fault.node!r}: only the ROS graph can kill it")
    duration = _to_si(data.get("duration", 4.0), "s", f"{name}.duration")
    if not max(f.start for f in faults) < duration <= 60.0:
        raise ConfigError(f"{name}.duration = {duration:g} s: must be after every fault's start and <= 60 s")
    raw = data.get("expect")
    if not isinstance(raw, dict):
        raise ConfigError(f"{name}.expect: required mapping (safe_state, safe_within, resumes, resume_within)")
    unknown = sorted(set(raw) - {"safe_state", "safe_within", "resumes", "resume_within", "rest_within",
                                 "derivation"})
    if unknown:
        raise ConfigError(f"{name}.expect.{unknown[0]}: unknown key")
    for key in ("safe_state", "resumes"):
        if not isinstance(raw.get(key, False), bool):
            raise ConfigError(f"{name}.expect.{key}: expected true or false")
    expect = Expectation(bool(raw["safe_state"]), tuple(raw.get("safe_within", ())),
                         bool(raw.get("resumes", False)), tuple(raw.get("resume_within", ())),
                         tuple(raw.get("rest_within", ())), str(raw.get("derivation", "")))
    if expect.safe_state and not expect.safe_within:
        raise ConfigError(f"{name}.expect.safe_within: required when safe_state is true")
    if expect.safe_state and expect.resumes and not expect.resume_within:
        raise ConfigError(f"{name}.expect.resume_within: required when resumes is true")
    return FaultScenario(name, str(data.get("description", "")), duration, faults, expect)


def load_plant_faults(name_or_path: str, lockstep: bool) -> tuple:
    """The plant faults of a fault scenario (packaged name or YAML path, the in-process suite's
    format: load_fault_file) for the graph's plant node (issue 5).

    The plant applies plant and sensor faults through the same seam as the suite
    (:class:`rps3.faults.FaultInjector`). Refused, naming the entry: ``node_kill`` (on the graph
    the launcher kills processes, not the plant) and, in lockstep, ``position_dropout`` (a lockstep
    graph waits for every sample: the controller would wait for the missing one for ever).
    """
    scenario = load_fault_file(name_or_path)
    for i, fault in enumerate(scenario.faults):
        where = f"fault_scenario {scenario.name}: faults[{i}].kind = {fault.kind!r}"
        if fault.kind == "node_kill":
            raise ConfigError(f"{where}: the plant cannot kill a node (on the graph that is the launcher's job)")
        if lockstep and fault.kind == "position_dropout":
            raise ConfigError(f"{where}: a lockstep graph waits for every sample and would stall; "
                              f"use clock_mode real_time")
    return scenario.faults


def resolve_bound(terms, safety: SafetyConfig, period: float, where: str = "bound",
                  computed: dict | None = None) -> float:
    """Sum of ``terms``: ``period``, ``watchdog.<field>``, ``monitor.<field>``, ``resume.<field>``,
    ``shutoff.<field>`` (seconds from safety.yaml), a name in ``computed`` (``reference_lag``) or a duration such as
    ``"50 ms"``."""
    total = 0.0
    for i, term in enumerate(terms):
        if term == "period":
            total += period
            continue
        if computed is not None and term in computed:
            if computed[term] is None:
                raise ConfigError(f"{where}[{i}] = {term!r}: not defined for this scenario")
            total += computed[term]
            continue
        section, _, name = str(term).partition(".")
        if name and section in ("watchdog", "monitor", "resume", "shutoff"):
            value = getattr(getattr(safety, section), name, None)
            if not isinstance(value, float) or name in ("pressure_min", "pressure_max", "supply_min",
                                                        "rod_tolerance", "tracking_error_limit",
                                                        "frozen_false_alarm", "motion_at_null"):
                raise ConfigError(f"{where}[{i}] = {term!r}: not a time in safety.yaml")
            total += value
        else:
            total += _to_si(term, "s", f"{where}[{i}]")
    return total


# ---- the closed loop with the safety layer ------------------------------------------------------

@dataclass
class SuiteContext:
    """Everything the scenarios share: configurations, trajectory and ARCPI's identified model."""
    settings: Any
    safety: SafetyConfig
    suite: SuiteConfig
    trajectory: Any
    body: Any
    theta0: np.ndarray


def build_context(safety: SafetyConfig | None = None, suite: SuiteConfig | None = None,
                  settings=None) -> SuiteContext:
    """Settings, the suite's trajectory and ARCPI's identified model (one identification run)."""
    from .experiment import Settings, run_identification, trajectory_for

    safety = safety or load_safety_config()
    suite = suite or load_suite_config()
    settings = settings or Settings.default()
    control = replace(settings.control, trajectory=replace(settings.control.trajectory,
                                                           ramp_time=suite.ramp_time))
    settings = replace(settings, control=control)
    scenario = load_scenario(suite.scenario).with_options(load=suite.load, seed=suite.seed)
    scenario = scenario.with_options(identification=replace(
        scenario.identification, duration=suite.identification_duration,
        settle_time=suite.identification_settle))
    identified = run_identification(settings, scenario)
    longest = max([load_fault_file(n).duration for n in available_fault_scenarios()]
                  + [suite.bad_input_duration])
    trajectory = trajectory_for(settings, scenario.trajectory, longest)
    return SuiteContext(settings, safety, suite, trajectory, identified.body, identified.theta0)


class _Loop:
    """One closed-loop run with the safety layer (see the module docstring for the order): the
    controller node's SupervisedControllerStep and the estimator node's EstimatorStep over the
    simulated plant, through the plant/driver side's ValveCommandGate and supply shut-off."""

    def __init__(self, ctx: SuiteContext, faults=(), seed: int | None = None):
        from .loop import ControllerStep, EstimatorStep, Identified, SupervisedControllerStep

        self.ctx = ctx
        s, platform = ctx.settings, ctx.settings.platform
        self.platform = platform
        self.dt = platform.simulation.control_period
        self.null = np.full(3, platform.valve.null_voltage)
        self.plant = Plant(platform, ctx.suite.load, seed=ctx.suite.seed if seed is None else seed)
        self.measurement = self.plant.reset(ctx.trajectory.posture[0])
        self.injector = FaultInjector(self.plant, tuple(faults), platform)
        identified = Identified(ctx.body, ctx.theta0)
        self.core = ControllerStep("ARCPI", s, ctx.trajectory, identified)
        # a restarted process starts fresh: new step objects (the controller's epochs counting on)
        self.new_controller = lambda epoch: SupervisedControllerStep(self.core, ctx.safety,
                                                                     initial_epoch=epoch)
        self.new_estimator = lambda: EstimatorStep("ARCPI", s, ctx.trajectory, identified)
        self.controller, self.estimator = self.new_controller(0), self.new_estimator()
        self.estimate = self.estimator.estimate
        self.estimate_time: float | None = None       # sample time of the newest estimate
        self.trajectory_time: float | None = None     # ... and of the newest reference
        self.gate = ValveCommandGate(platform, ctx.safety.watchdog.command_timeout)
        self.shutoff = SupplyShutoff(ctx.safety.shutoff, platform.valve.null_voltage, self.dt)
        self.applied = self.null.copy()
        self.good = None                       # last accepted measurement
        self.was_silent = {"controller": False, "estimator": False, "trajectory": False}
        self.reasons: list[str] = []
        self.controller_restarts = 0
        self._reason_keys: set[str] = set()
        self.k = 0

    @property
    def guard(self):
        return self.controller.guard

    @property
    def monitor(self):
        return self.controller.monitor

    def _note(self, reason: str) -> None:
        """Keep each distinct cause once (its first wording; the ages in ms change every step)."""
        key = "".join(c for c in reason if not c.isdigit())
        if reason and key not in self._reason_keys and len(self.reasons) < 20:
            self._reason_keys.add(key)
            self.reasons.append(reason)

    def step(self, before_gate=None) -> dict:
        """One control period; returns what the step decided (for the checks)."""
        from .supervisor import GATE_ESTOP, GateStatus

        k, now = self.k, self.plant.time
        inj = self.injector
        ref = self.ctx.trajectory.reference(k)
        silent = {node: inj.silenced(node, now) for node in self.was_silent}
        restarted = {node: self.was_silent[node] and not silent[node] for node in silent}
        self.was_silent = silent
        if not silent["trajectory"]:
            self.trajectory_time = now

        # 1.-3. measurement(k) through the sensor faults; the controller (unless killed: no
        # command, as a dead process sends none; a dropped measurement, none either) behind its
        # safety layer; its command through the plant side's gate
        raw = inj.corrupt(self.measurement)
        if restarted["controller"]:
            self.controller_restarts += 1
            self.controller = self.new_controller(self.guard.epoch)
        accepted = False
        if raw is not None and not silent["controller"]:
            valves = self.gate.guard            # held for an e-stop: the controller holds too
            command = self.controller.update(
                k, raw, self.estimate, hold=valves.reason if valves.safe and valves.estop else "",
                trajectory_time=self.trajectory_time, estimate_time=self.estimate_time)
            self._note(command.decision.reason)
            self._note(self.monitor.reason_text())
            accepted = command.accepted
            self.gate.receive(now, command.voltages, now, command.decision.epoch)
        elif raw is not None:
            accepted = True                  # the estimator node takes what the sensors send
        if accepted:
            self.good = raw
        if before_gate is not None:
            before_gate(self, now)
        output = np.asarray(self.gate.output(now), dtype=float)
        gate = GateStatus.of(self.gate.guard, now, 0)
        if gate.holding and gate.reason != GATE_ESTOP and self.guard.acting:
            # the plant side holds on its watchdog or awaits a new epoch: re-initialise, as the
            # controller node does on that valve_gate report
            self.guard.request_reinitialisation(f"plant/driver holds null ({gate.reason})")
        self._note(self.gate.guard.reason if self.gate.guard.safe else "")
        if self.shutoff.update(now, output, self.measurement.rod_position, self.gate.guard.estop) \
                and not self.plant.supply_shut:
            self.plant.set_supply_shutoff(True)
            self._note(f"supply shut: {self.shutoff.reason}")

        # 4. estimator (unless killed): sample k with the voltage applied over the last period
        if restarted["estimator"]:
            self.estimator = self.new_estimator()
        if accepted and not silent["estimator"]:
            self.estimate = self.estimator.update(k, raw, self.applied, first=restarted["estimator"])
            if np.isfinite(self.estimate.theta).all():
                self.estimate_time = now
        self.applied = output

        # 5. plant
        inj.before_step(now)
        self.measurement = self.plant.step(output)
        self.k += 1
        return {"time": now, "output": output, "reference": ref}


def reference_lag(scenario: FaultScenario, ctx: SuiteContext) -> float | None:
    """For a stuck valve: the latest time its rod can still be within tracking_error_limit.

    A stuck spool gives its rod a constant opening, hence (about) a constant speed v_s - zero when
    it sticks inside the dead zone, anything up to the valve's flow limit otherwise. Its tracking
    error is then e(t) = x_d(t) - x_d(t_f) - v_s (t - t_f) + e_0 with |e_0| <= tracking_margin.
    Whatever v_s is, the error exceeds the limit once no straight line through (t_f, x_d(t_f))
    stays within limit + margin of the reference: the first T where
    min over v_s of max over [t_f, t_f + T] of |x_d(t) - x_d(t_f) - v_s (t - t_f)| >= limit + margin
    (searched over v_s in +-0.5 m/s, 0.5 mm/s steps). None when the scenario has no stuck valve.
    """
    traj, dt = ctx.trajectory, ctx.settings.platform.simulation.control_period
    distance = ctx.safety.monitor.tracking_error_limit + ctx.suite.tracking_margin
    speeds = np.arange(-0.5, 0.5 + 1e-12, 5e-4)
    lags = []
    for fault in scenario.faults:
        if fault.kind != "stuck_valve":
            continue
        k0 = int(round(fault.start / dt))
        k1 = min(len(traj), k0 + int(round(scenario.duration / dt)))
        tau = np.arange(k1 - k0) * dt
        rel = traj.position[k0:k1, fault.valve] - traj.position[k0, fault.valve]
        deviation = np.abs(rel[None, :] - speeds[:, None] * tau[None, :])
        best = np.maximum.accumulate(deviation, axis=1).min(axis=0)
        beyond = best >= distance
        lags.append(float(np.argmax(beyond)) * dt if beyond.any() else math.inf)
    return min(lags) if lags else None


def _contact_speed(truth, half_stroke: float) -> float:
    """Largest rod speed among rods touching their end stop (0 when none does)."""
    touching = np.abs(truth.end_stop_force) > 0.0
    return float(np.max(np.abs(truth.rod_velocity[touching]))) if touching.any() else 0.0


def run_fault_scenario(scenario: FaultScenario, ctx: SuiteContext) -> ScenarioOutcome:
    """Run one fault scenario and check what its file promises."""
    period = ctx.settings.platform.simulation.control_period
    expect = scenario.expect
    computed = {"reference_lag": reference_lag(scenario, ctx)}
    safe_bound = resolve_bound(expect.safe_within, ctx.safety, period,
                               f"{scenario.name}.expect.safe_within", computed) \
        if expect.safe_state else None
    resume_bound = resolve_bound(expect.resume_within, ctx.safety, period,
                                 f"{scenario.name}.expect.resume_within") if expect.resume_within else None
    rest_bound = resolve_bound(expect.rest_within, ctx.safety, period,
                               f"{scenario.name}.expect.rest_within", computed) if expect.rest_within else None
    loop = _Loop(ctx, scenario.faults)
    half = loop.plant.model.geometry.half_stroke
    steps = int(round(scenario.duration / period))
    start, end = scenario.start, scenario.end
    safe_time = resume_time = None
    held_after_start = False
    finite = True
    max_contact = 0.0
    failures = []
    last_hold = None
    shutoff_time = rest_time = None
    speed_after_shutoff = 0.0
    try:
        for _ in range(steps):
            info = loop.step()
            t, out = info["time"], info["output"]
            truth = loop.plant.ground_truth()
            if loop.plant.supply_shut:
                if shutoff_time is None:
                    shutoff_time = t - start
                speed = float(np.max(np.abs(truth.rod_velocity)))
                speed_after_shutoff = max(speed_after_shutoff, speed)
                if speed > ctx.safety.shutoff.motion_at_null:
                    rest_time = None
                elif rest_time is None:
                    rest_time = t - start
            if not np.isfinite(out).all() or not np.isfinite(loop.estimator.estimator.theta).all():
                finite = False
            at_null = bool(np.array_equal(out, loop.null))
            if t >= start - 1e-9 and at_null:
                held_after_start = True
                last_hold = t
                if safe_time is None:
                    safe_time = t - start
            if (t >= end - 1e-9 and resume_time is None and not at_null and loop.guard.acting
                    and held_after_start):
                resume_time = t - end
            max_contact = max(max_contact, _contact_speed(truth, half))
    except PlantDivergedError as error:
        finite = False
        failures.append(f"plant diverged: {error}")
    truth = loop.plant.ground_truth()
    final_error = float(np.max(np.abs(truth.rod_position - ctx.trajectory.position[loop.k - 1])))

    if not finite:
        failures.append("a non-finite value appeared (valve output, estimate or plant state)")
    if expect.safe_state:
        if safe_time is None:
            failures.append("never reached the safe state (valves at null)")
        elif safe_time > safe_bound + 1e-9:
            failures.append(f"safe state after {safe_time * 1e3:.1f} ms > {safe_bound * 1e3:.1f} ms")
    elif held_after_start:
        failures.append(f"went to the safe state ({loop.reasons[-1] if loop.reasons else '?'}) "
                        f"where the scenario expects to ride the fault out")
    if expect.resumes:
        if resume_time is None and expect.safe_state:
            failures.append("tracking did not resume")
        elif resume_time is not None and resume_time > resume_bound + 1e-9:
            failures.append(f"resumed after {resume_time * 1e3:.0f} ms > {resume_bound * 1e3:.0f} ms")
        if not loop.guard.acting or loop.monitor.safe:
            failures.append(f"not tracking at the end of the run ({loop.guard.reason})")
        limit = ctx.safety.monitor.tracking_error_limit
        if final_error > limit:
            failures.append(f"final tracking error {final_error * 1e3:.1f} mm > {limit * 1e3:.0f} mm")
    elif expect.safe_state and last_hold is not None and loop.guard.acting and not at_null:
        failures.append("resumed where the scenario expects the safe state to hold")
    if expect.rest_within:
        if shutoff_time is None:
            failures.append("the supply shut-off never closed")
        elif rest_time is None or rest_time > rest_bound + 1e-9:
            failures.append(f"the platform did not come to rest (every rod at most "
                            f"{ctx.safety.shutoff.motion_at_null * 1e3:.0f} mm/s) "
                            f"within {rest_bound:.1f} s of the fault")
        if speed_after_shutoff > ctx.suite.end_stop_speed:
            failures.append(f"a rod dropped at {speed_after_shutoff * 1e3:.0f} mm/s with the supply shut "
                            f"(limit {ctx.suite.end_stop_speed * 1e3:.0f} mm/s)")
    if max_contact > ctx.suite.end_stop_speed:
        failures.append(f"hit an end stop at {max_contact * 1e3:.0f} mm/s "
                        f"(limit {ctx.suite.end_stop_speed * 1e3:.0f} mm/s)")
    return ScenarioOutcome(scenario.name, scenario.description,
                           [f"{f.kind}@{f.start:g}s" for f in scenario.faults], safe_time, safe_bound,
                           resume_time, resume_bound, finite, max_contact, final_error,
                           list(loop.reasons), failures, shutoff_time, rest_time, rest_bound,
                           speed_after_shutoff)


# ---- the bad-input campaign ---------------------------------------------------------------------

def _bad_commands(null: list[float], vmin: float, vmax: float):
    """(description, voltages, stamp offset s, names) of malformed valve command messages."""
    good_names = ["valve_1", "valve_2", "valve_3"]
    out = []
    for i in range(3):
        for value, what in ((math.nan, "NaN"), (math.inf, "inf"), (-math.inf, "-inf"),
                            (vmin - 0.1, "below range"), (vmax + 0.01, "above range"), (1e308, "huge")):
            v = list(null)
            v[i] = value
            out.append((f"voltage[{i}] {what}", v, 0.0, good_names))
    out += [("2 voltages", null[:2], 0.0, good_names), ("4 voltages", null + [5.0], 0.0, good_names),
            ("no voltages", [], 0.0, good_names), ("None", None, 0.0, good_names),
            ("string voltage", ["5.0", "x", 5.0], 0.0, good_names),
            ("unknown name", null, 0.0, ["valve_1", "valve_X", "valve_3"]),
            ("names reordered", null, 0.0, ["valve_2", "valve_1", "valve_3"]),
            ("names missing", null, 0.0, ["valve_1", "valve_2"]),
            ("stamp backwards", null, -0.005, good_names),
            ("stamp NaN", null, math.nan, good_names)]
    return out


def _bad_measurements(m: Measurement, full_scale: float, rod_limit: float):
    """(description, measurement) of malformed measurements derived from a good one."""
    rep = lambda **kw: replace(m, **kw)
    out = []
    for i in range(3):
        for value, what in ((math.nan, "NaN"), (math.inf, "inf"), (rod_limit + 1e-3, "beyond stroke")):
            rods = m.rod_position.copy()
            rods[i] = value
            out.append((f"rod_position[{i}] {what}", rep(rod_position=rods)))
        for name in ("pressure_a", "pressure_b"):
            for value, what in ((math.nan, "NaN"), (-1.0, "negative"), (full_scale * 1.01, "above full scale")):
                p = getattr(m, name).copy()
                p[i] = value
                out.append((f"{name}[{i}] {what}", rep(**{name: p})))
    out += [("rod_position 2 values", rep(rod_position=m.rod_position[:2])),
            ("pressure_a 4 values", rep(pressure_a=np.append(m.pressure_a, 1e5))),
            ("supply NaN", rep(supply_pressure=math.nan)),
            ("supply negative", rep(supply_pressure=-1.0)),
            ("time backwards", rep(time=m.time - 0.002)),
            ("time NaN", rep(time=math.nan)),
            ("missing", None)]
    return out


def run_bad_input_campaign(ctx: SuiteContext) -> BadInputOutcome:
    """A live ARCPI run during which every validator is fed malformed input at every step.

    Per step: the good command goes to the gate, then one malformed command and one malformed
    measurement arrive (cycling through the lists); the valve output must be exactly what the good
    command alone gives (computed first), and every malformed input must be refused. Then the
    estimator's, the workspace's and the trajectory's validators are tried once per kind.
    """
    from .estimation import EstimatorInputError
    from .kinematics import WorkspaceError, inverse_kinematics
    from .trajectory import TrajectoryError, build_joint_trajectory
    from .config.scenario import SineConfig, TrajectoryConfig

    outcome = BadInputOutcome()
    loop = _Loop(ctx)
    platform = loop.platform
    vmin, vmax = platform.valve.voltage_min, platform.valve.voltage_max
    commands = _bad_commands(list(loop.null), vmin, vmax)
    rod_limit = loop.monitor.rod_limit

    def count(validator: str, description: str, refused: bool) -> None:
        outcome.tried += 1
        outcome.by_validator[validator] = outcome.by_validator.get(validator, 0) + 1
        if refused:
            outcome.rejected += 1
        else:
            outcome.accepted.append(f"{validator}: {description}")

    def inject(loop_, now):
        k = loop_.k
        before = loop_.gate.output(now)
        description, voltages, offset, names = commands[k % len(commands)]
        ok = loop_.gate.receive(now, voltages, now + offset, loop_.guard.epoch, names)
        count("valve command", description, not ok)
        if loop_.gate.output(now) != before:
            outcome.valve_changed += 1
        if loop_.good is not None:
            bad = _bad_measurements(loop_.good, loop_.monitor.full_scale, rod_limit)
            description, m = bad[k % len(bad)]
            causes = loop_.monitor.causes
            verdict = loop_.monitor.check(m, None)
            count("measurement", description, not verdict.accepted)
            if loop_.monitor.causes != causes:      # a refused sample must not move the fault state
                outcome.valve_changed += 1

    steps = int(round(ctx.suite.bad_input_duration / loop.dt))
    for _ in range(steps):
        info = loop.step(before_gate=inject)
        out = info["output"]
        if not (np.isfinite(out).all() and (out >= vmin).all() and (out <= vmax).all()):
            outcome.invalid_outputs += 1

    est = loop.estimator.estimator
    theta = est.theta.copy()
    good = (np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    for i, name in enumerate(("x", "xdot_hat", "p_L", "q_L", "F_p")):
        for value, what in ((math.nan, "NaN"), (math.inf, "inf")):
            args = [a.copy() for a in good]
            args[i][1] = value
            try:
                est.update(*args, loop.dt)
                refused = False
            except EstimatorInputError:
                refused = True
            count("estimator", f"{name} {what}", refused and np.array_equal(est.theta, theta))
        args = [a.copy() for a in good]
        args[i] = args[i][:2]
        try:
            est.update(*args, loop.dt)
            refused = False
        except EstimatorInputError:
            refused = True
        count("estimator", f"{name} 2 values", refused)

    geom = loop.plant.model.geometry
    for posture, what in (([0.6, 0.0, 0.0], "roll beyond max tilt"), ([0.0, -0.6, 0.0], "pitch beyond"),
                          ([0.0, 0.0, 0.2], "heave beyond stroke"), ([math.nan, 0.0, 0.0], "NaN roll")):
        try:
            inverse_kinematics(geom, np.array(posture), check=True)
            refused = False
        except (WorkspaceError, ValueError):
            refused = True
        count("workspace", what, refused)
    too_far = TrajectoryConfig(heave=(SineConfig(amplitude=0.15, frequency=0.5),))
    try:
        build_joint_trajectory(geom, too_far, 2.0, loop.dt, ctx.settings.control.trajectory)
        refused = False
    except TrajectoryError:
        refused = True
    count("trajectory", "heave 150 mm amplitude leaves the strokes", refused)
    return outcome


RECORDED_STREAMS = (
    # (topic, JointState values per message) shaped like the graph's 1 kHz streams (contract.py)
    ("joint_states", 3), ("pressures", 7), ("valve_voltages", 3), ("estimates", 12),
    ("desired", 24), ("ground_truth", 60),
)


def run_recorder_kill(chunk_size: int = 1 << 20, duration: float = 3.0, kill_at: float = 2.5,
                      rate: float = 1000.0) -> RecorderOutcome:
    """The recorder's :class:`rps3.bag.BagWriter` stops dead at ``kill_at``: the bytes on disk at
    that moment (what SIGKILL leaves - the process's io buffer and open chunk die with it) are
    copied and repaired with :func:`rps3.bag_repair.repair_bag`, then read back with rosbags.

    The default ``chunk_size`` is the recorder node's default. Lost data is bounded by one chunk
    plus the writer's io buffer; the issue asks for "about one second" at most, which holds when a
    chunk holds no more than a second of the streams.
    """
    import io
    import shutil
    import tempfile

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from .bag import BagWriter, qos_profile_dict
    from .bag_repair import repair_bag

    if not 0.0 < kill_at < duration:
        raise ValueError(f"kill_at = {kill_at:g} s: must lie inside the recording (0, {duration:g}) s")
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    qos = [qos_profile_dict("reliable", "volatile", 100)]
    period_ns = int(round(1e9 / rate))
    t0 = 1_700_000_000 * 10 ** 9
    sizes: dict[int, int] = {}
    with tempfile.TemporaryDirectory(prefix="rps3-recorder-") as tmp:
        live = Path(tmp) / "live"
        writer = BagWriter(live, chunk_size=chunk_size)
        for topic, _ in RECORDED_STREAMS:
            writer.add_topic(f"/{topic}", "sensor_msgs/msg/JointState", qos)
        steps = int(round(duration * rate))
        killed = None
        written = 0
        for k in range(steps):
            stamp = t0 + k * period_ns
            for topic, count in RECORDED_STREAMS:
                msg = JointState(header=Header(stamp=Time(sec=stamp // 10 ** 9, nanosec=stamp % 10 ** 9),
                                               frame_id=""),
                                 name=[f"{topic}_{i}" for i in range(count)],
                                 position=np.linspace(0.0, 1.0, count) + k * 1e-6,
                                 velocity=np.array([], float), effort=np.array([], float))
                raw = store.serialize_cdr(msg, "sensor_msgs/msg/JointState")
                writer.write(f"/{topic}", stamp, raw)
                sizes[stamp] = sizes.get(stamp, 0) + len(raw)
                written += 1
            if killed is None and k + 1 >= kill_at * rate:
                killed = Path(tmp) / "killed"
                killed.mkdir()
                shutil.copyfile(live / writer.file_name, killed / "killed_0.mcap")   # what is on disk
                last_written = stamp
                written_at_kill = written
                break
        report = repair_bag(killed)
        recovered = report.total_messages
        last = report.last_timestamp_ns if report.last_timestamp_ns is not None else t0 - period_ns
        lost_bytes = sum(size for stamp, size in sizes.items() if stamp > last)
        readable = True
        try:
            with AnyReader([killed], default_typestore=store) as reader:
                readable = sum(1 for _ in reader.messages()) == recovered
        except Exception:
            readable = False
        writer.close()
    # BagWriter writes through a default BufferedWriter: its buffer dies with the process.
    return RecorderOutcome(chunk_size, written_at_kill, recovered, (last_written - last) / 1e9,
                           chunk_size + io.DEFAULT_BUFFER_SIZE, lost_bytes, readable)


def run_fault_suite(names=None, safety: SafetyConfig | None = None, suite: SuiteConfig | None = None,
                    progress=None, context: SuiteContext | None = None) -> FaultSuiteReport:
    """Every fault scenario (or ``names``) plus the bad-input campaign; see the module docstring.

    ``context`` (from :func:`build_context`) skips the identification run when given.
    """
    started = _time.process_time()
    ctx = context or build_context(safety, suite)
    names = list(names) if names is not None else available_fault_scenarios()
    outcomes = []
    for i, name in enumerate(names):
        if progress is not None:
            progress(f"[{i + 1}/{len(names) + 1}] fault {name}")
        outcomes.append(run_fault_scenario(load_fault_file(name), ctx))
    if progress is not None:
        progress(f"[{len(names) + 1}/{len(names) + 1}] bad inputs")
    bad = run_bad_input_campaign(ctx)
    if progress is not None:
        progress("recorder stopped dead")
    recorder = run_recorder_kill()
    return FaultSuiteReport(outcomes, bad, _time.process_time() - started, recorder)
