"""The plant node: the simulated platform on the graph, and the seam a hardware driver fills.

What a driver for the real platform must do (the same topics and rules as this node):

* publish, for every sample k of an episode, stamped with the sample time t_k (``header.stamp`` on
  the episode's 1 ms grid, t_k = start + k ms; see rps3_msgs_py.contract):
  ``joint_states`` (rod positions l_i in m, 0 at mid-stroke, names rod_1..3, in ``position``) and
  ``pressures`` (absolute chamber pressures p_a,i (cap side), p_b,i (rod side) and the supply
  pressure in Pa, names chamber_a_1..3, chamber_b_1..3, supply, in ``effort``);
* accept ``valve_voltages`` (names valve_1..3, ``effort`` in V, 0-10 V) stamped t_k, the command
  computed from sample k, and apply it until the next one; refuse (drop and count) a command
  that is malformed, non-finite, out of range or stamped for another sample;
* real time (hardware): sample at 1 kHz on its own clock and hold the last valid command;
  outside the episodes, from start-up on, publish ``joint_states`` and ``pressures`` every
  millisecond of the system clock with the valves at null, as a driver publishes its sensors
  (the episodes' nodes take only their episode's samples; the simulated platform is set up anew
  for each episode, with the episode's load and seed, where a real one carries on);
  lockstep (simulation only): advance one period only when the command for t_k has arrived,
  and publish ``/clock``;
* close the supply shut-off valve when :class:`rps3.safety.SupplyShutoff` says so (an e-stop, or
  a valve that does not close: rods moving with every valve held at null), and open it again
  only on a signed e-stop reset;
* not publish ``ground_truth`` or ``true_parameters`` (the simulator's truth, analysis only).

Issue 5's safe state lives on this side of the seam: every ``valve_voltages`` message goes through
:class:`rps3.supervisor.ValveCommandGate` (names, length, finite, 0-10 V, stamps that never go
backwards, the controller's epoch in ``header.frame_id``); a refused one is counted on /diagnostics
with the field named and never applied. The valves get ``gate.output(t_k)``: the null voltage
(about 5 V, not 0 V) when no valid command came for ``watchdog.command_timeout`` (safety.yaml), while
an e-stop is latched (``estop`` topic or service), and after either until the controller announces
a new initialisation epoch. Lockstep: the plant still steps only on the command for sample k, so the
watchdog (sample time) never trips in a healthy run and the numbers are unchanged; real time: it is
what protects the platform when the controller stops.

The gate's state goes out on ``valve_gate`` (latched, on every change: passing or holding, why,
the epoch last accepted, the sample time; :class:`rps3.supervisor.GateStatus`), so a controller
learns that the valves wait for a new epoch when it missed nothing itself (a stall of this process
tripped the watchdog, or an e-stop was reset) and re-initialises.

Faults (issue 5): the ``fault_scenario`` parameter (a packaged name from src/rps3/config/faults/
or a YAML path in the same format, '' = none) applies its plant and sensor faults in every
tracking episode, times from the episode's start, through the same seam as the in-process suite
(:class:`rps3.faults.FaultInjector`: plant faults switch before the step, sensor faults corrupt
the published measurement; ground_truth stays true). A lockstep graph refuses a position dropout
(it would wait for the missing sample for ever) and every scenario refuses node kills (the
launcher's job), before the node starts.
"""
from __future__ import annotations

import json
import struct
import sys
import threading
import time
from dataclasses import replace

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert, ros
from rps3_graph.node import GraphNode, declare_command_key, describe
from rps3_graph.process import freeze_objects, run_node
from rps3_graph.run import settings_of


REAL_TIME_SUMMARY = "plant: real time:"      # the launcher repeats this line of the log
STOP_SETTLING = 0.06          # s: a 100 Hz second-order spool from a rail to within 0.05 V of null
# Below the trajectory node's leads (lockstep 1000, real time 300 samples): see status_every.
STATUS_EVERY_MAX = 250
UNSIGNED_RESET = ("an e-stop is reset only by a reset sealed with the run's key: ./rps3 estop reset "
                  "[--namespace NS] --key <run>/state/<namespace>/command.key")
