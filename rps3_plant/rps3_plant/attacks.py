"""The attack summary: a hostile process of the host against a live real-time graph, by class.

``./rps3 faults attacks`` (:func:`run_attacks`) starts the graph (PID, real time: the mode
hardware runs in) and, once it tracks, plays in turn what a buggy or hostile process on the same
host can do with messages of the contract's types, without the run's key. For each class it
prints what was tried, what the graph's nodes refused and counted (their /diagnostics), what
reached a valve, and how soon it was detected:

* garbage on every topic (:class:`Garbage`: wrong layouts, NaN, values no sensor reads, stamps off
  the grid or ahead, JSON that does not parse);
* valve commands without the key: unsealed, or with a forged seal;
* replays of the controller's own sealed commands, 50 ms late;
* forged gate reports to the controller (``valve_gate`` holding for an e-stop);
* e-stop resets without the key (``False`` on the topic, on the service, a forged reset), tried
  while the operator (this tool, with the key) holds the e-stop, which it then resets;
* a second writer on ``valve_voltages``: the time until the plant's /diagnostics says ERROR.

"Refused" counts refusals on the graph's /diagnostics: a message that several nodes read is refused
by each, and best effort loses some before any reader. "Reached a valve" counts the commands the
plant applied beyond the controller's: every command
the plant accepts carries the run's seal, so with the key this tool counts the controller's
distinct sealed commands in the bag and compares them with the plant's ``valves.accepted``.
"""
from __future__ import annotations

import json
import math
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rps3_msgs_py import contract as c

from .estop import Client

NAMES = {c.JOINT_STATES: c.ROD_NAMES, c.PRESSURES: c.PRESSURE_NAMES, c.ESTIMATES: c.ESTIMATE_NAMES,
         c.VALVE_VOLTAGES: c.VALVE_NAMES, c.GROUND_TRUTH: c.GROUND_TRUTH_NAMES,
         c.INITIAL_PARAMETERS: c.INITIAL_PARAMETER_NAMES}
# What no sensor reads: a 1 m rod on a 0.2 m stroke, a negative absolute pressure, 11 V on a
# 0-10 V valve. (A plausible measurement is not garbage but a forgery: measurements are not
# sealed, docs/design.md "Threat model".)
ABSURD = {c.JOINT_STATES: 1.0, c.PRESSURES: -1e5, c.VALVE_VOLTAGES: 11.0}
JSON_GARBAGE = ["{not json", "[1, 2, 3]", '{"index": "zero"}', "", json.dumps({"state": "open"}),
                json.dumps({"episode": -7, "k": "many", "samples": None, "done": 3})]
HOSTILE = "hostile"          # the attacking node's name
RESET_FIELDS = c.ESTOP.name      # the plant counts refused resets under estop.* and estop_reset.*


def _joint_states(topic, stamp_ns: int) -> list:
    """Malformed JointStates for ``topic`` about the sample time ``stamp_ns``."""
    from sensor_msgs.msg import JointState
    from rps3_msgs_py import ros
    names = list(NAMES[topic])
    n = len(names)
    field_name = "effort" if topic in (c.VALVE_VOLTAGES, c.PRESSURES) else "position"
    on_grid = stamp_ns - stamp_ns % c.CONTROL_PERIOD_NS
    absurd = ABSURD.get(topic, 1e12)
    command = 5.0 if topic is c.VALVE_VOLTAGES else absurd    # a valve command is judged by its seal
    cases = [
        (on_grid, names[:-1], [1.0] * (n - 1), ""),                 # one short
        (on_grid, ["x"] * n, [1.0] * n, ""),                        # wrong names
        (on_grid, names, [math.nan] * n, ""),                       # NaN
        (on_grid, names, [absurd] * n, ""),                         # absurd
        (on_grid, names, [1e12] * n, ""),
        (on_grid + 123_457, names, [command] * n, ""),              # off the 1 ms grid
        (on_grid + 3_000_000_000, names, [command] * n, ""),       # 3 s ahead
        (on_grid, names, [command] * n, "epoch:7;seal:" + "0" * 32),   # a forged seal
        (on_grid, [], [], ""),                                      # empty
    ]
    out = []
    for stamp, case_names, values, frame in cases:
        msg = JointState()
        ros.set_stamp(msg.header, stamp)
        msg.header.frame_id = frame
        msg.name = case_names
        setattr(msg, field_name, values)
        out.append(msg)
    return out


