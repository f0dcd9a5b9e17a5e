"""The plant's computational delay (simulation.command_delay) and its own copies of told constants
(plant_truth), against physics: a delay is a pure time shift of the valve input, zero delay is the
undelayed kernel bit for bit, and the plant's static equilibrium follows its own areas, volumes and
supply (issue 15)."""
import numpy as np
import pytest

from rps3 import _plant_kernel as kern
from rps3.config.platform import load_platform_config
from rps3.config.schema import ConfigError
from rps3.plant import Plant

CFG = load_platform_config()
NULL = np.asarray(CFG.valve_plant.null_voltage)


def _commands(n):
    """An open-loop valve input: a few volts of sine per valve about the null, unequal phases."""
    t = np.arange(n) * CFG.simulation.control_period
    return NULL + 1.5 * np.sin(2 * np.pi * 3.0 * t[:, None] + np.array([0.0, 2.0, 4.0]))


def _truth_run(platform, commands):
    plant = Plant(platform, "50kg", seed=1)
    states = []
    for u in commands:
        plant.step(u)
        states.append(plant.state.x.copy())
    return np.array(states)


def test_zero_delay_is_the_undelayed_kernel_bit_for_bit():
    """command_delay 0 integrates exactly as before issue 15: one held RK4 period per step."""
    commands = _commands(200)
    delayed_zero = _truth_run(load_platform_config(overrides={"simulation": {"command_delay": "0 ms"}}),
                              commands)
    plant = Plant(CFG, "50kg", seed=1)
    w, st = plant._work, plant.state
    reference = []
    for u in commands:     # the pre-issue-15 step: kern.advance over all substeps with u held
        kern.advance(st.x, np.array(u, float), plant.model.constants, st.environment,
                     plant.model.substeps, w.stages, w.rot, w.arm, w.direction, w.legs, w.kkt)
        reference.append(st.x.copy())
    np.testing.assert_array_equal(delayed_zero, np.array(reference))


def test_a_whole_period_delay_shifts_the_response_by_those_periods():
    """Two periods of delay = the undelayed plant fed the same commands two periods later (the
    valves hold their null before the first command arrives)."""
    commands = _commands(300)
    delayed = _truth_run(load_platform_config(overrides={"simulation": {"command_delay": "2 ms"}}),
                         commands)
    shifted = np.vstack([np.tile(NULL, (2, 1)), commands[:-2]])
    undelayed = _truth_run(CFG, shifted)
    np.testing.assert_array_equal(delayed, undelayed)
    # and the delay matters: the rods differ from the undelayed plant fed the unshifted commands
    plain = _truth_run(CFG, commands)
    assert np.max(np.abs(plain[:, kern.X_SPOOL] - delayed[:, kern.X_SPOOL])) > 0.05    # V of spool


def test_a_sub_period_delay_acts_on_the_substep_grid():
    """0.3 ms on a 1 ms period with 0.1 ms substeps: the same as a 0.1 ms-period undelayed plant
    fed null for three fine periods, then the command, step for step."""
    coarse = load_platform_config(overrides={"simulation": {"command_delay": "0.3 ms"}})
    fine = load_platform_config(overrides={"simulation": {"control_period": "0.1 ms", "substeps": 1}})
    step = NULL + np.array([2.0, -2.0, 1.0])
    delayed = Plant(coarse, "50kg", seed=1)
    reference = Plant(fine, "50kg", seed=1)
    for k in range(20):                       # 20 ms
        delayed.step(step)
        for j in range(10):
            reference.step(NULL if (k == 0 and j < 3) else step)
        np.testing.assert_allclose(delayed.state.x, reference.state.x, rtol=1e-9, atol=1e-12)
    # physics: the spool moves later than without delay
    plain = Plant(CFG, "50kg", seed=1)
    lagging = Plant(coarse, "50kg", seed=1)
    plain.step(step)
    lagging.step(step)
    assert abs(plain.state.spool_position[0] - NULL[0]) > abs(lagging.state.spool_position[0] - NULL[0]) > 0


@pytest.mark.parametrize("value, message", [
    ("0.25 ms", r"simulation\.command_delay = 0\.00025 s: must be a multiple of the 0\.0001 s substep"),
    ("30 ms", r"simulation\.command_delay = 0\.03 s: must be <= 0\.02 s"),
    ("-1 ms", r"simulation\.command_delay = -0\.001 s: must be >= 0 s"),
])
def test_a_bad_delay_is_refused_naming_the_field_and_the_limit(value, message):
    with pytest.raises(ConfigError, match=message):
        load_platform_config(overrides={"simulation": {"command_delay": value}})


