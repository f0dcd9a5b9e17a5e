"""Inputs of the motion cueing (issue 16): telemetry samples, the guard that makes bad input hold and
decay instead of jump, and three sources: a CSV file, sensor_msgs/Imu in an MCAP bag, UDP packets.

A :class:`VehicleSample` is the occupant's motion in the vehicle body frame (ISO 8855: x forward,
y left, z up): specific force f (m/s^2, what an accelerometer at the head reads: [0, 0, +g] at
rest), angular rate w (rad/s) and attitude [roll, pitch, yaw] (rad, informative only).

:class:`InputGuard` takes samples as they arrive and gives the cueing one input per control
period (:meth:`InputGuard.effective`):

* refused, counted by reason (``non_finite``, ``out_of_range``, ``duplicate``, ``out_of_order``,
  ``time_not_increasing``, ``time_jump``: its time ran ahead of its arrival by more than
  hold + decay): the sample is dropped, the last good one stays in force; a stream whose clock or
  sequence really changed is taken again once it has been refused for hold + decay (a loss);
* ``lost``: sequence numbers skipped; ``superseded``: accepted samples never used because a newer
  one came within the same period (a burst);
* no accepted sample for ``input.hold_time``: the last one is held; then over ``input.decay_time``
  it fades (C1 smoothstep) to the neutral input (at rest, level: f = [0, 0, g], w = 0), which the
  washout brings back to neutral (``losses`` counts these);
* the first sample after a loss (any valid sample, sequence restarted or not: ``restarts`` when
  the sequence went back) blends from the faded input onto live data over ``input.resume_time``.

Nothing here jumps the platform: the cueing after the guard is continuous in its input and C3 in
its output whatever the input does (rps3.cueing).

UDP packet (:func:`encode_packet`, :func:`decode_packet`), 96 bytes, little-endian::

    offset size  type      field
     0      4    char[4]   magic b"RPS3"
     4      2    uint16    version = 1
     6      2    uint16    flags (bit 0: attitude valid)
     8      4    uint32    sequence number (+1 per packet; a sender restart may start again at 0)
    12      8    float64   time, s (the sender's clock; must increase)
    20     24    float64x3 specific force x, y, z, m/s^2 (body frame, +g on z at rest)
    44     24    float64x3 angular rate x, y, z, rad/s (body frame)
    68     24    float64x3 attitude roll, pitch, yaw, rad
    92      4    uint32    CRC-32 (zlib.crc32) of bytes 0..91

CSV telemetry (:func:`read_csv`): a header line, then one row per sample; columns by name, any
order, extra columns ignored:

    time                      s, increasing
    ax, ay, az                m/s^2, the vehicle's kinematic acceleration in its body frame
                              (gravity excluded); or fx, fy, fz: the specific force directly
    wx, wy, wz                rad/s, body angular rate
    roll, pitch, yaw          rad, attitude (optional, default 0); with ax..az the specific force
                              is a + R(roll, pitch)^T [0, 0, g] (gravity through the attitude)

A row that does not parse is counted (``malformed``) and skipped; NaN values pass to the guard,
which refuses them by name.
"""
from __future__ import annotations

import csv
import math
import socket
import struct
import time as _time
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config.cueing import CueingConfig, InputConfig, check_against_platform, load_cueing_config


class TelemetryError(ValueError):
    """A telemetry source that cannot be read at all (names the file and the cause)."""


@dataclass(frozen=True)
class VehicleSample:
    time: float
    specific_force: tuple
    angular_rate: tuple
    attitude: tuple = (0.0, 0.0, 0.0)
    sequence: int | None = None


def specific_force_of(acceleration, attitude, gravity: float) -> np.ndarray:
    """f = a - g_vec in the body frame: a + R^T [0, 0, g] with R = Rz(yaw) Ry(pitch) Rx(roll)
    (yaw does not change the vertical): [a_x - g sin(pitch), a_y + g sin(roll) cos(pitch),
    a_z + g cos(roll) cos(pitch)]."""
    roll, pitch = attitude[0], attitude[1]
    a = np.asarray(acceleration, float)
    return a + gravity * np.array([-math.sin(pitch), math.sin(roll) * math.cos(pitch),
                                   math.cos(roll) * math.cos(pitch)])


