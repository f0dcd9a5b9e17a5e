"""Online estimator (Sec. 3.1, Eqs. 13-21): filter, convergence, sign, bounds, rates, refusals."""
import math

import numpy as np
import pytest
from scipy import signal

from rps3.config.estimation import load_estimation_config
from rps3.estimation import (EstimatorInputError, FilterGf, OnlineEstimator, coulomb_shape,
                             regressor, scaled_max_eigenvalue)

DT = 1e-3
ABAR = 312.0          # N/bar: H_p A_a with Table 1's A_a
MASS = 30.0           # kg per axis (any positive value; the model is linear in it)
TRUE = np.array([400.0, 20.0, -60.0])   # the notes' single-axis check


def _gf_lti(cfg, derivative=0):
    f = cfg.filter
    den = np.polymul([f.time_constant, 1.0], [1.0, 2 * f.damping_ratio * f.natural_frequency,
                                              f.natural_frequency ** 2])
    num = np.zeros(derivative + 1)
    num[0] = f.natural_frequency ** 2
    return signal.lti(num, den)


def _model_data(cfg, theta, duration, components):
    """Rod motion from rest (sum of a (1 - cos w t)) and the p_L that Eq. (6) needs for it."""
    t = np.arange(int(round(duration / DT))) * DT
    x, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for amplitude, frequency in components:
        w = 2 * np.pi * frequency
        x += amplitude * (1 - np.cos(w * t))
        v += amplitude * w * np.sin(w * t)
        a += amplitude * w * w * np.cos(w * t)
    phi = regressor(v, cfg.rls.coulomb_velocity)
    p_load = (MASS * a - phi @ theta) / ABAR
    return x, v, p_load


def _run(cfg, theta0, x, v, p_load, axes=1):
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile(theta0, (3, 1)), np.zeros(3))
    zero = np.zeros(3)
    for k in range(len(x)):
        est.update(np.full(3, x[k]), np.full(3, v[k]), np.full(3, p_load[k]), zero, zero, DT)
    return est


# ---- G_f (Eq. 14) --------------------------------------------------------------------------------

def test_filter_step_responses_match_continuous_gf_and_its_derivatives():
    """ZOH is exact for a step: G_f, s G_f and s^2 G_f equal scipy's continuous responses."""
    cfg = load_estimation_config()
    gf = FilterGf(cfg.filter, DT, 1)
    n = 3000
    out = np.empty((n, 3))
    for k in range(n):
        gf.step([1.0])
        out[k] = gf.filtered[0], gf.first_derivative[0], gf.second_derivative[0]
    times = (np.arange(n) + 1) * DT
    for derivative in range(3):
        _, expected = signal.step(_gf_lti(cfg, derivative), T=np.concatenate([[0.0], times]))
        scale = np.max(np.abs(expected))
        np.testing.assert_allclose(out[:, derivative], expected[1:], atol=1e-9 * scale)


@pytest.mark.parametrize("frequency", [0.5, 8.0, 25.0])
def test_filter_frequency_response_matches_eq14(frequency):
    """Gain and phase of the sampled filter against G_f(j w); a ZOH adds half a sample of lag."""
    cfg = load_estimation_config()
    gf = FilterGf(cfg.filter, DT, 1)
    w = 2 * np.pi * frequency
    n = int(12.0 / DT)
    times = np.arange(n) * DT
    out = np.empty(n)
    for k in range(n):
        gf.step([np.sin(w * times[k])])
        out[k] = gf.filtered[0]
    tail = times >= 8.0    # tau_f = 1 s: the transient has decayed below 2e-2 %
    t_out = times[tail] + DT   # the state after step k belongs to t_k + dt
    basis = np.column_stack([np.sin(w * t_out), np.cos(w * t_out)])
    (s_coef, c_coef), *_ = np.linalg.lstsq(basis, out[tail], rcond=None)
    _, response = signal.freqresp(_gf_lti(cfg), [w])
    expected_gain = abs(response[0])
    expected_phase = np.angle(response[0]) - 0.5 * w * DT
    assert math.hypot(s_coef, c_coef) == pytest.approx(expected_gain, rel=2e-3)
    assert math.atan2(c_coef, s_coef) == pytest.approx(expected_phase, abs=2e-3)


