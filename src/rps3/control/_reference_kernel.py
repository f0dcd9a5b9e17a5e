"""Scalar numba kernel of the controller's rigid-body model at one reference sample.

The same equations as :mod:`rps3.kinematics` (Eqs. 1-3 with the parasitic motion of Eq. 2, the
velocity and twist Jacobians) and :func:`rps3.control.nominal.joint_space_dynamics` (Newton-Euler
of the board about O_B, Eqs. 25-26, mapped onto the legs by virtual power), written on scalars so
that one evaluation costs tens of microseconds instead of milliseconds of small-array NumPy: it
runs inside the 1 kHz loop while the controller rejoins its plan (nominal.OnlineReferenceDynamics).
tests/test_rejoin.py compares every piece with the NumPy functions.

Packed constants: ``geo`` = [r_B, Z_0, L_0, A_1 (3), A_2, A_3, b_1 (3), b_2, b_3] (21 values);
``body`` = [m, m c (3, board frame), I11 I12 I13 I22 I23 I33 (about O_B, board frame), g, m_rod].
"""
from __future__ import annotations

import math

import numba
import numpy as np

G_RB, G_Z0, G_L0, G_BASE, G_PLAT = 0, 1, 2, 3, 12
N_GEO = 21
B_MASS, B_MC, B_INERTIA, B_GRAVITY, B_ROD = 0, 1, 4, 10, 11
N_BODY = 12


def pack_geometry(geom) -> np.ndarray:
    out = np.zeros(N_GEO)
    out[G_RB], out[G_Z0], out[G_L0] = geom.platform_radius, geom.home_height, geom.mid_stroke_length
    out[G_BASE:G_BASE + 9] = np.asarray(geom.base_joints, float).ravel()
    out[G_PLAT:G_PLAT + 9] = np.asarray(geom.platform_joints, float).ravel()
    return out


def pack_body(body, gravity: float, rod_mass: float) -> np.ndarray:
    out = np.zeros(N_BODY)
    out[B_MASS] = body.mass
    out[B_MC:B_MC + 3] = np.asarray(body.first_moment, float)
    out[B_INERTIA:B_INERTIA + 6] = np.asarray(body.inertia, float)
    out[B_GRAVITY], out[B_ROD] = gravity, rod_mass
    return out


@numba.njit(cache=True)
def _mm(a, b):
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            s = 0.0
            for k in range(a.shape[1]):
                s += a[i, k] * b[k, j]
            out[i, j] = s
    return out


@numba.njit(cache=True)
def _mv(a, v):
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        s = 0.0
        for k in range(a.shape[1]):
            s += a[i, k] * v[k]
        out[i] = s
    return out


@numba.njit(cache=True)
def _inv3(a):
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    out = np.empty((3, 3))
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    return out


@numba.njit(cache=True)
def _rot(axis, c, s, derivative):
    r = np.zeros((3, 3))
    if axis == 0:
        if derivative:
            r[1, 1], r[1, 2], r[2, 1], r[2, 2] = -s, -c, c, -s
        else:
            r[0, 0], r[1, 1], r[1, 2], r[2, 1], r[2, 2] = 1.0, c, -s, s, c
    elif axis == 1:
        if derivative:
            r[0, 0], r[0, 2], r[2, 0], r[2, 2] = -s, c, -c, -s
        else:
            r[0, 0], r[0, 2], r[1, 1], r[2, 0], r[2, 2] = c, s, 1.0, -s, c
    else:
        if derivative:
            r[0, 0], r[0, 1], r[1, 0], r[1, 1] = -s, -c, c, -s
        else:
            r[0, 0], r[0, 1], r[1, 0], r[1, 1], r[2, 2] = c, -s, s, c, 1.0
    return r


