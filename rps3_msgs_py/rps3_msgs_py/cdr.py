"""Direct NumPy reads and writes of the contract's CDR payloads (raw subscriptions and
publications, bag analysis).

On this class of machine rclpy spends about 50 us per message turning CDR into Python message
objects, on top of about 40 us of dispatch; at 1 kHz with several streams per node that is the
graph's largest cost. The 1 kHz subscribers therefore take the raw CDR bytes (``raw=True``) and
read the few fields the contract defines straight from the buffer. Only the layouts below are
read (sensor_msgs/JointState, trajectory_msgs/JointTrajectory with one point); the test suite
checks every reader against rclpy's own deserialisation.

The 1 kHz publishers go the other way: an encoder holds the fixed part of its message (joint
names) already in CDR and writes the stamp and the arrays around it; ``publisher.publish(bytes)``
hands the payload to the middleware as it is. Measured here: a JointState publish costs about
25 us less as bytes than as a message object (no Python-to-C conversion, no serialisation). The
test suite checks that rclpy deserialises every encoder's bytes to exactly the message the
``ros.fill_*`` writers build (not byte for byte: rclpy leaves its padding bytes uninitialised).

XCDR1 (what rmw_fastrtps writes): 4-byte encapsulation header (``00 01`` = little endian), then
fields with natural alignment counted from the end of that header.
"""
from __future__ import annotations

import struct

import numpy as np

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class CdrError(ValueError):
    """A payload is not the little-endian CDR of the expected type."""


class _Reader:
    __slots__ = ("buf", "pos")

    def __init__(self, raw: bytes):
        if len(raw) < 12 or raw[0] != 0 or raw[1] != 1:
            raise CdrError("not a little-endian CDR payload")
        self.buf = raw
        self.pos = 4

    def align(self, n: int) -> None:
        rem = (self.pos - 4) % n
        if rem:
            self.pos += n - rem

    def _need(self, size: int, what: str) -> None:
        if self.pos + size > len(self.buf):
            raise CdrError(f"truncated {what} at byte {self.pos} of {len(self.buf)}")

    def u32(self) -> int:
        self.align(4)
        self._need(4, "uint32")
        value = _U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return value

    def stamp(self) -> int:
        self.align(4)
        self._need(8, "stamp")
        sec, nsec = _STAMP.unpack_from(self.buf, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        self._need(n, "string")
        text = self.buf[self.pos:self.pos + n - 1]
        self.pos += n
        try:
            return text.decode()
        except UnicodeDecodeError as exc:
            raise CdrError(f"string at byte {self.pos - n} is not UTF-8 ({exc.reason})") from None

    def strings(self) -> tuple[str, ...]:
        return tuple(self.string() for _ in range(self.u32()))

    def doubles(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.empty(0)
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.buf):
            raise CdrError("truncated sequence<double>")
        values = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos).copy()
        self.pos = end
        return values


def stamp_ns(raw: bytes) -> int:
    """header.stamp of any stamped message (the header is the first field) in ns."""
    if len(raw) < 12:
        raise CdrError("payload shorter than a header")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


class JointStateView:
    """The fields of a sensor_msgs/JointState payload, duck-typed like the message for
    rps3_msgs_py.convert (``header.stamp``, ``name``, ``position``, ``velocity``, ``effort``)."""
    __slots__ = ("stamp", "frame_id", "name", "position", "velocity", "effort")

    def __init__(self, raw: bytes):
        r = _Reader(raw)
        self.stamp = r.stamp()
        self.frame_id = r.string()
        self.name = r.strings()
        self.position = r.doubles()
        self.velocity = r.doubles()
        self.effort = r.doubles()

    @property
    def header(self):
        return _Header(self.stamp)


class _Stamp:
    __slots__ = ("sec", "nanosec")

    def __init__(self, ns: int):
        self.sec, self.nanosec = divmod(ns, 1_000_000_000)


class _Header:
    __slots__ = ("stamp",)

    def __init__(self, ns: int):
        self.stamp = _Stamp(ns)


class _Point:
    __slots__ = ("positions", "velocities", "accelerations", "effort", "time_from_start")


class JointTrajectoryView:
    """A trajectory_msgs/JointTrajectory payload (``header``, ``joint_names``, ``points``)."""
    __slots__ = ("stamp", "joint_names", "points")

    def __init__(self, raw: bytes):
        r = _Reader(raw)
        self.stamp = r.stamp()
        r.string()
        self.joint_names = r.strings()
        self.points = []
        for _ in range(r.u32()):
            p = _Point()
            p.positions, p.velocities, p.accelerations, p.effort = (r.doubles(), r.doubles(),
                                                                    r.doubles(), r.doubles())
            p.time_from_start = _Stamp(r.stamp())
            self.points.append(p)

    @property
    def header(self):
        return _Header(self.stamp)


# ---- writers -------------------------------------------------------------------------------------
_ENCAPSULATION = b"\x00\x01\x00\x00"       # XCDR1, little endian, no options


def _padding(length: int, alignment: int) -> bytes:
    """Zero bytes that align the payload written so far (``length`` bytes, encapsulation
    header included) to ``alignment``, counted from the end of that header."""
    return bytes(-(length - 4) % alignment)


