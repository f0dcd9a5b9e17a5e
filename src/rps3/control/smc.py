"""Sliding-mode baseline: a pressure-level SMC with boundary layers and the ARC's valve inversion.

A fair comparison for Tables 3-4: same measurements, same velocity observer, same nominal
rigid-body model (the empty board, nominal_load), same Eq. (47)-(49) valve inversion; what it
lacks is the adaptation (no online estimator, no d_c compensators): the unknown load, friction
and valve errors are covered by switching gains.

    s = e_dot + lambda e + lambda_I int e      (integral sliding surface)
    A_a_bar p_Ld = F_model - M_e (lambda e_dot + lambda_I e) - K_1 sat(s / phi_1),
        F_model = b_n x_dot + A_fn tanh(x_dot / v_eps) - theta_3n + F_ff     (fixed nominal theta)
    q_Ld = dp_Ld/dt|_c - F_p - K_2 sat(e_p / phi_2),   e_p = p_L - p_Ld

dp_Ld/dt|_c is computed along the model as in ARC (arc.py). The boundary layers make the
switching terms linear gains K_1/phi_1 and K_2/phi_2 near the surfaces; they are chosen (control.yaml)
close to ARC's effective gains, so that the SMC does not chatter against the 100 Hz valve (a
chattering controller would not be a fair baseline: its tracking error hides a limit cycle).

The integral term of the surface (a standard integral sliding mode): inside the boundary layer the
switching term is a proportional gain K_1/phi_1 on s, so an unmodelled constant force F (the load
the SMC is not told about: 430 N on a leg at 75 kg) leaves s = F phi_1/K_1, about 0.5 m/s, i.e.
e = s/lambda ~ 12 mm. With lambda_I int e on the surface that steady part is integrated away
(int e is clamped so that |lambda_I int e| <= phi_1: no wind-up). M_e is the feedback mass
(arc.py, "Feedback mass").
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..config.control import ControlConfig
from ..config.platform import PlatformConfig
from ..kinematics import PlatformGeometry
from .arc import ReferenceModelCache, feedback_body_for
from .nominal import H_P, P_AA, P_K, RigidBodyModel, load_pressure_rate_terms
from .valve_model import invert_flow, pack_model

TERM_NAMES = ("p_Ld", "q_Ld", "s", "e_p", "p_L")

S_LAMBDA, S_K1, S_THETA = 0, 3, 6
S_PHI1, S_K2, S_PHI2, S_VEPS, S_LAMBDA_I, S_DT = 15, 16, 17, 18, 19, 20
N_SMC = 21


@numba.njit(cache=True)
def _sat(z):
    return min(max(z, -1.0), 1.0)


@numba.njit(cache=True)
def smc_kernel(m, g, state, x, pa, pb, v, xd, xd1, xd2, ff, ff_dot, mass, mass_inv, u_out, terms):
    """One SMC step for three axes; ``state`` (3,) holds int e and is updated in place.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed nominal model (valve_model.pack_model).
    g : ndarray
        The packed gains.
    state : ndarray
        int e (3,) in m s, updated in place.
    x : ndarray, shape (3,)
        Measured rod positions (m).
    pa, pb : ndarray, shape (3,)
        Measured chamber pressures (Pa, absolute).
    v : ndarray, shape (3,)
        Estimated rod velocities (m/s).
    xd, xd1, xd2 : ndarray, shape (3,)
        x_d, x_d' and x_d'' (m, m/s, m/s^2).
    ff, ff_dot : ndarray, shape (3,)
        F_ff (N) and dF_ff/dt (N/s) of the reference model.
    mass : ndarray, shape (3, 3)
        The feedback mass (kg).
    mass_inv : ndarray, shape (3, 3)
        The model's M_e^-1 (1/kg).
    u_out : ndarray, shape (3,)
        Receives the valve voltages (V).
    terms : ndarray, shape (len(TERM_NAMES), 3)
        Receives p_Ld (bar), q_Ld (bar/s), s (m/s), e_p (bar) and p_L (bar): ``TERM_NAMES``.
    """
    abar = H_P * m[P_AA]
    lam_i = g[S_LAMBDA_I]
    int_limit = g[S_PHI1] / lam_i if lam_i > 0.0 else 0.0
    k = m[P_K]
    s = np.empty(3)
    ed = np.empty(3)
    force_err = np.empty(3)
    model_force = np.empty(3)
    for i in range(3):
        ed[i] = v[i] - xd1[i]
        s[i] = ed[i] + g[S_LAMBDA + i] * (x[i] - xd[i]) + lam_i * state[i]
        th = S_THETA + 3 * i
        model_force[i] = g[th] * v[i] + g[th + 1] * math.tanh(v[i] / g[S_VEPS]) - g[th + 2] + ff[i]
        terms[4, i] = (pa[i] - k * pb[i]) / H_P
        force_err[i] = abar * terms[4, i] - model_force[i]
    acc_err = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += mass_inv[i, j] * force_err[j]
        acc_err[i] = acc
    for i in range(3):
        ml_ed = 0.0
        ml_acc = 0.0
        for j in range(3):
            ej = x[j] - xd[j]
            ml_ed += mass[i, j] * (g[S_LAMBDA + j] * ed[j] + lam_i * ej)
            ml_acc += mass[i, j] * (g[S_LAMBDA + j] * acc_err[j] + lam_i * ed[j])
        z = s[i] / g[S_PHI1]
        fd = model_force[i] - ml_ed - g[S_K1 + i] * _sat(z)
        # d/dt of K_1 sat(s/phi_1): K_1/phi_1 s_dot inside the layer, 0 outside
        slope = g[S_K1 + i] / g[S_PHI1] if abs(z) < 1.0 else 0.0
        fd_dot = (g[S_THETA + 3 * i] * (xd2[i] + acc_err[i]) + ff_dot[i] - ml_acc
                  - slope * (acc_err[i] + g[S_LAMBDA + i] * ed[i] + lam_i * (x[i] - xd[i])))
        p_ld = fd / abar
        e_p = terms[4, i] - p_ld
        f_p = load_pressure_rate_terms(m, x[i], v[i], pa[i], pb[i])
        q_ld = fd_dot / abar - f_p - g[S_K2] * _sat(e_p / g[S_PHI2])
        u_out[i] = invert_flow(m, q_ld, x[i], pa[i], pb[i])
        terms[0, i] = p_ld
        terms[1, i] = q_ld
        terms[2, i] = s[i]
        terms[3, i] = e_p
        if lam_i > 0.0:
            state[i] = min(max(state[i] + g[S_DT] * (x[i] - xd[i]), -int_limit), int_limit)


class SmcController:
    """Sliding-mode baseline with the step interface of ARC (the estimates are ignored).

    ``integral=False`` is the classical boundary-layer SMC ("SMC"); ``integral=True`` adds
    control.yaml's ``surface_integral`` to the surface ("SMC-integral").

    Parameters
    ----------
    control_cfg : ControlConfig
        control.yaml: gains, valve map, feedback mass.
    platform_cfg : PlatformConfig
        The nominal platform (never the plant's truth).
    geometry : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel, optional
        The rigid-body model the controller believes in; default the empty board.
    rigid_body : bool
        The posture-dependent model (True) or the paper's constant diagonal M_e (False).
    integral : bool
        Add control.yaml's ``surface_integral`` to the surface ("SMC-integral").
    """

    name = "SMC"

    def __init__(self, control_cfg: ControlConfig, platform_cfg: PlatformConfig,
                 geometry: PlatformGeometry, body: RigidBodyModel | None = None,
                 rigid_body: bool = True, integral: bool = False):
        cfg = control_cfg.smc
        self.platform = platform_cfg
        self.model = pack_model(platform_cfg, control_cfg.valve_map)
        g = np.zeros(N_SMC)
        g[S_LAMBDA:S_LAMBDA + 3] = cfg.surface_slope
        g[S_K1:S_K1 + 3] = cfg.switching_gain
        g[S_THETA:S_THETA + 9] = np.tile(np.asarray(cfg.nominal_theta, float), 3)
        g[S_PHI1], g[S_K2], g[S_PHI2] = cfg.boundary_layer, cfg.pressure_switching_gain, cfg.pressure_boundary_layer
        g[S_VEPS] = control_cfg.arc.friction_velocity
        g[S_LAMBDA_I] = cfg.surface_integral if integral else 0.0
        g[S_DT] = platform_cfg.simulation.control_period
        self.gains = g
        self.state = np.zeros(3)
        body = body if body is not None else RigidBodyModel.board_only(platform_cfg)
        self.reference_model = ReferenceModelCache(platform_cfg, geometry, body, rigid_body,
                                                   feedback_body_for(control_cfg, platform_cfg))
        self.u = np.full(3, platform_cfg.valve.null_voltage)
        self.terms = np.zeros((len(TERM_NAMES), 3))

    def reset(self, measurement=None, bumpless: bool = False) -> None:
        """Start afresh (``bumpless`` as for ARC.reset changes nothing here: SMC's only state is
        the integral of its position error, which starts at 0 after a hold too).

        Parameters
        ----------
        measurement : Measurement, optional
            Not used (the controllers share this signature).
        bumpless : bool
            Accepted for ARC's interface; no effect.
        """
        self.state[:] = 0.0
        self.terms[:] = 0.0
        self.u[:] = self.platform.valve.null_voltage

    def step(self, measurement, xdot_hat, ref, theta_a=None, theta_b=None, dt: float = 1e-3,
             load=None) -> np.ndarray:
        """Valve voltages for measurement(k) and the reference ``ref``: the plan's desired(k) or
        any other (the rejoin blend), whose model terms are then evaluated for ``ref`` itself
        (arc.ReferenceModelCache.feedforward).

        Parameters
        ----------
        measurement : Measurement
            Sample k: rod positions (m), chamber pressures (Pa).
        xdot_hat : ndarray, shape (3,)
            Estimated rod velocities (m/s).
        ref : JointReference
            desired(k) of the plan, or another reference (the rejoin blend).
        theta_a, theta_b, load : optional
            Ignored (the interface is ARC's).
        dt : float
            Control period (s).

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V), within the rails.
        """
        ff, ff_dot, mass, mass_inv = self.reference_model.feedforward(ref)
        return self._step(measurement, xdot_hat, ref.position, ref.velocity, ref.acceleration,
                          ff, ff_dot, mass, mass_inv, dt)

    def step_at(self, measurement, xdot_hat, trajectory, k: int, theta_a=None, theta_b=None,
                dt: float = 1e-3, load=None) -> np.ndarray:
        """:meth:`step` with desired(k) read from ``trajectory`` directly (the in-process loop).

        Parameters
        ----------
        measurement : Measurement
            Sample k: rod positions (m), chamber pressures (Pa).
        xdot_hat : ndarray, shape (3,)
            Estimated rod velocities (m/s).
        trajectory : JointTrajectory
            The plan.
        k : int
            Sample index in ``trajectory``.
        theta_a, theta_b, load : optional
            Ignored (the interface is ARC's).
        dt : float
            Control period (s).

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V), within the rails.
        """
        dyn = self.reference_model.for_trajectory(trajectory)
        return self._step(measurement, xdot_hat, trajectory.position[k], trajectory.velocity[k],
                          trajectory.acceleration[k], dyn.force[k], dyn.force_rate[k],
                          dyn.feedback_mass[k], dyn.mass_inverse[k], dt)

    def _step(self, measurement, xdot_hat, xd, xd1, xd2, ff, ff_dot, mass, mass_inv, dt):
        if abs(dt - self.gains[S_DT]) > 1e-12:
            self.gains[S_DT] = dt
        smc_kernel(self.model, self.gains, self.state, measurement.rod_position,
                   measurement.pressure_a, measurement.pressure_b, xdot_hat, xd, xd1, xd2,
                   ff, ff_dot, mass, mass_inv, self.u, self.terms)
        return self.u

    @property
    def last_terms(self) -> dict:
        return {name: self.terms[i].copy() for i, name in enumerate(TERM_NAMES)}
