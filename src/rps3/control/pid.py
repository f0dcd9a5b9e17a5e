"""Joint-space PID baseline: one loop per cylinder on the measured rod position.

``u_i = sat(u_m + pid_i + u_dc tanh(pid_i / w))``,
``pid_i = K_p e_i + K_i int e_i + K_d (xdot_d,i - v_i) + K_ff xdot_d,i``, with
``e = x_d - x`` (m), the velocity ``v`` estimated by differencing the measured position and
low-pass filtering it (velocity is not measured), the output saturated to the valve's 0-10 V range.

* The integrator is clamped to ``integral_limit`` volts and frozen while the output sits on a rail
  in the direction the error pushes (conditional integration: no wind-up on the rails).
* ``dead_zone_compensation`` adds the nominal dead-zone width with the sign of the PID output,
  smoothed by tanh over ``compensation_width`` volts, so small errors already open the valve (a plain
  PID would sit in the dead zone until its integral crossed 0.64 V).
* ``K_ff`` (velocity feed-forward, V per m/s): a valve-driven cylinder is close to an integrator
  (the valve opening sets the rod velocity), so the desired velocity maps to a voltage directly; the
  position loop only has to correct what is left. Without it the loop lags the sine by its own
  time constant.
* ``pressure_feedback`` (V per bar) subtracts the high-passed load pressure p_L = (p_a - k p_b)/H_p
  (first-order, corner ``pressure_highpass``): the standard pneumatic-servo PID with pressure
  feedback. The chambers' air spring against the moving mass is a lightly damped mode (about
  30 rad/s, zeta ~0.2 at 50 kg, lower and slower with a heavier load) that caps a plain position
  gain; feeding back p_L adds damping to it, and the high pass leaves the static load pressure
  (gravity, posture) to the position loop. Without pressures (``load_pressure=None``) the term is
  off and the position gain falls back to ``position_only_proportional``, the plain loop's cap
  (the damping that allows the higher ``proportional`` is missing then).
* The paper runs identification under a PID (Sec. 4); the control helper tunes this one as the
  baseline. It is given only nominal valve data (``u_m``), never the plant's truth.
"""
from __future__ import annotations

import math

import numpy as np

from ..config.pid import JointPIDConfig


class JointPID:
    """Joint-space PID: ``JointPID(cfg, nominal_null_voltage).reset()``, then ``step`` per period.

    Parameters
    ----------
    cfg : JointPIDConfig
        pid.yaml: gains, filters, dead-zone compensation, pressure feedback.
    nominal_null_voltage : float
        u_m of the nominal valve (V), strictly between the rails.
    voltage_min, voltage_max : float
        The valve's rails (V).
    """

    def __init__(self, cfg: JointPIDConfig, nominal_null_voltage: float, voltage_min: float = 0.0,
                 voltage_max: float = 10.0):
        if not voltage_min < nominal_null_voltage < voltage_max:
            raise ValueError(f"nominal_null_voltage = {nominal_null_voltage:g} V: must lie inside "
                             f"({voltage_min:g}, {voltage_max:g}) V")
        self.cfg = cfg
        self.null = float(nominal_null_voltage)
        self.voltage_min, self.voltage_max = float(voltage_min), float(voltage_max)
        self.integral = np.zeros(3)      # V (already multiplied by K_i)
        self.velocity = np.zeros(3)      # filtered rod velocity estimate, m/s
        self._previous: np.ndarray | None = None
        self.pressure_mean: np.ndarray | None = None   # low-passed p_L, bar

    def reset(self) -> "JointPID":
        """Forget the integral, the velocity estimate and the previous sample."""
        self.integral[:] = 0.0
        self.velocity[:] = 0.0
        self._previous = None
        self.pressure_mean = None
        return self

    def step(self, x_measured, x_desired, xdot_desired, dt: float,
             load_pressure=None) -> np.ndarray:
        """Valve voltages for one control period.

        Parameters
        ----------
        x_measured : array_like, shape (3,)
            Measured rod positions (m).
        x_desired : array_like, shape (3,)
            x_d (m).
        xdot_desired : array_like, shape (3,)
            x_d' (m/s), for the feed-forward and the derivative term.
        dt : float
            Control period (s), > 0.
        load_pressure : array_like, shape (3,), optional
            p_L (bar) for the pressure feedback; without it the position-only gain is used.

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V), within the rails.
        """
        if not dt > 0.0:
            raise ValueError(f"dt = {dt!r} s: must be > 0")
        cfg = self.cfg
        x = np.asarray(x_measured, dtype=float)
        x_d = np.asarray(x_desired, dtype=float)
        v_d = np.asarray(xdot_desired, dtype=float)
        if self._previous is None:
            self._previous = x.copy()
        raw = (x - self._previous) / dt
        self._previous = x.copy()
        tau = 1.0 / (2.0 * math.pi * cfg.velocity_cutoff)
        self.velocity += dt / (tau + dt) * (raw - self.velocity)

        error = x_d - x
        damped = load_pressure is not None and cfg.pressure_feedback > 0.0
        gain = cfg.proportional if damped else cfg.position_only_proportional
        pd = (gain * error + cfg.derivative * (v_d - self.velocity)
              + cfg.velocity_feedforward * v_d)
        if damped:
            p_l = np.asarray(load_pressure, dtype=float)
            if self.pressure_mean is None:
                self.pressure_mean = p_l.copy()
            self.pressure_mean += dt * 2.0 * math.pi * cfg.pressure_highpass * (p_l - self.pressure_mean)
            pd = pd - cfg.pressure_feedback * (p_l - self.pressure_mean)
        trial = np.clip(self.integral + cfg.integral * error * dt, -cfg.integral_limit,
                        cfg.integral_limit)
        pid = pd + trial
        u = self.null + pid + cfg.dead_zone_compensation * np.tanh(pid / cfg.compensation_width)
        saturated = np.clip(u, self.voltage_min, self.voltage_max)
        # conditional integration: keep the new integral unless the output is on the rail that the
        # error is pushing towards
        pushing_high = (u > self.voltage_max) & (error > 0.0)
        pushing_low = (u < self.voltage_min) & (error < 0.0)
        keep = ~(pushing_high | pushing_low)
        self.integral = np.where(keep, trial, self.integral)
        return saturated
