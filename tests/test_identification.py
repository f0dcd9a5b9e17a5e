"""Parameter identification (Sec. 3.2, Eqs. 22-33, 50-51) against exact rigid-body physics.

Synthetic data are built independently of the identification's own formulation: the wrench comes
from Newton-Euler about the centre of mass (not from the regressor), the leg forces from the full
6 x 6 balance WITH the constraint forces along the revolute axes (not from the projection), the rod
inertia from d^2|L_i|/dt^2 of the exact motion; then sensor noise and quantisation are added.
"""
import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from rps3.config import load_platform_config
from rps3.config.estimation import load_estimation_config
from rps3.dynamics import combined_mass_properties, rigid_body_block
from rps3.identification import (IdentificationError, IdentificationSamples, actuated_projection,
                                 body_regressor, equivalent_masses, identify, observation_rows,
                                 pressure_leg_force, rod_weight_wrench, skew, smoothing_kernels,
                                 static_load_share)
from scipy.ndimage import convolve1d
from rps3.kinematics import (PlatformGeometry, force_jacobian, leg_vectors, platform_pose,
                             twist_jacobian, velocity_jacobian)

PLATFORM = load_platform_config()
GEOM = PlatformGeometry.from_config(PLATFORM.geometry, PLATFORM.cylinder)
GRAVITY = np.array([0.0, 0.0, -PLATFORM.simulation.gravity])
EST = load_estimation_config()
V_EPS = EST.rls.coulomb_velocity
VISCOUS = np.array(PLATFORM.friction_plant.viscous)
COULOMB = np.array(PLATFORM.friction_plant.coulomb)

# (axis, amplitude, frequency Hz, phase): two tones per axis, as a compound excitation
COMPOUND = [(0, 0.10, 0.37, 0.0), (0, 0.03, 1.13, 1.0), (1, 0.10, 0.29, 0.5), (1, 0.03, 0.97, 2.0),
            (2, 0.030, 0.53, 0.3), (2, 0.010, 1.31, 1.7)]


