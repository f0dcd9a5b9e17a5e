"""Supervisor: measurement faults named with their limits, watchdogs over the controller's inputs,
the plant side's command gate, and a rejoin without a jump."""
import dataclasses
import math

import numpy as np
import pytest

from rps3.config import ConfigError, load_platform_config
from rps3.config.safety import (check_against_platform, frozen_false_alarm_bound, load_safety_config,
                                repeat_probability)
from rps3.plant import Measurement, Plant
from rps3.supervisor import (CAUSES, ControllerGuard, MeasurementMonitor, RejoinReference,
                             ValveCommandGate, rejection_health, valve_guard_health)

CFG = load_platform_config()
SAFETY = load_safety_config()
DT = CFG.simulation.control_period
NULL = [CFG.valve.null_voltage] * 3


def healthy(time=0.0, rods=(0.0, 0.001, -0.002), pa=5.0e5, pb=5.2e5, supply=7.0e5):
    return Measurement(time, np.array(rods, float), np.full(3, pa), np.full(3, pb), supply)


def jittered(k, rng):
    """Readings of a still rod as a live sensor gives them (noise, then 10 um quantisation)."""
    q = CFG.sensors.position_resolution
    rods = np.round((np.array([0.0, 0.001, -0.002]) + 3e-6 * rng.standard_normal(3)) / q) * q
    return healthy(k * DT, rods)


# ---- the frozen-sensor test is sound ----------------------------------------------------------

def test_a_live_sensor_at_rest_repeats_no_more_often_than_the_bound():
    """The premise of the frozen test, on the plant's own sensors: a still rod (valves at null,
    board resting) repeats its reading at most erf(q / 2 sqrt2 sigma) of the time."""
    plant = Plant(CFG, "50kg", seed=5)
    readings = np.array([plant.step(NULL).rod_position for _ in range(3000)])
    repeats = np.mean(readings[1:] == readings[:-1], axis=0)
    bound = repeat_probability(CFG.sensors.position_noise, CFG.sensors.position_resolution)
    assert bound == pytest.approx(0.904, abs=1e-3)
    assert (repeats <= bound + 0.02).all() and (repeats > 0.3).all()


def test_a_healthy_plant_at_rest_raises_no_fault_for_ten_seconds():
    plant = Plant(CFG, "50kg", seed=2)
    monitor = MeasurementMonitor(SAFETY, CFG)
    for _ in range(10000):
        verdict = monitor.check(plant.step(NULL))
        assert verdict.accepted and not verdict.safe, verdict.reason
    assert sum(monitor.trips.values()) == 0


def test_frozen_reading_is_detected_exactly_at_the_window():
    monitor = MeasurementMonitor(SAFETY, CFG)
    window = int(round(SAFETY.monitor.frozen_window / DT))
    rng = np.random.default_rng(0)
    m = jittered(0, rng)
    for k in range(window - 1):
        assert not monitor.check(dataclasses.replace(m, time=k * DT)).safe
    verdict = monitor.check(dataclasses.replace(m, time=(window - 1) * DT))
    assert verdict.safe and "frozen" in verdict.causes["position_frozen"]
    assert "rod_position[0]" in verdict.causes["position_frozen"]


def test_frozen_window_too_short_for_the_sensor_is_refused():
    with pytest.raises(ConfigError, match=r"monitor.frozen_window = 0.05 s .*at least 0\.2"):
        MeasurementMonitor(load_safety_config(overrides={"monitor": {"frozen_window": "50 ms"}}), CFG)
    noiseless = load_platform_config(overrides={"sensors": {"position_noise": 0.0}})
    with pytest.raises(ConfigError, match=r"never \(a noiseless sensor repeats itself at rest\)"):
        check_against_platform(SAFETY, noiseless)
    assert frozen_false_alarm_bound(250, 3e-6, 1e-5) < SAFETY.monitor.frozen_false_alarm


