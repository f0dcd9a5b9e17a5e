"""Health monitoring of the controller side and the plant/driver side (issue 5), ROS-free.

Two pieces sit between the sensors and the valves, beside :mod:`rps3.safety` (input validation,
:class:`~rps3.safety.ValveGuard`):

* :class:`MeasurementMonitor` judges every :class:`~rps3.plant.Measurement`: a malformed one
  (NaN, wrong length, a pressure outside the transducer's range, a rod beyond its stroke) is
  *rejected* - not used, counted; a well-formed one may still reveal a *fault* that calls for the
  safe state: a saturated pressure sensor, a frozen position sensor, supply pressure below its
  minimum, a chamber outside the pressure envelope, a rod lagging its reference beyond the
  tracking-error limit (what a stuck valve or a lost chamber looks like from outside).
* :class:`ControllerGuard` is the controller's own watchdog over its inputs (state, estimate,
  trajectory) and over the monitor's verdict: when anything is stale or unsafe the controller
  commands the null voltage instead of acting on old data; when everything is fresh and safe again
  it says so *and* that the controller must re-initialise, with a new epoch for the ValveGuard.

Why the frozen-sensor test is sound: a live rod sensor reports round((x + n)/q) q with noise n of
standard deviation sigma (platform.yaml ``sensors``: 3 um on a 10 um quantum). Even for a still rod
the chance that N readings are bit-identical is at most erf(q / (2 sqrt 2 sigma))^(N-1)
(config/safety.py, :func:`~rps3.config.safety.repeat_probability`): 0.904^249 = 1.4e-11 for the
250 ms window; a moving rod changes bins faster still. A frozen sensor repeats with certainty.
The configuration is refused when the window is too short for its false-alarm bound, and a
noiseless sensor (sigma = 0, repeats at rest) makes the check impossible - refused too.

Beside them: :class:`ValveCommandGate` (plant/driver side: validates each command message and
feeds the :class:`~rps3.safety.ValveGuard`), :class:`RejoinReference` (after a hold the reference
starts at rest where the rods stopped and blends onto the trajectory), and the /diagnostics
summaries :func:`valve_guard_health`, :func:`rejection_health`, :func:`estimator_health`,
:class:`LoopTiming`.
:class:`GateStatus` is what the plant/driver tells the controller about its gate (so that the
controller re-initialises when the gate waits for a new epoch).

Faults clear when their condition has been absent for ``recovery_time``, except the tracking
error, which cannot be observed while the valves are held at null and therefore latches until
:meth:`MeasurementMonitor.reset` (an operator's reset).
Health summaries (``health()``) are plain ``{key: str}`` dicts for diagnostic_msgs KeyValues, with
``level`` (OK / WARN / ERROR) and ``message``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import numpy as np

from .config.safety import SafetyConfig, WatchdogConfig, check_against_platform, frozen_false_alarm_bound
from .safety import (InputRejected, RejectionLog, StampGuard, ValveGuard, Watchdog, check_names,
                     check_vector)
from .trajectory import smooth_ramp_at

OK, WARN, ERROR = "OK", "WARN", "ERROR"

# Fault causes the monitor reports (keys of Verdict.causes).
SATURATED = "pressure_saturated"
FROZEN = "position_frozen"
SUPPLY_LOW = "supply_low"
ENVELOPE = "pressure_envelope"
TRACKING = "tracking_error"
CAUSES = (SATURATED, FROZEN, SUPPLY_LOW, ENVELOPE, TRACKING)
LATCHING = (TRACKING,)


@dataclass(frozen=True)
class Verdict:
    """What the monitor concluded from one measurement.

    ``accepted``: the measurement may be used (it was well formed); ``safe``: the platform must be
    (or stay) in its safe state; ``causes``: active fault -> reason naming the field and the limit;
    ``rejection``: why the measurement was refused (empty when accepted).
    """
    accepted: bool
    safe: bool
    causes: dict
    rejection: str = ""

    @property
    def reason(self) -> str:
        return "; ".join(self.causes.values())


def outside_bounds(theta, theta_b, load, estimation) -> str:
    """Why an estimate lies outside its bounds (Eq. 12: every genuine estimate is projected into
    B_theta; the load deviation into the box of ``load_adaptation``, so it is never further from
    any model than the box is wide), naming the first value and its bounds; '' when inside.
    ``theta`` (3, 3) rows [b, A_f, theta_3], ``theta_b`` (3,), ``load`` (4,) kg, kg m,
    ``estimation`` a rps3.config.estimation.EstimationConfig."""
    bounds, box = estimation.bounds, estimation.load_adaptation
    widths = [box.mass_max] + [hi - lo for lo, hi in zip(box.first_moment_min, box.first_moment_max)]
    for name, value, width in zip(("load_mass", "load_first_moment_x", "load_first_moment_y",
                                   "load_first_moment_z"), load, widths):
        if not abs(float(value)) <= width:
            return f"estimates: {name} = {float(value):.6g} outside [-{width:g}, {width:g}]"
    columns = (("b", bounds.viscous_min, bounds.viscous_max), ("A_f", bounds.coulomb_min, bounds.coulomb_max),
               ("theta3", bounds.load_min, bounds.load_max))
    for axis in range(3):
        for col, (name, lo, hi) in enumerate(columns):
            value = float(theta[axis][col])
            if not lo - 1e-9 * abs(lo) <= value <= hi + 1e-9 * abs(hi):
                return f"estimates: {name}_{axis + 1} = {value:.6g} outside B_theta [{lo:g}, {hi:g}]"
        value = float(theta_b[axis])
        if not bounds.pressure_min <= value <= bounds.pressure_max:
            return (f"estimates: theta_b_{axis + 1} = {value:.6g} outside B_theta "
                    f"[{bounds.pressure_min:g}, {bounds.pressure_max:g}] bar/s")
    return ""


def rod_limit(cfg: SafetyConfig, platform) -> float:
    """The largest rod position a sensor can read (m): half the stroke plus the cushion's give."""
    return platform.cylinder.stroke / 2.0 + cfg.monitor.rod_tolerance


