"""The graph's contract, written once: topic names, message types, field layouts, units, QoS.

Pure Python (no rclpy import): the launcher, ``rps3 analyze`` and the bag tools read it on machines
without a ROS graph; :mod:`rps3_msgs_py.ros` turns it into rclpy QoS profiles and messages.

Names are relative so that a whole platform runs under a namespace (``/p1/joint_states``); only
``/clock`` and ``/diagnostics`` are absolute by ROS convention (a namespaced platform in lockstep
remaps its ``/clock`` into its namespace, see :func:`clock_remap`).

Every 1 kHz stream carries the sample time t_k in ``header.stamp``, the sample's ROS time: sim
time (/clock) under lockstep, system time in real time (the sequencer starts a real-time episode
on the system clock, :class:`Episode`). t_k = episode start + k * control period, and consumers
match messages by this stamp, never by arrival order. In real time the plant (or driver)
publishes ``joint_states`` and ``pressures`` from start-up, on every millisecond of the system
clock, between episodes too (valves at null), as a hardware driver publishes its sensors; a node
takes only the samples of the episode it follows.

Layouts (all standard common_interfaces types, so every ROS tool reads the streams):

* ``joint_states`` (sensor_msgs/JointState): ``name`` = ROD_NAMES, ``position`` = rod positions
  l_i (m, 0 at mid-stroke, positive extends). Velocity is not measured, so ``velocity`` and
  ``effort`` are empty.
* ``pressures`` (sensor_msgs/JointState): ``name`` = PRESSURE_NAMES (cap-side chambers a, rod-side
  chambers b, supply), ``effort`` = absolute pressures (Pa). Pressure is the effort variable of the
  pneumatic domain (bond graphs: effort x flow = power). One message per sample keeps the seven
  channels of one instant under one stamp; sensor_msgs/FluidPressure would need seven topics
  (7 kHz of messages, and samples of one instant could split across them).
* ``desired`` (trajectory_msgs/JointTrajectory): ``joint_names`` = DESIRED_NAMES (three rods, then
  roll, pitch, heave), one point with ``positions`` (m | rad, heave m above home), ``velocities``,
  ``accelerations`` and, in ``effort``, the third derivative (jerk, m/s^3 | rad/s^3):
  JointTrajectoryPoint has no jerk field and the ARC's second step needs x_d'''.
  ``time_from_start`` = k * period (time within the episode), so index k = time_from_start / period.
* ``estimates`` (sensor_msgs/JointState): ``name`` = ESTIMATE_NAMES, ``position`` = theta_hat after
  folding in sample k (rows per axis: b_i N s/m, A_f,i N, theta_i3 N; then theta_b,i bar/s; then
  the carried load's deviation from the controller's model, mass kg and first moment kg m in the
  board frame, all 0 for a controller estimation.yaml ``load_adaptation`` leaves out).
  Stamped t_k; the controller at step k+1 uses it (one sample behind, as on hardware). At the start
  of an episode the estimator publishes its initial estimate stamped t_{-1}.
* ``valve_voltages`` (sensor_msgs/JointState): ``name`` = VALVE_NAMES, ``effort`` = voltage (V,
  0-10; null about 5 V is the valve's centre, NOT 0 V). Stamped t_k: the command computed from
  measurement(k), to be held from t_k to t_{k+1}.
* ``ground_truth`` (sensor_msgs/JointState): ``name`` = GROUND_TRUTH_NAMES, ``position`` = values
  (SI). For analysis only; no controller subscribes to it.
* ``initial_parameters`` (sensor_msgs/JointState, latched): ``name`` = INITIAL_PARAMETER_NAMES,
  ``position`` = identified theta_0 (Eq. 51) and rigid-body model (mass kg, first moment kg m,
  inertia kg m^2 about O_B) and the condition number of the solve.
* ``episode_status`` (std_msgs/String, latched): JSON ``{"episode", "k", "samples", "done"}`` from
  the plant every 100 samples and when the command for an episode's last sample has arrived: the
  sequencer follows the run without a 1 kHz subscription.
* ``episode`` (std_msgs/String, latched): JSON, see :class:`Episode`. The sequencer announces each
  run segment (identification under PID, tracking under a controller); every node configures
  itself from it and the scenario.
* ``identification_report``, ``true_parameters``, ``run_config`` (std_msgs/String, latched): JSON
  documents for the analysis (the report of the solve, the plant's truth, the run's configuration).
* ``vehicle_motion`` (sensor_msgs/Imu, live telemetry only, at the packet rate): each telemetry
  sample the cueing took (rps3.cueing_input.LiveCueing), stamped t_k, the sample whose reference
  it first shaped; ``frame_id`` "vehicle" (body frame, x forward, y left, z up: REP 103 and ISO
  8855 agree), ``linear_acceleration`` the specific force (m/s^2, what an accelerometer reads:
  +g on z at rest), ``angular_velocity`` (rad/s), ``orientation`` the attitude the packet gave
  (identity when it gave none). With it the bag holds what the vehicle did, for ``rps3 analyze``,
  and is itself a telemetry source (an Imu bag) for ``--cueing``.
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): health at about 1 Hz.
* ``estop`` (std_msgs/Bool, any QoS a writer picks): ``True`` latches the plant/driver's e-stop,
  every valve at its null voltage; so does the ``estop`` service (std_srvs/SetBool, ``data``
  True). Anyone may latch it. Only a holder of the run's key may clear it: ``False`` on the topic
  or the service is refused (the service's reply says how to reset), and the reset is a sealed
  JSON document ``{"platform", "issued_ns", "seal"}`` on ``estop_reset`` (std_msgs/String,
  latched; rps3.authentication.seal_reset, ``./rps3 estop reset``), taken only within 5 s of its
  issue and newer than the last one taken. After a reset the valves stay at null until the
  controller announces a new initialisation epoch (below).
* The controller's initialisation epoch rides in ``valve_voltages``' ``header.frame_id`` as
  ``"epoch:<n>"`` (:func:`epoch_frame_id`, :func:`epoch_of`), n a non-negative integer that grows
  with every re-initialisation and starts from the process start time in ns, so a restarted
  controller's epochs exceed its predecessor's. The plant/driver refuses a command without one and
  resumes after a watchdog trip or an e-stop only on a new epoch (rps3.safety.ValveGuard). The
  command's seal follows it, ``"epoch:<n>;seal:<32 hex>"``: HMAC-SHA256 over stamp, epoch and
  voltages with the run's key (rps3.authentication; parameter ``command_key_file`` of plant and
  controller). A plant with a key refuses a command without a seal or with one that does not
  match. (Both ride in frame_id, which JointState readers leave alone, for want of a message type
  with a field of its own among the registry's packages.)
* ``valve_gate`` (std_msgs/String, latched): JSON ``{"state", "reason", "epoch", "stamp_ns",
  "message"}`` (:class:`rps3.supervisor.GateStatus` writes and reads it), from the plant/driver
  whenever its command gate changes. ``state`` "passing" | "holding" (valves at null); ``reason``
  ("" while passing): "watchdog" (no valid command within ``command_timeout``, also before the
  first one), "estop" (latched) or "awaiting_epoch" (commands flow again, but from the
  initialisation in force when it tripped); ``epoch`` the controller epoch it last accepted (-1:
  none yet); ``stamp_ns`` the sample time of the change. A controller that reads
  "awaiting_epoch" with its own current epoch re-initialises (new epoch, rejoin from where the
  rods stand); otherwise a stall of the plant process or an e-stop reset leaves the valves at null
  for good. String JSON like ``episode_status``: the message is rare (on change), and
  diagnostic_msgs/DiagnosticStatus has no header for the sample time (the plant's /diagnostics
  carries the same state for people and tools).
* service ``identify`` (std_srvs/Trigger): solve the identification on the samples collected so far
  and publish ``initial_parameters``; the response's message is the JSON report.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

CONTROL_PERIOD_NS = 1_000_000          # the graph's sample period (1 kHz); platform.yaml agrees

ROD_NAMES = ("rod_1", "rod_2", "rod_3")
VALVE_NAMES = ("valve_1", "valve_2", "valve_3")
AXIS_NAMES = ("roll", "pitch", "heave")
PRESSURE_NAMES = ("chamber_a_1", "chamber_a_2", "chamber_a_3",
                  "chamber_b_1", "chamber_b_2", "chamber_b_3", "supply")
DESIRED_NAMES = ROD_NAMES + AXIS_NAMES
THETA_COLUMNS = ("b", "A_f", "theta3")
THETA_NAMES = tuple(f"{col}_{i + 1}" for i in range(3) for col in THETA_COLUMNS)   # row-major (3,3)
LOAD_NAMES = ("load_mass", "load_first_moment_x", "load_first_moment_y", "load_first_moment_z")
ESTIMATE_NAMES = THETA_NAMES + ("theta_b_1", "theta_b_2", "theta_b_3") + LOAD_NAMES
BODY_NAMES = ("mass", "first_moment_x", "first_moment_y", "first_moment_z",
              "inertia_11", "inertia_12", "inertia_13", "inertia_22", "inertia_23", "inertia_33")
INITIAL_PARAMETER_NAMES = tuple("theta0_" + n for n in THETA_NAMES) + BODY_NAMES + ("condition_number",)


def _triple(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_{i + 1}" for i in range(3))


# name -> (GroundTruth attribute, index or None for a scalar)
GROUND_TRUTH_FIELDS = (
    [(f"posture_{a}", "posture", i) for i, a in enumerate(AXIS_NAMES)]
    + [(f"pose_{c}", "pose", i) for i, c in enumerate(("x", "y", "z", "alpha", "beta", "gamma"))]
    + [(n, attr, i) for attr in ("rod_position", "rod_velocity", "cylinder_force", "friction_force",
                                 "pressure_a", "pressure_b", "temperature_a", "temperature_b",
                                 "spool_position")
       for i, n in enumerate(_triple(attr))]
    + [("supply_pressure", "supply_pressure", None)])
GROUND_TRUTH_NAMES = tuple(f[0] for f in GROUND_TRUTH_FIELDS)


# ---- QoS as plain data (rps3_msgs_py.ros builds rclpy profiles from it) ---------------------------
@dataclass(frozen=True)
class QosSpec:
    reliability: str      # "reliable" | "best_effort"
    durability: str       # "volatile" | "transient_local"
    depth: int            # keep_last depth


# Lockstep: a lost sample stalls the loop, so reliable with depth; transient local so that a node
# that matches late (startup) still receives the samples already sent. Real time: a late sample is
# worthless, so best effort keep last 1. Configuration and results: latched.
# The writer's depth is what a slow reader may lag before a KEEP_LAST writer drops samples it has
# not acknowledged: 5 s of backlog, far beyond this machine's 45-195 ms stalls.
LOCKSTEP = QosSpec("reliable", "transient_local", 5000)
REAL_TIME = QosSpec("best_effort", "volatile", 1)
LATCHED = QosSpec("reliable", "transient_local", 1)
# A reader of a latched topic keeps more than the newest: the topic is keyless (one instance), so
# with keep-last 1 any other writer's messages (a buggy or hostile process's flood) replace the
# genuine one before the callback takes it (seen: an episode lost, the plant never started).
LATCHED_READER_DEPTH = 1000
DIAGNOSTICS = QosSpec("reliable", "volatile", 10)
# Latched, with every node of a platform writing: a keep-last reader history holds the newest
# samples of all its writers together (a keyless topic is one instance), so depth 1 would keep one
# node's status out of the several a late reader is sent at once (seen: 1 of 5 kept).
NODE_STATUSES = QosSpec("reliable", "transient_local", 100)
# The recorder keeps more samples in its reader: it is never on the critical path, and on 2 busy
# cores its Python thread can go without the CPU for a few hundred ms; a best-effort sample not
# taken before the reader's history overflows is lost. Real time: 2 s of each stream (measured
# with the figures in graph.yaml, recorder_middleware_niceness).
RECORDER_LOCKSTEP = QosSpec("reliable", "transient_local", 10000)
RECORDER_REAL_TIME = QosSpec("best_effort", "volatile", 2000)
# The recorder takes in batches (every 10 ms): a latched topic that changes several times between
# two takes (valve_gate: holding, awaiting a new epoch, passing within a few ms) must all be kept.
RECORDER_LATCHED = QosSpec("reliable", "transient_local", 100)
RECORDER_DIAGNOSTICS = QosSpec("reliable", "volatile", 100)
# valve_gate changes in bursts (a trip, awaiting a new epoch, passing) and a reader that matches
# late (the recorder's reader of it can match after the run started) needs them all, not the last.
GATE_LOG = QosSpec("reliable", "transient_local", 100)
# Resets come one at a time, but a flood of forged ones must not push a genuine one out of the
# plant's reader before its callback takes it.
RESETS = QosSpec("reliable", "transient_local", 100)

# Live telemetry (at most one message a sample, ~100 Hz from a sim-rig tool): every one matters to
# the analysis and none is on a deadline; a reliable keep-last writer never blocks.
TELEMETRY = QosSpec("reliable", "volatile", 100)
RECORDER_TELEMETRY = QosSpec("reliable", "volatile", 1000)

CLOCK_MODES = ("lockstep", "real_time")


@dataclass(frozen=True)
class Topic:
    name: str             # relative unless it starts with "/"
    type: str             # ROS 2 type name "pkg/msg/Type"
    kind: str             # "stream" (1 kHz, QoS by clock mode) | "telemetry" | "latched" | "status" | "diagnostics" | "clock"
    doc: str

    @property
    def package(self) -> str:
        return self.type.split("/")[0]

    @property
    def type_name(self) -> str:
        return self.type.split("/")[-1]


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "clock", "sim time (lockstep: plant, 1 kHz)")
JOINT_STATES = Topic("joint_states", "sensor_msgs/msg/JointState", "stream", "rod positions (m)")
PRESSURES = Topic("pressures", "sensor_msgs/msg/JointState", "stream", "chamber + supply pressures (Pa abs) in effort")
DESIRED = Topic("desired", "trajectory_msgs/msg/JointTrajectory", "stream", "desired rods + posture with 3 derivatives")
ESTIMATES = Topic("estimates", "sensor_msgs/msg/JointState", "stream", "theta_hat after sample k")
VALVE_VOLTAGES = Topic("valve_voltages", "sensor_msgs/msg/JointState", "stream", "valve commands (V) in effort")
GROUND_TRUTH = Topic("ground_truth", "sensor_msgs/msg/JointState", "stream", "plant truth (analysis only)")
INITIAL_PARAMETERS = Topic("initial_parameters", "sensor_msgs/msg/JointState", "latched", "identified theta_0 + body")
EPISODE = Topic("episode", "std_msgs/msg/String", "latched", "JSON Episode")
EPISODE_STATUS = Topic("episode_status", "std_msgs/msg/String", "latched", "JSON progress of the running episode")
IDENTIFICATION_REPORT = Topic("identification_report", "std_msgs/msg/String", "latched", "JSON report of the solve")
TRUE_PARAMETERS = Topic("true_parameters", "std_msgs/msg/String", "latched", "JSON plant truth per episode")
RUN_CONFIG = Topic("run_config", "std_msgs/msg/String", "latched", "JSON run configuration")
ESTOP = Topic("estop", "std_msgs/msg/Bool", "latched", "e-stop request: True latches valves at null")
ESTOP_RESET = Topic("estop_reset", "std_msgs/msg/String", "latched",
                    "JSON e-stop reset sealed with the run's key (rps3.authentication.seal_reset)")
VALVE_GATE = Topic("valve_gate", "std_msgs/msg/String", "latched", "JSON plant/driver command gate state on change")
NODE_STATUS = Topic("node_status", "std_msgs/msg/String", "status",
                    "JSON state of one node: its inputs without a publisher yet, the episode it took up")
VEHICLE_MOTION = Topic("vehicle_motion", "sensor_msgs/msg/Imu", "telemetry",
                       "live telemetry the cueing took, stamped with the sample it first shaped")
DIAGNOSTICS_TOPIC = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "diagnostics", "health, about 1 Hz")

TOPICS = (CLOCK, JOINT_STATES, PRESSURES, DESIRED, ESTIMATES, VALVE_VOLTAGES, GROUND_TRUTH,
          INITIAL_PARAMETERS, EPISODE, EPISODE_STATUS, IDENTIFICATION_REPORT, TRUE_PARAMETERS, RUN_CONFIG,
          ESTOP, ESTOP_RESET, VALVE_GATE, NODE_STATUS, VEHICLE_MOTION, DIAGNOSTICS_TOPIC)
STREAMS = tuple(t for t in TOPICS if t.kind == "stream")
# Published by an operator or a tool, by no node of the graph: a node does not wait for them.
OPERATOR_TOPICS = (ESTOP, ESTOP_RESET)
# Published only in some runs (live telemetry): a reader does not wait for them either.
OPTIONAL_TOPICS = (VEHICLE_MOTION,)


def published_in_graph(topic: Topic, clock_mode: str) -> bool:
    """Whether a node of the graph publishes ``topic`` under ``clock_mode`` (the plant's /clock
    exists in lockstep only): a node is connected once each such input of it has a publisher."""
    if topic in OPERATOR_TOPICS or topic in OPTIONAL_TOPICS:
        return False
    return topic is not CLOCK or clock_mode == "lockstep"

IDENTIFY_SERVICE = "identify"          # std_srvs/srv/Trigger
IDENTIFY_SERVICE_TYPE = "std_srvs/srv/Trigger"
ESTOP_SERVICE = "estop"                # std_srvs/srv/SetBool: data True = e-stop (False is refused)
ESTOP_SERVICE_TYPE = "std_srvs/srv/SetBool"

EPOCH_PREFIX = "epoch:"
SEAL_PREFIX = ";seal:"

# A process started by a supervisor (rps3.launcher) finds the supervisor's pid here; once its
# parent is no longer that process, every node in it stops as on SIGINT
# (rps3_graph.process.StopRequest).
SUPERVISOR_PID_ENV = "RPS3_SUPERVISOR_PID"


class Status:
    """First words of the status lines nodes print on stdout for their supervisor (rps3.launcher
    follows the log file for them)."""
    UP = "UP"                   # UP <node>[,<node>...]: every node of the process spins (startup_timeout)
    CONNECTED = "CONNECTED"     # CONNECTED <node>[,...]: each input of each node has a publisher (connect_timeout)
    TOOK = "TOOK"               # TOOK <node> <index>: the node took up the episode (takeup_timeout)
    EPISODE = "EPISODE"         # EPISODE <index> <phase> <controller> <samples>: the sequencer starts one
    PROGRESS = "PROGRESS"       # PROGRESS <index> <k> <samples>: sample k of the episode is done
    IDENTIFIED = "IDENTIFIED"   # theta_0 handed to estimator and controller
    DONE = "DONE"               # DONE <index>: the run's last episode ended
    RECORDED = "RECORDED"       # the recorder holds the run's last command
    LAGGING = "LAGGING"         # LAGGING <node> <index>: the node has not taken up the episode (takeup_timeout)
    STALLED = "STALLED"         # STALLED <index> <k> <s>: lockstep, the episode stood at sample k (stall_timeout)
    # DEAF <restart> <reader> <topic>: lockstep, the loop stood still (deaf_timeout) while <reader>
    # had received less of <topic> than its writer had sent: the launcher restarts <restart>
    DEAF = "DEAF"
    SEQUENCER = (EPISODE, PROGRESS, IDENTIFIED, DONE, LAGGING, STALLED, DEAF)


# /diagnostics keys of every graph node: the newest header stamp (ns) of each 1 kHz stream it has
# received (on its current subscriptions) and published, by absolute topic name.
NEWEST_IN = "newest.in."
NEWEST_OUT = "newest.out."


# In the line a node logs while some of its inputs have no publisher: the topics follow it.
WAITING_FOR_PUBLISHERS = "for publishers on: "


def epoch_frame_id(epoch: int, seal: str | None = None) -> str:
    """``valve_voltages.header.frame_id`` carrying the controller's initialisation epoch and, with
    a key, the command's seal."""
    if int(epoch) < 0:
        raise ValueError(f"epoch = {epoch}: must be >= 0")
    return f"{EPOCH_PREFIX}{int(epoch)}" + (f"{SEAL_PREFIX}{seal}" if seal else "")


