"""The graph's node base on rclpy: declared parameters (the run's options and every gain and
limit of the packaged YAML), the latched and stamped publishers, batch readers, and
:class:`GraphNode`, which every rps3 node is."""
from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import rclpy
import rclpy.node
import rclpy.task
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_impl
from rclpy.logging import LoggingSeverity

from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py.ros import qos_profile, topic_qos

_SEVERITY = {"info": LoggingSeverity.INFO, "warning": LoggingSeverity.WARN, "error": LoggingSeverity.ERROR}


# ---- parameters ----------------------------------------------------------------------------------
def describe(text: str, lo: float | None = None, hi: float | None = None, integer: bool = False,
             read_only: bool = True) -> ParameterDescriptor:
    """A parameter descriptor with its range (refused outside it, by rclpy)."""
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def _config_loaders() -> dict:
    from rps3.config.control import load_control_config
    from rps3.config.estimation import load_estimation_config
    from rps3.config.pid import load_pid_config
    from rps3.config.safety import load_safety_config
    return {"control": load_control_config, "estimation": load_estimation_config,
            "pid": load_pid_config, "safety": load_safety_config}


CONFIG_FILES = ("control", "estimation", "pid", "safety")   # src/rps3/config/<name>.yaml


def _parameter_type(value):
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return value


def config_descriptor(unit_and_range: dict, path: str) -> ParameterDescriptor:
    """A configuration field's descriptor: its doc, SI unit and range (the schema checks every set
    of it in full, rps3.config.schema; the range here is what `ros2 param describe` shows)."""
    doc = unit_and_range.get("doc") or path
    unit = unit_and_range.get("unit")
    text = f"{doc} [{unit}]" if unit and unit != "1" else doc
    choices = unit_and_range.get("choices")
    if choices:
        text += f" (one of: {', '.join(choices)})"
    d = ParameterDescriptor(description=text, read_only=False)
    lo, hi = unit_and_range.get("lo"), unit_and_range.get("hi")
    if lo is not None or hi is not None:
        d.additional_constraints = (f">= {lo}" if lo is not None else "") + \
            (", " if lo is not None and hi is not None else "") + (f"<= {hi}" if hi is not None else "")
    return d


def declare_configuration(node) -> dict:
    """Every gain and limit of control.yaml, estimation.yaml, pid.yaml and safety.yaml as a
    declared parameter ``<file>.<section>.<field>`` (``control.arc.robust_h2``, SI units), with
    its default from the YAML file (``<file>_config``: another file in the same format; '' = the
    packaged one), so that ``ros2 param describe`` shows it and a ``--params-file`` sets it.
    Returns {file: validated configuration}. A set at run time is validated by the schema as a
    whole section (refused with the field and the limit named) and takes effect at the next
    episode; a value refused at start-up stops the node with that message."""
    from rps3.config.schema import ConfigError, nested, parameters_of
    loaders = _config_loaders()
    out, names = {}, {}
    for file in CONFIG_FILES:
        node.declare_parameter(f"{file}_config", "", describe(
            f"{file} YAML path ('' = the packaged {file}.yaml): the defaults of the {file}.* parameters"))
        path = node.get_parameter(f"{file}_config").value or None
        base = loaders[file](path)
        declared = []
        for name, value, meta in parameters_of(base):
            full = f"{file}.{name}"
            node.declare_parameter(full, _parameter_type(value), config_descriptor(meta, full))
            declared.append(name)
        names[file] = declared
        values = {name: node.get_parameter(f"{file}.{name}").value for name in declared}
        try:
            out[file] = loaders[file](path, nested(values))
        except ConfigError as exc:
            raise ValueError(f"parameter {file}.{exc}") from None

    def check(parameters):
        from rcl_interfaces.msg import SetParametersResult
        changed = {}
        for p in parameters:
            file, _, name = p.name.partition(".")
            if file in names and name in names[file]:
                changed.setdefault(file, {})[name] = p.value
        for file, values in changed.items():
            current = {name: node.get_parameter(f"{file}.{name}").value for name in names[file]}
            current.update(values)
            path = node.get_parameter(f"{file}_config").value or None
            try:
                node.configuration[file] = loaders[file](path, nested(current))
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=f"{file}.{exc}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    return out