class MeasurementMonitor:
    """Validates measurements and detects the sensor and plant faults that need the safe state."""

    def __init__(self, cfg: SafetyConfig, platform):
        check_against_platform(cfg, platform)
        self.cfg = cfg.monitor
        self.period = platform.simulation.control_period
        self.full_scale = platform.sensors.pressure_range
        self.rod_limit = rod_limit(cfg, platform)
        self.window = int(round(self.cfg.frozen_window / self.period))
        self.false_alarm_bound = frozen_false_alarm_bound(
            self.window, platform.sensors.position_noise, platform.sensors.position_resolution)
        self.recovery_samples = int(round(self.cfg.recovery_time / self.period))
        # the fast validation's limits (check_vector's, as plain floats); it needs them finite
        self._fast_limits = (-self.rod_limit, self.rod_limit, 0.0, self.full_scale)
        self._fast = all(math.isfinite(v) for v in self._fast_limits)
        self.rejections = RejectionLog()
        self.stamps = StampGuard("measurement.time")
        self.accepted = 0
        self.trips = {cause: 0 for cause in CAUSES}
        self.reset()

    def reset(self) -> None:
        """Forget every fault, latched ones included (an operator's reset)."""
        self._last_rods: list[float] | None = None
        self._repeats = [0, 0, 0]
        self.longest_repeat = 0
        self._active: dict[str, str] = {}
        self._clear_for: dict[str, int] = {}
        self.last_supply = math.nan

    @property
    def safe(self) -> bool:
        return bool(self._active)

    @property
    def causes(self) -> dict:
        return dict(self._active)

    def check(self, measurement, desired_rod: Sequence[float] | None = None) -> Verdict:
        """Judge one measurement; ``desired_rod`` (3,) m is x_d while the controller acts, else None.

        A rejected measurement changes no fault state (its content cannot be trusted): the
        controller's state watchdog handles a stream of garbage as a stale state.
        """
        try:
            rods, pressures, supply = self._validated(measurement)
        except InputRejected as error:
            self.rejections.record(error)
            return Verdict(False, self.safe, self.causes, str(error))
        self.accepted += 1
        self.last_supply = supply
        found = {}
        saturated = self._saturation(pressures)
        if saturated:
            found[SATURATED] = saturated
        frozen = self._frozen(rods)
        if frozen:
            found[FROZEN] = frozen
        if supply < self.cfg.supply_min:
            found[SUPPLY_LOW] = (f"supply_pressure = {supply / 1e5:.2f} bar is below the minimum "
                                 f"{self.cfg.supply_min / 1e5:.2f} bar")
        envelope = self._envelope(pressures)
        if envelope:
            found[ENVELOPE] = envelope
        if desired_rod is not None:
            worst, distance = self._worst_error(rods, desired_rod)
            if distance > self.cfg.tracking_error_limit:
                found[TRACKING] = (f"rod_position[{worst}] is {distance * 1e3:.1f} mm from "
                                   f"its reference (limit {self.cfg.tracking_error_limit * 1e3:.1f} mm; "
                                   f"latched until reset)")
        if found or self._active:
            self._update(found)
        return Verdict(True, self.safe, self.causes)

    @staticmethod
    def _worst_error(rods: list, desired_rod) -> tuple[int, float]:
        """(leg, |rod - reference|) of the largest tracking error (the first leg on a tie)."""
        desired = np.asarray(desired_rod, dtype=float)
        if desired.shape == (3,):
            distance = [abs(r - d) for r, d in zip(rods, desired.tolist())]
            if distance[0] == distance[0] and distance[1] == distance[1] and distance[2] == distance[2]:
                worst = distance.index(max(distance))
                return worst, distance[worst]
        error = np.array(rods) - desired         # NaN or a broadcast: NumPy's argmax decides
        worst = int(np.argmax(np.abs(error)))
        return worst, abs(error[worst])

    # ---- validation -------------------------------------------------------------------------
    def _validated(self, m):
        """(rods, {"pressure_a", "pressure_b"}, supply) as lists of floats and a float, or
        InputRejected naming the field."""
        if m is None:
            raise InputRejected("measurement", "missing")
        fast = self._fast_validated(m) if self._fast else None
        if fast is not None:
            return fast
        try:
            rods = check_vector(m.rod_position, "rod_position", 3, -self.rod_limit,
                                self.rod_limit, "m")
            pa = check_vector(m.pressure_a, "pressure_a", 3, 0.0, self.full_scale, "Pa")
            pb = check_vector(m.pressure_b, "pressure_b", 3, 0.0, self.full_scale, "Pa")
            supply = check_vector([m.supply_pressure], "supply_pressure", 1, 0.0, self.full_scale,
                                  "Pa")[0]
            self.stamps.check(float(m.time))      # last: a refused message must not move the stamp
        except (TypeError, ValueError, AttributeError) as error:
            if isinstance(error, InputRejected):
                raise
            raise InputRejected("measurement", f"malformed: {error}") from None
        return rods, {"pressure_a": pa, "pressure_b": pb}, supply

    def _fast_validated(self, m):
        """What :meth:`_validated` returns, for the usual measurement (three (3,) float64 arrays,
        every value inside check_vector's limits), judged on plain floats; None for anything
        else, which :meth:`_validated` then judges value by value and refuses naming the field."""
        try:
            rp, pa, pb = m.rod_position, m.pressure_a, m.pressure_b
            supply, time = float(m.supply_pressure), float(m.time)
        except (TypeError, ValueError, AttributeError):
            return None
        if not (type(rp) is np.ndarray and type(pa) is np.ndarray and type(pb) is np.ndarray
                and rp.shape == pa.shape == pb.shape == (3,)
                and rp.dtype == pa.dtype == pb.dtype == np.float64):
            return None
        rods, a, b = rp.tolist(), pa.tolist(), pb.tolist()
        rod_lo, rod_hi, lo, hi = self._fast_limits
        # NaN fails every comparison and the limits are finite: inside means finite
        if not (rod_lo <= rods[0] <= rod_hi and rod_lo <= rods[1] <= rod_hi and rod_lo <= rods[2] <= rod_hi
                and lo <= a[0] <= hi and lo <= a[1] <= hi and lo <= a[2] <= hi
                and lo <= b[0] <= hi and lo <= b[1] <= hi and lo <= b[2] <= hi
                and lo <= supply <= hi):
            return None
        self.stamps.check(time)                   # last: a refused message must not move the stamp
        return rods, {"pressure_a": a, "pressure_b": b}, supply

    # ---- detections -------------------------------------------------------------------------
    def _saturation(self, pressures) -> str:
        full = self.full_scale
        if max(pressures["pressure_a"]) < full and max(pressures["pressure_b"]) < full:
            return ""
        for name, values in pressures.items():
            for i, value in enumerate(values):
                if value >= self.full_scale:
                    return (f"{name}[{i}] = {value / 1e5:.2f} bar at the transducer's full scale "
                            f"{self.full_scale / 1e5:.2f} bar: saturated sensor")
        return ""

    def _frozen(self, rods: list) -> str:
        repeats = self._repeats
        if self._last_rods is not None:
            repeats = [n + 1 if now == last else 0
                       for now, last, n in zip(rods, self._last_rods, repeats)]
            self._repeats = repeats
            self.longest_repeat = max(self.longest_repeat, max(repeats) + 1)
        self._last_rods = list(rods)
        most = max(repeats)
        if most + 1 >= self.window:
            leg = repeats.index(most)
            return (f"rod_position[{leg}] bit-identical for {(most + 1) * self.period * 1e3:.0f} ms "
                    f"(window {self.window * self.period * 1e3:.0f} ms; a live sensor repeats that long "
                    f"with probability < {self.false_alarm_bound:.1g}): frozen sensor")
        return ""

    def _envelope(self, pressures) -> str:
        lo, hi = self.cfg.pressure_min, self.cfg.pressure_max
        a, b = pressures["pressure_a"], pressures["pressure_b"]
        if lo <= min(a) and max(a) <= hi and lo <= min(b) and max(b) <= hi:
            return ""
        for name, values in pressures.items():
            for i, value in enumerate(values):
                if not lo <= value <= hi:
                    return (f"{name}[{i}] = {value / 1e5:.2f} bar is outside the envelope "
                            f"{lo / 1e5:.2f}-{hi / 1e5:.2f} bar")
        return ""

    def _update(self, found: dict) -> None:
        for cause, reason in found.items():
            if cause not in self._active:
                self.trips[cause] += 1
            self._active[cause] = reason
            self._clear_for[cause] = 0
        for cause in list(self._active):
            if cause in found or cause in LATCHING:
                continue
            self._clear_for[cause] += 1
            if self._clear_for[cause] >= self.recovery_samples:
                del self._active[cause]
                del self._clear_for[cause]

    def health(self) -> dict:
        level = ERROR if self._active else (WARN if self.rejections.total else OK)
        message = self.reason_text() or ("rejected measurements: " + self.rejections.last_reason
                                         if self.rejections.total else "measurements valid")
        out = {"level": level, "message": message,
               "accepted": str(self.accepted), "rejected": str(self.rejections.total),
               "last_rejection": self.rejections.last_reason,
               "supply_pressure": f"{self.last_supply / 1e5:.3f} bar",
               "supply_min": f"{self.cfg.supply_min / 1e5:.3f} bar",
               "pressure_envelope": f"{self.cfg.pressure_min / 1e5:.2f}-{self.cfg.pressure_max / 1e5:.2f} bar",
               "frozen_window": f"{self.window * self.period * 1e3:.0f} ms",
               "longest_repeat": f"{self.longest_repeat * self.period * 1e3:.0f} ms",
               "tracking_error_limit": f"{self.cfg.tracking_error_limit * 1e3:.1f} mm"}
        for cause in CAUSES:
            out[f"trips.{cause}"] = str(self.trips[cause])
        for fieldname, count in self.rejections.counts.items():
            out[f"rejected.{fieldname}"] = str(count)
        return out

    def reason_text(self) -> str:
        return "; ".join(self._active.values())


# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GuardDecision:
    """``act``: compute and send a command; otherwise send the null voltage. ``reinitialise``: reset
    the controller's internal state (and velocity observer) before acting; ``epoch`` goes with every
    command to the ValveGuard."""
    act: bool
    reinitialise: bool
    epoch: int
    reason: str = ""


class ControllerGuard:
    """The controller's watchdog over its inputs (issue 5: "The controller holds its own").

    ``feed(name, now)`` for every fresh, valid sample of an input (``state``, ``estimate``,
    ``trajectory``); ``update(now, hold_reason)`` once per control step decides. ``initial_epoch``
    should differ between processes so a restarted controller's epochs exceed the old one's: a ROS
    node passes e.g. its start time in ns (the ValveGuard resumes only on an epoch above the one in
    force when it tripped).
    """

    INPUTS = ("state", "estimate", "trajectory")

    def __init__(self, cfg: WatchdogConfig, null_voltage: Sequence[float],
                 inputs: Iterable[str] = INPUTS, initial_epoch: int = 0):
        timeouts = {"state": cfg.state_timeout, "estimate": cfg.estimate_timeout,
                    "trajectory": cfg.trajectory_timeout}
        self.dogs = {}
        for name in inputs:
            if name not in timeouts:
                raise ValueError(f"input {name!r}: unknown (known: {', '.join(timeouts)})")
            self.dogs[name] = Watchdog(timeouts[name])
        self.null_voltage = [float(v) for v in null_voltage]
        self.epoch = int(initial_epoch)
        self.acting = False
        self.reason = "waiting for fresh inputs"
        self.holds = 0
        self.held_since: float | None = 0.0

    def feed(self, name: str, now: float) -> None:
        self.dogs[name].feed(now)

    def restart(self) -> None:
        """The controller process started again: it must re-initialise before acting (the epoch
        carries on upwards, as a new process's ``initial_epoch`` from its start time would)."""
        if self.acting:
            self.holds += 1
        self.acting = False
        self.reason = "restarted"

    def request_reinitialisation(self, reason: str) -> None:
        """Re-initialise (new epoch) before the next command, as after a hold of its own: the
        plant/driver holds null awaiting a new epoch (issue 5: after an e-stop reset, or after its
        watchdog tripped on a stall the controller never saw)."""
        if self.acting:
            self.holds += 1
        self.acting = False
        self.reason = reason

    def answering(self, now: float) -> bool:
        """True when the rods at ``now`` answer to this guard's commands: it is acting and its state
        came within ``state_timeout``. After a longer gap (the controller's host stalled) the plant
        held null or the rods moved on the last command: their distance from the reference is the
        stall's, and this step holds and re-initialises anyway."""
        state = self.dogs["state"]
        return self.acting and state.age(now) <= state.timeout

    def update(self, now: float, hold_reason: str = "") -> GuardDecision:
        reasons = [f"{name}: no fresh sample for {dog.age(now) * 1e3:.0f} ms "
                   f"(limit {dog.timeout * 1e3:.0f} ms)" if dog.last_feed is not None
                   else f"{name}: no sample yet"
                   for name, dog in self.dogs.items() if dog.expired(now)]
        if hold_reason:
            reasons.append(hold_reason)
        if reasons:
            if self.acting:
                self.acting = False
                self.holds += 1
                self.held_since = now
            self.reason = "; ".join(reasons)
            return GuardDecision(False, False, self.epoch, self.reason)
        reinitialise = not self.acting
        if reinitialise:
            self.acting = True
            self.epoch += 1
            self.reason = ""
            self.held_since = None
        return GuardDecision(True, reinitialise, self.epoch)

    def command(self, decision: GuardDecision, computed: Sequence[float] | None) -> list[float]:
        """What to send: the computed command when acting, else the null voltage."""
        if decision.act and computed is not None:
            return [float(v) for v in computed]
        return list(self.null_voltage)

    def health(self, now: float) -> dict:
        out = {"level": OK if self.acting else WARN,
               "message": "acting" if self.acting else f"holding null: {self.reason}",
               "epoch": str(self.epoch), "holds": str(self.holds)}
        for name, dog in self.dogs.items():
            age = dog.age(now)
            out[f"{name}.age"] = "never" if math.isinf(age) else f"{age * 1e3:.1f} ms"
            out[f"{name}.timeout"] = f"{dog.timeout * 1e3:.0f} ms"
            out[f"{name}.trips"] = str(dog.trips)
        return out