def seal_of(frame_id: str) -> str | None:
    """The seal in a valve command's frame_id, None without one."""
    _, found, seal = str(frame_id).partition(SEAL_PREFIX)
    return seal if found else None


def epoch_of(frame_id: str) -> int:
    """The epoch in a valve command's frame_id; ValueError naming the field when absent or malformed."""
    text = str(frame_id).partition(SEAL_PREFIX)[0]
    digits = text[len(EPOCH_PREFIX):]
    if not text.startswith(EPOCH_PREFIX) or not digits.isdigit():
        raise ValueError(f"valve_voltages.header.frame_id = {text!r}: expected '{EPOCH_PREFIX}<n>'")
    return int(digits)


def qos_for(topic: Topic, clock_mode: str, recorder: bool = False) -> QosSpec:
    """The QoS a topic is offered (or, ``recorder=True``, requested by the recorder) with."""
    if clock_mode not in CLOCK_MODES:
        raise ValueError(f"clock_mode = {clock_mode!r}: must be one of {', '.join(CLOCK_MODES)}")
    if topic is VALVE_GATE:
        return GATE_LOG
    if topic is ESTOP_RESET:
        return RESETS
    if topic.kind == "latched":
        return RECORDER_LATCHED if recorder else LATCHED
    if topic.kind == "status":
        return NODE_STATUSES
    if topic.kind == "telemetry":
        return RECORDER_TELEMETRY if recorder else TELEMETRY
    if topic.kind == "diagnostics":
        return RECORDER_DIAGNOSTICS if recorder else DIAGNOSTICS
    if topic.kind == "clock":
        # rclpy's TimeSource subscribes best effort depth 1; a reliable writer matches it, and the
        # recorder reads it reliably (every published tick in the bag).
        return QosSpec("reliable", "volatile", 1000 if recorder else 100)
    if clock_mode == "lockstep":
        return RECORDER_LOCKSTEP if recorder else LOCKSTEP
    return RECORDER_REAL_TIME if recorder else REAL_TIME