def declare_common(node) -> dict:
    """Parameters every rps3 node takes (the run's configuration). Returns their values."""
    node.declare_parameter("scenario", "compound", describe(
        "scenario name (packaged) or YAML path: trajectories, loads, seed, identification"))
    node.declare_parameter("platform_config", "", describe("platform YAML path ('' = packaged platform.yaml)"))
    node.declare_parameter("clock_mode", "lockstep", describe("lockstep | real_time"))
    node.declare_parameter("duration", 0.0, describe("tracking duration override in s (0 = the scenario's)", 0.0, 3600.0))
    node.declare_parameter("identification_duration", 0.0, describe(
        "identification excitation duration override in s (0 = the scenario's)", 0.0, 600.0))
    node.declare_parameter("rigid_body", True, describe("controllers' posture-dependent rigid-body model (False: the paper's)"))
    node.declare_parameter("load", "", describe("plant load name override ('' = the scenario's)"))
    node.declare_parameter("seed", -1, describe("sensor-noise seed override (-1 = the scenario's)", -1, 2**31 - 1, integer=True))
    node.declare_parameter("cueing", "", describe(
        "telemetry file (.csv, or a bag of sensor_msgs/Imu) whose motion cueing the tracking follows "
        "('' = the scenario's trajectory)"))
    values = {name: node.get_parameter(name).value for name in
              ("scenario", "platform_config", "clock_mode", "duration", "identification_duration",
               "rigid_body", "load", "seed", "cueing")}
    if values["clock_mode"] not in c.CLOCK_MODES:
        raise ValueError(f"parameter clock_mode = {values['clock_mode']!r}: must be one of "
                         f"{', '.join(c.CLOCK_MODES)}")
    return values


def declare_command_key(node):
    """The node's ``command_key_file`` parameter and the key in it (rps3.authentication): the
    launcher makes one per platform and run; a node started by hand uses the documented default
    path, made by the first node that needs it. A key file other users can read, or a malformed
    one, stops the node with a line that names it."""
    from rps3.authentication import CommandKeyError, default_key_path, load_or_create
    node.declare_parameter("command_key_file", "", describe(
        "file of the key that seals valve commands (mode 0600; '' = $ROS_HOME/rps3/command.key, made "
        "if missing); the plant applies only commands sealed with it"))
    path = node.get_parameter("command_key_file").value or default_key_path()
    try:
        return load_or_create(Path(path))
    except CommandKeyError as exc:
        raise ValueError(f"parameter command_key_file: {exc}") from None



CONNECT_POLL = 0.2          # s between two checks of a node's inputs, until it is connected
CONNECT_LOG_AFTER = 5.0     # s: a node still not connected then says what it waits for...
CONNECT_LOG_EVERY = 15.0    # s: ...and again this often

class _LatchedPublisher:
    """A latched topic's publisher that sends its newest message again when a reader joins.

    Fast DDS does not always deliver a transient-local writer's history to a reader that joins
    late (eProsima/Fast-DDS#3822, 5-10 % of late joiners there; seen here: a restarted recorder
    that never got run_config, a restarted controller that never got its episode). The node polls
    its latched writers (GraphNode.LATCHED_POLL) and sends the newest message once more for a new
    reader: when the graph first lists it and on the next RESENDS polls, since the graph can list
    a reader before the writer has matched it (a copy sent then reaches nobody: a restarted
    controller took its episode 8 s late), and whenever the writer's matched count grows. (With a
    publisher-matched event handler instead, a container died of a segmentation fault in this
    rclpy build's EventsExecutor once one of its nodes was destroyed.) A reader of a latched topic
    takes the same message twice as the same state, so the copies cost nothing when the history
    did arrive."""
    __slots__ = ("publisher", "newest", "readers", "matched", "pending")
    RESENDS = 2

    def __init__(self, publisher):
        self.publisher = publisher
        self.newest = None
        self.readers: set = set()
        self.matched = 0
        self.pending = 0

    def publish(self, msg) -> None:
        self.newest = msg
        self.publisher.publish(msg)

    def resend_to_new_readers(self, node) -> None:
        readers = {bytes(info.endpoint_gid) for info in
                   node.get_subscriptions_info_by_topic(self.publisher.topic_name)}
        matched = self.publisher.get_subscription_count()
        joined = bool(readers - self.readers)
        resend = joined or matched > self.matched or self.pending > 0
        self.pending = self.RESENDS if joined else max(self.pending - 1, 0)
        self.readers, self.matched = readers, matched
        if resend and self.newest is not None:
            self.publisher.publish(self.newest)

    def __getattr__(self, name):
        return getattr(self.publisher, name)