class ValveCommandGate:
    """Plant/driver side: every valve command message is validated before it may feed the ValveGuard.

    ``receive`` refuses wrong or unknown valve names, a stamp that goes backwards, a wrong number
    of voltages, NaN/inf and voltages outside the valve's range (each counted in ``rejections``);
    only an accepted command feeds the watchdog and becomes the one held. ``output(now)`` is what
    the valves get: the held command, or the null voltages whenever the ValveGuard says so.
    """

    def __init__(self, platform, timeout: float, names: Sequence[str] = ("valve_1", "valve_2", "valve_3")):
        valve = platform.valve
        self.names = tuple(names)
        self.range = (valve.voltage_min, valve.voltage_max)
        self.guard = ValveGuard([valve.null_voltage] * 3, timeout)
        self.stamps = StampGuard("valve_voltages.header.stamp")
        self.rejections = RejectionLog()
        self.held = list(self.guard.null_voltage)
        self.accepted = 0

    def receive(self, now: float, voltages, stamp: float, epoch: int, names=None) -> bool:
        """One command message; True when it was accepted."""
        try:
            if names is not None:
                check_names(names, self.names, "valve_voltages.name")
            values = check_vector(voltages, "valve_voltages.effort", 3, self.range[0], self.range[1], "V")
            self.stamps.check(float(stamp))
        except InputRejected as error:
            self.rejections.record(error)
            return False
        except (TypeError, ValueError) as error:      # e.g. a string where a number belongs
            self.rejections.record(InputRejected("valve_voltages", f"malformed: {error}"))
            return False
        self.held = values
        self.accepted += 1
        self.guard.accept(now, int(epoch))
        return True

    def output(self, now: float) -> list[float]:
        return self.guard.output(now, self.held)

    def health(self, now: float) -> dict:
        out = valve_guard_health(self.guard, now)
        out["accepted"] = str(self.accepted)
        out.update({k: v for k, v in rejection_health(self.rejections, "commands").items()
                    if k not in ("level", "message")})
        return out


