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


class SupplyShutoff:
    """When the supply shut-off valve closes (issue 13; the valve itself: rps3.plant, platform.yaml
    ``shutoff``). A spool stuck open cannot be closed by any voltage: with the supply shut, no air
    drives its rod and its exhaust runs through the shut-off block's throttle, so the rod drifts to
    rest at the rate the throttle sets instead of being driven.

    It closes on an e-stop, and when a valve does not close: every valve held at exactly the null
    voltage (the gate holding, or a controller holding null) for ``settle_time``, and a rod drifting
    one way faster than ``motion_at_null`` (its speed over ``speed_window``) for the last
    ``drift_time``. Healthy valves at null stop the rods within about 0.3 s, or leave them bouncing
    on the air in the chambers (a few Hz, each way in turn) after a violent stop, then let them creep
    at about 1 mm/s (leakage). Latched: it opens again only on :meth:`reset` (the e-stop's signed
    reset; a valve still stuck trips it again).
    """

    def __init__(self, config, null_voltage: float, period: float):
        self.config = config
        self.null = float(null_voltage)
        self.window = max(1, int(round(config.speed_window / period)))
        self.closed = False
        self.reason = ""
        self.closures = 0
        self._at_null()

    def _at_null(self) -> None:
        self.rods: list = []                 # (t, rods) of the last window + 1 samples at null
        self.null_since: float | None = None
        self.drift: dict[int, tuple[int, float]] = {}     # rod -> (direction, since)

    def update(self, now: float, output: Sequence[float], rods: Sequence[float], estop: bool) -> bool:
        """Whether the supply is shut for the step from ``now`` under ``output`` (V), given the
        rods' measured positions (m) at ``now``."""
        if self.closed:
            return True
        if estop:
            return self._close("e-stop")
        if any(u != self.null for u in output):
            self._at_null()
            return False
        if self.null_since is None:
            self.null_since = now
        self.rods.append((now, tuple(rods)))
        if len(self.rods) <= self.window:
            return False
        (t0, old), (t1, new) = self.rods.pop(0), self.rods[-1]
        limit = self.config.motion_at_null
        for rod, (a, b) in enumerate(zip(old, new)):
            speed = float(b - a) / (t1 - t0)
            direction = int(speed > limit) - int(speed < -limit)
            if not direction:
                self.drift.pop(rod, None)
            elif self.drift.get(rod, (0, 0.0))[0] != direction:
                self.drift[rod] = (direction, now)
            elif now - self.null_since >= self.config.settle_time \
                    and now - self.drift[rod][1] >= self.config.drift_time:
                return self._close(f"rod {rod + 1} drifts at {abs(speed) * 1e3:.0f} mm/s with every valve at "
                                   f"null for {(now - self.null_since) * 1e3:.0f} ms (limit {limit * 1e3:.0f} "
                                   f"mm/s): a valve does not close")
        return False

    def _close(self, reason: str) -> bool:
        self.closed, self.reason = True, reason
        self.closures += 1
        return True

    def reset(self) -> None:
        """Open the supply again (an operator's signed e-stop reset)."""
        self.closed, self.reason = False, ""
        self._at_null()

    def health(self) -> dict:
        return {"supply_shutoff": f"closed: {self.reason}" if self.closed else "open",
                "supply_shutoff.closures": self.closures}