# ---- Transport ----------------------------------------------------------------------------------
# Every process of the graph takes its user data over UDP on loopback (the Fast DDS profile below).
# rmw_fastrtps adds the shared-memory transport under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and
# a SIGKILLed process leaves its shared-memory ports behind: a peer's first write to the restarted
# process's port then waits out a 1 s health check per port inside publish() (in one CI run the
# real-time plant's loop stood 1.0-2.3 s after 7 of 13 controller kills), and a peer that kept the
# dead port open can write into it for good (restarted controllers whose commands never reached
# the recorder). docs/real-time.md, "Restarts and late joiners".
PROFILES_FILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
TRANSPORT_PROFILE = Path(__file__).with_name("loopback_transport.xml")


def use_graph_transport(env: dict | None = None) -> dict:
    """Point Fast DDS at :data:`TRANSPORT_PROFILE` in ``env`` (default: this process's environment,
    before rclpy.init), unless a profile file is already set there: a user's own profile wins."""
    env = os.environ if env is None else env
    env.setdefault(PROFILES_FILE_VARIABLE, str(TRANSPORT_PROFILE))
    return env


def clock_remap(namespace: str) -> list[str]:
    """--ros-args remapping that gives a namespaced platform its own /clock (lockstep, several platforms)."""
    ns = namespace.strip("/")
    return ["-r", f"/clock:=/{ns}/clock"] if ns else []