def _string(text: str) -> bytes:
    """A CDR string (length with its NUL, the bytes, the NUL), for a 4-aligned position."""
    data = text.encode() + b"\x00"
    return _U32.pack(len(data)) + data


def _strings(texts) -> bytes:
    """A CDR sequence<string> for a 4-aligned position (each string is padded to the next one)."""
    out = bytearray(_U32.pack(len(texts)))
    for text in texts:
        out += bytes(-len(out) % 4) + _string(text)
    return bytes(out)


_ZEROS = tuple(bytes(n) for n in range(8))


def _append_doubles(out: bytearray, values) -> None:
    out += _ZEROS[-(len(out) - 4) % 4]
    n = len(values)
    out += _U32.pack(n)
    if n:
        out += _ZEROS[-(len(out) - 4) % 8]
        out += np.ascontiguousarray(values, dtype="<f8").tobytes()


class JointStateEncoder:
    """sensor_msgs/JointState with fixed joint names, as CDR bytes (the inverse of JointStateView)."""
    __slots__ = ("names", "_names_block", "_frame")

    def __init__(self, names):
        self.names = tuple(names)
        self._names_block = _strings(self.names)
        # (frame_id, its string + the names) of the last message: frame_id changes only with the
        # controller's epoch, so one entry is enough and nothing grows over a run
        self._frame: tuple[str, bytes] | None = None

    def _after_stamp(self, frame_id: str) -> bytes:
        if self._frame is None or self._frame[0] != frame_id:
            text = _string(frame_id)
            # after the encapsulation header and the 8-byte stamp: names start 4-aligned
            self._frame = (frame_id, text + _padding(12 + len(text), 4) + self._names_block)
        return self._frame[1]

    def encode(self, stamp_ns: int, position=(), velocity=(), effort=(), frame_id: str = "") -> bytes:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        out = bytearray(_ENCAPSULATION)
        out += _STAMP.pack(sec, nsec)
        out += self._after_stamp(frame_id)
        _append_doubles(out, position)
        _append_doubles(out, velocity)
        _append_doubles(out, effort)
        return bytes(out)


class JointTrajectoryEncoder:
    """trajectory_msgs/JointTrajectory with fixed joint names and one point, as CDR bytes (the
    inverse of JointTrajectoryView)."""
    __slots__ = ("joint_names", "_prefix")

    def __init__(self, joint_names, frame_id: str = ""):
        self.joint_names = tuple(joint_names)
        text = _string(frame_id)
        prefix = text + _padding(12 + len(text), 4) + _strings(self.joint_names)
        prefix += _padding(12 + len(prefix), 4) + _U32.pack(1)       # one point
        self._prefix = prefix

    def encode(self, stamp_ns: int, positions, velocities, accelerations, effort,
               time_from_start_ns: int) -> bytes:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        out = bytearray(_ENCAPSULATION)
        out += _STAMP.pack(sec, nsec)
        out += self._prefix
        for values in (positions, velocities, accelerations, effort):
            _append_doubles(out, values)
        out += _padding(len(out), 4)
        out += _STAMP.pack(*divmod(int(time_from_start_ns), 1_000_000_000))
        return bytes(out)

    def encode_all(self, stamps_ns, positions, velocities, accelerations, effort,
                   times_from_start_ns) -> np.ndarray:
        """:meth:`encode` of N points at once: row i of the (N, message bytes) uint8 array is
        ``encode(stamps_ns[i], positions[i], ..., times_from_start_ns[i])``. The four arrays are
        (N, n) with one n: every message then has one layout, and the fields are written as
        columns (the trajectory node encodes its plan a block at a time, not a sample per
        publish)."""
        arrays = [np.ascontiguousarray(a, dtype="<f8") for a in (positions, velocities, accelerations, effort)]
        rows, n = arrays[0].shape
        if any(a.shape != (rows, n) for a in arrays):
            raise ValueError(f"encode_all: positions, velocities, accelerations and effort must share "
                             f"one shape (N, n); got {[a.shape for a in arrays]}")
        template = np.frombuffer(self.encode(0, *(a[0] if rows else np.zeros(n) for a in arrays), 0), np.uint8)
        out = np.tile(template, (rows, 1))

        def put(offset: int, values: np.ndarray) -> None:
            out[:, offset:offset + values.shape[1] * values.itemsize] = values.view(np.uint8).reshape(rows, -1)

        def stamps(offset: int, ns) -> None:
            sec, nsec = np.divmod(np.asarray(ns, dtype=np.int64), 1_000_000_000)
            put(offset, np.stack([sec.astype("<i4"), nsec.astype("<u4").view("<i4")], axis=1))
        stamps(4, stamps_ns)
        length = 12 + len(self._prefix)            # after the header, the stamp and the prefix
        for values in arrays:                       # as _append_doubles lays them out
            length += -(length - 4) % 4 + 4
            length += -(length - 4) % 8
            put(length, values)
            length += 8 * n
        length += -(length - 4) % 4
        stamps(length, times_from_start_ns)
        return out
