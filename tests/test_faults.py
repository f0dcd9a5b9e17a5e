"""Faults injected from a scenario change the plant's physics or its sensors as stated."""
import pytest

from rps3.config import ConfigError, load_platform_config
from rps3.faults import FaultInjector, load_fault_scenario
from rps3.plant import Plant

CFG = load_platform_config()
NULL = list(CFG.valve_plant.null_voltage)


def run(faults, seconds, command=None):
    plant = Plant(CFG, "50kg", seed=1)
    injector = FaultInjector(plant, load_fault_scenario(data={"faults": faults}), CFG)
    seen = []
    for _ in range(int(round(seconds / CFG.simulation.control_period))):
        injector.before_step(plant.time)
        measurement = injector.corrupt(plant.step(command or NULL))
        seen.append(measurement)
    return plant, injector, seen


def test_scenario_entries_are_validated():
    with pytest.raises(ConfigError, match=r"faults\[0\]\.kind = 'meteor'"):
        load_fault_scenario(data={"faults": [{"kind": "meteor"}]})
    with pytest.raises(ConfigError, match=r"faults\[0\]\.end = 1 s: must be > start = 2 s"):
        load_fault_scenario(data={"faults": [{"kind": "stuck_valve", "start": 2.0, "end": 1.0}]})
    with pytest.raises(ConfigError, match=r"faults\[0\]\.pressure: unit 'm'"):
        load_fault_scenario(data={"faults": [{"kind": "supply_drop", "pressure": "3 m"}]})


def test_supply_drop_lowers_the_supply_and_recovers():
    faults = [{"kind": "supply_drop", "start": 0.05, "end": 0.15, "pressure": "3 bar"}]
    plant, injector, seen = run(faults, 0.2)
    assert seen[100].supply_pressure == pytest.approx(3e5, abs=2e3)
    assert seen[-1].supply_pressure == pytest.approx(CFG.air.supply_pressure, abs=2e3)
    assert [entry[1] for entry in injector.log] == ["supply_drop on", "supply_drop off"]


def test_leaking_chamber_loses_pressure_at_valve_null():
    faults = [{"kind": "chamber_leak", "start": 0.0, "cylinder": 1, "chamber": "a", "area": "2 mm^2"}]
    plant, _, seen = run(faults, 0.3)
    healthy = Plant(CFG, "50kg", seed=1)
    for _ in range(300):
        healthy.step(NULL)
    assert plant.ground_truth().pressure_a[1] < healthy.ground_truth().pressure_a[1] - 2e4


def test_stuck_valve_spool_does_not_follow_its_command():
    faults = [{"kind": "stuck_valve", "start": 0.0, "valve": 2}]
    plant, _, _ = run(faults, 0.05, command=[9.0, 9.0, 9.0])
    spool = plant.ground_truth().spool_position
    assert spool[2] == pytest.approx(NULL[2], abs=1e-9)
    assert spool[0] > 8.5


def test_sensor_faults_freeze_drop_out_and_saturate():
    faults = [{"kind": "position_freeze", "start": 0.01, "end": 0.05, "leg": 0},
              {"kind": "position_dropout", "start": 0.06, "end": 0.07},
              {"kind": "pressure_saturation", "start": 0.08, "cylinder": 0, "chamber": "b"}]
    _, _, seen = run(faults, 0.1, command=[7.0, 5.0, 5.0])
    frozen = [m.rod_position[0] for m in seen[10:49]]
    assert max(frozen) == min(frozen)
    assert seen[55].rod_position[0] > frozen[0] + 1e-4      # leg 0 moves again after the freeze
    assert all(m is None for m in seen[60:69])
    assert seen[90].pressure_b[0] == CFG.sensors.pressure_range


def test_added_load_raises_the_pressure_needed_to_hold_the_board():
    faults = [{"kind": "load_added", "start": 0.0, "load": "20kg"}]
    plant, _, _ = run(faults, 0.001)
    assert plant.true_parameters()["mass"] == pytest.approx(
        CFG.board.mass + CFG.load("50kg").mass + CFG.load("20kg").mass)


def test_node_kill_silences_only_its_node_over_its_interval():
    faults = load_fault_scenario(data={"faults": [
        {"kind": "node_kill", "start": 0.01, "end": 0.02, "node": "estimator"}]})
    injector = FaultInjector(Plant(CFG, "50kg", seed=1), faults, CFG)
    assert not injector.silenced("estimator", 0.009)
    assert injector.silenced("estimator", 0.01) and injector.silenced("estimator", 0.0199)
    assert not injector.silenced("estimator", 0.02)
    assert not injector.silenced("controller", 0.015)
    with pytest.raises(ConfigError, match=r"faults\[0\]\.node = 'planner'"):
        load_fault_scenario(data={"faults": [{"kind": "node_kill", "node": "planner"}]})
