"""ARC / ARCPI: the adaptive robust backstepping controller of Sec. 3.3 (Eqs. 34-49).

Step 1, force level (Eqs. 34-39), per axis with e = x - x_d, e_s = e_dot + K_x e:

    A_a_bar p_Ld = -phi^T theta_hat + F_ff - M_e K_x e_dot - (K_p + H_1^2/(4 eta_1)) e_s - d_c1_hat

* -phi^T theta_hat + F_ff - M_e K_x e_dot is p_Lda1 (Eq. 36) with a correction (docs/equations.md,
  Eqs. 34-39): the model compensation cancels M_e K_x e_dot, not M_e K_x e. F_ff is the model's
  force for the desired motion: M_e x_d'' in the paper; with ``rigid_body`` the board's joint-space
  inverse dynamics (posture-dependent M_e, gravity moments of an off-centre load, velocity
  products), see nominal.ReferenceDynamics. M_e is the full 3x3 joint-space mass matrix (the paper's
  diagonal is its special case; with a seated load the off-diagonal terms are a third of the
  diagonal). Along the plan F_ff, F_ff' and M_e are precomputed; for a reference off the plan (the
  rejoin blend after a hold, supervisor.RejoinReference) the same model is evaluated for that
  reference at each step (nominal.OnlineReferenceDynamics), so no term of Eqs. (36)-(42) refers to
  a motion other than the one followed.
* -d_c1_hat is the fast dynamic compensator p_Lda2 (Eqs. 37-38): d_c1_hat_dot = gamma_1 e_s, held
  when |d_c1_hat| = d_c1M and the rate points outward (the printed "or" read as "and").
* -H_1^2/(4 eta_1) e_s is the robust feedback p_Lds2 (Eq. 39).

Step 2, flow level (Eqs. 40-46), e_p = p_L - p_Ld (bar):

    q_Ld = -w A_a_bar e_s - F_p - theta_b_hat + dp_Ld/dt|_c - (K_q + H_2^2/(4 eta_2)) e_p - d_c2_hat

* the -A_a_bar e_s term of Eq. (42) mixes units (N/bar times m/s, an implicit weight); it is
  kept as printed (w = ``es_weight`` = 1), docs/equations.md, Eqs. 40-46.
* dp_Ld/dt is split (docs/equations.md, Eqs. 40-46, as in Yao's designs): the computable part
  differentiates p_Ld along the model, with x_ddot replaced by the model's acceleration x_ddot_c =
  x_d'' + M_e^-1 (A_a_bar p_L - F_model), and F_ff' (containing M_e x_d''') from the reference; the
  rest (x_ddot - x_ddot_c times the step-1 gains, the theta_hat rates, the Coulomb term's
  derivative, whose smooth sign has a slope of A_f / v_eps at rest and would turn velocity noise
  into flow spikes) is what the robust term q_Lds2 covers.
* d_c2_hat_dot = gamma_2 e_p with the same projection (Eqs. 43-44).

Feedback mass (our departure, measured): in M_e K_x e_dot, M_e is a velocity-feedback gain, not
a model term. With p_L = p_Ld the error obeys m e'' + (K_s + M_fb K_x) e' + K_s K_x e = 0, stable
for any true mass m, but the mechanical loop's gain (K_s + M_fb K_x)/m scales with M_fb/m. With
M_fb = the identified 50 kg model and a true load of 20 kg, leg 3's ratio is 69.6/21.1 = 3.3 and
the pressure loop limit-cycles (valve 3 on its rails 92 % of the time, 720 mbar ripple). So M_fb
is the mass matrix of the lightest plant the controller can meet, the empty board (a load only
adds mass): the loop gain is then at most its value on the empty board for every load, while the
feed-forward F_ff, the model acceleration (M_e^-1) and the estimator keep the best model.
control.yaml ``feedback_mass: model`` restores the exact cancellation of Eq. 36.

Valve: q_Ld -> signed area (Eq. 47 with the temperatures and signed area of docs/equations.md,
Eq. 47) -> voltage (Eqs. 48-49, nominal map with its linear band), clipped to the 0-10 V rails.

Tuning (control.yaml): Table 1 except H_2 = 80 (docs/equations.md, Table 1: H_2 = 200 limit-cycles
against a 100 Hz valve; on the 3-RPS plant 100 still burst with the poorest model, control.yaml).
ARCPI differs from ARC by its starting point: the estimator's theta_0 and the rigid-body model
(M_e, gravity) come from identification; ARC starts from theta_hat(0) = [100, 20, 10] (Sec. 3.4) and
knows only the empty board. By default ARCPI also adapts the carried load (``with_load``;
docs/equations.md, "Load adaptation"), which estimation.yaml can extend to ARC.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..config.control import ControlConfig
from ..config.platform import PlatformConfig
from ..kinematics import KinematicsError, PlatformGeometry
from ._reference_kernel import _inv3
from .nominal import (H_P, P_AA, P_K, LoadRegressor, OnlineReferenceDynamics, ReferenceDynamics,
                      RigidBodyModel, load_pressure_rate_terms)
from .valve_model import invert_flow, pack_model

# Gains vector layout.
G_KX, G_KS, G_KQ, G_G1, G_G2 = 0, 3, 6, 9, 12
G_DC1M, G_DC2M, G_VEPS, G_WES, G_JERK, G_RELEASE = 15, 16, 17, 18, 19, 20
N_GAINS = 21

# Rows of the terms matrix (analysis output).
TERM_NAMES = ("p_Ld", "q_Ld", "e_s", "e_p", "d_c1", "d_c2", "p_L", "dp_Ld_dt")


@numba.njit(cache=True)
def _project(value, rate, bound):
    """Eqs. (38)/(44): no update when on the bound and pushing outward."""
    if abs(value) >= bound and value * rate > 0.0:
        return 0.0
    return rate


@numba.njit(cache=True)
def with_load(ff, ff_dot, mass_inv, load_force, load_rate, load_mass, load, ff_out, ff_dot_out):
    """The model terms with the load estimate added (docs/equations.md, "Load adaptation").

    Parameters
    ----------
    ff, ff_dot : ndarray, shape (3,)
        F_ff (N) and dF_ff/dt (N/s) of the model's load.
    mass_inv : ndarray, shape (3, 3)
        The model's M_e^-1 (1/kg).
    load_force, load_rate : ndarray, shape (3, 4)
        The load regressor Y(k) and its rate (N and N/s per unit of pi).
    load_mass : ndarray, shape (4, 3, 3)
        The mass matrix per unit of pi at home.
    load : ndarray, shape (4,)
        pi: [dm kg, dh_x, dh_y, dh_z kg m].
    ff_out, ff_dot_out : ndarray, shape (3,)
        Receive F_ff + Y pi and dF_ff/dt + Y' pi.

    Returns
    -------
    ndarray, shape (3, 3)
        (M_e + sum_j pi_j M_j)^-1 (1/kg).
    """
    corrected = _inv3(mass_inv)
    for i in range(3):
        f, r = ff[i], ff_dot[i]
        for j in range(load.shape[0]):
            f += load_force[i, j] * load[j]
            r += load_rate[i, j] * load[j]
            for c in range(3):
                corrected[i, c] += load[j] * load_mass[j, i, c]
        ff_out[i], ff_dot_out[i] = f, r
    return _inv3(corrected)


@numba.njit(cache=True)
def arc_kernel(m, gains, state, x, pa, pb, v, xd, xd1, xd2, ff, ff_dot, mass, mass_inv,
               theta, theta_b, dt, u_out, terms, bumpless):
    """One ARC step for three axes; ``state`` (15,) is updated in place.

    ``mass`` is the feedback mass (the gain of M_e K_x e_dot), ``mass_inv`` the model's M_e^-1
    (the model acceleration); see the module doc, "Feedback mass". ``bumpless`` (ARC.reset): the
    desired load pressure p_Ld starts at the measured one, d_c1_hat taking the difference within
    d_c1M and a held force the rest. Both count in the model acceleration at the start (the rod
    does not accelerate by what the model cannot explain: stiction at rest, in motion the load the
    bounded d_c1_hat cannot carry), a share that fades out over dc1_release_time, the held force
    with it. Without that share a start in motion lost at once the force that ARC's steady
    tracking error e_s had carried (the rejoin blend starts the error at 0): the model
    acceleration jumped, and the first command after a 30 ms hold exhausted every chamber
    (2.4 V for 5.0 V null) and the rods fell 5 mm below the blend within 0.1 s.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed nominal model (valve_model.pack_model).
    gains : ndarray
        The packed gains.
    state : ndarray
        [d_c1_hat (3) N, d_c2_hat (3) bar/s, stiction beyond d_c1M (3) N, the share held at
        rest (3) and its rate (3) 1/s], updated in place.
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
    theta, theta_b : ndarray
        theta_a (3, 3) and theta_b (3,) estimates.
    dt : float
        Control period (s).
    u_out : ndarray, shape (3,)
        Receives the valve voltages (V).
    terms : ndarray, shape (len(TERM_NAMES), 3)
        Receives the rows of ``TERM_NAMES`` (bar, bar/s, m/s, bar, N, bar/s, bar, bar/s).
    bumpless : bool
        Start d_c1_hat where the desired load pressure is the measured one.
    """
    abar = H_P * m[P_AA]
    k = m[P_K]
    veps = gains[G_VEPS]
    es = np.empty(3)
    ed = np.empty(3)
    model_force = np.empty(3)
    force_err = np.empty(3)
    for i in range(3):
        ed[i] = v[i] - xd1[i]
        es[i] = ed[i] + gains[G_KX + i] * (x[i] - xd[i])
        model_force[i] = (theta[i, 0] * v[i] + theta[i, 1] * math.tanh(v[i] / veps) - theta[i, 2]
                          + ff[i])
        terms[6, i] = (pa[i] - k * pb[i]) / H_P
    mkx_edv = np.empty(3)        # M_e K_x e_dot (feedback mass)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += mass[i, j] * gains[G_KX + j] * ed[j]
        mkx_edv[i] = acc
        if bumpless:
            need = model_force[i] - acc - gains[G_KS + i] * es[i] - abar * terms[6, i]
            state[i] = min(max(need, -gains[G_DC1M]), gains[G_DC1M])     # d_c1_hat, within its bound
            state[6 + i] = need - state[i]                               # the rest: stiction
            state[9 + i] = 1.0                                           # the share held
            state[12 + i] = 0.0
        # the force the model does not explain; at a bumpless start all of it (the unmodelled
        # force and the held force beyond d_c1M) counts as explained, and that share fades out
        rest = state[9 + i]
        force_err[i] = abar * terms[6, i] - model_force[i] + rest * (state[i] + state[6 + i])
    acc_errv = np.empty(3)       # x_ddot_c - x_d'' = M_e^-1 (A_a_bar p_L - F_model + share (d_c1 + F_s))
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += mass_inv[i, j] * force_err[j]
        acc_errv[i] = acc
    for i in range(3):
        acc_err = acc_errv[i]
        mkx_ed = mkx_edv[i]      # (M_e K_x e_dot)_i
        mkx_acc = 0.0            # (M_e K_x (x_ddot_c - x_d''))_i
        for j in range(3):
            mkx_acc += mass[i, j] * gains[G_KX + j] * acc_errv[j]
        ks, kx = gains[G_KS + i], gains[G_KX + i]
        d1, excess, rest, rest_rate = state[i], state[6 + i], state[9 + i], state[12 + i]
        fd = model_force[i] - mkx_ed - ks * es[i] - d1 - rest * excess
        p_ld = fd / abar
        bound1 = gains[G_DC1M]
        d1_rate = _project(d1, gains[G_G1 + i] * es[i], bound1)
        # the rest share fades critically damped, (1 + t/T) exp(-t/T): no step in its rate, so the
        # release asks for no flow at its start (without bumpless the share is 0: the paper's form)
        release = gains[G_RELEASE]
        rest_accel = -(2.0 * rest_rate + rest / release) / release
        stiction_rate = rest_rate * excess
        fd_dot = (theta[i, 0] * (xd2[i] + acc_err) + gains[G_JERK] * ff_dot[i] - mkx_acc
                  - ks * (acc_err + kx * ed[i]) - d1_rate - stiction_rate)
        p_ld_dot = fd_dot / abar
        e_p = terms[6, i] - p_ld
        d2 = state[3 + i]
        d2_rate = _project(d2, gains[G_G2 + i] * e_p, gains[G_DC2M])
        f_p = load_pressure_rate_terms(m, x[i], v[i], pa[i], pb[i])
        q_ld = (-gains[G_WES] * abar * es[i] - f_p - theta_b[i] + p_ld_dot
                - gains[G_KQ + i] * e_p - d2)
        u_out[i] = invert_flow(m, q_ld, x[i], pa[i], pb[i])
        bound2 = gains[G_DC2M]
        state[i] = min(max(d1 + dt * d1_rate, -bound1), bound1)
        state[12 + i] = rest_rate + dt * rest_accel
        state[9 + i] = rest + dt * state[12 + i]
        state[3 + i] = min(max(d2 + dt * d2_rate, -bound2), bound2)
        terms[0, i] = p_ld
        terms[1, i] = q_ld
        terms[2, i] = es[i]
        terms[3, i] = e_p
        terms[4, i] = state[i]
        terms[5, i] = state[3 + i]
        terms[7, i] = p_ld_dot


class ReferenceModelCache:
    """Shared by the model-based controllers: the rigid-body model along the plan
    (ReferenceDynamics per trajectory, built on demand) and, for references that leave the plan
    (the rejoin after a hold, supervisor.RejoinReference), the same model evaluated on the fly
    (nominal.OnlineReferenceDynamics).

    Parameters
    ----------
    platform : PlatformConfig
        Gravity and the rods' moving mass.
    geometry : PlatformGeometry
        Geometry of the platform.
    body : RigidBodyModel
        The controller's rigid-body model.
    rigid_body : bool
        The posture-dependent model (True) or the paper's constant diagonal M_e (False).
    feedback_body : RigidBodyModel, optional
        The body whose mass matrix is the feedback gain; default ``body``.
    load_inertia_per_mass : array_like, shape (3,), optional
        The load adaptation's inertia per kg (m^2); None: no load regressor (the load is not
        adapted).
    """

    def __init__(self, platform: PlatformConfig, geometry: PlatformGeometry, body: RigidBodyModel,
                 rigid_body: bool, feedback_body: RigidBodyModel | None = None,
                 load_inertia_per_mass=None):
        self.platform, self.geometry, self.body, self.rigid_body = platform, geometry, body, rigid_body
        self.feedback_body = feedback_body
        self.load_inertia_per_mass = load_inertia_per_mass if rigid_body else None
        self._load_source = None
        self._load: LoadRegressor | None = None
        self._source = None
        self.dynamics: ReferenceDynamics | None = None
        self._online: OnlineReferenceDynamics | None = None
        self.off_plan_samples = 0         # references evaluated on the fly (diagnostics, tests)
        self.fallbacks = 0                # ... of which had no posture: the plan's model was used

    def for_reference(self, ref) -> tuple[ReferenceDynamics, int]:
        """The precomputed model of ``ref``'s trajectory and ``ref``'s sample index in it.

        Parameters
        ----------
        ref : JointReference
            A sample with its ``source`` trajectory.

        Returns
        -------
        tuple
            (ReferenceDynamics, index).

        Raises
        ------
        ValueError
            If ``ref`` has no source trajectory.
        """
        source = ref.source
        if source is None:
            raise ValueError("reference: the model-based controllers need a JointReference from a "
                             "JointTrajectory (ref.source) to evaluate their rigid-body model")
        return self.for_trajectory(source), ref.index

    def for_trajectory(self, source) -> ReferenceDynamics:
        """The precomputed model along ``source``, built on first use, kept for the next call.

        Parameters
        ----------
        source : JointTrajectory
            The trajectory.

        Returns
        -------
        ReferenceDynamics
            The model along it.
        """
        if source is not self._source:
            self.dynamics = ReferenceDynamics(
                self.geometry, self.body, self.platform.simulation.gravity,
                self.platform.cylinder.moving_mass, source, rigid_body=self.rigid_body,
                feedback_body=self.feedback_body)
            self._source = source
        return self.dynamics

    def load_regressor(self, source) -> LoadRegressor | None:
        """The load regressor along ``source`` (built on first use), or None when this model does
        not adapt the load (the paper's model, or a controller estimation.yaml ``load_adaptation``
        leaves out).

        Parameters
        ----------
        source : JointTrajectory
            The trajectory.

        Returns
        -------
        LoadRegressor or None
            The leg forces per unit of load deviation along it.
        """
        if self.load_inertia_per_mass is None:
            return None
        if source is not self._load_source:
            self._load = LoadRegressor(self.geometry, self.platform.simulation.gravity, source,
                                       self.load_inertia_per_mass)
            self._load_source = source
        return self._load

    def prepare(self, trajectory) -> ReferenceDynamics:
        """Build the model along ``trajectory`` now, before the 1 kHz loop needs it.

        Parameters
        ----------
        trajectory : JointTrajectory
            The trajectory about to be followed.

        Returns
        -------
        ReferenceDynamics
            The model along it.
        """
        self.load_regressor(trajectory)
        return self.for_trajectory(trajectory)

    @property
    def online(self) -> OnlineReferenceDynamics:
        if self._online is None:
            self._online = OnlineReferenceDynamics(
                self.geometry, self.body, self.platform.simulation.gravity,
                self.platform.cylinder.moving_mass, rigid_body=self.rigid_body,
                feedback_body=self.feedback_body)
        return self._online

    def feedforward(self, ref) -> tuple:
        """The model terms for ``ref``.

        The precomputed row when ``ref`` is its trajectory's own sample (the plan: the same arrays
        as step_at reads, so the numbers are those of the plan to the last digit), else the model
        evaluated for ``ref`` itself.

        Parameters
        ----------
        ref : JointReference
            The reference to follow.

        Returns
        -------
        tuple of ndarray
            (F_ff (3,) N, dF_ff/dt (3,) N/s, feedback M_e (3, 3) kg, M_e^-1 (3, 3) 1/kg).
        """
        if on_plan(ref):
            dyn, k = self.for_reference(ref)
            return dyn.force[k], dyn.force_rate[k], dyn.feedback_mass[k], dyn.mass_inverse[k]
        self.off_plan_samples += 1
        try:
            sample = self.online.evaluate(ref)
        except KinematicsError:
            if ref.source is None:
                raise
            # no posture for these rods (FK did not converge): the plan's model at this sample
            # beats stopping the control loop; counted for /diagnostics
            self.fallbacks += 1
            dyn, k = self.for_reference(ref)
            return dyn.force[k], dyn.force_rate[k], dyn.feedback_mass[k], dyn.mass_inverse[k]
        return sample.force, sample.force_rate, sample.feedback_mass, sample.mass_inverse


_REFERENCE_FIELDS = ("position", "velocity", "acceleration", "jerk", "posture", "posture_dot",
                     "posture_ddot")


def on_plan(ref) -> bool:
    """True when ``ref`` is sample ``ref.index`` of its trajectory ``ref.source`` unchanged.

    A blended reference keeps index and source but not the values.

    Parameters
    ----------
    ref : JointReference
        The reference.

    Returns
    -------
    bool
        Whether every field equals the trajectory's row exactly.
    """
    source = ref.source
    if source is None or not 0 <= ref.index < len(source):
        return False
    k = ref.index
    return all(np.asarray(getattr(ref, name)).tolist() == getattr(source, name)[k].tolist()
               for name in _REFERENCE_FIELDS)      # exact, and cheap on 3-vectors


def feedback_body_for(control_cfg: ControlConfig, platform_cfg: PlatformConfig):
    """The body whose mass matrix is the feedback gain of M_e K_x e_dot (None: the model's own).

    Parameters
    ----------
    control_cfg : ControlConfig
        control.yaml ``feedback_mass``.
    platform_cfg : PlatformConfig
        The empty board.

    Returns
    -------
    RigidBodyModel or None
        The empty board for ``feedback_mass: board``, None for ``model``.
    """
    if control_cfg.feedback_mass == "board":
        return RigidBodyModel.board_only(platform_cfg)
    return None


def _gains(cfg) -> np.ndarray:
    g = np.zeros(N_GAINS)
    g[G_KX:G_KX + 3] = cfg.position_gain
    g[G_KS:G_KS + 3] = np.asarray(cfg.force_gain) + cfg.robust_h1 ** 2 / (4.0 * cfg.robust_eta1)
    g[G_KQ:G_KQ + 3] = np.asarray(cfg.pressure_gain) + cfg.robust_h2 ** 2 / (4.0 * cfg.robust_eta2)
    g[G_G1:G_G1 + 3] = cfg.gamma1
    g[G_G2:G_G2 + 3] = cfg.gamma2
    g[G_DC1M], g[G_DC2M] = cfg.dc1_max, cfg.dc2_max
    g[G_VEPS], g[G_WES] = cfg.friction_velocity, cfg.es_weight
    g[G_JERK] = 1.0 if cfg.jerk_feedforward else 0.0
    g[G_RELEASE] = cfg.dc1_release_time
    return g


class ArcController:
    """ARC (theta_hat(0) = [100, 20, 10], board-only model) or ARCPI (identified model).

    ``body`` is the rigid-body model the controller believes in (default: the empty board of
    Table 2, ``RigidBodyModel.board_only``); ARCPI passes the identified one. ``rigid_body``
    selects the posture-dependent model (default) or the paper's constant diagonal M_e.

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
    load_inertia_per_mass : array_like, shape (3,), optional
        The load adaptation's inertia per kg (estimation.yaml ``load_adaptation``); None: the
        controller takes no load estimate (the paper's ARC).
    """

    name = "ARC"

    def __init__(self, control_cfg: ControlConfig, platform_cfg: PlatformConfig,
                 geometry: PlatformGeometry, body: RigidBodyModel | None = None,
                 rigid_body: bool = True, load_inertia_per_mass=None):
        self.cfg = control_cfg.arc
        self.platform = platform_cfg
        self.model = pack_model(platform_cfg, control_cfg.valve_map)
        self.gains = _gains(self.cfg)
        body = body if body is not None else RigidBodyModel.board_only(platform_cfg)
        self.reference_model = ReferenceModelCache(platform_cfg, geometry, body, rigid_body,
                                                   feedback_body_for(control_cfg, platform_cfg),
                                                   load_inertia_per_mass)
        self.state = np.zeros(15)
        self._ff, self._ff_dot = np.zeros(3), np.zeros(3)
        self.u = np.full(3, platform_cfg.valve.null_voltage)
        self.terms = np.zeros((len(TERM_NAMES), 3))
        self._bumpless = False

    @property
    def initial_theta(self) -> np.ndarray:
        """theta_hat(0) without initialisation (Sec. 3.4), rows per axis."""
        return np.tile(np.asarray(self.cfg.initial_theta, float), (3, 1))

    def reset(self, measurement=None, bumpless: bool = False) -> None:
        """Start afresh: the fast dynamic compensators at 0 (the paper's start) or, with
        ``bumpless`` (the loop's every start: k = 0, after a hold, after a restart), the next
        step's desired load pressure at the measured one, so that the force loop takes over from
        the pressures that hold the load now instead of from no compensation (bumpless transfer).
        d_c1_hat takes the difference within its bound, so the load's unmodelled force is not lost
        for the time Eq. (38) takes to learn it again; a held force takes the rest, released over
        dc1_release_time (arc_kernel). The paper's start asks at k = 0 for the load pressure of
        the model alone: on the simulated platform every valve at 0 V for the first 4 ms and the
        rods 7.6 mm off the plan at 50 ms, against 0.1 mm bumpless.

        Parameters
        ----------
        measurement : Measurement, optional
            Not used (the controllers share this signature).
        bumpless : bool
            Start where the measured pressures hold the load.
        """
        self.state[:] = 0.0
        self.terms[:] = 0.0
        self.u[:] = self.platform.valve.null_voltage
        self._bumpless = bool(bumpless)

    def step(self, measurement, xdot_hat, ref, theta_a, theta_b, dt: float,
             load=None) -> np.ndarray:
        """Valve voltages (3,) for measurement(k), the reference ``ref`` and the estimate of step
        k-1. ``ref`` is the plan's desired(k) or any other reference, e.g. the rejoin blend after a
        hold (supervisor.RejoinReference): F_ff, its rate and M_e are then evaluated for ``ref``
        itself (ReferenceModelCache.feedforward), so that Eqs. (36)-(42) see the motion they are
        asked to follow.

        Parameters
        ----------
        measurement : Measurement
            Sample k: rod positions (m), chamber pressures (Pa).
        xdot_hat : ndarray, shape (3,)
            Estimated rod velocities (m/s).
        ref : JointReference
            desired(k) of the plan, or another reference (the rejoin blend).
        theta_a : ndarray, shape (3, 3)
            The estimate of step k-1, rows [b (N s/m), A_f (N), theta_3 (N)].
        theta_b : ndarray, shape (3,)
            The estimate of theta_b (bar/s).
        dt : float
            Control period (s).
        load : ndarray, shape (4,), optional
            The load estimate pi (rps3.estimation.LoadEstimator); applied through the plan's load
            regressor at ``ref.index`` (a blend off the plan lasts tens of ms; the load does not
            change in that time).

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V), within the rails (a view of the controller's buffer).
        """
        ff, ff_dot, mass, mass_inv = self.reference_model.feedforward(ref)
        source = ref.source
        if load is not None and source is not None and 0 <= ref.index < len(source):
            ff, ff_dot, mass_inv = self._with_load(source, ref.index, ff, ff_dot, mass_inv, load)
        return self._step(measurement, xdot_hat, ref.position, ref.velocity, ref.acceleration,
                          ff, ff_dot, mass, mass_inv, theta_a, theta_b, dt)

    def step_at(self, measurement, xdot_hat, trajectory, k: int, theta_a, theta_b,
                dt: float, load=None) -> np.ndarray:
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
        theta_a : ndarray, shape (3, 3)
            The estimate of step k-1, rows [b (N s/m), A_f (N), theta_3 (N)].
        theta_b : ndarray, shape (3,)
            The estimate of theta_b (bar/s).
        dt : float
            Control period (s).
        load : ndarray, shape (4,), optional
            The load estimate pi (rps3.estimation.LoadEstimator), None: the model's load.

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V), within the rails.
        """
        dyn = self.reference_model.for_trajectory(trajectory)
        ff, ff_dot, mass_inv = dyn.force[k], dyn.force_rate[k], dyn.mass_inverse[k]
        if load is not None:
            ff, ff_dot, mass_inv = self._with_load(trajectory, k, ff, ff_dot, mass_inv, load)
        return self._step(measurement, xdot_hat, trajectory.position[k], trajectory.velocity[k],
                          trajectory.acceleration[k], ff, ff_dot, dyn.feedback_mass[k], mass_inv,
                          theta_a, theta_b, dt)

    def _with_load(self, trajectory, k, ff, ff_dot, mass_inv, load):
        regressor = self.reference_model.load_regressor(trajectory)
        if regressor is None:
            return ff, ff_dot, mass_inv
        inverse = with_load(ff, ff_dot, mass_inv, regressor.force[k], regressor.force_rate[k],
                            regressor.home_mass, np.asarray(load, float), self._ff, self._ff_dot)
        return self._ff, self._ff_dot, inverse

    def _step(self, measurement, xdot_hat, xd, xd1, xd2, ff, ff_dot, mass, mass_inv, theta_a,
              theta_b, dt):
        arc_kernel(self.model, self.gains, self.state, measurement.rod_position,
                   measurement.pressure_a, measurement.pressure_b, xdot_hat, xd, xd1, xd2,
                   ff, ff_dot, mass, mass_inv, theta_a, theta_b, dt, self.u, self.terms,
                   self._bumpless)
        self._bumpless = False
        return self.u

    @property
    def last_terms(self) -> dict:
        return {name: self.terms[i].copy() for i, name in enumerate(TERM_NAMES)}
