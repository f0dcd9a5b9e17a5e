"""Online parameter estimation of Sec. 3.1 (Tao et al. 2017, Eqs. 13-21).

Model per axis i (Eq. 6 with the regressor of Eq. 9 as docs/equations.md, Eqs. 8-12 corrects it):

    M_e,i x_ddot_i = Abar_a p_L,i + phi_i^T theta_i,   phi_i = [-x_dot_i, -S_f(x_dot_i), 1],
    theta_i = [b_i, A_f,i, theta_i3],                   theta_i3 = -F_L,i + f_n,i,
    p_L,i_dot = q_L,i + F_p,i + theta_b,i               (Eq. 10: phi_b = I).

p_L = (p_a - k_area p_b) / H_p is in bar (H_p = 1e5), Abar_a = H_p A_a in N/bar, so Abar_a p_L =
A_a p_a - A_b p_b in N with absolute pressures; theta_i3 then also carries the rod side's
atmospheric force -(A_a - A_b) p_atm (docs/equations.md, Eqs. 6-7). q_L, F_p and theta_b are in
bar/s.

Both sides are filtered by G_f (Eq. 14, :class:`FilterGf`): the estimator is given the rod position
x and never differentiates a measurement; M_e x_ddot is M_e s^2 G_f x, the viscous regressor is
-s G_f x and p_L_dot is s G_f p_L, all read from the filter's states (relative degree 3). Only the
Coulomb regressor uses the caller's velocity estimate, through S_f(x_dot_hat).

Adaptation (Eqs. 16-21), per axis, Euler-integrated over one control period dt (1 ms):

* eps = phi_f^T theta_hat - y_f (Eq. 15); tau = -phi_f eps / (1 + nu phi_f^T Psi phi_f): the
  sign correction of Eq. 21 (docs/equations.md, Eq. 21; the printed +phi eps diverges;
  ``adaptation_sign: printed`` keeps it only to demonstrate that);
* theta_hat_dot = sat(Pr(Psi tau)) (Eq. 16): Pr is the discontinuous projection of Eq. 17 onto the
  faces of the box B_theta that are active (the estimate on a bound and the rate pointing out;
  "interior ... and ...", docs/equations.md, Eqs. 16-19), sat the rate saturation of Eq. 18;
* Psi_dot of Eq. 20, with Psi frozen while the rate bound is active (docs/equations.md,
  Eq. 20) and bounded by diag(rho_M).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm

from .config.estimation import EstimationConfig, FilterConfig

PASCAL_PER_BAR = 1e5
"""H_p of Eq. (6): converts Pa to bar, so p_L is in bar and Abar_a = H_p A_a in N/bar."""

AXES = 3


class EstimatorInputError(ValueError):
    """An input of the estimator was refused (shape, NaN or infinity); names the field."""


# --------------------------------------------------------------------------------------------
# Model quantities shared with the controller
# --------------------------------------------------------------------------------------------

def coulomb_shape(velocity, coulomb_velocity: float):
    """S_f(v) = tanh(v / v_eps): the smooth sign of the Coulomb term (docs/equations.md, Eqs. 8-12).

    The paper does not define S_f; a smooth sign keeps dp_Ld/dt defined for the backstepping.

    Parameters
    ----------
    velocity : array_like
        Rod velocities (m/s).
    coulomb_velocity : float
        v_eps (m/s).

    Returns
    -------
    ndarray
        S_f(v) in (-1, 1), shaped like ``velocity``.
    """
    return np.tanh(np.asarray(velocity, dtype=float) / coulomb_velocity)


def regressor(velocity, coulomb_velocity: float) -> np.ndarray:
    """phi_a of Eq. (9), corrected: row i is [-x_dot_i, -S_f(x_dot_i), 1].

    See docs/equations.md, Eqs. 8-12.

    Eq. (9) prints 8 rows (axis 2 lacks its S_f row) and positive signs; with positive b_i and A_f,i
    (Table 2, Eq. 6) the block must be [-x_dot, -S_f, 1]. phi_a^T theta_a of Eq. (11) is then
    ``np.sum(regressor(v) * theta_a, axis=1)``.

    Parameters
    ----------
    velocity : array_like, shape (3,)
        Rod velocities x_dot_i (m/s).
    coulomb_velocity : float
        v_eps of S_f (m/s).

    Returns
    -------
    ndarray, shape (3, 3)
        Row i is phi_i = [-x_dot_i (m/s), -S_f(x_dot_i) (1), 1].
    """
    velocity = np.asarray(velocity, dtype=float)
    phi = np.empty((velocity.shape[0], 3))
    phi[:, 0] = -velocity
    phi[:, 1] = -coulomb_shape(velocity, coulomb_velocity)
    phi[:, 2] = 1.0
    return phi


def load_pressure(pressure_a, pressure_b, area_ratio: float) -> np.ndarray:
    """p_L = (p_a - k_area p_b) / H_p in bar from absolute chamber pressures in Pa (Eq. 6).

    See docs/equations.md, Eqs. 6-7.

    Parameters
    ----------
    pressure_a, pressure_b : array_like, shape (3,)
        Chamber pressures (Pa, absolute).
    area_ratio : float
        k_area = A_b / A_a (1).

    Returns
    -------
    ndarray, shape (3,)
        p_L (bar).
    """
    return (np.asarray(pressure_a, dtype=float) - area_ratio * np.asarray(pressure_b, dtype=float)) \
        / PASCAL_PER_BAR


# --------------------------------------------------------------------------------------------
# G_f (Eq. 14) in state space
# --------------------------------------------------------------------------------------------

def filter_state_space(cfg: FilterConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """Continuous controllable-canonical realisation of G_f (Eq. 14).

    G_f = omega^2 / ((tau s + 1)(s^2 + 2 xi omega s + omega^2)) = b0 / (s^3 + a2 s^2 + a1 s + a0),
    with states z = [w, w_dot, w_ddot] of w = u / (s^3 + a2 s^2 + a1 s + a0). Then
    G_f u = b0 w, s G_f u = b0 w_dot and s^2 G_f u = b0 w_ddot: the derivatives are states, not
    differences (relative degree 3). Returns (A, B, b0).

    Parameters
    ----------
    cfg : FilterConfig
        estimation.yaml ``filter``: tau_f (s), omega_f (rad/s), xi (1).

    Returns
    -------
    a : ndarray, shape (3, 3)
        State matrix (1/s).
    b : ndarray, shape (3,)
        Input vector.
    b0 : float
        Numerator omega_f^2 / tau_f (1/s^3): unit DC gain.
    """
    tau, omega, xi = cfg.time_constant, cfg.natural_frequency, cfg.damping_ratio
    a2 = (1.0 + 2.0 * xi * omega * tau) / tau
    a1 = (2.0 * xi * omega + tau * omega ** 2) / tau
    a0 = omega ** 2 / tau
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    b = np.array([0.0, 0.0, 1.0])
    return a, b, a0  # b0 = omega^2 / tau = a0: unit DC gain


class FilterGf:
    """G_f of Eq. (14) on a vector of channels, discretised exactly for a zero-order-hold input.

    The discrete matrices come once from the matrix exponential of [[A, B], [0, 0]] dt, so the
    discrete filter equals the continuous one at the sample instants for an input held over each
    period (ZOH; every channel sees the same half-sample lag, which the linear regression of Eq. 13
    does not mind). :meth:`step` takes the input u_k held over [t_k, t_k + dt] and leaves the state
    at t_k + dt; :attr:`filtered`, :attr:`first_derivative` and :attr:`second_derivative` are then
    G_f u, s G_f u and s^2 G_f u at that instant.

    Parameters
    ----------
    cfg : FilterConfig
        estimation.yaml ``filter``.
    dt : float
        Sample period (s), > 0.
    n_channels : int
        Number of signals filtered side by side.
    """

    def __init__(self, cfg: FilterConfig, dt: float, n_channels: int):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt}: the filter's sample time must be > 0 s")
        a, b, self.gain = filter_state_space(cfg)
        augmented = np.zeros((4, 4))
        augmented[:3, :3] = a
        augmented[:3, 3] = b
        discrete = expm(augmented * dt)
        self.dt = dt
        self.a_d = np.ascontiguousarray(discrete[:3, :3])
        self.b_d = np.ascontiguousarray(discrete[:3, 3])
        self.state = np.zeros((3, n_channels))

    def reset(self, value=0.0) -> None:
        """Steady state for an input that has been constant at ``value`` forever (w = u / a0).

        Parameters
        ----------
        value : float or array_like, shape (n_channels,)
            The constant input (any unit).
        """
        self.state[:] = 0.0
        self.state[0] = np.asarray(value, dtype=float) / self.gain

    def step(self, u) -> None:
        """Advance one sample with input ``u`` held over the period.

        Parameters
        ----------
        u : array_like, shape (n_channels,)
            The inputs u_k (any unit per channel).
        """
        _filter_step(self.state, self.a_d, self.b_d, np.asarray(u, dtype=float))

    @property
    def filtered(self) -> np.ndarray:
        """G_f u."""
        return self.gain * self.state[0]

    @property
    def first_derivative(self) -> np.ndarray:
        """s G_f u (no measurement differentiated)."""
        return self.gain * self.state[1]

    @property
    def second_derivative(self) -> np.ndarray:
        """s^2 G_f u."""
        return self.gain * self.state[2]


@njit(cache=True)
def _filter_step(state, a_d, b_d, u):
    n = state.shape[1]
    for c in range(n):
        z0, z1, z2 = state[0, c], state[1, c], state[2, c]
        for r in range(3):
            state[r, c] = a_d[r, 0] * z0 + a_d[r, 1] * z1 + a_d[r, 2] * z2 + b_d[r] * u[c]


# --------------------------------------------------------------------------------------------
# The adaptation law (Eqs. 15-21), one axis, numba kernels
# --------------------------------------------------------------------------------------------

@njit(cache=True)
def adaptation_function(phi, eps, psi_phi, normalisation, sign):
    """Eq. (21) with the corrected sign: tau = -phi eps / (1 + nu phi^T Psi phi).

    See docs/equations.md, Eq. 21.

    Returns (tau, the normaliser 1 + nu phi^T Psi phi). ``sign`` = +1 is the correction, -1 the print.

    Parameters
    ----------
    phi : ndarray, shape (n,)
        Filtered regressor phi_f.
    eps : float
        Prediction error y_hat - y (Eq. 15; N for theta_a, bar/s for theta_b).
    psi_phi : ndarray, shape (n,)
        Psi phi.
    normalisation : float
        nu (1).
    sign : float
        +1 (corrected) or -1 (printed).
    """
    s = 0.0
    for j in range(phi.shape[0]):
        s += phi[j] * psi_phi[j]
    norm = 1.0 + normalisation * s
    return -sign * phi * (eps / norm), norm


@njit(cache=True)
def projected_rate(raw, theta, psi, theta_min, theta_max):
    """Pr of Eq. (17) for the box B_theta, applied to the update rate Psi tau.

    A face is active when the estimate sits on its bound and the rate points outward
    (docs/equations.md, Eqs. 16-19: "in B_theta" is the interior and the "or" is an "and"). For one
    active face n this is Eq. (17), (I - Psi n n^T / (n^T Psi n)) Psi tau; for several (an edge or
    corner of the box) the rate is projected, in the Psi metric, onto the subspace where every
    active component is zero. A face that the projection turns outward joins the active set. Returns
    (rate, any face active).

    Parameters
    ----------
    raw : ndarray, shape (n,)
        The unprojected rate Psi tau (units of theta per s).
    theta : ndarray, shape (n,)
        The current estimate.
    psi : ndarray, shape (n, n)
        The adaptation matrix Psi.
    theta_min, theta_max : ndarray, shape (n,)
        The box B_theta (units of theta).
    """
    n = raw.shape[0]
    active = np.zeros(n, dtype=np.bool_)
    rate = raw.copy()
    changed = True
    any_active = False
    while changed:
        changed = False
        for j in range(n):
            if not active[j] and ((theta[j] <= theta_min[j] and rate[j] < 0.0)
                                  or (theta[j] >= theta_max[j] and rate[j] > 0.0)):
                active[j] = True
                changed = True
        if not changed:
            break
        any_active = True
        idx = np.nonzero(active)[0]
        k = idx.shape[0]
        sub = np.empty((k, k))
        rhs = np.empty(k)
        cols = np.empty((n, k))
        for a in range(k):
            rhs[a] = raw[idx[a]]
            for b in range(k):
                sub[a, b] = psi[idx[a], idx[b]]
            for r in range(n):
                cols[r, a] = psi[r, idx[a]]
        rate = raw - cols @ np.linalg.solve(sub, rhs)
        for a in range(k):
            rate[idx[a]] = 0.0  # exact zero on the active faces (round-off would leak outward)
    return rate, any_active


@njit(cache=True)
def saturated_rate(rate, rate_bound):
    """sat of Eq. (18): scale the rate vector down so that ||rate ./ theta_M|| <= 1.

    With equal theta_M (Sec. 3.4: 10 for every parameter) this is Eq. (18) exactly; per-parameter
    bounds weight the norm. The direction is kept. Returns (rate, saturation active).

    Parameters
    ----------
    rate : ndarray, shape (n,)
        theta_hat_dot before saturation (units of theta per s).
    rate_bound : ndarray, shape (n,)
        theta_M per parameter (units of theta per s).
    """
    total = 0.0
    for j in range(rate.shape[0]):
        total += (rate[j] / rate_bound[j]) ** 2
    size = math.sqrt(total)
    if size > 1.0:
        return rate / size, True
    return rate, False


@njit(cache=True)
def scaled_max_eigenvalue(psi, inv_sqrt_bound):
    """lambda_max(D^-1/2 Psi D^-1/2) with D = diag(rho_M): <= 1 means Psi <= diag(rho_M).

    Eq. (20) bounds lambda_max(Psi) by a scalar rho_M; Sec. 3.4 / Table 1 give one value per
    parameter ([1000, 100, 100]). Psi <= diag(rho_M) in the matrix order is the reading that
    covers both (it is Eq. 20 when all rho_M are equal) and implies Psi_jj <= rho_M,j.

    Parameters
    ----------
    psi : ndarray, shape (n, n)
        The adaptation matrix Psi.
    inv_sqrt_bound : ndarray, shape (n,)
        1 / sqrt(rho_M) per parameter.

    Returns
    -------
    float
        The largest eigenvalue of the scaled Psi (1).
    """
    n = psi.shape[0]
    if n == 1:
        # theta_b's 1x1 Psi: LAPACK's eigenvalue of a 1x1 matrix is its entry, exactly (its
        # quick return); a non-finite entry takes eigvalsh below, which refuses it
        value = psi[0, 0] * inv_sqrt_bound[0] * inv_sqrt_bound[0]
        if math.isfinite(value):
            return value
    scaled = np.empty((n, n))
    for a in range(n):
        for b in range(n):
            scaled[a, b] = psi[a, b] * inv_sqrt_bound[a] * inv_sqrt_bound[b]
    return np.linalg.eigvalsh(scaled)[-1]


@njit(cache=True)
def covariance_step(psi, phi, psi_phi, norm, fading, dt, inv_sqrt_bound):
    """Eq. (20), one step of dt, in place: Psi_dot = alpha Psi - Psi phi phi^T Psi / (1 + nu s).

    The information part is integrated in information form, Psi^-1 += dt phi phi^T / (1 + nu s),
    with Sherman-Morrison (Psi stays symmetric positive definite for any data); the fading part
    multiplies by (1 + alpha dt). The switch of Eq. (20) is evaluated on the end-of-step value: a
    step that would leave Psi <= diag(rho_M) keeps only its information part, which is what the
    continuous law does when it chatters on the boundary lambda_max = rho_M. Returns whether the
    fading part was suppressed by the bound.

    Parameters
    ----------
    psi : ndarray, shape (n, n)
        Psi, updated in place.
    phi : ndarray, shape (n,)
        Filtered regressor phi_f.
    psi_phi : ndarray, shape (n,)
        Psi phi before the step.
    norm : float
        1 + nu phi^T Psi phi.
    fading : float
        alpha (1/s).
    dt : float
        Step (s).
    inv_sqrt_bound : ndarray, shape (n,)
        1 / sqrt(rho_M) per parameter.
    """
    n = psi.shape[0]
    g = dt / norm
    s = 0.0
    for j in range(n):
        s += phi[j] * psi_phi[j]
    shrink = g / (1.0 + g * s)
    for a in range(n):
        for b in range(n):
            psi[a, b] -= shrink * psi_phi[a] * psi_phi[b]
    return _symmetrised_fading(psi, fading, dt, inv_sqrt_bound)


@njit(cache=True)
def _symmetrised_fading(psi, fading, dt, inv_sqrt_bound):
    """Eq. (20)'s fading part after its information part, in place: Psi made exactly symmetric,
    then multiplied by (1 + alpha dt) unless that would leave Psi <= diag(rho_M). Returns whether
    the bound suppressed the fading."""
    n = psi.shape[0]
    for a in range(n):
        for b in range(a + 1, n):
            mean = 0.5 * (psi[a, b] + psi[b, a])
            psi[a, b] = mean
            psi[b, a] = mean
    grown = psi * (1.0 + fading * dt)
    if scaled_max_eigenvalue(grown, inv_sqrt_bound) <= 1.0:
        psi[:, :] = grown
        return False
    return True


@njit(cache=True)
def rls_step(theta, psi, phi, y, dt, fading, normalisation, sign, inv_sqrt_bound, rate_bound,
             theta_min, theta_max):
    """One axis, one period: Eqs. (15), (21), (17), (18), (16), (20), in place.

    Returns (eps, rate-bound active, projection active, covariance bound active). If the data are so
    large that the step is not finite, nothing is changed and eps is returned as NaN.

    Parameters
    ----------
    theta : ndarray, shape (n,)
        The estimate, updated in place.
    psi : ndarray, shape (n, n)
        Psi, updated in place.
    phi : ndarray, shape (n,)
        Filtered regressor phi_f.
    y : float
        Filtered output y_f (N for theta_a, bar/s for theta_b).
    dt : float
        Step (s).
    fading : float
        alpha (1/s).
    normalisation : float
        nu (1).
    sign : float
        +1 (corrected Eq. 21) or -1 (printed).
    inv_sqrt_bound : ndarray, shape (n,)
        1 / sqrt(rho_M) per parameter.
    rate_bound : ndarray, shape (n,)
        theta_M per parameter (units of theta per s).
    theta_min, theta_max : ndarray, shape (n,)
        The box B_theta (units of theta).
    """
    eps = 0.0
    for j in range(phi.shape[0]):
        eps += phi[j] * theta[j]
    eps -= y                                              # Eq. (15): y_hat - y
    psi_phi = psi @ phi
    tau, norm = adaptation_function(phi, eps, psi_phi, normalisation, sign)   # Eq. (21)
    raw = psi @ tau
    for j in range(raw.shape[0]):
        if not math.isfinite(raw[j]) or not math.isfinite(norm):
            return math.nan, False, False, False
    rate, projecting = projected_rate(raw, theta, psi, theta_min, theta_max)   # Eq. (17)
    rate, saturating = saturated_rate(rate, rate_bound)                        # Eq. (18)
    for j in range(theta.shape[0]):
        # Euler step of Eq. (16); the clip only acts when a step from the interior would cross
        # a bound within dt (the continuous law would stop on the face).
        value = theta[j] + dt * rate[j]
        theta[j] = min(max(value, theta_min[j]), theta_max[j])
    bounded = False
    if not saturating:                    # Eq. (20): frozen while saturated (docs/equations.md)
        bounded = covariance_step(psi, phi, psi_phi, norm, fading, dt, inv_sqrt_bound)
    return eps, saturating, projecting, bounded


@njit(cache=True)
def _estimator_step(state, a_d, b_d, gain, u, offset, mass, abar, dt, fading, normalisation, sign,
                    weight, theta, psi, inv_sqrt_bound, rate_bound, theta_min, theta_max,
                    theta_b, psi_b, b_inv_sqrt_bound, b_rate_bound, b_min, b_max,
                    eps_out, eps_b_out, flags, mean_sq, mean_sq_b, information):
    """One period of :class:`OnlineEstimator`: G_f step, then Eq. (13)'s regressions per axis.

    y_af = M_e s^2 G_f x - Abar_a G_f p_L - offset and phi_af = [-s G_f x, -G_f S_f(x_dot_hat),
    G_f 1] (G_f x_dot = s G_f x; G_f 1 = 1 because the filter starts at steady state); ``offset``
    (3,) N is the part of y_af another estimate explains (the load's, :class:`LoadEstimator`);
    y_bf = s G_f p_L - G_f (q_L + F_p) and phi_bf = 1. Returns the number of axes whose step was
    skipped because the data made it non-finite.
    """
    _filter_step(state, a_d, b_d, u)
    phi = np.empty(3)
    phi_b = np.ones(1)
    rejected = 0
    for i in range(theta.shape[0]):
        y = mass[i] * gain * state[2, i] - abar * gain * state[0, 3 + i] - offset[i]
        phi[0] = -gain * state[1, i]
        phi[1] = -gain * state[0, 6 + i]
        phi[2] = 1.0
        y_b = gain * state[1, 3 + i] - gain * state[0, 9 + i]
        if not (math.isfinite(y) and math.isfinite(y_b) and math.isfinite(phi[0])
                and math.isfinite(phi[1])):
            rejected += 1
            continue
        eps, sat, proj, bounded = rls_step(theta[i], psi[i], phi, y, dt, fading, normalisation,
                                           sign, inv_sqrt_bound, rate_bound, theta_min[i],
                                           theta_max[i])
        eps_b, sat_b, _, _ = rls_step(theta_b[i], psi_b[i], phi_b, y_b, dt, fading, normalisation,
                                      sign, b_inv_sqrt_bound, b_rate_bound, b_min[i], b_max[i])
        if math.isnan(eps) or math.isnan(eps_b):
            rejected += 1
            continue
        eps_out[i] = eps
        eps_b_out[i] = eps_b
        flags[0, i] = sat
        flags[1, i] = proj
        flags[2, i] = bounded
        flags[3, i] = sat_b
        mean_sq[i] += weight * (eps * eps - mean_sq[i])
        mean_sq_b[i] += weight * (eps_b * eps_b - mean_sq_b[i])
        for a in range(3):
            for b in range(3):
                information[i, a, b] += weight * (phi[a] * phi[b] - information[i, a, b])
    return rejected


@njit(cache=True)
def _validated_step(x, xdot_hat, p_L, coulomb, q_L, F_p,
                    state, a_d, b_d, gain, u, offset, mass, abar, dt, fading, normalisation, sign, weight,
                    theta, psi, inv_sqrt_bound, rate_bound, theta_min, theta_max,
                    theta_b, psi_b, b_inv_sqrt_bound, b_rate_bound, b_min, b_max,
                    eps_out, eps_b_out, flags, mean_sq, mean_sq_b, information):
    """:meth:`OnlineEstimator.update_validated` in one call: the five (3,) inputs judged finite
    together, assembled into G_f's input as :meth:`OnlineEstimator.update` assembles them
    (``coulomb`` = S_f(xdot_hat), computed by the caller), :func:`_estimator_step`, and whether
    G_f's state stayed finite. Returns (rejected axes, G_f finite), or (-1, True) with nothing
    changed when an input is not finite (the caller then lets :meth:`OnlineEstimator.update`
    name it)."""
    if (x.shape[0] != 3 or xdot_hat.shape[0] != 3 or p_L.shape[0] != 3 or coulomb.shape[0] != 3
            or q_L.shape[0] != 3 or F_p.shape[0] != 3):
        return -1, True
    for i in range(3):
        if not (math.isfinite(x[i]) and math.isfinite(xdot_hat[i]) and math.isfinite(p_L[i])
                and math.isfinite(q_L[i]) and math.isfinite(F_p[i])):
            return -1, True
    for i in range(3):
        u[i] = x[i]
        u[3 + i] = p_L[i]
        u[6 + i] = coulomb[i]
        u[9 + i] = q_L[i] + F_p[i]
    rejected = _estimator_step(state, a_d, b_d, gain, u, offset, mass, abar, dt, fading, normalisation,
                               sign, weight, theta, psi, inv_sqrt_bound, rate_bound, theta_min,
                               theta_max, theta_b, psi_b, b_inv_sqrt_bound, b_rate_bound, b_min,
                               b_max, eps_out, eps_b_out, flags, mean_sq, mean_sq_b, information)
    for r in range(state.shape[0]):
        for c in range(state.shape[1]):
            if not math.isfinite(state[r, c]):
                return rejected, False
    return rejected, True


# --------------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------------

_CHANNEL_POSITION = slice(0, 3)
_CHANNEL_PRESSURE = slice(3, 6)
_CHANNEL_COULOMB = slice(6, 9)
_CHANNEL_FLOW = slice(9, 12)


class OnlineEstimator:
    """Per-axis RLS estimator of theta_a (Eqs. 13, 15-21) and theta_b (Eqs. 10, 13), three axes.

    Built from :class:`EstimationConfig`, the equivalent masses M_e (kg, taken as known:
    docs/equations.md, Eqs. 6-7), Abar_a = H_p A_a (N/bar) and initial estimates (theta0 rows [b,
    A_f, theta3]; theta_b0 in bar/s), which must lie inside B_theta (Eq. 16: theta_hat(0) in
    B_theta). Call :meth:`update` once per control period.

    Parameters
    ----------
    cfg : EstimationConfig
        estimation.yaml: filter, RLS, bounds.
    equivalent_mass : array_like, shape (3,)
        M_e per axis (kg).
    bore_area_bar : float
        Abar_a = H_p A_a (N/bar), > 0.
    theta0 : array_like, shape (3, 3)
        Initial estimates, rows [b (N s/m), A_f (N), theta_3 (N)], inside B_theta.
    theta_b0 : array_like, shape (3,)
        Initial theta_b (bar/s).
    dt : float, optional
        Nominal period (s); default the first update's.
    """

    def __init__(self, cfg: EstimationConfig, equivalent_mass, bore_area_bar: float, theta0,
                 theta_b0, dt: float | None = None):
        self.cfg = cfg
        rls, bounds = cfg.rls, cfg.bounds
        if not (math.isfinite(bore_area_bar) and bore_area_bar > 0.0):
            raise ValueError(f"bore_area_bar = {bore_area_bar}: Abar_a must be > 0 N/bar")
        self.bore_area_bar = float(bore_area_bar)
        self.mass = np.empty(AXES)
        self.set_equivalent_mass(equivalent_mass)
        self._sign = 1.0 if rls.adaptation_sign == "corrected" else -1.0
        self._theta_min = np.array([bounds.theta_min] * AXES, dtype=float)
        self._theta_max = np.array([bounds.theta_max] * AXES, dtype=float)
        self._b_min = np.full((AXES, 1), bounds.pressure_min)
        self._b_max = np.full((AXES, 1), bounds.pressure_max)
        self._inv_sqrt_bound = 1.0 / np.sqrt(np.array(rls.covariance_bound, dtype=float))
        self._b_inv_sqrt_bound = np.array([1.0 / math.sqrt(rls.pressure_covariance_bound)])
        self._rate_bound = np.array(rls.rate_bound, dtype=float)
        self._b_rate_bound = np.array([rls.pressure_rate_bound])
        self._range = self._theta_max[0] - self._theta_min[0]
        self._filter: FilterGf | None = None
        self._dt = dt
        self._coulomb_velocity = rls.coulomb_velocity
        self._kernel_constants = (rls.fading_factor, rls.normalisation, self._sign)
        self.theta = np.empty((AXES, 3))
        self.psi = np.empty((AXES, 3, 3))
        self.theta_b_state = np.empty((AXES, 1))
        self.psi_b = np.empty((AXES, 1, 1))
        self._u = np.empty(12)
        self._no_offset = np.zeros(AXES)
        self._eps = np.zeros(AXES)
        self._eps_b = np.zeros(AXES)
        self._mean_sq_eps = np.zeros(AXES)
        self._mean_sq_eps_b = np.zeros(AXES)
        self._information = np.zeros((AXES, 3, 3))
        # rows: rate bound active, projection active, covariance bound active, theta_b rate bound
        self._flags = np.zeros((4, AXES), dtype=np.bool_)
        self._rejected = 0
        self.updates = 0
        self.reset(theta0, theta_b0)

    # ---- configuration-time operations -------------------------------------------------------
    def reset(self, theta0, theta_b0) -> None:
        """Restart from new initial estimates (e.g. the identification's theta_0 of Eq. 8).

        Parameters
        ----------
        theta0 : array_like, shape (3, 3)
            Rows [b (N s/m), A_f (N), theta_3 (N)], inside B_theta.
        theta_b0 : array_like, shape (3,)
            theta_b (bar/s).
        """
        theta0 = self._checked(theta0, (AXES, 3), "theta0")
        theta_b0 = self._checked(theta_b0, (AXES,), "theta_b0")
        names = ("b", "A_f", "theta3")
        for i in range(AXES):
            for j in range(3):
                lo, hi = self._theta_min[i, j], self._theta_max[i, j]
                if not lo <= theta0[i, j] <= hi:
                    raise ValueError(f"theta0[{i}][{j}] ({names[j]}) = {theta0[i, j]:g}: outside "
                                     f"B_theta [{lo:g}, {hi:g}] (Eq. 16 needs theta_hat(0) in it)")
            if not self._b_min[i, 0] <= theta_b0[i] <= self._b_max[i, 0]:
                raise ValueError(f"theta_b0[{i}] = {theta_b0[i]:g} bar/s: outside "
                                 f"[{self._b_min[i, 0]:g}, {self._b_max[i, 0]:g}]")
        self.theta[:] = theta0
        self.theta_b_state[:, 0] = theta_b0
        self.psi[:] = np.diag(np.array(self.cfg.rls.initial_covariance, dtype=float))
        self.psi_b[:] = self.cfg.rls.pressure_initial_covariance
        self._mean_sq_eps[:] = 0.0
        self._mean_sq_eps_b[:] = 0.0
        self._information[:] = 0.0
        self._flags[:] = False
        self._rejected = 0
        self.updates = 0
        self._filter_started = False

    def set_equivalent_mass(self, equivalent_mass) -> None:
        """Replace M_e (kg per axis); y_af = M_e s^2 G_f x - Abar_a G_f p_L uses it from now on.

        Parameters
        ----------
        equivalent_mass : array_like, shape (3,)
            M_e per axis (kg), finite and > 0.
        """
        mass = self._checked(equivalent_mass, (AXES,), "equivalent_mass")
        for i, value in enumerate(mass):
            if not value > 0.0:
                raise ValueError(f"equivalent_mass[{i}] = {value:g} kg: must be > 0")
        self.mass[:] = mass

    # ---- the 1 kHz path ------------------------------------------------------------------------
    def update(self, x, xdot_hat, p_L, q_L, F_p, dt: float, y_offset=None) -> None:
        """One control period: filter the new samples (Eq. 13) and adapt (Eqs. 15-21).

        Parameters
        ----------
        x : array_like, shape (3,)
            Rod positions (m).
        xdot_hat : array_like, shape (3,)
            Estimated rod velocities (m/s).
        p_L : array_like, shape (3,)
            Load pressures (bar).
        q_L, F_p : array_like, shape (3,)
            Nominal flow term and pressure-rate term of Eq. 7 (bar/s).
        dt : float
            The period (s).
        y_offset : array_like, shape (3,), optional
            The part of the filtered force y_af that another estimate explains (N): the load's,
            :meth:`LoadEstimator.explained` (None: none).

        Raises
        ------
        EstimatorInputError
            For a wrong shape, NaN or infinity, naming the field.
        """
        u = self._u
        u[_CHANNEL_POSITION] = self._checked(x, (AXES,), "x")
        velocity = self._checked(xdot_hat, (AXES,), "xdot_hat")
        u[_CHANNEL_PRESSURE] = self._checked(p_L, (AXES,), "p_L")
        u[_CHANNEL_COULOMB] = np.tanh(velocity / self.cfg.rls.coulomb_velocity)
        u[_CHANNEL_FLOW] = self._checked(q_L, (AXES,), "q_L") + self._checked(F_p, (AXES,), "F_p")
        if not (math.isfinite(dt) and dt > 0.0):
            raise EstimatorInputError(f"dt = {dt}: must be a finite period > 0 s")
        self._ensure_filter(dt)
        gf = self._filter
        if not self._filter_started:
            gf.reset(u)     # start as if at rest with the first sample: no artificial transient
            self._filter_started = True
        rls = self.cfg.rls
        offset = self._no_offset if y_offset is None else self._checked(y_offset, (AXES,), "y_offset")
        self._rejected += _estimator_step(
            gf.state, gf.a_d, gf.b_d, gf.gain, u, offset, self.mass, self.bore_area_bar, dt,
            rls.fading_factor, rls.normalisation, self._sign, min(1.0, dt / rls.health_time_constant),
            self.theta, self.psi, self._inv_sqrt_bound, self._rate_bound, self._theta_min,
            self._theta_max, self.theta_b_state, self.psi_b, self._b_inv_sqrt_bound,
            self._b_rate_bound, self._b_min, self._b_max, self._eps, self._eps_b, self._flags,
            self._mean_sq_eps, self._mean_sq_eps_b, self._information)
        if not np.isfinite(gf.state).all():
            self._filter_started = False   # absurd input overflowed G_f: restart it at the next sample
        self.updates += 1

    def update_validated(self, x, xdot_hat, p_L, q_L, F_p, dt: float, y_offset=None) -> None:
        """:meth:`update` for a caller that validated its inputs at its own boundary (a graph
        node: every message is checked once, where it arrives), the 1 kHz fast path.

        x, xdot_hat, p_L, q_L, F_p must be 1-D float64 arrays (the dtype is not checked); their
        lengths and finiteness are judged once, together, in the kernel, and anything unusual -
        a wrong length, a non-finite value, another period than the filter's, the first sample,
        a restart of G_f - takes :meth:`update`, which refuses bad input naming the field. The numbers are
        those of :meth:`update` to the last bit (same assembly, same kernel).

        Parameters
        ----------
        x : ndarray, shape (3,)
            Rod positions (m).
        xdot_hat : ndarray, shape (3,)
            Estimated rod velocities (m/s).
        p_L : ndarray, shape (3,)
            Load pressures (bar).
        q_L, F_p : ndarray, shape (3,)
            Nominal flow term and pressure-rate term of Eq. 7 (bar/s).
        dt : float
            The period (s).
        y_offset : ndarray, shape (3,), optional
            As :meth:`update` (finite, from :class:`LoadEstimator`).
        """
        gf = self._filter
        if gf is None or not self._filter_started or dt != gf.dt:
            self.update(x, xdot_hat, p_L, q_L, F_p, dt, y_offset)
            return
        rejected, finite = _validated_step(
            x, xdot_hat, p_L, np.tanh(xdot_hat / self._coulomb_velocity), q_L, F_p,
            gf.state, gf.a_d, gf.b_d, gf.gain, self._u,
            self._no_offset if y_offset is None else y_offset, self.mass, self.bore_area_bar, dt,
            *self._kernel_constants, min(1.0, dt / self.cfg.rls.health_time_constant),
            self.theta, self.psi, self._inv_sqrt_bound, self._rate_bound,
            self._theta_min, self._theta_max, self.theta_b_state, self.psi_b,
            self._b_inv_sqrt_bound, self._b_rate_bound, self._b_min, self._b_max, self._eps,
            self._eps_b, self._flags, self._mean_sq_eps, self._mean_sq_eps_b, self._information)
        if rejected < 0:
            self.update(x, xdot_hat, p_L, q_L, F_p, dt, y_offset)     # raises, naming the field
            return
        self._rejected += rejected
        if not finite:
            self._filter_started = False
        self.updates += 1

    # ---- outputs -------------------------------------------------------------------------------
    @property
    def theta_a(self) -> np.ndarray:
        """(3, 3) rows [b_i (N s/m), A_f,i (N), theta_i3 (N)] (a copy)."""
        return self.theta.copy()

    @property
    def theta_b(self) -> np.ndarray:
        """(3,) theta_b,i in bar/s (a copy)."""
        return self.theta_b_state[:, 0].copy()

    @property
    def prediction_error(self) -> np.ndarray:
        """Latest eps_i of Eq. (15) (N)."""
        return self._eps.copy()

    @property
    def prediction_error_view(self) -> np.ndarray:
        """eps_i of the last update (N), the estimator's own buffer: for :class:`LoadEstimator`,
        which adapts on the same error within the same period."""
        return self._eps

    def health(self) -> dict:
        """Diagnostics (not on the 1 kHz path).

        * ``covariance_max_eigenvalue``: lambda_max(Psi_i) per axis (Eq. 20's monitored quantity);
          ``covariance_bound_ratio``: lambda_max(D^-1/2 Psi_i D^-1/2), <= 1 by construction;
        * ``excitation``: sqrt(lambda_min) of the running mean of phi_f phi_f^T after scaling each
          parameter by its bound range (N): the smallest rms change of y_hat that moving one
          parameter combination across its whole range would make. Near 0 means not persistently
          exciting (e.g. at rest only theta_3 is observable);
        * ``rate_limited`` / ``projection_active`` / ``covariance_bounded`` per axis for theta_a,
          ``pressure_rate_limited`` for theta_b;
        * ``prediction_error_rms`` (N) and ``pressure_prediction_error_rms`` (bar/s), running rms
          over ``rls.health_time_constant``; ``rejected_updates``: updates skipped because the data
          made a step non-finite.
        """
        scale = np.diag(self._range)
        excitation = np.array([math.sqrt(max(np.linalg.eigvalsh(scale @ info @ scale)[0], 0.0))
                               if np.isfinite(info).all() else math.inf
                               for info in self._information])
        return {
            "covariance_max_eigenvalue": np.array([np.linalg.eigvalsh(p)[-1] for p in self.psi]),
            "covariance_bound_ratio": np.array([scaled_max_eigenvalue(p, self._inv_sqrt_bound)
                                                for p in self.psi]),
            "excitation": excitation,
            "rate_limited": self._flags[0].copy(),
            "projection_active": self._flags[1].copy(),
            "covariance_bounded": self._flags[2].copy(),
            "pressure_rate_limited": self._flags[3].copy(),
            "prediction_error_rms": np.sqrt(self._mean_sq_eps),
            "pressure_prediction_error_rms": np.sqrt(self._mean_sq_eps_b),
            "rejected_updates": self._rejected,
            "updates": self.updates,
        }

    # ---- helpers -------------------------------------------------------------------------------
    def _ensure_filter(self, dt: float) -> None:
        """G_f is discretised once, for the nominal period (``dt`` at construction or the first
        update's); a period more than 10 % away from it is refused, a smaller jitter is tolerated
        (the filter then lags or leads by the jitter, the adaptation integrates the true dt)."""
        if self._filter is None:
            self._filter = FilterGf(self.cfg.filter, self._dt if self._dt else dt, 12)
            self._filter_started = False
        nominal = self._filter.dt
        if abs(dt - nominal) > 0.1 * nominal:
            raise EstimatorInputError(f"dt = {dt:g} s: the estimator's filter was discretised for "
                                      f"{nominal:g} s (tolerance 10 %)")

    @staticmethod
    def _checked(value, shape, name) -> np.ndarray:
        array = np.asarray(value, dtype=float)
        if array.shape != shape:
            raise EstimatorInputError(f"{name}: expected shape {shape}, got {array.shape}")
        if not np.isfinite(array).all():
            bad = np.argwhere(~np.isfinite(array))[0]
            index = "][".join(str(int(k)) for k in bad)
            raise EstimatorInputError(f"{name}[{index}] = {array[tuple(bad)]}: must be finite")
        return array


# --------------------------------------------------------------------------------------------
# The carried load, adapted online beside theta
# --------------------------------------------------------------------------------------------

LOAD_PARAMETERS = ("mass", "first_moment_x", "first_moment_y", "first_moment_z")


@njit(cache=True)
def load_rls_step(pi, psi, phi, eps, dt, fading, normalisation, sign, inv_sqrt_bound, rate_bound,
                  pi_min, pi_max):
    """Eqs. (16)-(21) for a parameter shared by the three axes, one period, in place.

    The three axes' filtered regressors phi (3, n) and prediction errors eps (3,) (N) act
    together: tau = -sum_i phi_i eps_i / (1 + nu sum_i phi_i^T Psi phi_i), the rate Psi tau
    projected on the box (Eq. 17) and saturated (Eq. 18), Psi's information grows by
    dt sum_i phi_i phi_i^T / (1 + nu s) (one Sherman-Morrison step per axis) and fades by alpha
    unless that would leave Psi <= diag(rho_M) (Eq. 20). Returns (rate bound active, projection
    active); nothing changes when the data make the step non-finite.

    Parameters
    ----------
    pi : ndarray, shape (n,)
        The estimate, updated in place.
    psi : ndarray, shape (n, n)
        Psi_pi, updated in place.
    phi : ndarray, shape (3, n)
        Filtered regressor per axis.
    eps : ndarray, shape (3,)
        Prediction error y_hat - y per axis (N).
    dt : float
        Step (s).
    fading : float
        alpha (1/s).
    normalisation : float
        nu (1).
    sign : float
        +1 (corrected Eq. 21) or -1 (printed).
    inv_sqrt_bound : ndarray, shape (n,)
        1 / sqrt(rho_M) per parameter.
    rate_bound : ndarray, shape (n,)
        The largest rate per parameter (units of pi per s).
    pi_min, pi_max : ndarray, shape (n,)
        The box (units of pi).
    """
    n = pi.shape[0]
    s = 0.0
    for i in range(phi.shape[0]):
        for a in range(n):
            for b in range(n):
                s += phi[i, a] * psi[a, b] * phi[i, b]
    norm = 1.0 + normalisation * s
    tau = np.zeros(n)
    for i in range(phi.shape[0]):
        for a in range(n):
            tau[a] -= sign * phi[i, a] * eps[i] / norm
    raw = psi @ tau
    for a in range(n):
        if not math.isfinite(raw[a]) or not math.isfinite(norm):
            return False, False
    rate, projecting = projected_rate(raw, pi, psi, pi_min, pi_max)
    rate, saturating = saturated_rate(rate, rate_bound)
    for a in range(n):
        pi[a] = min(max(pi[a] + dt * rate[a], pi_min[a]), pi_max[a])
    if not saturating:
        g = dt / norm
        for i in range(phi.shape[0]):
            psi_phi = psi @ phi[i]
            q = 0.0
            for a in range(n):
                q += phi[i, a] * psi_phi[a]
            shrink = g / (1.0 + g * q)
            for a in range(n):
                for b in range(n):
                    psi[a, b] -= shrink * psi_phi[a] * psi_phi[b]
        _symmetrised_fading(psi, fading, dt, inv_sqrt_bound)
    return saturating, projecting


@njit(cache=True)
def _load_regression(state, a_d, b_d, gain, load_force, pi, phi, explained):
    """:meth:`LoadEstimator.explained` in one call: G_f over Y(k)'s 12 channels (row-major),
    phi = -G_f Y, explained = phi pi. Returns False (phi and explained zero) when G_f's state is
    not finite."""
    n = pi.shape[0]
    u = np.empty(state.shape[1])
    for i in range(load_force.shape[0]):
        for j in range(n):
            u[i * n + j] = load_force[i, j]
    _filter_step(state, a_d, b_d, u)
    finite = True
    for i in range(phi.shape[0]):
        total = 0.0
        for j in range(n):
            phi[i, j] = -gain * state[0, i * n + j]
            finite = finite and math.isfinite(phi[i, j])
            total += phi[i, j] * pi[j]
        explained[i] = total
    if not finite:
        phi[:, :] = 0.0
        explained[:] = 0.0
    return finite


class LoadEstimator:
    """The carried load's deviation pi = [dm (kg), dh_x, dh_y, dh_z (kg m)] from the controller's
    model, adapted online on the error of the theta regression (docs/equations.md, "Load
    adaptation").

    The model of Eq. (13) per axis gains the load's leg forces along the plan: y_af = phi_af^T
    theta_i + psi_i^T pi, psi_i = -G_f Y_i(k), with Y(k) (3, 4) the
    :class:`rps3.control.nominal.LoadRegressor` row at sample k (filtered by the same G_f as
    every other channel). Per period the caller

    1. takes :meth:`explained` (psi pi, N per axis) and hands it to
       :meth:`OnlineEstimator.update` as ``y_offset``, so theta adapts on the error the load
       leaves;
    2. calls :meth:`adapt` with that update's prediction errors: pi follows the same error
       (:func:`load_rls_step`), within the box of estimation.yaml ``load_adaptation`` for the
       total load (the model's plus pi).

    Parameters
    ----------
    cfg : EstimationConfig
        estimation.yaml: ``filter``, ``rls`` (fading, normalisation, sign) and ``load_adaptation``.
    dt : float
        Sample period (s).
    model_load_mass : float
        The load the controller's model carries beyond the empty board (kg).
    model_load_first_moment : array_like, shape (3,)
        Its first moment about O_B, board frame (kg m).
    """

    def __init__(self, cfg: EstimationConfig, dt: float, model_load_mass: float,
                 model_load_first_moment):
        la, rls = cfg.load_adaptation, cfg.rls
        self.cfg = cfg
        h = np.asarray(model_load_first_moment, float)
        # the box is for the total load; the model's own load (pi = 0) always lies in it
        self.pi_min = np.minimum(np.concatenate([[-model_load_mass],
                                                 np.asarray(la.first_moment_min) - h]), 0.0)
        self.pi_max = np.maximum(np.concatenate([[la.mass_max - model_load_mass],
                                                 np.asarray(la.first_moment_max) - h]), 0.0)
        self._inv_sqrt_bound = 1.0 / np.sqrt(np.array(la.covariance_bound, float))
        self._rate_bound = np.array(la.rate_bound, float)
        self._constants = (rls.fading_factor, rls.normalisation,
                           1.0 if rls.adaptation_sign == "corrected" else -1.0)
        self._filter = FilterGf(cfg.filter, dt, 3 * len(LOAD_PARAMETERS))
        self.phi = np.zeros((AXES, len(LOAD_PARAMETERS)))
        self._explained = np.zeros(AXES)
        self.flags = np.zeros(2, dtype=np.bool_)        # rate bound active, projection active
        self.reset()

    def reset(self, pi=None) -> None:
        """Restart with the initial covariance; G_f restarts at the next sample.

        Parameters
        ----------
        pi : array_like, shape (4,), optional
            Where to restart (kg, kg m), clipped to the box; None: 0, the model's load (a
            restarted node resumes from its last estimate).
        """
        self.pi = np.zeros(len(LOAD_PARAMETERS)) if pi is None else np.clip(
            np.asarray(pi, float), self.pi_min, self.pi_max)
        self.psi = np.diag(np.array(self.cfg.load_adaptation.initial_covariance, float))
        self._started = False

    def explained(self, load_force) -> np.ndarray:
        """Filter sample k's load regressor and return psi pi (3,) N, the part of y_af the load
        estimate explains (the estimator's own buffer).

        Parameters
        ----------
        load_force : ndarray, shape (3, 4)
            Y(k): leg forces per unit of pi (N/kg, N/(kg m)).
        """
        gf = self._filter
        if not self._started:
            gf.reset(np.ravel(load_force))      # as OnlineEstimator: at rest with the first sample
            self._started = True
        if not _load_regression(gf.state, gf.a_d, gf.b_d, gf.gain, load_force, self.pi, self.phi,
                                self._explained):
            self._started = False               # absurd input overflowed G_f: restart it
        return self._explained

    def adapt(self, eps, dt: float) -> None:
        """Adapt pi on this period's prediction errors eps (3,) N (:attr:`OnlineEstimator.prediction_error_view`).

        Parameters
        ----------
        eps : ndarray, shape (3,)
            y_hat - y per axis (N), with the load's part included.
        dt : float
            The period (s).
        """
        sat, proj = load_rls_step(self.pi, self.psi, self.phi, eps, dt, *self._constants,
                                  self._inv_sqrt_bound, self._rate_bound, self.pi_min, self.pi_max)
        self.flags[0], self.flags[1] = sat, proj

    @property
    def estimate(self) -> np.ndarray:
        """pi (4,): [dm kg, dh_x, dh_y, dh_z kg m] (a copy)."""
        return self.pi.copy()

    def health(self) -> dict:
        """Diagnostics: the estimate per parameter (``load_mass`` kg, ``load_first_moment_*``
        kg m) and whether its rate bound or the box is active."""
        out = {f"load_{name}": float(v) for name, v in zip(LOAD_PARAMETERS, self.pi)}
        out["load_rate_limited"] = bool(self.flags[0])
        out["load_projection_active"] = bool(self.flags[1])
        return out