def _truth(load="50kg"):
    mass, first_moment, inertia = combined_mass_properties(PLATFORM.board, PLATFORM.load(load))
    inertia6 = inertia[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    return mass, first_moment, inertia, inertia6


def _newton_euler_wrench(rotation, mass, first_moment_b, inertia_b, acc, omega, omega_dot):
    """Wrench about O_B the legs must supply, from Newton-Euler about the centre of mass."""
    c = rotation @ first_moment_b / mass
    a_c = acc + np.cross(omega_dot, c) + np.cross(omega, np.cross(omega, c))
    force = mass * (a_c - GRAVITY)
    inertia_c = rotation @ inertia_b @ rotation.T - mass * (c @ c * np.eye(3) - np.outer(c, c))
    torque_c = inertia_c @ omega_dot + np.cross(omega, inertia_c @ omega)
    return np.concatenate([force, torque_c + np.cross(c, force)])


def _posture_path(t, components):
    q, qd, qdd = (np.zeros((len(t), 3)) for _ in range(3))
    for axis, amplitude, frequency, phase in components:
        w = 2 * np.pi * frequency
        q[:, axis] += amplitude * np.sin(w * t + phase)
        qd[:, axis] += amplitude * w * np.cos(w * t + phase)
        qdd[:, axis] -= amplitude * w * w * np.sin(w * t + phase)
    return q, qd, qdd


def _exact_instant(q, qd, qdd):
    """Exact twist, its rate, leg lengths and their rates at one instant of an analytic path."""
    _, rotation = platform_pose(GEOM, q)
    twist = twist_jacobian(GEOM, q) @ qd
    h = 1e-5
    ahead = twist_jacobian(GEOM, q + h * qd + 0.5 * h * h * qdd) @ (qd + h * qdd)
    behind = twist_jacobian(GEOM, q - h * qd + 0.5 * h * h * qdd) @ (qd - h * qdd)
    rate = (ahead - behind) / (2 * h)
    arms = GEOM.platform_joints @ rotation.T
    legs = leg_vectors(GEOM, q)
    length = np.linalg.norm(legs, axis=1)
    n = legs / length[:, None]
    v, w, a, wd = twist[:3], twist[3:], rate[:3], rate[3:]
    v_b = v + np.cross(w, arms)
    a_b = a + np.cross(wd, arms) + np.cross(w, np.cross(w, arms))
    l_dot = np.sum(n * v_b, axis=1)
    l_ddot = np.sum(n * a_b, axis=1) + (np.sum(v_b * v_b, axis=1) - l_dot ** 2) / length
    return rotation, arms, n, length, v, w, a, wd, l_dot, l_ddot


def _leg_forces(q, qd, qdd, body, viscous=VISCOUS, coulomb=COULOMB):
    """Pneumatic leg forces p_a A_a - p_b A_b - p_atm (A_a - A_b) that produce the motion, from the
    full balance with the revolute-axis constraint forces as extra unknowns."""
    mass, first_moment, inertia, _ = body
    rotation, arms, n, _, _, w, a, wd, l_dot, l_ddot = _exact_instant(q, qd, qdd)
    wrench = _newton_euler_wrench(rotation, mass, first_moment, inertia, a, w, wd)
    rod_mass = PLATFORM.cylinder.moving_mass
    rods = np.concatenate([3 * rod_mass * GRAVITY, np.cross(arms, rod_mass * GRAVITY).sum(axis=0)])
    axes = GEOM.revolute_axes
    columns = np.hstack([np.vstack([n.T, np.cross(arms, n).T]),
                         np.vstack([axes.T, np.cross(arms, axes).T])])
    transmitted = np.linalg.solve(columns, wrench - rods)[:3]
    friction = viscous * l_dot + coulomb * np.tanh(l_dot / V_EPS)
    return transmitted + friction + rod_mass * l_ddot


def synthetic_samples(components=COMPOUND, duration=20.0, body=None, noise=True, seed=0,
                      coarse=0.01, dt=1e-3):
    """IdentificationSamples of the exact dynamics: forces on a 10 ms grid, cubic-spline to 1 ms
    (relative interpolation error ~1e-7 for these tones), then sensor noise and quantisation."""
    body = body or _truth()
    t_fine = np.arange(int(round(duration / dt))) * dt
    t = np.arange(0.0, t_fine[-1] + coarse, coarse)
    q, qd, qdd = _posture_path(t, components)
    cyl, p_atm = PLATFORM.cylinder, PLATFORM.air.atmospheric_pressure
    rods, p_a, p_b = (np.empty((len(t), 3)) for _ in range(3))
    for k in range(len(t)):
        rods[k] = np.linalg.norm(leg_vectors(GEOM, q[k]), axis=1) - GEOM.mid_stroke_length
        force = _leg_forces(q[k], qd[k], qdd[k], body)
        p_b[k] = 3.5e5 + 0.5e5 * np.sin(2 * np.pi * 0.7 * t[k] + np.arange(3))
        p_a[k] = (force + p_atm * (cyl.bore_area - cyl.annulus_area)
                  + cyl.annulus_area * p_b[k]) / cyl.bore_area
    rods, p_a, p_b = (CubicSpline(t, x, axis=0)(t_fine) for x in (rods, p_a, p_b))
    if noise:
        rng = np.random.default_rng(seed)
        sensors = PLATFORM.sensors

        def measured(x, sigma, step):
            return np.floor((x + sigma * rng.standard_normal(x.shape)) / step + 0.5) * step
        rods = measured(rods, sensors.position_noise, sensors.position_resolution)
        p_a = measured(p_a, sensors.pressure_noise, sensors.pressure_resolution)
        p_b = measured(p_b, sensors.pressure_noise, sensors.pressure_resolution)
    return IdentificationSamples(t_fine, rods, p_a, p_b)


def _random_state(rng):
    q = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.04, 0.04)])
    _, rotation = platform_pose(GEOM, q)
    return q, rotation, rng.normal(0, 2, 3), rng.normal(0, 1, 3), rng.normal(0, 5, 3)


