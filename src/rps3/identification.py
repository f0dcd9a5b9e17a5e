"""One-shot parameter identification of Sec. 3.2 and Sec. 4 (Tao et al. 2017, Eqs. 22-33, 50-51).

The caller drives the platform under a PID on a compound sine and hands over what the sensors
gave (:class:`IdentificationSamples`: time, rod positions, chamber pressures). :func:`identify`

1. smooths the rod positions and the pressures with one zero-phase Gaussian kernel and takes the
   rod velocity and acceleration as the exact derivatives of the smoothed positions (convolution
   with the kernel's first and second derivatives). Both sides of Eq. (28) therefore pass through
   the same linear filter at every frequency, so the equation stays valid for the smoothed data
   (up to its nonlinear terms); nothing noisy is differenced. A Savitzky-Golay set (cubic, 81 ms)
   was tried first: its deriv-0 and deriv-2 fits have different frequency responses, and on the
   plant the roll/pitch inertias came out ~0.3 kg m^2 high (5-14 %); at 75 kg, where the PID loop
   oscillates at a few Hz, the Coulomb forces were off by up to 40 %. A zero-phase Butterworth
   would need differences afterwards. Rows are kept only where the leg slides one way over the
   whole kernel (``min_rod_speed``), where S_f is saturated and smoothing commutes with it;
2. recovers the board's posture by forward kinematics at the retained samples, its rates by
   q_dot = J^-1 l_dot and q_ddot = J^-1 (l_ddot - J_dot q_dot), and the twist and its derivative
   by [v; omega] = T q_dot, [a; omega_dot] = T q_ddot + T_dot q_dot (J_dot, T_dot by central
   differences of the analytic Jacobians along q_dot);
3. builds the observation matrix of Eq. (29) with the corrections of docs/equations.md,
   Eqs. 22-33, and PROJECTS the
   Newton-Euler equations onto the three actuated directions (see :func:`actuated_projection`);
4. solves the least-squares problem (Eq. 50 read as least squares: docs/equations.md, Eq. 50)
   with column scaling,
   refusing poorly exciting data with :class:`IdentificationError`;
5. turns Phi_c into theta_0 of Eq. (8) (Eq. 51 for theta_i3) and the equivalent masses M_e.

Parameters Phi_c (16): m, m c_b (3), I_b (6: I11 I12 I13 I22 I23 I33 about O_B), b (3), A_f (3),
with the first moment and inertia in the BOARD frame (constant; Table 2 and the plant's
``true_parameters`` use the same frame). The paper writes Eqs. (25)-(26) with base-frame
quantities, which is the same thing at R = I; at the paper's tilts R differs from I by up to 0.3 rad,
so the regressor carries R explicitly.

Leg force from the pressures (absolute, Pa): F_i = p_a A_a - p_b A_b - p_atm (A_a - A_b), minus
the rod's axial inertia m_rod l_ddot_i (``cylinder.moving_mass``, datasheet). The rod's weight is
lumped at B_i, as the plant's dynamics does (``rps3.dynamics``); it is known and moved to the
measured side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import convolve1d, maximum_filter1d, minimum_filter1d

from .config.estimation import EstimationConfig, IdentificationConfig, load_estimation_config
from .config.platform import PlatformConfig
from .kinematics import (PlatformGeometry, forward_kinematics, platform_pose,
                         twist_jacobian, velocity_jacobian)

PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I11", "I12", "I13", "I22", "I23", "I33",
                   "b_1", "b_2", "b_3", "A_f1", "A_f2", "A_f3")
_DIFFERENCE_STEP = 1e-6      # s, along q_dot, for J_dot and T_dot (second-order central difference)


class IdentificationError(ValueError):
    """Data refused for identification; the message names the cause and the limit."""


@dataclass(frozen=True)
class IdentificationSamples:
    """Excitation data as measured, on a uniform time grid.

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sample times (s).
    rod_position : ndarray, shape (N, 3)
        Measured rod positions (m).
    pressure_a, pressure_b : ndarray, shape (N, 3)
        Measured chamber pressures, cap and rod side (Pa, absolute).
    received : ndarray of bool, shape (N,), optional
        False where the sample was lost (its values are then ignored); None: all received.
    """
    time: np.ndarray
    rod_position: np.ndarray
    pressure_a: np.ndarray
    pressure_b: np.ndarray
    received: np.ndarray | None = None     # (N,) bool: False where the sample was lost (its
    #                                        values are then ignored); None: all received

    def __post_init__(self):
        time = np.asarray(self.time, dtype=float)
        if time.ndim != 1:
            raise IdentificationError(f"time: expected shape (N,), got {time.shape}")
        object.__setattr__(self, "time", time)
        received = (np.ones(time.shape[0], bool) if self.received is None
                    else np.asarray(self.received, bool))
        if received.shape != time.shape:
            raise IdentificationError(f"received: expected shape {time.shape}, got {received.shape}")
        object.__setattr__(self, "received", received)
        for name in ("rod_position", "pressure_a", "pressure_b"):
            array = np.asarray(getattr(self, name), dtype=float)
            if array.shape != (time.shape[0], 3):
                raise IdentificationError(f"{name}: expected shape ({time.shape[0]}, 3), "
                                          f"got {array.shape}")
            object.__setattr__(self, name, array)
        if not np.all(np.isfinite(time)):
            raise IdentificationError(f"time: sample {int(np.argmax(~np.isfinite(time)))} is not finite")
        for name in ("rod_position", "pressure_a", "pressure_b"):
            bad = ~np.isfinite(getattr(self, name)).all(axis=1) & received
            if bad.any():
                raise IdentificationError(f"{name}: sample {int(np.argmax(bad))} is not finite")

    def gaps(self) -> tuple[int, int, int]:
        """(samples lost, number of gaps, longest gap in samples)."""
        lost = ~self.received
        runs = _run_lengths(lost)
        return int(lost.sum()), int((runs > 0).sum()), int(runs.max(initial=0))

    def bridged(self, max_gap: int) -> tuple["IdentificationSamples", np.ndarray]:
        """The samples with every lost one filled by a straight line between its neighbours.

        Parameters
        ----------
        max_gap : int
            Longest run of lost samples that may be bridged (samples).

        Returns
        -------
        samples : IdentificationSamples
            The bridged samples (every one received).
        unbridged : ndarray of bool, shape (N,)
            The instants inside a gap longer than ``max_gap`` samples (or before the first or
            after the last received one), which no row may reach.

        Raises
        ------
        IdentificationError
            If no sample was received.
        """
        received = self.received
        if received.all():
            return self, np.zeros(received.shape, bool)
        if not received.any():
            raise IdentificationError(f"samples: none of {received.shape[0]} received")
        index = np.arange(received.shape[0])
        fill = lambda a: np.column_stack([np.interp(index, index[received], a[received, i])
                                          for i in range(a.shape[1])])
        runs = np.zeros(received.shape[0], int)
        lengths = _run_lengths(~received)
        ends = np.flatnonzero(lengths)
        for end, length in zip(ends, lengths[ends]):
            runs[end - length + 1:end + 1] = length
        unbridged = runs > max_gap
        unbridged[:np.argmax(received)] = True
        unbridged[received.shape[0] - np.argmax(received[::-1]):] = True
        filled = IdentificationSamples(self.time, fill(self.rod_position), fill(self.pressure_a),
                                       fill(self.pressure_b))
        return filled, unbridged

    @classmethod
    def from_measurements(cls, measurements) -> "IdentificationSamples":
        """From a sequence of :class:`rps3.plant.Measurement` (anything with those attributes).

        Parameters
        ----------
        measurements : sequence of Measurement
            Samples with ``time`` (s), ``rod_position`` (m), ``pressure_a`` and ``pressure_b`` (Pa).

        Returns
        -------
        IdentificationSamples
            Every sample marked received.
        """
        return cls(time=np.array([m.time for m in measurements]),
                   rod_position=np.array([m.rod_position for m in measurements]),
                   pressure_a=np.array([m.pressure_a for m in measurements]),
                   pressure_b=np.array([m.pressure_b for m in measurements]))


def _run_lengths(mask: np.ndarray) -> np.ndarray:
    """(N,) int: at the last index of each run of True in ``mask``, the run's length; 0 elsewhere."""
    out = np.zeros(mask.shape[0], int)
    run = 0
    for i, flag in enumerate(mask):
        run = run + 1 if flag else 0
        if run and (i + 1 == mask.shape[0] or not mask[i + 1]):
            out[i] = run
    return out