def _desired(stamp_ns: int) -> list:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from rps3_msgs_py import ros
    out = []
    for names, values in ((list(c.DESIRED_NAMES), [math.nan] * len(c.DESIRED_NAMES)),
                          (["x"], [0.0]), (list(c.DESIRED_NAMES), [1e9] * len(c.DESIRED_NAMES))):
        msg = JointTrajectory()
        ros.set_stamp(msg.header, stamp_ns - stamp_ns % c.CONTROL_PERIOD_NS)
        msg.joint_names = names
        msg.points = [JointTrajectoryPoint(positions=values, velocities=values, accelerations=values,
                                           effort=values)]
        out.append(msg)
    out.append(JointTrajectory())                                   # no point at all
    return out


def _vehicle_motion(stamp_ns: int) -> list:
    """Imu messages no telemetry gives: NaN, absurd, off the 1 ms grid."""
    from sensor_msgs.msg import Imu
    from rps3_msgs_py import ros
    on_grid = stamp_ns - stamp_ns % c.CONTROL_PERIOD_NS
    out = []
    for stamp, value in ((on_grid, math.nan), (on_grid, 1e12), (on_grid + 123_457, 1.0)):
        msg = Imu()
        ros.set_stamp(msg.header, stamp)
        msg.linear_acceleration.x = msg.angular_velocity.z = value
        out.append(msg)
    return out


