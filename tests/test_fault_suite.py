"""The fault-and-bad-input suite: every scenario keeps the promise its file states.

The expectations (safe-state time bounds, resumption, riding a fault out) are read from
config/faults/*.yaml, where each is derived from the configuration and the physics; the suite's
printed summary is the issue's "faults injected and survived, bad inputs tried and none reaching a
valve, worst time to safe state" (run with -s to see it).
"""
import dataclasses

import pytest

from rps3.config.safety import load_safety_config
from rps3.config.schema import ConfigError
from rps3.fault_suite import (available_fault_scenarios, build_context, load_fault_file,
                              load_suite_config, resolve_bound, run_fault_scenario, run_fault_suite)

ISSUE_FAULTS = {"supply_drop", "chamber_leak", "stuck_valve", "position_freeze", "position_dropout",
                "pressure_saturation", "load_added"}


@pytest.fixture(scope="module")
def context():
    return build_context()


@pytest.fixture(scope="module")
def report(context):
    result = run_fault_suite(context=context)
    print("\n" + result.summary())
    return result


def test_every_fault_of_the_issue_has_a_scenario():
    assert ISSUE_FAULTS <= set(available_fault_scenarios())


def test_every_scenario_keeps_its_stated_expectation(report):
    failed = {s.name: s.failures for s in report.scenarios if not s.survived}
    assert not failed, report.summary()
    assert len(report.scenarios) == len(available_fault_scenarios())


def test_safe_state_times_are_within_their_derived_bounds(report):
    for outcome in report.scenarios:
        expect = load_fault_file(outcome.name).expect
        if expect.safe_state:
            assert outcome.safe_time is not None and outcome.safe_time <= outcome.safe_bound + 1e-9, outcome
        else:
            assert outcome.safe_time is None, outcome
        assert outcome.finite, outcome.name
        assert outcome.max_end_stop_speed <= load_suite_config().end_stop_speed, outcome.name


def test_tracking_resumes_where_the_cause_goes_away(report):
    by_name = {s.name: s for s in report.scenarios}
    for name in ("position_dropout", "supply_drop", "pressure_saturation", "controller_kill",
                 "estimator_kill", "trajectory_kill"):
        outcome = by_name[name]
        assert outcome.resume_time is not None and outcome.resume_time <= outcome.resume_bound + 1e-9, outcome
    limit = load_safety_config().monitor.tracking_error_limit
    for name in ("load_added", "chamber_leak", "position_dropout"):
        assert by_name[name].final_rod_error < limit, by_name[name]


def test_no_bad_input_reaches_a_valve(report):
    bad = report.bad_inputs
    assert bad.tried > 1000 and bad.rejected == bad.tried
    assert bad.reached_valve == 0, bad.accepted[:5]
    assert {"valve command", "measurement", "estimator", "workspace", "trajectory"} <= set(bad.by_validator)


def test_summary_names_the_figures_the_issue_asks_for(report):
    text = report.summary()
    for phrase in ("faults injected", "survived", "bad inputs tried", "reaching a valve 0",
                   "worst time to safe state", "SIGKILL recorder"):
        assert phrase in text
    assert report.passed


def test_a_monitor_blind_to_the_supply_drop_fails_the_scenario(context):
    """The suite can fail: with supply_min below the drop's 3 bar only the (latching) tracking-error
    limit catches the sagging platform - later than the stated bound, and without resuming."""
    safety = load_safety_config(overrides={"monitor": {"supply_min": "2 bar"}})
    outcome = run_fault_scenario(load_fault_file("supply_drop"), dataclasses.replace(context, safety=safety))
    assert not outcome.survived
    assert outcome.safe_time > outcome.safe_bound
    assert any("tracking did not resume" in f for f in outcome.failures)
    assert any("from its reference" in r for r in outcome.reasons)


def test_a_spool_stuck_open_is_brought_to_rest_by_the_supply_shut_off(report, context):
    """Issue 13, supply shut-off: no voltage closes valve 2's spool stuck at 5.9 V. The tracking
    latch holds every valve at null, the shut-off closes once a rod still moves at null, and the
    platform comes to rest within the stated bound without a rod faster than the end stops take.
    Without the shut-off (a motion_at_null no rod reaches) the stuck rod is driven into its end stop
    at the valve's flow, several times faster, and the scenario fails."""
    outcome = next(s for s in report.scenarios if s.name == "stuck_open_valve")
    safety = load_safety_config()
    assert outcome.survived, outcome.failures
    assert outcome.safe_time < outcome.shutoff_time <= outcome.safe_time + safety.shutoff.settle_time + 0.1
    assert outcome.rest_time <= outcome.rest_bound
    assert outcome.speed_after_shutoff <= load_suite_config().end_stop_speed
    blind = load_safety_config(overrides={"shutoff": {"motion_at_null": "10 m/s"}})
    without = run_fault_scenario(load_fault_file("stuck_open_valve"), dataclasses.replace(context, safety=blind))
    assert any("never closed" in f for f in without.failures)
    assert without.max_end_stop_speed > 3 * outcome.max_end_stop_speed, (without.max_end_stop_speed,
                                                                          outcome.max_end_stop_speed)


def test_a_longer_watchdog_moves_the_bound_with_it(context):
    """Bounds come from the configuration: with a 30 ms command timeout (a dropped measurement is
    answered by no command, so the plant side's ValveGuard holds) the hold comes at 30-31 ms, not 21."""
    safety = load_safety_config(overrides={"watchdog": {"command_timeout": "30 ms"}})
    outcome = run_fault_scenario(load_fault_file("position_dropout"), dataclasses.replace(context, safety=safety))
    assert outcome.survived, outcome.failures
    assert outcome.safe_bound == pytest.approx(0.031)
    assert 0.029 <= outcome.safe_time <= 0.031 + 1e-9


def test_bounds_and_scenario_files_are_validated(tmp_path):
    safety = load_safety_config()
    assert resolve_bound(["watchdog.state_timeout", "period", "5 ms"], safety, 0.001) == \
        pytest.approx(safety.watchdog.state_timeout + 0.006)
    with pytest.raises(ConfigError, match=r"not a time in safety.yaml"):
        resolve_bound(["monitor.supply_min"], safety, 0.001)
    with pytest.raises(ConfigError, match=r"unit 'm'"):
        resolve_bound(["3 m"], safety, 0.001)
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: 4 s\nfaults: [{kind: supply_drop, start: 1.0}]\nexpect: {safe_state: true}\n")
    with pytest.raises(ConfigError, match=r"bad.expect.safe_within: required"):
        load_fault_file(bad)
    bad.write_text("duration: 4 s\nfaults: [{kind: node_kill, start: 1.0, node: recorder}]\n"
                   "expect: {safe_state: false}\n")
    with pytest.raises(ConfigError, match=r"only the ROS graph can kill it"):
        load_fault_file(bad)


def test_recorder_stopped_dead_loses_at_most_one_chunk_and_stays_readable(report):
    """What SIGKILL leaves of the recorder's bag (the bytes on disk), repaired: every message up to
    the last chunk that reached the disk is readable; the loss is bounded by one chunk + io buffer."""
    rec = report.recorder
    assert rec.readable and 0 < rec.recovered < rec.written
    assert rec.lost_bytes <= rec.lost_bytes_bound
    assert rec.seconds_lost <= 1.0        # issue 5: "loses at most about one second"