def test_limits_that_contradict_the_platform_are_refused():
    with pytest.raises(ConfigError, match=r"monitor.pressure_max = 1e\+06 Pa: must be below .*full scale"):
        check_against_platform(load_safety_config(overrides={"monitor": {"pressure_max": "10 bar"}}), CFG)
    with pytest.raises(ConfigError, match=r"monitor.supply_min = 800000 Pa: must be below the nominal"):
        check_against_platform(load_safety_config(overrides={"monitor": {"supply_min": "8 bar"}}), CFG)
    with pytest.raises(ConfigError, match=r"watchdog.state_timeout = 0.0005 s: must be at least one control period"):
        check_against_platform(load_safety_config(overrides={"watchdog": {"state_timeout": "0.5 ms"}}), CFG)
    with pytest.raises(ConfigError, match=r"monitor.tracking_limit: unknown key"):
        load_safety_config(overrides={"monitor": {"tracking_limit": "1 mm"}})


# ---- detections name the field and the limit --------------------------------------------------

def test_pressure_at_full_scale_is_a_saturated_sensor_and_above_it_is_refused():
    monitor = MeasurementMonitor(SAFETY, CFG)
    full = CFG.sensors.pressure_range
    m = healthy()
    saturated = dataclasses.replace(m, pressure_b=np.array([full, 5e5, 5e5]))
    verdict = monitor.check(saturated)
    assert verdict.accepted and verdict.safe
    assert "pressure_b[0] = 10.00 bar at the transducer's full scale 10.00 bar" in verdict.causes["pressure_saturated"]
    beyond = dataclasses.replace(m, time=0.001, pressure_b=np.array([full + 1.0, 5e5, 5e5]))
    verdict = monitor.check(beyond)
    assert not verdict.accepted and "pressure_b[0]" in verdict.rejection and "above the limit" in verdict.rejection


@pytest.mark.parametrize("change, field", [
    ({"rod_position": np.array([math.nan, 0.0, 0.0])}, "rod_position[0]"),
    ({"rod_position": np.array([0.0, 0.103, 0.0])}, "rod_position[1]"),      # beyond 100 mm + 2 mm
    ({"rod_position": np.zeros(2)}, "rod_position"),
    ({"pressure_a": np.array([5e5, -1.0, 5e5])}, "pressure_a[1]"),
    ({"pressure_a": np.array([5e5, 5e5, math.inf])}, "pressure_a[2]"),
    ({"supply_pressure": math.nan}, "supply_pressure[0]"),
    ({"time": -0.001}, "measurement.time"),
])
def test_malformed_measurements_are_rejected_and_change_no_fault_state(change, field):
    monitor = MeasurementMonitor(SAFETY, CFG)
    assert monitor.check(healthy()).accepted
    verdict = monitor.check(dataclasses.replace(healthy(0.0), **change))
    assert not verdict.accepted and not verdict.safe
    assert verdict.rejection.startswith(field)
    assert monitor.rejections.counts == {field: 1}
    assert monitor.check(healthy(0.001)).accepted        # the stamp did not move


def test_low_supply_trips_at_once_and_clears_only_after_the_recovery_time():
    monitor = MeasurementMonitor(SAFETY, CFG)
    verdict = monitor.check(healthy(0.0, supply=4.9e5))
    assert verdict.safe and "supply_pressure = 4.90 bar is below the minimum 5.00 bar" in verdict.reason
    rng = np.random.default_rng(1)
    recovery = int(round(SAFETY.monitor.recovery_time / DT))
    for k in range(1, recovery):
        assert monitor.check(jittered(k, rng)).safe
    assert not monitor.check(jittered(recovery, rng)).safe


def test_envelope_violation_names_chamber_and_bounds():
    monitor = MeasurementMonitor(SAFETY, CFG)
    verdict = monitor.check(healthy(pa=0.2e5))
    assert "pressure_a[0] = 0.20 bar is outside the envelope 0.30-8.50 bar" in verdict.causes["pressure_envelope"]


def test_tracking_error_latches_until_reset():
    monitor = MeasurementMonitor(SAFETY, CFG)
    limit = SAFETY.monitor.tracking_error_limit
    m = healthy()
    assert not monitor.check(m, m.rod_position + [0.0, 0.0, 0.99 * limit]).safe
    verdict = monitor.check(dataclasses.replace(m, time=0.001), m.rod_position + [0.0, 0.0, 1.01 * limit])
    assert verdict.safe and "rod_position[2] is 10.1 mm from its reference (limit 10.0 mm" in verdict.reason
    rng = np.random.default_rng(2)
    for k in range(2, 1000):                       # no reference (holding): stays latched
        assert monitor.check(jittered(k, rng)).safe
    monitor.reset()
    assert not monitor.check(jittered(1000, rng)).safe