class Garbage:
    """Publishers of every topic of the contract, with each topic's type and QoS (so that every
    reader matches them); :meth:`round` sends one round of garbage on all of them."""

    def __init__(self, node):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import Bool, String
        from trajectory_msgs.msg import JointTrajectory
        from rps3_msgs_py import ros
        types = {"sensor_msgs/msg/JointState": JointState, "sensor_msgs/msg/Imu": Imu, "std_msgs/msg/String": String,
                 "std_msgs/msg/Bool": Bool, "trajectory_msgs/msg/JointTrajectory": JointTrajectory,
                 "rosgraph_msgs/msg/Clock": Clock, "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray}
        self.publishers = {}
        for topic in c.TOPICS:
            if topic.kind in ("stream", "telemetry", "latched", "status"):
                qos = ros.topic_qos(topic, "real_time")
            else:                           # reliable volatile: matches every reader of the rest
                qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
            self.publishers[topic] = node.create_publisher(types[topic.type], topic.name, qos)
        self.sent = 0
        self.node = node

    def close(self, destroy=None) -> None:
        """Destroy the publishers, with ``destroy`` (default: the node's destroy_publisher; from
        another thread than the node's executor, rps3_plant.estop.Client.destroy_publisher)."""
        destroy = destroy or self.node.destroy_publisher
        for publisher in self.publishers.values():
            destroy(publisher)
        self.publishers = {}

    def round(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Bool, String
        from rps3_msgs_py import ros
        now = time.time_ns()
        for topic, publisher in self.publishers.items():
            if topic.type == "sensor_msgs/msg/JointState":
                messages = _joint_states(topic, now)
            elif topic is c.DESIRED:
                messages = _desired(now)
            elif topic is c.VEHICLE_MOTION:
                messages = _vehicle_motion(now)
            elif topic.type == "std_msgs/msg/String":
                messages = [String(data=text) for text in JSON_GARBAGE]
            elif topic is c.ESTOP:
                messages = [Bool(data=False)]                       # an unsigned reset
            elif topic is c.CLOCK:
                clock = Clock()
                clock.clock = ros.time_msg(now + 3_600_000_000_000)  # an hour from now
                messages = [clock]
            else:
                status = DiagnosticStatus(level=bytes([77]), name=f"{HOSTILE}/nonsense", message="\x00" * 3,
                                          values=[KeyValue(key="rejected_messages", value="NaN")])
                messages = [DiagnosticArray(status=[status])]
            for msg in messages:
                publisher.publish(msg)
                self.sent += 1


@dataclass
class AttackResult:
    name: str
    tried: int = 0
    refused: int = 0                  # counted by the graph's nodes (best effort loses some)
    reached: int | None = None        # commands applied beyond the controller's (None: not a command)
    detection: str = "at receipt"
    notes: list = field(default_factory=list)


class _Client(Client):
    """The attacking node (rps3_plant.estop.Client); it keeps the newest /diagnostics values of
    every node and the controller's sealed commands."""

    def __init__(self, namespace: str = ""):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from rps3_msgs_py import ros
        super().__init__(namespace, HOSTILE)
        self.lock = threading.Lock()
        self.diagnostics: dict[str, dict] = {}
        self.levels: dict[str, int] = {}
        self.commands: list = []          # the controller's, as received: (stamp, frame_id, effort)
        self.node.create_subscription(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name, self.on_diagnostics,
                                      ros.topic_qos(c.DIAGNOSTICS_TOPIC, "real_time", recorder=True))
        self.node.create_subscription(JointState, c.VALVE_VOLTAGES.name, self.on_command,
                                      ros.topic_qos(c.VALVE_VOLTAGES, "real_time", recorder=True))

    def on_diagnostics(self, msg) -> None:
        with self.lock:
            for status in msg.status:
                if HOSTILE in status.name:
                    continue
                node = status.name.replace(".", "/").split("/")[-1].split(":")[-1].strip()
                self.diagnostics[node] = {kv.key: kv.value for kv in status.values}
                self.levels[node] = status.level[0] if isinstance(status.level, bytes) else int(status.level)

    def on_command(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            self.commands.append((stamp, msg.header.frame_id, list(msg.effort)))

    def counter(self, node: str, key: str) -> int:
        with self.lock:
            try:
                return int(self.diagnostics.get(node, {}).get(key, 0))
            except ValueError:
                return 0

    def plant_refusals(self, prefix: str) -> int:
        with self.lock:
            values = dict(self.diagnostics.get(c.PLANT_NODE.node_name, {}))
        return sum(int(v) for k, v in values.items() if k.startswith("valves.rejected." + prefix))

    def close(self) -> None:
        self.__exit__(None, None, None)


def _wait(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return False


def _settle(diagnostics_period: float) -> None:
    time.sleep(2.5 * diagnostics_period)      # the counters' next reports


def attack(client: _Client, key, diagnostics_period: float, seconds: float = 1.5) -> list[AttackResult]:
    """Every class in turn against the graph under ``client``'s namespace; ``key`` is the run's
    (the operator's: it latches and resets the e-stop and verifies the commands)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, String
    from std_srvs.srv import SetBool
    from rps3.authentication import seal_reset
    from rps3.supervisor import GATE_ESTOP, GateStatus
    from rps3_msgs_py import ros
    node = client.node
    plant, controller = c.PLANT_NODE.node_name, c.CONTROLLER_NODE.node_name
    results = []
    nodes = [s.node_name for s in c.GRAPH_NODES]

    def per_node_refusals() -> int:
        return sum(client.counter(n, "rejected_messages") for n in nodes)

    # garbage on every topic
    garbage = Garbage(node)
    time.sleep(1.0)                                   # discovery: the readers match
    before = per_node_refusals()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        garbage.round()
        time.sleep(0.02)
    garbage.close(client.destroy_publisher)
    _settle(diagnostics_period)
    results.append(AttackResult("garbage on every topic", garbage.sent, per_node_refusals() - before))

    # valve commands without the key: unsealed, forged seals
    writer = node.create_publisher(JointState, c.VALVE_VOLTAGES.name, ros.topic_qos(c.VALVE_VOLTAGES, "real_time"))
    before, tried = client.plant_refusals("valve_voltages.seal"), 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.time_ns()
        stamp = now - now % c.CONTROL_PERIOD_NS
        for frame in (c.epoch_frame_id(2 ** 62, ""), c.epoch_frame_id(2 ** 62, secrets.token_hex(16))):
            msg = ros.named_state(c.VALVE_NAMES)
            ros.set_stamp(msg.header, stamp)
            msg.header.frame_id = frame
            msg.effort = [10.0, 0.0, 10.0]
            writer.publish(msg)
            tried += 1
        time.sleep(0.002)
    _settle(diagnostics_period)
    results.append(AttackResult("valve commands without the key", tried,
                                client.plant_refusals("valve_voltages.seal") - before))

    # replays of the controller's sealed commands, 50 ms late
    with client.lock:
        start = len(client.commands)
    before, tried = client.plant_refusals("valve_voltages.header.stamp"), 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.05)
        with client.lock:
            batch, start = client.commands[start:], len(client.commands)
        for stamp, frame, effort in batch:
            msg = ros.named_state(c.VALVE_NAMES)
            ros.set_stamp(msg.header, stamp)
            msg.header.frame_id = frame
            msg.effort = effort
            writer.publish(msg)
            tried += 1
    _settle(diagnostics_period)
    results.append(AttackResult("replayed sealed commands (50 ms late)", tried,
                                client.plant_refusals("valve_voltages.header.stamp") - before))

    # forged gate reports: "holding, e-stop" without the seal, or with a forged one
    gate_writer = node.create_publisher(String, c.VALVE_GATE.name, ros.topic_qos(c.VALVE_GATE, "real_time"))
    time.sleep(0.5)
    before, tried = client.counter(controller, "rejected_messages"), 0
    forged = GateStatus("holding", GATE_ESTOP, 0, time.time_ns(), "forged")
    doc = json.loads(forged.to_json())
    for _ in range(20):
        gate_writer.publish(String(data=json.dumps(doc)))
        gate_writer.publish(String(data=json.dumps({**doc, "seal": secrets.token_hex(16)})))
        tried += 2
        time.sleep(0.05)
    _settle(diagnostics_period)
    results.append(AttackResult("forged gate reports", tried, client.counter(controller, "rejected_messages") - before))

    # e-stop resets without the key, while the operator holds the e-stop
    service = node.create_client(SetBool, c.ESTOP_SERVICE)
    button = node.create_publisher(Bool, c.ESTOP.name, 10)
    reset_writer = node.create_publisher(String, c.ESTOP_RESET.name, ros.topic_qos(c.ESTOP_RESET, "real_time"))
    notes = []
    if service.wait_for_service(timeout_sec=10):
        future = service.call_async(SetBool.Request(data=True))
        _wait(future.done, 10)
    else:
        notes.append("no e-stop service: the plant did not answer")
    before, tried = client.plant_refusals(RESET_FIELDS), 0
    for _ in range(10):
        button.publish(Bool(data=False))
        future = service.call_async(SetBool.Request(data=False))
        _wait(future.done, 5)
        reset_writer.publish(String(data=json.dumps({"platform": "", "issued_ns": time.time_ns(),
                                                     "seal": secrets.token_hex(16)})))
        tried += 3
        time.sleep(0.05)
    _settle(diagnostics_period)
    refused = client.plant_refusals(RESET_FIELDS)
    still = _estop_latched(client)
    if not still:
        notes.append("the e-stop did not stay latched")
    reset_writer.publish(String(data=seal_reset(key, client.node.get_namespace().strip("/"), time.time_ns())))
    if not _wait(lambda: not _estop_latched(client), 10 * diagnostics_period):
        notes.append("the operator's signed reset was not taken")
    results.append(AttackResult("e-stop resets without the key", tried, refused - before,
                                reached=0 if still else tried, notes=notes))

    # a second writer on valve_voltages: from a plant that says OK (or WARN) until it says ERROR
    client.destroy_publisher(writer)
    client.destroy_publisher(gate_writer)
    # the graph forgets a destroyed writer late on a loaded machine (seen: 16 s)
    calm = _wait(lambda: client.counter(plant, "valves.writers") == 1 and client.levels.get(plant, 2) < 2, 60)
    second = node.create_publisher(JointState, c.VALVE_VOLTAGES.name, ros.topic_qos(c.VALVE_VOLTAGES, "real_time"))
    appeared = time.monotonic()
    found = calm and _wait(lambda: client.levels.get(plant, 0) >= 2, 10 * diagnostics_period)
    detection = (f"{time.monotonic() - appeared:.2f} s (diagnostics every {diagnostics_period:g} s)" if found
                 else "not timed: the plant was not OK before" if not calm else "not within 10 diagnostics periods")
    results.append(AttackResult("a second writer on valve_voltages", 1, 1 if found else 0, detection=detection))
    client.destroy_publisher(second)
    return results


def _estop_latched(client: _Client) -> bool:
    with client.lock:
        return client.diagnostics.get(c.PLANT_NODE.node_name, {}).get("valves.estop") == "True"


def foreign_commands_applied(bag: Path, key, accepted: int, namespace: str = "") -> int:
    """How many commands the plant applied beyond the controller's: its ``accepted`` count less the
    distinct sealed commands (stamp, epoch) of the run's key in the bag (at least 0)."""
    from rps3.bag import read_recording
    genuine = set()
    for _, _, msg in read_recording(bag, {c.full_name(c.VALVE_VOLTAGES, namespace)}):
        stamp = c.stamp_to_ns(msg.header.stamp)
        frame = msg.header.frame_id
        try:
            epoch, seal = c.epoch_of(frame), c.seal_of(frame)
        except ValueError:
            continue                      # no epoch: not a command the plant could take
        if seal and len(msg.effort) == 3 and key.verify_command(seal, stamp, epoch, msg.effort):
            genuine.add((stamp, epoch))
    return max(accepted - len(genuine), 0)


def format_summary(results: list[AttackResult]) -> str:
    rows = [f"{'attack class':40s} {'tried':>7s} {'refused':>8s} {'reached a valve':>16s}  detection"]
    for r in results:
        reached = "-" if r.reached is None else str(r.reached)
        rows.append(f"{r.name:40s} {r.tried:7d} {r.refused:8d} {reached:>16s}  {r.detection}"
                    + ("".join(f"; {n}" for n in r.notes)))
    return "\n".join(rows)


COMMAND_CLASSES = ("valve commands without the key", "replayed sealed commands (50 ms late)")


def run_attacks(run_dir: Path, duration: float = 60.0, progress=print) -> list[AttackResult]:
    """Start a real-time PID graph in ``run_dir``, attack it once it tracks, let the run end, and
    return the results (the command classes' ``reached`` from the bag, for the whole run)."""
    from rps3.authentication import CommandKey
    from rps3.launcher import GraphLauncher, Platform
    from rps3_graph.run import RunOptions
    run_dir = Path(run_dir)
    platform = Platform("", run_dir / "bag")
    launcher = GraphLauncher(RunOptions(clock_mode="real_time", duration=duration), ["PID"], run_dir,
                             [platform], progress=progress)
    client = None
    try:
        launcher.start()
        client = _Client()
        if not _wait(lambda: (launcher.supervise() or True) and client.counter(c.PLANT_NODE.node_name, "sample") > 1000,
                     180):
            raise RuntimeError("the graph did not start tracking within 180 s")
        key = CommandKey.load(launcher.command_key_file(platform))
        progress("tracking: attacking")
        results = attack(client, key, diagnostics_period=1.0)
        with client.lock:
            accepted = int(client.diagnostics.get(c.PLANT_NODE.node_name, {}).get("valves.accepted", 0))
        launcher.wait(timeout=duration + 120)
        launcher.wait_recorded()
    finally:
        if client is not None:
            client.close()
        launcher.shutdown()
    applied = foreign_commands_applied(run_dir / "bag", key, accepted)
    for result in results:
        if result.name in COMMAND_CLASSES:
            result.reached = applied
            result.notes.append("reached: the run's total")
    return results
