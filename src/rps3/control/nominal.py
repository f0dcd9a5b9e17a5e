"""The controller's nominal model of the pneumatics (Eqs. 4-7) and of the moving board.

Everything here is what the *controller* believes: the nominal valve (platform.yaml ``valve``,
never ``valve_plant``), the nominal orifice law, the polytropic temperatures of Eq. (4) and a rigid
board whose mass properties are either the empty board of Table 2 or the identified ones.

The pneumatic constants are packed into one float64 vector (indices ``P_*`` below, the valve map
appends ``V_*`` in valve_model.py) so that the 1 kHz kernels are plain numba functions of arrays.
Pressures in these kernels are Pa (absolute), flows and pressure rates come out in bar/s: the
paper's p_L is in bar (H_p = 1e5, docs/equations.md, Eqs. 6-7).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config.platform import PlatformConfig, RigidBodyConfig, LoadConfig
from ..kinematics import (PlatformGeometry, platform_pose, twist_jacobian, velocity_jacobian)

H_P = 1.0e5          # Pa per bar (Eq. 6: "H_p is constant at 10^5")
P_BAL_RATIO = 0.8077  # p_bal = 0.8077 p_s (Eq. 4; docs/equations.md, Eq. 4)

# Indices into the packed pneumatic model.
P_AA, P_AB, P_K, P_V0, P_HALF_L, P_D, P_GAMMA, P_R, P_TS, P_PS, P_P0, P_PBAL, P_H, P_HP, \
    P_CA, P_PR, P_LAMBDA, P_CD0, P_CD1, P_TEXP, P_CLAM = range(21)
N_PNEUMATIC = 21


def pack_pneumatics(platform: PlatformConfig) -> np.ndarray:
    """The nominal pneumatic constants as a float64 vector (indices P_*).

    Parameters
    ----------
    platform : PlatformConfig
        platform.yaml: cylinder, air and orifice (never the plant's truth).

    Returns
    -------
    ndarray, shape (N_PNEUMATIC,)
        SI values: areas m^2, volumes m^3, pressures Pa, temperatures K.
    """
    cyl, air, ori = platform.cylinder, platform.air, platform.orifice
    gamma, r = air.heat_capacity_ratio, air.gas_constant
    pr, lam = ori.critical_ratio, ori.laminar_ratio
    out = np.zeros(N_PNEUMATIC)
    out[P_AA], out[P_AB] = cyl.bore_area, cyl.annulus_area
    out[P_K] = cyl.annulus_area / cyl.bore_area
    out[P_V0], out[P_HALF_L], out[P_D] = cyl.dead_volume, cyl.stroke / 2.0, cyl.bore_diameter
    out[P_GAMMA], out[P_R], out[P_TS] = gamma, r, air.supply_temperature
    out[P_PS], out[P_P0] = air.supply_pressure, air.atmospheric_pressure
    out[P_PBAL] = P_BAL_RATIO * air.supply_pressure
    out[P_H], out[P_HP] = air.heat_transfer_coefficient, H_P
    out[P_CA] = math.sqrt(gamma / r * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (gamma - 1.0)))
    out[P_PR], out[P_LAMBDA] = pr, lam
    out[P_CD0], out[P_CD1] = ori.discharge_offset, ori.discharge_slope
    out[P_TEXP] = (gamma - 1.0) / gamma
    out[P_CLAM] = math.sqrt(1.0 - ((lam - pr) / (1.0 - pr)) ** 2) / (1.0 - lam)
    return out


@numba.njit(cache=True)
def chamber_temperature(m, p):
    """Eq. (4): T = T_s (p / p_bal)^((gamma - 1) / gamma), the polytropic law the paper uses.

    Parameters
    ----------
    m : ndarray, shape (N_PNEUMATIC,)
        The packed model of :func:`pack_pneumatics`.
    p : float
        Chamber pressure (Pa, absolute).

    Returns
    -------
    float
        Temperature (K).
    """
    return m[P_TS] * (max(p, 1.0) / m[P_PBAL]) ** m[P_TEXP]


@numba.njit(cache=True)
def mass_flow_per_area(m, p_up, p_down, t_up):
    """Eq. (5) per unit area (K_q of Eq. 47), kg/(s m^2), with the ISO 6358 laminar branch
    (docs/equations.md, Eq. 5).

    Zero when the pressure ratio is at or above 1 (no flow against the drop in this direction).

    Parameters
    ----------
    m : ndarray, shape (N_PNEUMATIC,)
        The packed model of :func:`pack_pneumatics`.
    p_up, p_down : float
        Upstream and downstream pressures (Pa, absolute).
    t_up : float
        Upstream temperature (K).

    Returns
    -------
    float
        Mass flow per unit effective area (kg/(s m^2)).
    """
    if p_up <= 0.0:
        return 0.0
    ratio = p_down / p_up
    if ratio >= 1.0:
        return 0.0
    pr, lam = m[P_PR], m[P_LAMBDA]
    if ratio < pr:
        shape = 1.0
    elif ratio < lam:
        z = (ratio - pr) / (1.0 - pr)
        shape = math.sqrt(1.0 - z * z)
    else:
        shape = (1.0 - ratio) * m[P_CLAM]
    c_d = m[P_CD0] - m[P_CD1] * ratio
    return c_d * m[P_CA] * shape * p_up / math.sqrt(t_up)


@numba.njit(cache=True)
def chamber_volumes(m, x):
    """V_a = V_0 + A_a (L/2 + x), V_b = V_0 + A_b (L/2 - x) (Eq. 4 with chamber b corrected).

    See docs/equations.md, Eq. 4.

    Parameters
    ----------
    m : ndarray, shape (N_PNEUMATIC,)
        The packed model of :func:`pack_pneumatics`.
    x : float
        Rod position (m), clipped to the stroke.

    Returns
    -------
    tuple of float
        (V_a, V_b) in m^3.
    """
    half = m[P_HALF_L]
    xc = min(max(x, -half), half)
    return m[P_V0] + m[P_AA] * (half + xc), m[P_V0] + m[P_AB] * (half - xc)


@numba.njit(cache=True)
def flow_coefficients(m, x, pa, pb):
    """Eq. (7) q_L per unit of signed valve area, for each direction (bar/s per m^2).

    Positive area (u > u_m): supply -> a and b -> exhaust; negative: a -> exhaust, supply -> b,
    upstream temperatures T_a and T_s (the correction of Eq. 47 in docs/equations.md). Both
    returned >= 0, so q_L = A c_pos for A > 0 and q_L = A c_neg for A < 0. Chamber b carries
    k_area (docs/equations.md, Eqs. 6-7).

    Parameters
    ----------
    m : ndarray, shape (N_PNEUMATIC,)
        The packed model of :func:`pack_pneumatics`.
    x : float
        Rod position (m).
    pa, pb : float
        Chamber pressures (Pa, absolute).

    Returns
    -------
    c_pos, c_neg : float
        dq_L/dA for a positive and a negative area (bar/s per m^2), both >= 0.
    """
    va, vb = chamber_volumes(m, x)
    ta, tb, ts = chamber_temperature(m, pa), chamber_temperature(m, pb), m[P_TS]
    ps, p0, k = m[P_PS], m[P_P0], m[P_K]
    g_r = m[P_GAMMA] * m[P_R] / m[P_HP]
    c_pos = g_r * (ts * mass_flow_per_area(m, ps, pa, ts) / va
                   + k * tb * mass_flow_per_area(m, pb, p0, tb) / vb)
    c_neg = g_r * (ta * mass_flow_per_area(m, pa, p0, ta) / va
                   + k * ts * mass_flow_per_area(m, ps, pb, ts) / vb)
    return c_pos, c_neg


@numba.njit(cache=True)
def load_pressure_rate_terms(m, x, xdot, pa, pb):
    """Eq. (7) F_p in bar/s: compression by the rod's motion and heat exchange, k_area on chamber b.

    F_p = [-g A_a xdot p_a / V_a - k g A_b xdot p_b / V_b + (g-1) Q_a / V_a - k (g-1) Q_b / V_b] / H_p
    with Q_i = h S_i (T_s - T_i), S_a = 2 A_a + pi D (L/2 + x), S_b = 2 A_b + pi D (L/2 - x).

    Parameters
    ----------
    m : ndarray, shape (N_PNEUMATIC,)
        The packed model of :func:`pack_pneumatics`.
    x, xdot : float
        Rod position (m) and velocity (m/s).
    pa, pb : float
        Chamber pressures (Pa, absolute).

    Returns
    -------
    float
        F_p (bar/s).
    """
    va, vb = chamber_volumes(m, x)
    g, k, half = m[P_GAMMA], m[P_K], m[P_HALF_L]
    ta, tb = chamber_temperature(m, pa), chamber_temperature(m, pb)
    sa = 2.0 * m[P_AA] + math.pi * m[P_D] * (half + x)
    sb = 2.0 * m[P_AB] + math.pi * m[P_D] * (half - x)
    qa = m[P_H] * sa * (m[P_TS] - ta)
    qb = m[P_H] * sb * (m[P_TS] - tb)
    rate = (-g * m[P_AA] * xdot * pa / va - k * g * m[P_AB] * xdot * pb / vb
            + (g - 1.0) * qa / va - k * (g - 1.0) * qb / vb)
    return rate / m[P_HP]


def load_pressure(platform: PlatformConfig, pressure_a, pressure_b) -> np.ndarray:
    """Eq. (6): p_L = (p_a - k_area p_b) / H_p in bar (absolute chamber pressures in Pa).

    Parameters
    ----------
    platform : PlatformConfig
        The cylinder areas (k_area = A_b / A_a).
    pressure_a, pressure_b : array_like
        Chamber pressures (Pa, absolute), same shape.

    Returns
    -------
    ndarray
        p_L (bar), shaped like the pressures.
    """
    k = platform.cylinder.annulus_area / platform.cylinder.bore_area
    return (np.asarray(pressure_a, float) - k * np.asarray(pressure_b, float)) / H_P


# --------------------------------------------------------------------------------------------
# The moving board as the controller models it (joint-space rigid-body dynamics).

@dataclass(frozen=True)
class RigidBodyModel:
    """Mass properties of board + load about O_B in the board frame (Eq. 23's M_Phi and I_Phi).

    Attributes
    ----------
    mass : float
        m (kg).
    first_moment : ndarray, shape (3,)
        m c, board frame (kg m).
    inertia : ndarray, shape (6,)
        I11 I12 I13 I22 I23 I33 about O_B, board frame (kg m^2).
    """
    mass: float
    first_moment: np.ndarray      # m c (3,)
    inertia: np.ndarray           # I11 I12 I13 I22 I23 I33 about O_B

    @classmethod
    def board_only(cls, platform: PlatformConfig) -> "RigidBodyModel":
        """The empty board of Table 2: all the designer knows without identification.

        Parameters
        ----------
        platform : PlatformConfig
            platform.yaml ``board``.

        Returns
        -------
        RigidBodyModel
            The empty board's mass properties.
        """
        return cls.from_config(platform.board)

    @classmethod
    def from_config(cls, board: RigidBodyConfig, load: LoadConfig | None = None) -> "RigidBodyModel":
        """Board plus an optional point-like load with its radii of gyration (about O_B).

        Parameters
        ----------
        board : RigidBodyConfig
            The empty board.
        load : LoadConfig, optional
            A seat load: mass, centre of mass offset from O_B (board frame), radii of gyration.

        Returns
        -------
        RigidBodyModel
            Board and load combined about O_B.
        """
        mass = board.mass
        first = np.array(board.first_moment, float)
        inertia = _inertia_matrix(board.inertia)
        if load is not None and load.mass > 0.0:
            c = np.array(load.com_offset, float)
            rg = np.array(load.radius_of_gyration, float) ** 2
            own = load.mass * np.diag([rg[1] + rg[2], rg[0] + rg[2], rg[0] + rg[1]])
            inertia = inertia + own + load.mass * (c @ c * np.eye(3) - np.outer(c, c))
            mass += load.mass
            first = first + load.mass * c
        return cls(mass, first, _inertia_vector(inertia))

    @property
    def inertia_matrix(self) -> np.ndarray:
        return _inertia_matrix(self.inertia)


def same_body(a: RigidBodyModel, b: RigidBodyModel) -> bool:
    """Equal mass properties (the dataclass holds arrays, so == is not usable).

    Parameters
    ----------
    a, b : RigidBodyModel
        The two models.

    Returns
    -------
    bool
        True when mass, first moment and inertia are equal.
    """
    return a is b or (a.mass == b.mass and np.array_equal(a.first_moment, b.first_moment)
                      and np.array_equal(a.inertia, b.inertia))


def _inertia_matrix(six) -> np.ndarray:
    i11, i12, i13, i22, i23, i33 = six
    return np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]], float)


def _inertia_vector(mat) -> np.ndarray:
    return np.array([mat[0, 0], mat[0, 1], mat[0, 2], mat[1, 1], mat[1, 2], mat[2, 2]])


def _skew(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def joint_space_dynamics(geom: PlatformGeometry, body: RigidBodyModel, gravity: float, posture,
                         posture_dot, posture_ddot, twist_dot=None, rod_mass: float = 0.0,
                         rod_acceleration=None):
    """Joint-space mass matrix M_e(q) (3x3) and the leg force that produces the motion (3,).

    Newton-Euler of the board about O_B (Eqs. 25-26 in the base frame), mapped onto the legs by
    virtual power: J^T F = T^T W, so F = J^-T T^T W. The paper's M_e = diag(m_i) is the diagonal
    of M_e(q); with a seat load whose centre of mass sits 0.25 m above O_B the off-diagonal terms
    are a third of the diagonal ones, so the full matrix is kept. ``twist_dot`` (6,) is
    d/dt [v_OB; omega]; without it T_dot q_dot is neglected (velocity-product terms).
    ``rod_mass`` (piston + rod, moving along leg i with l_ddot_i = ``rod_acceleration``) adds
    m_r to the diagonal and m_r (l_ddot + g n_z) to the force. F includes gravity: it is the force
    the legs must supply.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel
        Mass properties of board + load.
    gravity : float
        |g| (m/s^2).
    posture, posture_dot, posture_ddot : array_like, shape (3,)
        q, q' and q'' ([rad, rad, m] and their time derivatives).
    twist_dot : array_like, shape (6,), optional
        d/dt [v_OB; omega] (m/s^2, rad/s^2).
    rod_mass : float
        m_r per leg (kg).
    rod_acceleration : array_like, shape (3,), optional
        l_ddot (m/s^2).

    Returns
    -------
    mass : ndarray, shape (3, 3)
        M_e(q) (kg).
    force : ndarray, shape (3,)
        The leg forces (N), gravity included.
    static_force : ndarray, shape (3,)
        The gravity part alone (N).
    """
    q = np.asarray(posture, float)
    qd = np.asarray(posture_dot, float)
    tj = twist_jacobian(geom, q)
    jac = velocity_jacobian(geom, q)
    _, rot = platform_pose(geom, q)
    mc = rot @ body.first_moment
    inertia = rot @ body.inertia_matrix @ rot.T
    m6 = np.zeros((6, 6))
    m6[:3, :3] = body.mass * np.eye(3)
    m6[:3, 3:] = -_skew(mc)
    m6[3:, :3] = _skew(mc)
    m6[3:, 3:] = inertia
    twist = tj @ qd
    accel = tj @ np.asarray(posture_ddot, float) if twist_dot is None else np.asarray(twist_dot, float)
    omega = twist[3:]
    bias = np.concatenate([np.cross(omega, np.cross(omega, mc)),
                           np.cross(omega, inertia @ omega)])
    g_vec = np.array([0.0, 0.0, -gravity])
    gravity_wrench = np.concatenate([body.mass * g_vec, np.cross(mc, g_vec)])
    wrench = m6 @ accel + bias - gravity_wrench
    jinv = np.linalg.inv(jac)
    kin = tj @ jinv
    mass_matrix = kin.T @ m6 @ kin
    force = jinv.T @ (tj.T @ wrench)
    static = -(jinv.T @ (tj.T @ gravity_wrench))
    if rod_mass > 0.0:
        mass_matrix = mass_matrix + rod_mass * np.eye(3)
        legs = (geom.platform_joints @ rot.T + platform_pose(geom, q)[0] - geom.base_joints)
        n_z = legs[:, 2] / np.linalg.norm(legs, axis=1)
        rod_acc = jac @ np.asarray(posture_ddot, float) if rod_acceleration is None else rod_acceleration
        force = force + rod_mass * (np.asarray(rod_acc, float) + gravity * n_z)
        static = static + rod_mass * gravity * n_z
    return mass_matrix, force, static


def batch_joint_space_dynamics(geom: PlatformGeometry, body: RigidBodyModel, gravity: float,
                               posture, posture_dot, twist_dot, rod_mass: float = 0.0,
                               rod_acceleration=None):
    """:func:`joint_space_dynamics` for N samples at once ((N,3) postures, (N,6) twist rates):
    returns M_e (N,3,3), F (N,3), F_static (N,3). The same Newton-Euler and virtual-power mapping
    on arrays (tests compare it with the per-sample function), for the reference model's setup.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel
        Mass properties of board + load.
    gravity : float
        |g| (m/s^2).
    posture, posture_dot : array_like, shape (N, 3)
        q and q' per sample.
    twist_dot : array_like, shape (N, 6)
        d/dt [v_OB; omega] per sample (m/s^2, rad/s^2).
    rod_mass : float
        m_r per leg (kg).
    rod_acceleration : array_like, shape (N, 3), optional
        l_ddot per sample (m/s^2).
    """
    from ..trajectory import (batch_leg_directions, batch_rotation, batch_twist_jacobian,
                              batch_velocity_jacobian)
    q = np.asarray(posture, float)
    qd = np.asarray(posture_dot, float)
    n = q.shape[0]
    tj = batch_twist_jacobian(geom, q)
    jinv = np.linalg.inv(batch_velocity_jacobian(geom, q))
    rot = batch_rotation(geom, q)
    mc = rot @ body.first_moment
    inertia = rot @ body.inertia_matrix @ np.swapaxes(rot, 1, 2)
    skew = np.zeros((n, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -mc[:, 2], mc[:, 1], -mc[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = mc[:, 2], -mc[:, 1], mc[:, 0]
    m6 = np.zeros((n, 6, 6))
    m6[:, :3, :3] = body.mass * np.eye(3)
    m6[:, :3, 3:] = -skew
    m6[:, 3:, :3] = skew
    m6[:, 3:, 3:] = inertia
    twist = np.einsum("nij,nj->ni", tj, qd)
    omega = twist[:, 3:]
    bias = np.concatenate([np.cross(omega, np.cross(omega, mc)),
                           np.cross(omega, np.einsum("nij,nj->ni", inertia, omega))], axis=1)
    g_vec = np.array([0.0, 0.0, -gravity])
    gravity_wrench = np.concatenate([np.broadcast_to(body.mass * g_vec, (n, 3)),
                                     np.cross(mc, g_vec)], axis=1)
    wrench = np.einsum("nij,nj->ni", m6, np.asarray(twist_dot, float)) + bias - gravity_wrench
    kin = tj @ jinv
    mass_matrix = np.swapaxes(kin, 1, 2) @ m6 @ kin
    map_t = np.swapaxes(jinv, 1, 2) @ np.swapaxes(tj, 1, 2)     # J^-T T^T, (N,3,6)
    force = np.einsum("nij,nj->ni", map_t, wrench)
    static = -np.einsum("nij,nj->ni", map_t, gravity_wrench)
    if rod_mass > 0.0:
        mass_matrix = mass_matrix + rod_mass * np.eye(3)
        n_z = batch_leg_directions(geom, q)[:, :, 2]
        rod_acc = np.zeros((n, 3)) if rod_acceleration is None else np.asarray(rod_acceleration, float)
        force = force + rod_mass * (rod_acc + gravity * n_z)
        static = static + rod_mass * gravity * n_z
    return mass_matrix, force, static


class ReferenceDynamics:
    """The controller's rigid-body model evaluated along one desired trajectory (precomputed).

    For every sample k of a :class:`rps3.trajectory.JointTrajectory` it holds M_e(q_d) (3x3) and
    its inverse, the leg force F_ff that the model says produces the desired motion (inertia,
    velocity products, gravity, rod masses: :func:`joint_space_dynamics`), its time derivative
    (which contains the M_e x_d''' jerk term the backstepping's dp_Ld/dt needs) and the static part
    F_static (gravity only, at q_d). Evaluated on a coarse grid (``stride`` samples) and
    interpolated with cubic splines: the trajectories are below 2 Hz, so a 20 ms grid is exact to
    about 1e-5 of the signal (cubic-spline error (omega h)^4 / 384), at a twentieth of the cost.

    With ``rigid_body=False`` it reduces to the paper's model: constant diagonal M_e (the diagonal
    of M_e at home), F_ff = M_e x_d'', F_static = 0 (theta_3 carries the whole constant load).

    ``feedback_mass`` is the mass matrix of ``feedback_body`` along the same trajectory (the same
    as ``mass`` when it is None): the controllers use it where M_e acts as a feedback gain (Eq. 36's
    M_e K_x e_dot), so that gain can be designed on the lightest plant of the load range while the
    feed-forward and the model acceleration use the best model (arc.py, "Feedback mass").

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel
        Mass properties of board + load.
    gravity : float
        |g| (m/s^2).
    rod_mass : float
        m_r per leg (kg).
    trajectory : JointTrajectory
        The desired trajectory.
    rigid_body : bool
        The posture-dependent model (True) or the paper's constant diagonal M_e (False).
    stride : int
        Samples between the evaluated grid points.
    feedback_body : RigidBodyModel, optional
        The body whose mass matrix is the feedback gain; default ``body``.
    """

    def __init__(self, geom: PlatformGeometry, body: RigidBodyModel, gravity: float,
                 rod_mass: float, trajectory, rigid_body: bool = True, stride: int = 20,
                 feedback_body: RigidBodyModel | None = None):
        from scipy.interpolate import CubicSpline

        n = len(trajectory)
        t = trajectory.time
        home_mass, _, _ = joint_space_dynamics(geom, body, gravity, np.zeros(3), np.zeros(3),
                                            np.zeros(3), rod_mass=rod_mass)
        self.home_mass = home_mass
        self.rigid_body = rigid_body
        separate = feedback_body is not None and not same_body(feedback_body, body)
        if not rigid_body:
            diag = np.diag(np.diag(home_mass))
            self.mass = np.broadcast_to(diag, (n, 3, 3)).copy()
            self.mass_inverse = np.broadcast_to(np.linalg.inv(diag), (n, 3, 3)).copy()
            self.force = trajectory.acceleration @ diag.T
            self.force_rate = trajectory.jerk @ diag.T
            self.static_force = np.zeros((n, 3))
            self.feedback_mass = self.mass
            if separate:
                fb_home, _, _ = joint_space_dynamics(geom, feedback_body, gravity, np.zeros(3),
                                                     np.zeros(3), np.zeros(3), rod_mass=rod_mass)
                self.feedback_mass = np.broadcast_to(np.diag(np.diag(fb_home)), (n, 3, 3)).copy()
            return
        grid, q_grid, twist_dot = _plan_grid(geom, trajectory, stride)
        masses, forces, statics = batch_joint_space_dynamics(
            geom, body, gravity, q_grid, trajectory.posture_dot[grid], twist_dot,
            rod_mass=rod_mass, rod_acceleration=trajectory.acceleration[grid])
        mass_spline = CubicSpline(t[grid], masses, axis=0)
        force_spline = CubicSpline(t[grid], forces, axis=0)
        self.mass = mass_spline(t)
        self.mass_inverse = np.linalg.inv(self.mass)
        self.force = force_spline(t)
        self.force_rate = force_spline(t, 1)
        self.static_force = CubicSpline(t[grid], statics, axis=0)(t)
        self.feedback_mass = self.mass
        if separate:
            zeros = np.zeros((grid.size, 3))
            fb = batch_joint_space_dynamics(geom, feedback_body, gravity, q_grid, zeros,
                                            np.zeros((grid.size, 6)), rod_mass=rod_mass)[0]
            self.feedback_mass = CubicSpline(t[grid], fb, axis=0)(t)

    @property
    def equivalent_mass(self) -> np.ndarray:
        """The paper's M_e = diag(m_i) (the diagonal of M_e at home), kg: for the estimator."""
        return np.diag(self.home_mass).copy()


def _plan_grid(geom: PlatformGeometry, trajectory, stride: int):
    """The coarse grid the plan's model is evaluated on (every ``stride`` samples and the last):
    (indices, postures (G, 3), twist rates (G, 6) from a spline of the twist along the grid)."""
    from scipy.interpolate import CubicSpline

    from ..trajectory import batch_twist_jacobian

    n = len(trajectory)
    grid = np.unique(np.concatenate([np.arange(0, n, stride), [n - 1]]))
    q_grid = trajectory.posture[grid]
    twist = np.einsum("nij,nj->ni", batch_twist_jacobian(geom, q_grid),
                      trajectory.posture_dot[grid])
    twist_dot = CubicSpline(trajectory.time[grid], twist, axis=0)(trajectory.time[grid], 1)
    return grid, q_grid, twist_dot


def load_basis(inertia_per_mass) -> tuple[RigidBodyModel, ...]:
    """The four bodies whose dynamics are the columns of the load regressor.

    A kilogram of load at O_B with ``inertia_per_mass`` about it, and a unit first moment along
    x, y, z (kg m, no mass). The rigid-body dynamics are linear in (m, m c, I), so a load
    deviation pi = [dm, dh_x, dh_y, dh_z] adds sum_j pi_j times column j.

    Parameters
    ----------
    inertia_per_mass : array_like, shape (3,)
        Diagonal inertia about O_B per kg of load (m^2).

    Returns
    -------
    tuple of RigidBodyModel
        The four basis bodies, in the order of pi.
    """
    unit_mass = RigidBodyModel(1.0, np.zeros(3), _inertia_vector(np.diag(inertia_per_mass)))
    moments = tuple(RigidBodyModel(0.0, np.eye(3)[j], np.zeros(6)) for j in range(3))
    return (unit_mass,) + moments


class LoadRegressor:
    """How the leg forces along one plan change with the carried load (docs/equations.md, "Load
    adaptation").

    For every sample k of a :class:`rps3.trajectory.JointTrajectory`: ``force[k]`` (3, 4), the leg
    forces per unit of pi = [dm, dh_x, dh_y, dh_z] (inertia, velocity products, gravity: a load's
    weight is most of what it asks of the legs, and its mass carries it at once where theta_3's
    rate bound would take seconds per 10 N); ``force_rate[k]`` its time
    derivative; and ``home_mass`` (4, 3, 3), the joint-space mass matrix per unit at home, for the
    model acceleration (the tilts are a few degrees: the mass matrix's posture dependence is a
    second-order correction to a correction). Splined from a coarse grid as
    :class:`ReferenceDynamics`.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    gravity : float
        |g| (m/s^2).
    trajectory : JointTrajectory
        The desired trajectory.
    inertia_per_mass : array_like, shape (3,)
        Diagonal inertia about O_B per kg of load (m^2).
    stride : int
        Samples between the evaluated grid points.
    """

    def __init__(self, geom: PlatformGeometry, gravity: float, trajectory, inertia_per_mass,
                 stride: int = 20):
        from scipy.interpolate import CubicSpline

        t = trajectory.time
        grid, q_grid, twist_dot = _plan_grid(geom, trajectory, stride)
        zeros = np.zeros(3)
        forces, home_mass = [], []
        for body in load_basis(inertia_per_mass):
            home_mass.append(joint_space_dynamics(geom, body, gravity, zeros, zeros, zeros)[0])
            forces.append(batch_joint_space_dynamics(geom, body, gravity, q_grid,
                                                     trajectory.posture_dot[grid], twist_dot)[1])
        spline = CubicSpline(t[grid], np.stack(forces, axis=-1), axis=0)
        self.force = np.ascontiguousarray(spline(t))
        self.force_rate = np.ascontiguousarray(spline(t, 1))
        self.home_mass = np.array(home_mass)


@dataclass(frozen=True)
class ReferenceSample:
    """The rigid-body model at one reference sample: what one row of ReferenceDynamics holds.

    Attributes
    ----------
    mass, mass_inverse : ndarray, shape (3, 3)
        M_e(q_r) (kg) and its inverse (1/kg).
    force : ndarray, shape (3,)
        F_ff: the leg forces that produce the reference motion (N).
    force_rate : ndarray, shape (3,)
        dF_ff/dt, with the M_e x_r''' jerk term (N/s).
    static_force : ndarray, shape (3,)
        F_static(q_r), gravity only (N).
    feedback_mass : ndarray, shape (3, 3)
        The feedback body's M_e(q_r) (kg) (arc.py, "Feedback mass").
    """
    mass: np.ndarray              # M_e(q_r) (3,3)
    mass_inverse: np.ndarray
    force: np.ndarray             # F_ff (3,): the leg forces that produce the reference motion
    force_rate: np.ndarray        # dF_ff/dt (3,), with the M_e x_r''' jerk term
    static_force: np.ndarray      # F_static(q_r) (3,), gravity only
    feedback_mass: np.ndarray     # the feedback body's M_e(q_r) (3,3) (arc.py, "Feedback mass")


class OnlineReferenceDynamics:
    """:class:`ReferenceDynamics` for one reference sample at a time, evaluated on the fly.

    For references that are not known in advance: the rejoin after a hold
    (:class:`rps3.supervisor.RejoinReference`) blends the rods' hold position into the plan, so
    the model must be evaluated along the blended motion x_r (with x_r', x_r'', x_r''') instead
    of the plan's precomputed x_d. The equations are those of :func:`joint_space_dynamics`
    (Newton-Euler of the board, Eqs. 25-26, mapped onto the legs by virtual power), fed with the
    posture the reference describes:

    * q_r = FK(x_r) (Newton on Eq. 3, all stencil points at once), q_r' = J^-1 x_r',
      q_r'' = J^-1 (x_r'' - J' q_r'), d/dt [v; omega] = T q_r'' + T' q_r' (J', T' by a central
      difference along q_r', exact to O(eps^2));
    * dF_ff/dt as the derivative of F_ff along the reference's own motion: the model force is a
      function G(x, x', x'') of the joint motion, so dF/dt = [G(x + d x', x' + d x'', x'' + d x''')
      - G(x - d x', x' - d x'', x'' - d x''')] / (2 d), exact to O(d^2) (no x'''' is needed).

    ReferenceDynamics interpolates the same model between 20 ms grid points (cubic splines,
    about 1e-5 of the signal), so the two agree to that accuracy on the plan (tests/test_rejoin.py)
    and the switch from the blend back onto the plan's model is no jump. With ``rigid_body=False``
    it is the paper's model: F_ff = M_e x_r'', dF_ff/dt = M_e x_r''' with constant diagonal M_e.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel
        Mass properties of board + load.
    gravity : float
        |g| (m/s^2).
    rod_mass : float
        m_r per leg (kg).
    rigid_body : bool
        The posture-dependent model (True) or the paper's constant diagonal M_e (False).
    feedback_body : RigidBodyModel, optional
        The body whose mass matrix is the feedback gain; default ``body``.
    """

    TIME_STEP = 1e-4          # s: d and eps; truncation (omega d)^2/6 < 1e-6 below 15 Hz,
    #                           round-off 1e-16 |F| / d, negligible

    def __init__(self, geom: PlatformGeometry, body: RigidBodyModel, gravity: float,
                 rod_mass: float, rigid_body: bool = True,
                 feedback_body: RigidBodyModel | None = None):
        from ._reference_kernel import pack_body, pack_geometry

        self.rigid_body = rigid_body
        separate = feedback_body is not None and not same_body(feedback_body, body)
        self._geo = pack_geometry(geom)
        self._body = pack_body(body, gravity, rod_mass)
        self._feedback = pack_body(feedback_body if separate else body, gravity, rod_mass)
        self._separate = separate
        home_mass = joint_space_dynamics(geom, body, gravity, np.zeros(3), np.zeros(3),
                                         np.zeros(3), rod_mass=rod_mass)[0]
        self.home_mass = home_mass
        self._diagonal = np.diag(np.diag(home_mass))
        self._feedback_diagonal = self._diagonal
        if separate:
            fb_home = joint_space_dynamics(geom, feedback_body, gravity, np.zeros(3),
                                           np.zeros(3), np.zeros(3), rod_mass=rod_mass)[0]
            self._feedback_diagonal = np.diag(np.diag(fb_home))
        self._posture: np.ndarray | None = None     # the last solution: FK's warm start for
        self._index = -2                             # the next sample

    def evaluate(self, ref) -> ReferenceSample:
        """The model at one reference sample.

        The forward kinematics starts from the previous sample's posture, or from ``ref.posture``.

        Parameters
        ----------
        ref : JointReference
            x_r and its three derivatives (m, m/s, m/s^2, m/s^3), with its index and posture.

        Returns
        -------
        ReferenceSample
            M_e, F_ff, dF_ff/dt, F_static and the feedback mass at the reference.
        """
        from ..kinematics import KinematicsError
        from ._reference_kernel import _inv3, reference_sample

        x, v, a, j = (np.asarray(getattr(ref, name), float)
                      for name in ("position", "velocity", "acceleration", "jerk"))
        if not self.rigid_body:
            diag = self._diagonal
            return ReferenceSample(diag, np.linalg.inv(diag), a @ diag.T, j @ diag.T, np.zeros(3),
                                   self._feedback_diagonal)
        follows = self._posture is not None and ref.index == self._index + 1
        guess = self._posture if follows else np.asarray(ref.posture, float)
        posture, mass, feedback = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
        force, rate, static = np.empty(3), np.empty(3), np.empty(3)
        if not reference_sample(self._geo, self._body, self._feedback, self._separate, x, v, a, j,
                                np.array(guess, float), self.TIME_STEP, posture, mass, force, rate,
                                static, feedback):
            raise KinematicsError(f"reference: forward kinematics did not converge for rod "
                                  f"positions {np.array2string(x * 1e3, precision=3)} mm")
        self._posture, self._index = posture, ref.index
        return ReferenceSample(mass, _inv3(mass), force, rate, static, feedback)
