"""Controller side: nominal valve map and its inverse, Eq. 7 physics, rigid-body model against the
plant's statics, the velocity observer, and closed-loop figures on the plant with its non-idealities."""
import math
from dataclasses import replace

import numpy as np
import pytest

from rps3.config import load_platform_config
from rps3.config.control import load_control_config
from rps3.control.nominal import (RigidBodyModel, chamber_temperature, flow_coefficients,
                                  joint_space_dynamics, load_pressure_rate_terms)
from rps3.control.valve_model import (NominalValve, area_of_voltage, invert_flow, nominal_flow,
                                      voltage_of_area)
from rps3.kinematics import PlatformGeometry
from rps3.plant import PlantModel
from rps3.velocity import RodVelocityObserver


@pytest.fixture(scope="module")
def cfg():
    return load_platform_config(), load_control_config()


@pytest.fixture(scope="module")
def valve(cfg):
    return NominalValve(*[cfg[0], cfg[1].valve_map])


def test_area_map_is_the_nominal_valve_sign_symmetric_and_monotone(cfg, valve):
    platform, control = cfg
    m, nominal = valve.model, platform.valve
    assert area_of_voltage(m, nominal.null_voltage) == 0.0
    # the nominal valve (never valve_plant): full area at the nearer rail, band area at the edge
    assert area_of_voltage(m, nominal.voltage_max) == pytest.approx(nominal.max_area, rel=1e-12)
    edge = nominal.null_voltage + nominal.dead_zone
    assert area_of_voltage(m, edge) == pytest.approx(control.valve_map.band_area, rel=1e-9)
    for d in (0.1, 0.64, 1.0, 3.0, 4.9):
        assert area_of_voltage(m, nominal.null_voltage + d) == pytest.approx(
            -area_of_voltage(m, nominal.null_voltage - d), rel=1e-12)
    volts = np.linspace(0.0, 10.0, 4001)
    areas = np.array([area_of_voltage(m, u) for u in volts])
    assert np.all(np.diff(areas) > 0.0)


def test_voltage_inverse_round_trips_and_has_no_dead_zone_jump(valve):
    m = valve.model
    for u in np.linspace(0.05, 9.95, 397):
        assert voltage_of_area(m, area_of_voltage(m, u)) == pytest.approx(u, abs=1e-9)
    # through the linear band the voltage crosses the dead zone continuously
    tiny = np.linspace(-1e-8, 1e-8, 201)
    volts = np.array([voltage_of_area(m, a) for a in tiny])
    assert np.max(np.abs(np.diff(volts))) < 0.02
    assert voltage_of_area(m, 1.0) == 10.0 and voltage_of_area(m, -1.0) == 0.0


def test_flow_inversion_round_trips_against_the_forward_model(cfg, valve):
    platform, _ = cfg
    m = valve.model
    rng = np.random.default_rng(3)
    ps = platform.air.supply_pressure
    checked = 0
    for _ in range(300):
        x = rng.uniform(-0.09, 0.09)
        pa, pb = rng.uniform(1.5e5, 0.95 * ps, 2)
        c_pos, c_neg = flow_coefficients(m, x, pa, pb)
        q = rng.uniform(-0.9, 0.9) * (c_pos if rng.random() < 0.5 else c_neg) * platform.valve.max_area
        u = invert_flow(m, q, x, pa, pb)
        if 0.0 < u < 10.0:
            assert nominal_flow(m, u, x, pa, pb) == pytest.approx(q, rel=1e-7, abs=1e-9)
            checked += 1
    assert checked > 200


def test_flow_directions_and_pressure_terms_obey_the_physics(cfg, valve):
    platform, _ = cfg
    m = valve.model
    ps, p0 = platform.air.supply_pressure, platform.air.atmospheric_pressure
    mid = 0.8 * ps
    assert nominal_flow(m, 8.0, 0.0, mid, mid) > 0.0 > nominal_flow(m, 2.0, 0.0, mid, mid)
    # chamber a at supply: no inflow into a; only chamber b's exhaust remains
    c_pos, _ = flow_coefficients(m, 0.0, ps, mid)
    _, c_neg_b_only = flow_coefficients(m, 0.0, p0, mid)
    assert 0.0 < c_pos and 0.0 < c_neg_b_only
    # extending compresses b and expands a: p_L = p_a - k p_b falls (Eq. 7 F_p < 0)
    assert load_pressure_rate_terms(m, 0.0, 0.1, mid, mid) < 0.0
    assert load_pressure_rate_terms(m, 0.0, -0.1, mid, mid) > 0.0
    # Eq. (4): at the balance pressure the chamber is at supply temperature
    assert chamber_temperature(m, 0.8077 * ps) == pytest.approx(platform.air.supply_temperature)