def full_name(topic: Topic, namespace: str = "") -> str:
    """The absolute name a relative topic gets under ``namespace``."""
    if topic.name.startswith("/"):
        return topic.name
    ns = namespace.strip("/")
    return f"/{ns}/{topic.name}" if ns else f"/{topic.name}"


# ---- stamps --------------------------------------------------------------------------------------
def sample_stamp_ns(episode_start_ns: int, k: int) -> int:
    """t_k in integer nanoseconds (exact: no float accumulates along a run)."""
    return int(episode_start_ns) + int(k) * CONTROL_PERIOD_NS


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time (rclpy or rosbags object) -> ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def sample_index(stamp_ns: int, episode_start_ns: int) -> int:
    offset = int(stamp_ns) - int(episode_start_ns)
    if offset % CONTROL_PERIOD_NS:
        raise ValueError(f"header.stamp {stamp_ns} ns is not on the 1 ms grid of the episode "
                         f"starting at {episode_start_ns} ns")
    return offset // CONTROL_PERIOD_NS


# ---- episodes ------------------------------------------------------------------------------------
PHASES = ("identification", "tracking")


@dataclass(frozen=True)
class Episode:
    """One segment of a run, announced on ``episode``.

    ``index`` counts episodes from 0; ``phase`` picks the trajectory (the scenario's identification
    excitation or its tracking trajectory); ``controller`` PID | SMC | ARC | ARCPI; ``load`` the
    plant's load name; ``seed`` the plant's sensor-noise seed; ``samples`` N (the episode has
    samples k = 0..N-1, the plant steps N-1 times); ``start_ns`` t_0 of the episode (sim time in
    lockstep; in real time the system time it was announced for, a moment after the announcement).
    ``identification`` is the index of the identification episode whose result ARCPI uses (-1: none).
    """
    index: int
    phase: str
    controller: str
    load: str
    seed: int
    samples: int
    start_ns: int
    identification: int = -1
    final: bool = False            # the last episode of the run
    initial_posture: tuple = (0.0, 0.0, 0.0)   # the trajectory's first sample (the plant starts at rest there)

    def __post_init__(self):
        if self.phase not in PHASES:
            raise ValueError(f"episode.phase = {self.phase!r}: must be one of {', '.join(PHASES)}")
        if self.samples < 2:
            raise ValueError(f"episode.samples = {self.samples}: must be >= 2")
        if self.start_ns < 0 or self.start_ns % CONTROL_PERIOD_NS:
            raise ValueError(f"episode.start_ns = {self.start_ns}: must be >= 0 and on the 1 ms grid")

    def stamp_ns(self, k: int) -> int:
        return sample_stamp_ns(self.start_ns, k)

    @property
    def end_ns(self) -> int:
        """Stamp of the last sample."""
        return self.stamp_ns(self.samples - 1)

    def index_of(self, stamp_ns: int) -> int | None:
        """k of a stamp inside this episode (None outside it)."""
        if not self.start_ns <= stamp_ns <= self.end_ns:
            return None
        return sample_index(stamp_ns, self.start_ns)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "Episode":
        data = json.loads(text)
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"episode: unknown keys {sorted(unknown)}")
        if "initial_posture" in data:
            data["initial_posture"] = tuple(float(v) for v in data["initial_posture"])
        return cls(**data)