@dataclass(frozen=True)
class IdentificationResult:
    """Phi_c and what the estimator and controller take from it (SI; theta_b0 in bar/s).

    Attributes
    ----------
    phi_c : ndarray, shape (16,)
        The parameters in ``PARAMETER_NAMES`` order.
    mass : float
        m (kg).
    first_moment : ndarray, shape (3,)
        m c_b about O_B, board frame (kg m).
    inertia : ndarray, shape (6,)
        I11 I12 I13 I22 I23 I33 about O_B, board frame (kg m^2).
    viscous : ndarray, shape (3,)
        b_i (N s/m).
    coulomb : ndarray, shape (3,)
        A_f,i (N).
    theta0 : ndarray, shape (3, 3)
        Rows [b_i, A_f,i, theta_i3] of Eq. (8) (N s/m, N, N).
    theta_b0 : ndarray, shape (3,)
        Zeros (Sec. 3.4: theta_b(0) = 0), bar/s.
    equivalent_mass : ndarray, shape (3,)
        M_e at the home pose, rod included (kg).
    condition_number : float
        Of the scaled observation matrix restricted to the observable parameters (the refusal test).
    residual_rms : float
        Per equation, one leg at one instant (N).
    n_samples : int
        Instants used.
    n_rows : int
        Equations used (legs sliding one way faster than ``min_rod_speed``).
    condition_number_all : float
        Of all 16 columns (I13, I23, I33 included).
    parameter_std : ndarray, shape (16,)
        Standard deviations from the residual (units of phi_c).
    """
    phi_c: np.ndarray            # (16,) in PARAMETER_NAMES order
    mass: float                  # kg
    first_moment: np.ndarray     # (3,) kg m, board frame, about O_B
    inertia: np.ndarray          # (6,) kg m^2: I11 I12 I13 I22 I23 I33 about O_B, board frame
    viscous: np.ndarray          # (3,) N s/m
    coulomb: np.ndarray          # (3,) N
    theta0: np.ndarray           # (3, 3) rows [b_i, A_f,i, theta_i3] (Eq. 8)
    theta_b0: np.ndarray         # (3,) zeros (Sec. 3.4: theta_b(0) = 0)
    equivalent_mass: np.ndarray  # (3,) kg at the home pose, rod included
    condition_number: float      # scaled observation matrix, observable set (the refusal test)
    residual_rms: float          # N, per equation (one leg, one instant)
    n_samples: int               # instants used
    n_rows: int = 0              # equations used (legs sliding one way faster than min_rod_speed)
    condition_number_all: float = math.nan   # all 16 columns (I13, I23, I33 included)
    parameter_std: np.ndarray = field(default_factory=lambda: np.zeros(16))  # from the residual

    def to_dict(self) -> dict:
        """Plain floats and lists (JSON)."""
        out = {}
        for name, value in self.__dict__.items():
            out[name] = value.tolist() if isinstance(value, np.ndarray) else value
        out["parameter_names"] = list(PARAMETER_NAMES)
        return out


