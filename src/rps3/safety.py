"""Safety core (issue 5), ROS-free: input validation, watchdogs and the valve safe state.

A proportional 5/3 valve is safe at its null voltage u_m (about 5 V: spool centred, all ports
covered by the overlap), NOT at 0 V, which is full flow. Every node validates what it receives with
:func:`check_vector` / :func:`check_names` / :class:`StampGuard`, counts rejections in a
:class:`RejectionLog` (reported on /diagnostics), and never lets a rejected value reach a valve.
:class:`ValveGuard` is the plant/driver-side last line: it outputs the null voltage whenever the
command stream is stale, an e-stop is latched, or the controller has not re-initialised since.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence


class InputRejected(ValueError):
    """A received value was refused. ``field`` names it; the message gives the limit."""

    def __init__(self, field_name: str, reason: str):
        super().__init__(f"{field_name}: {reason}")
        self.field = field_name
        self.reason = reason


def check_vector(values: Sequence[float], name: str, length: int, lo: float | None = None,
                 hi: float | None = None, unit: str = "") -> list[float]:
    """Refuse a wrong length, NaN/inf, or values outside [lo, hi]; return the values as floats."""
    try:
        count = len(values)
    except TypeError:
        raise InputRejected(name, f"expected {length} values, got {type(values).__name__}") from None
    if count != length:
        raise InputRejected(name, f"expected {length} values, got {count}")
    out = []
    suffix = f" {unit}" if unit else ""
    for i, raw in enumerate(values):
        value = float(raw)
        where = f"{name}[{i}]"
        if not math.isfinite(value):
            raise InputRejected(where, f"must be finite, got {value}")
        if lo is not None and value < lo:
            raise InputRejected(where, f"{value:g}{suffix} is below the limit {lo:g}{suffix}")
        if hi is not None and value > hi:
            raise InputRejected(where, f"{value:g}{suffix} is above the limit {hi:g}{suffix}")
        out.append(value)
    return out


def check_names(names: Iterable[str], expected: Sequence[str], name: str = "name") -> None:
    """Refuse joint names that are not exactly ``expected`` (same order)."""
    got = list(names)
    if got != list(expected):
        unknown = [n for n in got if n not in expected]
        detail = f"unknown {unknown}" if unknown else f"order {got}"
        raise InputRejected(name, f"expected {list(expected)}, got {detail}")


class StampGuard:
    """Refuses a sample whose stamp goes backwards (a replayed or reordered message)."""

    def __init__(self, name: str = "header.stamp"):
        self.name = name
        self.last: float | None = None

    def check(self, stamp: float) -> None:
        if not math.isfinite(stamp):
            raise InputRejected(self.name, f"must be finite, got {stamp}")
        if self.last is not None and stamp < self.last:
            raise InputRejected(self.name, f"{stamp:.6f} s goes backwards (last {self.last:.6f} s)")
        self.last = stamp

    def reset(self) -> None:
        self.last = None


@dataclass
class RejectionLog:
    """Counts rejected messages per field and keeps the latest reason, for /diagnostics."""
    counts: dict[str, int] = field(default_factory=dict)
    last_reason: str = ""
    total: int = 0

    def record(self, error: InputRejected) -> None:
        self.counts[error.field] = self.counts.get(error.field, 0) + 1
        self.total += 1
        self.last_reason = str(error)


class Watchdog:
    """Trips when no valid input was fed for longer than ``timeout`` (same clock as ``now``)."""

    def __init__(self, timeout: float):
        if not timeout > 0:
            raise ValueError(f"watchdog timeout = {timeout}: must be > 0 s")
        self.timeout = timeout
        self.last_feed: float | None = None
        self.trips = 0
        self._tripped = False

    def feed(self, now: float) -> None:
        self.last_feed = now

    def expired(self, now: float) -> bool:
        """True when starved; counts each transition to starved as one trip."""
        starved = self.last_feed is None or now - self.last_feed > self.timeout
        if starved and not self._tripped:
            self.trips += 1
        self._tripped = starved
        return starved

    def age(self, now: float) -> float:
        return math.inf if self.last_feed is None else now - self.last_feed


class ValveGuard:
    """The plant/driver side's safe state (issue 5, "Safe state and watchdogs").

    ``output(now, command)`` returns what may reach the valves: the command when everything is
    healthy, the null voltages otherwise. After a trip it resumes only when commands flow again AND
    the controller announces a fresh initialisation (``controller_epoch`` differs from the one at the
    trip: a restarted process may count from anywhere), so a controller that kept integrating
    during the outage cannot make the platform jump.
    An e-stop latches until :meth:`reset_estop`.
    """

    def __init__(self, null_voltage: Sequence[float], timeout: float):
        self.null_voltage = [float(v) for v in null_voltage]
        self.watchdog = Watchdog(timeout)
        self.estop = False
        self.estop_reason = ""
        self.safe = True              # start safe until the first valid command arrives
        self.reason = "waiting for the first command"
        self.epoch_at_trip: int | None = None
        self.epoch: int | None = None
        self.safe_since: float | None = 0.0

    def accept(self, now: float, controller_epoch: int) -> None:
        """A valid command arrived at ``now`` from a controller in initialisation ``controller_epoch``."""
        self.watchdog.feed(now)
        self.epoch = controller_epoch

    def trigger_estop(self, reason: str) -> None:
        self.estop = True
        self.estop_reason = reason or "e-stop"

    def reset_estop(self) -> None:
        self.estop = False
        self.estop_reason = ""

    def output(self, now: float, command: Sequence[float]) -> list[float]:
        if self.estop:
            self._go_safe(now, f"e-stop: {self.estop_reason}")
        elif self.watchdog.expired(now):
            self._go_safe(now, f"no valid command for {self.watchdog.age(now) * 1e3:.0f} ms "
                               f"(limit {self.watchdog.timeout * 1e3:.0f} ms)")
        elif self.safe and self.epoch is not None and self.epoch != self.epoch_at_trip:
            self.safe = False
            self.reason = ""
            self.safe_since = None
        if self.safe:
            return list(self.null_voltage)
        return list(command)

    def _go_safe(self, now: float, reason: str) -> None:
        if not self.safe:
            self.safe = True
            self.safe_since = now
            self.epoch_at_trip = self.epoch
        self.reason = reason