# ---- connection state ----------------------------------------------------------------------------
@dataclass(frozen=True)
class NodeStatus:
    """What a node says on ``node_status`` (latched) each time it changes: ``node`` its name (in
    its namespace), ``missing`` the inputs (absolute topic names) that do not have the publishers
    it waits for yet, ``episode`` the index of the newest episode it has taken up (-1: none; a
    node that does not follow episodes stays at -1). ``connected`` once nothing is missing: from
    then on it hears every node it listens to (the sequencer starts the run only when every node
    of its platform says so, and names a node that does not take up an announced episode)."""
    node: str
    missing: tuple = ()
    episode: int = -1

    @property
    def connected(self) -> bool:
        return not self.missing

    def to_json(self) -> str:
        return json.dumps({"node": self.node, "connected": self.connected, "missing": list(self.missing),
                           "episode": self.episode})

    @classmethod
    def from_json(cls, text: str) -> "NodeStatus":
        try:
            data = json.loads(text)
        except ValueError:
            data = None
        if not isinstance(data, dict) or not isinstance(data.get("node"), str) \
                or not isinstance(data.get("missing"), list) \
                or type(data.get("episode", -1)) is not int or data.get("episode", -1) < -1:
            raise ValueError(f"node_status.data = {text[:80]!r}: expected JSON with 'node' (string), "
                             f"'missing' (list of topic names) and 'episode' (integer >= -1)")
        return cls(data["node"], tuple(str(m) for m in data["missing"]), data.get("episode", -1))