# --------------------------------------------------------------------------------------------
# Eqs. (29)-(33): the observation matrix
# --------------------------------------------------------------------------------------------

def skew(a) -> np.ndarray:
    """C(a) of Eq. (31): C(a) b = a x b.

    Parameters
    ----------
    a : array_like, shape (3,)
        The vector.

    Returns
    -------
    ndarray, shape (3, 3)
        The skew-symmetric cross-product matrix.
    """
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def inertia_operator(a) -> np.ndarray:
    """D(a) of Eq. (32): I a = D(a) [I11, I12, I13, I22, I23, I33] for a symmetric I (Eq. 33).

    Parameters
    ----------
    a : array_like, shape (3,)
        The vector (rad/s or rad/s^2 in use).

    Returns
    -------
    ndarray, shape (3, 6)
        The operator.
    """
    return np.array([[a[0], a[1], a[2], 0.0, 0.0, 0.0],
                     [0.0, a[0], 0.0, a[1], a[2], 0.0],
                     [0.0, 0.0, a[0], 0.0, a[1], a[2]]])


def body_regressor(acceleration, omega, omega_dot, rotation, gravity) -> np.ndarray:
    """Inertial part of W_c^T (Eq. 29), 6 x 10: the wrench about O_B (base frame) that the legs
    must apply, = Y [m, m c_b, I_b], for the board's motion (Eqs. 25-26).

    Force rows:  m (a - g) + (C(omega_dot) + C(omega)^2) R m c_b                 (P_W, C_W1)
    Torque rows: -C(a - g) R m c_b + (R D(R^T omega_dot) + C(omega) R D(R^T omega)) I_b
    The torque row's C_W2 = -C(P_ddot - g) follows from m c x a = -C(a) m c (docs/equations.md,
    Eqs. 22-33); at
    R = I the blocks are Eq. (29)'s C_W2 and C_WP. ``gravity`` is the vector g (0, 0, -9.81).

    Parameters
    ----------
    acceleration : array_like, shape (3,)
        Acceleration of O_B, base frame (m/s^2).
    omega, omega_dot : array_like, shape (3,)
        Angular velocity (rad/s) and acceleration (rad/s^2), base frame.
    rotation : ndarray, shape (3, 3)
        R, board to base frame.
    gravity : ndarray, shape (3,)
        g, base frame (m/s^2).

    Returns
    -------
    ndarray, shape (6, 10)
        Force rows (N) and torque rows (N m) per unit of [m, m c_b, I_b].
    """
    specific = np.asarray(acceleration, dtype=float) - gravity
    w = np.asarray(omega, dtype=float)
    w_skew = skew(w)
    y = np.zeros((6, 10))
    y[:3, 0] = specific
    y[:3, 1:4] = (skew(omega_dot) + w_skew @ w_skew) @ rotation
    y[3:, 1:4] = -skew(specific) @ rotation
    y[3:, 4:] = (rotation @ inertia_operator(rotation.T @ omega_dot)
                 + w_skew @ rotation @ inertia_operator(rotation.T @ w))
    return y


def spatial_inertia(rotation, mass: float, first_moment, inertia6) -> np.ndarray:
    """M6 = [[m I, -C(s)], [C(s), R I_b R^T]] about O_B in the base frame, s = R m c_b.

    Parameters
    ----------
    rotation : ndarray, shape (3, 3)
        R, board to base frame.
    mass : float
        m (kg).
    first_moment : array_like, shape (3,)
        m c_b, board frame (kg m).
    inertia6 : array_like, shape (6,)
        I11 I12 I13 I22 I23 I33 about O_B, board frame (kg m^2).

    Returns
    -------
    ndarray, shape (6, 6)
        The spatial inertia (kg, kg m, kg m^2 blocks).
    """
    s = rotation @ np.asarray(first_moment, dtype=float)
    i11, i12, i13, i22, i23, i33 = inertia6
    inertia = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
    m6 = np.zeros((6, 6))
    m6[:3, :3] = mass * np.eye(3)
    m6[:3, 3:] = -skew(s)
    m6[3:, :3] = skew(s)
    m6[3:, 3:] = rotation @ inertia @ rotation.T
    return m6