def test_filter_reset_is_a_steady_state():
    cfg = load_estimation_config()
    gf = FilterGf(cfg.filter, DT, 2)
    gf.reset([3.0, -0.2])
    for _ in range(500):
        gf.step([3.0, -0.2])
    np.testing.assert_allclose(gf.filtered, [3.0, -0.2], rtol=1e-12)
    np.testing.assert_allclose(gf.first_derivative, 0.0, atol=1e-10)
    np.testing.assert_allclose(gf.second_derivative, 0.0, atol=1e-9)


# ---- model pieces --------------------------------------------------------------------------------

def test_regressor_makes_friction_oppose_motion():
    """Eq. (9) as corrected: with b, A_f > 0 the friction part of phi^T theta opposes x_dot."""
    cfg = load_estimation_config()
    velocity = np.array([0.2, -0.05, 1e-4])
    phi = regressor(velocity, cfg.rls.coulomb_velocity)
    friction = phi @ np.array([400.0, 20.0, 0.0])
    assert np.all(np.sign(friction) == -np.sign(velocity))
    assert np.all(phi[:, 2] == 1.0)
    assert coulomb_shape(1.0, cfg.rls.coulomb_velocity) == pytest.approx(1.0)


# ---- convergence and the sign of Eq. (21) ----------------------------------------------------

EXCITATION = [(0.05, 0.5), (0.02, 2.0)]   # m, Hz: two tones keep x_dot and S_f(x_dot) apart


def test_corrected_sign_converges_to_true_parameters():
    """Notes' single-axis check (Psi0 = 100 I, alpha = nu = 0.1), exact model data, no rate bound.

    G_f (tau_f = 1 s) shrinks the viscous regressor to about the position amplitude, so b needs
    about a minute of excitation to come within a few percent from Sec. 3.4's 100.
    """
    cfg = load_estimation_config(overrides={"rls": {"rate_bound": [1e6] * 3}})
    est = _run(cfg, [100.0, 20.0, 10.0], *_model_data(cfg, TRUE, 60.0, EXCITATION))
    b, coulomb, load = est.theta_a[0]
    assert b == pytest.approx(400.0, rel=0.05)
    assert coulomb == pytest.approx(20.0, abs=5.0)
    assert load == pytest.approx(-60.0, abs=1.0)
    assert est.health()["prediction_error_rms"][0] < 0.5


def test_printed_sign_diverges():
    """With tau = +phi eps / (...) as printed, the estimates run away to the bounds of B_theta."""
    cfg = load_estimation_config(overrides={"rls": {"rate_bound": [1e6] * 3,
                                                    "adaptation_sign": "printed"}})
    est = _run(cfg, [100.0, 20.0, 10.0], *_model_data(cfg, TRUE, 20.0, EXCITATION))
    theta = est.theta_a[0]
    assert theta[2] == cfg.bounds.load_max        # the static share ran to the far bound
    assert abs(theta[0] - 400.0) > 400.0
    assert est.health()["prediction_error_rms"][0] > 100.0


def test_at_rest_only_the_static_share_is_learnt():
    """At rest y_af = -Abar p_L and phi_af = [0, 0, 1]: theta_3 -> -Abar p_L, b and A_f stay."""
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3))
    p_load = np.array([0.3, 0.2, 0.25])        # bar; theta_3 = -94, -62, -78 N
    zero = np.zeros(3)
    for _ in range(int(15.0 / DT)):            # 10 N/s rate bound: 104 N needs ~10 s
        est.update(np.array([0.01, -0.02, 0.0]), zero, p_load, zero, zero, DT)
    np.testing.assert_allclose(est.theta_a[:, 2], -ABAR * p_load, atol=0.5)
    np.testing.assert_allclose(est.theta_a[:, :2], [[100.0, 20.0]] * 3, atol=1e-9)
    assert np.all(est.health()["excitation"] < 1e-6)