# ---- the regressor (Pinocchio-style: regressor x true parameters = the physics) ----------------

def test_body_regressor_times_true_parameters_is_the_newton_euler_wrench():
    rng = np.random.default_rng(1)
    mass, first_moment, inertia, inertia6 = _truth("75kg")
    phi = np.concatenate([[mass], first_moment, inertia6])
    for _ in range(50):
        _, rotation, acc, omega, omega_dot = _random_state(rng)
        expected = _newton_euler_wrench(rotation, mass, first_moment, inertia, acc, omega, omega_dot)
        got = body_regressor(acc, omega, omega_dot, rotation, GRAVITY) @ phi
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * np.max(np.abs(expected)))


def test_body_regressor_agrees_with_the_plant_mass_matrix():
    """The plant's own M6 [a; omega_dot] - (gravity - bias) is the same wrench (rps3.dynamics)."""
    rng = np.random.default_rng(2)
    mass, first_moment, inertia, inertia6 = _truth("20kg")
    phi = np.concatenate([[mass], first_moment, inertia6])
    kkt = np.zeros((9, 10))
    for _ in range(20):
        _, rotation, acc, omega, omega_dot = _random_state(rng)
        rigid_body_block(kkt, rotation, mass, first_moment, inertia, omega, -GRAVITY[2])
        plant = kkt[:6, :6] @ np.concatenate([acc, omega_dot]) - kkt[:6, 9]
        got = body_regressor(acc, omega, omega_dot, rotation, GRAVITY) @ phi
        np.testing.assert_allclose(got, plant, rtol=0, atol=1e-9 * np.max(np.abs(plant)))


def test_torque_rows_use_minus_c_of_specific_acceleration():
    """Notes on Eq. (26): m c x (a - g) = -C(a - g) m c; the printed +C would flip gravity torque."""
    rotation = np.eye(3)
    y = body_regressor(np.zeros(3), np.zeros(3), np.zeros(3), rotation, GRAVITY)
    first_moment = np.array([0.0, 0.1, 0.0])         # centre of mass towards +y
    torque = y[3:, 1:4] @ first_moment
    # At rest the legs must cancel gravity's torque about O_B: supplied = -(m c x g).
    gravity_torque = np.cross(first_moment, GRAVITY)
    np.testing.assert_allclose(torque, -gravity_torque, atol=1e-12)
    np.testing.assert_allclose(-skew(-GRAVITY) @ first_moment, torque, atol=1e-12)


def test_projection_removes_constraint_forces_and_inverts_the_force_jacobian():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = _random_state(rng)[0]
        proj = actuated_projection(GEOM, q)
        _, rotation = platform_pose(GEOM, q)
        arms = GEOM.platform_joints @ rotation.T
        constraint = np.vstack([GEOM.revolute_axes.T, np.cross(arms, GEOM.revolute_axes).T])
        np.testing.assert_allclose(proj @ constraint, 0.0, atol=1e-12)
        np.testing.assert_allclose(proj @ force_jacobian(GEOM, q), np.eye(3), atol=1e-12)