class _StampedPublisher:
    """A 1 kHz stream's publisher that keeps the newest header stamp (ns) it sent; the rest of the
    rclpy Publisher is reached through it."""
    __slots__ = ("publisher", "newest")

    def __init__(self, publisher):
        self.publisher = publisher
        self.newest = -1

    def publish(self, msg) -> None:
        self.publisher.publish(msg)
        stamp = cdr.stamp_ns(msg) if isinstance(msg, (bytes, bytearray)) else c.stamp_to_ns(msg.header.stamp)
        if stamp > self.newest:
            self.newest = stamp

    def __getattr__(self, name):
        return getattr(self.publisher, name)


BATCH_DEPTH = 2000      # samples a batch reader's history holds: 2 s at 1 kHz (a reader at a
#                         low priority on 2 busy cores went without the CPU for over 1 s)


class BatchSubscription:
    """A raw subscription taken in batches (GraphNode.batch_subscription)."""
    __slots__ = ("sub", "node", "stream", "topic_name")

    def __init__(self, sub, node: "GraphNode", stream: str | None):
        self.sub, self.node, self.stream = sub, node, stream
        self.topic_name = sub.topic_name

    def take(self, limit: int | None = None) -> list[tuple[bytes, int]]:
        """The messages queued since the last take (at most ``limit``), oldest first, as (CDR
        bytes, the middleware's receive time in ns, system clock)."""
        sub, out = self.sub, []
        received = self.node._received
        with sub.handle:
            take = sub.handle.take_message
            while limit is None or len(out) < limit:
                got = take(sub.msg_type, True)
                if got is None:
                    return out
                if self.stream is None or received(self.stream, got[0]):
                    out.append((got[0], got[1]["received_timestamp"]))
        return out

    def get_publisher_count(self) -> int:
        return self.sub.get_publisher_count()