OWN_CLOCK = ("use_sim_time = true: the plant owns the clock (/clock in lockstep, the wall clock in "
             "real time) and cannot run on a clock it publishes itself")


class PlantNode(GraphNode):
    def __init__(self):
        super().__init__(c.PLANT_NODE.node_name)
        self.declare_parameter("expected_subscribers", 0, describe(
            "subscriptions on joint_states to wait for before the run's first sample, the identification "
            "node's among them (one fewer when the first episode is not an identification one: that "
            "node reads identification episodes only)", 0, 64, integer=True))
        self.declare_parameter("clock_every", 10, describe(
            "publish /clock (lockstep) every this many samples: sim time for timers and logs; the "
            "1 kHz streams carry their exact sample time in their stamps", 1, 1000, integer=True))
        self.declare_parameter("status_every", 100, describe(
            "episode_status every this many samples (settable at run time; rclpy refuses a value "
            "outside the range). The trajectory node tops desired up on each episode_status and "
            f"runs dry after its lead: above {STATUS_EVERY_MAX} the controller would wait for "
            "desired and the loop stall (lockstep) or hold (real time)",
            1, STATUS_EVERY_MAX, integer=True, read_only=False))
        self.declare_parameter("timing_log", "", describe(
            "path of an .npz with per-sample wall times (publish, command arrival); '' = none"))
        self.declare_parameter("fault_scenario", "", describe(
            "fault scenario applied in each tracking episode: a packaged name (rps3 faults, "
            "src/rps3/config/faults/) or a YAML path in that format; '' = none"))
        self.declare_parameter("loop_priority", 50, describe(
            "real time: SCHED_FIFO priority of the 1 kHz loop thread (1-99; 0 = time-shared like the "
            "rest of the process). The thread sleeps every period, so it cannot starve a core; at "
            "nice -10 alone it still lost a fifth of its deadlines to other processes on 2 busy cores",
            0, 99, integer=True))
        self.declare_parameter("receive_priority", 45, describe(
            "real time: SCHED_FIFO priority (1-99; 0 = time-shared) of this process's middleware "
            "receive threads, which deliver the commands the loop takes at each deadline "
            "(rps3.scheduling.real_time_receive_threads)", 0, 99, integer=True))
        self.loop_priority = self.get_parameter("loop_priority").value
        self.receive_priority = self.get_parameter("receive_priority").value
        self.expected = self.get_parameter("expected_subscribers").value
        self.timing_log = self.get_parameter("timing_log").value
        self.clock_every = self.get_parameter("clock_every").value
        self.status_every = self.get_parameter("status_every").value
        if self.get_parameter("use_sim_time").value:
            raise ValueError(OWN_CLOCK)
        self.add_on_set_parameters_callback(self.refuse_own_clock)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.settings = settings_of(self.options, self.configuration)
        valve = self.settings.platform.valve
        self.voltage_range = (valve.voltage_min, valve.voltage_max)
        self.null_voltage = valve.null_voltage
        from rps3.supervisor import LoopTiming, ValveCommandGate
        safety = self.configuration["safety"]         # the watchdog: read at start-up
        self.gate = ValveCommandGate(self.settings.platform, safety.watchdog.command_timeout, c.VALVE_NAMES)
        from rps3.safety import SupplyShutoff
        self.shutoff = SupplyShutoff(safety.shutoff, self.null_voltage,
                                     self.settings.platform.simulation.control_period)
        self.key = declare_command_key(self)          # a command is applied only sealed with it
        from rps3.fault_suite import load_plant_faults
        fault_scenario = self.get_parameter("fault_scenario").value
        self.faults = load_plant_faults(fault_scenario, self.clock_mode == "lockstep") if fault_scenario else ()
        self.injector = None
        self.fault_events = 0
        self.loop_timing = LoopTiming(self.settings.platform.simulation.control_period)
        from rps3.supervisor import HostStalls
        self.host_stalls = HostStalls(self.settings.platform.simulation.control_period)
        self.watchdog_trips = 0
        self.commanded = False          # a valid command of the episode in force has come
        self.trips_after_stall = 0
        self.estops = 0

        self.pub_clock = self.publisher(c.CLOCK, Clock)
        self.pub_rods = self.publisher(c.JOINT_STATES, JointState)
        self.pub_pressures = self.publisher(c.PRESSURES, JointState)
        self.pub_truth = self.publisher(c.GROUND_TRUTH, JointState)
        self.pub_true_params = self.publisher(c.TRUE_PARAMETERS, String)
        self.pub_status = self.publisher(c.EPISODE_STATUS, String)
        self.pub_gate = self.publisher(c.VALVE_GATE, String)
        self.gate_key = None
        self.rods_encoder = ros.state_encoder(c.ROD_NAMES)
        self.pressures_encoder = ros.state_encoder(c.PRESSURE_NAMES)
        self.truth_encoder = ros.state_encoder(c.GROUND_TRUTH_NAMES)
        self.msg_clock = Clock()
        self.subscription(c.EPISODE, String, self.on_episode)
        # Real time: the loop takes the commands that came at each deadline, the read-update-write
        # of a driver, instead of an executor callback per command (a wake-up and the loop's lock)
        self.commands = None
        if self.clock_mode == "lockstep":
            self.subscription(c.VALVE_VOLTAGES, JointState, self.on_command, raw=True)
        else:
            self.commands = self.batch_subscription(c.VALVE_VOLTAGES, JointState)
        # An operator's e-stop must not depend on QoS flags: a volatile reader matches volatile and
        # transient-local writers, and one reader of each reliability matches every writer (the
        # CLI's `ros2 topic pub` is reliable and volatile by default; a latched or best-effort
        # e-stop button matches too)
        for reliability in ("reliable", "best_effort"):
            self.create_subscription(Bool, c.ESTOP.name, self.on_estop_topic,
                                     ros.qos_profile(c.QosSpec(reliability, "volatile", 10)))
        self.create_service(SetBool, c.ESTOP_SERVICE, self.on_estop_service)
        from rps3.authentication import ResetVerifier
        self.resets = ResetVerifier(self.key, self.get_namespace().strip("/"))
        self.subscription(c.ESTOP_RESET, String, self.on_estop_reset)
        self.gate_timer = self.create_timer(0.01, self.on_gate)

        self.episode: c.Episode | None = None
        self.plant = None
        self.k = -1
        self.waiting_for_gate = False
        self.first_episode = True
        self.command = np.full(3, self.null_voltage)
        self.rejected = 0
        self.lock = threading.Lock()
        self.realtime_thread = None
        self.last_published = -1      # stamp (ns) of the newest joint_states sample published; -1: none
        self.stop_event = threading.Event()
        self.timing = {"k": [], "publish_ns": [], "command_ns": {}, "missed": 0}
        self.report_gate(0.0, 0)                 # holding: no command yet (latched for late joiners)
        self.idle_thread = None
        self.idle_until = None                   # stamp (ns) the idle stream stops before: an episode's start
        self.idle_samples = 0
        self.idle_last_stamp = -1
        if self.clock_mode != "lockstep":
            from rps3.plant import Plant
            from rps3_graph.run import scenario_of
            scenario = scenario_of(self.options)
            self.standing = Plant(self.settings.platform, scenario.load, seed=scenario.seed)
            self.standing.reset(np.zeros(3))     # before the first episode: at home, at rest
            self.start_idle(0)
        if self.faults:
            self.get_logger().info(f"fault scenario {fault_scenario!r}: "
                                   + ", ".join(f"{f.kind} {f.start:g}-{f.end:g} s" for f in self.faults))

    # ---- episodes ----------------------------------------------------------------------------
    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        from rps3.plant import Plant
        plant = Plant(self.settings.platform, episode.load, seed=episode.seed)   # refused first:
        measurement = plant.reset(np.asarray(episode.initial_posture, float))   # an unknown load
        plant.warm_up()
        if self.clock_mode != "lockstep":
            freeze_objects()
        with self.lock:
            self.episode = episode
            self.idle_until = episode.start_ns          # real time: the idle stream ends before sample 0
            self.plant, self.measurement = plant, measurement
            self.injector = None
            self.fault_events = 0
            if self.faults and episode.phase == "tracking":
                from rps3.faults import FaultInjector
                self.injector = FaultInjector(self.plant, self.faults, self.settings.platform)
            self.k = 0
            self.command[:] = self.null_voltage
            self.waiting_for_gate = True
            self.commanded = False               # no valid command of this episode yet
        truth = self.plant.true_parameters()
        self.pub_true_params.publish(String(data=json.dumps(
            {"episode": episode.index, "load": episode.load, **_jsonable(truth)}, sort_keys=True)))
        self.get_logger().info(f"episode {episode.index} ({episode.phase}, {episode.controller}, "
                               f"{episode.samples} samples) ready")
        self.took_episode(episode.index)

    def on_gate(self) -> None:
        """Start an episode once the graph listens (the samples must not outrun the recorder)."""
        if not self.waiting_for_gate:
            return
        expected = self.expected if self.episode.phase == "identification" else max(self.expected - 1, 0)
        if self.first_episode and self.pub_rods.get_subscription_count() < expected:
            return                 # later episodes: the graph is up (and may have shrunk on purpose)
        self.first_episode = False
        self.waiting_for_gate = False
        if self.clock_mode == "lockstep":
            with self.lock:
                self.publish_sample()
        else:
            self.stop_event.clear()
            self.realtime_thread = threading.Thread(target=self.real_time_loop, daemon=True)
            self.realtime_thread.start()

    # ---- samples -----------------------------------------------------------------------------
    def publish_sample(self) -> None:
        stamp = self.episode.stamp_ns(self.k)
        m = self.measurement if self.injector is None else self.injector.corrupt(self.measurement)
        if self.clock_mode == "lockstep" and self.k % self.clock_every == 0:
            self.msg_clock.clock = ros.time_msg(stamp)
            self.pub_clock.publish(self.msg_clock)
        if self.k % self.status_every == 0:
            self.publish_status(done=False)
        if m is None:            # the position sensor dropped out (real time only): nothing to read
            m = self.measurement
        else:
            self.pub_rods.publish(ros.encode_joint_states(self.rods_encoder, stamp, m.rod_position))
            self.last_published = stamp
        self.pub_pressures.publish(ros.encode_pressures(self.pressures_encoder, stamp, m.pressure_a,
                                                        m.pressure_b, m.supply_pressure))
        self.pub_truth.publish(ros.encode_vector(self.truth_encoder, stamp,
                                                 convert.ground_truth_vector(self.plant.ground_truth())))
        if self.timing_log:
            self.timing["k"].append(self.k)
            self.timing["publish_ns"].append(time.time_ns())

    def refuse_own_clock(self, parameters):
        from rcl_interfaces.msg import SetParametersResult
        for parameter in parameters:
            if parameter.name == "use_sim_time" and parameter.value:
                return SetParametersResult(successful=False, reason=OWN_CLOCK)
        return SetParametersResult(successful=True)

    def on_parameters_set(self, parameters) -> None:
        for parameter in parameters:          # only in-range values get here (descriptor ranges)
            if parameter.name == "status_every":
                self.status_every = int(parameter.value)

    # ---- e-stop ------------------------------------------------------------------------------
    def set_estop(self, engaged: bool, reason: str) -> int:
        """Engage, or reset (a reset verified by the caller); returns the stamp (ns) of the sample
        whose step it acts on first (-1: no episode yet)."""
        with self.lock:
            if engaged:
                self.estops += 1
                self.gate.guard.trigger_estop(reason)
            else:
                self.gate.guard.reset_estop()
                self.shutoff.reset()
            stamp = -1 if self.episode is None else self.episode.stamp_ns(max(self.k, 0))
            self.report_gate(0.0 if self.episode is None else self.sample_time(), max(stamp, 0))
        self.get_logger().warning(f"e-stop {'engaged' if engaged else 'reset'}: {reason} "
                                  f"(sample t_k = {stamp} ns)")
        return stamp

    def on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.set_estop(True, "estop topic")
        else:
            self.refuse_operator("estop.data", UNSIGNED_RESET)

    def on_estop_service(self, request, response):
        if not request.data:
            self.refuse_operator("estop.data", UNSIGNED_RESET)
            response.success, response.message = False, f"refused: {UNSIGNED_RESET}"
            return response
        stamp = self.set_estop(True, "estop service")
        response.success = True
        response.message = f"e-stop latched from t_k = {stamp} ns: valves at null until a signed reset"
        return response

    def on_estop_reset(self, msg: String) -> None:
        from rps3.safety import InputRejected
        try:
            self.resets.accept(msg.data, time.time_ns())
        except InputRejected as error:
            self.refuse_operator(error.field, error.reason)
            return
        self.set_estop(False, "signed reset")

    def refuse_operator(self, field: str, reason: str) -> None:
        """An e-stop request refused: counted on /diagnostics with the field, and logged."""
        from rps3.safety import InputRejected
        self.gate.rejections.record(InputRejected(field, reason))
        self.log_throttled("warning", f"{field} refused: {reason}", 1.0)

    # ---- commands ----------------------------------------------------------------------------
    def sample_time(self) -> float:
        """The plant's clock for the watchdog: t_k of the current sample (sim time), in s."""
        return self.episode.stamp_ns(max(self.k, 0)) * 1e-9

    def on_command(self, raw: bytes, arrival: int | None = None) -> None:
        """One valve command; ``arrival``: when the middleware received it (system clock ns),
        default now."""
        from rps3.safety import InputRejected
        arrival = time.time_ns() if arrival is None else arrival
        episode = self.episode
        if episode is None:
            return
        try:
            msg = cdr.JointStateView(raw)
        except (cdr.CdrError, ValueError, IndexError) as exc:
            self.refuse(InputRejected(c.VALVE_VOLTAGES.name, f"malformed: {exc}"))
            return
        if not episode.start_ns <= msg.stamp <= episode.end_ns:
            return                               # another episode's (a transient-local replay)
        if (msg.stamp - episode.start_ns) % c.CONTROL_PERIOD_NS:
            self.refuse(InputRejected("valve_voltages.header.stamp",
                                      f"{msg.stamp} ns is not on the episode's 1 ms grid"))
            return
        k = episode.index_of(msg.stamp)
        if self.timing_log:
            self.timing["command_ns"].setdefault(k, arrival)
        lockstep = self.clock_mode == "lockstep"
        with self.lock:
            if k > self.k:                       # a command answers a sample already published
                self.refuse(InputRejected("valve_voltages.header.stamp",
                                          f"command for sample {k} is ahead of the plant's sample {self.k}"))
                return
            if lockstep and (k != self.k or self.waiting_for_gate):
                return                           # a duplicate or a replay of an older sample
            try:
                epoch = c.epoch_of(msg.frame_id)
            except ValueError as exc:
                self.refuse(InputRejected("valve_voltages.header.frame_id", str(exc)))
                return
            seal = c.seal_of(msg.frame_id)
            if seal is None:
                self.refuse(InputRejected("valve_voltages.seal", "missing: a command must be sealed "
                                          f"with the run's key ({self.key.path})"))
                return
            try:
                sealed = self.key.verify_command(seal, msg.stamp, epoch, msg.effort)
            except (TypeError, ValueError, struct.error):     # not three numbers: the gate says why
                sealed = True
            if not sealed:
                self.refuse(InputRejected("valve_voltages.seal", "does not match: not from a holder "
                                          "of the run's key"))
                return
            now = self.sample_time()
            if not lockstep:
                # Real time: a command older than the watchdog's limit is stale, whatever order
                # it arrived in (best effort may have dropped the newer ones).
                age, limit = now - msg.stamp * 1e-9, self.gate.guard.watchdog.timeout
                if age > limit:
                    self.refuse(InputRejected("valve_voltages.header.stamp",
                                              f"command for t = {msg.stamp * 1e-9:.3f} s is "
                                              f"{age * 1e3:.0f} ms old (limit {limit * 1e3:.0f} ms)"))
                    return
            if not self.gate.receive(now, msg.effort, msg.stamp * 1e-9, epoch, msg.name):
                self.log_refusal()
                return                           # never applied; lockstep waits for a valid one
            self.commanded = True
            if not lockstep:
                return                           # held by the gate until the next valid command
            if self.k >= episode.samples - 1:
                self.k = episode.samples         # episode over: wait for the next one
                self.publish_status(done=True)
                return
            self.step_plant()
            self.loop_timing.tick(time.monotonic())
            self.k += 1
            self.publish_sample()

    def step_plant(self) -> None:
        """One period from sample k under the gate's output (caller holds the lock); plant faults
        switch first, as in the in-process suite."""
        now = self.sample_time()
        output = np.asarray(self.gate.output(now))
        self.report_gate(now, self.episode.stamp_ns(self.k))
        if self.shutoff.update(now, output, self.measurement.rod_position, self.gate.guard.estop) \
                != self.plant.supply_shut:
            self.plant.set_supply_shutoff(self.shutoff.closed)
            self.log_throttled("warning", f"supply shut-off {'closed' if self.shutoff.closed else 'open'}"
                               + (f": {self.shutoff.reason}" if self.shutoff.closed else ""), 0.0)
        if self.injector is not None:
            self.injector.before_step(self.plant.time)
            self.log_faults()
        self.measurement = self.plant.step(output)

    def report_gate(self, now: float, stamp_ns: int) -> None:
        """valve_gate on every change of the gate's state (rps3.supervisor.GateStatus)."""
        from rps3.supervisor import GATE_WATCHDOG, GateStatus
        status = GateStatus.of(self.gate.guard, now, stamp_ns)
        if status.change_key != self.gate_key:
            self.gate_key = status.change_key
            # a trip is a command stream that stopped: not the wait for an episode's first command
            tripped = status.holding and status.reason == GATE_WATCHDOG and self.commanded
            if tripped:
                self.watchdog_trips += 1
                stall = self.host_stalls.explaining(time.monotonic(), self.gate.guard.watchdog.timeout)
                if stall is not None:
                    self.trips_after_stall += 1
                    status = replace(status, message=f"{status.message}, after a host stall of "
                                                     f"{stall * 1e3:.0f} ms (this plant's own loop)")
            self.pub_gate.publish(String(data=status.to_json(self.key)))
            if status.holding and (tripped or status.reason != GATE_WATCHDOG) and stamp_ns:
                self.log_throttled("warning", f"valves held at null ({status.reason}): {status.message}", 1.0)

    def log_faults(self) -> None:
        for when, what in self.injector.log[self.fault_events:]:
            self.get_logger().warning(f"fault {what} at {when:.3f} s (episode {self.episode.index})")
        self.fault_events = len(self.injector.log)

    def refuse(self, error) -> None:
        self.gate.rejections.record(error)
        self.log_refusal()

    def log_refusal(self) -> None:
        self.rejected = self.gate.rejections.total
        self.log_throttled("warning", f"valve_voltages refused: {self.gate.rejections.last_reason}", 1.0)

    def diagnostic_values(self) -> dict:
        e = self.episode
        with self.lock:
            now = self.sample_time() if e is not None else 0.0
            gate = self.gate.health(now)
            m = getattr(self, "measurement", None)
        out = {"episode": -1 if e is None else e.index, "sample": self.k,
               "valves.writers": self.count_publishers(self.resolve_topic_name(c.VALVE_VOLTAGES.name)),
               "missed_deadlines": self.timing["missed"], "estops": self.estops,
               "watchdog_trips": self.watchdog_trips,
               "watchdog_trips_after_a_host_stall": self.trips_after_stall}
        if self.clock_mode != "lockstep":
            out.update({f"loop.{k}": v for k, v in self.host_stalls.health().items()})
            out["idle_samples_published"] = self.idle_samples
        if self.injector is not None:
            out["faults"] = "; ".join(f"{what} at {when:.3f} s" for when, what in self.injector.log) or "none yet"
        out.update({f"valves.{k}": v for k, v in gate.items()})
        out.update(self.shutoff.health())
        out.update({f"loop.{k}": v for k, v in self.loop_timing.health().items()})
        if m is not None:
            p = np.concatenate([m.pressure_a, m.pressure_b])
            out["pressure_min"] = f"{p.min() / 1e5:.3f} bar"
            out["pressure_max"] = f"{p.max() / 1e5:.3f} bar"
            out["supply_pressure"] = f"{m.supply_pressure / 1e5:.3f} bar"
        return out

    def diagnostic_errors(self) -> list[str]:
        """The supply shut by a valve that does not close; more than one writer on valve_voltages:
        only the controller may command the valves, and any process of the host can publish
        well-formed commands (docs/design.md, threat model)."""
        errors = []
        if self.shutoff.closed and self.shutoff.reason != "e-stop":
            errors.append(f"supply shut: {self.shutoff.reason}")
        writers = self.count_publishers(self.resolve_topic_name(c.VALVE_VOLTAGES.name))
        if writers > 1:
            error = (f"{writers} writers on valve_voltages (one controller expected): another process "
                     f"may be commanding the valves")
            self.log_throttled("error", error, 5.0)
            errors.append(error)
        return errors

    def stop_valves(self) -> None:
        """Every stop this process catches (SIGINT, SIGTERM, the run's end) first holds the valves
        at null, as a driver must before it lets go of them: real time, the loop runs on under null
        until the spools have settled (STOP_SETTLING) and publishes it."""
        with self.lock:
            self.gate.guard.trigger_estop("the plant is stopping")
            stop_at = self.k
        thread = self.realtime_thread
        settle = int(STOP_SETTLING / self.settings.platform.simulation.control_period)
        deadline = time.monotonic() + 4 * STOP_SETTLING
        while thread is not None and thread.is_alive() and self.k < stop_at + settle and time.monotonic() < deadline:
            time.sleep(0.005)

    def publish_status(self, done: bool) -> None:
        e = self.episode
        self.pub_status.publish(String(data=json.dumps(
            {"episode": e.index, "k": min(self.k, e.samples - 1), "samples": e.samples, "done": done})))

    def real_time_loop(self) -> None:
        """1 kHz on the wall clock with absolute deadlines: sample k is published at its stamp,
        start + k ms on the system clock (its ROS time). A missed deadline, a late start included,
        steps the physics under the held command without publishing the sample (a late sample is
        worthless, and a controller answers only samples younger than the command timeout)."""
        period = c.CONTROL_PERIOD_NS
        episode = self.episode
        self.real_time_priority()
        if self.idle_thread is not None:
            self.idle_until = episode.start_ns
            self.idle_thread.join()                      # it stops before sample 0's stamp
        deadline = time.monotonic_ns() + episode.start_ns - time.time_ns()      # sample 0's
        late = time.monotonic_ns() - deadline
        if late < 0:
            self.stop_event.wait(-late * 1e-9)
        elif late >= (episode.samples - 1) * period:
            self.get_logger().error(f"episode {episode.index} ended {(late - (episode.samples - 1) * period) * 1e-6:.0f} "
                                    f"ms before the plant took it: not run (start_ns = {episode.start_ns}; "
                                    f"in real time on the system clock)")
            self.publish_status(done=True)
            return
        elif late >= period:
            self.get_logger().warning(f"episode {episode.index} started {late * 1e-6:.0f} ms after its "
                                      f"announced start: its first {late // period} samples are "
                                      f"stepped unpublished, valves at null (those the idle stream "
                                      f"published before the plant took the episode are the standing "
                                      f"platform's)")
        with self.lock:
            deadline = self.step_missed_samples(deadline, episode)
            self.publish_sample()
        deadline += period
        while not self.stop_event.is_set() and self.k < episode.samples - 1:
            now = time.monotonic_ns()
            if now < deadline:
                time.sleep((deadline - now) * 1e-9)
            woke = time.monotonic_ns()
            self.host_stalls.note((woke - deadline) * 1e-9, woke * 1e-9)
            for raw, received in self.commands.take():
                self.on_command(raw, received)
            with self.lock:
                deadline = self.step_missed_samples(deadline, episode)
                self.step_plant()
                self.loop_timing.tick(time.monotonic())
                self.k += 1
                self.publish_sample()
            deadline += period
        time.sleep(0.05)             # the last command (real time: nothing waits for it)
        self.publish_status(done=True)
        if not self.stop_event.is_set():
            self.standing = self.plant                   # the platform carries on from the episode
            self.start_idle(episode.end_ns + period)

    def real_time_priority(self) -> None:
        from rps3.scheduling import real_time_receive_threads, real_time_thread
        for parameter, priority, apply in (("loop_priority", self.loop_priority, real_time_thread),
                                           ("receive_priority", self.receive_priority,
                                            real_time_receive_threads)):
            refused = apply(priority) if priority else ""
            if refused:
                self.log_throttled("warning", f"{parameter} {priority}: {refused}; time-shared", 60.0)

    def start_idle(self, from_ns: int) -> None:
        self.idle_until = None
        self.idle_thread = threading.Thread(target=self.idle_loop, args=(from_ns,), daemon=True)
        self.idle_thread.start()

    def idle_loop(self, from_ns: int) -> None:
        """Real time, outside the episodes: the standing platform under null valves, its
        joint_states and pressures on every millisecond of the system clock from ``from_ns`` (and
        not before now), until the next episode's start (``idle_until``) or the node's stop."""
        period = c.CONTROL_PERIOD_NS
        self.real_time_priority()
        null = np.full(3, self.null_voltage)
        stamp = max(from_ns, -(-time.time_ns() // period) * period)
        offset = time.monotonic_ns() - time.time_ns()
        while not self.stop_event.is_set():
            until = self.idle_until
            if until is not None and stamp >= until:
                return
            wait = stamp + offset - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
            woke = time.monotonic_ns()
            self.host_stalls.note((woke - stamp - offset) * 1e-9, woke * 1e-9)
            self.commands.take()                 # commands answer episodes' samples only
            with self.lock:
                m = self.standing.step(null)
                self.pub_rods.publish(ros.encode_joint_states(self.rods_encoder, stamp, m.rod_position))
                self.pub_pressures.publish(ros.encode_pressures(self.pressures_encoder, stamp, m.pressure_a,
                                                                m.pressure_b, m.supply_pressure))
                self.idle_samples += 1
                self.idle_last_stamp = stamp
            stamp += period
            while time.monotonic_ns() - (stamp + offset) >= period:      # missed: stepped, unpublished
                with self.lock:
                    self.standing.step(null)
                stamp += period

    def step_missed_samples(self, deadline: int, episode: c.Episode) -> int:
        """Step, unpublished, every sample whose deadline had passed a period ago or more when the
        loop got here, or whose stamp the idle stream already published (a late take); the caller
        holds the lock. Returns the deadline of the sample to publish now.

        Deadlines that pass while it steps are not chased: the host here slows a core tenfold
        for 10-20 ms at a time (one period of the physics then costs about 1 ms, docs/real-time.md,
        "Host stalls"), and a loop that caught up before publishing again went 20-30 ms without a
        sample, past every watchdog; stepping what was due and publishing keeps the samples coming,
        a few ms behind their deadlines, until the core is back."""
        due = (time.monotonic_ns() - deadline) // c.CONTROL_PERIOD_NS
        while ((due > 0 or episode.stamp_ns(self.k) <= self.idle_last_stamp)
               and self.k < episode.samples - 2):
            self.step_plant()
            self.k += 1
            self.timing["missed"] += 1
            deadline += c.CONTROL_PERIOD_NS
            due -= 1
        return deadline

    def close(self) -> None:
        self.stop_valves()
        self.stop_event.set()
        for thread in (self.realtime_thread, self.idle_thread):
            if thread is not None:
                thread.join(timeout=2.0)
        # what a bag of the run should hold up to (the interruption test reads this line)
        print(f"plant: last joint_states sample published: {self.last_published}", file=sys.stderr, flush=True)
        if self.clock_mode != "lockstep":
            stalls = self.host_stalls
            print(f"{REAL_TIME_SUMMARY} {stalls.count} host stalls over one period (longest "
                  f"{stalls.longest * 1e3:.1f} ms); {self.watchdog_trips} watchdog trips, "
                  f"{self.trips_after_stall} of them right after a host stall", file=sys.stderr, flush=True)
        if self.timing_log:
            ks = np.array(self.timing["k"], dtype=np.int64)
            cmd = self.timing["command_ns"]
            np.savez(self.timing_log, k=ks, publish_ns=np.array(self.timing["publish_ns"], dtype=np.int64),
                     command_ns=np.array([cmd.get(int(k), -1) for k in ks], dtype=np.int64),
                     missed=self.timing["missed"], rejected=self.rejected)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return np.asarray(value, dtype=float).tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