# ---- nodes of the graph (package, executable, python module, node name, node class) ---------------
@dataclass(frozen=True)
class ExecutableSpec:
    """An executable as ``ros2 run <package> <executable>`` finds it, and the module it runs."""
    package: str
    executable: str
    module: str


@dataclass(frozen=True)
class NodeSpec(ExecutableSpec):
    node_name: str
    node_class: str         # the rclpy Node subclass in ``module`` (a container builds it by name)


PLANT_NODE = NodeSpec("rps3_plant", "plant", "rps3_plant.plant_node", "plant", "PlantNode")
TRAJECTORY_NODE = NodeSpec("rps3_controller", "trajectory", "rps3_controller.trajectory_node", "trajectory",
                           "TrajectoryNode")
ESTIMATOR_NODE = NodeSpec("rps3_controller", "estimator", "rps3_controller.estimator_node", "estimator",
                          "EstimatorNode")
CONTROLLER_NODE = NodeSpec("rps3_controller", "controller", "rps3_controller.controller_node", "controller",
                           "ControllerNode")
SEQUENCER_NODE = NodeSpec("rps3_controller", "sequencer", "rps3_controller.sequencer_node", "sequencer",
                          "SequencerNode")
IDENTIFICATION_NODE = NodeSpec("rps3_identification", "identification",
                               "rps3_identification.identification_node", "identification",
                               "IdentificationNode")
