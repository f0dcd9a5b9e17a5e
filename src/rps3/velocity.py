"""Rod velocity from the position sensor (the plant measures positions and pressures, not velocity).

Why a Kalman filter: the position is quantised (10 um) and noisy (3 um), sampled at 1 kHz, so a raw
difference has about 10 mm/s of noise. The noise statistics are known from the sensor datasheet
(variance q^2/12 + sigma^2), so a steady-state Kalman filter gives the least lag for a given noise
with one design number, its bandwidth. A Levant differentiator would need its Lipschitz constant
of the acceleration and chatters on quantised input unless filtered again; a plain low-pass plus
difference lags more for the same noise.

Model per rod, states [x, v, a]: x' = v, v' = a, a' = white jerk. The jerk density follows from
the bandwidth, q = (2 pi f)^6 R dt (the classic tracking-filter rule), and the gain is the
solution of the discrete Riccati equation, computed once.

Why positions only: the pressures' force per nominal mass as a known input moved the estimate
with every change of pressure, but through the controller's mass: ARC's, the empty board's, is a
fraction of the platform's, so the input was several times too strong, and a command delay of
1-2 ms (the real-time graph's) put ARC in a rail-to-rail limit cycle (50 % of the time on a rail
at 2 ms, none without it). With the identified mass it changed no tracking figure (ARCPI at 0 and
3 ms of delay, measured).
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.linalg import solve_discrete_are

from .config.control import VelocityConfig
from .config.platform import PlatformConfig


def _model(dt: float, measurement_variance: float, bandwidth_hz: float):
    """Transition F and process noise Q of one period of the [x, v, a_d] white-jerk model."""
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    omega = 2.0 * np.pi * bandwidth_hz
    q = omega ** 6 * measurement_variance * dt
    qm = q * np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                       [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                       [dt ** 3 / 6, dt ** 2 / 2, dt]])
    return f, qm


def kalman_gain(dt: float, measurement_variance: float, bandwidth_hz: float) -> np.ndarray:
    """Steady-state gain of the [x, v, a_d] filter with white jerk (see module doc).

    Parameters
    ----------
    dt : float
        Sample period (s).
    measurement_variance : float
        R = q^2/12 + sigma^2 of the position sensor (m^2).
    bandwidth_hz : float
        Design bandwidth f (Hz); the jerk density is (2 pi f)^6 R dt.

    Returns
    -------
    ndarray, shape (3,)
        Gains on the position residual for x (1), v (1/s) and a_d (1/s^2).
    """
    f, qm = _model(dt, measurement_variance, bandwidth_hz)
    h = np.array([[1.0, 0.0, 0.0]])
    p = solve_discrete_are(f.T, h.T, qm, np.array([[measurement_variance]]))
    gain = p @ h.T / (h @ p @ h.T + measurement_variance)
    return gain.ravel()


def gap_gain(dt: float, measurement_variance: float, bandwidth_hz: float, missed: int) -> np.ndarray:
    """Gain for a measurement that follows ``missed`` samples that never arrived.

    The steady state's a-posteriori covariance is propagated over missed + 1 periods with no
    correction (the Kalman filter's treatment of missing data).

    Parameters
    ----------
    dt : float
        Sample period (s).
    measurement_variance : float
        R = q^2/12 + sigma^2 of the position sensor (m^2).
    bandwidth_hz : float
        Design bandwidth f (Hz); the jerk density is (2 pi f)^6 R dt.
    missed : int
        Samples lost before this one; 0 gives the steady-state gain.

    Returns
    -------
    ndarray, shape (3,)
        Gains for x, v and a_d, as :func:`kalman_gain`.
    """
    f, qm = _model(dt, measurement_variance, bandwidth_hz)
    h = np.array([[1.0, 0.0, 0.0]])
    p = solve_discrete_are(f.T, h.T, qm, np.array([[measurement_variance]]))
    k = p @ h.T / (h @ p @ h.T + measurement_variance)
    p = (np.eye(3) - k @ h) @ p                       # a posteriori
    for _ in range(missed + 1):
        p = f @ p @ f.T + qm
    return (p @ h.T / (h @ p @ h.T + measurement_variance)).ravel()


@numba.njit(cache=True)
def _observer_step(state, gain, dt, z):
    """One predict/correct step for three rods; state rows [x, v, a] are updated in place."""
    half_dt2 = 0.5 * dt * dt
    for i in range(3):
        x, v, a = state[i, 0], state[i, 1], state[i, 2]
        x_p = x + dt * v + half_dt2 * a
        v_p = v + dt * a
        innovation = z[i] - x_p
        state[i, 0] = x_p + gain[0] * innovation
        state[i, 1] = v_p + gain[1] * innovation
        state[i, 2] = a + gain[2] * innovation


@numba.njit(cache=True)
def _observer_predict(state, dt, steps):
    """``steps`` prediction-only steps (no measurement) for three rods, in place."""
    half_dt2 = 0.5 * dt * dt
    for _ in range(steps):
        for i in range(3):
            acc = state[i, 2]
            state[i, 0] += dt * state[i, 1] + half_dt2 * acc
            state[i, 1] += dt * acc


class RodVelocityObserver:
    """Velocity of the three rods from their measured positions.

    Parameters
    ----------
    platform : PlatformConfig
        The control period and the sensors' resolution and noise (the measurement variance).
    cfg : VelocityConfig
        control.yaml ``velocity``: the bandwidth.
    """

    def __init__(self, platform: PlatformConfig, cfg: VelocityConfig):
        self.dt = platform.simulation.control_period
        sensors = platform.sensors
        variance = sensors.position_resolution ** 2 / 12.0 + sensors.position_noise ** 2
        if variance <= 0.0:
            variance = 1e-14   # an ideal sensor: keep the Riccati equation well posed
        self.gain = kalman_gain(self.dt, variance, cfg.bandwidth)
        self._variance, self._bandwidth = variance, cfg.bandwidth
        self._gap_gains: dict[int, np.ndarray] = {0: self.gain}
        self.state = np.zeros((3, 3))

    def reset(self, measurement, velocity=None) -> None:
        """Start at the measured positions, at rest or moving at ``velocity``, not accelerating.

        Parameters
        ----------
        measurement : Measurement
            The sample to start from (rod positions in m).
        velocity : array_like, shape (3,), optional
            Rod velocities (m/s): what a rejoin knows of the rods' motion (:func:`rod_motion`).
        """
        self.state[:] = 0.0
        self.state[:, 0] = measurement.rod_position
        if velocity is not None:
            self.state[:, 1] = velocity

    def update(self, measurement, missed: int = 0) -> np.ndarray:
        """Fold in measurement k; returns the velocity estimate at its time (a view).

        Samples that never arrived (real time skips late samples) are predicted through with the
        model and no correction, as a Kalman filter treats a missing measurement; then sample k
        corrects with the gain of that longer prediction (:func:`gap_gain`). Folding a sample taken
        n periods later in with a one-period prediction would read the whole n-period displacement
        as one period's: an n-fold velocity.

        Parameters
        ----------
        measurement : Measurement
            Sample k (rod positions in m).
        missed : int
            Samples since the last update that never arrived.

        Returns
        -------
        ndarray, shape (3,)
            Rod velocity estimate (m/s).
        """
        gain = self.gain
        if missed > 0:
            missed = int(missed)
            gain = self._gap_gains.get(missed)
            if gain is None:
                gain = self._gap_gains[missed] = gap_gain(self.dt, self._variance, self._bandwidth, missed)
            _observer_predict(self.state, self.dt, missed)
        _observer_step(self.state, gain, self.dt, np.asarray(measurement.rod_position, float))
        return self.state[:, 1]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[:, 1]

    @property
    def position(self) -> np.ndarray:
        return self.state[:, 0]



class RodHistory:
    """The newest rod samples, each the positions at a sample stamp.

    What a controller that re-initialises knows of the motion before its observer has run
    (:func:`rod_motion`).

    Parameters
    ----------
    window : int
        Samples kept (>= 3).
    period_ns : int
        Sample period (ns).
    """

    def __init__(self, window: int, period_ns: int):
        if window < 3:
            raise ValueError(f"window = {window} samples: a quadratic fit needs at least 3")
        self.window, self.period_ns = int(window), int(period_ns)
        self._stamps = np.full(self.window, -1, dtype=np.int64)
        self._positions = np.zeros((self.window, 3))
        self._next = 0

    def add(self, stamp_ns: int, position) -> None:
        """Keep one sample, replacing the oldest.

        Parameters
        ----------
        stamp_ns : int
            Sample time (ns).
        position : array_like, shape (3,)
            Measured rod positions (m).
        """
        slot = self._next % self.window
        self._stamps[slot] = stamp_ns
        self._positions[slot] = position
        self._next += 1

    def window_at(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """The samples within ``window`` periods up to ``stamp_ns``, oldest first.

        Parameters
        ----------
        stamp_ns : int
            Newest sample time to include (ns).

        Returns
        -------
        stamps : ndarray, shape (n,)
            Sample times (ns).
        positions : ndarray, shape (n, 3)
            Rod positions (m).
        """
        lo = stamp_ns - (self.window - 1) * self.period_ns
        inside = (self._stamps >= max(lo, 0)) & (self._stamps <= stamp_ns)
        order = np.argsort(self._stamps[inside])
        return self._stamps[inside][order], self._positions[inside][order]


QUADRATIC_SPAN = 0.025     # s: samples spanning less give no acceleration worth the name
LINE_SPAN = 0.005          # s: ... and less than this no velocity either


def rod_motion(times, rods, plan_positions, plan_velocity, plan_acceleration):
    """The rods' velocity and acceleration at time 0 from samples at ``times``.

    The plan's at time 0 less the first two derivatives of a least-squares quadratic through the
    tracking error plan_positions - rods. Fitting the error, not the rods, takes the plan's own
    motion out exactly (over 50 ms its jerk would bias a quadratic through the rods by ~20 mm/s^2),
    and rods at rest give the plan's derivatives back as the error's. With the sensor's 4 um
    (quantisation and noise), 50 samples give the velocity to ~0.1 mm/s and the acceleration to
    ~6 mm/s^2.

    The noise grows as the span shrinks (the acceleration's as 1/span^2): in real time a host
    stall loses best-effort samples, and the window can hold only the few that came after it.
    Three samples 1 ms apart gave accelerations of 10-20 m/s^2, and the rejoin that started from
    them put two valves on their rails (the real-time graph, measured). Samples spanning less than
    QUADRATIC_SPAN give the velocity of a straight line through the error and the plan's
    acceleration (the error's curvature taken as 0); less than LINE_SPAN, None.

    Why (RejoinReference): a lockstep controller restarted while simulated time stood still finds
    the rods moving with the plan, and a rejoin that assumed them at rest brakes them: 26 mm behind
    the plan in process, 31 mm on the graph (measured).

    Parameters
    ----------
    times : array_like, shape (n,)
        Sample times relative to now (s, <= 0).
    rods : array_like, shape (n, 3)
        Measured rod positions (m).
    plan_positions : array_like, shape (n, 3)
        The plan's rod positions at the same samples (m).
    plan_velocity, plan_acceleration : array_like, shape (3,)
        The plan's rod velocity (m/s) and acceleration (m/s^2) now.

    Returns
    -------
    tuple of ndarray or None
        (velocity (3,) m/s, acceleration (3,) m/s^2); None with fewer than 3 samples or a span
        below LINE_SPAN (a start, a gap in real time): take the rods at rest.
    """
    times = np.asarray(times, float)
    span = float(times.max() - times.min()) if times.size else 0.0
    if times.size < 3 or span < LINE_SPAN:
        return None
    error = np.asarray(plan_positions, float) - np.asarray(rods, float)
    columns = [np.ones_like(times), times] + ([0.5 * times * times] if span >= QUADRATIC_SPAN else [])
    coefficients, *_ = np.linalg.lstsq(np.stack(columns, axis=1), error, rcond=None)
    curvature = coefficients[2] if len(columns) == 3 else 0.0
    return (np.asarray(plan_velocity, float) - coefficients[1],
            np.asarray(plan_acceleration, float) - curvature)


def rod_motion_along(history: RodHistory, stamp_ns: int, index_of, plan):
    """:func:`rod_motion` at ``stamp_ns`` from the samples ``history`` holds, against ``plan``.

    Parameters
    ----------
    history : RodHistory
        The newest rod samples.
    stamp_ns : int
        Now (ns).
    index_of : callable
        Maps a stamp (ns) to its sample k of the plan, None for a stamp outside it (another
        episode's).
    plan : JointTrajectory
        The trajectory followed (``position[k]``, ``reference(k)``).

    Returns
    -------
    tuple of ndarray or None
        As :func:`rod_motion`; None with too few samples of this plan.
    """
    stamps, rods = history.window_at(stamp_ns)
    ks = [index_of(int(s)) for s in stamps]
    inside = [i for i, k in enumerate(ks) if k is not None]
    k_now = index_of(int(stamp_ns))
    if len(inside) < 3 or k_now is None:
        return None
    now = plan.reference(k_now)
    return rod_motion((stamps[inside] - stamp_ns) * 1e-9, rods[inside],
                      plan.position[[ks[i] for i in inside]], now.velocity, now.acceleration)
