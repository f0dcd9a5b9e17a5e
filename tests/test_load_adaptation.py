"""The carried load adapted online beside theta (docs/equations.md, "Load adaptation"): the
regressor is the rigid-body model's own change with the load, the law recovers a load from exact
data, and in closed loop it learns an occupant nobody told the controller about."""
from dataclasses import replace

import numpy as np
import pytest

from rps3.config.estimation import load_estimation_config
from rps3.config.platform import LoadConfig
from rps3.estimation import LoadEstimator, OnlineEstimator, regressor

DT = 1e-3


def _compound_plan(seconds=6.0):
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, trajectory_for
    settings = Settings.default()
    return settings, trajectory_for(settings, load_scenario("compound").trajectory, seconds)


def test_the_load_regressor_is_the_rigid_body_models_change_with_the_load():
    """A seated load on the board changes the model's leg forces along the plan by Y(k) pi and its
    home mass matrix by sum_j pi_j M_j, for pi = [m, m c]: the dynamics are linear in (m, m c, I)."""
    from rps3.control.nominal import LoadRegressor, ReferenceDynamics, RigidBodyModel
    from rps3.kinematics import PlatformGeometry
    settings, plan = _compound_plan()
    platform = settings.platform
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    gravity = platform.simulation.gravity
    # a load whose inertia per kg about O_B is diagonal: its centre of mass on the board's normal
    c_z, gyration = 0.28, np.array([0.21, 0.19, 0.14])
    load = LoadConfig(mass=63.0, com_offset=(0.0, 0.0, c_z), radius_of_gyration=tuple(gyration))
    per_kg = np.array([gyration[1] ** 2 + gyration[2] ** 2 + c_z ** 2,
                       gyration[0] ** 2 + gyration[2] ** 2 + c_z ** 2,
                       gyration[0] ** 2 + gyration[1] ** 2])
    board = RigidBodyModel.from_config(platform.board)
    loaded = RigidBodyModel.from_config(platform.board, load)
    rod_mass = platform.cylinder.moving_mass
    with_load = ReferenceDynamics(geom, loaded, gravity, rod_mass, plan)
    without = ReferenceDynamics(geom, board, gravity, rod_mass, plan)
    reg = LoadRegressor(geom, gravity, plan, per_kg)
    pi = np.array([63.0, 0.0, 0.0, 63.0 * c_z])
    change = with_load.force - without.force
    predicted = np.einsum("nij,j->ni", reg.force, pi)
    assert np.abs(change).max() > 100.0                       # the load's weight: hundreds of N
    np.testing.assert_allclose(predicted, change, atol=1e-6 * np.abs(change).max())
    np.testing.assert_allclose(np.einsum("nij,j->ni", reg.force_rate, pi),
                               with_load.force_rate - without.force_rate,
                               atol=1e-6 * np.abs(with_load.force_rate).max())
    np.testing.assert_allclose(np.tensordot(pi, reg.home_mass, 1),
                               with_load.home_mass - without.home_mass, atol=1e-9)


def _synthetic(seconds, pi_true, theta_true, mass=30.0, abar=312.0):
    """Three axes in motion and a load regressor Y(k) (3, 4) of the kind the plan gives: a weight
    per kg and per kg m on each leg plus posture-dependent parts at the motion's frequencies; the
    load pressure Eq. (6) then needs with theta and pi."""
    t = np.arange(int(round(seconds / DT))) * DT
    freq = np.array([0.4, 0.55, 0.7])
    x = 0.01 * (1.0 - np.cos(2 * np.pi * freq * t[:, None]))
    v = 0.01 * 2 * np.pi * freq * np.sin(2 * np.pi * freq * t[:, None])
    a = 0.01 * (2 * np.pi * freq) ** 2 * np.cos(2 * np.pi * freq * t[:, None])
    weight = np.array([[3.3, 0.0, 0.0, 0.0], [3.2, 25.0, -14.0, 0.0], [3.4, -25.0, -14.0, 0.0]])
    tilt = np.stack([np.sin(2 * np.pi * 0.4 * t), np.sin(2 * np.pi * 0.55 * t + 1.0)], axis=1)
    Y = np.broadcast_to(weight, (t.size, 3, 4)).copy()
    Y[:, :, 3] += 9.8 * (tilt @ np.array([[1.0, -0.5, -0.5], [0.0, 0.87, -0.87]]))
    Y[:, :, 0] += a + 0.3 * tilt[:, :1]
    coulomb = load_estimation_config().rls.coulomb_velocity
    friction = np.array([np.sum(regressor(vk, coulomb) * theta_true, axis=1) for vk in v])
    p_load = (mass * a - friction + np.einsum("nij,j->ni", Y, pi_true)) / abar
    return x, v, p_load, Y, mass, abar