RECORDER_NODE = NodeSpec("rps3_graph", "recorder", "rps3_graph.recorder_node", "recorder", "RecorderNode")
# the trajectory node's stand-in for live telemetry (rps3_controller.cueing_node): same name, same stream
CUEING_NODE = NodeSpec("rps3_controller", "cueing", "rps3_controller.cueing_node", "trajectory", "CueingNode")
# several graph nodes in one process (ROS 2 composition): ``container --nodes plant,controller ...``
CONTAINER = ExecutableSpec("rps3_graph", "container", "rps3_graph.container")


def joint_states_subscribers(clock_mode: str) -> tuple[NodeSpec, ...]:
    """The nodes that listen to joint_states (the plant waits for them before an episode starts).
    The trajectory node paces itself on episode_status in either clock mode."""
    return (CONTROLLER_NODE, ESTIMATOR_NODE, IDENTIFICATION_NODE, RECORDER_NODE)


# The nodes that take up each announced episode (and say so on node_status).
EPISODE_FOLLOWERS = (PLANT_NODE, TRAJECTORY_NODE, ESTIMATOR_NODE, CONTROLLER_NODE, IDENTIFICATION_NODE)

GRAPH_NODES = (PLANT_NODE, TRAJECTORY_NODE, ESTIMATOR_NODE, CONTROLLER_NODE, IDENTIFICATION_NODE,
               SEQUENCER_NODE, RECORDER_NODE)


def node_spec(node_name: str) -> NodeSpec:
    """The graph node called ``node_name``; ValueError names the known ones."""
    for spec in GRAPH_NODES:
        if spec.node_name == node_name:
            return spec
    raise ValueError(f"node {node_name!r}: not a node of the graph (known: "
                     f"{', '.join(s.node_name for s in GRAPH_NODES)})")