def actuated_projection(geom: PlatformGeometry, posture) -> np.ndarray:
    """P = J^-T T^T (3 x 6): maps a wrench about O_B to the leg forces that balance it.

    Why the projection rather than carrying the constraint forces as unknowns: each leg also
    transmits a force along its revolute axis u_i (the pressure-derived U_c does not contain it;
    docs/equations.md, Eqs. 22-33). B_i never moves along u_i, so that force does no work on any
    motion of the
    mechanism and T^T [u_i; r_i x u_i] = 0: projecting with T removes all three constraint forces
    exactly, without three extra unknowns per sample (which would grow with N). By virtual work
    T^T G = J^T, so T^T W = J^T F; multiplying by J^-T gives equations in leg forces (N), one per
    leg, all in the same unit, and the friction columns become diag(l_dot), diag(S_f(l_dot)).
    The same P with W = -[m g; m c x g] is Eq. (51)'s "actuation rows of the inverse full
    Jacobian" (docs/equations.md, Eq. 51).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (3,)
        [roll (rad), pitch (rad), heave (m)].

    Returns
    -------
    ndarray, shape (3, 6)
        P: leg forces (N) per unit of wrench (N, N m).
    """
    jac = velocity_jacobian(geom, posture)
    return np.linalg.solve(jac.T, twist_jacobian(geom, posture).T)


def rod_weight_wrench(geom: PlatformGeometry, posture, rod_mass: float, gravity,
                      rotation=None) -> np.ndarray:
    """Wrench about O_B of the three rods' weight lumped at B_i (as the plant's dynamics does).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (3,)
        [roll (rad), pitch (rad), heave (m)].
    rod_mass : float
        m_rod per leg (kg).
    gravity : array_like, shape (3,)
        g, base frame (m/s^2).
    rotation : ndarray, shape (3, 3), optional
        R at ``posture`` if the caller has it (saves a pose computation).

    Returns
    -------
    ndarray, shape (6,)
        [force (N); torque about O_B (N m)], base frame.
    """
    if rotation is None:
        _, rotation = platform_pose(geom, posture)
    arms = geom.platform_joints @ rotation.T
    weight = rod_mass * np.asarray(gravity, dtype=float)
    return np.concatenate([3.0 * weight, np.cross(arms, weight).sum(axis=0)])


def observation_rows(geom: PlatformGeometry, posture, acceleration, omega, omega_dot,
                     rod_velocity, coulomb_velocity: float, gravity) -> np.ndarray:
    """Three rows of the projected observation matrix (3 x 16): P Y | diag(l_dot) | diag(S_f).

    Row i is leg i's equation  (P Y Phi_inertial)_i + b_i l_dot_i + A_f,i S_f(l_dot_i)
    = F_i - m_rod l_ddot_i + (P W_rods)_i. The friction enters along n_i (Eq. 27); in the full
    wrench its torque r_i x f_si belongs in the torque rows too (docs/equations.md, Eqs. 22-33),
    which P accounts for.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (3,)
        [roll (rad), pitch (rad), heave (m)].
    acceleration : array_like, shape (3,)
        Acceleration of O_B, base frame (m/s^2).
    omega, omega_dot : array_like, shape (3,)
        Angular velocity (rad/s) and acceleration (rad/s^2), base frame.
    rod_velocity : array_like, shape (3,)
        l_dot (m/s).
    coulomb_velocity : float
        v_eps of S_f (m/s).
    gravity : array_like, shape (3,)
        g, base frame (m/s^2).

    Returns
    -------
    ndarray, shape (3, 16)
        One row per leg, columns in ``PARAMETER_NAMES`` order (N per unit parameter).
    """
    _, rotation = platform_pose(geom, posture)
    return _observation_rows(actuated_projection(geom, posture), rotation, acceleration, omega,
                             omega_dot, rod_velocity, coulomb_velocity, gravity)


def _observation_rows(proj, rotation, acceleration, omega, omega_dot, rod_velocity,
                      coulomb_velocity, gravity) -> np.ndarray:
    rows = np.zeros((3, 16))
    rows[:, :10] = proj @ body_regressor(acceleration, omega, omega_dot, rotation, gravity)
    rows[:, 10:13] = np.diag(rod_velocity)
    rows[:, 13:16] = np.diag(np.tanh(np.asarray(rod_velocity) / coulomb_velocity))
    return rows


def pressure_leg_force(pressure_a, pressure_b, platform_cfg: PlatformConfig) -> np.ndarray:
    """F = p_a A_a - p_b A_b - p_atm (A_a - A_b) (N) from absolute pressures.

    See docs/equations.md, Eqs. 6-7.

    Parameters
    ----------
    pressure_a, pressure_b : array_like
        Chamber pressures (Pa, absolute), any shape with legs last.
    platform_cfg : PlatformConfig
        Cylinder areas and the atmospheric pressure (and gravity, rod mass where used).

    Returns
    -------
    ndarray
        Leg force (N), shaped like the pressures.
    """
    cyl, p_atm = platform_cfg.cylinder, platform_cfg.air.atmospheric_pressure
    return (np.asarray(pressure_a) * cyl.bore_area - np.asarray(pressure_b) * cyl.annulus_area
            - p_atm * (cyl.bore_area - cyl.annulus_area))