# ---- controller guard ---------------------------------------------------------------------------

def test_controller_guard_holds_on_stale_inputs_and_reinitialises_once_on_return():
    w = SAFETY.watchdog
    guard = ControllerGuard(w, NULL)
    first = guard.update(0.0)
    assert not first.act and "no sample yet" in first.reason
    for name in ControllerGuard.INPUTS:
        guard.feed(name, 0.0)
    start = guard.update(0.0)
    assert start.act and start.reinitialise and start.epoch == 1
    for k in range(1, 100):                          # state stops; the others keep coming
        now = k * DT
        guard.feed("estimate", now)
        guard.feed("trajectory", now)
        decision = guard.update(now)
        if not decision.act:
            break
    assert w.state_timeout < now <= w.state_timeout + DT + 1e-12
    limit_ms = round(w.state_timeout * 1e3)
    assert f"state: no fresh sample for {limit_ms + 1} ms (limit {limit_ms} ms)" in decision.reason
    assert guard.command(decision, [9.0, 9.0, 9.0]) == NULL
    for name in ControllerGuard.INPUTS:
        guard.feed(name, now + DT)
    back = guard.update(now + DT)
    assert back.act and back.reinitialise and back.epoch == 2
    again = guard.update(now + DT)
    assert again.act and not again.reinitialise and again.epoch == 2
    held = guard.update(now + DT, "supply low")
    assert not held.act and held.reason == "supply low" and guard.holds == 2


def test_restarted_controller_with_a_later_initial_epoch_is_accepted_by_the_gate():
    gate = ValveCommandGate(CFG, SAFETY.watchdog.command_timeout)
    assert gate.receive(0.0, [6.0, 6.0, 6.0], 0.0, epoch=5)
    assert gate.output(0.0) == [6.0, 6.0, 6.0]
    assert gate.output(0.03) == NULL                     # silent for 30 ms > 20 ms
    assert gate.receive(0.031, [6.0, 6.0, 6.0], 0.031, epoch=5)
    assert gate.output(0.031) == NULL                    # same epoch: not re-initialised
    assert gate.receive(0.032, [6.0, 6.0, 6.0], 0.032, epoch=6)
    assert gate.output(0.032) == [6.0, 6.0, 6.0]


@pytest.mark.parametrize("voltages, stamp, names, field", [
    ([6.0, math.nan, 6.0], 1.0, None, "valve_voltages.effort[1]"),
    ([6.0, 6.0, 10.5], 1.0, None, "valve_voltages.effort[2]"),
    ([6.0, 6.0], 1.0, None, "valve_voltages.effort"),
    (None, 1.0, None, "valve_voltages.effort"),
    (["6", "x", 6.0], 1.0, None, "valve_voltages"),
    ([6.0, 6.0, 6.0], 0.5, None, "valve_voltages.header.stamp"),
    ([6.0, 6.0, 6.0], 1.0, ["valve_1", "valve_9", "valve_3"], "valve_voltages.name"),
])
def test_gate_refuses_bad_commands_and_keeps_the_valid_one(voltages, stamp, names, field):
    gate = ValveCommandGate(CFG, SAFETY.watchdog.command_timeout)
    assert gate.receive(0.9, [4.0, 5.0, 6.0], 0.9, epoch=1)
    assert not gate.receive(1.0, voltages, stamp, epoch=1, names=names)
    assert list(gate.rejections.counts) == [field]
    assert gate.output(0.905) == [4.0, 5.0, 6.0]
    health = gate.health(0.905)
    assert health["rejected"] == "1" and all(isinstance(v, str) for v in health.values())


# ---- rejoin ------------------------------------------------------------------------------------

