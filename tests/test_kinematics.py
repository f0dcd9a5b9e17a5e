"""Kinematics against geometry, not against its own formulas (issue 2, "Kinematics")."""
import numpy as np
import pytest

from rps3.config import load_platform_config
from rps3.kinematics import (KinematicsError, PlatformGeometry, WorkspaceError, force_jacobian,
                             forward_kinematics, inverse_kinematics, jacobian_condition,
                             leg_vectors, parasitic_motion, platform_pose, rotation_matrix,
                             twist_jacobian, velocity_jacobian)


@pytest.fixture(scope="module")
def geom():
    cfg = load_platform_config()
    return PlatformGeometry.from_config(cfg.geometry, cfg.cylinder)


def random_postures(geom, n, seed=0):
    """Postures spread over the reachable workspace (rods inside the strokes)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform([-0.2, -0.2, -0.07], [0.2, 0.2, 0.07])
        try:
            inverse_kinematics(geom, q)
        except WorkspaceError:
            continue
        out.append(q)
    return out


def test_rotation_is_rx_ry_rz_and_orthonormal():
    a, b, g = 0.1, -0.2, 0.05
    rot = rotation_matrix(a, b, g)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(rot), 1.0)
    # Eq. (1), printed element by element: first row [cb cg, -cb sg, sb], last column.
    assert np.isclose(rot[0, 0], np.cos(b) * np.cos(g))
    assert np.isclose(rot[0, 2], np.sin(b))
    assert np.isclose(rot[1, 2], -np.sin(a) * np.cos(b))
    assert np.isclose(rot[2, 2], np.cos(a) * np.cos(b))


def test_every_spherical_joint_stays_in_its_leg_plane(geom):
    """The 3-RPS constraint: B_i lies in the vertical plane through O_A and A_i (normal u_i)."""
    for q in random_postures(geom, 200):
        position, rot = platform_pose(geom, q)
        joints = geom.platform_joints @ rot.T + position
        residual = np.einsum("ij,ij->i", joints, geom.revolute_axes)
        assert np.max(np.abs(residual)) < 1e-12


def test_parasitic_motion_magnitude_matches_the_notes():
    """notes: r_B = 0.3 m, alpha = beta = 0.15 rad -> gamma about -0.011 rad, Y about -3.4 mm."""
    x, y, gamma = parasitic_motion(0.15, 0.15, 0.3)
    assert gamma == pytest.approx(-0.011, abs=5e-4)
    assert y == pytest.approx(-3.4e-3, abs=1e-4)
    assert abs(x) < 1e-4


def test_leg_length_is_mid_stroke_plus_rod_position(geom):
    for q in random_postures(geom, 100, seed=1):
        rods = inverse_kinematics(geom, q)
        lengths = np.linalg.norm(leg_vectors(geom, q), axis=1)
        np.testing.assert_allclose(lengths, geom.mid_stroke_length + rods, atol=1e-14)


def test_home_posture_puts_every_rod_at_mid_stroke(geom):
    np.testing.assert_allclose(inverse_kinematics(geom, [0.0, 0.0, 0.0]), 0.0, atol=1e-14)


def test_forward_kinematics_round_trip(geom):
    for q in random_postures(geom, 100, seed=2):
        rods = inverse_kinematics(geom, q)
        q_back = forward_kinematics(geom, rods)
        np.testing.assert_allclose(inverse_kinematics(geom, q_back), rods, atol=1e-9)
        np.testing.assert_allclose(q_back, q, atol=1e-9)


def test_velocity_jacobian_matches_finite_differences(geom):
    h = 1e-6
    for q in random_postures(geom, 30, seed=3):
        jac = velocity_jacobian(geom, q)
        numeric = np.column_stack([
            (inverse_kinematics(geom, q + h * e, check=False)
             - inverse_kinematics(geom, q - h * e, check=False)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(jac, numeric, atol=1e-8)


def test_twist_jacobian_matches_finite_differences_of_the_pose(geom):
    """Linear part against d(P_OB)/dq; angular part against the skew part of dR R^T."""
    h = 1e-6
    for q in random_postures(geom, 20, seed=4):
        twist = twist_jacobian(geom, q)
        for k, e in enumerate(np.eye(3)):
            p_plus, r_plus = platform_pose(geom, q + h * e)
            p_minus, r_minus = platform_pose(geom, q - h * e)
            _, rot = platform_pose(geom, q)
            np.testing.assert_allclose(twist[:3, k], (p_plus - p_minus) / (2 * h), atol=1e-8)
            skew = (r_plus - r_minus) / (2 * h) @ rot.T
            omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
            np.testing.assert_allclose(twist[3:, k], omega, atol=1e-8)


def test_force_jacobian_is_the_dual_of_the_velocity_jacobian(geom):
    """Virtual work: leg power F . l_dot equals wrench . twist, so J = G^T T."""
    for q in random_postures(geom, 20, seed=5):
        np.testing.assert_allclose(force_jacobian(geom, q).T @ twist_jacobian(geom, q),
                                   velocity_jacobian(geom, q), atol=1e-12)


def test_poses_outside_the_strokes_are_refused(geom):
    with pytest.raises(WorkspaceError, match="leg 1"):
        inverse_kinematics(geom, [0.0, 0.0, 0.2])
    with pytest.raises(WorkspaceError, match="roll"):
        inverse_kinematics(geom, [0.6, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match=r"rod_position\[2\]"):
        forward_kinematics(geom, [0.0, 0.0, 0.15])
    with pytest.raises(ValueError, match="heave"):
        inverse_kinematics(geom, [0.0, 0.0, np.nan])


def test_forward_kinematics_reports_non_convergence(geom):
    rods = inverse_kinematics(geom, [0.1, -0.1, 0.02])
    with pytest.raises(KinematicsError, match="did not converge"):
        forward_kinematics(geom, rods, max_iter=1)


def test_paper_trajectory_envelope_fits_the_strokes(geom):
    """Peak-to-peak 0.28 rad roll, 0.32 rad pitch, 90 mm heave, all peaking together (notes)."""
    corners = [(r, p, z) for r in (-0.14, 0.14) for p in (-0.16, 0.16) for z in (-0.045, 0.045)]
    worst = max(np.max(np.abs(inverse_kinematics(geom, c))) for c in corners)
    assert worst < geom.rod_limit
    assert max(jacobian_condition(geom, c) for c in corners) < 10.0
