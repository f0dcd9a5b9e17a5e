"""Kinematics of the 3-RPS platform (Tao et al. 2017, Sec. 2.1, Eqs. 1-3), with parasitic motion.

Conventions (docs/equations.md, Eq. 2: the ones under which the printed kinematics hold):

* base frame A: origin O_A at the centroid of A_1 A_2 A_3, z up; A_1 and B_1 on the x axis, legs at
  ``leg_angles`` (0, 120, 240 deg) about z;
* the revolute axis u_i of leg i is horizontal and tangential, so leg i moves in the vertical plane
  through O_A and A_i; the spherical joint B_i must stay in that plane (one scalar constraint per leg);
* R = Rx(alpha) Ry(beta) Rz(gamma) (Eq. 1).

A *posture* is ``[roll alpha, pitch beta, heave z]`` (rad, rad, m) where ``z`` is the height of O_B
above its home height ``Z0`` (all rods at mid-stroke). The parasitic x, y and yaw gamma follow from
Eq. 2. Rod positions ``l_i = |L_i| - L_0`` are 0 at mid-stroke, within +-L/2 (Eq. 3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config.platform import CylinderConfig, GeometryConfig


class WorkspaceError(ValueError):
    """A pose or rod position outside the platform's workspace; names the axis or leg and the limit."""


class KinematicsError(ValueError):
    """Forward kinematics did not converge."""


