"""The simulated plant against physics: conservation laws, statics, constraints, Eq. (2), sensors.

Every expected value here is computed from configuration and first principles in the test itself
(kinematics module, ideal-gas energy, Newton's laws), not read back from the plant's internals.
"""
import numpy as np
import pytest

from rps3.config.platform import load_platform_config
from rps3.config.pid import load_pid_config
from rps3.control.pid import JointPID
from rps3.kinematics import (WorkspaceError, force_jacobian, inverse_kinematics, parasitic_motion,
                             rotation_matrix, twist_jacobian)
from rps3.plant import Plant
from rps3.sensors import Sensors

CFG = load_platform_config()
CYL, AIR, GRAVITY = CFG.cylinder, CFG.air, CFG.simulation.gravity
HALF = CYL.stroke / 2
NULL_TRUE = np.asarray(CFG.valve_plant.null_voltage)

# Closed, adiabatic, frictionless: valves leak-free, no heat exchange, no friction at all.
CONSERVATIVE = {
    "valve_plant": {"leakage_area": 0.0},
    "air": {"heat_transfer_coefficient": 0.0},
    "friction_plant": {"model": "stribeck", "coulomb": [0.0] * 3, "static": [0.0] * 3,
                       "viscous": [0.0] * 3},
}


def chamber_volumes(rods):
    return (CYL.dead_volume + CYL.bore_area * (HALF + rods),
            CYL.dead_volume + CYL.annulus_area * (HALF - rods))


def body_mass_properties(load):
    """Board (Table 2) + load as a point mass with radii of gyration, about O_B, board frame."""
    b = CFG.board
    i11, i12, i13, i22, i23, i33 = b.inertia
    inertia = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
    c = np.array(load.com_offset)
    k = np.array(load.radius_of_gyration)
    inertia = inertia + load.mass * (np.diag(k ** 2) + (c @ c) * np.eye(3) - np.outer(c, c))
    return b.mass + load.mass, np.array(b.first_moment) + load.mass * c, inertia


def total_energy(plant, load):
    """Kinetic (board + load + rods) + gravity (board + load + rods at B_i) + gas internal energy
    p V / (gamma - 1) + the atmosphere's work on the rod side, p_atm (A_a - A_b) l."""
    truth = plant.ground_truth()
    geom = plant.model.geometry
    mass, first_moment, inertia = body_mass_properties(load)
    rot = rotation_matrix(*truth.pose[3:])
    position, v, w = truth.pose[:3], truth.twist[:3], truth.twist[3:]
    s = rot @ first_moment
    kinetic = 0.5 * mass * v @ v + v @ np.cross(w, s) + 0.5 * w @ (rot @ inertia @ rot.T) @ w
    kinetic += 0.5 * CYL.moving_mass * np.sum(truth.rod_velocity ** 2)
    joints = position + geom.platform_joints @ rot.T
    potential = GRAVITY * (mass * position[2] + s[2]) + CYL.moving_mass * GRAVITY * joints[:, 2].sum()
    vol_a, vol_b = chamber_volumes(truth.rod_position)
    gas = np.sum(truth.pressure_a * vol_a + truth.pressure_b * vol_b) / (AIR.heat_capacity_ratio - 1)
    atmosphere = AIR.atmospheric_pressure * (CYL.bore_area - CYL.annulus_area) * truth.rod_position.sum()
    return kinetic + potential + gas + atmosphere, kinetic


def launch(plant, posture, posture_rate):
    """Give the board a velocity consistent with the constraints (twist Jacobian of Eq. 2)."""
    twist = twist_jacobian(plant.model.geometry, posture) @ np.asarray(posture_rate)
    plant.state.velocity[:] = twist[:3]
    plant.state.angular_velocity[:] = twist[3:]
    plant._evaluate()


def test_closed_chamber_keeps_its_mass_and_follows_p_v_gamma():
    plant = Plant(load_platform_config(overrides=CONSERVATIVE), "50kg", seed=0)
    posture = np.array([0.05, -0.04, 0.01])
    plant.reset(posture)
    launch(plant, posture, [0.4, -0.3, 0.05])
    start = plant.ground_truth()
    gamma = AIR.heat_capacity_ratio
    vol_a, vol_b = chamber_volumes(start.rod_position)
    invariant_a, invariant_b = start.pressure_a * vol_a ** gamma, start.pressure_b * vol_b ** gamma
    swing = np.zeros(3)
    for _ in range(300):
        plant.step(NULL_TRUE)
        truth = plant.ground_truth()
        assert np.array_equal(truth.mass_a, start.mass_a) and np.array_equal(truth.mass_b, start.mass_b)
        vol_a, vol_b = chamber_volumes(truth.rod_position)
        np.testing.assert_allclose(truth.pressure_a * vol_a ** gamma, invariant_a, rtol=1e-9)
        np.testing.assert_allclose(truth.pressure_b * vol_b ** gamma, invariant_b, rtol=1e-9)
        swing = np.maximum(swing, np.abs(truth.pressure_a - start.pressure_a))
    assert np.all(swing > 1e3)   # the chambers were really compressed and expanded