def test_projected_equations_hold_on_noise_free_exact_data():
    """Observation rows x true Phi_c = F - m_rod l_ddot + P W_rods to 1e-9 (exact kinematics)."""
    body = _truth("50kg")
    mass, first_moment, _, inertia6 = body
    phi = np.concatenate([[mass], first_moment, inertia6, VISCOUS, COULOMB])
    t = np.linspace(0.0, 10.0, 60)
    q, qd, qdd = _posture_path(t, COMPOUND)
    rod_mass = PLATFORM.cylinder.moving_mass
    for k in range(len(t)):
        rotation, _, _, _, _, w, a, wd, l_dot, l_ddot = _exact_instant(q[k], qd[k], qdd[k])
        rows = observation_rows(GEOM, q[k], a, w, wd, l_dot, V_EPS, GRAVITY)
        force = _leg_forces(q[k], qd[k], qdd[k], body)
        rhs = force - rod_mass * l_ddot + actuated_projection(GEOM, q[k]) @ rod_weight_wrench(
            GEOM, q[k], rod_mass, GRAVITY)
        np.testing.assert_allclose(rows @ phi, rhs, rtol=0, atol=1e-9 * np.max(np.abs(rhs)))


# ---- Eq. (51) and M_e ------------------------------------------------------------------------

@pytest.mark.parametrize("load", ["none", "20kg", "75kg"])
def test_static_share_is_what_holds_the_plant_at_rest(load):
    """theta_3 = -(A_a p_a - A_b p_b) at equilibrium: against the plant's own static solve."""
    from rps3.plant import PlantModel
    mass, first_moment, _, _ = _truth(load)
    model = PlantModel(PLATFORM, PLATFORM.load(load))
    cyl, p_atm = PLATFORM.cylinder, PLATFORM.air.atmospheric_pressure
    for q in (np.zeros(3), np.array([0.1, -0.05, 0.02])):
        expected = -(model.static_leg_forces(q) + p_atm * (cyl.bore_area - cyl.annulus_area))
        np.testing.assert_allclose(static_load_share(GEOM, q, mass, first_moment, PLATFORM),
                                   expected, rtol=1e-9)
    share = static_load_share(GEOM, np.zeros(3), mass, first_moment, PLATFORM)
    weight = (mass + 3 * cyl.moving_mass) * PLATFORM.simulation.gravity
    # legs nearly vertical: the shares add up to the weight over cos(leg tilt), plus 3 x 32 N
    assert -share.sum() == pytest.approx(weight / 0.995 + 3 * p_atm * (cyl.bore_area - cyl.annulus_area),
                                         rel=0.01)


def test_equivalent_mass_is_the_kinetic_energy_of_one_leg_moving():
    """1/2 M_e,i l_dot_i^2 = kinetic energy when only leg i moves (diagonal of the joint mass matrix)."""
    mass, first_moment, inertia, inertia6 = _truth("50kg")
    m_e = equivalent_masses(GEOM, np.zeros(3), mass, first_moment, inertia6, 0.0)
    jac = velocity_jacobian(GEOM, np.zeros(3))
    for i in range(3):
        l_dot = np.zeros(3)
        l_dot[i] = 0.1
        twist = twist_jacobian(GEOM, np.zeros(3)) @ np.linalg.solve(jac, l_dot)
        v, w = twist[:3], twist[3:]
        energy = 0.5 * mass * v @ v + v @ np.cross(w, first_moment) + 0.5 * w @ inertia @ w
        assert 0.5 * m_e[i] * 0.01 == pytest.approx(energy, rel=1e-12)
    assert np.all(m_e > 0.0)


# ---- smoothing: the same filter on both sides of Eq. (28) ---------------------------------------

def test_smoothing_kernels_reproduce_polynomials():
    h0, h1, h2 = smoothing_kernels(10.0)
    n = np.arange(400, dtype=float)
    x = 3.0 + 2.0 * n + 0.5 * n ** 2
    inner = slice(60, 340)
    np.testing.assert_allclose(convolve1d(x, h0, mode="nearest")[inner], (x + 0.5 * np.sum(
        np.arange(-50, 51) ** 2 * h0))[inner], rtol=1e-12)
    np.testing.assert_allclose(convolve1d(x, h1, mode="nearest")[inner], (2.0 + n)[inner], rtol=1e-9)
    np.testing.assert_allclose(convolve1d(x, h2, mode="nearest")[inner], 1.0, rtol=1e-9)


