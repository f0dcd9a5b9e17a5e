"""Motion cueing (issue 16): a vehicle's 6-DoF motion -> the platform's roll, pitch and heave.

The classical washout of Reid & Nahon 1985 ("Flight simulation motion-base drive algorithms:
part 1", UTIAS Report 296; also Nahon & Reid 1990, J. Guidance 13(2)), cut to a 3-DoF
roll-pitch-heave platform, followed by soft limits and a C3 smoothing stage:

1. :func:`washout_transfer` / :class:`LtiBank`: per channel a gain and a high-pass of the
   configured order; heave takes the vertical specific-force deviation f_z - g and integrates twice,
   roll and pitch take the vehicle's body rates and integrate once. The order is at least the
   number of integrations + 1 (config/cueing.py), so a sustained input washes out to neutral.
2. :class:`TiltCoordination`: the low-passed longitudinal / lateral specific force becomes a
   sustained pitch / roll, pitch = -asin(k f_x / g), roll = asin(k f_y / g) (the seat faces +x;
   gravity through the tilted seat gives the occupant the sustained force), soft-limited to
   ``tilt.max_tilt`` and moved by a tanh rate limiter strictly below ``tilt.rate_limit`` (< 3 deg/s,
   the rotation threshold Reid & Nahon use, so the tilt itself is not perceived as a rotation).
   Surge and sway onset, which a 3-RPS platform cannot translate, are cued only by this channel.
3. :func:`soft_limit`: per axis linear up to ``knee`` x box, then a tanh bend onto the box: smooth
   (C2) and never clipping.
4. :class:`SoftRateLimiter`: a critically damped 2nd-order follower whose velocity command and
   acceleration are tanh-saturated: |velocity| <= V and |acceleration| < A hold strictly at every
   sample (the discrete update cannot overshoot its command, dt k < 1).
5. :class:`CriticallyDampedSmoother`: (w/(s + w))^4 per axis, discretised exactly (ZOH); its four
   states are posture, velocity, acceleration and jerk, so the output is C3 and its derivatives
   are exact, not differences. Its impulse response is positive with unit area, so its output stays
   in the convex hull of its input (the box plus the limiter's braking allowance, which
   config/cueing.py check_against_platform checks against the strokes and singular poses), and its
   velocity and acceleration stay within the limiter's.

:class:`MotionCueing` chains them; :func:`cue_series` runs a whole series; :func:`rod_reference`
maps a posture with three derivatives to the rods (Eq. 3 with parasitic motion) with theirs, as
the controllers' reference needs (one compiled call, ~5 us: the live path runs it per sample);
:func:`joint_trajectory_of` turns a whole series into a rps3.trajectory.JointTrajectory for the
in-process closed loop and the node's file plans. No ROS import.

Measured (tests/test_cueing.py; the adversarial cases at ~100 % of the velocity and acceleration
bounds): the posture stays within 1.001 x the soft box (the braking allowance is never used up),
rods at most 70 mm of the 90 mm the box is checked for; ARCPI on the simulated plant follows the
cued sample drive within 0.21 / 0.22 mrad and 0.18 mm rms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import expm

from .config.cueing import INTEGRATIONS, CueingConfig, HighPassConfig

TWO_PI = 2.0 * math.pi
BOUND_SHARE = 0.999       # SoftRateLimiter runs at this share of the configured bounds


# ---- 1. washout filters ---------------------------------------------------------------------------
def highpass_denominator(cfg: HighPassConfig) -> np.ndarray:
    """Denominator of the high-pass of ``cfg.order``: (s^2 + 2 zeta w s + w^2)^(order // 2),
    times (s + w_b) for an odd order (polynomial, highest power first, rad/s)."""
    w, wb = TWO_PI * cfg.cutoff, TWO_PI * cfg.first_order_cutoff
    den = np.array([1.0])
    for _ in range(cfg.order // 2):
        den = np.polymul(den, [1.0, 2.0 * cfg.damping * w, w * w])
    if cfg.order % 2:
        den = np.polymul(den, [1.0, wb])
    return den


def washout_transfer(cfg: HighPassConfig, integrations: int) -> tuple[np.ndarray, np.ndarray]:
    """K s^n / D(s) / s^k = K s^(n-k) / D(s): the high-pass of order n followed by k integrations
    (Reid & Nahon 1985, the classical washout's translational (k = 2) and rotational (k = 1)
    channels). Requires n > k (enforced by config/cueing.py), so the result is strictly proper
    and its static gain is 0: a sustained input washes out."""
    n, k = cfg.order, integrations
    if n <= k:
        raise ValueError(f"order {n} with {k} integrations: the washout would not return to neutral")
    num = np.zeros(n - k + 1)
    num[0] = cfg.gain
    return num, highpass_denominator(cfg)


def lowpass_transfer(cutoff_hz: float, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """w^2 / (s^2 + 2 zeta w s + w^2): the tilt-coordination low-pass (unit static gain)."""
    w = TWO_PI * cutoff_hz
    return np.array([w * w]), np.array([1.0, 2.0 * damping * w, w * w])


def zoh_state_space(num, den, dt: float):
    """(A, B, C, D) of num/den discretised exactly with a zero-order hold at step ``dt``."""
    from scipy.signal import cont2discrete, tf2ss
    a, b, c, d = tf2ss(num, den)
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), dt, method="zoh")
    return ad, bd[:, 0], cd[0], float(dd[0, 0])


class LtiBank:
    """Several SISO transfer functions side by side as one block-diagonal discrete system
    (input i -> output i): one matrix product per step."""

    def __init__(self, transfers, dt: float):
        blocks = [zoh_state_space(num, den, dt) for num, den in transfers]
        sizes = [blk[0].shape[0] for blk in blocks]
        n, m = sum(sizes), len(blocks)
        self.a = np.zeros((n, n))
        self.b = np.zeros((n, m))
        self.c = np.zeros((m, n))
        self.d = np.zeros(m)
        at = 0
        for i, (ad, bd, cd, dd) in enumerate(blocks):
            s = slice(at, at + sizes[i])
            self.a[s, s], self.b[s, i], self.c[i, s], self.d[i] = ad, bd, cd, dd
            at += sizes[i]
        self.state = np.zeros(n)

    def reset(self) -> None:
        self.state[:] = 0.0

    def step(self, u: np.ndarray) -> np.ndarray:
        y = self.c @ self.state + self.d * u
        self.state = self.a @ self.state + self.b @ u
        return y


# ---- 2. tilt coordination -------------------------------------------------------------------------
def tilt_targets(lowpassed_force_xy, gravity: float, max_tilt: float, knee: float) -> np.ndarray:
    """[roll, pitch] whose gravity component reproduces the (scaled, low-passed) longitudinal and
    lateral specific force: roll = asin(f_y / g), pitch = -asin(f_x / g), with sin soft-limited to
    sin(max_tilt) (:func:`soft_limit`)."""
    fx, fy = lowpassed_force_xy
    limit = math.sin(max_tilt)
    return (math.asin(soft_limit_scalar(fy / gravity, limit, knee)),
            -math.asin(soft_limit_scalar(fx / gravity, limit, knee)))


class TiltCoordination:
    """Rate-limited tilt toward :func:`tilt_targets`: theta' = R tanh(G (target - theta) / R), so
    |theta'| < R strictly (R = tilt.rate_limit below the ~3 deg/s rotation threshold, Reid & Nahon
    1985; G = tilt.rate_gain its linear gain). Explicit at dt with G dt < 1: it cannot overshoot."""

    def __init__(self, cfg: CueingConfig, dt: float):
        self.cfg, self.dt = cfg, dt
        if cfg.tilt.rate_gain * dt >= 1.0:
            raise ValueError(f"tilt.rate_gain x dt = {cfg.tilt.rate_gain * dt:g}: must be < 1")
        self.angle = np.zeros(2)        # [roll, pitch]
        self.rate = np.zeros(2)

    def reset(self) -> None:
        self.angle[:] = 0.0
        self.rate[:] = 0.0

    def step(self, lowpassed_force_xy) -> np.ndarray:
        t = self.cfg.tilt
        target = tilt_targets(lowpassed_force_xy, self.cfg.gravity, t.max_tilt, self.cfg.limits.knee)
        r, g = t.rate_limit, t.rate_gain
        roll = r * math.tanh(g * (target[0] - self.angle[0]) / r)
        pitch = r * math.tanh(g * (target[1] - self.angle[1]) / r)
        self.rate = np.array([roll, pitch])
        self.angle = self.angle + self.dt * self.rate
        return self.angle


# ---- 3. soft limits -------------------------------------------------------------------------------
def soft_limit(x, limit, knee: float):
    """Identity up to knee x limit, then knee L + (1 - knee) L tanh((|x| - knee L) / ((1 - knee) L)):
    C2 (slope 1 and curvature 0 at the knee), strictly inside +-limit, slope in (0, 1]: never a clip."""
    x = np.asarray(x, float)
    limit = np.asarray(limit, float)
    k = knee * limit
    span = (1.0 - knee) * limit
    ax = np.abs(x)
    bent = k + span * np.tanh((ax - k) / span)
    out = np.sign(x) * np.where(ax <= k, ax, bent)
    return float(out) if out.ndim == 0 else out


def soft_limit_scalar(x: float, limit: float, knee: float) -> float:
    """:func:`soft_limit` of one float (the per-sample path)."""
    k = knee * limit
    ax = abs(x)
    if ax <= k:
        return x
    span = limit - k
    return math.copysign(k + span * math.tanh((ax - k) / span), x)


# ---- 4. velocity / acceleration limiter -----------------------------------------------------------
class SoftRateLimiter:
    """Critically damped 2nd-order follower of a target u with soft velocity and acceleration bounds:

        v_cmd = V tanh(k1 (u - p) / V),   p'' = A tanh(k2 (v_cmd - p') / A),

    with k1 = w/2, k2 = 2w (linear range: p'' + 2w p' + w^2 p = w^2 u, critically damped, no
    overshoot). Semi-implicit Euler at dt with k2 dt < 1: v moves toward v_cmd without passing it,
    so |p'| <= V and |p''| <= A at every sample (V, A at BOUND_SHARE of the configured bounds)."""

    def __init__(self, bandwidth_hz: float, velocity, acceleration, dt: float):
        w = TWO_PI * bandwidth_hz
        self.k1, self.k2 = 0.5 * w, 2.0 * w
        if self.k2 * dt >= 1.0:
            raise ValueError(f"smoothing.limiter_bandwidth = {bandwidth_hz:g} Hz: 2 w dt = "
                             f"{self.k2 * dt:g} must be < 1 at dt = {dt:g} s")
        # at BOUND_SHARE of the bounds: the smoother after it sees a sampled (held) input, and the
        # Riemann sum of its unit-area impulse response exceeds 1 by ~1e-7: the output then stays
        # strictly within the configured bounds, not within them plus round-off
        self.v_max = BOUND_SHARE * np.asarray(velocity, float)
        self.a_max = BOUND_SHARE * np.asarray(acceleration, float)
        self.dt = dt
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.a = np.zeros(3)

    def reset(self, p=None) -> None:
        self.p = np.zeros(3) if p is None else np.asarray(p, float).copy()
        self.v = np.zeros(3)
        self.a = np.zeros(3)

    def step(self, u) -> np.ndarray:
        p, v, a, dt = self.p, self.v, self.a, self.dt
        for i in range(3):
            vm, am = self.v_max[i], self.a_max[i]
            v_cmd = vm * math.tanh(self.k1 * (u[i] - p[i]) / vm)
            a[i] = am * math.tanh(self.k2 * (v_cmd - v[i]) / am)
            v[i] += dt * a[i]
            p[i] += dt * v[i]
        return p


# ---- 5. C3 smoothing ------------------------------------------------------------------------------
class CriticallyDampedSmoother:
    """(w/(s + w))^4 per axis in phase variables [y, y', y'', y'''] (y'''' = w^4 (u - y) - 4 w^3 y'
    - 6 w^2 y'' - 4 w y'''), discretised exactly with the input held over each step: y''' is
    continuous (C3), and the states are the posture's exact first three derivatives."""

    def __init__(self, bandwidth_hz: float, dt: float):
        w = TWO_PI * bandwidth_hz
        a = np.zeros((5, 5))
        a[0, 1] = a[1, 2] = a[2, 3] = 1.0
        a[3, :4] = [-w ** 4, -4 * w ** 3, -6 * w ** 2, -4 * w]
        a[3, 4] = w ** 4
        phi = expm(a * dt)               # augmented with the held input as a constant state
        self.ad, self.bd = phi[:4, :4], phi[:4, 4]
        self.state = np.zeros((4, 3))    # rows: y, y', y'', y'''; columns: roll, pitch, heave

    def reset(self, posture=None) -> None:
        self.state = np.zeros((4, 3))
        if posture is not None:
            self.state[0] = posture

    def step(self, u) -> np.ndarray:
        self.state = self.ad @ self.state + self.bd[:, None] * u
        return self.state


# ---- the chain ------------------------------------------------------------------------------------
@dataclass
class CueingSample:
    """One output sample: posture [roll, pitch, heave] (rad, rad, m) and its three derivatives,
    with the channels it came from (for tests and reports)."""
    posture: np.ndarray
    posture_dot: np.ndarray
    posture_ddot: np.ndarray
    posture_dddot: np.ndarray
    demand: np.ndarray          # washout + tilt before the soft limits
    tilt: np.ndarray            # tilt-coordination [roll, pitch]
    tilt_rate: np.ndarray


class MotionCueing:
    """Classical washout + tilt coordination + soft limits + C3 smoothing, one control period per
    :meth:`step` (module doc). Input per step: the occupant's specific force (m/s^2, vehicle body
    frame x forward, y left, z up: [0, 0, +g] at rest) and angular rate (rad/s, body frame)."""

    def __init__(self, cfg: CueingConfig, dt: float):
        self.cfg, self.dt = cfg, dt
        ch = cfg.channels()
        tilt = cfg.tilt
        lp = lowpass_transfer(tilt.cutoff, tilt.damping)
        # inputs: [f_z - g, w_x, w_y, k_lon f_x, k_lat f_y] -> [heave, roll, pitch, f_x lp, f_y lp]
        self.linear = LtiBank([washout_transfer(ch["heave"], INTEGRATIONS["heave"]),
                               washout_transfer(ch["roll"], INTEGRATIONS["roll"]),
                               washout_transfer(ch["pitch"], INTEGRATIONS["pitch"]), lp, lp], dt)
        self.tilt = TiltCoordination(cfg, dt)
        lim = cfg.limits
        self.box = lim.box()
        self.limiter = SoftRateLimiter(cfg.smoothing.limiter_bandwidth, lim.velocity(),
                                       lim.acceleration(), dt)
        self.smoother = CriticallyDampedSmoother(cfg.smoothing.bandwidth, dt)
        self._u = np.zeros(5)

    def reset(self) -> None:
        self.linear.reset()
        self.tilt.reset()
        self.limiter.reset()
        self.smoother.reset()

    def step(self, specific_force, angular_rate) -> CueingSample:
        f = specific_force
        t = self.cfg.tilt
        u = self._u
        u[0] = f[2] - self.cfg.gravity
        u[1], u[2] = angular_rate[0], angular_rate[1]
        u[3], u[4] = t.longitudinal_gain * f[0], t.lateral_gain * f[1]
        y = self.linear.step(u)
        tilt = self.tilt.step((y[3], y[4]))
        demand = (y[1] + tilt[0], y[2] + tilt[1], y[0])
        box, knee = self.box, self.cfg.limits.knee
        target = [soft_limit_scalar(demand[i], box[i], knee) for i in range(3)]
        p = self.limiter.step(target)
        s = self.smoother.step(p)
        return CueingSample(s[0].copy(), s[1].copy(), s[2].copy(), s[3].copy(), np.array(demand),
                            tilt, self.tilt.rate)


@dataclass
class CueingSeries:
    """:func:`cue_series`'s result, arrays (N, 3) (tilt (N, 2))."""
    time: np.ndarray
    posture: np.ndarray
    posture_dot: np.ndarray
    posture_ddot: np.ndarray
    posture_dddot: np.ndarray
    demand: np.ndarray
    tilt: np.ndarray
    tilt_rate: np.ndarray


def cue_series(cfg: CueingConfig, specific_force, angular_rate, dt: float) -> CueingSeries:
    """Run :class:`MotionCueing` over input series sampled at ``dt`` ((N, 3) each), from rest."""
    f = np.asarray(specific_force, float)
    w = np.asarray(angular_rate, float)
    cueing = MotionCueing(cfg, dt)
    n = f.shape[0]
    out = {name: np.empty((n, 3)) for name in ("posture", "posture_dot", "posture_ddot",
                                                "posture_dddot", "demand")}
    tilt, tilt_rate = np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        s = cueing.step(f[k], w[k])
        out["posture"][k], out["posture_dot"][k] = s.posture, s.posture_dot
        out["posture_ddot"][k], out["posture_dddot"][k] = s.posture_ddot, s.posture_dddot
        out["demand"][k], tilt[k], tilt_rate[k] = s.demand, s.tilt, s.tilt_rate
    return CueingSeries(time=np.arange(n) * dt, tilt=tilt, tilt_rate=tilt_rate, **out)


# ---- rods for the controllers ---------------------------------------------------------------------
_ROD_STEP = 2e-3          # s: the stencil step of rod_reference
_HALF = 4


def rod_reference(geom, posture, posture_dot, posture_ddot, posture_dddot):
    """Rods x_d and their first three time derivatives (each (3,)) at a posture moving with the
    given derivatives: Eq. (3) (rps3.trajectory.batch_rod_positions, parasitic motion included)
    along the posture's cubic Taylor polynomial q(t + h), differentiated by 9-point central
    differences (orders 8, 8, 6). The first three derivatives of l(q(t)) at t depend only on q and
    its first three derivatives (chain rule), so the polynomial gives them exactly up to the
    stencil's truncation (the rod's 9th derivative h^8: below 1e-9 here) and round-off (~1e-8 m/s^3
    at h = 2 ms)."""
    out = _rod_reference(np.asarray(posture, float), np.asarray(posture_dot, float),
                         np.asarray(posture_ddot, float), np.asarray(posture_dddot, float), _ROD_STEP,
                         _stencil(), geom.platform_radius, geom.home_height, geom.mid_stroke_length,
                         geom.platform_joints, geom.base_joints)
    return out[0], out[1], out[2], out[3]


_STENCIL: list = []


@njit(cache=True)
def _rod_reference(q0, q1, q2, q3, step, weights, r, home, length, platform_joints, base_joints):
    """rod_reference's stencil in one compiled call: rows rods and their three derivatives (4, 3)."""
    m = weights.shape[1]
    half = m // 2
    q = np.empty((m, 3))
    for j in range(m):
        h = (j - half) * step
        for a in range(3):
            q[j, a] = q0[a] + h * (q1[a] + h * (q2[a] / 2.0 + h * q3[a] / 6.0))
    rods = _rod_positions(q, r, home, length, platform_joints, base_joints)
    out = np.zeros((4, 3))
    for i in range(3):
        out[0, i] = rods[half, i]
        for o in range(3):
            acc = 0.0
            for j in range(m):
                acc += weights[o, j] * rods[j, i]
            out[o + 1, i] = acc
    return out


@njit(cache=True)
def _rod_positions(q, r, home, length, platform_joints, base_joints):
    """Eqs. (1)-(3) for (n, 3) postures, as rps3.trajectory.batch_rod_positions computes them (the
    tests compare the two), in one compiled loop: the live path's 9-posture stencil costs a few
    microseconds instead of a few hundred."""
    n = q.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        sa, ca = math.sin(q[k, 0]), math.cos(q[k, 0])
        sb, cb = math.sin(q[k, 1]), math.cos(q[k, 1])
        gamma = -math.atan(sa * sb / (ca + cb))                      # Eq. (2)
        sg, cg = math.sin(gamma), math.cos(gamma)
        p = (0.5 * r * (cb * cg + sa * sb * sg - ca * cg), r * cb * sg, home + q[k, 2])
        rot = ((cb * cg, -cb * sg, sb),                                # Eq. (1): Rx Ry Rz
               (sa * sb * cg + ca * sg, ca * cg - sa * sb * sg, -sa * cb),
               (sa * sg - ca * sb * cg, ca * sb * sg + sa * cg, ca * cb))
        for i in range(3):
            norm2 = 0.0
            for row in range(3):
                leg = (rot[row][0] * platform_joints[i, 0] + rot[row][1] * platform_joints[i, 1]
                       + rot[row][2] * platform_joints[i, 2] + p[row] - base_joints[i, row])
                norm2 += leg * leg
            out[k, i] = math.sqrt(norm2) - length                      # Eq. (3)
    return out


def _stencil() -> np.ndarray:
    """(3, 9): the central-difference weights of orders 1, 2, 3 over the rod stencil, / h^order."""
    if not _STENCIL:
        from .trajectory import _central_weights
        _STENCIL.append(np.stack([_central_weights(o, _HALF) / _ROD_STEP ** o for o in (1, 2, 3)]))
    return _STENCIL[0]


@dataclass
class CueingReference:
    """One sample of the controllers' reference from the cueing, shaped as
    rps3.trajectory.JointReference (rods x_d with three derivatives, posture with three), so the
    graph's encoders (rps3_msgs_py.ros.desired_payload) take it unchanged: ``source`` is itself and
    ``index`` 0, so ``source.posture_dddot[index]`` is this sample's posture jerk."""
    time: float
    posture: np.ndarray
    posture_dot: np.ndarray
    posture_ddot: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    posture_jerk: np.ndarray
    index: int = 0

    @property
    def source(self) -> "CueingReference":
        return self

    @property
    def posture_dddot(self) -> np.ndarray:
        return self.posture_jerk[None, :]


def reference_of(geom, time: float, sample: CueingSample) -> CueingReference:
    """The controllers' reference for one cueing sample (rods through :func:`rod_reference`)."""
    x, v, a, j = rod_reference(geom, sample.posture, sample.posture_dot, sample.posture_ddot,
                               sample.posture_dddot)
    return CueingReference(time, sample.posture, sample.posture_dot, sample.posture_ddot,
                           x, v, a, j, sample.posture_dddot)


def joint_trajectory_of(geom, series: CueingSeries, dt: float, max_condition: float):
    """A cueing series as a rps3.trajectory.JointTrajectory (rods x_d with three derivatives by
    :func:`rod_reference`'s stencil, batched), so the in-process closed loop
    (rps3.experiment.run_tracking) follows it as it follows a scenario's trajectory. Refuses
    (rps3.trajectory.TrajectoryError) a series beyond the strokes or near a singular pose, which
    the soft limits make impossible (tests/test_cueing.py)."""
    from .trajectory import JointTrajectory, TrajectoryError, batch_rod_positions, batch_velocity_jacobian
    h = _ROD_STEP * np.arange(-_HALF, _HALF + 1)[None, :, None]
    q = (series.posture[:, None] + series.posture_dot[:, None] * h + series.posture_ddot[:, None] * h ** 2 / 2
         + series.posture_dddot[:, None] * h ** 3 / 6)
    n = series.posture.shape[0]
    rods = batch_rod_positions(geom, q.reshape(-1, 3)).reshape(n, 2 * _HALF + 1, 3)
    d = np.einsum("oj,njk->onk", _stencil(), rods)
    x = rods[:, _HALF].copy()
    clearance = float(geom.rod_limit - np.max(np.abs(x)))
    if clearance < 0.0:
        raise TrajectoryError(f"cueing series: a rod reaches {np.max(np.abs(x)) * 1e3:.2f} mm, beyond "
                              f"+-{geom.rod_limit * 1e3:.1f} mm")
    cond = float(np.max(np.linalg.cond(batch_velocity_jacobian(geom, series.posture[::10]))))
    if cond > max_condition:
        raise TrajectoryError(f"cueing series: cond(J) reaches {cond:.1f} > {max_condition:g}")
    return JointTrajectory(time=series.time.copy(), posture=series.posture, posture_dot=series.posture_dot,
                           posture_ddot=series.posture_ddot, posture_dddot=series.posture_dddot,
                           position=x, velocity=d[0], acceleration=d[1], jerk=d[2], dt=dt, spec=None,
                           min_stroke_clearance=clearance, max_condition=cond)
