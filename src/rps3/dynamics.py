"""Constrained rigid-body dynamics of the moving board (+ seat load) of the 3-RPS platform.

Model (the plant's, deliberately richer than the controller's Eq. 6):

* the board with its load is one rigid body with 6 coordinates: the position P of O_B and the
  Tait-Bryan angles (alpha, beta, gamma) of Eq. (1); velocities are v = dP/dt and the angular
  velocity omega, both in the base frame;
* each leg's revolute joint at A_i (axis u_i, horizontal and tangential) with the spherical joint at
  B_i leaves one scalar holonomic constraint per leg, u_i . (P + R b_i) = 0 (B_i stays in its leg's
  vertical plane through O_A; u_i . A_i = 0). The three constraints are enforced by Lagrange
  multipliers in a 9x9 KKT solve with Baumgarte stabilisation, so the parasitic x, y and yaw of
  Eq. (2) are not imposed but *emerge* from the constraint forces (a test compares them with Eq. 2);
* Newton-Euler about O_B with the centre of mass at c = R c_b (Eqs. 25-26 of the paper, which
  the identification inverts):
  ``[[m I, -m[c]x], [m[c]x, I_P]] [a; omega_dot] = W - [m omega x (omega x c); omega x (I_P omega)]``;
* the leg forces act along n_i at B_i (wrench columns [n_i; r_i x n_i], r_i = R b_i); each leg's
  piston and rod (``cylinder.moving_mass``) is an axial inertia with kinetic energy
  1/2 m_rod l_dot_i^2, l_dot_i = n_i . v_Bi, whose acceleration
  l_ddot_i = n_i . a_Bi + (|v_Bi|^2 - l_dot_i^2)/|L_i| is eliminated into the board's equations
  (adds m_rod J_i^T J_i to the mass matrix), so the total energy is conserved exactly; the rod's
  weight is lumped at B_i (a conservative choice: in reality part of it rests on the barrel).

The numba kernels below work on preallocated arrays (no allocation on the 1 kHz path).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .config.platform import LoadConfig, RigidBodyConfig


def combined_mass_properties(board: RigidBodyConfig, *loads: LoadConfig):
    """Mass, first moment and inertia about O_B (board frame) of the board + seat loads.

    The board is Table 2's (first moment and inertia about O_B); each load is a body of mass m_L at
    ``com_offset`` with radii of gyration k about its own centre (inertia diag(m_L k^2)), moved to
    O_B with the parallel-axis theorem m_L (|c|^2 I - c c^T).

    Parameters
    ----------
    board : RigidBodyConfig
        The empty board (platform.yaml ``board``).
    *loads : LoadConfig
        Seat loads on the board (platform.yaml ``loads``).

    Returns
    -------
    mass : float
        Total mass (kg).
    first_moment : ndarray, shape (3,)
        m c_b about O_B, board frame (kg m).
    inertia : ndarray, shape (3, 3)
        Inertia tensor about O_B, board frame (kg m^2).

    Raises
    ------
    ValueError
        If the combined inertia is not positive definite.
    """
    i11, i12, i13, i22, i23, i33 = board.inertia
    inertia = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]], dtype=float)
    first_moment = np.asarray(board.first_moment, dtype=float)
    mass = board.mass
    for load in loads:
        c = np.asarray(load.com_offset, dtype=float)
        k = np.asarray(load.radius_of_gyration, dtype=float)
        inertia = inertia + load.mass * np.diag(k * k) + load.mass * (c @ c * np.eye(3) - np.outer(c, c))
        first_moment = first_moment + load.mass * c
        mass += load.mass
    if not np.all(np.linalg.eigvalsh(inertia) > 0.0):
        raise ValueError("board.inertia with the loads: the inertia tensor about O_B is not positive "
                         "definite")
    return mass, first_moment, inertia


@njit(cache=True, error_model="numpy")
def rotation_into(alpha: float, beta: float, gamma: float, out) -> None:
    """Eq. (1) R = Rx(alpha) Ry(beta) Rz(gamma), written into ``out``.

    Parameters
    ----------
    alpha, beta, gamma : float
        Roll, pitch and yaw (rad).
    out : ndarray, shape (3, 3)
        Receives R.
    """
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    out[0, 0] = cb * cg
    out[0, 1] = -cb * sg
    out[0, 2] = sb
    out[1, 0] = ca * sg + sa * sb * cg
    out[1, 1] = ca * cg - sa * sb * sg
    out[1, 2] = -sa * cb
    out[2, 0] = sa * sg - ca * sb * cg
    out[2, 1] = cg * sa + ca * sb * sg
    out[2, 2] = ca * cb


@njit(cache=True, error_model="numpy")
def angle_rates(alpha: float, beta: float, wx: float, wy: float, wz: float) -> tuple:
    """Tait-Bryan rates from the base-frame angular velocity.

    omega = alpha_dot e_x + beta_dot Rx e_y + gamma_dot Rx Ry e_z, inverted (singular at
    |beta| = 90 deg, far outside the workspace).

    Parameters
    ----------
    alpha, beta : float
        Roll and pitch (rad).
    wx, wy, wz : float
        Angular velocity in the base frame (rad/s).

    Returns
    -------
    tuple of float
        (alpha_dot, beta_dot, gamma_dot) in rad/s.
    """
    ca, sa = math.cos(alpha), math.sin(alpha)
    gamma_rate = (-sa * wy + ca * wz) / math.cos(beta)
    beta_rate = ca * wy + sa * wz
    alpha_rate = wx - math.sin(beta) * gamma_rate
    return alpha_rate, beta_rate, gamma_rate


@njit(cache=True, error_model="numpy")
def solve_kkt(kkt) -> None:
    """Solve the 9x9 KKT system [[M, C^T], [C, 0]] [a; mu] = [r; gamma] in place (a in kkt[0:6, 9]).

    M (6x6, symmetric positive definite: the board's mass matrix plus the rods' J^T J) is factored by
    Cholesky and the constraints by their 3x3 Schur complement C M^-1 C^T, which is positive definite
    while the legs' planes are independent (everywhere in the workspace). Twice as fast as pivoted
    Gaussian elimination of the whole system, which matters at 40 solves per 1 ms step.
    Only the lower triangle of M is read; rows 6-8 give C and gamma.

    Parameters
    ----------
    kkt : ndarray, shape (9, 10)
        The KKT system [[M, C^T], [C, 0]] | [r; gamma], modified in place (SI: kg, kg m, kg m^2;
        right-hand side in N and N m).
        On return kkt[0:6, 9] holds [a; omega_dot] (m/s^2, rad/s^2) and kkt[6:9, 9] the multipliers.
    """
    # Cholesky M = L L^T, L in the lower triangle
    for j in range(6):
        d = kkt[j, j]
        for p in range(j):
            d -= kkt[j, p] * kkt[j, p]
        d = math.sqrt(d)
        kkt[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, 6):
            acc = kkt[i, j]
            for p in range(j):
                acc -= kkt[i, p] * kkt[j, p]
            kkt[i, j] = acc * inv
    # Y = M^-1 [C^T, r]: columns 6..9, forward then backward substitution
    for col in range(6, 10):
        for i in range(6):
            acc = kkt[i, col]
            for p in range(i):
                acc -= kkt[i, p] * kkt[p, col]
            kkt[i, col] = acc / kkt[i, i]
        for i in range(5, -1, -1):
            acc = kkt[i, col]
            for p in range(i + 1, 6):
                acc -= kkt[p, i] * kkt[p, col]
            kkt[i, col] = acc / kkt[i, i]
    # Schur complement S mu = C Y_r - gamma
    s00 = s01 = s02 = s11 = s12 = s22 = 0.0
    b0 = -kkt[6, 9]
    b1 = -kkt[7, 9]
    b2 = -kkt[8, 9]
    for a in range(6):
        c0, c1, c2 = kkt[6, a], kkt[7, a], kkt[8, a]
        y0, y1, y2, yr = kkt[a, 6], kkt[a, 7], kkt[a, 8], kkt[a, 9]
        s00 += c0 * y0
        s01 += c0 * y1
        s02 += c0 * y2
        s11 += c1 * y1
        s12 += c1 * y2
        s22 += c2 * y2
        b0 += c0 * yr
        b1 += c1 * yr
        b2 += c2 * yr
    # 3x3 symmetric solve by cofactors
    m00 = s11 * s22 - s12 * s12
    m01 = s02 * s12 - s01 * s22
    m02 = s01 * s12 - s02 * s11
    m11 = s00 * s22 - s02 * s02
    m12 = s01 * s02 - s00 * s12
    m22 = s00 * s11 - s01 * s01
    inv_det = 1.0 / (s00 * m00 + s01 * m01 + s02 * m02)
    mu0 = (m00 * b0 + m01 * b1 + m02 * b2) * inv_det
    mu1 = (m01 * b0 + m11 * b1 + m12 * b2) * inv_det
    mu2 = (m02 * b0 + m12 * b1 + m22 * b2) * inv_det
    for a in range(6):
        kkt[a, 9] -= kkt[a, 6] * mu0 + kkt[a, 7] * mu1 + kkt[a, 8] * mu2


@njit(cache=True, error_model="numpy")
def rigid_body_block(kkt, rot, mass: float, first_moment_b, inertia_b, omega, gravity: float) -> None:
    """Fill rows 0-5 of the KKT system: mass matrix about O_B and gravity minus bias (Eqs. 25-26).

    Columns 0-5 get M6 = [[m I, -[s]x], [[s]x, I_P]] (s = R m c_b, I_P = R I_b R^T); the last
    column gets [m g; s x g] - [omega x (omega x s); omega x (I_P omega)], g = (0, 0, -gravity).
    Rows 6.. are left untouched; columns 6-8 of rows 0-5 are zeroed for the constraints.

    Parameters
    ----------
    kkt : ndarray, shape (9, 10)
        The KKT system [[M, C^T], [C, 0]] | [r; gamma], modified in place (SI: kg, kg m, kg m^2;
        right-hand side in N and N m).
    rot : ndarray, shape (3, 3)
        R, board to base frame.
    mass : float
        m (kg).
    first_moment_b : ndarray, shape (3,)
        m c_b in the board frame (kg m).
    inertia_b : ndarray, shape (3, 3)
        I_b about O_B in the board frame (kg m^2).
    omega : ndarray, shape (3,)
        Angular velocity, base frame (rad/s).
    gravity : float
        |g| (m/s^2), acting along -z.
    """
    n = kkt.shape[1] - 1
    s0 = rot[0, 0] * first_moment_b[0] + rot[0, 1] * first_moment_b[1] + rot[0, 2] * first_moment_b[2]
    s1 = rot[1, 0] * first_moment_b[0] + rot[1, 1] * first_moment_b[1] + rot[1, 2] * first_moment_b[2]
    s2 = rot[2, 0] * first_moment_b[0] + rot[2, 1] * first_moment_b[1] + rot[2, 2] * first_moment_b[2]
    for row in range(6):
        for col in range(n + 1):
            kkt[row, col] = 0.0
    for k in range(3):
        kkt[k, k] = mass
    # -[s]x in the upper right, [s]x in the lower left
    kkt[0, 4], kkt[0, 5] = s2, -s1
    kkt[1, 3], kkt[1, 5] = -s2, s0
    kkt[2, 3], kkt[2, 4] = s1, -s0
    kkt[3, 1], kkt[3, 2] = -s2, s1
    kkt[4, 0], kkt[4, 2] = s2, -s0
    kkt[5, 0], kkt[5, 1] = -s1, s0
    # I_P = R I_b R^T
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for p in range(3):
                rp = rot[a, p]
                for q in range(3):
                    acc += rp * inertia_b[p, q] * rot[b, q]
            kkt[3 + a, 3 + b] = acc
    wx, wy, wz = omega[0], omega[1], omega[2]
    w_dot_s = wx * s0 + wy * s1 + wz * s2
    w2 = wx * wx + wy * wy + wz * wz
    iw0 = kkt[3, 3] * wx + kkt[3, 4] * wy + kkt[3, 5] * wz
    iw1 = kkt[4, 3] * wx + kkt[4, 4] * wy + kkt[4, 5] * wz
    iw2 = kkt[5, 3] * wx + kkt[5, 4] * wy + kkt[5, 5] * wz
    g = -gravity
    kkt[0, n] = -(wx * w_dot_s - s0 * w2)
    kkt[1, n] = -(wy * w_dot_s - s1 * w2)
    kkt[2, n] = mass * g - (wz * w_dot_s - s2 * w2)
    # s x g with g = (0, 0, g): (s1 g, -s0 g, 0)
    kkt[3, n] = s1 * g - (wy * iw2 - wz * iw1)
    kkt[4, n] = -s0 * g - (wz * iw0 - wx * iw2)
    kkt[5, n] = -(wx * iw1 - wy * iw0)


@njit(cache=True, error_model="numpy")
def add_point_force(kkt, arm, fx: float, fy: float, fz: float) -> None:
    """Add a force applied at O_B + arm to the right-hand side (force and its moment about O_B).

    Parameters
    ----------
    kkt : ndarray, shape (9, 10)
        The KKT system [[M, C^T], [C, 0]] | [r; gamma], modified in place (SI: kg, kg m, kg m^2;
        right-hand side in N and N m).
    arm : ndarray, shape (3,)
        Point of application relative to O_B, base frame (m).
    fx, fy, fz : float
        The force, base frame (N).
    """
    n = kkt.shape[1] - 1
    kkt[0, n] += fx
    kkt[1, n] += fy
    kkt[2, n] += fz
    kkt[3, n] += arm[1] * fz - arm[2] * fy
    kkt[4, n] += arm[2] * fx - arm[0] * fz
    kkt[5, n] += arm[0] * fy - arm[1] * fx


@njit(cache=True, error_model="numpy")
def add_leg(kkt, arm, direction, axial_force: float, rod_mass: float, rod_bias: float) -> None:
    """Add one leg: the axial force along n_i at B_i and the rod's axial inertia.

    With J_i = [n_i; r_i x n_i] and l_ddot_i = J_i . [a; omega_dot] + rod_bias, the rod's equation
    m_rod l_ddot_i = F_i - F_transmitted gives M += m_rod J_i J_i^T, rhs += J_i (F_i - m_rod rod_bias).

    Parameters
    ----------
    kkt : ndarray, shape (9, 10)
        The KKT system [[M, C^T], [C, 0]] | [r; gamma], modified in place (SI: kg, kg m, kg m^2;
        right-hand side in N and N m).
    arm : ndarray, shape (3,)
        r_i = R b_i, from O_B to B_i, base frame (m).
    direction : ndarray, shape (3,)
        n_i, the leg's unit vector.
    axial_force : float
        F_i along n_i (N): pressure force minus friction and end stop.
    rod_mass : float
        m_rod, the piston and rod's moving mass (kg).
    rod_bias : float
        The velocity-product part of l_ddot_i (m/s^2).
    """
    n = kkt.shape[1] - 1
    j0, j1, j2 = direction[0], direction[1], direction[2]
    j3 = arm[1] * j2 - arm[2] * j1
    j4 = arm[2] * j0 - arm[0] * j2
    j5 = arm[0] * j1 - arm[1] * j0
    net = axial_force - rod_mass * rod_bias
    kkt[0, n] += j0 * net
    kkt[1, n] += j1 * net
    kkt[2, n] += j2 * net
    kkt[3, n] += j3 * net
    kkt[4, n] += j4 * net
    kkt[5, n] += j5 * net
    if rod_mass != 0.0:
        for a in range(6):
            ja = j0 if a == 0 else j1 if a == 1 else j2 if a == 2 else j3 if a == 3 else j4 if a == 4 else j5
            scaled = rod_mass * ja
            kkt[a, 0] += scaled * j0
            kkt[a, 1] += scaled * j1
            kkt[a, 2] += scaled * j2
            kkt[a, 3] += scaled * j3
            kkt[a, 4] += scaled * j4
            kkt[a, 5] += scaled * j5


@njit(cache=True, error_model="numpy")
def add_plane_constraint(kkt, index: int, arm, axis, rhs: float) -> None:
    """Constraint row 6+index: [u_i; r_i x u_i] . [a; omega_dot] = rhs, and its transpose column.

    Parameters
    ----------
    kkt : ndarray, shape (9, 10)
        The KKT system [[M, C^T], [C, 0]] | [r; gamma], modified in place (SI: kg, kg m, kg m^2;
        right-hand side in N and N m).
    index : int
        Leg index i (0, 1, 2).
    arm : ndarray, shape (3,)
        r_i = R b_i, base frame (m).
    axis : ndarray, shape (3,)
        u_i, the leg's revolute axis.
    rhs : float
        Right-hand side: velocity products and Baumgarte stabilisation (m/s^2).
    """
    n = kkt.shape[1] - 1
    row = 6 + index
    c0, c1, c2 = axis[0], axis[1], axis[2]
    c3 = arm[1] * c2 - arm[2] * c1
    c4 = arm[2] * c0 - arm[0] * c2
    c5 = arm[0] * c1 - arm[1] * c0
    kkt[row, 0], kkt[row, 1], kkt[row, 2] = c0, c1, c2
    kkt[row, 3], kkt[row, 4], kkt[row, 5] = c3, c4, c5
    kkt[0, row], kkt[1, row], kkt[2, row] = c0, c1, c2
    kkt[3, row], kkt[4, row], kkt[5, row] = c3, c4, c5
    for b in range(6, n):
        kkt[row, b] = 0.0
    kkt[row, n] = rhs


def kinetic_energy(rot: np.ndarray, mass: float, first_moment_b: np.ndarray, inertia_b: np.ndarray,
                   velocity: np.ndarray, omega: np.ndarray) -> float:
    """1/2 [v; omega]^T M6 [v; omega] of the board + load (reference quantity for tests).

    Parameters
    ----------
    rot : ndarray, shape (3, 3)
        R, board to base frame.
    mass : float
        m (kg).
    first_moment_b : ndarray, shape (3,)
        m c_b in the board frame (kg m).
    inertia_b : ndarray, shape (3, 3)
        I_b about O_B in the board frame (kg m^2).
    velocity : ndarray, shape (3,)
        Velocity of O_B, base frame (m/s).
    omega : ndarray, shape (3,)
        Angular velocity, base frame (rad/s).

    Returns
    -------
    float
        Kinetic energy (J).
    """
    s = rot @ first_moment_b
    inertia = rot @ inertia_b @ rot.T
    return float(0.5 * mass * velocity @ velocity + velocity @ np.cross(omega, s)
                 + 0.5 * omega @ inertia @ omega)
