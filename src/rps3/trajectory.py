"""Desired trajectories: workspace sines (roll, pitch, heave) mapped to joint space (Eq. 3).

* The workspace posture is analytic: a sum of sines per axis about an offset, each amplitude
  multiplied by a C3 ramp (the septic smoothstep 35s^4 - 84s^5 + 70s^6 - 20s^7), so the platform
  starts from rest with posture, velocity, acceleration and jerk all continuous.
* The joint-space x_d = IK(q_d(t)) (kinematics.inverse_kinematics, parasitic motion included) is
  sampled at the control period; x_d', x_d'', x_d''' (the backstepping needs all three) come from
  9-point central differences of IK along the analytic posture (orders 8, 8 and 6: with
  frequencies below 2 Hz and h = 1 ms truncation is below 1e-9 of the signal, round-off below
  1e-8 m/s^3; within 4 ms of the ramp's ends, where its 4th derivative jumps, the jerk errs by
  up to ~1e-4 m/s^3, 0.03 % of a typical peak). The tests check them against the chain rule with
  the analytic Jacobian.
* Before anything moves, :func:`build_joint_trajectory` checks every sample against the strokes
  (with margin) and the Jacobian's conditioning, and refuses with :class:`TrajectoryError`
  naming the time, the leg or axis and the limit.
* The IK and the Jacobian are evaluated for the whole trajectory at once (:func:`batch_rod_positions`,
  :func:`batch_velocity_jacobian`: Eqs. 1-3 on arrays, the same formulas as kinematics.py, checked
  against it sample by sample in the tests), so the setup of a 40 s run costs tens of milliseconds
  instead of a second.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config.control import TrajectoryCheckConfig
from .config.scenario import AXES, TrajectoryConfig
from .kinematics import PlatformGeometry, WorkspaceError, _parasitic_partials

_STENCIL_HALF = 4


class TrajectoryError(WorkspaceError):
    """A desired trajectory leaves the workspace or comes near a singular pose (before motion)."""


def smooth_ramp(t, ramp_time: float):
    """C3 ramp 0 -> 1 over ``ramp_time`` and its first three time derivatives.

    The septic smoothstep 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7, s = t / ramp_time.

    Parameters
    ----------
    t : array_like
        Times (s).
    ramp_time : float
        Ramp duration (s); 0 gives a step at t = 0.

    Returns
    -------
    tuple of ndarray
        (r, r', r'', r''') at ``t``, each shaped like ``t`` (1, 1/s, 1/s^2, 1/s^3).
    """
    t = np.asarray(t, float)
    if ramp_time <= 0.0:
        one = np.where(t >= 0.0, 1.0, 0.0)
        zero = np.zeros_like(t)
        return one, zero, zero, zero
    inside = (t > 0.0) & (t < ramp_time)
    r0, r1, r2, r3 = smooth_ramp_at(np.clip(t, 0.0, ramp_time), ramp_time)
    return r0, np.where(inside, r1, 0.0), np.where(inside, r2, 0.0), np.where(inside, r3, 0.0)


def smooth_ramp_at(t, ramp_time: float):
    """:func:`smooth_ramp` inside the ramp in plain arithmetic: for one float it costs a
    microsecond where the array version costs 60 (the rejoin blend evaluates it every sample).

    Parameters
    ----------
    t : float or ndarray
        Time (s), 0 <= t <= ramp_time.
    ramp_time : float
        Ramp duration (s), > 0.

    Returns
    -------
    tuple
        (r, r', r'', r''') at ``t`` (1, 1/s, 1/s^2, 1/s^3).
    """
    s = t / ramp_time
    return (s ** 4 * (35.0 - 84.0 * s + 70.0 * s ** 2 - 20.0 * s ** 3),
            140.0 * s ** 3 * (1.0 - s) ** 3 / ramp_time,
            420.0 * s ** 2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s) / ramp_time ** 2,
            840.0 * s * (1.0 - s) * (1.0 - 5.0 * s + 5.0 * s ** 2) / ramp_time ** 3)


def workspace_posture(spec: TrajectoryConfig, t, ramp_time: float):
    """Analytic posture q_d(t) and its first three derivatives.

    Parameters
    ----------
    spec : TrajectoryConfig
        The scenario's trajectory: sines per axis about an offset.
    t : array_like, shape (N,)
        Times (s).
    ramp_time : float
        Duration of the C3 ramp on every amplitude (s).

    Returns
    -------
    tuple of ndarray
        (q, q', q'', q'''), each (N, 3): rad, rad, m per column and their time derivatives.
    """
    t = np.atleast_1d(np.asarray(t, float))
    r0, r1, r2, r3 = smooth_ramp(t, ramp_time)
    out = [np.zeros((t.size, 3)) for _ in range(4)]
    out[0][:] = np.asarray(spec.offset, float)
    for j, axis in enumerate(AXES):
        for term in spec.components(axis):
            w = 2.0 * np.pi * term.frequency
            arg = w * t + term.phase
            s, c = np.sin(arg), np.cos(arg)
            a = term.amplitude
            # Derivatives of a * r(t) * sin(w t + phase) by the product rule.
            out[0][:, j] += a * r0 * s
            out[1][:, j] += a * (r1 * s + w * r0 * c)
            out[2][:, j] += a * (r2 * s + 2 * w * r1 * c - w ** 2 * r0 * s)
            out[3][:, j] += a * (r3 * s + 3 * w * r2 * c - 3 * w ** 2 * r1 * s - w ** 3 * r0 * c)
    return tuple(out)


def _rotations(angle):
    """Batched elementary rotations about x, y, z and their derivatives d/dangle, each (N,3,3)."""
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    stack = lambda rows: np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)
    return {
        "x": stack([[one, zero, zero], [zero, c, -s], [zero, s, c]]),
        "y": stack([[c, zero, s], [zero, one, zero], [-s, zero, c]]),
        "z": stack([[c, -s, zero], [s, c, zero], [zero, zero, one]]),
        "dx": stack([[zero, zero, zero], [zero, -s, -c], [zero, c, -s]]),
        "dy": stack([[-s, zero, c], [zero, zero, zero], [-c, zero, -s]]),
        "dz": stack([[-s, -c, zero], [c, -s, zero], [zero, zero, zero]]),
    }


def _batch_pose(geom: PlatformGeometry, posture, partials: bool = True):
    """Eqs. (1)-(2) on (N,3) postures: O_B positions (N,3), R (N,3,3), legs L_i (N,3,3) and, with
    ``partials``, the pieces of the Jacobian (parasitic partials, dR/dalpha, dR/dbeta)."""
    q = np.asarray(posture, float)
    alpha, beta, heave = q[:, 0], q[:, 1], q[:, 2]
    r = geom.platform_radius
    gamma, (x_a, y_a, g_a), (x_b, y_b, g_b) = _parasitic_partials(alpha, beta, r)
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    sg, cg = np.sin(gamma), np.cos(gamma)
    x = 0.5 * r * (cb * cg + sa * sb * sg - ca * cg)          # Eq. (2)
    y = r * cb * sg
    rot = np.empty((q.shape[0], 3, 3))                          # Eq. (1): Rx Ry Rz, expanded
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 0, 2] = cb * cg, -cb * sg, sb
    rot[:, 1, 0], rot[:, 1, 1], rot[:, 1, 2] = sa * sb * cg + ca * sg, ca * cg - sa * sb * sg, -sa * cb
    rot[:, 2, 0], rot[:, 2, 1], rot[:, 2, 2] = sa * sg - ca * sb * cg, ca * sb * sg + sa * cg, ca * cb
    position = np.stack([x, y, geom.home_height + heave], axis=1)
    legs = np.einsum("nij,kj->nki", rot, geom.platform_joints) + position[:, None, :] \
        - geom.base_joints[None, :, :]                          # Eq. (3)
    if not partials:
        return position, rot, legs, None
    ra, rb, rg = _rotations(alpha), _rotations(beta), _rotations(gamma)
    rx, ry, rz = ra["x"], rb["y"], rg["z"]
    rxy = rx @ ry
    d_alpha = ra["dx"] @ ry @ rz + (rxy @ rg["dz"]) * g_a[:, None, None]
    d_beta = rx @ rb["dy"] @ rz + (rxy @ rg["dz"]) * g_b[:, None, None]
    partials = (x_a, y_a, x_b, y_b, d_alpha, d_beta)
    return position, rot, legs, partials


def batch_rod_positions(geom: PlatformGeometry, posture) -> np.ndarray:
    """Eq. (3) for many postures: rod positions l_i = |L_i| - L_0 (no limit check).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (N, 3)
        Postures [roll (rad), pitch (rad), heave (m)], one per row.

    Returns
    -------
    ndarray, shape (N, 3)
        Rod positions (m).
    """
    _, _, legs, _ = _batch_pose(geom, posture, partials=False)
    return np.linalg.norm(legs, axis=2) - geom.mid_stroke_length


def batch_velocity_jacobian(geom: PlatformGeometry, posture) -> np.ndarray:
    """J with l_dot = J q_dot for many postures (row i: n_i^T dB_i/dq, parasitic partials included).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (N, 3)
        Postures [roll (rad), pitch (rad), heave (m)], one per row.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        As :func:`rps3.kinematics.velocity_jacobian`, per posture.
    """
    _, _, legs, (x_a, y_a, x_b, y_b, d_alpha, d_beta) = _batch_pose(geom, posture)
    n = legs / np.linalg.norm(legs, axis=2, keepdims=True)
    zero = np.zeros_like(x_a)
    dp_alpha = np.stack([x_a, y_a, zero], axis=1)
    dp_beta = np.stack([x_b, y_b, zero], axis=1)
    joint_alpha = dp_alpha[:, None, :] + np.einsum("nij,kj->nki", d_alpha, geom.platform_joints)
    joint_beta = dp_beta[:, None, :] + np.einsum("nij,kj->nki", d_beta, geom.platform_joints)
    jac = np.empty(legs.shape)
    jac[:, :, 0] = np.sum(n * joint_alpha, axis=2)
    jac[:, :, 1] = np.sum(n * joint_beta, axis=2)
    jac[:, :, 2] = n[:, :, 2]
    return jac


def batch_twist_jacobian(geom: PlatformGeometry, posture) -> np.ndarray:
    """T with [v_OB; omega] = T q_dot (base frame) for many postures.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (N, 3)
        Postures [roll (rad), pitch (rad), heave (m)], one per row.

    Returns
    -------
    ndarray, shape (N, 6, 3)
        As :func:`rps3.kinematics.twist_jacobian`, per posture.
    """
    q = np.asarray(posture, float)
    alpha, beta = q[:, 0], q[:, 1]
    _, (x_a, y_a, g_a), (x_b, y_b, g_b) = _parasitic_partials(alpha, beta, geom.platform_radius)
    sa, ca, sb, cb = np.sin(alpha), np.cos(alpha), np.sin(beta), np.cos(beta)
    ez = np.stack([sb, -sa * cb, ca * cb], axis=1)             # Rx Ry e_z
    tj = np.zeros((q.shape[0], 6, 3))
    tj[:, 0, 0], tj[:, 0, 1] = x_a, x_b
    tj[:, 1, 0], tj[:, 1, 1] = y_a, y_b
    tj[:, 2, 2] = 1.0
    tj[:, 3:, 0] = ez * g_a[:, None]
    tj[:, 3, 0] += 1.0
    tj[:, 3:, 1] = ez * g_b[:, None]
    tj[:, 4, 1] += ca                                           # Rx e_y = [0, ca, sa]
    tj[:, 5, 1] += sa
    return tj


def batch_leg_directions(geom: PlatformGeometry, posture) -> np.ndarray:
    """Unit leg vectors n_i for many postures, rows per leg.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (N, 3)
        Postures [roll (rad), pitch (rad), heave (m)], one per row.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        [k, i] is n_i at posture k.
    """
    _, _, legs, _ = _batch_pose(geom, posture, partials=False)
    return legs / np.linalg.norm(legs, axis=2, keepdims=True)


def batch_rotation(geom: PlatformGeometry, posture) -> np.ndarray:
    """R of Eq. (1) with the parasitic yaw of Eq. (2), for many postures.

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    posture : array_like, shape (N, 3)
        Postures [roll (rad), pitch (rad), heave (m)], one per row.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        Board-to-base rotation per posture.
    """
    return _batch_pose(geom, posture, partials=False)[1]


def _central_weights(order: int, half: int) -> np.ndarray:
    """Weights of the (2 half + 1)-point central difference of the given derivative order (h = 1)."""
    offsets = np.arange(-half, half + 1, dtype=float)
    powers = np.vander(offsets, increasing=True).T          # row k: offsets^k
    rhs = np.zeros(offsets.size)
    rhs[order] = float(np.prod(np.arange(1, order + 1)))
    return np.linalg.solve(powers, rhs)


@dataclass
class JointReference:
    """The controller's reference at one sample: posture and x_d with three derivatives.

    Attributes
    ----------
    index : int
        Sample index k.
    time : float
        t_k (s) from the start of the trajectory.
    posture, posture_dot, posture_ddot : ndarray, shape (3,)
        q_d and its derivatives ([rad, rad, m] and per s, per s^2).
    position, velocity, acceleration, jerk : ndarray, shape (3,)
        x_d and its three derivatives (m, m/s, m/s^2, m/s^3).
    source : JointTrajectory or None
        The trajectory this sample belongs to; None for a reference off the plan (a rejoin blend).
    """
    index: int
    time: float
    posture: np.ndarray
    posture_dot: np.ndarray
    posture_ddot: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    source: "JointTrajectory | None" = None


@dataclass
class JointTrajectory:
    """A checked trajectory sampled at the control period (row k is time k dt).

    Attributes
    ----------
    time : ndarray, shape (N,)
        t_k (s).
    posture, posture_dot, posture_ddot, posture_dddot : ndarray, shape (N, 3)
        q_d and its three derivatives ([rad, rad, m] and per s, s^2, s^3).
    position, velocity, acceleration, jerk : ndarray, shape (N, 3)
        x_d = IK(q_d) and its three derivatives (m, m/s, m/s^2, m/s^3).
    dt : float
        Control period (s).
    spec : TrajectoryConfig
        The workspace trajectory it was built from.
    min_stroke_clearance : float
        Smallest (limit - |l|) over the run (m).
    max_condition : float
        Largest cond(J) at the checked samples.
    """
    time: np.ndarray
    posture: np.ndarray
    posture_dot: np.ndarray
    posture_ddot: np.ndarray
    posture_dddot: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    dt: float
    spec: TrajectoryConfig
    min_stroke_clearance: float     # m, smallest (limit - |l|) over the run
    max_condition: float            # largest cond(J) at the checked samples

    def __len__(self) -> int:
        return self.time.size

    def reference(self, k: int) -> JointReference:
        """The reference at sample ``k``, clamped to the trajectory's ends.

        Parameters
        ----------
        k : int
            Sample index.

        Returns
        -------
        JointReference
            Views of row k of every array.
        """
        k = min(max(k, 0), self.time.size - 1)
        return JointReference(k, float(self.time[k]), self.posture[k], self.posture_dot[k],
                              self.posture_ddot[k], self.position[k], self.velocity[k],
                              self.acceleration[k], self.jerk[k], self)

    @property
    def peak_to_peak(self) -> np.ndarray:
        """Range of each workspace axis over the run: twice the amplitude A_m of Eq. 52."""
        return self.posture.max(axis=0) - self.posture.min(axis=0)


def build_joint_trajectory(geom: PlatformGeometry, spec: TrajectoryConfig, duration: float,
                           dt: float, check: TrajectoryCheckConfig) -> JointTrajectory:
    """Sample, map through IK, differentiate and check a workspace trajectory (see module doc).

    Parameters
    ----------
    geom : PlatformGeometry
        Geometry of the platform.
    spec : TrajectoryConfig
        The workspace trajectory (sines per axis).
    duration : float
        Length (s).
    dt : float
        Control period (s).
    check : TrajectoryCheckConfig
        control.yaml ``trajectory``: ramp time, stroke margin, conditioning limit.

    Returns
    -------
    JointTrajectory
        N = round(duration / dt) + 1 samples.

    Raises
    ------
    TrajectoryError
        If a sample leaves the tilt limit or the strokes, or cond(J) exceeds the limit; the message
        names the time, the axis or leg and the limit.
    """
    if duration <= 0.0 or dt <= 0.0:
        raise ValueError(f"duration = {duration:g} s and dt = {dt:g} s: both must be > 0")
    n = int(round(duration / dt)) + 1
    h = _STENCIL_HALF
    t_ext = (np.arange(-h, n + h)) * dt
    q_ext, q1, q2, q3 = workspace_posture(spec, t_ext, check.ramp_time)
    limit = geom.rod_limit - check.stroke_margin
    tilted = np.abs(q_ext[:, :2]) > geom.max_tilt
    if tilted.any():
        k, axis = np.argwhere(tilted)[0]
        raise TrajectoryError(
            f"trajectory at t = {t_ext[k]:.3f} s: {AXES[axis]} = {q_ext[k, axis]:.4f} rad is "
            f"outside the workspace (|{AXES[axis]}| <= {geom.max_tilt:.4f} rad)")
    rods = batch_rod_positions(geom, q_ext)
    if not np.all(np.isfinite(rods)):
        k = int(np.argwhere(~np.isfinite(rods))[0, 0])
        raise TrajectoryError(f"trajectory at t = {t_ext[k]:.3f} s: posture {q_ext[k]} is not finite")
    beyond = np.abs(rods) > limit
    if beyond.any():
        k, worst = np.argwhere(beyond)[0]
        raise TrajectoryError(
            f"trajectory at t = {t_ext[k]:.3f} s: leg {worst + 1} rod position "
            f"{rods[k, worst] * 1e3:.2f} mm exceeds the stroke limit +-{limit * 1e3:.1f} mm "
            f"(half stroke {geom.half_stroke * 1e3:.0f} mm minus margins "
            f"{(geom.stroke_margin + check.stroke_margin) * 1e3:.0f} mm)")
    t = t_ext[h:-h]
    q, q1, q2, q3 = (a[h:-h] for a in (q_ext, q1, q2, q3))
    every = max(1, int(round(check.check_interval / dt)))
    checked = np.arange(0, n, every)
    conds = np.linalg.cond(batch_velocity_jacobian(geom, q[checked]))
    max_cond = float(np.max(conds))
    bad = np.flatnonzero(~(conds <= check.max_condition))
    if bad.size:
        k = int(checked[bad[0]])
        cond = float(conds[bad[0]])
        raise TrajectoryError(
            f"trajectory at t = {t[k]:.3f} s: velocity Jacobian condition number {cond:.1f} "
            f"exceeds {check.max_condition:g} (near a singular pose at roll {q[k, 0]:.4f} rad, "
            f"pitch {q[k, 1]:.4f} rad, heave {q[k, 2] * 1e3:.1f} mm)")
    derivs = []
    for order in (1, 2, 3):
        w = _central_weights(order, h) / dt ** order
        d = np.zeros((n, 3))
        for j, wj in enumerate(w):
            d += wj * rods[j:j + n]
        derivs.append(d)
    return JointTrajectory(time=t, posture=q, posture_dot=q1, posture_ddot=q2, posture_dddot=q3,
                           position=rods[h:-h].copy(), velocity=derivs[0], acceleration=derivs[1],
                           jerk=derivs[2], dt=dt, spec=spec,
                           min_stroke_clearance=float(limit - np.max(np.abs(rods))),
                           max_condition=max_cond)