def test_rigid_body_statics_match_the_plant(cfg):
    """The controller's gravity load per leg against the plant's own KKT statics (independent code)."""
    platform, _ = cfg
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    load = platform.load("75kg")
    body = RigidBodyModel.from_config(platform.board, load)
    plant_model = PlantModel(platform, load)
    zero = np.zeros(3)
    for q in ([0.0, 0.0, 0.0], [0.12, -0.1, 0.03], [-0.14, 0.15, -0.04]):
        _, _, static = joint_space_dynamics(geom, body, platform.simulation.gravity, q, zero, zero,
                                            rod_mass=platform.cylinder.moving_mass)
        np.testing.assert_allclose(static, plant_model.static_leg_forces(q), atol=1.0)
    # the first moment of a seated load makes the leg loads posture dependent (tens of N)
    _, _, home = joint_space_dynamics(geom, body, 9.81, zero, zero, zero)
    _, _, tilted = joint_space_dynamics(geom, body, 9.81, [0.14, 0.0, 0.0], zero, zero)
    assert np.max(np.abs(tilted - home)) > 30.0


def test_batched_rigid_body_dynamics_matches_the_per_sample_model(cfg):
    """The reference model's vectorised setup against joint_space_dynamics at random states."""
    from rps3.control.nominal import batch_joint_space_dynamics
    platform, _ = cfg
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    body = RigidBodyModel.from_config(platform.board, platform.load("75kg"))
    rng = np.random.default_rng(2)
    n = 40
    q = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-0.04, 0.04, n)])
    qd, twist_dot, rod_acc = rng.normal(size=(n, 3)) * 0.3, rng.normal(size=(n, 6)), rng.normal(size=(n, 3))
    rod = platform.cylinder.moving_mass
    mass, force, static = batch_joint_space_dynamics(geom, body, 9.81, q, qd, twist_dot, rod, rod_acc)
    for k in range(n):
        m, f, s = joint_space_dynamics(geom, body, 9.81, q[k], qd[k], np.zeros(3), twist_dot=twist_dot[k],
                                       rod_mass=rod, rod_acceleration=rod_acc[k])
        np.testing.assert_allclose(mass[k], m, atol=1e-9)
        np.testing.assert_allclose(force[k], f, atol=1e-8)
        np.testing.assert_allclose(static[k], s, atol=1e-8)


def test_velocity_observer_tracks_a_quantised_noisy_sine(cfg):
    platform, control = cfg
    dt = platform.simulation.control_period
    sensors = platform.sensors
    observer = RodVelocityObserver(platform, control.velocity)     # kinematic (no force input)
    rng = np.random.default_rng(0)
    t = np.arange(0, 6.0, dt)
    amp, w = 0.04, 2 * math.pi * 0.5
    true_x = amp * np.sin(w * t)
    true_v = amp * w * np.cos(w * t)

    class M:
        pass
    errors = []
    for k, tk in enumerate(t):
        meas = M()
        noisy = true_x[k] + rng.normal(0.0, sensors.position_noise)
        meas.rod_position = np.full(3, np.round(noisy / sensors.position_resolution) * sensors.position_resolution)
        if k == 0:
            observer.reset(meas)
        v = observer.update(meas)
        if tk > 1.0:
            errors.append(v[0] - true_v[k])
    errors = np.array(errors)
    # raw differencing of a 10 um quantiser at 1 kHz has ~10 mm/s of noise; the observer must do
    # far better on a 0.13 m/s sine, with a phase lag small against the 2 s period
    assert np.sqrt(np.mean(errors ** 2)) < 2e-3
    assert abs(np.mean(errors)) < 2e-4