def valve_guard_health(guard: ValveGuard, now: float) -> dict:
    """/diagnostics summary of the plant/driver side's ValveGuard."""
    if guard.estop:
        level, message = ERROR, f"e-stop latched: {guard.estop_reason}"
    elif guard.safe:
        level, message = WARN, f"valves at null: {guard.reason}"
    else:
        level, message = OK, "passing commands"
    age = guard.watchdog.age(now)
    return {"level": level, "message": message, "safe": str(guard.safe), "estop": str(guard.estop),
            "command_age": "never" if math.isinf(age) else f"{age * 1e3:.1f} ms",
            "command_timeout": f"{guard.watchdog.timeout * 1e3:.0f} ms",
            "watchdog_trips": str(guard.watchdog.trips), "controller_epoch": str(guard.epoch),
            "null_voltage": " ".join(f"{v:.3f}" for v in guard.null_voltage)}


GATE_PASSING, GATE_HOLDING = "passing", "holding"
GATE_WATCHDOG, GATE_ESTOP, GATE_AWAITING_EPOCH = "watchdog", "estop", "awaiting_epoch"
GATE_STATES = (GATE_PASSING, GATE_HOLDING)
GATE_REASONS = (GATE_WATCHDOG, GATE_ESTOP, GATE_AWAITING_EPOCH)


