"""What the controller-side nodes share: episode bookkeeping, stamp-matched sample buffers, and
the 1 kHz streams' fast readers.

Fast readers (issue 4): a 1 kHz payload is checked once, at this boundary, against the layout the
contract fixes for its stream. Its joint names are compared as raw CDR bytes (a precompiled pattern
per stream) instead of being decoded to strings, and its numbers are read with one struct unpack
and judged finite as Python floats. Any payload the fast reader does not recognise - other names,
lengths, a non-finite value, a truncated or odd buffer - goes through the full reader
(rps3_msgs_py.cdr views, rps3_msgs_py.convert), which accepts it or refuses it naming the field,
exactly as before; so the fast reader changes what a message costs, never what it means.
"""
from __future__ import annotations

import re
import struct
import time

import numpy as np
from std_msgs.msg import String
from sensor_msgs.msg import JointState

from rps3.loop import measurement_at
from rps3_msgs_py import cdr, contract as c
from rps3_msgs_py import convert
from rps3_graph.node import GraphNode, describe, steady_clock
from rps3_graph.process import freeze_objects
from rps3_graph.run import scenario_of, settings_of, trajectory_of


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_MALFORMED = (convert.MessageLayoutError, cdr.CdrError)


def names_pattern(names) -> re.Pattern:
    """The CDR of the sequence<string> ``names`` written from a 4-aligned offset, as a pattern:
    padding bytes are wildcards (Fast DDS leaves them uninitialised) and so is each string's NUL
    (the full reader, rps3_msgs_py.cdr, drops that byte unread)."""
    parts = [re.escape(_U32.pack(len(names)))]
    offset = 4
    for name in names:
        pad = -offset % 4
        data = name.encode()
        parts.append(b"." * pad + re.escape(_U32.pack(len(data) + 1) + data) + b".")
        offset += pad + 4 + len(data) + 1
    return re.compile(b"".join(parts), re.DOTALL)


def header_and_names(raw: bytes, names: re.Pattern):
    """(stamp ns, offset after the names) of a payload that starts with a std_msgs/Header and then
    the sequence<string> ``names`` matches (JointState's name, JointTrajectory's joint_names), read
    as rps3_msgs_py.cdr reads them; None for anything else (the full reader then refuses it, naming
    why: truncation, an odd encapsulation, a frame_id that is not UTF-8, other names)."""
    size = len(raw)
    if size < 16 or raw[0] != 0 or raw[1] != 1:
        return None
    sec, nsec = _STAMP.unpack_from(raw, 4)
    n = _U32.unpack_from(raw, 12)[0]              # header.frame_id, with its NUL
    pos = 16 + n
    if n == 0 or pos > size:
        return None
    if n > 1:
        try:
            raw[16:pos - 1].decode()
        except UnicodeDecodeError:
            return None
    pos += -pos % 4
    match = names.match(raw, pos)
    if match is None:
        return None
    return sec * 1_000_000_000 + nsec, match.end()


def state_arrays(raw: bytes, names: re.Pattern):
    """(stamp ns, ((count, offset) of position, velocity, effort)) of a sensor_msgs/JointState
    payload whose joint names match ``names``, read as rps3_msgs_py.cdr.JointStateView reads it;
    None for anything else (names, truncation, an odd header)."""
    head = header_and_names(raw, names)
    if head is None:
        return None
    stamp, pos = head
    size = len(raw)
    fields = []
    for _ in range(3):
        pos += -pos % 4
        if pos + 4 > size:
            return None
        count = _U32.unpack_from(raw, pos)[0]
        pos += 4
        start = pos
        if count:
            start += -(start - 4) % 8
            pos = start + 8 * count
            if pos > size:
                return None
        fields.append((count, start))
    return stamp, fields


def finite_doubles(raw: bytes, count: int, start: int, unpack: struct.Struct):
    """``count`` doubles at ``start`` as Python floats, or None if one is NaN or infinite (a sum
    of finite values that overflows also gives None: the full reader then decides)."""
    values = unpack.unpack_from(raw, start)
    total = sum(values)
    return values if total - total == 0.0 else None


class StateReader:
    """Fast reader of one JointState stream: names, the one array the contract uses and its
    length; ``decode(values)`` turns its finite floats into what rps3_msgs_py.convert returns
    (or None to refuse them, e.g. out of range: the full reader then says why)."""
    __slots__ = ("names", "field", "length", "unpack", "decode")

    def __init__(self, names, field: int, length: int, decode):
        self.names = names_pattern(names)
        self.field, self.length = field, length
        self.unpack = struct.Struct(f"<{length}d")
        self.decode = decode

    def read(self, raw: bytes):
        """(stamp, value) or None: see :func:`state_arrays`."""
        layout = state_arrays(raw, self.names)
        if layout is None:
            return None
        count, start = layout[1][self.field]
        if count != self.length:
            return None
        values = finite_doubles(raw, count, start, self.unpack)
        if values is None:
            return None
        value = self.decode(values)
        return None if value is None else (layout[0], value)