def test_velocity_observer_predicts_through_samples_that_never_arrived(cfg):
    """Real time skips late samples: fed every 5th sample of the same sine, the observer told how
    many were missed keeps the velocity; folding each in as if one period had passed reads the
    5-period displacement as one period's (about a 5-fold velocity)."""
    platform, control = cfg
    dt, sensors = platform.simulation.control_period, platform.sensors
    rng = np.random.default_rng(1)
    t = np.arange(0, 6.0, dt)
    amp, w = 0.04, 2 * math.pi * 0.5
    true_x, true_v = amp * np.sin(w * t), amp * w * np.cos(w * t)

    class M:
        pass
    told, untold = RodVelocityObserver(platform, control.velocity), RodVelocityObserver(platform, control.velocity)
    err_told, err_untold = [], []
    every = 5
    for k in range(0, len(t), every):
        meas = M()
        noisy = true_x[k] + rng.normal(0.0, sensors.position_noise)
        meas.rod_position = np.full(3, np.round(noisy / sensors.position_resolution) * sensors.position_resolution)
        if k == 0:
            told.reset(meas)
            untold.reset(meas)
            continue
        v_told = told.update(meas, missed=every - 1)[0]
        v_untold = untold.update(meas)[0]
        if t[k] > 1.0:
            err_told.append(v_told - true_v[k])
            err_untold.append(v_untold - true_v[k])
    rms_told, rms_untold = (float(np.sqrt(np.mean(np.square(e)))) for e in (err_told, err_untold))
    peak = amp * w
    assert rms_told < 0.05 * peak, rms_told
    assert rms_untold > 0.5 * peak, rms_untold       # the failure the missed count removes


# ---------------------------------------------------------------------------------------------
# Closed loop on the plant (sensor noise and quantisation, valve dynamics, dead zone and null that
# differ from the nominal valve, LuGre friction). 12 s runs keep CI short; the metrics use the
# last 10 s (the trajectory's ramp ends at 3 s).

@pytest.fixture(scope="module")
def closed_loop():
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, analyse, run_tracking, trajectory_for
    settings = Settings.default()
    platform = settings.platform
    scenario = load_scenario("compound")
    traj = trajectory_for(settings, scenario.trajectory, 12.0)
    body = RigidBodyModel.from_config(platform.board, platform.load("50kg"))
    # ARC with the true mass properties and theta_0 at catalogue friction: the "initialised" case
    # without running the 30 s identification (that is test_experiment's slow test)
    theta0 = np.tile([360.0, 20.0, 0.0], (3, 1))
    from rps3.control.arc import ReferenceModelCache
    from rps3.experiment import geometry_of
    static = ReferenceModelCache(platform, geometry_of(platform), body, True).prepare(traj).static_force[0]
    theta0[:, 2] = -static - platform.air.atmospheric_pressure * (
        platform.cylinder.bore_area - platform.cylinder.annulus_area)
    out = {}
    out["initialised"] = analyse(run_tracking("ARCPI", settings, traj, "50kg", 0, body, theta0),
                                 traj.peak_to_peak, platform)
    out["SMC"] = analyse(run_tracking("SMC", settings, traj, "50kg", 0), traj.peak_to_peak, platform)
    return out


AXES = ("roll", "pitch", "heave")
PAPER_ARCPI_RMS_REL = (0.0057, 0.0063, 0.0060)    # Table 4


def test_initialised_arc_tracks_at_or_below_the_papers_arcpi(closed_loop):
    result = closed_loop["initialised"]
    for axis, bound in zip(AXES, PAPER_ARCPI_RMS_REL):
        assert result.errors[axis]["e_rms_rel"] < bound, axis


def test_no_controller_chatters(closed_loop):
    """A limit cycle against the valve shows as rail time and > 20 Hz ripple (notes, H_2 = 200):
    a swing between the rails moves p_L by bars; the bound is 10x the pressure sensor's noise."""
    for name, result in closed_loop.items():
        assert max(result.rail_share) < 0.01, name
        assert max(result.ripple) < 10 * 300.0, name        # Pa (sensor noise sigma 3 mbar)


def test_model_and_adaptation_beat_the_sliding_mode_baseline(closed_loop):
    for axis in AXES:
        assert closed_loop["initialised"].errors[axis]["e_rms"] < closed_loop["SMC"].errors[axis]["e_rms"]


CHATTER_RIPPLE = 10 * 300.0       # Pa: 10x the pressure sensor's noise (3 mbar), see above


def _told_50kg_carrying(load, settings, duration=12.0):
    """ARCPI whose model says 50 kg (the identified model, stood in for by the configured one;
    identification itself is test_experiment's) on a plant that carries ``load``."""
    from rps3.config.scenario import load_scenario
    from rps3.control.arc import ReferenceModelCache
    from rps3.experiment import analyse, geometry_of, run_tracking, trajectory_for
    platform = settings.platform
    traj = trajectory_for(settings, load_scenario("compound").trajectory, duration)
    told = RigidBodyModel.from_config(platform.board, platform.load("50kg"))
    static = ReferenceModelCache(platform, geometry_of(platform), told, True).prepare(traj).static_force[0]
    theta0 = np.tile([360.0, 20.0, 0.0], (3, 1))
    theta0[:, 2] = -static - platform.air.atmospheric_pressure * (
        platform.cylinder.bore_area - platform.cylinder.annulus_area)
    return analyse(run_tracking("ARCPI", settings, traj, load, 0, told, theta0), traj.peak_to_peak,
                   platform)