@dataclass(frozen=True)
class GateStatus:
    """The plant/driver's command gate as it tells the controller (issue 5; the graph's
    ``valve_gate`` document, rps3_msgs_py.contract).

    ``state`` passing | holding; ``reason`` while holding: ``watchdog`` (no valid command within
    the timeout, or none yet), ``estop`` (latched) or ``awaiting_epoch`` (valid commands flow again
    but carry the initialisation in force at the trip, so the ValveGuard keeps null);
    ``epoch`` the controller epoch last accepted (-1: none); ``stamp_ns`` the sample time.
    Without it a controller whose commands the plant never missed (a stall of the plant process
    itself, an e-stop and its reset) keeps its epoch, and the valves stay at null for good.
    """
    state: str
    reason: str
    epoch: int
    stamp_ns: int
    message: str = ""

    def __post_init__(self):
        if self.state not in GATE_STATES:
            raise InputRejected("valve_gate.state", f"{self.state!r}: must be one of {', '.join(GATE_STATES)}")
        allowed = GATE_REASONS if self.state == GATE_HOLDING else ("",)
        if self.reason not in allowed:
            raise InputRejected("valve_gate.reason", f"{self.reason!r} while {self.state}: must be one of "
                                                     f"{', '.join(repr(r) for r in allowed)}")
        for name, lo in (("epoch", -1), ("stamp_ns", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise InputRejected(f"valve_gate.{name}", f"{value!r}: must be an integer >= {lo}")

    @classmethod
    def of(cls, guard: ValveGuard, now: float, stamp_ns: int) -> "GateStatus":
        """What ``guard`` does at ``now`` (call after ``guard.output(now, ...)``)."""
        epoch = -1 if guard.epoch is None else int(guard.epoch)
        if not guard.safe:
            return cls(GATE_PASSING, "", epoch, int(stamp_ns), "passing commands")
        if guard.estop:
            reason = GATE_ESTOP
        elif guard.watchdog.age(now) > guard.watchdog.timeout:
            reason = GATE_WATCHDOG
        else:          # fresh commands, but output() kept null: they carry the epoch of the trip
            return cls(GATE_HOLDING, GATE_AWAITING_EPOCH, epoch, int(stamp_ns),
                       f"commands of epoch {epoch} held at null since: {guard.reason}; "
                       f"waiting for a new controller epoch")
        return cls(GATE_HOLDING, reason, epoch, int(stamp_ns), guard.reason)

    @property
    def change_key(self) -> tuple:
        """What makes a new report (the sample time and the wording do not)."""
        return self.state, self.reason, self.epoch

    @property
    def holding(self) -> bool:
        return self.state == GATE_HOLDING

    def holds(self, epoch: int) -> bool:
        """True when the gate holds null on a command of controller epoch ``epoch``."""
        return self.holding and self.epoch == int(epoch)

    def to_json(self, key=None) -> str:
        """The report; sealed with ``key`` (rps3.authentication.CommandKey) when one is given."""
        import json
        doc = {"state": self.state, "reason": self.reason, "epoch": self.epoch,
               "stamp_ns": self.stamp_ns, "message": self.message}
        if key is not None:
            doc["seal"] = key.seal_text(json.dumps(doc, sort_keys=True))
        return json.dumps(doc, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, key=None) -> "GateStatus":
        """Parse and validate; InputRejected naming the field otherwise. With ``key``, the report
        must carry that key's seal (a forged report would make the controller hold or
        re-initialise)."""
        import json
        try:
            data = json.loads(text)
        except (TypeError, ValueError) as error:
            raise InputRejected("valve_gate", f"not JSON: {error}") from None
        if not isinstance(data, dict):
            raise InputRejected("valve_gate", "expected a JSON object")
        known = ("state", "reason", "epoch", "stamp_ns", "message")
        seal = data.pop("seal", None)
        unknown = sorted(set(data) - set(known))
        missing = [k for k in known[:4] if k not in data]
        if unknown or missing:
            raise InputRejected("valve_gate", f"unknown keys {unknown}" if unknown else f"missing {missing}")
        if key is not None:
            if seal is None:
                raise InputRejected("valve_gate.seal", "missing: a gate report must be sealed with the run's key")
            if not key.verify_text(seal, json.dumps(data, sort_keys=True)):
                raise InputRejected("valve_gate.seal", "does not match: not from a holder of the run's key")
        return cls(data["state"], data["reason"], data["epoch"], data["stamp_ns"], str(data.get("message", "")))


def rejection_health(log: RejectionLog, what: str = "messages") -> dict:
    """/diagnostics summary of a subscriber's RejectionLog."""
    out = {"level": WARN if log.total else OK,
           "message": f"rejected {what}: {log.last_reason}" if log.total else f"all {what} valid",
           "rejected": str(log.total), "last_rejection": log.last_reason}
    out.update({f"rejected.{name}": str(count) for name, count in log.counts.items()})
    return out


class RejoinReference:
    """After a hold or a restart, the reference leaves the rods where they are, as they move, and
    blends onto the trajectory.

    At re-initialisation (time t_r) the rods' position x_h, velocity v_h and acceleration a_h are
    taken (after a hold of the valves at null they may stand still or sag; a lockstep controller
    restarted while simulated time stood still finds them moving with the plan:
    :func:`rps3.velocity.rod_motion`). With e_0 = x_d - x_h, e_1 = x_d' - v_h, e_2 = x_d'' - a_h at
    t_r, the inherited tracking error is E(tau) = e_0 + A (1 - q) + (B tau + C tau^2) q,
    q = exp(-tau / T), tau = t - t_r, T = ``motion_time``, A = 3 T (e_1 + T e_2),
    B = -2 e_1 - 3 T e_2, C = -e_1 / (2 T) - e_2: E(0) = e_0, E'(0) = e_1, E''(0) = e_2,
    E'''(0) = 0 (the reference's jerk at t_r is the plan's), and E settles at e_0 + A within a few
    T, never further from e_0 than 3 T |e_1| + 3 T^2 |e_2| per rod. The controller follows
    x_r = x_d - (1 - r) E, r(tau) the C3 ramp of :func:`rps3.trajectory.smooth_ramp` over
    ``rejoin_time``; with s = 1 - r, by the product rule x_r' = x_d' + r' E - s E',
    x_r'' = x_d'' + r'' E + 2 r' E' - s E'', x_r''' = x_d''' + r''' E + 3 r'' E' + 3 r' E'' - s E'''.
    At t_r, r = r' = r'' = r''' = 0: the reference starts where the rods are, at their velocity and
    acceleration, so the re-initialised controller sees no error and no step ("resumes ... no
    jump", issue 5), and the error it inherited decays onto the plan; after ``rejoin_time`` it is
    the trajectory.

    Why the rods' motion fades within T: carried on for the whole blend (the Taylor polynomial
    e_0 + e_1 tau + e_2 tau^2 / 2), the motion of rods sagging at null after a hold became a
    reference that went on falling (seen in real time: 100 mm within 150 ms, then the tracking
    latch). Started from rest instead (x_h + r (x_d - x_h)), the blend braked rods moving with the
    plan: 26 mm behind it in process, 31 mm on the lockstep graph (tests/test_rejoin.py).
    """

    def __init__(self, rejoin_time: float, motion_time: float):
        self.rejoin_time = float(rejoin_time)
        self.motion_time = float(motion_time)
        if not self.motion_time > 0.0:
            raise ValueError(f"motion_time = {motion_time}: must be > 0 s")
        self.coefficients = np.zeros((4, 3))   # rows e_0, A, B, C of E(tau) per rod
        self.since: float | None = None

    def start(self, time: float, reference, rod_position, rod_velocity=None, rod_acceleration=None) -> None:
        """Begin at ``time`` from the rods' state (velocity and acceleration None: at rest),
        ``reference`` the trajectory's at that time."""
        rest = np.zeros(3)
        e0 = reference.position - np.asarray(rod_position, float)
        e1 = reference.velocity - (rest if rod_velocity is None else np.asarray(rod_velocity, float))
        e2 = reference.acceleration - (rest if rod_acceleration is None else np.asarray(rod_acceleration, float))
        T = self.motion_time
        self.coefficients = np.array([e0, 3.0 * T * (e1 + T * e2), -2.0 * e1 - 3.0 * T * e2,
                                      -e1 / (2.0 * T) - e2])
        self.since = float(time)

    @property
    def active(self) -> bool:
        return self.since is not None

    def inherited_error(self, tau: float) -> np.ndarray:
        """E(tau) and its first three derivatives, rows (4, 3) per rod: W(tau) times the rows
        e_0, A, B, C (E is linear in them; scalar weights, one matrix product)."""
        T = self.motion_time
        q = math.exp(-tau / T)
        # (poly, poly', poly'') of B's tau and C's tau^2
        pb, db, ddb = tau, 1.0, 0.0
        pc, dc, ddc = tau * tau, 2.0 * tau, 2.0
        weights = np.array([
            [1.0, 1.0 - q, q * pb, q * pc],
            [0.0, q / T, q * (db - pb / T), q * (dc - pc / T)],
            [0.0, -q / T ** 2, q * (ddb - 2.0 * db / T + pb / T ** 2), q * (ddc - 2.0 * dc / T + pc / T ** 2)],
            [0.0, q / T ** 3, q * (-3.0 * ddb / T + 3.0 * db / T ** 2 - pb / T ** 3),
             q * (-3.0 * ddc / T + 3.0 * dc / T ** 2 - pc / T ** 3)]])
        return weights @ self.coefficients

    def apply(self, reference, time: float):
        """The blended reference (the input itself once the blend is over). About 20 us a sample:
        the controller computes it for each sample of the blend, on top of the model evaluated
        off the plan."""
        if self.since is None:
            return reference
        tau = time - self.since
        if tau >= self.rejoin_time:
            self.since = None
            return reference
        r0, r1, r2, r3 = smooth_ramp_at(tau, self.rejoin_time)
        s = 1.0 - r0
        mix = np.array([[-s, 0.0, 0.0, 0.0], [r1, -s, 0.0, 0.0], [r2, 2.0 * r1, -s, 0.0],
                        [r3, 3.0 * r2, 3.0 * r1, -s]])
        delta = mix @ self.inherited_error(tau)
        return replace(reference, position=reference.position + delta[0],
                       velocity=reference.velocity + delta[1],
                       acceleration=reference.acceleration + delta[2], jerk=reference.jerk + delta[3])


def estimator_health(health: dict) -> dict:
    """/diagnostics summary of :meth:`rps3.estimation.OnlineEstimator.health` (arrays -> strings).

    ERROR when a covariance or excitation figure is not finite; WARN when updates were rejected or
    a bound is active (rate, projection, covariance), which is legitimate but worth seeing.
    """
    def text(value) -> str:
        array = np.atleast_1d(np.asarray(value))
        if array.dtype == bool:
            return " ".join("1" if v else "0" for v in array)
        if np.issubdtype(array.dtype, np.integer):
            return " ".join(str(int(v)) for v in array)
        return " ".join(f"{float(v):.4g}" for v in array)

    out = {key: text(value) for key, value in health.items()}
    finite = all(np.isfinite(np.asarray(health[k], float)).all()
                 for k in ("covariance_max_eigenvalue", "excitation") if k in health)
    bounded = any(np.any(health.get(k, False)) for k in
                  ("rate_limited", "projection_active", "covariance_bounded", "pressure_rate_limited"))
    rejected = int(health.get("rejected_updates", 0))
    if not finite:
        out["level"], out["message"] = ERROR, "estimator state is not finite"
    elif rejected or bounded:
        out["level"] = WARN
        out["message"] = (f"{rejected} updates rejected" if rejected else "a bound is active")
    else:
        out["level"], out["message"] = OK, "estimating"
    return out


class HostStalls:
    """A real-time loop's own lateness: every wake-up later than ``threshold`` after its deadline
    is a host stall (the process did not get the CPU: on this VM, tens of ms several times a
    minute). Counted, the longest kept, and the latest long one remembered so that a watchdog trip
    that follows it is attributed to it rather than to the controller."""

    def __init__(self, threshold: float):
        if not threshold > 0:
            raise ValueError(f"threshold = {threshold}: must be > 0 s")
        self.threshold = float(threshold)
        self.count = 0
        self.longest = 0.0
        self.recent: list[tuple[float, float]] = []   # (loop time s it ended, length s), newest last

    def note(self, lateness: float, now: float) -> None:
        """One wake-up ``lateness`` s after its deadline, at loop time ``now`` s."""
        if lateness > self.threshold:
            self.count += 1
            self.longest = max(self.longest, lateness)
            self.recent.append((now, lateness))
            del self.recent[:-64]

    def explaining(self, now: float, window: float) -> float | None:
        """The longest stall (s) that ended within ``window`` s before ``now`` if it lasted half
        the window or more (it took most of a watchdog's ``window`` from the loop), else None."""
        longest = max((length for end, length in self.recent if 0.0 <= now - end <= window),
                      default=0.0)
        return longest if longest >= 0.5 * window else None

    def health(self) -> dict:
        return {"host_stalls": self.count, "longest_host_stall": f"{self.longest * 1e3:.1f} ms"}


class LoopTiming:
    """Period statistics of a node's loop for /diagnostics: mean, worst, overruns of the budget.

    ``tick(now)`` once per cycle with the node's clock (wall time for the real loop rate, or sim
    time); an overrun is a period longer than ``budget`` (e.g. 1.5 control periods).
    """

    def __init__(self, period: float, budget: float | None = None):
        if not period > 0:
            raise ValueError(f"period = {period}: must be > 0 s")
        self.period = float(period)
        self.budget = float(budget) if budget is not None else 1.5 * self.period
        self.reset()

    def reset(self) -> None:
        self.last: float | None = None
        self.count = 0
        self.total = 0.0
        self.worst = 0.0
        self.overruns = 0

    def tick(self, now: float) -> None:
        if self.last is not None:
            dt = now - self.last
            self.count += 1
            self.total += dt
            self.worst = max(self.worst, dt)
            if dt > self.budget:
                self.overruns += 1
        self.last = now

    def health(self) -> dict:
        mean = self.total / self.count if self.count else math.nan
        level = WARN if self.overruns else OK
        message = (f"{self.overruns} periods over {self.budget * 1e3:.2f} ms" if self.overruns
                   else "on time")
        return {"level": level, "message": message, "cycles": str(self.count),
                "mean_period": f"{mean * 1e3:.3f} ms", "worst_period": f"{self.worst * 1e3:.3f} ms",
                "budget": f"{self.budget * 1e3:.3f} ms", "overruns": str(self.overruns)}
