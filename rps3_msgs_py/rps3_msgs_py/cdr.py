"""Direct NumPy reads of the contract's CDR payloads (raw subscriptions, bag analysis).

On this class of machine rclpy spends about 50 us per message turning CDR into Python message
objects, on top of about 40 us of dispatch; at 1 kHz with several streams per node that is the
graph's largest cost. The 1 kHz subscribers therefore take the raw CDR bytes (``raw=True``) and
read the few fields the contract defines straight from the buffer. Only the layouts below are
read (sensor_msgs/JointState, trajectory_msgs/JointTrajectory with one point); the test suite
checks every reader against rclpy's own deserialisation.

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

    def u32(self) -> int:
        self.align(4)
        value = _U32.unpack_from(self.buf, self.pos)[0]
        self.pos += 4
        return value

    def stamp(self) -> int:
        self.align(4)
        sec, nsec = _STAMP.unpack_from(self.buf, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nsec

    def string(self) -> str:
        n = self.u32()
        text = self.buf[self.pos:self.pos + n - 1]
        self.pos += n
        return text.decode()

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