@pytest.mark.parametrize("frequency", [0.3, 1.0, 5.0])
def test_smoothed_derivatives_are_derivatives_of_the_smoothed_signal(frequency):
    """Every output has the same Gaussian gain exp(-(w sigma)^2 / 2): p_L and M x_ddot see one
    filter (a sampled g'' without correction leaks the signal into x_ddot: 3.5x at 0.3 Hz)."""
    dt, sigma = 1e-3, 0.01
    t = np.arange(4000) * dt
    w = 2 * np.pi * frequency
    x, v, a = np.cos(w * t + 0.3), -w * np.sin(w * t + 0.3), -w * w * np.cos(w * t + 0.3)
    gain = np.exp(-0.5 * (w * sigma) ** 2)
    h0, h1, h2 = smoothing_kernels(sigma / dt)
    inner = slice(100, 3900)
    for kernel, order, exact in ((h0, 0, x), (h1, 1, v), (h2, 2, a)):
        got = convolve1d(x, kernel, mode="nearest")[inner] / dt ** order
        np.testing.assert_allclose(got, gain * exact[inner], atol=1e-4 * np.max(np.abs(exact)))


# ---- the identification on synthetic measurements ------------------------------------------

@pytest.fixture(scope="module")
def synthetic_result():
    return identify(synthetic_samples(), GEOM, PLATFORM, EST)


def test_identification_recovers_the_synthetic_body_and_friction(synthetic_result):
    result = synthetic_result
    mass, first_moment, _, inertia6 = _truth("50kg")
    assert result.mass == pytest.approx(mass, rel=0.05)
    np.testing.assert_allclose(result.first_moment, first_moment, rtol=0.05)
    np.testing.assert_allclose(result.viscous, VISCOUS, rtol=0.05)
    np.testing.assert_allclose(result.coulomb, COULOMB, rtol=0.05)
    # the inertias that roll and pitch excite
    np.testing.assert_allclose(result.inertia[[0, 3]], inertia6[[0, 3]], rtol=0.05)
    assert result.condition_number <= EST.identification.max_condition_number
    assert result.residual_rms < 3.0                      # N per leg equation
    assert result.n_rows >= EST.identification.min_rows


def test_theta0_is_the_true_static_share(synthetic_result):
    result = synthetic_result
    mass, first_moment, _, inertia6 = _truth("50kg")
    true_share = static_load_share(GEOM, np.zeros(3), mass, first_moment, PLATFORM)
    np.testing.assert_allclose(result.theta0[:, 2], true_share, atol=2.0)   # N, of ~-150..-370
    np.testing.assert_allclose(result.theta0[:, 0], result.viscous)
    np.testing.assert_allclose(result.theta0[:, 1], result.coulomb)
    np.testing.assert_array_equal(result.theta_b0, np.zeros(3))
    true_me = equivalent_masses(GEOM, np.zeros(3), mass, first_moment, inertia6,
                                PLATFORM.cylinder.moving_mass)
    np.testing.assert_allclose(result.equivalent_mass, true_me, rtol=0.05)


def test_result_serialises(synthetic_result):
    data = json.loads(json.dumps(synthetic_result.to_dict()))
    assert len(data["phi_c"]) == 16 and len(data["parameter_names"]) == 16
    assert np.array(data["theta0"]).shape == (3, 3)


def test_pressure_force_includes_the_rod_side_atmosphere():
    p_atm = PLATFORM.air.atmospheric_pressure
    force = pressure_leg_force(np.full(3, p_atm), np.full(3, p_atm), PLATFORM)
    np.testing.assert_allclose(force, 0.0, atol=1e-9)      # vented cylinder: no force


# ---- refusals ----------------------------------------------------------------------------------

def test_constant_pose_is_refused():
    samples = synthetic_samples(components=[(0, 0.0, 0.5, 0.0)], duration=6.0)
    with pytest.raises(IdentificationError, match="too little motion: roll"):
        identify(samples, GEOM, PLATFORM, EST)