def test_rejoin_starts_at_rest_where_the_rods_stopped_and_ends_on_the_trajectory():
    from rps3.trajectory import JointReference
    rejoin = RejoinReference(0.5, 0.03)
    hold = np.array([0.01, -0.02, 0.0])

    def ref(t):   # a trajectory moving at 0.1 m/s on every rod
        p = 0.1 * t * np.ones(3)
        return JointReference(int(t / DT), t, np.zeros(3), np.zeros(3), np.zeros(3), p,
                              0.1 * np.ones(3), np.zeros(3), np.zeros(3))

    rejoin.start(1.0, ref(1.0), hold)
    first = rejoin.apply(ref(1.0), 1.0)
    assert np.allclose(first.position, hold) and np.allclose(first.velocity, 0.0)
    assert np.allclose(first.acceleration, 0.0) and np.allclose(first.jerk, 0.0)
    times = np.arange(1.0, 1.5, DT)
    positions = np.array([rejoin.apply(ref(t), t).position for t in times])
    velocities = np.array([rejoin.apply(ref(t), t).velocity for t in times])
    # the blended velocity is the derivative of the blended position (no hidden step)
    assert np.allclose(np.gradient(positions, DT, axis=0)[1:-1], velocities[1:-1], atol=1e-4)
    assert np.abs(np.diff(velocities, axis=0)).max() < 0.5 * DT * 100    # bounded acceleration
    last = rejoin.apply(ref(1.5), 1.5)
    assert np.allclose(last.position, ref(1.5).position) and not rejoin.active


def test_health_summaries_are_plain_string_dicts():
    monitor = MeasurementMonitor(SAFETY, CFG)
    monitor.check(healthy())
    monitor.check(dataclasses.replace(healthy(0.001), rod_position=np.zeros(2)))
    guard = ControllerGuard(SAFETY.watchdog, NULL)
    gate = ValveCommandGate(CFG, SAFETY.watchdog.command_timeout)
    for health in (monitor.health(), guard.health(0.0), gate.health(0.0),
                   valve_guard_health(gate.guard, 0.0), rejection_health(monitor.rejections)):
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in health.items())
        assert health["level"] in ("OK", "WARN", "ERROR") and health["message"]
    assert monitor.health()["rejected.rod_position"] == "1"
    assert set(f"trips.{c}" for c in CAUSES) <= set(monitor.health())


def test_estop_holds_null_until_reset_and_a_reinitialised_controller():
    gate = ValveCommandGate(CFG, SAFETY.watchdog.command_timeout)
    assert gate.receive(0.0, [7.0, 7.0, 7.0], 0.0, epoch=1)
    assert gate.output(0.0) == [7.0, 7.0, 7.0]
    gate.guard.trigger_estop("operator")
    gate.receive(0.001, [7.0, 7.0, 7.0], 0.001, epoch=1)
    assert gate.output(0.001) == NULL and gate.health(0.001)["level"] == "ERROR"
    gate.guard.reset_estop()
    gate.receive(0.002, [7.0, 7.0, 7.0], 0.002, epoch=1)
    assert gate.output(0.002) == NULL                   # reset alone is not enough
    gate.receive(0.003, [7.0, 7.0, 7.0], 0.003, epoch=2)
    assert gate.output(0.003) == [7.0, 7.0, 7.0]


def test_restarted_guard_reinitialises_with_a_higher_epoch():
    guard = ControllerGuard(SAFETY.watchdog, NULL)
    for name in ControllerGuard.INPUTS:
        guard.feed(name, 0.0)
    assert guard.update(0.0).epoch == 1
    guard.restart()
    decision = guard.update(0.0)
    assert decision.reinitialise and decision.epoch == 2


def test_estimator_and_loop_health_for_diagnostics():
    from rps3.supervisor import LoopTiming, estimator_health
    healthy_est = {"covariance_max_eigenvalue": np.array([1.0, 2.0, 3.0]), "excitation": np.array([0.5, 0.4, 0.3]),
                   "rate_limited": np.zeros(3, bool), "projection_active": np.zeros(3, bool),
                   "covariance_bounded": np.zeros(3, bool), "pressure_rate_limited": np.zeros(3, bool),
                   "rejected_updates": 0, "updates": 10}
    out = estimator_health(healthy_est)
    assert out["level"] == "OK" and out["excitation"] == "0.5 0.4 0.3" and out["rate_limited"] == "0 0 0"
    assert estimator_health({**healthy_est, "rejected_updates": 2})["level"] == "WARN"
    assert estimator_health({**healthy_est, "excitation": np.array([math.inf, 0, 0])})["level"] == "ERROR"
    timing = LoopTiming(0.001)
    for t in (0.0, 0.001, 0.002, 0.0045, 0.0055):
        timing.tick(t)
    health = timing.health()
    assert health["overruns"] == "1" and health["worst_period"] == "2.500 ms" and health["level"] == "WARN"
    assert all(isinstance(v, str) for v in health.values())