def test_a_lighter_load_than_identified_does_not_chatter():
    """Told 50 kg, carrying 20 kg: the mechanical loop gain (K_s + M_fb K_x)/m rises with the
    true mass falling (leg 3: 70 kg modelled against 21 kg). The loop must keep its margin:
    valves off the rails, no > 20 Hz pressure oscillation, and the tracking of a working loop."""
    from rps3.experiment import Settings
    result = _told_50kg_carrying("20kg", Settings.default())
    assert max(result.rail_share) < 0.01
    assert max(result.ripple) < CHATTER_RIPPLE
    for axis in AXES:
        assert result.errors[axis]["e_rms_rel"] < 0.02, axis     # SMC-level at worst (Table 4)


@pytest.mark.slow
def test_exact_mass_cancellation_with_a_lighter_load_limit_cycles():
    """The cause, shown: with Eq. 36's M_e K_x e_dot cancelled with the identified (too heavy)
    M_e, the loop gain against the true 20 kg is ~3x the nominal and the pressure loop chatters."""
    from rps3.experiment import Settings
    base = Settings.default()
    settings = replace(base, control=load_control_config(overrides={"feedback_mass": "model"}))
    result = _told_50kg_carrying("20kg", settings)
    assert max(result.rail_share) > 0.05 or max(result.ripple) > CHATTER_RIPPLE


def test_pid_baseline_holds_the_heaviest_load():
    """The PID runs the identification before the load is known, so one set of gains must hold
    20-75 kg; the heaviest load lowers the pneumatic mode (the pressure feedback damps it). Bound:
    the best of the earlier pneumatic platforms' 5-20 % (paper's introduction)."""
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, analyse, run_tracking, trajectory_for
    settings = Settings.default()
    traj = trajectory_for(settings, load_scenario("compound").trajectory, 12.0)
    result = analyse(run_tracking("PID", settings, traj, "75kg", 0), traj.peak_to_peak, settings.platform)
    assert max(result.rail_share) < 0.01 and max(result.ripple) < CHATTER_RIPPLE
    for axis in AXES:
        assert result.errors[axis]["e_rms_rel_peak_to_peak"] < 0.05, axis


def test_arc_told_only_the_board_keeps_off_the_rails_with_the_real_time_graphs_command_delay():
    """On the real-time graph a command reaches the valves 1-2 ms after its sample (the plant
    applies what came within the period). ARC is told only the empty board, a fraction of the
    platform's mass: a velocity observer driven by the pressures' force per that mass put it on
    the rails half of the time at 2 ms; the observer reads positions only (rps3.velocity)."""
    controller = "ARC"
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, analyse, run_tracking, trajectory_for
    base = Settings.default()
    settings = replace(base, platform=load_platform_config(overrides={"simulation": {"command_delay": "2 ms"}}))
    traj = trajectory_for(settings, load_scenario("compound").trajectory, 12.0)
    result = analyse(run_tracking(controller, settings, traj, "50kg", 0), traj.peak_to_peak, settings.platform)
    assert max(result.rail_share) < 0.01 and max(result.ripple) < CHATTER_RIPPLE, \
        (result.rail_share, result.ripple)


@pytest.mark.slow
def test_table1_h2_limit_cycles_against_the_valve():
    """The notes' finding on the single-cylinder prototype, on the 3-RPS plant: Table 1's H_2 = 200
    (second-step gain 1060 1/s) drives the pressure loop into a limit cycle with a 100 Hz valve."""
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, analyse, run_tracking, trajectory_for
    base = Settings.default()
    settings = replace(base, control=load_control_config(overrides={"arc": {"robust_h2": 200.0}}))
    traj = trajectory_for(settings, load_scenario("compound").trajectory, 12.0)
    result = analyse(run_tracking("ARC", settings, traj, "50kg", 0), traj.peak_to_peak, settings.platform)
    assert max(result.rail_share) > 0.05 or max(result.ripple) > 10 * 300.0