def test_single_axis_motion_is_refused():
    samples = synthetic_samples(components=[(2, 0.04, 0.5, 0.0), (2, 0.01, 1.3, 0.0)], duration=8.0)
    with pytest.raises(IdentificationError, match="too little motion: roll.*min_roll_range"):
        identify(samples, GEOM, PLATFORM, EST)


def test_moving_but_poorly_exciting_data_is_refused_by_its_condition_number():
    """Roll, pitch and heave in lockstep (one tone, one phase) pass the motion check but cannot
    separate leg 1's friction from the rest: refused, naming the limit."""
    lockstep = [(0, 0.1, 0.4, 0.0), (1, 0.1, 0.4, 0.0), (2, 0.03, 0.4, 0.0)]
    samples = synthetic_samples(components=lockstep, duration=10.0)
    with pytest.raises(IdentificationError, match=r"condition number .* max_condition_number 300"):
        identify(samples, GEOM, PLATFORM, EST)


def test_too_few_moving_samples_are_refused():
    samples = synthetic_samples(duration=1.5)
    with pytest.raises(IdentificationError, match="too few samples.*min_rows"):
        identify(samples, GEOM, PLATFORM, EST)


def test_bad_samples_are_refused_naming_the_field():
    t = np.arange(100) * 1e-3
    good = np.zeros((100, 3))
    bad = good.copy()
    bad[7, 1] = math.nan
    with pytest.raises(IdentificationError, match="pressure_b: sample 7"):
        IdentificationSamples(t, good, good, bad)
    with pytest.raises(IdentificationError, match=r"rod_position: expected shape \(100, 3\)"):
        IdentificationSamples(t, good[:, :2], good, good)
    jittery = t.copy()
    jittery[50:] += 0.5e-3
    with pytest.raises(IdentificationError, match="uniform grid"):
        identify(IdentificationSamples(jittery, good, good, good), GEOM, PLATFORM, EST)


# ---- on the simulated plant under PID (about 6 s each) ----------------------------------------

@pytest.mark.parametrize("load", ["50kg", "75kg"])
def test_identification_on_the_plant_under_pid(load):
    """Paper's protocol on our plant: JointPID on the compound scenario's excitation, sensors as
    they read (noise, quantisation, LuGre friction, valve dynamics), against true_parameters().
    At 75 kg the PID loop oscillates at a few Hz (many velocity reversals): the rows are kept
    only where S_f stays saturated over the smoothing kernel."""
    from rps3.config.control import load_control_config
    from rps3.config.pid import load_pid_config
    from rps3.config.scenario import load_scenario
    from rps3.control.pid import JointPID
    from rps3.plant import Plant
    from rps3.trajectory import build_joint_trajectory

    scenario = load_scenario("compound")
    spec = scenario.identification
    dt = PLATFORM.simulation.control_period
    trajectory = build_joint_trajectory(GEOM, spec.trajectory, spec.duration, dt,
                                        load_control_config().trajectory)
    plant = Plant(PLATFORM, load, seed=7)
    measurement = plant.reset(trajectory.posture[0])
    pid = JointPID(load_pid_config(), PLATFORM.valve.null_voltage).reset()
    log = []
    for k in range(len(trajectory)):
        u = pid.step(measurement.rod_position, trajectory.position[k], trajectory.velocity[k], dt)
        measurement = plant.step(u)
        if measurement.time >= spec.settle_time:
            log.append(measurement)
    result = identify(IdentificationSamples.from_measurements(log), GEOM, PLATFORM, EST)
    truth = plant.true_parameters()
    assert result.mass == pytest.approx(truth["mass"], rel=0.05)
    np.testing.assert_allclose(result.first_moment, truth["first_moment"], rtol=0.05)
    np.testing.assert_allclose(result.viscous, truth["viscous"], rtol=0.05)
    np.testing.assert_allclose(result.coulomb, truth["coulomb"], rtol=0.05)
    true_share = static_load_share(GEOM, np.zeros(3), truth["mass"], truth["first_moment"], PLATFORM)
    np.testing.assert_allclose(result.theta0[:, 2], true_share, atol=5.0)
    assert result.condition_number <= EST.identification.max_condition_number