class GraphNode(rclpy.node.Node):
    """Base of the rps3 nodes: the run's common parameters, contract-typed pub/sub, a done future.

    Subclasses create their entities in ``__init__`` and call :meth:`finish` when their work is
    over. The EventsExecutor of this rclpy build also serves subscriptions created or destroyed
    later (measured: a reader created mid-stream receives the transient-local history; the
    identification node relies on it).
    """

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self._logged_at: dict = {}                # log_throttled: (code, line) -> when last logged
        self.done = rclpy.task.Future()
        from .run import RunOptions
        self.common = declare_common(self)
        self.configuration = declare_configuration(self)
        self.options = RunOptions.from_parameters(self.common)
        self.clock_mode = self.options.clock_mode
        self.rejected = 0
        self.declare_parameter("niceness", 0, describe(
            "nice value of every thread of this process, -20 (first) .. 19 (0 = default); a negative "
            "value without CAP_SYS_NICE is refused by the OS and the node says so (rps3.scheduling)",
            -20, 19, integer=True))
        niceness = self.get_parameter("niceness").value
        self.declare_parameter("middleware_niceness", niceness, describe(
            "nice value of the process's other threads (the middleware's receive threads), -20 .. 19; "
            "default: niceness (rps3.scheduling)", -20, 19, integer=True))
        from rps3.scheduling import apply_niceness
        self.scheduling = apply_niceness(niceness, self.get_parameter("middleware_niceness").value)
        if "refused" in self.scheduling:
            self.get_logger().warning(f"scheduling: {self.scheduling}")
        self.declare_parameter("diagnostics_period", 1.0, describe(
            "seconds (steady clock) between /diagnostics reports", 0.1, 60.0))
        from diagnostic_msgs.msg import DiagnosticArray
        self._diagnostics = self.create_publisher(DiagnosticArray, c.DIAGNOSTICS_TOPIC.name,
                                                  qos_profile(c.DIAGNOSTICS))
        self._diagnostics_timer = self.create_timer(self.get_parameter("diagnostics_period").value,
                                                    self.publish_diagnostics, clock=steady_clock())
        # Connection (contract.NodeStatus): the inputs this node waits for, {absolute topic: the
        # publishers it needs}; ``connected`` completes once each has them.
        from std_msgs.msg import String
        self.input_publishers: dict[str, int] = {}
        self._input_readers: dict[str, object] = {}     # topic -> this node's subscription on it
        self._newest_in: dict[str, int] = {}             # 1 kHz streams: the newest stamp received
        self._stream_publishers: list[_StampedPublisher] = []
        self._latched_publishers: list[_LatchedPublisher] = []
        self._batch_node = None                          # the companion node of batch_subscription
        self._batch_subscriptions: list[BatchSubscription] = []
        self.declare_parameter("fault_lost_input", "", describe(
            "fault injection: '<stream>@<s>' drops every message of that 1 kHz input stamped s or "
            "more into the episode the node follows, as a data path lost mid-run would; "
            "'<stream>@<s>+<d>' only for d seconds of samples (lost messages, then the path is back); "
            "once per run (a restarted node finds the mark in ROS_LOG_DIR and receives again); "
            "'' = none"))
        self._lost_input = self._lost_input_fault(self.get_parameter("fault_lost_input").value)
        self.connected = rclpy.task.Future()
        self.missing_inputs: list[str] | None = None      # None: not checked yet
        self.episode_taken = -1
        self._connect_started = time.monotonic()
        self._connect_logged = 0.0
        self._node_status = self.publisher(c.NODE_STATUS, String)
        if self.get_parameter("use_sim_time").value and c.published_in_graph(c.CLOCK, self.clock_mode):
            self.expect_publishers(self.resolve_topic_name(c.CLOCK.name))
        self._connect_timer = self.create_timer(CONNECT_POLL, self.check_connected, clock=steady_clock())

    def declare_priorities(self, callback_priority: int, receive_priority: int) -> None:
        """Parameters ``callback_priority`` and ``receive_priority`` (their defaults given); in real
        time, applied to the calling thread (the one that will spin this node's callbacks) and to
        the process's middleware receive threads. For a node on the 1 kHz path: one whose
        callbacks wait on the samples and whose work per sample is small."""
        self.declare_parameter("callback_priority", callback_priority, describe(
            "real time: SCHED_FIFO priority (1-99; 0 = time-shared) of the thread that runs this "
            "node's callbacks, below the plant loop's 50 (rps3.scheduling.real_time_thread): it "
            "sleeps between samples or batches, and time-shared at nice -10 the controller went "
            "without the CPU for the watchdog's 20 ms dozens of times a minute on 2 busy cores",
            0, 99, integer=True))
        self.declare_parameter("receive_priority", receive_priority, describe(
            "real time: SCHED_FIFO priority (1-99; 0 = time-shared) of this process's middleware "
            "receive threads, which deliver the samples to the callbacks "
            "(rps3.scheduling.real_time_receive_threads)", 0, 99, integer=True))
        if self.clock_mode == "lockstep":
            return
        from rps3.scheduling import real_time_receive_threads, real_time_thread
        for parameter, apply in (("callback_priority", real_time_thread),
                                 ("receive_priority", real_time_receive_threads)):
            priority = self.get_parameter(parameter).value
            refused = apply(priority) if priority else ""
            if refused:
                self.get_logger().warning(f"{parameter} {priority}: {refused}; time-shared")

    def expect_publishers(self, topic_name: str, count: int = 1, reader=None) -> None:
        """Count ``topic_name`` (absolute) among the inputs this node waits for, with at least
        ``count`` publishers; ``reader``: this node's subscription on it, whose matched writers
        then count (else the writers its participant has discovered)."""
        self.input_publishers[topic_name] = max(count, self.input_publishers.get(topic_name, 0))
        if reader is not None:
            self._input_readers[topic_name] = reader

    def _publishers_of(self, topic_name: str) -> int:
        reader = self._input_readers.get(topic_name)
        return reader.get_publisher_count() if reader is not None else self.count_publishers(topic_name)

    def check_connected(self) -> None:
        """Every CONNECT_POLL s until connected: which inputs lack publishers, as this node's own
        subscription counts the writers the middleware has matched to it (a reader that discovered
        a writer in the graph may still not be matched to it, and then receives nothing; /clock,
        read by rclpy's own time source, counts the writers its participant has discovered).
        Each change goes out on ``node_status``; a node still waiting says on what, after
        CONNECT_LOG_AFTER s and every CONNECT_LOG_EVERY s after that."""
        if self.done.done():
            return
        missing = sorted(name for name, count in self.input_publishers.items() if self._publishers_of(name) < count)
        now = time.monotonic()
        if not missing:       # logged before it is said: the log's order is then the graph's
            self.get_logger().info(f"connected: every input has its publishers "
                                   f"({now - self._connect_started:.1f} s after the node was built)")
        if missing != self.missing_inputs:
            self.missing_inputs = missing
            self._publish_status()
        if not missing:
            self.destroy_timer(self._connect_timer)
            self.connected.set_result(True)
        elif now - self._connect_started >= CONNECT_LOG_AFTER and now - self._connect_logged >= CONNECT_LOG_EVERY:
            self._connect_logged = now
            self.get_logger().warning(f"waiting {now - self._connect_started:.0f} s "
                                      f"{c.WAITING_FOR_PUBLISHERS}{', '.join(missing)}")

    def took_episode(self, index: int) -> None:
        """Say on node_status that this node has taken up episode ``index`` (its own state for it
        is built): the sequencer names a follower that has not (contract.EPISODE_FOLLOWERS)."""
        self.episode_taken = int(index)
        self._publish_status()
        # and on stdout, for the launcher: a node whose middleware went mute after a restart (seen:
        # matched, yet neither the latched episode in nor its own status out) is still heard there
        print(f"{c.Status.TOOK} {self.get_name()} {index}", flush=True)

    def _publish_status(self) -> None:
        from std_msgs.msg import String
        missing = self.missing_inputs if self.missing_inputs is not None else sorted(self.input_publishers)
        status = c.NodeStatus(self.get_name(), tuple(missing), self.episode_taken)
        self._node_status.publish(String(data=status.to_json()))

    def diagnostic_values(self) -> dict:
        """Node-specific health for /diagnostics (subclasses extend it)."""
        return {}

    def publish_diagnostics(self) -> None:
        if self.done.done():
            return                  # finished: maybe destroyed already (run_nodes)
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        values = {"rejected_messages": self.rejected, "clock_mode": self.clock_mode,
                  "scheduling": self.scheduling,
                  "inputs_without_publishers": ", ".join(self.missing_inputs or []) or "-",
                  **self.stream_stamps(), **self.diagnostic_values()}
        errors = self.diagnostic_errors()
        if errors:
            level, message = DiagnosticStatus.ERROR, "; ".join(errors)
        elif self.rejected:
            level, message = DiagnosticStatus.WARN, f"{self.rejected} messages refused"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(), hardware_id="rps3",
                                  message=message, values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def diagnostic_errors(self) -> list[str]:
        """What makes this node's /diagnostics status ERROR now (none by default)."""
        return []

    def publisher(self, topic: c.Topic, msg_type):
        """A contract publisher; on a 1 kHz stream it keeps the newest stamp it sent (/diagnostics
        contract.NEWEST_OUT: the sequencer tells a reader that stopped receiving by it)."""
        publisher = self.create_publisher(msg_type, topic.name, topic_qos(topic, self.clock_mode))
        if topic.kind in ("latched", "status"):
            latched = _LatchedPublisher(publisher)
            if not self._latched_publishers:
                self.create_timer(self.LATCHED_POLL, self._resend_latched, clock=steady_clock())
            self._latched_publishers.append(latched)
            return latched
        if topic.kind != "stream":
            return publisher
        stamped = _StampedPublisher(publisher)
        self._stream_publishers.append(stamped)
        return stamped

    LATCHED_POLL = 0.5          # s (steady) between two looks for new readers of latched topics

    def _resend_latched(self) -> None:
        for latched in self._latched_publishers:
            latched.resend_to_new_readers(self)

    def subscription(self, topic: c.Topic, msg_type, callback, raw: bool = False):
        """A contract subscription; one the graph publishes counts among the inputs the node waits
        for. On a 1 kHz stream taken raw it keeps the newest stamp received (contract.NEWEST_IN)."""
        if topic.kind == "stream" and raw:
            callback = self._stamp_keeping(self.resolve_topic_name(topic.name), callback)
        elif topic.kind != "stream":
            callback = self._refusing(topic, callback)
        spec = c.qos_for(topic, self.clock_mode)
        if topic.kind == "latched":     # a flood from another writer must not push the genuine one out
            spec = c.QosSpec(spec.reliability, spec.durability, max(spec.depth, c.LATCHED_READER_DEPTH))
        sub = self.create_subscription(msg_type, topic.name, callback, qos_profile(spec), raw=raw)
        if c.published_in_graph(topic, self.clock_mode):
            self.expect_publishers(sub.topic_name, reader=sub)
        return sub

    def _lost_input_fault(self, text: str):
        """fault_lost_input as [absolute topic, its mark file, from s, for s, the episode it began
        in or None], or None (none, or done in this run)."""
        if not text:
            return None
        topic, _, when = text.partition("@")
        at, plus, length = when.partition("+")
        names = {t.name for t in c.TOPICS if t.kind == "stream"}
        try:
            seconds, duration = float(at), float(length) if plus else math.inf
        except ValueError:
            seconds = duration = math.nan
        if topic not in names or not (math.isfinite(seconds) and duration > 0.0):
            raise ValueError(f"parameter fault_lost_input = {text!r}: '<stream>@<s>' or '<stream>@<s>+<d>' "
                             f"(d > 0) expected, <stream> one of {', '.join(sorted(names))}")
        name = self.resolve_topic_name(topic)
        mark = Path(os.environ.get("ROS_LOG_DIR", ".")) / f"{self.get_name()}.lost_input.{topic}"
        return None if mark.exists() else [name, mark, seconds, duration, None]

    def _input_lost(self, topic_name: str, stamp_ns: int) -> bool:
        """fault_lost_input: this message of ``topic_name``, stamped ``stamp_ns``, is dropped."""
        lost = self._lost_input
        episode = getattr(self, "episode", None)
        if lost[0] != topic_name or episode is None:
            return False
        into = (stamp_ns - episode.start_ns) * 1e-9
        if lost[4] is None:
            if into < lost[2]:
                return False
            lost[1].touch()
            lost[4] = episode.index
            self.get_logger().warning(f"fault injection: {topic_name} is lost from {lost[2]:g} s into episode "
                                      f"{episode.index}" + ("" if math.isinf(lost[3]) else f" for {lost[3]:g} s")
                                      + " (fault_lost_input)")
        if math.isinf(lost[3]):
            return True
        return episode.index == lost[4] and lost[2] <= into < lost[2] + lost[3]

    def _refusing(self, topic: c.Topic, callback):
        """A latched or status message that does not parse (malformed JSON, a wrong schema or
        types, a foreign episode) is refused and counted, naming the topic and what is wrong, and
        the node keeps running: one bad message must not stop a node, and with it the run."""
        def refuse_garbage(msg) -> None:
            try:
                callback(msg)
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                self.rejected += 1
                self.log_throttled("warning", f"{topic.name} message refused: {type(exc).__name__}: {exc}", 1.0)
        return refuse_garbage

    def log_throttled(self, level: str, text: str, period: float = 1.0) -> None:
        """Log ``text`` at ``level`` ("info", "warning", "error") at most once per ``period`` s for
        each logging site, straight to rcutils (what rclpy's logger calls in the end). rclpy's
        Python logger looks up its caller's source line (inspect, file reads) on every call,
        throttled or not: about a millisecond here, tens under load, and a node that refuses a
        flood of messages stalled its 1 kHz work on it (seen: the trajectory node's desired stream
        gapping 20 ms once a second under garbage)."""
        site = sys._getframe(1)
        key = (site.f_code, site.f_lineno)
        now = time.monotonic()
        if now - self._logged_at.get(key, -math.inf) < period:
            return
        self._logged_at[key] = now
        severity = _SEVERITY[level]
        logger = self.get_logger()
        if logger.is_enabled_for(severity):
            _rclpy_impl.rclpy_logging_rcutils_log(severity, logger.name, text, site.f_code.co_name,
                                                  site.f_code.co_filename, site.f_lineno)

    def _stamp_keeping(self, topic_name: str, callback):
        def keep_stamp(raw: bytes) -> None:
            if self._received(topic_name, raw):
                callback(raw)
        return keep_stamp

    def _received(self, topic_name: str, raw: bytes) -> bool:
        """A 1 kHz stream message arrived: keep its stamp (contract.NEWEST_IN); False when the
        fault_lost_input drops it."""
        if len(raw) >= 12:              # a shorter one is the reader's to refuse
            stamp = cdr.stamp_ns(raw)
            if self._lost_input is not None and self._input_lost(topic_name, stamp):
                return False
            if stamp > self._newest_in.get(topic_name, -1):
                self._newest_in[topic_name] = stamp
        return True

    def batch_subscription(self, topic: c.Topic, msg_type, qos=None) -> "BatchSubscription":
        """A contract subscription whose messages this node takes when it chooses
        (:meth:`BatchSubscription.take`), raw, instead of one executor callback per message.

        For a reader off the 1 kHz critical path (the recorder, the estimator in real time, the
        identification's collection): one callback per message wakes the process's Python thread
        once per message (about 55 us of CPU each on this machine), a batch taken every 10 ms
        costs about 27 us per message and one wake-up per batch (measured: 3 streams at 1 kHz, one
        reader process). The subscription lives on a companion node (``<name>_batch``, same
        context and namespace) that no executor serves; its reader history (``qos``, default the
        stream's contract QoS with a depth of BATCH_DEPTH) must hold what arrives between takes.
        """
        if self._batch_node is None:
            self._batch_node = rclpy.create_node(
                f"{self.get_name()}_batch", namespace=self.get_namespace(), context=self.context,
                start_parameter_services=False, enable_rosout=False)
        name = self.resolve_topic_name(topic.name)
        if qos is None:
            spec = c.qos_for(topic, self.clock_mode)
            qos = qos_profile(c.QosSpec(spec.reliability, spec.durability, max(spec.depth, BATCH_DEPTH)))
        sub = self._batch_node.create_subscription(msg_type, name, lambda _raw: None, qos, raw=True)
        if c.published_in_graph(topic, self.clock_mode):
            self.expect_publishers(sub.topic_name, reader=sub)
        batch = BatchSubscription(sub, self, name if topic.kind == "stream" else None)
        self._batch_subscriptions.append(batch)
        return batch

    def destroy_batch_subscription(self, batch: "BatchSubscription") -> None:
        self._batch_subscriptions.remove(batch)
        self._input_readers.pop(batch.topic_name, None)
        self.input_publishers.pop(batch.topic_name, None)
        self._batch_node.destroy_subscription(batch.sub)

    def destroy_node(self):
        if self._batch_node is not None:
            self._batch_node.destroy_node()
            self._batch_node = None
        return super().destroy_node()

    def stream_stamps(self) -> dict:
        """/diagnostics: the newest stamps received on the live 1 kHz subscriptions and sent."""
        live = {sub.topic_name for sub in self.subscriptions} | {b.topic_name for b in self._batch_subscriptions}
        out = {f"{c.NEWEST_IN}{name}": stamp for name, stamp in self._newest_in.items() if name in live}
        out.update({f"{c.NEWEST_OUT}{p.topic_name}": p.newest for p in self._stream_publishers if p.newest >= 0})
        return out

    def finish(self, code: int = 0) -> None:
        if not self.done.done():
            self.done.set_result(code)

    def close(self) -> None:
        """Release resources (files, threads); called once after spinning ends."""


def steady_clock():
    """For timers that must run whatever the ROS clock does (sim time stands still between steps)."""
    from rclpy.clock import Clock
    from rclpy.clock_type import ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def wall_ns() -> int:
    return time.monotonic_ns()