POSITION, EFFORT = 0, 2


def _rods(values):
    return np.array(values)


def _pressures(values):
    array = np.array(values)
    return array[0:3], array[3:6], float(array[6])


def _estimates(values):
    array = np.array(values)
    return array[:9].reshape(3, 3), array[9:12], array[12:]


def command_reader(low: float, high: float) -> StateReader:
    """valve_voltages -> u (3,) V as convert.valve_voltages(msg, low, high) reads it."""
    def voltages(values):
        for v in values:
            if not low <= v <= high:
                return None
        return np.array(values)
    return StateReader(c.VALVE_NAMES, EFFORT, 3, voltages)


class DesiredReader:
    """Fast reader of trajectory_msgs/JointTrajectory ``desired`` (one point of four 6-vectors),
    returning convert.desired's dict; None for anything else (see :class:`StateReader`)."""

    def __init__(self):
        self.names = names_pattern(c.DESIRED_NAMES)
        self.unpack = struct.Struct("<6d")

    def read(self, raw: bytes):
        head = header_and_names(raw, self.names)
        if head is None:
            return None
        stamp, pos = head
        size = len(raw)
        pos += -pos % 4
        if pos + 4 > size or _U32.unpack_from(raw, pos)[0] != 1:      # one point
            return None
        pos += 4
        arrays = []
        for _ in range(4):
            pos += -pos % 4
            if pos + 4 > size or _U32.unpack_from(raw, pos)[0] != 6:
                return None
            pos += 4
            pos += -(pos - 4) % 8
            if pos + 48 > size:
                return None
            values = finite_doubles(raw, 6, pos, self.unpack)
            if values is None:
                return None
            arrays.append(np.array(values))
            pos += 48
        pos += -pos % 4
        if pos + 8 > size:
            return None
        t_sec, t_nsec = _STAMP.unpack_from(raw, pos)
        q, v, a, j = arrays
        return stamp, {
            "time_from_start_ns": t_sec * 1_000_000_000 + t_nsec,
            "position": q[:3], "velocity": v[:3], "acceleration": a[:3], "jerk": j[:3],
            "posture": q[3:], "posture_dot": v[3:], "posture_ddot": a[3:], "posture_dddot": j[3:]}


# The full reader (view, decode) each fast reader stands for (EpisodeNode.store).
FAST_READERS = {
    (cdr.JointStateView, convert.rod_positions): StateReader(c.ROD_NAMES, POSITION, 3, _rods),
    (cdr.JointStateView, convert.pressures): StateReader(c.PRESSURE_NAMES, EFFORT, 7, _pressures),
    (cdr.JointStateView, convert.estimates): StateReader(c.ESTIMATE_NAMES, POSITION, len(c.ESTIMATE_NAMES), _estimates),
    (cdr.JointTrajectoryView, convert.desired): DesiredReader(),
}