# --------------------------------------------------------------------------------------------
# Eqs. (8), (51): what the online estimator and the controller take
# --------------------------------------------------------------------------------------------

def static_load_share(geom: PlatformGeometry, posture, mass: float, first_moment,
                      platform_cfg: PlatformConfig) -> np.ndarray:
    """theta_i3 = -F_L,i + f_n,i of Eq. (51) at ``posture`` (N per leg).

    For Eq. (6) to hold at rest, 0 = Abar_a p_L + theta_3 with Abar_a p_L = A_a p_a - A_b p_b, so
    theta_3 = -(A_a p_a - A_b p_b) at static equilibrium: the actuation share of the gravity wrench
    [m g; m c x g] (P of :func:`actuated_projection`, the reading of J_f^-1 in docs/equations.md,
    Eq. 51), plus that of the rods' weight, minus the rod side's atmospheric force
    (A_a - A_b) p_atm (docs/equations.md, Eqs. 6-7).
    Negative for a board that rests on its legs (Table 2: -112, -63, -59 N).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (3,)
        [roll (rad), pitch (rad), heave (m)].
    mass : float
        m of board + load (kg).
    first_moment : array_like, shape (3,)
        m c_b about O_B, board frame (kg m).
    platform_cfg : PlatformConfig
        Cylinder areas and the atmospheric pressure (and gravity, rod mass where used).

    Returns
    -------
    ndarray, shape (3,)
        theta_i3 (N).
    """
    gravity = np.array([0.0, 0.0, -platform_cfg.simulation.gravity])
    _, rotation = platform_pose(geom, posture)
    s = rotation @ np.asarray(first_moment, dtype=float)
    wrench = np.concatenate([mass * gravity, np.cross(s, gravity)])
    wrench += rod_weight_wrench(geom, posture, platform_cfg.cylinder.moving_mass, gravity)
    cyl = platform_cfg.cylinder
    atmospheric = platform_cfg.air.atmospheric_pressure * (cyl.bore_area - cyl.annulus_area)
    return actuated_projection(geom, posture) @ wrench - atmospheric


def equivalent_masses(geom: PlatformGeometry, posture, mass: float, first_moment, inertia6,
                      rod_mass: float) -> np.ndarray:
    """M_e,i = diag(J^-T T^T M6 T J^-1)_i + m_rod: the inertia leg i sees (Eq. 6's M_e).

    The joint-space mass matrix of board + load at ``posture`` is J^-T T^T M6 T J^-1; Eq. (6)
    keeps its diagonal (the coupling is left to the robust term), and each rod adds its own mass.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (3,)
        [roll (rad), pitch (rad), heave (m)].
    mass : float
        m of board + load (kg).
    first_moment : array_like, shape (3,)
        m c_b about O_B, board frame (kg m).
    inertia6 : array_like, shape (6,)
        I11 I12 I13 I22 I23 I33 about O_B, board frame (kg m^2).
    rod_mass : float
        m_rod per leg (kg).

    Returns
    -------
    ndarray, shape (3,)
        M_e,i (kg).
    """
    _, rotation = platform_pose(geom, posture)
    to_twist = np.linalg.solve(velocity_jacobian(geom, posture).T,
                               twist_jacobian(geom, posture).T).T     # T J^-1 (6 x 3)
    joint = to_twist.T @ spatial_inertia(rotation, mass, first_moment, inertia6) @ to_twist
    return np.diag(joint) + rod_mass


# --------------------------------------------------------------------------------------------
# Kinematic reconstruction from measured rod positions
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BoardMotion:
    """Smoothed motion at the retained instants (K of them).

    Attributes
    ----------
    index : ndarray of int, shape (K,)
        Sample indices into the input arrays.
    posture : ndarray, shape (K, 3)
        [roll (rad), pitch (rad), heave (m)].
    acceleration : ndarray, shape (K, 3)
        Of O_B, base frame (m/s^2).
    omega, omega_dot : ndarray, shape (K, 3)
        Angular velocity (rad/s) and acceleration (rad/s^2), base frame.
    rod_velocity, rod_acceleration : ndarray, shape (K, 3)
        l_dot (m/s) and l_ddot (m/s^2).
    sliding : ndarray of bool, shape (K, 3)
        The leg slid one way at >= ``min_rod_speed`` over the whole kernel.
    pressure_a, pressure_b : ndarray, shape (K, 3)
        Smoothed chamber pressures (Pa, absolute).
    """
    index: np.ndarray          # (K,) sample indices into the input arrays
    posture: np.ndarray        # (K, 3)
    acceleration: np.ndarray   # (K, 3) of O_B, base frame
    omega: np.ndarray          # (K, 3) base frame
    omega_dot: np.ndarray      # (K, 3)
    rod_velocity: np.ndarray   # (K, 3)
    rod_acceleration: np.ndarray   # (K, 3)
    sliding: np.ndarray        # (K, 3) bool: leg slid one way at >= min_rod_speed over the kernel
    pressure_a: np.ndarray     # (K, 3) smoothed
    pressure_b: np.ndarray     # (K, 3) smoothed