@dataclass(frozen=True)
class PlatformGeometry:
    """Constant geometry of one platform, built once from configuration.

    Attributes
    ----------
    base_joints : ndarray, shape (3, 3)
        Row i is A_i in the base frame (m).
    platform_joints : ndarray, shape (3, 3)
        Row i is b_i = O_B B_i in the board frame (m).
    revolute_axes : ndarray, shape (3, 3)
        Row i is the unit revolute axis u_i in the base frame (horizontal, tangential).
    base_radius, platform_radius : float
        r_A and r_B (m).
    mid_stroke_length : float
        L_0, the leg length |L_i| with the rod at mid-stroke (m).
    half_stroke : float
        L/2 (m): rod positions lie within +-half_stroke.
    home_height : float
        Z0, the height of O_B with every rod at mid-stroke (m).
    stroke_margin : float
        Distance from the end stops that the kinematics refuses (m).
    max_tilt : float
        Largest |roll| and |pitch| accepted (rad).
    """
    base_joints: np.ndarray
    platform_joints: np.ndarray
    revolute_axes: np.ndarray
    base_radius: float
    platform_radius: float
    mid_stroke_length: float
    half_stroke: float
    home_height: float
    stroke_margin: float
    max_tilt: float

    @classmethod
    def from_config(cls, geometry: GeometryConfig, cylinder: CylinderConfig) -> "PlatformGeometry":
        """Build the geometry from the platform configuration.

        Parameters
        ----------
        geometry : GeometryConfig
            platform.yaml ``geometry``: r_A, r_B, L_0, leg angles, margins.
        cylinder : CylinderConfig
            platform.yaml ``cylinder``: the stroke L.

        Returns
        -------
        PlatformGeometry
            Legs at ``leg_angles`` about z, A_1 and B_1 on the x axis, tangential revolute axes
            (docs/equations.md, Eq. 2).

        Raises
        ------
        WorkspaceError
            If L_0 does not exceed |r_A - r_B| (no home pose).
        """
        angles = np.asarray(geometry.leg_angles, dtype=float)
        radial = np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
        tangential = np.stack([-np.sin(angles), np.cos(angles), np.zeros(3)], axis=1)
        offset = geometry.base_radius - geometry.platform_radius
        if abs(offset) >= geometry.mid_stroke_length:
            raise WorkspaceError(
                f"geometry.mid_stroke_length = {geometry.mid_stroke_length:g} m: must exceed "
                f"|r_A - r_B| = {abs(offset):g} m")
        home_height = float(np.sqrt(geometry.mid_stroke_length ** 2 - offset ** 2))
        return cls(base_joints=geometry.base_radius * radial,
                   platform_joints=geometry.platform_radius * radial,
                   revolute_axes=tangential,
                   base_radius=geometry.base_radius,
                   platform_radius=geometry.platform_radius,
                   mid_stroke_length=geometry.mid_stroke_length,
                   half_stroke=cylinder.stroke / 2.0,
                   home_height=home_height,
                   stroke_margin=geometry.stroke_margin,
                   max_tilt=geometry.max_tilt)

    @property
    def rod_limit(self) -> float:
        """Largest |l_i| the kinematics accepts: half stroke minus the safety margin."""
        return self.half_stroke - self.stroke_margin


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(b: float) -> np.ndarray:
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(g: float) -> np.ndarray:
    c, s = np.cos(g), np.sin(g)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _drx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def _dry(b: float) -> np.ndarray:
    c, s = np.cos(b), np.sin(b)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _drz(g: float) -> np.ndarray:
    c, s = np.cos(g), np.sin(g)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def rotation_matrix(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Eq. (1): the board's orientation, R = Rx(alpha) Ry(beta) Rz(gamma) (Tait-Bryan).

    Parameters
    ----------
    alpha, beta, gamma : float
        Roll, pitch and yaw (rad).

    Returns
    -------
    ndarray, shape (3, 3)
        Rotation from the board frame to the base frame.
    """
    return _rx(alpha) @ _ry(beta) @ _rz(gamma)


def parasitic_motion(alpha: float, beta: float, platform_radius: float) -> tuple[float, float, float]:
    """Eq. (2): the parasitic x, y and yaw that the leg-plane constraints impose for roll and pitch.

    Exact under the conventions of docs/equations.md, Eq. 2 (A_1, B_1 on the x axis, legs at
    0/120/240 deg, tangential revolute axes); ``tests/test_kinematics.py`` checks the plane
    condition directly.

    Parameters
    ----------
    alpha, beta : float
        Roll and pitch (rad).
    platform_radius : float
        r_B (m).

    Returns
    -------
    x, y : float
        Parasitic position of O_B in the base frame (m).
    gamma : float
        Parasitic yaw (rad).
    """
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    gamma = -np.arctan(sa * sb / (ca + cb))
    sg, cg = np.sin(gamma), np.cos(gamma)
    y = platform_radius * cb * sg
    x = 0.5 * platform_radius * (cb * cg + sa * sb * sg - ca * cg)
    return float(x), float(y), float(gamma)


def _parasitic_partials(alpha: float, beta: float, platform_radius: float):
    """Partial derivatives of Eq. (2) with respect to alpha and beta: (x, y, gamma) and their d/da, d/db."""
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    den = ca + cb
    u = sa * sb / den
    gamma = -np.arctan(u)
    common = (1.0 + ca * cb) / den ** 2 / (1.0 + u * u)
    g_a, g_b = -sb * common, -sa * common
    sg, cg = np.sin(gamma), np.cos(gamma)
    r = platform_radius
    x_a = 0.5 * r * (-cb * sg * g_a + ca * sb * sg + sa * sb * cg * g_a + sa * cg + ca * sg * g_a)
    x_b = 0.5 * r * (-sb * cg - cb * sg * g_b + sa * cb * sg + sa * sb * cg * g_b + ca * sg * g_b)
    y_a = r * cb * cg * g_a
    y_b = r * (-sb * sg + cb * cg * g_b)
    return gamma, (x_a, y_a, g_a), (x_b, y_b, g_b)


def _as_posture(posture) -> np.ndarray:
    q = np.asarray(posture, dtype=float)
    if q.shape != (3,):
        raise ValueError(f"posture: expected [roll, pitch, heave], got shape {q.shape}")
    for i, name in enumerate(("roll", "pitch", "heave")):
        if not np.isfinite(q[i]):
            raise ValueError(f"posture.{name}: must be finite, got {q[i]}")
    return q


def platform_pose(geom: PlatformGeometry, posture) -> tuple[np.ndarray, np.ndarray]:
    """Position of O_B (base frame) and orientation R of the board for a posture (Eqs. 1-2).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    position : ndarray, shape (3,)
        P_OB = [x, y, Z0 + z] in the base frame (m), parasitic x and y included.
    rotation : ndarray, shape (3, 3)
        R of Eq. (1) with the parasitic yaw.
    """
    alpha, beta, heave = _as_posture(posture)
    x, y, gamma = parasitic_motion(alpha, beta, geom.platform_radius)
    return np.array([x, y, geom.home_height + heave]), rotation_matrix(alpha, beta, gamma)


def full_pose(geom: PlatformGeometry, posture) -> np.ndarray:
    """[X, Y, Z, alpha, beta, gamma] of the board, parasitic components included.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (6,)
        Position of O_B in the base frame (m) and the Tait-Bryan angles (rad).
    """
    alpha, beta, heave = _as_posture(posture)
    x, y, gamma = parasitic_motion(alpha, beta, geom.platform_radius)
    return np.array([x, y, geom.home_height + heave, alpha, beta, gamma])


def leg_vectors(geom: PlatformGeometry, posture) -> np.ndarray:
    """Eq. (3): rows L_i = R b_i + P_OB - A_i, from the base joint to the spherical joint.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (3, 3)
        Row i is L_i in the base frame (m).
    """
    position, rotation = platform_pose(geom, posture)
    return geom.platform_joints @ rotation.T + position - geom.base_joints


def leg_directions(geom: PlatformGeometry, posture) -> np.ndarray:
    """Rows n_i: unit vectors of the legs (A_i -> B_i).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (3, 3)
        Row i is n_i = L_i / |L_i| (base frame).
    """
    legs = leg_vectors(geom, posture)
    return legs / np.linalg.norm(legs, axis=1, keepdims=True)


def check_posture(geom: PlatformGeometry, posture) -> np.ndarray:
    """Refuse a posture outside the tilt limit; returns it as an array.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (3,)
        The posture.

    Raises
    ------
    ValueError
        If the posture is not three finite numbers.
    WorkspaceError
        If |roll| or |pitch| exceeds ``geom.max_tilt``; the message names the axis.
    """
    q = _as_posture(posture)
    for i, name in enumerate(("roll", "pitch")):
        if abs(q[i]) > geom.max_tilt:
            raise WorkspaceError(f"posture.{name} = {q[i]:.4f} rad: outside the workspace "
                                 f"(|{name}| <= {geom.max_tilt:.4f} rad)")
    return q


def check_rod_positions(geom: PlatformGeometry, rods) -> np.ndarray:
    """Refuse rod positions that are not finite or beyond +-(L/2 - margin).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    rods : array_like, shape (3,)
        Rod positions l_i (m), 0 at mid-stroke.

    Returns
    -------
    ndarray, shape (3,)
        The rod positions.

    Raises
    ------
    ValueError
        If there are not three finite values.
    WorkspaceError
        If a rod lies beyond ``geom.rod_limit``; the message names the leg.
    """
    rods = np.asarray(rods, dtype=float)
    if rods.shape != (3,):
        raise ValueError(f"rod_position: expected 3 values, got shape {rods.shape}")
    for i, value in enumerate(rods):
        if not np.isfinite(value):
            raise ValueError(f"rod_position[{i}]: must be finite, got {value}")
        if abs(value) > geom.rod_limit:
            raise WorkspaceError(f"rod_position[{i}] = {value * 1e3:.2f} mm: outside the stroke "
                                 f"(|l| <= {geom.rod_limit * 1e3:.1f} mm)")
    return rods


def inverse_kinematics(geom: PlatformGeometry, posture, check: bool = True) -> np.ndarray:
    """Eq. (3): rod positions l_i = |L_i| - L_0 for a posture (parasitic motion included).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.
    check : bool
        Refuse a posture outside the tilt limit or a rod outside its stroke (minus the configured
        margin) with :class:`WorkspaceError`, naming the axis or leg.

    Returns
    -------
    ndarray, shape (3,)
        Rod positions l_i (m), 0 at mid-stroke.
    """
    q = check_posture(geom, posture) if check else _as_posture(posture)
    rods = np.linalg.norm(leg_vectors(geom, q), axis=1) - geom.mid_stroke_length
    if check:
        for i, value in enumerate(rods):
            if abs(value) > geom.rod_limit:
                raise WorkspaceError(
                    f"leg {i + 1}: rod position {value * 1e3:.2f} mm for posture "
                    f"(roll {q[0]:.4f} rad, pitch {q[1]:.4f} rad, heave {q[2] * 1e3:.1f} mm) is "
                    f"outside the stroke (|l| <= {geom.rod_limit * 1e3:.1f} mm)")
    return rods


def _position_partials(geom: PlatformGeometry, q: np.ndarray):
    """d(P_OB)/dq (3x3), dR/dalpha, dR/dbeta and the parasitic partials at posture q."""
    alpha, beta, _ = q
    gamma, (x_a, y_a, g_a), (x_b, y_b, g_b) = _parasitic_partials(alpha, beta, geom.platform_radius)
    rx, ry, rz = _rx(alpha), _ry(beta), _rz(gamma)
    rz_dot = _drz(gamma)
    d_alpha = _drx(alpha) @ ry @ rz + rx @ ry @ rz_dot * g_a
    d_beta = rx @ _dry(beta) @ rz + rx @ ry @ rz_dot * g_b
    dp = np.array([[x_a, x_b, 0.0], [y_a, y_b, 0.0], [0.0, 0.0, 1.0]])
    return dp, d_alpha, d_beta, (g_a, g_b), (rx, ry, rz)


def velocity_jacobian(geom: PlatformGeometry, posture) -> np.ndarray:
    """J with l_dot = J q_dot, q = [roll, pitch, heave]; the parasitic motion's partials included.

    Row i is n_i^T dB_i/dq, where B_i = P_OB(q) + R(q) b_i.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (3, 3)
        J in m/rad (roll and pitch columns) and m/m (heave column).
    """
    q = _as_posture(posture)
    dp, d_alpha, d_beta, _, _ = _position_partials(geom, q)
    directions = leg_directions(geom, q)
    jac = np.empty((3, 3))
    for i, b in enumerate(geom.platform_joints):
        d_joint = dp + np.column_stack([d_alpha @ b, d_beta @ b, np.zeros(3)])
        jac[i] = directions[i] @ d_joint
    return jac


def twist_jacobian(geom: PlatformGeometry, posture) -> np.ndarray:
    """T (6x3) with [v_OB; omega] = T q_dot in the base frame.

    omega = alpha_dot e_x + Rx(alpha) beta_dot e_y + Rx(alpha) Ry(beta) gamma_dot e_z, with
    gamma_dot from Eq. (2)'s partials.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (6, 3)
        Rows 0-2: the velocity of O_B (m/s per unit q_dot); rows 3-5: the angular velocity (rad/s
        per unit q_dot).
    """
    q = _as_posture(posture)
    dp, _, _, (g_a, g_b), (rx, ry, _) = _position_partials(geom, q)
    e_z_rotated = rx @ ry @ np.array([0.0, 0.0, 1.0])
    omega = np.column_stack([np.array([1.0, 0.0, 0.0]) + e_z_rotated * g_a,
                             rx @ np.array([0.0, 1.0, 0.0]) + e_z_rotated * g_b,
                             np.zeros(3)])
    return np.vstack([dp, omega])


def force_jacobian(geom: PlatformGeometry, posture) -> np.ndarray:
    """G (6x3): the wrench about O_B (base frame) of leg forces F along n_i, W = G F.

    Column i is [n_i; r_i x n_i] with r_i = R b_i. By virtual work, J = G^T T (tested).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    ndarray, shape (6, 3)
        Force rows (N per N of leg force) and torque rows (N m per N).
    """
    q = _as_posture(posture)
    _, rotation = platform_pose(geom, q)
    directions = leg_directions(geom, q)
    arms = geom.platform_joints @ rotation.T
    return np.vstack([directions.T, np.cross(arms, directions).T])


def jacobian_condition(geom: PlatformGeometry, posture) -> float:
    """Condition number of the velocity Jacobian: large near a singular pose.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    posture : array_like, shape (3,)
        [roll alpha (rad), pitch beta (rad), heave z (m)], z from the home height.

    Returns
    -------
    float
        cond(J) (2-norm); about 6.4 at home for the packaged geometry.
    """
    return float(np.linalg.cond(velocity_jacobian(geom, posture)))


def forward_kinematics(geom: PlatformGeometry, rods, guess=None, tol: float = 1e-12,
                       max_iter: int = 50) -> np.ndarray:
    """Posture from the three rod positions (Newton on Eq. 3 with the analytic Jacobian).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform (:meth:`PlatformGeometry.from_config`).
    rods : array_like, shape (3,)
        Rod positions l_i (m); beyond the stroke they are refused (:class:`WorkspaceError`).
    guess : array_like, shape (3,), optional
        Starting posture [roll (rad), pitch (rad), heave (m)]; default the home pose.
    tol : float
        Convergence tolerance on the rod positions (m).
    max_iter : int
        Newton iterations before :class:`KinematicsError` is raised.

    Returns
    -------
    ndarray, shape (3,)
        [roll (rad), pitch (rad), heave (m)].
    """
    target = check_rod_positions(geom, rods)
    q = np.zeros(3) if guess is None else _as_posture(guess).copy()
    for _ in range(max_iter):
        residual = inverse_kinematics(geom, q, check=False) - target
        if np.max(np.abs(residual)) < tol:
            return check_posture(geom, q)
        step = np.linalg.solve(velocity_jacobian(geom, q), residual)
        # Damp large first steps so that a poor guess cannot jump over the tilt range.
        largest = np.max(np.abs(step[:2]))
        if largest > 0.2:
            step *= 0.2 / largest
        q = q - step
    raise KinematicsError(f"forward kinematics did not converge for rod positions "
                          f"{np.array2string(target * 1e3, precision=3)} mm within {max_iter} "
                          f"iterations (residual {np.max(np.abs(residual)):.3g} m, tolerance {tol:g} m)")
