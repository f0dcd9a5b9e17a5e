"""Safety core: rejected input never passes, the valve guard holds null until a clean restart."""
import math

import pytest

from rps3.safety import InputRejected, RejectionLog, StampGuard, ValveGuard, Watchdog, check_names, check_vector

NULL = [5.02, 5.02, 5.02]


@pytest.mark.parametrize("values, field, reason", [
    ([1.0, 2.0], "valve_voltage", "expected 3 values, got 2"),
    ([1.0, math.nan, 2.0], "valve_voltage[1]", "must be finite"),
    ([1.0, 2.0, math.inf], "valve_voltage[2]", "must be finite"),
    ([1.0, -0.1, 2.0], "valve_voltage[1]", "below the limit 0 V"),
    ([10.5, 2.0, 2.0], "valve_voltage[0]", "above the limit 10 V"),
    (None, "valve_voltage", "expected 3 values"),
])
def test_bad_vectors_are_rejected_with_field_and_limit(values, field, reason):
    with pytest.raises(InputRejected) as info:
        check_vector(values, "valve_voltage", 3, 0.0, 10.0, "V")
    assert info.value.field == field
    assert reason in str(info.value)


def test_good_vector_passes_unchanged():
    assert check_vector([0.0, 5.0, 10.0], "valve_voltage", 3, 0.0, 10.0) == [0.0, 5.0, 10.0]


def test_names_and_stamps():
    check_names(["leg1", "leg2", "leg3"], ["leg1", "leg2", "leg3"])
    with pytest.raises(InputRejected, match="unknown"):
        check_names(["leg1", "legX", "leg3"], ["leg1", "leg2", "leg3"])
    guard = StampGuard()
    guard.check(1.0)
    guard.check(1.0)
    with pytest.raises(InputRejected, match="goes backwards"):
        guard.check(0.999)


def test_rejection_log_counts_per_field():
    log = RejectionLog()
    for _ in range(3):
        log.record(InputRejected("a[0]", "x"))
    log.record(InputRejected("b", "y"))
    assert log.counts == {"a[0]": 3, "b": 1} and log.total == 4 and log.last_reason == "b: y"


def test_watchdog_trips_once_per_outage():
    dog = Watchdog(0.05)
    assert dog.expired(0.0)              # never fed
    dog.feed(0.0)
    assert not dog.expired(0.04)
    assert dog.expired(0.06) and dog.expired(0.07)
    dog.feed(0.08)
    assert not dog.expired(0.09)
    assert dog.trips == 2


def test_valve_guard_holds_null_until_commands_return_and_controller_reinitialises():
    guard = ValveGuard(NULL, timeout=0.02)
    cmd = [7.0, 3.0, 5.5]
    assert guard.output(0.0, cmd) == NULL                 # nothing received yet
    guard.accept(0.001, controller_epoch=0)
    assert guard.output(0.001, cmd) == cmd
    # Outage: commands stop for longer than the timeout.
    assert guard.output(0.030, cmd) == NULL and guard.safe
    assert "no valid command" in guard.reason
    # Commands come back from the same (stale) controller epoch: still null.
    guard.accept(0.031, controller_epoch=0)
    assert guard.output(0.031, cmd) == NULL
    # The controller re-initialised (new epoch): resume.
    guard.accept(0.032, controller_epoch=1)
    assert guard.output(0.032, cmd) == cmd


def test_estop_latches_until_reset():
    guard = ValveGuard(NULL, timeout=0.02)
    guard.accept(0.0, 0)
    guard.trigger_estop("operator")
    for t in (0.001, 0.002, 0.003):
        guard.accept(t, 0)
        assert guard.output(t, [9.0, 9.0, 9.0]) == NULL
    guard.reset_estop()
    guard.accept(0.004, 1)
    assert guard.output(0.004, [9.0, 9.0, 9.0]) == [9.0, 9.0, 9.0]


def _shutoff():
    from rps3.config.safety import load_safety_config
    from rps3.safety import SupplyShutoff
    return SupplyShutoff(load_safety_config().shutoff, NULL_V, 0.001), load_safety_config().shutoff


NULL_V = 5.02


def _drive(shutoff, rod_speed, seconds, start=0.0, output=(NULL_V,) * 3, x0=0.0):
    """Feed ``seconds`` of 1 kHz samples with rod 1 moving at ``rod_speed(t)`` m/s; the first time
    the shut-off says closed (None: never)."""
    x = x0
    for k in range(int(round(seconds * 1000))):
        t = start + k * 0.001
        x += rod_speed(t) * 0.001
        if shutoff.update(t, output, (x, 0.0, 0.0), estop=False):
            return t
    return None


def test_supply_shut_off_closes_on_an_estop_and_stays_closed_until_reset():
    shutoff, _ = _shutoff()
    assert not shutoff.update(0.0, (NULL_V,) * 3, (0.0,) * 3, estop=False)
    assert shutoff.update(0.001, (NULL_V,) * 3, (0.0,) * 3, estop=True) and shutoff.reason == "e-stop"
    assert shutoff.update(0.002, (NULL_V,) * 3, (0.0,) * 3, estop=False)      # latched
    shutoff.reset()
    assert not shutoff.update(0.003, (NULL_V,) * 3, (0.0,) * 3, estop=False)
    assert shutoff.closures == 1


def test_supply_shut_off_closes_on_a_rod_that_drifts_at_null_and_only_then():
    """A steady 60 mm/s drift with every valve at null closes it after settle_time (the drift
    lasted drift_time by then); the same drift under a controller's commands, a 1 mm/s leakage
    creep, and a 60 mm/s bounce turning every 0.1 s (a pneumatic rebound) never do."""
    shutoff, cfg = _shutoff()
    closed = _drive(shutoff, lambda t: 0.06, 2.0)
    assert closed == pytest.approx(cfg.settle_time, abs=0.002)
    assert "rod 1 drifts" in shutoff.reason and "a valve does not close" in shutoff.reason
    shutoff, _ = _shutoff()
    assert _drive(shutoff, lambda t: 0.06, 2.0, output=(6.0, NULL_V, NULL_V)) is None
    shutoff, _ = _shutoff()
    assert _drive(shutoff, lambda t: 0.001, 5.0) is None
    shutoff, _ = _shutoff()
    assert _drive(shutoff, lambda t: 0.06 * (1 if int(t / 0.1) % 2 == 0 else -1), 5.0) is None
    # a drift that starts late in the hold counts from when its speed over speed_window passes
    # motion_at_null (a third of the window into a 30 mm/s drift), then drift_time
    shutoff, cfg = _shutoff()
    closed = _drive(shutoff, lambda t: 0.0 if t < 1.0 else -0.03, 3.0)
    passes = cfg.motion_at_null / 0.03 * cfg.speed_window
    assert closed == pytest.approx(1.0 + passes + cfg.drift_time, abs=0.002)