def test_energy_of_a_closed_frictionless_platform_is_conserved():
    """Gas springs + gravity + rods: no work crosses the boundary, so the total energy is constant."""
    load = CFG.load("75kg")
    plant = Plant(load_platform_config(overrides=CONSERVATIVE), load, seed=0)
    posture = np.array([-0.06, 0.08, -0.02])
    plant.reset(posture)
    launch(plant, posture, [0.6, 0.5, -0.08])
    energy0, kinetic0 = total_energy(plant, load)
    drift, kinetic_min = 0.0, kinetic0
    for _ in range(200):
        plant.step(NULL_TRUE)
        energy, kinetic = total_energy(plant, load)
        drift = max(drift, abs(energy - energy0))
        kinetic_min = min(kinetic_min, kinetic)
        assert np.all(np.abs(plant.ground_truth().end_stop_force) == 0.0)
    assert kinetic0 > 0.1 and kinetic_min < 0.5 * kinetic0   # energy really changed form
    assert drift < 1e-8 * kinetic0   # RK4 at 0.1 ms: ~1e-12 here; a missing rod inertia: 3e-2


def test_static_equilibrium_under_load_carries_the_weight_through_the_force_jacobian():
    """At rest under a holding PID, leg forces + constraint forces balance gravity (Newton, statics)."""
    load = CFG.load("75kg")
    plant = Plant(CFG, load, seed=2)
    geom = plant.model.geometry
    target = np.array([0.08, -0.06, 0.02])
    rods_d = inverse_kinematics(geom, target)
    pid = JointPID(load_pid_config(), CFG.valve.null_voltage).reset()
    measurement = plant.measure()
    for _ in range(5000):
        measurement = plant.step(pid.step(measurement.rod_position, rods_d, np.zeros(3), 1e-3))
    truth = plant.ground_truth()
    assert np.max(np.abs(truth.rod_velocity)) < 2e-4
    np.testing.assert_allclose(truth.rod_position, rods_d, atol=2e-4)

    legs = truth.cylinder_force - truth.friction_force + truth.end_stop_force
    posture = truth.posture
    wrench = force_jacobian(geom, posture) @ legs
    mass, first_moment, _ = body_mass_properties(load)
    rot = rotation_matrix(*truth.pose[3:])
    g = np.array([0.0, 0.0, -GRAVITY])
    arms = geom.platform_joints @ rot.T
    weight = np.concatenate([(mass + 3 * CYL.moving_mass) * g,
                             np.cross(rot @ first_moment, g) + CYL.moving_mass * np.cross(arms, g).sum(0)])
    total_weight = (mass + 3 * CYL.moving_mass) * GRAVITY
    # the revolute joints react only along u_i (horizontal): the vertical force is the legs' alone
    assert wrench[2] == pytest.approx(total_weight, rel=2e-3)
    constraint = np.vstack([geom.revolute_axes.T, np.cross(arms, geom.revolute_axes).T])
    reaction, *_ = np.linalg.lstsq(constraint, -(wrench + weight), rcond=None)
    residual = wrench + weight + constraint @ reaction
    assert np.max(np.abs(residual[:3])) < 2e-3 * total_weight
    assert np.max(np.abs(residual[3:])) < 2e-3 * total_weight * geom.platform_radius


def test_leg_plane_constraints_hold_and_the_true_pose_obeys_eq2_during_motion():
    plant = Plant(CFG, "20kg", seed=0)
    r_b = CFG.geometry.platform_radius
    worst_plane, worst_eq2, tilt = 0.0, 0.0, 0.0
    for k in range(1500):
        t = plant.time
        u = NULL_TRUE + np.array([1.6 * np.sin(2 * np.pi * 1.1 * t), 1.6 * np.sin(2 * np.pi * 0.8 * t + 1),
                                  1.4 * np.sin(2 * np.pi * 0.6 * t + 2)])
        plant.step(np.clip(u, 0.0, 10.0))
        truth = plant.ground_truth()
        x, y, gamma = parasitic_motion(truth.pose[3], truth.pose[4], r_b)
        worst_plane = max(worst_plane, np.max(np.abs(truth.plane_residual)))
        worst_eq2 = max(worst_eq2, abs(truth.pose[0] - x), abs(truth.pose[1] - y), abs(truth.pose[5] - gamma))
        tilt = max(tilt, abs(truth.pose[3]), abs(truth.pose[4]))
        assert np.all(np.abs(truth.rod_position) < HALF)
    assert tilt > 0.1           # the board really tilted, so the parasitic motion was not small
    assert worst_plane < 1e-9
    assert worst_eq2 < 1e-9