@numba.njit(cache=True)
def kinematics(geo, q, rods, jac, twist_jac, rot, leg_z):
    """Eqs. (1)-(3) at posture q: rod positions, J (l_dot = J q_dot), T ([v; omega] = T q_dot),
    R and the vertical components n_z of the unit legs (all written into the arrays given)."""
    alpha, beta, heave = q[0], q[1], q[2]
    r = geo[G_RB]
    sa, ca, sb, cb = math.sin(alpha), math.cos(alpha), math.sin(beta), math.cos(beta)
    den = ca + cb
    u = sa * sb / den
    gamma = -math.atan(u)                                          # Eq. (2)
    common = (1.0 + ca * cb) / den ** 2 / (1.0 + u * u)
    g_a, g_b = -sb * common, -sa * common
    sg, cg = math.sin(gamma), math.cos(gamma)
    x_a = 0.5 * r * (-cb * sg * g_a + ca * sb * sg + sa * sb * cg * g_a + sa * cg + ca * sg * g_a)
    x_b = 0.5 * r * (-sb * cg - cb * sg * g_b + sa * cb * sg + sa * sb * cg * g_b + ca * sg * g_b)
    y_a = r * cb * cg * g_a
    y_b = r * (-sb * sg + cb * cg * g_b)
    position = np.array([0.5 * r * (cb * cg + sa * sb * sg - ca * cg), r * cb * sg,
                         geo[G_Z0] + heave])
    rx, ry, rz = _rot(0, ca, sa, False), _rot(1, cb, sb, False), _rot(2, cg, sg, False)
    rxy = _mm(rx, ry)
    rot[:, :] = _mm(rxy, rz)                                       # Eq. (1)
    rxy_dz = _mm(rxy, _rot(2, cg, sg, True))
    d_alpha = _mm(_mm(_rot(0, ca, sa, True), ry), rz) + rxy_dz * g_a
    d_beta = _mm(_mm(rx, _rot(1, cb, sb, True)), rz) + rxy_dz * g_b
    for i in range(3):
        b = geo[G_PLAT + 3 * i:G_PLAT + 3 * i + 3]
        leg = _mv(rot, b) + position - geo[G_BASE + 3 * i:G_BASE + 3 * i + 3]   # Eq. (3)
        norm = math.sqrt(leg[0] ** 2 + leg[1] ** 2 + leg[2] ** 2)
        rods[i] = norm - geo[G_L0]
        n = leg / norm
        leg_z[i] = n[2]
        da, db = _mv(d_alpha, b), _mv(d_beta, b)
        jac[i, 0] = n[0] * (x_a + da[0]) + n[1] * (y_a + da[1]) + n[2] * da[2]
        jac[i, 1] = n[0] * (x_b + db[0]) + n[1] * (y_b + db[1]) + n[2] * db[2]
        jac[i, 2] = n[2]
    twist_jac[:, :] = 0.0
    twist_jac[0, 0], twist_jac[0, 1] = x_a, x_b
    twist_jac[1, 0], twist_jac[1, 1] = y_a, y_b
    twist_jac[2, 2] = 1.0
    ez = np.array([sb, -sa * cb, ca * cb])                         # Rx Ry e_z
    for k in range(3):
        twist_jac[3 + k, 0] = ez[k] * g_a
        twist_jac[3 + k, 1] = ez[k] * g_b
    twist_jac[3, 0] += 1.0
    twist_jac[4, 1] += ca                                          # Rx e_y = [0, ca, sa]
    twist_jac[5, 1] += sa


@numba.njit(cache=True)
def forward_kinematics(geo, rods, guess, tol, max_iter):
    """Newton on Eq. (3) from ``guess``; returns (posture, converged)."""
    q = guess.copy()
    l = np.empty(3)
    jac, tj, rot, nz = np.empty((3, 3)), np.empty((6, 3)), np.empty((3, 3)), np.empty(3)
    for _ in range(max_iter):
        kinematics(geo, q, l, jac, tj, rot, nz)
        worst = 0.0
        for i in range(3):
            worst = max(worst, abs(l[i] - rods[i]))
        if worst < tol:
            return q, True
        step = _mv(_inv3(jac), l - rods)
        largest = max(abs(step[0]), abs(step[1]))
        if largest > 0.2:               # as kinematics.forward_kinematics: no jump over the tilt range
            step *= 0.2 / largest
        q = q - step
    return q, False


@numba.njit(cache=True)
def _skew(a):
    s = np.zeros((3, 3))
    s[0, 1], s[0, 2], s[1, 2] = -a[2], a[1], -a[0]
    s[1, 0], s[2, 0], s[2, 1] = a[2], -a[1], a[0]
    return s


@numba.njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@numba.njit(cache=True)
def joint_space_dynamics(body, rot, jac, twist_jac, leg_z, q_dot, twist_dot, rod_acceleration,
                         mass_out, force_out, static_out):
    """nominal.joint_space_dynamics at one sample: M_e (3x3), F (with gravity) and F_static."""
    m, g = body[B_MASS], body[B_GRAVITY]
    i6 = body[B_INERTIA:B_INERTIA + 6]
    inertia_b = np.array([[i6[0], i6[1], i6[2]], [i6[1], i6[3], i6[4]], [i6[2], i6[4], i6[5]]])
    mc = _mv(rot, body[B_MC:B_MC + 3])
    inertia = _mm(_mm(rot, inertia_b), rot.T.copy())
    m6 = np.zeros((6, 6))
    sk = _skew(mc)
    for i in range(3):
        m6[i, i] = m
        for j in range(3):
            m6[i, 3 + j] = -sk[i, j]
            m6[3 + i, j] = sk[i, j]
            m6[3 + i, 3 + j] = inertia[i, j]
    twist = _mv(twist_jac, q_dot)
    omega = twist[3:].copy()
    g_vec = np.array([0.0, 0.0, -g])
    gravity_wrench = np.empty(6)
    gravity_wrench[:3] = m * g_vec
    gravity_wrench[3:] = _cross(mc, g_vec)
    wrench = _mv(m6, twist_dot) - gravity_wrench
    wrench[:3] += _cross(omega, _cross(omega, mc))
    wrench[3:] += _cross(omega, _mv(inertia, omega))
    jinv = _inv3(jac)
    kin = _mm(twist_jac, jinv)
    mass_out[:, :] = _mm(_mm(kin.T.copy(), m6), kin)
    map_t = kin.T.copy()                                           # J^-T T^T
    force_out[:] = _mv(map_t, wrench)
    static_out[:] = -_mv(map_t, gravity_wrench)
    rod_mass = body[B_ROD]
    if rod_mass > 0.0:
        for i in range(3):
            mass_out[i, i] += rod_mass
            force_out[i] += rod_mass * (rod_acceleration[i] + g * leg_z[i])
            static_out[i] += rod_mass * g * leg_z[i]


