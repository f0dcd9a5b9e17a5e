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
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config.control import TrajectoryCheckConfig
from .config.scenario import AXES, TrajectoryConfig
from .kinematics import PlatformGeometry, WorkspaceError, inverse_kinematics, jacobian_condition

_STENCIL_HALF = 4


class TrajectoryError(WorkspaceError):
    """A desired trajectory leaves the workspace or comes near a singular pose (before motion)."""


def smooth_ramp(t, ramp_time: float):
    """C3 ramp 0 -> 1 over ``ramp_time`` and its first three time derivatives (arrays)."""
    t = np.asarray(t, float)
    if ramp_time <= 0.0:
        one = np.where(t >= 0.0, 1.0, 0.0)
        zero = np.zeros_like(t)
        return one, zero, zero, zero
    s = np.clip(t / ramp_time, 0.0, 1.0)
    inside = (t > 0.0) & (t < ramp_time)
    r0 = s ** 4 * (35.0 - 84.0 * s + 70.0 * s ** 2 - 20.0 * s ** 3)
    r1 = np.where(inside, 140.0 * s ** 3 * (1.0 - s) ** 3, 0.0) / ramp_time
    r2 = np.where(inside, 420.0 * s ** 2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s), 0.0) / ramp_time ** 2
    r3 = np.where(inside, 840.0 * s * (1.0 - s) * (1.0 - 5.0 * s + 5.0 * s ** 2), 0.0) / ramp_time ** 3
    return r0, r1, r2, r3


def workspace_posture(spec: TrajectoryConfig, t, ramp_time: float):
    """Analytic posture q_d(t) (N,3) and its first three derivatives (each (N,3))."""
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


def _central_weights(order: int, half: int) -> np.ndarray:
    """Weights of the (2 half + 1)-point central difference of the given derivative order (h = 1)."""
    offsets = np.arange(-half, half + 1, dtype=float)
    powers = np.vander(offsets, increasing=True).T          # row k: offsets^k
    rhs = np.zeros(offsets.size)
    rhs[order] = float(np.prod(np.arange(1, order + 1)))
    return np.linalg.solve(powers, rhs)


@dataclass
class JointReference:
    """The controller's reference at one sample: posture and x_d with three derivatives."""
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
    """A checked trajectory sampled at the control period (arrays (N,3); row k is time k dt)."""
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
        k = min(max(k, 0), self.time.size - 1)
        return JointReference(k, float(self.time[k]), self.posture[k], self.posture_dot[k],
                              self.posture_ddot[k], self.position[k], self.velocity[k],
                              self.acceleration[k], self.jerk[k], self)

    @property
    def peak_to_peak(self) -> np.ndarray:
        """Range of each workspace axis over the run (the A_m used for relative errors)."""
        return self.posture.max(axis=0) - self.posture.min(axis=0)


def build_joint_trajectory(geom: PlatformGeometry, spec: TrajectoryConfig, duration: float,
                           dt: float, check: TrajectoryCheckConfig) -> JointTrajectory:
    """Sample, map through IK, differentiate and check a workspace trajectory (see module doc)."""
    if duration <= 0.0 or dt <= 0.0:
        raise ValueError(f"duration = {duration:g} s and dt = {dt:g} s: both must be > 0")
    n = int(round(duration / dt)) + 1
    h = _STENCIL_HALF
    t_ext = (np.arange(-h, n + h)) * dt
    q_ext = workspace_posture(spec, t_ext, check.ramp_time)[0]
    limit = geom.rod_limit - check.stroke_margin
    rods = np.empty_like(q_ext)
    for k, q in enumerate(q_ext):
        for axis in (0, 1):
            if abs(q[axis]) > geom.max_tilt:
                raise TrajectoryError(
                    f"trajectory at t = {t_ext[k]:.3f} s: {AXES[axis]} = {q[axis]:.4f} rad is "
                    f"outside the workspace (|{AXES[axis]}| <= {geom.max_tilt:.4f} rad)")
        rods[k] = inverse_kinematics(geom, q, check=False)
        worst = int(np.argmax(np.abs(rods[k])))
        if abs(rods[k, worst]) > limit:
            raise TrajectoryError(
                f"trajectory at t = {t_ext[k]:.3f} s: leg {worst + 1} rod position "
                f"{rods[k, worst] * 1e3:.2f} mm exceeds the stroke limit +-{limit * 1e3:.1f} mm "
                f"(half stroke {geom.half_stroke * 1e3:.0f} mm minus margins "
                f"{(geom.stroke_margin + check.stroke_margin) * 1e3:.0f} mm)")
    t = t_ext[h:-h]
    q, q1, q2, q3 = workspace_posture(spec, t, check.ramp_time)
    every = max(1, int(round(check.check_interval / dt)))
    max_cond = 0.0
    for k in range(0, n, every):
        cond = jacobian_condition(geom, q[k])
        max_cond = max(max_cond, cond)
        if cond > check.max_condition:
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