def test_theta_b_learns_the_unmodelled_flow():
    """p_L_dot = q_L + F_p + theta_b (Eq. 6) with constant theta_b.

    With phi_b = 1, Eq. (20) settles at Psi_b = alpha / (1 - nu alpha) ~ 0.1, so the last part of
    the error decays with about 1/alpha = 10 s (Table 1's fading factor).
    """
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3))
    true_b = np.array([3.0, -2.0, 0.5])
    p_load = np.array([0.5, 0.5, 0.5])
    zero = np.zeros(3)
    for k in range(int(30.0 / DT)):
        flow = 4.0 * np.sin(2 * np.pi * 1.3 * k * DT) * np.ones(3)
        est.update(zero, zero, p_load, flow, -0.5 * flow, DT)
        p_load = p_load + DT * (flow - 0.5 * flow + true_b)
    np.testing.assert_allclose(est.theta_b, true_b, rtol=0.02)


# ---- bounds, rates, covariance: adversarial data ---------------------------------------------

def _assert_invariants(est, cfg, theta_before, theta_b_before, dt):
    lo, hi = np.array(cfg.bounds.theta_min), np.array(cfg.bounds.theta_max)
    theta = est.theta_a
    assert np.all(theta >= lo) and np.all(theta <= hi)
    assert np.all(est.theta_b >= cfg.bounds.pressure_min)
    assert np.all(est.theta_b <= cfg.bounds.pressure_max)
    rate = (theta - theta_before) / dt / np.array(cfg.rls.rate_bound)
    assert np.all(np.linalg.norm(rate, axis=1) <= 1.0 + 1e-9)            # Eq. (18)
    assert np.all(np.abs(est.theta_b - theta_b_before) / dt <= cfg.rls.pressure_rate_bound * (1 + 1e-9))
    inv_sqrt = 1.0 / np.sqrt(np.array(cfg.rls.covariance_bound))
    for psi in est.psi:
        np.testing.assert_array_equal(psi, psi.T)
        assert np.linalg.eigvalsh(psi)[0] > 0.0
        assert scaled_max_eigenvalue(psi, inv_sqrt) <= 1.0 + 1e-9        # Psi <= diag(rho_M)
        assert np.all(np.diag(psi) <= np.array(cfg.rls.covariance_bound) * (1 + 1e-9))
    assert np.all(est.psi_b[:, 0, 0] > 0.0)
    assert np.all(est.psi_b[:, 0, 0] <= cfg.rls.pressure_covariance_bound * (1 + 1e-9))


@pytest.mark.parametrize("seed", range(12))
def test_estimates_stay_in_bounds_under_adversarial_input(seed):
    """Garbage of any size and sign, with jumps: theta never leaves B_theta, the rate bound holds,
    Psi stays symmetric positive definite and below diag(rho_M) (Theorem 1, Eqs. 16-20)."""
    cfg = load_estimation_config()
    rng = np.random.default_rng(seed)
    lo, hi = np.array(cfg.bounds.theta_min), np.array(cfg.bounds.theta_max)
    theta0 = lo + rng.uniform(0, 1, (3, 3)) * (hi - lo)
    theta0[0] = lo                                      # start one axis in a corner of the box
    est = OnlineEstimator(cfg, rng.uniform(5, 200, 3), ABAR, theta0, rng.uniform(-20, 20, 3))
    scale = 10.0 ** rng.uniform(-3, 6, 5)
    for k in range(600):
        if k % 50 == 0:
            scale = 10.0 ** rng.uniform(-3, 6, 5)       # step change of the garbage's size
        fields = [scale[j] * rng.standard_normal(3) for j in range(5)]
        if k % 97 == 0:
            fields = [np.sign(f) * 1e12 for f in fields]
        before, before_b = est.theta_a, est.theta_b
        est.update(*fields, DT)
        _assert_invariants(est, cfg, before, before_b, DT)


def test_rate_bound_saturates_and_freezes_the_covariance():
    """A large constant model error: theta_3 moves at exactly theta_M (Eq. 18), Psi does not move
    while saturated (Eq. 20 as in the notes)."""
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3))
    zero = np.zeros(3)
    p_load = np.full(3, 3.0)                           # theta_3 should be -936 N: far away
    est.update(zero, zero, p_load, zero, zero, DT)
    psi = est.psi.copy()
    steps = 2000
    before = est.theta_a
    for _ in range(steps):
        est.update(zero, zero, p_load, zero, zero, DT)
    moved = before[:, 2] - est.theta_a[:, 2]
    np.testing.assert_allclose(moved, cfg.rls.rate_bound[2] * steps * DT, rtol=1e-9)
    assert np.all(est.health()["rate_limited"])
    np.testing.assert_array_equal(est.psi, psi)