@numba.njit(cache=True)
def _motion_state(geo, body, x, v, a, guess, eps, posture_out, mass_out, force_out, static_out,
                  jac, tj, rot, nz, q_dot_out):
    """G(x, x', x''): the model at the joint motion (x, x', x''); False if FK did not converge."""
    q, ok = forward_kinematics(geo, x, guess, 1e-12, 50)
    if not ok:
        return False
    posture_out[:] = q
    rods = np.empty(3)
    kinematics(geo, q, rods, jac, tj, rot, nz)
    q_dot = _mv(_inv3(jac), v)
    q_dot_out[:] = q_dot
    jp, jm = np.empty((3, 3)), np.empty((3, 3))
    tp, tm = np.empty((6, 3)), np.empty((6, 3))
    scratch_r, scratch_n = np.empty((3, 3)), np.empty(3)
    kinematics(geo, q + eps * q_dot, rods, jp, tp, scratch_r, scratch_n)
    kinematics(geo, q - eps * q_dot, rods, jm, tm, scratch_r, scratch_n)
    jac_dot = (jp - jm) / (2.0 * eps)                              # J' = dJ/dq q'
    tj_dot = (tp - tm) / (2.0 * eps)
    q_ddot = _mv(_inv3(jac), a - _mv(jac_dot, q_dot))
    twist_dot = _mv(tj, q_ddot) + _mv(tj_dot, q_dot)
    joint_space_dynamics(body, rot, jac, tj, nz, q_dot, twist_dot, a, mass_out, force_out, static_out)
    return True


@numba.njit(cache=True)
def reference_sample(geo, body, feedback_body, separate, x, v, a, j, guess, step, posture,
                     mass, force, force_rate, static, feedback_mass):
    """The model at the joint reference (x, x', x'', x'''): M_e, F_ff, dF_ff/dt, F_static and the
    feedback body's M_e at the reference's posture (nominal.OnlineReferenceDynamics). dF_ff/dt is
    the central difference of G along the reference's own motion, step ``step`` s. Returns False
    when the forward kinematics does not converge."""
    jac, tj, rot, nz = np.empty((3, 3)), np.empty((6, 3)), np.empty((3, 3)), np.empty(3)
    scratch_q, scratch_m, scratch_s = np.empty(3), np.empty((3, 3)), np.empty(3)
    plus, minus, q_dot, scratch_d = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    if not _motion_state(geo, body, x, v, a, guess, step, posture, mass, force, static,
                         jac, tj, rot, nz, q_dot):
        return False
    # the neighbours, after the centre: their postures start from its first-order prediction
    jac_s, tj_s, rot_s, nz_s = np.empty((3, 3)), np.empty((6, 3)), np.empty((3, 3)), np.empty(3)
    if not _motion_state(geo, body, x + step * v, v + step * a, a + step * j, posture + step * q_dot,
                         step, scratch_q, scratch_m, plus, scratch_s, jac_s, tj_s, rot_s, nz_s,
                         scratch_d):
        return False
    if not _motion_state(geo, body, x - step * v, v - step * a, a - step * j, posture - step * q_dot,
                         step, scratch_q, scratch_m, minus, scratch_s, jac_s, tj_s, rot_s, nz_s,
                         scratch_d):
        return False
    for i in range(3):
        force_rate[i] = (plus[i] - minus[i]) / (2.0 * step)
    if separate:
        zeros3, zeros6 = np.zeros(3), np.zeros(6)
        joint_space_dynamics(feedback_body, rot, jac, tj, nz, zeros3, zeros6, zeros3,
                             feedback_mass, scratch_s, scratch_q)
    else:
        feedback_mass[:, :] = mass
    return True