def test_host_stalls_explain_a_watchdog_trip_only_when_long_and_recent():
    from rps3.supervisor import HostStalls
    stalls = HostStalls(threshold=1e-3)
    stalls.note(0.5e-3, 1.000)            # on time: not a stall
    stalls.note(4e-3, 1.010)              # a short stall: takes a fifth of a 20 ms watchdog
    assert stalls.count == 1 and stalls.explaining(1.012, 0.020) is None
    stalls.note(15e-3, 1.100)             # most of the watchdog's window
    assert stalls.explaining(1.110, 0.020) == pytest.approx(15e-3)
    assert stalls.explaining(1.200, 0.020) is None          # long over before this trip
    assert stalls.count == 2 and stalls.longest == pytest.approx(15e-3)


def test_an_estimate_outside_b_theta_is_named_with_its_bounds():
    from rps3.config.estimation import load_estimation_config
    from rps3.supervisor import outside_bounds
    estimation = load_estimation_config()
    bounds, box = estimation.bounds, estimation.load_adaptation
    inside = np.array([[0.5 * (bounds.viscous_min + bounds.viscous_max),
                        0.5 * (bounds.coulomb_min + bounds.coulomb_max),
                        0.5 * (bounds.load_min + bounds.load_max)]] * 3)
    no_load = np.zeros(4)
    assert outside_bounds(inside, np.zeros(3), no_load, estimation) == ""
    absurd = inside.copy()
    absurd[1, 2] = 1e12                       # finite: a finiteness check lets it through
    assert outside_bounds(absurd, np.zeros(3), no_load, estimation).startswith(
        "estimates: theta3_2 = 1e+12 outside B_theta")
    assert "theta_b_3" in outside_bounds(inside, np.array([0.0, 0.0, bounds.pressure_max + 1.0]),
                                         no_load, estimation)
    # a load deviation no model in the box can have: more than the heaviest load the board carries
    heavy = np.array([box.mass_max + 1.0, 0.0, 0.0, 0.0])
    assert outside_bounds(inside, np.zeros(3), heavy, estimation).startswith("estimates: load_mass = ")
    assert outside_bounds(inside, np.zeros(3), np.array([-box.mass_max, 0.0, 0.0, 0.0]),
                          estimation) == ""


def test_a_real_time_step_after_skipped_samples_judges_the_newest_one_received():
    """The supervised step (rps3.loop.SupervisedControllerStep) 1.5 state timeouts after its last
    step: when samples came in between (the controller was late and skipped them to act on the
    newest) it acts at once under the same epoch; when none came (the sensor stream stopped) it
    holds null on the state watchdog and re-initialises under a new epoch at the next sample."""
    from rps3.experiment import Settings, trajectory_for
    from rps3.config.scenario import load_scenario
    from rps3.loop import ControllerStep, SupervisedControllerStep
    settings, safety = Settings.default(), load_safety_config()
    dt = settings.platform.simulation.control_period
    late_k = 9 + int(round(1.5 * safety.watchdog.state_timeout / dt))
    trajectory = trajectory_for(settings, load_scenario("compound").trajectory, 1.0)
    m = Plant(settings.platform, "50kg", seed=1).reset(trajectory.posture[0])

    def step_at(step, k, **kwargs):
        return step.update(k, dataclasses.replace(m, time=k * dt), None, trajectory_time=k * dt, **kwargs)
    outcomes = {}
    for skipped in (True, False):
        step = SupervisedControllerStep(ControllerStep("PID", settings, trajectory), safety)
        for k in range(10):
            first = step_at(step, k)
        assert first.decision.act
        late = step_at(step, late_k, received_before=(late_k - 1) * dt if skipped else None)
        outcomes[skipped] = (first.decision.epoch, late, step_at(step, late_k + 1))
    epoch, late, after = outcomes[True]
    assert late.decision.act and late.decision.epoch == epoch and after.decision.epoch == epoch
    epoch, late, after = outcomes[False]
    assert not late.decision.act and "state" in late.decision.reason
    assert late.voltages == [settings.platform.valve.null_voltage] * 3
    assert after.decision.act and after.decision.reinitialise and after.decision.epoch == epoch + 1