class EpisodeNode(GraphNode):
    """Follows ``episode`` (and ``initial_parameters`` for ARCPI) and collects measurement(k) =
    joint_states(k) + pressures(k) by stamp. Subclasses implement :meth:`configure` and
    :meth:`advance` (called whenever new samples may complete a step)."""

    def __init__(self, name: str, batched: bool = False, callback_priority: int = 0,
                 receive_priority: int = 0):
        super().__init__(name)
        self.declare_priorities(callback_priority, receive_priority)
        self.settings = settings_of(self.options, self.configuration)
        self.scenario = scenario_of(self.options)
        self.dt = self.settings.platform.simulation.control_period
        # the physical envelope of a measurement: what no sensor can read never enters a buffer
        from rps3.supervisor import rod_limit
        self.rod_reading_limit = rod_limit(self.configuration["safety"], self.settings.platform)
        self.pressure_full_scale = self.settings.platform.sensors.pressure_range
        self.episode: c.Episode | None = None
        self.pending: c.Episode | None = None
        self.identified: dict | None = None
        self.rods: dict[int, object] = {}
        self.rod_history = None         # a rps3.velocity.RodHistory, for a node that needs the motion
        self.pressures: dict[int, tuple] = {}
        self.rejected = 0
        self.subscription(c.EPISODE, String, self.on_episode)
        self.subscription(c.INITIAL_PARAMETERS, JointState, self.on_initial_parameters)
        # 1 kHz streams arrive raw and are read straight from the CDR buffer (rps3_msgs_py.cdr).
        # A node off the critical path (``batched``) takes them in real time in batches, every
        # ``take_period``, and advances once per batch (GraphNode.batch_subscription).
        self.batches: list[tuple[object, object]] = []     # (BatchSubscription, handler)
        self.deferring = False
        if batched and self.clock_mode != "lockstep":
            self.declare_parameter("take_period", 0.01, describe(
                "real time: seconds (steady clock) between two takes of the 1 kHz inputs", 0.001, 0.2))
            self.batched_input(c.JOINT_STATES, JointState, self.on_rods)
            self.batched_input(c.PRESSURES, JointState, self.on_pressures)
            self.create_timer(self.get_parameter("take_period").value, self.take_batches,
                              clock=steady_clock())
        else:
            self.subscription(c.JOINT_STATES, JointState, self.on_rods, raw=True)
            self.subscription(c.PRESSURES, JointState, self.on_pressures, raw=True)

    def batched_input(self, topic: c.Topic, msg_type, handler) -> None:
        """Take ``topic`` in batches (:meth:`take_batches`), each message through ``handler``."""
        self.batches.append((self.batch_subscription(topic, msg_type), handler))

    def take_batches(self) -> None:
        """Every batched input's queued messages through its handler, then one advance (with
        ``deferring`` still set: a node may send one result per batch), then :meth:`after_batch`."""
        self.deferring = True
        try:
            for reader, handler in self.batches:
                for raw, _ in reader.take():
                    handler(raw)
            self.advance()
        finally:
            self.deferring = False
        self.after_batch()

    def after_batch(self) -> None:
        """What a batched node sends once per batch (nothing by default)."""

    def changed(self) -> None:
        """A sample was stored: advance now, or once the batch is in."""
        if not self.deferring:
            self.advance()

    # ---- episodes ----------------------------------------------------------------------------
    def on_episode(self, msg: String) -> None:
        episode = c.Episode.from_json(msg.data)
        if self.episode is not None and episode.index <= self.episode.index:
            return
        self.pending = episode
        self.try_configure()

    def on_initial_parameters(self, msg: JointState) -> None:
        try:
            self.identified = convert.initial_parameters(msg)
        except convert.MessageLayoutError as exc:
            self.reject(exc)
            return
        self.try_configure()

    def try_configure(self) -> None:
        episode = self.pending
        if episode is None:
            return
        if episode.controller == "ARCPI" and self.identified is None:
            return                      # wait for the identification result (latched)
        self.pending = None
        # the plan first: an episode this node cannot follow (another configuration's, a forged
        # one) is refused before anything of the episode in force changes
        settings = settings_of(self.options, self.configuration)        # parameters set since
        trajectory = trajectory_of(episode, self.scenario, settings)
        self.episode, self.settings, self.trajectory = episode, settings, trajectory
        self.rods = {k: v for k, v in self.rods.items() if episode.index_of(k) is not None}
        self.pressures = {k: v for k, v in self.pressures.items() if episode.index_of(k) is not None}
        self.configure(episode)
        if self.clock_mode != "lockstep":
            self.warm_up()
            freeze_objects()
        self.took_episode(episode.index)
        self.advance()

    def warm_up(self) -> None:
        """Real time: the episode's core (``self.core``, when it has ``warm_up``) loads its numba
        kernels before the first sample, not in the first control period (rps3.loop.ControllerStep.warm_up)."""
        warm = getattr(getattr(self, "core", None), "warm_up", None)
        if warm is not None:
            warm()

    def configure(self, episode: c.Episode) -> None:
        raise NotImplementedError

    def advance(self) -> None:
        raise NotImplementedError

    # ---- samples -----------------------------------------------------------------------------
    def store(self, raw: bytes, view, decode, buffer: dict, fast=None, measured: bool = False) -> int | None:
        """Decode one raw 1 kHz sample into ``buffer`` (kept in stamp order) under its stamp and
        return the stamp; a malformed sample is refused (counted, logged) and gives None.
        ``fast``: the stream's fast reader (default: FAST_READERS' for ``view`` and ``decode``, if
        any); what it does not recognise goes through ``view`` and ``decode``. ``measured``: a
        measurement, or a command computed from one, which cannot be published before its sample
        time; in real time one outside the episode in force (the driver publishes from start-up)
        is not kept."""
        try:
            if fast is None:
                fast = FAST_READERS.get((view, decode))
            got = fast.read(raw) if fast is not None else None
            if got is None:
                msg = view(raw)
                got = msg.stamp, decode(msg)
        except _MALFORMED as exc:                  # a truncated buffer, a frame_id not UTF-8...
            self.reject(exc)
            return None
        refusal = self.stamp_refusal(got[0], measured)
        if refusal:
            self.reject(ValueError(f"header.stamp: {refusal}"))
            return None
        episode = self.episode
        if measured and self.clock_mode == "real_time" and (episode is None or episode.index_of(got[0]) is None):
            return None        # the driver's stream outside the episode in force (its idle samples)
        stamp = got[0]
        out_of_order = buffer and stamp < next(reversed(buffer)) and stamp not in buffer
        buffer[stamp] = got[1]
        if out_of_order:                 # rare (a restarted writer, a reordering): keep stamp order
            ordered = sorted(buffer.items())
            buffer.clear()
            buffer.update(ordered)
        return stamp

    def stamp_refusal(self, stamp: int, measured: bool = False) -> str:
        """Why a sample stamped ``stamp`` (ns) cannot be one of the episode in force ('' if it can):
        off its 1 ms grid, or, in real time, a ``measured`` sample (a measurement, or a command
        computed from one) later than now: every node reads the same system clock, and the plant
        publishes sample k at t_k at the earliest (the plan and the estimate for an episode's start
        go out before it). Such a sample never enters a buffer, a history or the choice of the
        newest sample."""
        episode = self.episode
        if episode is not None and (stamp - episode.start_ns) % c.CONTROL_PERIOD_NS:
            return f"{stamp} ns is not on the 1 ms grid of episode {episode.index}"
        if measured and self.clock_mode == "real_time" and stamp > time.time_ns() + c.CONTROL_PERIOD_NS:
            return f"{stamp} ns is {(stamp - time.time_ns()) * 1e-9:.3f} s ahead of the system clock"
        return ""

    def on_rods(self, raw: bytes) -> None:
        stamp = self.store(raw, cdr.JointStateView, convert.rod_positions, self.rods, measured=True)
        if stamp is not None:
            rods = self.rods[stamp]
            limit = self.rod_reading_limit
            if not (-limit <= rods[0] <= limit and -limit <= rods[1] <= limit and -limit <= rods[2] <= limit):
                del self.rods[stamp]
                self.reject(ValueError(f"joint_states.position = {np.round(rods, 4).tolist()} m: no sensor "
                                       f"reads beyond |l| = {self.rod_reading_limit:g} m"))
                return
            if self.rod_history is not None:
                self.rod_history.add(stamp, rods)
            self.changed()

    def on_pressures(self, raw: bytes) -> None:
        stamp = self.store(raw, cdr.JointStateView, convert.pressures, self.pressures, measured=True)
        if stamp is not None:
            p_a, p_b, p_s = self.pressures[stamp]
            if not (0.0 <= min(min(p_a), min(p_b), p_s) and max(max(p_a), max(p_b), p_s) <= self.pressure_full_scale):
                values = np.concatenate([p_a, p_b, [p_s]])
                del self.pressures[stamp]
                self.reject(ValueError(f"pressures.effort = {np.round(values / 1e5, 3).tolist()} bar: beyond "
                                       f"the sensors' 0-{self.pressure_full_scale / 1e5:g} bar"))
                return
            self.changed()

    def lockstep_resume(self, episode: c.Episode) -> None:
        """Lockstep, (re)started mid-episode: the transient-local history holds only the writer's
        last samples (contract.LOCKSTEP depth), so sample 0 may be gone for good and waiting for it
        would stall the loop. The oldest sample delivered is where this node starts (``first``:
        it re-initialises there), as a real-time node starts at the newest. A node up from the
        start always has sample 0 first: the plant publishes nothing else before its command."""
        if not self.first or self.k != 0 or episode.stamp_ns(0) in self.rods:
            return
        ks = [k for k in (episode.index_of(s) for s in self.rods) if k is not None]
        if ks:
            self.k = min(ks)

    def newest_sample(self, episode: c.Episode):
        """Real time: (k, stamp) of the newest complete measurement in this episode, or None (a late
        sample is not waited for)."""
        newest = max((s for s in self.rods if s in self.pressures), default=None)
        if newest is None or episode.index_of(newest) is None:
            return None
        return episode.index_of(newest), newest

    def measurement(self, stamp: int, k: int):
        """measurement(k) once both halves arrived (None before), consumed from the buffers."""
        if stamp not in self.rods or stamp not in self.pressures:
            return None
        rods = self.rods.pop(stamp)
        p_a, p_b, p_s = self.pressures.pop(stamp)
        return measurement_at(k, self.dt, rods, p_a, p_b, p_s)

    def reject(self, exc: Exception) -> None:
        self.rejected += 1
        self.log_throttled("warning", f"message refused: {exc}", 1.0)

    @staticmethod
    def prune(buffer: dict, below: int) -> None:
        """Drop entries stamped before ``below`` (replays, or samples skipped in real time). The
        buffers are in stamp order (``store``), so this pops from the front: the controller's
        desired buffer holds hundreds of samples published ahead, and scanning them all every
        step cost it 10-20 % of its callbacks."""
        while buffer:
            first = next(iter(buffer))
            if first >= below:
                return
            del buffer[first]