def smoothing_kernels(sigma: float, truncate: float = 5.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian smoothing kernel and its first and second derivatives (sigma in samples).

    Convolving with them gives the smoothed signal and the exact derivatives of that smoothed
    signal (per sample; divide by dt, dt^2). The sampled, truncated derivative kernels are
    corrected to reproduce polynomials exactly (sum h1 = 0, sum k h1 = -1; sum h2 = 0,
    sum k^2 h2 = 2): a sampled g'' alone leaks a fraction of the signal itself into the
    acceleration, which at 0.3 Hz and sigma = 10 ms is several times the true acceleration.

    Parameters
    ----------
    sigma : float
        Standard deviation of the Gaussian (samples).
    truncate : float
        Half-width of the kernels in units of sigma.

    Returns
    -------
    tuple of ndarray
        (h0, h1, h2), each of length 2 ceil(truncate sigma) + 1.
    """
    half = int(math.ceil(truncate * sigma))
    k = np.arange(-half, half + 1, dtype=float)
    g = np.exp(-0.5 * (k / sigma) ** 2)
    h0 = g / g.sum()
    h1 = -k / sigma ** 2 * h0
    h1 *= -1.0 / np.sum(k * h1)
    h2 = (k ** 2 / sigma ** 4 - 1.0 / sigma ** 2) * h0
    moments = np.array([[h0.sum(), np.sum(k ** 2 * h0)], [np.sum(k ** 2 * h0), np.sum(k ** 4 * h0)]])
    a, b = np.linalg.solve(moments, [-h2.sum(), 2.0 - np.sum(k ** 2 * h2)])
    h2 = h2 + a * h0 + b * k ** 2 * h0
    return h0, h1, h2


def board_motion(geom: PlatformGeometry, samples: IdentificationSamples,
                 cfg: IdentificationConfig) -> BoardMotion:
    """Steps 1-2 of the module docstring: zero-phase smoothing, then exact kinematics.

    Raises :class:`IdentificationError` for a non-uniform time grid or too short a record.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    samples : IdentificationSamples
        The excitation data.
    cfg : IdentificationConfig
        estimation.yaml ``identification``: smoothing, stride, sliding speed, bridging.

    Returns
    -------
    BoardMotion
        The motion at the retained instants.
    """
    time = samples.time
    if time.shape[0] < 3:
        raise IdentificationError(f"samples: {time.shape[0]} instants; identification needs "
                                  f"at least {cfg.min_rows // 3 + 1}")
    steps = np.diff(time)
    dt = float(np.median(steps))
    if not dt > 0.0:
        raise IdentificationError("time: must increase")
    jitter = float(np.max(np.abs(steps - dt)) / dt)
    if jitter > cfg.max_sample_jitter:
        raise IdentificationError(f"time: sample interval varies by {jitter:.1%} of {dt:g} s "
                                  f"(limit {cfg.max_sample_jitter:.1%}); the smoothing kernels "
                                  f"need a uniform grid")
    kernels = smoothing_kernels(cfg.smoothing_sigma / dt)
    half = kernels[0].shape[0] // 2
    samples, unbridged = samples.bridged(int(math.floor(cfg.max_bridged_gap / dt + 1e-9)))
    if time.shape[0] < 4 * half + 1:
        raise IdentificationError(f"samples: {time.shape[0]} instants is too short for the "
                                  f"smoothing kernel ({2 * half + 1} samples) and its edges")

    def smooth(values, derivative=0):
        return convolve1d(values, kernels[derivative], axis=0, mode="nearest") / dt ** derivative

    rods = smooth(samples.rod_position)
    rod_velocity = smooth(samples.rod_position, 1)
    rod_acceleration = smooth(samples.rod_position, 2)
    # S_f is nonlinear: "smoothed S_f(v) = S_f(smoothed v)" only holds where S_f is saturated over
    # the kernel's support, i.e. the leg slides one way faster than min_rod_speed throughout it
    # (+-3 sigma carries 99.7 % of the weight).
    reach = 2 * int(math.ceil(3.0 * cfg.smoothing_sigma / dt)) + 1
    slowest_up = minimum_filter1d(rod_velocity, reach, axis=0, mode="nearest")
    slowest_down = maximum_filter1d(rod_velocity, reach, axis=0, mode="nearest")
    sliding = (slowest_up >= cfg.min_rod_speed) | (slowest_down <= -cfg.min_rod_speed)
    index = np.arange(half, time.shape[0] - half, cfg.sample_stride)
    # Left out: instants whose kernel reaches a gap too long to bridge, or a rod beyond its stroke
    # limit (an end stop's cushion pushes there, which Eq. 27's regressor does not hold).
    beyond = np.any(np.abs(samples.rod_position) > geom.rod_limit, axis=1)
    excluded = maximum_filter1d((unbridged | beyond).astype(np.uint8), 2 * half + 1, mode="nearest")
    index = index[excluded[index] == 0]
    if index.shape[0] == 0:
        raise IdentificationError(f"samples: no instant whose smoothing kernel ({2 * half + 1} "
                                  f"samples) stays clear of the gaps longer than max_bridged_gap "
                                  f"= {cfg.max_bridged_gap * 1e3:g} ms and of the end stops")
    count = index.shape[0]
    posture = np.empty((count, 3))
    acceleration = np.empty((count, 3))
    omega = np.empty((count, 3))
    omega_dot = np.empty((count, 3))
    guess = None
    h = _DIFFERENCE_STEP
    for row, k in enumerate(index):
        q = forward_kinematics(geom, rods[k], guess=guess)
        guess = q
        jac = velocity_jacobian(geom, q)
        q_dot = np.linalg.solve(jac, rod_velocity[k])
        jac_dot = (velocity_jacobian(geom, q + h * q_dot) - velocity_jacobian(geom, q - h * q_dot)) / (2 * h)
        q_ddot = np.linalg.solve(jac, rod_acceleration[k] - jac_dot @ q_dot)
        twist_jac = twist_jacobian(geom, q)
        twist_dot = (twist_jacobian(geom, q + h * q_dot) - twist_jacobian(geom, q - h * q_dot)) / (2 * h)
        twist = twist_jac @ q_dot
        twist_rate = twist_jac @ q_ddot + twist_dot @ q_dot
        posture[row] = q
        omega[row] = twist[3:]
        acceleration[row] = twist_rate[:3]
        omega_dot[row] = twist_rate[3:]
    return BoardMotion(index=index, posture=posture, acceleration=acceleration, omega=omega,
                       omega_dot=omega_dot, rod_velocity=rod_velocity[index],
                       rod_acceleration=rod_acceleration[index], sliding=sliding[index],
                       pressure_a=smooth(samples.pressure_a)[index],
                       pressure_b=smooth(samples.pressure_b)[index])


# --------------------------------------------------------------------------------------------
# The solve
# --------------------------------------------------------------------------------------------

def _check_motion(posture: np.ndarray, cfg: IdentificationConfig) -> None:
    limits = (("roll", cfg.min_roll_range, "rad"), ("pitch", cfg.min_pitch_range, "rad"),
              ("heave", cfg.min_heave_range, "m"))
    for axis, (name, limit, unit) in enumerate(limits):
        spread = float(np.ptp(posture[:, axis]))
        if spread < limit:
            raise IdentificationError(f"too little motion: {name} moved {spread:.4g} {unit} peak "
                                      f"to peak (min_{name}_range {limit:g} {unit}); the data "
                                      f"cannot excite the parameters")


OBSERVABLE = (0, 1, 2, 3, 4, 5, 7, 10, 11, 12, 13, 14, 15)
"""Indices of the parameters roll, pitch and heave excite directly: all but I13, I23, I33, which
only the parasitic yaw (Eq. 2, second order in the tilt) reaches."""


def parameter_scale(cfg: IdentificationConfig) -> np.ndarray:
    """Typical parameter sizes used to scale the columns of W_c.

    Parameters
    ----------
    cfg : IdentificationConfig
        The ``*_scale`` entries of estimation.yaml ``identification``.

    Returns
    -------
    ndarray, shape (16,)
        In ``PARAMETER_NAMES`` order (kg, kg m, kg m^2, N s/m, N).
    """
    return np.array([cfg.mass_scale] + [cfg.first_moment_scale] * 3 + [cfg.inertia_scale] * 6
                    + [cfg.viscous_scale] * 3 + [cfg.coulomb_scale] * 3)


def least_squares(matrix: np.ndarray, rhs: np.ndarray, cfg: IdentificationConfig):
    """Eq. (50) as least squares: column-scaled lstsq; refuses an ill-conditioned problem.

    See docs/equations.md, Eq. 50.

    Columns are scaled by typical parameter sizes (:func:`parameter_scale`): scaling by the data's
    own column norms would make a column of sensor noise (the inertia columns of a pure heave)
    look well conditioned. The refusal uses the condition number of the :data:`OBSERVABLE`
    columns; all 16 are solved (I13, I23, I33 with whatever the parasitic yaw reveals; their
    standard deviations say how little). Returns (Phi, condition number of the observable set,
    condition number of all 16, residual rms, parameter standard deviations).

    Parameters
    ----------
    matrix : ndarray, shape (rows, 16)
        The projected observation matrix (N per unit parameter).
    rhs : ndarray, shape (rows,)
        The measured side (N).
    cfg : IdentificationConfig
        Scales, ``min_rows`` and ``max_condition_number``.

    Raises
    ------
    IdentificationError
        For too few rows or a condition number above the limit, naming the least determined
        parameter combination.
    """
    rows = matrix.shape[0]
    if rows < cfg.min_rows:
        raise IdentificationError(f"too few samples: {rows} equations with sliding legs "
                                  f"(min_rows {cfg.min_rows})")
    scale = parameter_scale(cfg)
    scaled = matrix * scale
    observable = scaled[:, OBSERVABLE]
    _, singular, right = np.linalg.svd(observable, full_matrices=False)
    condition = float(singular[0] / singular[-1]) if singular[-1] > 0.0 else math.inf
    if not condition <= cfg.max_condition_number:
        weakest = right[-1]
        order = np.argsort(-np.abs(weakest))[:3]
        names = ", ".join(f"{PARAMETER_NAMES[OBSERVABLE[j]]} ({weakest[j]:+.2f})" for j in order)
        raise IdentificationError(f"poorly exciting data: condition number {condition:.3g} of the "
                                  f"scaled observation matrix exceeds max_condition_number "
                                  f"{cfg.max_condition_number:g}; least determined combination: "
                                  f"{names}")
    _, singular_all, right_all = np.linalg.svd(scaled, full_matrices=False)
    condition_all = float(singular_all[0] / singular_all[-1]) if singular_all[-1] > 0 else math.inf
    solution, *_ = np.linalg.lstsq(scaled, rhs, rcond=None)
    phi = solution * scale
    residual = rhs - matrix @ phi
    dof = max(rows - matrix.shape[1], 1)
    sigma2 = float(residual @ residual) / dof
    with np.errstate(divide="ignore"):
        covariance = sigma2 * (right_all.T / singular_all ** 2) @ right_all
    std = np.sqrt(np.abs(np.diag(covariance))) * scale
    return phi, condition, condition_all, float(np.sqrt(np.mean(residual ** 2))), std


def _resolve_config(cfg) -> tuple[IdentificationConfig, float]:
    if isinstance(cfg, EstimationConfig):
        return cfg.identification, cfg.rls.coulomb_velocity
    if isinstance(cfg, IdentificationConfig):
        return cfg, load_estimation_config().rls.coulomb_velocity
    raise TypeError("cfg: expected an EstimationConfig (preferred: it carries S_f's v_eps) or "
                    "an IdentificationConfig")


def identify(samples: IdentificationSamples, geometry: PlatformGeometry,
             platform_cfg: PlatformConfig, cfg) -> IdentificationResult:
    """Sec. 3.2 / Sec. 4: Phi_c from excitation data, then theta_0 (Eqs. 8, 51) and M_e.

    ``cfg`` is the :class:`EstimationConfig` (its ``identification`` section, and ``rls``'s
    ``coulomb_velocity`` so that S_f is the estimator's), or an :class:`IdentificationConfig` (S_f
    then from the packaged estimation.yaml). Raises :class:`IdentificationError` for data that is
    too short, too still, or too poorly exciting, naming the cause and the limit.

    Parameters
    ----------
    samples : IdentificationSamples
        Rod positions and chamber pressures recorded under PID on the excitation trajectory.
    geometry : PlatformGeometry
        Geometry of the platform.
    platform_cfg : PlatformConfig
        Cylinders, air, gravity, rod mass.
    cfg : EstimationConfig or IdentificationConfig
        See above.

    Returns
    -------
    IdentificationResult
        Phi_c, theta_0, M_e and the fit's condition numbers and residual.
    """
    id_cfg, coulomb_velocity = _resolve_config(cfg)
    gravity = np.array([0.0, 0.0, -platform_cfg.simulation.gravity])
    rod_mass = platform_cfg.cylinder.moving_mass
    motion = board_motion(geometry, samples, id_cfg)
    _check_motion(motion.posture, id_cfg)
    forces = pressure_leg_force(motion.pressure_a, motion.pressure_b, platform_cfg)
    rows, rhs = [], []
    for k in range(motion.index.shape[0]):
        q = motion.posture[k]
        _, rotation = platform_pose(geometry, q)
        proj = actuated_projection(geometry, q)
        w = _observation_rows(proj, rotation, motion.acceleration[k], motion.omega[k],
                              motion.omega_dot[k], motion.rod_velocity[k], coulomb_velocity, gravity)
        u = (forces[k] - rod_mass * motion.rod_acceleration[k]
             + proj @ rod_weight_wrench(geometry, q, rod_mass, gravity, rotation))
        moving = motion.sliding[k]
        rows.append(w[moving])
        rhs.append(u[moving])
    matrix = np.vstack(rows)
    vector = np.concatenate(rhs)
    phi, condition, condition_all, residual, std = least_squares(matrix, vector, id_cfg)
    mass, first_moment, inertia = phi[0], phi[1:4], phi[4:10]
    viscous, coulomb = phi[10:13], phi[13:16]
    home = np.zeros(3)
    theta3 = static_load_share(geometry, home, mass, first_moment, platform_cfg)
    return IdentificationResult(
        phi_c=phi, mass=float(mass), first_moment=first_moment.copy(), inertia=inertia.copy(),
        viscous=viscous.copy(), coulomb=coulomb.copy(),
        theta0=np.column_stack([viscous, coulomb, theta3]), theta_b0=np.zeros(3),
        equivalent_mass=equivalent_masses(geometry, home, mass, first_moment, inertia, rod_mass),
        condition_number=condition, condition_number_all=condition_all, residual_rms=residual, n_samples=int(motion.index.shape[0]),
        n_rows=int(matrix.shape[0]), parameter_std=std)