def test_an_untold_load_goes_to_the_load_estimate_not_to_theta_3():
    """theta as the identification left it, then a load nobody told the model about: its weight
    is common to theta_3 and the load's columns (only the posture-dependent parts tell them
    apart), but pi moves at kilograms per second where theta_3 is bound to 10 N/s, so the load
    estimate takes most of it and the tilt moments come out right."""
    cfg = load_estimation_config()
    pi_true = np.array([37.0, 1.5, -0.8, 9.0])
    theta_true = np.tile([400.0, 20.0, -60.0], (3, 1))
    x, v, p_load, Y, mass, abar = _synthetic(30.0, pi_true, theta_true)
    est = OnlineEstimator(cfg, np.full(3, mass), abar, theta_true, np.zeros(3))
    load = LoadEstimator(cfg, DT, 0.0, np.zeros(3))
    zero = np.zeros(3)
    for k in range(len(x)):
        est.update(x[k], v[k], p_load[k], zero, zero, DT, load.explained(Y[k]))
        load.adapt(est.prediction_error_view, DT)
    assert load.estimate[0] == pytest.approx(37.0, rel=0.1)
    assert load.estimate[3] == pytest.approx(9.0, rel=0.05)
    assert np.abs(load.estimate[1:3] - pi_true[1:3]).max() < 0.5
    weight = Y[0, :, 0] * 37.0                                # 122-126 N per leg
    assert np.all(np.abs(est.theta_a[:, 2] - theta_true[:, 2]) < 0.15 * weight)
    assert est.health()["prediction_error_rms"].max() < 1.0


def test_the_load_estimate_stays_in_its_box_and_the_models_own_load_is_inside():
    """The box bounds the total load; for a model that already carries 80 kg a deviation below
    -80 kg would be a negative load."""
    cfg = load_estimation_config()
    pi_true = np.array([-150.0, 0.0, 0.0, -30.0])           # far outside: no total load is this light
    theta = np.tile([400.0, 20.0, -60.0], (3, 1))
    x, v, p_load, Y, mass, abar = _synthetic(8.0, pi_true, theta)
    est = OnlineEstimator(cfg, np.full(3, mass), abar, theta, np.zeros(3))
    load = LoadEstimator(cfg, DT, 80.0, np.array([2.0, 0.0, 20.0]))
    assert load.pi_min[0] == -80.0 and load.pi_max[0] == cfg.load_adaptation.mass_max - 80.0
    zero = np.zeros(3)
    for k in range(len(x)):
        est.update(x[k], v[k], p_load[k], zero, zero, DT, load.explained(Y[k]))
        load.adapt(est.prediction_error_view, DT)
        assert np.all(load.pi >= load.pi_min) and np.all(load.pi <= load.pi_max)
    assert load.estimate[0] == pytest.approx(-80.0)         # on the face: an empty board
    assert load.health()["load_projection_active"]


@pytest.mark.slow
def test_arc_told_nothing_learns_the_seat_load_and_tracks_with_it():
    """ARC knows only the empty board; the plant carries 50 kg (centre of mass 0.25 m up). With the
    load adapted it learns the mass and the height of its centre of mass within a quarter and its
    roll and pitch errors fall several-fold against theta alone."""
    from rps3.experiment import run_tracking
    settings, plan = _compound_plan(20.0)
    truth = settings.platform.load("50kg")
    runs = {}
    for who in ("none", "both"):
        estimation = load_estimation_config(overrides={"load_adaptation": {"controllers": who}})
        runs[who] = run_tracking("ARC", replace(settings, estimation=estimation), plan, "50kg", 0)
        assert (runs[who].load is None) == (who == "none")
    learnt = runs["both"].load[-1]
    assert learnt[0] == pytest.approx(truth.mass, rel=0.25)
    assert learnt[3] == pytest.approx(truth.mass * truth.com_offset[2], rel=0.25)
    window = slice(-10000, None)
    rms = {who: np.sqrt(np.mean((r.posture - r.posture_desired)[window] ** 2, axis=0))
           for who, r in runs.items()}
    assert np.all(rms["both"][:2] < rms["none"][:2] / 3.0), rms