def test_covariance_grows_to_its_bound_and_stops_without_excitation():
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([400.0, 20.0, -60.0], (3, 1)),
                          np.zeros(3))
    zero = np.zeros(3)
    p_load = np.full(3, 60.0 / ABAR)                 # consistent at rest: no rate saturation
    for _ in range(int(40.0 / DT)):                  # alpha = 0.1: e^4 growth if unbounded
        est.update(zero, zero, p_load, zero, zero, DT)
    health = est.health()
    assert np.all(health["covariance_bound_ratio"] <= 1.0 + 1e-12)
    assert np.all(health["covariance_bound_ratio"] > 0.99)    # it reached the bound
    assert np.all(health["covariance_bounded"])


def test_projection_holds_a_parameter_on_its_face_and_lets_the_others_adapt():
    """True A_f = 250 N lies outside B_theta (max 150): A_f sits on 150, theta_3 still converges."""
    cfg = load_estimation_config(overrides={"rls": {"rate_bound": [1e6] * 3}})
    truth = np.array([400.0, 250.0, -60.0])
    est = _run(cfg, [400.0, 140.0, 0.0], *_model_data(cfg, truth, 20.0, EXCITATION))
    assert est.theta_a[0, 1] == cfg.bounds.coulomb_max
    assert est.theta_a[0, 2] == pytest.approx(-60.0, abs=5.0)


# ---- refusals ------------------------------------------------------------------------------------

@pytest.mark.parametrize("field", ["x", "xdot_hat", "p_L", "q_L", "F_p"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_naming_the_field(field, bad):
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3))
    inputs = {name: np.zeros(3) for name in ("x", "xdot_hat", "p_L", "q_L", "F_p")}
    inputs[field][1] = bad
    before = est.theta_a
    with pytest.raises(EstimatorInputError, match=rf"{field}\[1\]"):
        est.update(**inputs, dt=DT)
    assert isinstance(EstimatorInputError("x"), ValueError)
    np.testing.assert_array_equal(est.theta_a, before)


def test_bad_construction_is_refused():
    cfg = load_estimation_config()
    good = np.tile([100.0, 20.0, 10.0], (3, 1))
    outside = good.copy()
    outside[1, 0] = 1e5
    with pytest.raises(ValueError, match=r"theta0\[1\]\[0\] \(b\).*B_theta"):
        OnlineEstimator(cfg, np.full(3, MASS), ABAR, outside, np.zeros(3))
    with pytest.raises(ValueError, match=r"theta_b0\[2\]"):
        OnlineEstimator(cfg, np.full(3, MASS), ABAR, good, [0.0, 0.0, 1e3])
    with pytest.raises(ValueError, match=r"equivalent_mass\[0\]"):
        OnlineEstimator(cfg, [0.0, 1.0, 1.0], ABAR, good, np.zeros(3))
    with pytest.raises(ValueError, match=r"x: expected shape"):
        OnlineEstimator(cfg, np.full(3, MASS), ABAR, good, np.zeros(3)).update(
            np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), DT)


def test_reset_and_set_equivalent_mass():
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3))
    zero = np.zeros(3)
    for _ in range(100):
        est.update(zero, zero, np.ones(3), zero, zero, DT)
    new = np.tile([300.0, 15.0, -80.0], (3, 1))
    est.reset(new, np.ones(3))
    np.testing.assert_array_equal(est.theta_a, new)
    np.testing.assert_array_equal(est.theta_b, np.ones(3))
    np.testing.assert_array_equal(est.psi[0], np.diag(cfg.rls.initial_covariance))
    est.set_equivalent_mass([10.0, 20.0, 30.0])
    np.testing.assert_array_equal(est.mass, [10.0, 20.0, 30.0])


# ---- the validated fast path (graph nodes, issue 4) ---------------------------------------------