def test_plant_truth_defaults_to_the_told_constants():
    assert CFG.plant_truth.cylinder_area_scale == 1.0 and CFG.plant_truth.sensor_noise_scale == 1.0
    model = Plant(CFG, "50kg").model
    assert model.bore_area == CFG.cylinder.bore_area and model.dead_volume == CFG.cylinder.dead_volume
    with pytest.raises(ConfigError, match=r"plant_truth\.dead_volume_scale = 20: must be <= 10"):
        load_platform_config(overrides={"plant_truth": {"dead_volume_scale": 20}})


def test_the_plant_holds_its_load_with_its_own_areas_volume_and_supply():
    """At reset the chambers carry the static leg forces through the plant's own (perturbed) areas,
    hold p V / (R T) of air in its own volumes, and centre on the balance pressure of its own supply;
    the controller's told cylinder section is untouched."""
    scales = {"cylinder_area_scale": 1.03, "dead_volume_scale": 1.4, "supply_pressure_scale": 6.2 / 7.0}
    platform = load_platform_config(overrides={"plant_truth": scales})
    assert platform.cylinder == CFG.cylinder and platform.air == CFG.air       # what is told
    plant = Plant(platform, "50kg")
    truth = plant.ground_truth()
    a_a = CFG.cylinder.bore_area * 1.03
    a_b = CFG.cylinder.annulus_area * 1.03
    p_atm = CFG.air.atmospheric_pressure
    force = truth.pressure_a * a_a - truth.pressure_b * a_b - p_atm * (a_a - a_b)
    np.testing.assert_allclose(force, plant.model.static_leg_forces(np.zeros(3)), rtol=1e-9)
    np.testing.assert_allclose(truth.cylinder_force, force, rtol=1e-9)
    half = plant.model.geometry.half_stroke
    volume_a = CFG.cylinder.dead_volume * 1.4 + a_a * (half + truth.rod_position)
    np.testing.assert_allclose(truth.mass_a, truth.pressure_a * volume_a
                               / (CFG.air.gas_constant * CFG.air.supply_temperature), rtol=1e-9)
    assert truth.supply_pressure == pytest.approx(6.2e5)
    nominal = Plant(CFG, "50kg").ground_truth()
    # mean chamber pressure follows the supply's balance pressure (lower supply, lower mean)
    assert np.mean(truth.pressure_a + truth.pressure_b) < np.mean(nominal.pressure_a + nominal.pressure_b)


def test_sensor_noise_scale_widens_the_readings_only():
    quiet = Plant(CFG, "50kg", seed=3)
    noisy = Plant(load_platform_config(overrides={"plant_truth": {"sensor_noise_scale": 3.0}}), "50kg", seed=3)
    spread = []
    for plant in (quiet, noisy):
        readings = np.array([plant.step(NULL).pressure_a for _ in range(600)])
        spread.append(np.std(np.diff(readings, axis=0)))
    assert spread[1] == pytest.approx(3 * spread[0], rel=0.15)
    np.testing.assert_array_equal(quiet.state.x, noisy.state.x)     # the physics is not touched


def test_a_load_step_adds_its_weight_at_its_time_and_reset_takes_it_back():
    """plant_truth.load_step_*: +50 kg on the carried load at 0.2 s. Before it the run is the
    unstepped plant's exactly; after it the body is 50 kg heavier and, valves at null, sinks below
    the unstepped board; reset restores the load before the step. Another named load is not stepped."""
    step = {"plant_truth": {"load_step_time": "0.2 s", "load_step_mass": "50 kg", "load_step_load": "50kg"}}
    stepped = Plant(load_platform_config(overrides=step), "50kg", seed=1)
    plain = Plant(CFG, "50kg", seed=1)
    for k in range(200):
        stepped.step(NULL)
        plain.step(NULL)
    np.testing.assert_array_equal(stepped.state.x, plain.state.x)
    assert stepped.true_parameters()["mass"] == plain.true_parameters()["mass"]
    for k in range(300):
        stepped.step(NULL)
        plain.step(NULL)
    assert stepped.true_parameters()["mass"] == pytest.approx(plain.true_parameters()["mass"] + 50.0)
    assert stepped.ground_truth().posture[2] < plain.ground_truth().posture[2] - 1e-4     # sinks
    stepped.reset()
    assert stepped.true_parameters()["mass"] == plain.true_parameters()["mass"]
    other = Plant(load_platform_config(overrides=step), "20kg", seed=1)
    for k in range(300):
        other.step(NULL)
    assert other.true_parameters()["mass"] == pytest.approx(CFG.board.mass + 20.0)