def smoothstep(x: float) -> float:
    """3x^2 - 2x^3 on [0, 1] (C1 at both ends), 0 below, 1 above."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


# ---- the guard ------------------------------------------------------------------------------------
class InputGuard:
    """Bad telemetry -> hold, then smooth decay; counters of what was refused and why (module doc)."""

    REASONS = ("non_finite", "out_of_range", "duplicate", "out_of_order", "time_not_increasing",
               "time_jump")

    def __init__(self, cfg: InputConfig, gravity: float):
        self.cfg, self.gravity = cfg, gravity
        self.neutral = np.array([0.0, 0.0, gravity, 0.0, 0.0, 0.0])
        self.counts: Counter = Counter({k: 0 for k in self.REASONS + (
            "accepted", "lost", "superseded", "losses", "restarts")})
        self.live: np.ndarray | None = None     # newest accepted [f, w]
        self.live_used = True
        self.last_time: float | None = None
        self.last_sequence: int | None = None
        self.last_arrival: float | None = None
        self.blend_from = self.neutral.copy()   # a stream (re)starts from the neutral input
        self.blend_start: float | None = None
        self.output = self.neutral.copy()
        self.in_loss = True                     # no stream yet

    def offer(self, sample: VehicleSample, arrival: float) -> str | None:
        """Take a sample arrived at ``arrival`` (the guard's clock, s); returns the refusal reason
        or None if accepted."""
        reason = self._refusal(sample, arrival)
        if reason is not None:
            self.counts[reason] += 1
            return reason
        if self.live is not None and not self.live_used:
            self.counts["superseded"] += 1
        if sample.sequence is not None and self.last_sequence is not None and not self.stale(arrival):
            self.counts["lost"] += max(0, sample.sequence - self.last_sequence - 1)
        if self.in_loss or self.stale(arrival):
            self.blend_from = self.output.copy()        # the input the cueing last had
            self.blend_start = arrival
            self.in_loss = False
        self.live = np.concatenate([np.asarray(sample.specific_force, float),
                                    np.asarray(sample.angular_rate, float)])
        self.live_used = False
        self.last_time, self.last_sequence, self.last_arrival = sample.time, sample.sequence, arrival
        self.counts["accepted"] += 1
        return None

    def stale(self, now: float) -> bool:
        """No accepted sample for longer than hold_time."""
        return self.last_arrival is None or now - self.last_arrival > self.cfg.hold_time

    def _refusal(self, s: VehicleSample, arrival: float) -> str | None:
        values = (s.time, *s.specific_force, *s.angular_rate, *s.attitude)
        if len(s.specific_force) != 3 or len(s.angular_rate) != 3 or not all(map(math.isfinite, values)):
            return "non_finite"
        if (max(abs(v) for v in s.specific_force) > self.cfg.max_specific_force
                or max(abs(v) for v in s.angular_rate) > self.cfg.max_angular_rate):
            return "out_of_range"
        lost = self.stale(arrival) and self.last_arrival is not None and \
            arrival - self.last_arrival > self.cfg.hold_time + self.cfg.decay_time
        if s.sequence is not None and self.last_sequence is not None:
            if s.sequence == self.last_sequence:
                return "duplicate"
            if s.sequence < self.last_sequence:
                if not lost:
                    return "out_of_order"
                self.counts["restarts"] += 1      # the sender started again after a loss
                return None
        if self.last_time is not None and s.time <= self.last_time and not lost:
            return "time_not_increasing" if s.sequence is not None else "out_of_order"
        if (self.last_time is not None and not lost and s.time - self.last_time
                > arrival - self.last_arrival + self.cfg.hold_time + self.cfg.decay_time):
            return "time_jump"      # a lone stamp far ahead would lock out the good ones after it
        return None

    def effective(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """The cueing's input at ``now``: (specific force (3,), angular rate (3,))."""
        if self.live is None:
            value = self.neutral.copy()
        else:
            self.live_used = True
            live = self.live
            if self.blend_start is not None:
                s = smoothstep((now - self.blend_start) / self.cfg.resume_time) \
                    if self.cfg.resume_time > 0.0 else 1.0
                live = self.blend_from + s * (self.live - self.blend_from)
                if s >= 1.0:
                    self.blend_start = None
            age = now - self.last_arrival
            if age <= self.cfg.hold_time:
                value = live
            else:
                if not self.in_loss:
                    self.counts["losses"] += 1
                    self.in_loss = True
                w = 1.0 - smoothstep((age - self.cfg.hold_time) / self.cfg.decay_time)
                value = self.neutral + w * (live - self.neutral)
        self.output = value
        return value[:3], value[3:]

    def restart(self, now: float) -> None:
        """A new episode: the input blends in again from the neutral input (counters kept)."""
        self.blend_from = self.neutral.copy()
        self.blend_start = now
        self.output = self.neutral.copy()

    @property
    def refused(self) -> int:
        return sum(self.counts[k] for k in self.REASONS)

    def diagnostics(self) -> dict:
        return {f"input.{k}": v for k, v in sorted(self.counts.items())}


# ---- guard + cueing on the control clock ----------------------------------------------------------
class CueingRunner:
    """:class:`InputGuard` in front of :class:`rps3.cueing.MotionCueing`: samples are offered as
    they arrive, :meth:`tick` gives one output per control period (its clock is the caller's)."""

    def __init__(self, cfg: CueingConfig, dt: float):
        from .cueing import MotionCueing
        self.cfg, self.dt = cfg, dt
        self.guard = InputGuard(cfg.input, cfg.gravity)
        self.cueing = MotionCueing(cfg, dt)

    def offer(self, sample: VehicleSample, arrival: float) -> str | None:
        return self.guard.offer(sample, arrival)

    def tick(self, now: float):
        f, w = self.guard.effective(now)
        return self.cueing.step(f, w)


@dataclass
class TelemetryRun:
    """:func:`run_telemetry`'s result: the cueing series, the input the cueing had, the counters."""
    series: object                  # rps3.cueing.CueingSeries
    specific_force: np.ndarray      # (N, 3): the guard's output per tick
    angular_rate: np.ndarray
    counts: dict


def run_telemetry(samples, cfg: CueingConfig, dt: float, duration: float | None = None,
                  arrivals=None) -> TelemetryRun:
    """Replay ``samples`` (in file order) through guard and cueing at ``dt``: a sample arrives at
    its own time relative to the first one (or at ``arrivals[i]``, s), ticks run from 0 to
    ``duration`` (default: the last arrival + hold + decay, so a lost end decays to neutral)."""
    from .cueing import CueingSeries
    samples = list(samples)
    if arrivals is None:
        t0 = next((s.time for s in samples if math.isfinite(s.time)), 0.0)
        arrivals = [s.time - t0 if math.isfinite(s.time) else -1.0 for s in samples]
    arrivals = np.asarray(arrivals, float)
    if duration is None:
        finite = arrivals[np.isfinite(arrivals)]
        duration = (float(finite.max()) if finite.size else 0.0) + cfg.input.hold_time + cfg.input.decay_time
    n = int(round(duration / dt)) + 1
    runner = CueingRunner(cfg, dt)
    names = ("posture", "posture_dot", "posture_ddot", "posture_dddot", "demand")
    out = {k: np.empty((n, 3)) for k in names}
    tilt, tilt_rate = np.empty((n, 2)), np.empty((n, 2))
    f_in, w_in = np.empty((n, 3)), np.empty((n, 3))
    j = 0
    for k in range(n):
        now = k * dt
        while j < len(samples) and not arrivals[j] > now + 1e-12:
            runner.offer(samples[j], now if arrivals[j] < 0 else float(arrivals[j]))
            j += 1
        s = runner.tick(now)
        f_in[k], w_in[k] = runner.guard.output[:3], runner.guard.output[3:]
        out["posture"][k], out["posture_dot"][k] = s.posture, s.posture_dot
        out["posture_ddot"][k], out["posture_dddot"][k] = s.posture_ddot, s.posture_dddot
        out["demand"][k], tilt[k], tilt_rate[k] = s.demand, s.tilt, s.tilt_rate
    series = CueingSeries(time=np.arange(n) * dt, tilt=tilt, tilt_rate=tilt_rate, **out)
    return TelemetryRun(series, f_in, w_in, dict(runner.guard.counts))


# ---- CSV --------------------------------------------------------------------------------------------
@dataclass
class CsvTelemetry:
    samples: list
    malformed: int = 0
    malformed_lines: list = field(default_factory=list)     # the first few, 1-based line numbers


def read_csv(path, gravity: float = 9.80665) -> CsvTelemetry:
    """Read a telemetry CSV (columns in the module doc); refuses a file without the required columns
    (:class:`TelemetryError` naming the column); counts and skips rows that do not parse."""
    path = Path(path)
    try:
        handle = open(path, newline="")
    except OSError as exc:
        raise TelemetryError(f"{path}: cannot read telemetry ({exc.strerror})") from None
    with handle:
        reader = csv.reader(handle)
        try:
            header = [h.strip().lower() for h in next(reader)]
        except StopIteration:
            raise TelemetryError(f"{path}: empty file (a header line is required)") from None
        col = {name: i for i, name in enumerate(header)}
        force = ("fx", "fy", "fz") if all(c in col for c in ("fx", "fy", "fz")) else ("ax", "ay", "az")
        for name in ("time", *force, "wx", "wy", "wz"):
            if name not in col:
                raise TelemetryError(f"{path}: column {name!r} is missing (header: {', '.join(header)}; "
                                     f"required: time, ax, ay, az (or fx, fy, fz), wx, wy, wz)")
        attitude = [col.get(n) for n in ("roll", "pitch", "yaw")]
        out = CsvTelemetry([])
        for line, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                get = lambda name: float(row[col[name]])
                t = get("time")
                vec = [get(n) for n in force]
                rate = (get("wx"), get("wy"), get("wz"))
                att = tuple(float(row[i]) if i is not None and row[i].strip() else 0.0 for i in attitude)
            except (ValueError, IndexError):
                out.malformed += 1
                if len(out.malformed_lines) < 10:
                    out.malformed_lines.append(line)
                continue
            f = tuple(vec) if force[0] == "fx" else tuple(specific_force_of(vec, att, gravity))
            out.samples.append(VehicleSample(t, f, rate, att, sequence=len(out.samples)))
    return out


def write_csv(path, time, acceleration, angular_rate, attitude) -> Path:
    """Write a telemetry CSV with the ax..az columns (the format :func:`read_csv` reads)."""
    path = Path(path)
    with open(path, "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["time", "ax", "ay", "az", "wx", "wy", "wz", "roll", "pitch", "yaw"])
        for row in zip(time, acceleration, angular_rate, attitude):
            w.writerow([f"{row[0]:.6f}", *(f"{v:.6g}" for v in (*row[1], *row[2], *row[3]))])
    return path


# ---- sensor_msgs/Imu from a bag -------------------------------------------------------------------
def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of roll, pitch, yaw (ZYX): :func:`quaternion_to_euler`'s
    inverse."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quaternion_to_euler(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX) of a unit quaternion."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def read_imu_bag(path, topic: str | None = None) -> list:
    """Samples from the sensor_msgs/Imu messages of a rosbag2 MCAP bag (rps3.bag.read_messages:
    rosbags, no rclpy), in log order: time = header stamp, specific force = linear_acceleration,
    rate = angular_velocity, attitude from orientation (zeros when orientation_covariance[0] = -1,
    the message's "no orientation"). ``topic`` None: every topic whose type is sensor_msgs/Imu.
    The IMU's frame is taken as the body frame of REP 103 (x forward, y left, z up), which is the
    cueing's (ISO 8855)."""
    from .bag import BagError, read_metadata, read_messages
    try:
        info = read_metadata(Path(path))
    except BagError as exc:
        raise TelemetryError(str(exc)) from None
    topics = [t["topic_metadata"]["name"] for t in info.get("topics_with_message_count", [])
              if t["topic_metadata"]["type"] == "sensor_msgs/msg/Imu"]
    if topic is not None:
        if topic not in topics:
            raise TelemetryError(f"bag {path}: no sensor_msgs/msg/Imu topic {topic!r} (Imu topics: "
                                 f"{', '.join(topics) or 'none'})")
        topics = [topic]
    if not topics:
        raise TelemetryError(f"bag {path}: no sensor_msgs/msg/Imu topic")
    samples = []
    for _, _, msg in read_messages(Path(path), topics):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        q = msg.orientation
        att = ((0.0, 0.0, 0.0) if msg.orientation_covariance[0] == -1.0
               else quaternion_to_euler(q.x, q.y, q.z, q.w))
        a, w = msg.linear_acceleration, msg.angular_velocity
        samples.append(VehicleSample(stamp, (a.x, a.y, a.z), (w.x, w.y, w.z), att,
                                     sequence=len(samples)))
    return samples


# ---- UDP --------------------------------------------------------------------------------------------
PACKET = struct.Struct("<4sHHId3d3d3d")
PACKET_SIZE = PACKET.size + 4
MAGIC, VERSION = b"RPS3", 1
ATTITUDE_VALID = 1


class PacketError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is the counter it goes to."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def encode_packet(sequence: int, time: float, specific_force, angular_rate, attitude=None) -> bytes:
    """One packet of the documented format (module doc)."""
    flags = 0 if attitude is None else ATTITUDE_VALID
    body = PACKET.pack(MAGIC, VERSION, flags, sequence & 0xFFFFFFFF, time, *specific_force,
                       *angular_rate, *(attitude if attitude is not None else (0.0, 0.0, 0.0)))
    return body + struct.pack("<I", zlib.crc32(body))


def decode_packet(data: bytes) -> VehicleSample:
    """A packet -> a sample; :class:`PacketError` (reason ``size``, ``magic``, ``version``,
    ``checksum``) otherwise. Values are not judged here (the guard does)."""
    if len(data) != PACKET_SIZE:
        raise PacketError("size", f"packet of {len(data)} bytes: expected {PACKET_SIZE}")
    body = data[:-4]
    if struct.unpack("<I", data[-4:])[0] != zlib.crc32(body):
        raise PacketError("checksum", "packet CRC-32 does not match")
    magic, version, flags, seq, t, *values = PACKET.unpack(body)
    if magic != MAGIC:
        raise PacketError("magic", f"packet magic {magic!r}: expected {MAGIC!r}")
    if version != VERSION:
        raise PacketError("version", f"packet version {version}: expected {VERSION}")
    att = tuple(values[6:9]) if flags & ATTITUDE_VALID else (0.0, 0.0, 0.0)
    return VehicleSample(t, tuple(values[0:3]), tuple(values[3:6]), att, sequence=seq)


def send_telemetry(samples, host: str, port: int, speed: float = 1.0, sleep=_time.sleep) -> int:
    """Play samples as UDP packets at their own pace (``speed`` x real time), as a sim-rig tool
    would send them; returns the packets sent. Sequence numbers count from 0."""
    if not speed > 0.0:
        raise ValueError(f"speed = {speed}: must be > 0")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start, t0, sent = _time.monotonic(), None, 0
    try:
        for k, s in enumerate(samples):
            if t0 is None and math.isfinite(s.time):
                t0 = s.time
            if t0 is not None and math.isfinite(s.time):
                wait = start + (s.time - t0) / speed - _time.monotonic()
                if wait > 0.0:
                    sleep(wait)
            sock.sendto(encode_packet(k, s.time, s.specific_force, s.angular_rate, s.attitude), (host, port))
            sent += 1
    finally:
        sock.close()
    return sent


SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)      # Linux's value; Python does not name it
_TIMESTAMP_SPACE = socket.CMSG_SPACE(16)                    # struct timespec: two 64-bit fields


def _timespec_ns(payload: bytes) -> int:
    seconds, nanoseconds = struct.unpack("qq", payload[:16])
    return seconds * 1_000_000_000 + nanoseconds


def play_telemetry(samples, host: str, port: int, stop):
    """Play ``samples`` as UDP packets (:func:`send_telemetry`), pass after pass, until the
    threading.Event ``stop`` is set: a sim-rig tool feeding a run. Returns the sender's thread,
    started (a daemon)."""
    import threading

    def paced(wait: float) -> None:
        if stop.wait(wait):
            raise InterruptedError

    def sender() -> None:
        try:
            while not stop.is_set():
                send_telemetry(samples, host, port, sleep=paced)
        except InterruptedError:
            pass

    thread = threading.Thread(target=sender, daemon=True)
    thread.start()
    return thread


class UdpReceiver:
    """Non-blocking UDP socket; :meth:`poll` returns the packets waiting, decoded, with their arrival
    time on time.monotonic()'s clock; malformed datagrams are counted in ``counts`` by reason.

    The arrival time is the kernel's receive timestamp of the datagram (SO_TIMESTAMPNS, Linux),
    not the time the loop polled it: a packet that waited in the socket for the next control step
    has waited, and the latency figures count it. Where the kernel gives none, the poll time.

    A backlog (a burst, or a sender faster than the loop) is drained at once and only its newest
    ``keep`` datagrams are decoded: the older ones would only be superseded, and decoding them all
    would make the loop late (``backlog_skipped`` counts them; the guard then sees their sequence
    numbers as lost)."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.kernel_stamps = True
        except OSError:
            self.kernel_stamps = False
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.counts: Counter = Counter({"received": 0, "size": 0, "checksum": 0, "magic": 0, "version": 0,
                                        "backlog_skipped": 0})

    def poll(self, limit: int = 1000, keep: int = 20) -> list:
        raw = []
        monotonic_minus_system = _time.monotonic_ns() - _time.time_ns()
        for _ in range(limit):
            try:
                data, ancillary, _, _ = self.sock.recvmsg(2048, _TIMESTAMP_SPACE)
            except (BlockingIOError, InterruptedError):
                break
            arrival_ns = next((_timespec_ns(payload) for level, kind, payload in ancillary
                               if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS), None)
            raw.append((data, _time.monotonic() if arrival_ns is None
                        else (arrival_ns + monotonic_minus_system) * 1e-9))
        self.counts["received"] += len(raw)
        if len(raw) > keep:
            self.counts["backlog_skipped"] += len(raw) - keep
            raw = raw[-keep:]
        out = []
        for data, arrival in raw:
            try:
                out.append((decode_packet(data), arrival))
            except PacketError as exc:
                self.counts[exc.reason] += 1
        return out

    def close(self) -> None:
        self.sock.close()

    def diagnostics(self) -> dict:
        return {f"udp.{k}": v for k, v in sorted(self.counts.items())}


# ---- what the cueing node runs (kept here: the node only moves messages) -------------------------
def parse_source(source: str) -> tuple[str, object]:
    """``udp:PORT`` (or ``udp:HOST:PORT``) -> ("udp", (host, port)); a ``.csv`` file -> ("csv", path);
    a bag directory (metadata.yaml inside) -> ("bag", path). TelemetryError otherwise."""
    if source.startswith("udp:"):
        parts = source[4:].split(":")
        host, port = ("127.0.0.1", parts[0]) if len(parts) == 1 else (parts[0], parts[1])
        try:
            number = int(port)
        except ValueError:
            number = -1
        if not 0 <= number <= 65535:
            raise TelemetryError(f"source {source!r}: udp:PORT expects a port 0..65535")
        return "udp", (host, number)
    path = Path(source)
    if path.is_dir():
        return "bag", path
    if path.suffix.lower() == ".csv":
        if not path.is_file():
            raise TelemetryError(f"source {source!r}: no such file")
        return "csv", path
    raise TelemetryError(f"source {source!r}: expected a .csv file, a bag directory or udp:PORT")


def load_telemetry(source: str, gravity: float) -> tuple[list, dict]:
    """The samples of a file source and the reader's own counts (malformed rows)."""
    kind, where = parse_source(source)
    if kind == "csv":
        data = read_csv(where, gravity)
        return data.samples, {"malformed": data.malformed}
    if kind == "bag":
        return read_imu_bag(where), {"malformed": 0}
    raise TelemetryError(f"source {source!r}: a live source has no file to load")


def telemetry_duration(source: str, cfg: CueingConfig | None = None) -> float:
    """Seconds a file source's cueing runs (s): its samples' span, then the input guard's hold and
    decay back to neutral (as :func:`run_telemetry` runs it by default)."""
    cfg = cfg or load_cueing_config()
    times = [s.time for s in load_telemetry(source, cfg.gravity)[0] if math.isfinite(s.time)]
    if len(times) < 2:
        raise TelemetryError(f"source {source!r}: fewer than two timed samples")
    return max(times) - min(times) + cfg.input.hold_time + cfg.input.decay_time


_CUED: dict = {}


def cued_trajectory(source: str, settings, samples: int):
    """The joint trajectory a tracking episode of ``samples`` follows when it is cued from the
    telemetry file ``source`` with the packaged cueing.yaml: what every node of a graph computes
    alike, as it computes a scenario's trajectory (cached per process, by file and length)."""
    from .kinematics import PlatformGeometry
    path = Path(source).resolve()
    key = (str(path), path.stat().st_mtime_ns if path.exists() else 0, samples)
    if key not in _CUED:
        cfg = load_cueing_config()
        platform = settings.platform
        geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
        check_against_platform(cfg, geom)
        telemetry, counts = load_telemetry(source, cfg.gravity)
        _CUED.clear()
        _CUED[key] = CueingPlan(telemetry, cfg, geom, platform.simulation.control_period, samples,
                                counts).trajectory
    return _CUED[key]


class CueingPlan:
    """A file's telemetry cued for an episode of ``samples`` at ``dt`` (computed once, causally,
    as the live path would); :meth:`reference` gives sample k for the controllers."""

    def __init__(self, samples: list, cfg: CueingConfig, geom, dt: float, n_samples: int,
                 reader_counts: dict | None = None):
        from .cueing import joint_trajectory_of
        self.geom, self.dt = geom, dt
        self.run = run_telemetry(samples, cfg, dt, duration=(n_samples - 1) * dt)
        self.counts = {**self.run.counts, **(reader_counts or {})}
        self.trajectory = joint_trajectory_of(geom, self.run.series, dt, cfg.limits.max_condition)
        self.refused = sum(self.counts.get(k, 0) for k in InputGuard.REASONS + ("malformed",))

    def __len__(self) -> int:
        return len(self.trajectory)

    def reference(self, k: int):
        """Sample k as a rps3.trajectory.JointReference (rods and posture with three derivatives)."""
        return self.trajectory.reference(k)

    def health(self) -> dict:
        s = self.run.series
        return {"min_stroke_clearance_mm": f"{self.trajectory.min_stroke_clearance * 1e3:.2f}",
                "max_condition": f"{self.trajectory.max_condition:.2f}",
                "max_tilt_rate_deg_s": f"{np.degrees(np.max(np.abs(s.tilt_rate))):.2f}"}


class LiveCueing:
    """UDP packets -> guard -> cueing, one reference per :meth:`step` on the caller's 1 kHz clock
    (time.monotonic(), the receiver's arrival clock).

    Latency, over the last ``LATENCY_WINDOW`` packets the cueing used (the newest the guard accepted
    before each step; ``latency.*`` in :meth:`diagnostics`), from the packet's arrival at the socket
    (the kernel's timestamp):

    * ``latency.reference_*``: to the reference computed from it (the node publishes it at once);
    * ``latency.end_to_end_*``: to the arrival of the valve command that carried it
      (:meth:`command_arrived`, fed by the node's own reader of the valve commands, beside the
      plant's): the first command stamped at or after the reference it shaped whose sample time
      came at least ``TRANSPORT_MARGIN`` after that reference was ready. The controller takes the
      references waiting when it acts on a measurement, which the plant publishes at its sample
      time or later, so that command had the reference (or a newer one): the figure is an upper
      bound by at most the margin, never an undercount when a reference reaches the controller
      after its own sample (it then answers on the newest one it holds).

    The filters' own phase lag is not latency and is not in it (rps3.cueing: about 80 ms at low
    frequency with the packaged config)."""

    LATENCY_WINDOW = 10000
    TRANSPORT_MARGIN = 1e-3        # s, publish to a reader's history on this host: 0.1-0.3 ms measured
    PENDING_LIMIT = 2000           # references awaiting their command (2 s at 1 kHz), oldest dropped

    def __init__(self, cfg: CueingConfig, geom, dt: float, host: str, port: int):
        from collections import deque
        self.geom = geom
        self.receiver = UdpReceiver(port, host)
        self.runner = CueingRunner(cfg, dt)
        self.samples = 0
        self.latency = deque(maxlen=self.LATENCY_WINDOW)
        self.end_to_end = deque(maxlen=self.LATENCY_WINDOW)
        # reference stamp (ns) -> (arrival of the packet it carries, when the reference was ready)
        self.pending: dict[int, tuple[float, float]] = {}
        self.counted_from = -math.inf
        self.taken: VehicleSample | None = None     # the sample the last step took, if any
        self.without_command = 0
        self.newest_stamp = -1

    def step(self, now: float | None = None, stamp_ns: int | None = None, poll: bool = True):
        """The reference for the next sample (stamped ``stamp_ns``, if given, for the end-to-end
        latency) from the packets waiting; ``poll`` False: on the input the cueing already has (a
        sample the caller woke too late for, stepped so that the filters keep the sample clock)."""
        from .cueing import reference_of
        now = _time.monotonic() if now is None else now
        newest = None                  # the packet the tick uses (older ones in the poll: superseded)
        self.taken = None
        for sample, arrival in self.receiver.poll() if poll else ():
            if self.runner.offer(sample, arrival) is None:
                newest, self.taken = arrival, sample
        self.samples += 1
        ref = reference_of(self.geom, now, self.runner.tick(now))
        if stamp_ns is not None:
            self.newest_stamp = max(self.newest_stamp, stamp_ns)
        if newest is None or newest < self.counted_from:
            return ref
        ready = _time.monotonic()
        self.latency.append(ready - newest)
        if stamp_ns is not None:
            self.pending[stamp_ns] = (newest, ready)
            if len(self.pending) > self.PENDING_LIMIT:
                del self.pending[min(self.pending)]
                self.without_command += 1
        return ref

    def command_arrived(self, stamp_ns: int, sample_time: float, arrival: float) -> None:
        """A valve command stamped ``stamp_ns`` (its sample time ``sample_time`` and its arrival,
        both on time.monotonic()'s clock) arrived: the packets of the references it carried
        reached the valves. A command stamped after the newest reference answers nothing this
        cueing sent (forged, or of another run)."""
        if stamp_ns > self.newest_stamp:
            return
        carried = [s for s, (_, ready) in self.pending.items()
                   if s <= stamp_ns and ready + self.TRANSPORT_MARGIN <= sample_time]
        for stamp in carried:
            self.end_to_end.append(arrival - self.pending.pop(stamp)[0])

    def reset(self, now: float | None = None, start: float | None = None) -> None:
        """A new episode starts from rest at the neutral posture (the plant's initial state): the
        cueing's filters from rest, the input blended in again from neutral. Packets that arrived
        before ``start`` (the episode's first sample, time.monotonic()) waited for the platform,
        not in the loop: their latency is not counted."""
        self.runner.cueing.reset()
        self.runner.guard.restart(_time.monotonic() if now is None else now)
        self.counted_from = -math.inf if start is None else start
        self.pending.clear()
        self.newest_stamp = -1

    def latency_figures(self) -> dict:
        out = {"latency.without_command": self.without_command}
        for name, window in (("reference", self.latency), ("end_to_end", self.end_to_end)):
            out[f"latency.{name}_samples"] = len(window)
            if window:
                ms = np.asarray(window) * 1e3
                out.update({f"latency.{name}_p50_ms": f"{np.percentile(ms, 50):.3f}",
                            f"latency.{name}_p99_ms": f"{np.percentile(ms, 99):.3f}",
                            f"latency.{name}_max_ms": f"{ms.max():.3f}"})
        return out

    @property
    def refused(self) -> int:
        """Packets refused: malformed datagrams and samples the guard refused."""
        c = self.receiver.counts
        return self.runner.guard.refused + sum(c[k] for k in ("size", "checksum", "magic", "version"))

    def diagnostics(self) -> dict:
        return {**self.runner.guard.diagnostics(), **self.receiver.diagnostics(), **self.latency_figures()}

    def close(self) -> None:
        self.receiver.close()