def _exciting_inputs(cfg, samples, scale=1.0):
    """Per-sample (x, xdot_hat, p_L, q_L, F_p): the model's data plus sensor-like noise, so
    the regressor excites every parameter and the bounds and rate limit come into play."""
    x, v, p_load = _model_data(cfg, TRUE, samples * DT, [(0.01, 0.7), (0.004, 3.1)])
    rng = np.random.default_rng(5)
    legs = np.array([1.0, -0.7, 0.4])
    for k in range(samples):
        yield (x[k] * legs, v[k] * legs + rng.normal(0, 1e-3, 3), scale * p_load[k] * legs,
               rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3))


@pytest.mark.parametrize("start, scale", [("inside", 1.0), ("near the lower bounds", -40.0),
                                          ("near the upper bounds", 40.0)])
def test_the_validated_path_computes_what_update_computes_to_the_last_bit(start, scale):
    cfg = load_estimation_config()
    lo, hi = np.array(cfg.bounds.theta_min), np.array(cfg.bounds.theta_max)
    theta0 = {"inside": np.array([100.0, 20.0, 10.0]), "near the lower bounds": lo + 1e-3 * (hi - lo),
              "near the upper bounds": hi - 1e-3 * (hi - lo)}[start]
    make = lambda: OnlineEstimator(cfg, np.array([20.0, 30.0, 45.0]), ABAR, np.tile(theta0, (3, 1)),
                                   np.zeros(3), dt=DT)
    checked, validated = make(), make()
    active = np.zeros(3, dtype=int)          # samples with the rate bound, projection, Psi bound on
    for inputs in _exciting_inputs(cfg, 3000, scale):
        checked.update(*inputs, DT)
        validated.update_validated(*inputs, DT)
        active += checked._flags[:3].any(axis=1)
    for attr in ("theta", "theta_b_state", "psi", "psi_b", "_information", "_mean_sq_eps",
                 "_mean_sq_eps_b", "_flags"):
        assert getattr(checked, attr).tobytes() == getattr(validated, attr).tobytes(), attr
    assert validated.updates == checked.updates == 3000
    if start != "inside":                    # every branch of the adaptation law was taken
        assert (active > 0).all(), active


@pytest.mark.parametrize("field", ["x", "xdot_hat", "p_L", "q_L", "F_p"])
def test_the_validated_path_still_refuses_bad_input_naming_the_field(field):
    cfg = load_estimation_config()
    est = OnlineEstimator(cfg, np.full(3, MASS), ABAR, np.tile([100.0, 20.0, 10.0], (3, 1)),
                          np.zeros(3), dt=DT)
    names = ("x", "xdot_hat", "p_L", "q_L", "F_p")
    for _ in range(3):                      # past the first sample, which always takes update
        est.update_validated(*(np.zeros(3) for _ in names), DT)
    before = (est.theta.copy(), est.psi.copy(), est.updates)
    for bad in (math.nan, math.inf):
        inputs = {name: np.zeros(3) for name in names}
        inputs[field][2] = bad
        with pytest.raises(EstimatorInputError, match=rf"{field}\[2\]"):
            est.update_validated(*inputs.values(), DT)
    inputs = {name: np.zeros(3) for name in names}
    inputs[field] = np.zeros(2)
    with pytest.raises(EstimatorInputError, match=rf"{field}: expected shape"):
        est.update_validated(*inputs.values(), DT)
    with pytest.raises(EstimatorInputError, match="dt"):
        est.update_validated(*(np.zeros(3) for _ in names), 2 * DT)
    np.testing.assert_array_equal(est.theta, before[0])
    np.testing.assert_array_equal(est.psi, before[1])
    assert est.updates == before[2]


def test_the_scaled_eigenvalue_of_a_one_by_one_covariance_is_its_scaled_entry():
    for value, bound in ((0.1, 10.0), (3e-7, 2.5), (123.0, 1e-3)):
        inv = np.array([1.0 / math.sqrt(bound)])
        assert scaled_max_eigenvalue(np.array([[value]]), inv) == np.linalg.eigvalsh(
            np.array([[value * inv[0] * inv[0]]]))[-1]
    with pytest.raises(Exception):
        scaled_max_eigenvalue(np.array([[math.nan]]), np.array([1.0]))