def test_chambers_at_valve_null_settle_at_the_balance_pressure():
    """Valves at their true null, rods locked by a huge dry friction: at fixed volume each chamber sits
    between two equal leaks and settles near p_bal = 0.8077 p_s (Eq. 4), whatever it started at.

    The balance does not depend on the leak area; a 1 mm^2 leak (instead of 0.08 mm^2, time constant
    ~15 s) lets it settle within the test."""
    locked = {"valve_plant": {"leakage_area": "1 mm^2"},
              "friction_plant": {"coulomb": [5e3] * 3, "static": [5e3] * 3, "viscous": [1e4] * 3}}
    plant = Plant(load_platform_config(overrides=locked), "50kg")
    start = plant.ground_truth()
    assert np.ptp(np.concatenate([start.pressure_a, start.pressure_b])) > 0.5e5
    for k in range(10000):
        plant.step(NULL_TRUE)
    truth = plant.ground_truth()
    p_s = AIR.supply_pressure
    settled = np.concatenate([truth.pressure_a, truth.pressure_b]) / p_s
    np.testing.assert_allclose(settled, 0.8077, rtol=0.03)
    assert np.ptp(settled) < 1e-3
    np.testing.assert_allclose(truth.temperature_a, AIR.supply_temperature, atol=0.1)
    assert np.max(np.abs(truth.rod_position - start.rod_position)) < 2e-3


def test_end_stop_holds_the_piston_near_half_stroke_under_full_opening():
    plant = Plant(CFG, "50kg", seed=0)
    """Held against the stop, the cushion's compression is the static force over its stiffness."""
    plant = Plant(CFG, "50kg", seed=0)
    stiffness = CFG.end_stop.stiffness
    for k in range(2000):
        plant.step([10.0, 10.0, 10.0] if k < 1000 else [0.0, 0.0, 0.0])
        truth = plant.ground_truth()
        if k in (999, 1999):
            rods = truth.rod_position
            assert np.all(np.abs(rods) > HALF) and np.all(np.abs(rods) < HALF + 1.5e-3)
            assert np.all(np.abs(truth.rod_velocity) < 1e-3)
            np.testing.assert_allclose(np.abs(truth.end_stop_force), stiffness * (np.abs(rods) - HALF),
                                       rtol=0.05)
            assert np.all(np.sign(truth.end_stop_force) == -np.sign(rods))


def test_reset_is_at_rest_in_static_equilibrium():
    plant = Plant(CFG, "75kg", seed=0)
    posture = np.array([0.1, 0.05, -0.03])
    plant.reset(posture)
    for _ in range(10):
        plant.step(NULL_TRUE)
    truth = plant.ground_truth()
    np.testing.assert_allclose(truth.posture, posture, atol=2e-6)
    assert np.max(np.abs(truth.rod_velocity)) < 1e-3


def test_reset_outside_the_workspace_is_refused():
    plant = Plant(CFG, "none", seed=0)
    with pytest.raises(WorkspaceError, match="roll"):
        plant.reset([0.6, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match="leg"):
        plant.reset([0.0, 0.0, 0.2])


def _run(seed, steps=300):
    plant = Plant(CFG, "50kg", seed=seed)
    out = []
    for k in range(steps):
        m = plant.step(NULL_TRUE + 0.9 * np.sin(0.02 * k + np.arange(3)))
        out.append(np.concatenate([m.rod_position, m.pressure_a, m.pressure_b, [m.supply_pressure]]))
    return np.array(out), plant.ground_truth()


def test_a_seed_determines_the_run_and_noise_does_not_touch_the_physics():
    first, truth_first = _run(3)
    again, truth_again = _run(3)
    other, truth_other = _run(4)
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)
    np.testing.assert_array_equal(truth_first.pose, truth_other.pose)


