"""Trajectories: joint-space derivatives against the chain rule, smooth start, pre-motion refusal."""
import numpy as np
import pytest

from rps3.config import load_platform_config
from rps3.config.control import load_control_config
from rps3.config.scenario import SineConfig, TrajectoryConfig, load_scenario
from rps3.kinematics import PlatformGeometry, inverse_kinematics, velocity_jacobian
from rps3.trajectory import (TrajectoryError, build_joint_trajectory, smooth_ramp,
                             workspace_posture)


@pytest.fixture(scope="module")
def setup():
    platform = load_platform_config()
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    return platform, geom, load_control_config()


@pytest.fixture(scope="module")
def compound(setup):
    platform, geom, control = setup
    spec = load_scenario("compound").trajectory
    return spec, build_joint_trajectory(geom, spec, 8.0, 1e-3, control.trajectory)


def test_velocity_matches_the_jacobian_chain_rule(setup, compound):
    _, geom, _ = setup
    _, traj = compound
    for k in (500, 2400, 3100, 6000, 7999):
        expected = velocity_jacobian(geom, traj.posture[k]) @ traj.posture_dot[k]
        np.testing.assert_allclose(traj.velocity[k], expected, atol=1e-9)


def _chain_rule_acceleration(geom, spec, t, ramp, h=1e-5):
    """d/dt (J(q) q_dot) by a central difference of the analytic-posture chain rule."""
    q = workspace_posture(spec, [t - h, t + h], ramp)
    before = velocity_jacobian(geom, q[0][0]) @ q[1][0]
    after = velocity_jacobian(geom, q[0][1]) @ q[1][1]
    return (after - before) / (2 * h)


def test_acceleration_and_jerk_match_the_chain_rule(setup, compound):
    _, geom, control = setup
    spec, traj = compound
    ramp = control.trajectory.ramp_time
    for k in (700, 2999, 4500, 7000):
        t = traj.time[k]
        acc = _chain_rule_acceleration(geom, spec, t, ramp)
        np.testing.assert_allclose(traj.acceleration[k], acc, atol=1e-7)
        h = 1e-3
        jerk = (_chain_rule_acceleration(geom, spec, t + h, ramp)
                - _chain_rule_acceleration(geom, spec, t - h, ramp)) / (2 * h)
        # 1e-4 m/s^3: the ramp's 4th derivative jumps at its ends, where the stencil errs by ~3e-5
        np.testing.assert_allclose(traj.jerk[k], jerk, atol=1e-4)
        assert np.max(np.abs(traj.jerk[k])) > 1e-3   # the comparison is not between zeros


def test_starts_from_rest_with_continuous_derivatives(setup, compound):
    _, geom, control = setup
    _, traj = compound
    np.testing.assert_allclose(traj.position[0], inverse_kinematics(geom, np.zeros(3)), atol=1e-12)
    # at rest; the jerk's stencil straddles the ramp's start, where the 4th derivative jumps
    for series, at_rest in ((traj.velocity, 1e-9), (traj.acceleration, 1e-6), (traj.jerk, 3e-4)):
        assert np.max(np.abs(series[0])) < at_rest
        # no step anywhere: neighbouring samples differ by a bounded amount (C3 ramp)
        assert np.max(np.abs(np.diff(series, axis=0))) < 0.01 * np.max(np.abs(series)) + 1e-9
    ramp = control.trajectory.ramp_time
    r0, r1, r2, r3 = smooth_ramp(np.array([0.0, ramp]), ramp)
    np.testing.assert_allclose(r0, [0.0, 1.0])
    for r in (r1, r2, r3):
        np.testing.assert_allclose(r, 0.0, atol=1e-12)


def test_peak_to_peak_is_twice_the_amplitude(compound):
    spec, traj = compound
    ptp = traj.peak_to_peak
    assert ptp[0] == pytest.approx(2 * spec.roll[0].amplitude, rel=2e-3)
    assert ptp[2] == pytest.approx(2 * spec.heave[0].amplitude, rel=2e-3)


def test_out_of_stroke_heave_is_refused_naming_time_and_leg(setup):
    _, geom, control = setup
    spec = TrajectoryConfig(heave=(SineConfig(amplitude=0.12, frequency=0.25),))
    with pytest.raises(TrajectoryError) as err:
        build_joint_trajectory(geom, spec, 12.0, 1e-3, control.trajectory)
    message = str(err.value)
    assert "t = " in message and "leg" in message and "stroke limit" in message
    # the refusal happens at the first sample beyond the limit, not at the peak
    t_refused = float(message.split("t = ")[1].split(" s")[0])
    assert 0.0 < t_refused < 12.0


def test_tilt_beyond_the_workspace_is_refused(setup):
    _, geom, control = setup
    spec = TrajectoryConfig(roll=(SineConfig(amplitude=0.6, frequency=0.2),))
    with pytest.raises(TrajectoryError, match="roll"):
        build_joint_trajectory(geom, spec, 10.0, 1e-3, control.trajectory)


def test_poor_conditioning_is_refused(setup):
    platform, geom, _ = setup
    strict = load_control_config(overrides={"trajectory": {"max_condition": 5.0}})
    spec = TrajectoryConfig(pitch=(SineConfig(amplitude=0.05, frequency=0.2),))
    with pytest.raises(TrajectoryError, match="condition number"):
        build_joint_trajectory(geom, spec, 10.0, 1e-3, strict.trajectory)


def test_batched_ik_and_jacobians_match_the_per_sample_kinematics(setup):
    """The vectorised setup path (Eqs. 1-3 on arrays) against kinematics.py, sample by sample,
    over the whole tilt workspace (independent code paths: expanded R vs matrix products)."""
    from rps3.kinematics import inverse_kinematics, twist_jacobian, velocity_jacobian
    from rps3.trajectory import batch_rod_positions, batch_twist_jacobian, batch_velocity_jacobian
    geom = setup[1]
    rng = np.random.default_rng(5)
    tilt = 0.95 * geom.max_tilt
    q = np.column_stack([rng.uniform(-tilt, tilt, 300), rng.uniform(-tilt, tilt, 300),
                         rng.uniform(-0.05, 0.05, 300)])
    rods, jac, twist = (batch_rod_positions(geom, q), batch_velocity_jacobian(geom, q),
                        batch_twist_jacobian(geom, q))
    for k in range(q.shape[0]):
        np.testing.assert_allclose(rods[k], inverse_kinematics(geom, q[k], check=False), atol=1e-12)
        np.testing.assert_allclose(jac[k], velocity_jacobian(geom, q[k]), atol=1e-12)
        np.testing.assert_allclose(twist[k], twist_jacobian(geom, q[k]), atol=1e-12)