# ---- samples lost on the way (real time: best-effort streams) -----------------------------------

def _with_losses(samples, lost):
    received = np.ones(samples.time.shape[0], bool)
    received[lost] = False
    garbage = lambda a: np.where(received[:, None], a, np.nan)    # a lost sample has no values
    return IdentificationSamples(samples.time, garbage(samples.rod_position),
                                 garbage(samples.pressure_a), garbage(samples.pressure_b), received)


def test_lost_samples_are_bridged_or_left_out_and_the_body_still_comes_out(synthetic_result):
    """A third of the samples lost one by one and in short runs (bridged), plus two gaps of
    0.2 s (rows near them left out): the identified body and friction stay those of the truth,
    as close as with every sample."""
    samples = synthetic_samples()
    n = samples.time.shape[0]
    rng = np.random.default_rng(3)
    lost = rng.random(n) < 0.3
    lost[n // 3:n // 3 + 200] = True
    lost[2 * n // 3:2 * n // 3 + 200] = True
    damaged = _with_losses(samples, lost)
    assert damaged.gaps()[2] >= 200
    result = identify(damaged, GEOM, PLATFORM, EST)
    mass, first_moment, _, _ = _truth("50kg")
    assert result.mass == pytest.approx(mass, rel=0.05)
    np.testing.assert_allclose(result.first_moment, first_moment, rtol=0.05)
    np.testing.assert_allclose(result.viscous, VISCOUS, rtol=0.05)
    np.testing.assert_allclose(result.coulomb, COULOMB, rtol=0.05)
    assert result.n_rows < synthetic_result.n_rows           # the rows near the long gaps are out


def test_bridging_is_a_straight_line_and_long_gaps_are_marked():
    t = np.arange(40) * 1e-3
    rods = np.column_stack([t, 2 * t, -t])
    samples = _with_losses(IdentificationSamples(t, rods, rods, rods), [5, 6, 20, 21, 22, 23, 24, 25])
    filled, unbridged = samples.bridged(max_gap=5)
    np.testing.assert_allclose(filled.rod_position, rods, atol=1e-15)    # linear data: exact
    assert np.flatnonzero(unbridged).tolist() == list(range(20, 26))      # the 6-sample gap only


def test_too_few_samples_received_is_refused_in_one_line():
    samples = synthetic_samples()
    n = samples.time.shape[0]
    lost = np.ones(n, bool)
    lost[::40] = False                                       # one sample in 40 came: all gaps long
    with pytest.raises(IdentificationError) as refused:
        identify(_with_losses(samples, lost), GEOM, PLATFORM, EST)
    text = str(refused.value)
    assert "max_bridged_gap" in text and "\n" not in text and len(text) < 300


def test_instants_at_an_end_stop_are_left_out_not_refused(synthetic_result):
    """A rod driven past its stroke limit for 50 ms (an end stop's cushion, which the regressor
    does not hold) costs the rows whose kernel reaches it; the rest identifies as before."""
    samples = synthetic_samples()
    rods = samples.rod_position.copy()
    middle = rods.shape[0] // 2
    rods[middle:middle + 50, 0] = GEOM.rod_limit + 2e-3
    pushed = IdentificationSamples(samples.time, rods, samples.pressure_a, samples.pressure_b)
    result = identify(pushed, GEOM, PLATFORM, EST)
    mass, first_moment, _, _ = _truth("50kg")
    assert result.mass == pytest.approx(mass, rel=0.05)
    assert result.n_rows < synthetic_result.n_rows