def test_rod_and_pressure_readings_are_quantised_and_noisy_as_configured():
    plant = Plant(CFG, "50kg", seed=5)
    sens = CFG.sensors
    rod_err, p_err = [], []
    for _ in range(3000):
        m = plant.step(NULL_TRUE)
        truth = plant.ground_truth()
        np.testing.assert_allclose(m.rod_position / sens.position_resolution,
                                   np.round(m.rod_position / sens.position_resolution), atol=1e-6)
        rod_err.append(m.rod_position - truth.rod_position)
        p_err.append(m.pressure_a - truth.pressure_a)
    expected_rod = np.sqrt(sens.position_noise ** 2 + sens.position_resolution ** 2 / 12)
    expected_p = np.sqrt(sens.pressure_noise ** 2 + sens.pressure_resolution ** 2 / 12)
    assert np.std(rod_err) == pytest.approx(expected_rod, rel=0.1)
    assert abs(np.mean(rod_err)) < 0.5e-6
    assert np.std(p_err) == pytest.approx(expected_p, rel=0.1)


def test_pressure_transducer_saturates_at_full_scale():
    sensors = Sensors(CFG.sensors, seed=0)
    full = CFG.sensors.pressure_range
    _, p_a, p_b, supply = sensors.read(np.zeros(3), np.full(3, 1.3 * full), np.full(3, -1e4), 1.2 * full)
    assert np.all(p_a == full) and np.all(p_b == 0.0) and supply == full


def test_true_parameters_combine_board_and_load():
    plant = Plant(CFG, "50kg", seed=0)
    params = plant.true_parameters()
    load = CFG.load("50kg")
    assert params["mass"] == pytest.approx(CFG.board.mass + load.mass)
    np.testing.assert_allclose(params["first_moment"],
                               np.array(CFG.board.first_moment) + load.mass * np.array(load.com_offset))
    empty = Plant(CFG, "none", seed=0).true_parameters()
    np.testing.assert_allclose(empty["inertia"], CFG.board.inertia)
    np.testing.assert_allclose(params["viscous"], CFG.friction_plant.viscous)


def test_fault_seam_stuck_valve_and_chamber_leak_act_on_the_physics():
    plant = Plant(load_platform_config(overrides=CONSERVATIVE), "50kg", seed=0)
    plant.set_valve_stuck(0, True)
    plant.set_chamber_leak(1, "b", 0.2e-6)
    mass_b = plant.ground_truth().mass_b
    for _ in range(50):
        plant.step([10.0, NULL_TRUE[1], NULL_TRUE[2]])
    truth = plant.ground_truth()
    assert truth.spool_position[0] == pytest.approx(NULL_TRUE[0], abs=1e-12)
    assert truth.mass_b[1] < mass_b[1] and truth.mass_b[2] == mass_b[2]
    with pytest.raises(ValueError, match="cylinder"):
        plant.set_chamber_leak(3, "a", 1e-7)


def _stuck_open_rod(shut: bool, steps: int = 400):
    """Rod 1's spool stuck at 6.5 V (P->A, B->R open: the rod extends) from rest at home, the other
    valves at null, the supply shut-off open or closed: rod 1's path and its chambers' air mass."""
    plant = Plant(CFG, "50kg", seed=0)
    plant.set_valve_stuck(0, True, position=6.5)
    plant.set_supply_shutoff(shut)
    rods, air = [], []
    for _ in range(steps):
        m = plant.step(NULL_TRUE)
        truth = plant.ground_truth()
        rods.append(truth.rod_position[0])
        air.append(truth.mass_a[0] + truth.mass_b[0])
    return np.array(rods), np.array(air), m


def test_supply_shut_off_stops_driving_a_rod_whose_spool_is_stuck_open():
    """Supply open, a spool stuck open drives its rod at the valve's flow (here into its end stop
    within 0.4 s). Supply shut, no air comes in (the chambers only lose mass) and the exhaust runs
    through the shut-off block's throttle: the rod drifts far slower, below the end stops' 0.1 m/s,
    and the supply sensor, downstream of the block, reads the atmosphere."""
    driven, driven_air, open_m = _stuck_open_rod(False)
    drifting, shut_air, shut_m = _stuck_open_rod(True)
    driven_speed = np.max(np.abs(np.diff(driven))) / CFG.simulation.control_period
    drift_speed = np.max(np.abs(np.diff(drifting))) / CFG.simulation.control_period
    assert driven_speed > 0.3 and driven[-1] > HALF - 0.005
    assert drift_speed < 0.1 and drift_speed < driven_speed / 5
    assert np.all(np.diff(shut_air) <= 0.0) and np.any(np.diff(driven_air) > 0.0)
    assert open_m.supply_pressure > 6e5 and shut_m.supply_pressure == pytest.approx(AIR.atmospheric_pressure,
                                                                                     abs=0.01e5)
    with pytest.raises(ValueError, match="position"):
        Plant(CFG, "50kg").set_valve_stuck(0, True, position=11.0)
