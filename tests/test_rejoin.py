"""The model-based controllers follow the rejoin after a hold (issue 5: "resumes ... no jump").

After a hold the rods stand away from the plan; supervisor.RejoinReference blends from where they
stand onto the plan. SMC/ARC/ARCPI evaluate their rigid-body model for that blended reference on
the fly (nominal.OnlineReferenceDynamics, the numba kernel of control/_reference_kernel.py) and use
the precomputed model (ReferenceDynamics) on the plan, so runs without a hold keep their numbers to
the last digit.
"""
from dataclasses import replace

import numpy as np
import pytest

from rps3.config.safety import load_safety_config
from rps3.config.scenario import load_scenario
from rps3.control import _reference_kernel as kernel
from rps3.control.arc import ReferenceModelCache, feedback_body_for, on_plan
from rps3.control.nominal import (OnlineReferenceDynamics, ReferenceDynamics, RigidBodyModel,
                                  joint_space_dynamics)
from rps3.experiment import Settings, geometry_of, run_identification, trajectory_for
from rps3.kinematics import inverse_kinematics, twist_jacobian, velocity_jacobian
from rps3.loop import ControllerStep, EstimatorStep, Identified, SupervisedControllerStep
from rps3.plant import Plant
from rps3.supervisor import RejoinReference

FIELDS = ("force", "force_rate", "mass", "mass_inverse", "static_force", "feedback_mass")


@pytest.fixture(scope="module")
def settings():
    return Settings.default()


@pytest.fixture(scope="module")
def model(settings):
    """A seated 50 kg load (centre of mass 0.25 m above the board: posture-dependent M_e and
    gravity moments), the empty board as feedback body, along 6 s of the compound sine (the
    start ramp ends at 3 s)."""
    platform = settings.platform
    geom = geometry_of(platform)
    body = RigidBodyModel.from_config(platform.board, platform.load("50kg"))
    feedback = feedback_body_for(settings.control, platform)
    traj = trajectory_for(settings, load_scenario("compound").trajectory, 6.0)
    args = (geom, body, platform.simulation.gravity, platform.cylinder.moving_mass)
    return geom, body, feedback, traj, args


def test_kernel_kinematics_and_dynamics_equal_the_numpy_functions(model):
    geom, body, _, _, args = model
    geo = kernel.pack_geometry(geom)
    packed = kernel.pack_body(body, args[2], args[3])
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform([-0.15, -0.15, -0.04], [0.15, 0.15, 0.04])
        qd, qdd = rng.normal(0, 0.5, 3), rng.normal(0, 3.0, 3)
        rods, jac, tj, rot, nz = np.empty(3), np.empty((3, 3)), np.empty((6, 3)), np.empty((3, 3)), np.empty(3)
        kernel.kinematics(geo, q, rods, jac, tj, rot, nz)
        assert np.allclose(rods, inverse_kinematics(geom, q, check=False), rtol=0, atol=1e-13)
        assert np.allclose(jac, velocity_jacobian(geom, q), rtol=0, atol=1e-13)
        assert np.allclose(tj, twist_jacobian(geom, q), rtol=0, atol=1e-13)
        back, ok = kernel.forward_kinematics(geo, rods, np.zeros(3), 1e-12, 50)
        assert ok and np.allclose(back, q, rtol=0, atol=1e-10)
        twist_dot = rng.normal(0, 2.0, 6)
        rod_acc = jac @ qdd
        expected = joint_space_dynamics(geom, body, args[2], q, qd, qdd, twist_dot=twist_dot,
                                        rod_mass=args[3], rod_acceleration=rod_acc)
        mass, force, static = np.empty((3, 3)), np.empty(3), np.empty(3)
        kernel.joint_space_dynamics(packed, rot, jac, tj, nz, qd, twist_dot, rod_acc, mass, force, static)
        for got, want in zip((mass, force, static), expected):
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_on_the_fly_model_equals_the_precomputed_one_on_the_plan(model):
    """Blend off (the plan's own samples): the same numbers as ReferenceDynamics. With splines
    through every sample (stride 1, h = 1 ms) the interpolation error is (omega h)^4/384 ~ 1e-13,
    so values agree to round-off and the Newton tolerance; the rate, a central difference here and
    a spline derivative there, to 1e-5 of its range. The controllers' 20 ms grid is exact to
    about 1e-5 of the signal (ReferenceDynamics' docstring), which bounds the step at the end of
    a rejoin, when the controller switches back to the precomputed model."""
    _, _, feedback, traj, args = model
    exact = ReferenceDynamics(*args, traj, stride=1, feedback_body=feedback)
    coarse = ReferenceDynamics(*args, traj, feedback_body=feedback)
    online = OnlineReferenceDynamics(*args, feedback_body=feedback)
    interior = range(20, len(traj) - 20, 7)        # away from the splines' end conditions
    worst = {name: 0.0 for name in FIELDS}
    worst_coarse = {name: 0.0 for name in FIELDS}
    for k in interior:
        sample = online.evaluate(traj.reference(k))
        for name in FIELDS:
            scale = np.max(np.abs(getattr(exact, name)))
            worst[name] = max(worst[name], np.max(np.abs(getattr(sample, name) - getattr(exact, name)[k])) / scale)
            worst_coarse[name] = max(worst_coarse[name],
                                     np.max(np.abs(getattr(sample, name) - getattr(coarse, name)[k])) / scale)
    for name in FIELDS:
        assert worst[name] < (1e-5 if name == "force_rate" else 1e-8), (name, worst)
        if name != "force_rate":
            assert worst_coarse[name] < 1e-5, (name, worst_coarse)
    assert not np.array_equal(exact.feedback_mass, exact.mass)     # the board is its own body


def test_paper_model_on_the_fly_is_the_constant_diagonal_model(model):
    _, _, feedback, traj, args = model
    plan = ReferenceDynamics(*args, traj, rigid_body=False, feedback_body=feedback)
    online = OnlineReferenceDynamics(*args, rigid_body=False, feedback_body=feedback)
    for k in (0, 1500, 4000):
        sample = online.evaluate(traj.reference(k))
        for name in FIELDS:
            assert np.allclose(getattr(sample, name), getattr(plan, name)[k], rtol=1e-14, atol=1e-12), name


def test_blended_reference_is_off_the_plan_and_gets_its_own_model(model, settings):
    geom, body, feedback, traj, args = model
    cache = ReferenceModelCache(settings.platform, geom, body, True, feedback)
    k = 4000
    plan_ref = traj.reference(k)
    assert on_plan(plan_ref)
    rejoin = RejoinReference(1.0, 0.03)
    rejoin.start(3.8, traj.reference(3800), traj.position[k] + np.array([0.02, -0.015, 0.01]))
    blended = rejoin.apply(plan_ref, 4.0)
    assert not on_plan(blended)
    ff_plan = cache.feedforward(plan_ref)
    assert cache.off_plan_samples == 0
    ff_blend = cache.feedforward(blended)
    assert cache.off_plan_samples == 1
    dyn = cache.for_trajectory(traj)
    for got, want in zip(ff_plan, (dyn.force[k], dyn.force_rate[k], dyn.feedback_mass[k], dyn.mass_inverse[k])):
        assert np.array_equal(got, want)
    # a 20 mm offset of the posture and a different motion: a different force
    assert np.max(np.abs(ff_blend[0] - ff_plan[0])) > 1.0


def test_rods_without_a_posture_fall_back_to_the_plans_model(model, settings):
    """FK that cannot converge (rods no posture reaches) must not stop the control loop."""
    geom, body, feedback, traj, args = model
    cache = ReferenceModelCache(settings.platform, geom, body, True, feedback)
    k = 2000
    plan_ref = traj.reference(k)
    impossible = replace(plan_ref, position=np.array([0.4, -0.4, 0.4]))
    with pytest.raises(ValueError):
        OnlineReferenceDynamics(*args, feedback_body=feedback).evaluate(impossible)
    ff = cache.feedforward(impossible)
    assert cache.fallbacks == 1 and cache.off_plan_samples == 1
    assert np.array_equal(ff[0], cache.for_trajectory(traj).force[k])


# ---- closed loop: ARCPI behind the controller node's safety layer ------------------------------

HOLD = (4.0, 4.5)          # s: valves at null for 0.5 s while the plan moves on (the rods fall behind)
SETTLE = 0.2               # s after the rejoin: ARCPI's position loop (K_x = 45 1/s, tau 22 ms) x 9


@pytest.fixture(scope="module")
def arcpi(settings):
    scenario = load_scenario("compound")
    scenario = scenario.with_options(identification=replace(scenario.identification, duration=12.0,
                                                            settle_time=3.0))
    ident = run_identification(settings, scenario)
    return scenario, Identified(ident.body, ident.theta0)


def _hold_and_resume(settings, scenario, identified, rejoin_after_hold: bool, duration: float = 6.5,
                     hold: bool = True, rods_velocity: bool = False, controller: str = "ARCPI"):
    """ARCPI tracks behind the controller node's safety layer (rps3.loop.SupervisedControllerStep),
    the plant/driver holds null over HOLD (an e-stop, say), and the controller re-initialises and
    resumes with the rejoin blend; ``rejoin_after_hold=False``: the bare ControllerStep, resumed
    on the plan's x_d (what the blend removes). ``hold=False``: no hold, the controller restarts at
    the end of HOLD while the rods move with the plan (a lockstep controller restarted while
    simulated time stood still); ``rods_velocity``: the observer and the blend start at the rods'
    velocity (rps3.velocity.RodHistory, as the controller node), not at rest."""
    c = pytest.importorskip("rps3_msgs_py.contract")
    safety = load_safety_config()
    platform = settings.platform
    dt = platform.simulation.control_period
    traj = trajectory_for(settings, scenario.trajectory, duration)
    n = len(traj)
    episode = c.Episode(0, "tracking", controller, scenario.load, scenario.seed, n, 0)
    core = ControllerStep(controller, settings, traj, identified)
    supervised = SupervisedControllerStep(core, safety)
    estimator = EstimatorStep(controller, settings, traj, identified)
    plant = Plant(platform, scenario.load, seed=scenario.seed)
    measurement = plant.reset(traj.posture[0])
    null = np.full(3, platform.valve.null_voltage)
    estimate = estimator.estimate
    u_previous = None
    k0, k1 = (int(round(t / dt)) for t in HOLD)
    if not hold:
        k0 = k1
    from rps3.velocity import RodHistory, rod_motion_along
    history = RodHistory(int(round(safety.resume.motion_window / dt)), c.CONTROL_PERIOD_NS)
    voltage, rods, followed = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    epochs = np.empty(n, dtype=np.int64)
    for k in range(n):
        stamp = episode.stamp_ns(k)
        history.add(stamp, measurement.rod_position)
        motion = (lambda: rod_motion_along(history, stamp, episode.index_of, traj)) if rods_velocity else None
        if rejoin_after_hold:
            if k == k1 and not hold:         # a new process: a new step object, epochs counting on
                supervised = SupervisedControllerStep(core, safety, initial_epoch=supervised.guard.epoch)
            command = supervised.update(k, measurement, estimate, hold="e-stop" if k0 <= k < k1 else "",
                                        trajectory_time=k * dt, estimate_time=(k - 1) * dt, rod_motion=motion)
            u, reference, epochs[k] = np.array(command.voltages), command.reference, command.decision.epoch
        else:
            reference = None
            u = null.copy() if k0 <= k < k1 else core.update(k, measurement, estimate, first=(k == k1))
        followed[k] = traj.position[k] if reference is None else reference.position
        estimate = estimator.update(k, measurement, u_previous)
        voltage[k], rods[k] = u, measurement.rod_position
        u_previous = u
        if k < n - 1:
            measurement = plant.step(u)
    return {"traj": traj, "u": voltage, "rods": rods, "followed": followed, "k0": k0, "k1": k1,
            "epochs": epochs, "rejoin": int(round(safety.resume.rejoin_time / dt)), "null": null,
            "rails": (platform.valve.voltage_min, platform.valve.voltage_max),
            "off_plan": core.controller.reference_model.off_plan_samples}


@pytest.fixture(scope="module")
def resumes(settings, arcpi):
    scenario, identified = arcpi
    return {mode: _hold_and_resume(settings, scenario, identified, mode) for mode in (True, False)}


def _tracking_before(run):
    """The second before the hold: how ARCPI tracks normally (error to the plan, command band)."""
    k0 = run["k0"]
    window = slice(k0 - 1000, k0)
    error = np.abs(run["rods"][window] - run["traj"].position[window]).max()
    band = np.abs(run["u"][window] - run["null"]).max()
    step = np.abs(np.diff(run["u"][window], axis=0)).max()
    return error, band, step


def test_resume_with_the_rejoin_has_no_jump_and_rejoins_the_plan(resumes):
    run = resumes[True]
    k1, n_rejoin = run["k1"], run["rejoin"]
    error_before, band_before, step_before = _tracking_before(run)
    offset = np.abs(run["rods"][k1] - run["traj"].position[k1]).max()
    assert offset > 10 * error_before          # the hold put the rods far off the plan
    assert run["off_plan"] == n_rejoin         # the model followed the blend, sample by sample
    k0, epochs = run["k0"], run["epochs"]
    assert (run["u"][k0:k1] == run["null"]).all(), "the valves not at null while the plant held"
    assert set(epochs[:k1]) == {epochs[0]} and set(epochs[k1:]) == {epochs[0] + 1}, \
        "not one new epoch at the resume"
    after = slice(k1, k1 + 50)
    lo, hi = run["rails"]
    u = run["u"][after]
    # the resume looks like normal tracking: off the rails, commands and steps of the second before
    assert np.all((u > lo) & (u < hi))
    assert np.abs(u - run["null"]).max() <= 2 * band_before
    assert np.abs(np.diff(run["u"][k1 - 1:k1 + 50], axis=0))[1:].max() <= 1.5 * step_before
    # bounded transient against the reference it follows, within the normal tracking error x 2
    during = slice(k1, k1 + n_rejoin)
    assert np.abs(run["rods"][during] - run["followed"][during]).max() <= 2 * error_before
    # back on the plan within rejoin_time + SETTLE, and staying there
    settled = slice(k1 + n_rejoin + int(SETTLE * 1000), len(run["rods"]))
    assert np.abs(run["rods"][settled] - run["traj"].position[settled]).max() <= 2 * error_before


def test_resume_without_the_rejoin_jumps(resumes):
    """The same hold resumed on the plan's x_d: the offset is a step of the error, which drives the
    valves onto their rails (what the rejoin removes)."""
    run = resumes[False]
    k1 = run["k1"]
    error_before, band_before, _ = _tracking_before(run)
    lo, hi = run["rails"]
    u = run["u"][k1:k1 + 50]
    assert np.any((u <= lo) | (u >= hi))
    assert np.abs(u - run["null"]).max() > 2 * band_before
    assert np.abs(run["rods"][k1] - run["followed"][k1]).max() > 10 * error_before
    assert run["off_plan"] == 0


def test_pid_re_initialised_after_a_hold_starts_as_a_fresh_pid(settings):
    """PID holds an integral (the valve offsets it learnt while tracking); re-initialised after a
    hold it must not carry it into the first command (a jump off null): its first command equals
    that of a PID that never ran, for the same measurement and rejoin reference."""
    scenario = load_scenario("compound")
    traj = trajectory_for(settings, scenario.trajectory, 2.0)
    ran, fresh = (ControllerStep("PID", settings, traj) for _ in range(2))
    plant = Plant(settings.platform, scenario.load, seed=scenario.seed)
    measurement = plant.reset(traj.posture[0])
    k1 = 1000
    for k in range(k1):
        measurement = plant.step(ran.update(k, measurement))
    assert np.abs(ran.pid.integral).max() > 0.01, "the premise: tracking left an integral"
    now = k1 * settings.platform.simulation.control_period
    resume = load_safety_config().resume
    rejoin = RejoinReference(resume.rejoin_time, resume.motion_time)
    rejoin.start(now, traj.reference(k1), measurement.rod_position)
    reference = rejoin.apply(traj.reference(k1), now)
    first = ran.update(k1, measurement, first=True, reference=reference)
    assert np.array_equal(first, fresh.update(k1, measurement, first=True, reference=reference))


# ---- a rejoin while the rods move (lockstep: a controller restarted while time stood still) ----
def _worst_off_plan(run) -> float:
    during = slice(run["k1"], run["k1"] + run["rejoin"])
    return float(np.abs(run["rods"][during] - run["traj"].position[during]).max())


@pytest.fixture(scope="module", params=["ARCPI", "ARC"])
def moving_rejoins(settings, arcpi, request):
    """ARCPI, and ARC as the lockstep graph runs it (it learns its model online: the fast dynamic
    compensators carry more of the load, and a restart that dropped them lost that force)."""
    scenario, identified = arcpi
    return {velocity: _hold_and_resume(settings, scenario, identified, True, hold=False, rods_velocity=velocity,
                                       controller=request.param)
            for velocity in (True, False)}


def test_a_rejoin_while_the_rods_move_starts_at_their_motion_and_keeps_them_near_the_plan(moving_rejoins):
    """No hold: the rods are on the plan and moving when the controller re-initialises (a lockstep
    restart). Started from their velocity and acceleration (rps3.velocity.rod_motion, as the
    controller node does), they stay within the monitor's tracking-error limit plus the tracking
    error they carried into the restart (the blend inherits that error and lets it decay; the
    controller's own lag comes on top of it). The blend started from rest is printed beside it:
    it departs from the moving rods by up to 3 T |v| (RejoinReference, motion_time T)."""
    from rps3.config.safety import load_safety_config
    limit = load_safety_config().monitor.tracking_error_limit
    moving, at_rest = moving_rejoins[True], moving_rejoins[False]
    error_before, _, _ = _tracking_before(moving)
    k1 = moving["k1"]
    speed = np.abs(moving["traj"].velocity[k1]).max()
    assert speed > 0.02, f"the plan moves at only {speed * 1e3:.0f} mm/s at the rejoin: nothing to keep"
    print(f"\nrejoin at {speed * 1e3:.0f} mm/s: rods off the plan during the blend {_worst_off_plan(moving) * 1e3:.2f} mm "
          f"from the rods' motion, {_worst_off_plan(at_rest) * 1e3:.2f} mm from rest "
          f"(tracking before {error_before * 1e3:.2f} mm)")
    assert _worst_off_plan(moving) < limit + error_before


def test_the_blend_starts_at_the_rods_velocity_with_consistent_derivatives(model):
    """x_r(t_r) = x_h, x_r'(t_r) = v_h, x_r''(t_r) = 0; along the blend each derivative is the
    time derivative of the one before (central differences); after rejoin_time, the trajectory."""
    traj = model[3]
    dt, k, rejoin_time = 1e-3, 4000, 0.5
    hold, velocity = traj.position[k] + np.array([0.01, -0.005, 0.0]), np.array([0.05, -0.03, 0.02])
    rejoin = RejoinReference(rejoin_time, 0.1)     # T slow enough for 1 ms central differences
    rejoin.start(k * dt, traj.reference(k), hold, velocity)
    first = rejoin.apply(traj.reference(k), k * dt)
    np.testing.assert_allclose(first.position, hold, atol=1e-15)
    np.testing.assert_allclose(first.velocity, velocity, atol=1e-12)
    np.testing.assert_allclose(first.acceleration, 0.0, atol=1e-9)
    blend = [rejoin.apply(traj.reference(j), j * dt) for j in range(k, k + int(rejoin_time / dt))]
    for lower, higher in (("position", "velocity"), ("velocity", "acceleration"), ("acceleration", "jerk")):
        values = np.array([getattr(r, lower) for r in blend])
        rates = np.array([getattr(r, higher) for r in blend])
        slope = (values[2:] - values[:-2]) / (2 * dt)
        scale = np.abs(rates).max()
        assert np.abs(slope - rates[1:-1]).max() <= 1e-3 * scale + 1e-9, f"d/dt {lower} != {higher}"
    after = rejoin.apply(traj.reference(k + 600), (k + 600) * dt)
    np.testing.assert_array_equal(after.position, traj.position[k + 600])


def test_rod_motion_recovers_velocity_and_acceleration_from_noisy_samples():
    """Rods on a parabola (or at rest) beside a sine plan, sampled with the sensor's quantisation
    (10 um) and noise (3 um): the quadratic through the error over the history's 50 samples gives
    the rods' velocity and acceleration at the newest sample, whatever the plan does."""
    from rps3.velocity import RodHistory, rod_motion
    period, dt, newest = 1_000_000, 1e-3, 199
    rng = np.random.default_rng(3)
    omega, amplitude = np.pi, np.array([0.03, -0.02, 0.01])
    v, a = np.array([0.08, -0.04, 0.0]), np.array([0.3, 0.0, -0.2])
    for moving in (True, False):
        history = RodHistory(50, period)
        for k in range(newest + 1):
            t = k * dt
            truth = 0.01 + (v * t + 0.5 * a * t * t if moving else 0.0)
            history.add(k * period, truth + np.round(rng.normal(0.0, 3e-6, 3) / 1e-5) * 1e-5)
        stamps, rods = history.window_at(newest * period)
        assert len(stamps) == 50 and np.all(np.diff(stamps) == period)
        times = stamps * 1e-9
        t_now = newest * dt
        plan_positions = amplitude * np.sin(omega * times[:, None])
        velocity, acceleration = rod_motion(times - t_now, rods, plan_positions,
                                            amplitude * omega * np.cos(omega * t_now),
                                            -amplitude * omega ** 2 * np.sin(omega * t_now))
        v_true, a_true = (v + a * t_now, a) if moving else (np.zeros(3), np.zeros(3))
        assert np.abs(velocity - v_true).max() < 1e-3          # 1 mm/s
        assert np.abs(acceleration - a_true).max() < 0.03      # 30 mm/s^2: 5 x the noise figure
    assert rod_motion(np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(3), np.zeros(3)) is None
    with pytest.raises(ValueError, match="window"):
        RodHistory(2, period)


def test_rod_motion_from_the_few_samples_after_a_stall_claims_no_more_than_they_tell():
    """A host stall lost the window's older samples (best effort): only the newest few remain.
    With the sensor's noise a quadratic through 3 of them 1 ms apart gave accelerations of
    10-20 m/s^2 (the graph's rejoin then railed two valves). Under 5 ms the rods count as at rest
    (None); under 25 ms a line gives the velocity to a few mm/s and no acceleration of their own
    (the plan's); from 25 ms on the quadratic is back."""
    from rps3.velocity import rod_motion
    rng = np.random.default_rng(5)
    v, a = np.array([0.08, -0.04, 0.0]), np.array([0.3, 0.0, -0.2])
    plan_v, plan_a = np.array([0.05, 0.0, 0.01]), np.array([0.1, -0.1, 0.0])

    def fit(samples):
        times = -np.arange(samples)[::-1] * 1e-3
        truth = v * times[:, None] + 0.5 * a * (times ** 2)[:, None]
        plan = plan_v * times[:, None] + 0.5 * plan_a * (times ** 2)[:, None]
        noisy = truth + np.round(rng.normal(0.0, 3e-6, truth.shape) / 1e-5) * 1e-5
        return rod_motion(times, noisy, plan, plan_v, plan_a)

    for samples in (3, 5):
        assert fit(samples) is None, samples
    for samples in (6, 12, 25):
        velocity, acceleration = fit(samples)
        assert np.abs(velocity - v).max() < 5e-3, (samples, velocity)
        np.testing.assert_array_equal(acceleration, plan_a)
    velocity, acceleration = fit(40)
    assert np.abs(velocity - v).max() < 2e-3 and np.abs(acceleration - a).max() < 0.5


def test_a_rejoin_from_sagging_rods_turns_to_the_plan_within_the_motion_time(model):
    """Rods sagging at null after a hold (0.1 m/s and 5 m/s^2 downwards, the plan at rest): the
    reference starts at their motion, then departs from it by no more than 3 T |e_1| + 3 T^2 |e_2|
    (T = motion_time) beyond the offset it inherited, and reaches the plan at rejoin_time. Carried
    on as a Taylor polynomial for the whole blend, the same sag is a reference ~0.1 m below the
    rods within 0.2 s (0.1 x 0.2 + 5 x 0.2^2 / 2 = 0.12 m)."""
    traj = model[3]
    dt, k, rejoin_time, motion_time = 1e-3, 0, 1.0, 0.02
    at_rest = traj.reference(k)
    assert np.abs(at_rest.velocity).max() < 1e-9 and np.abs(at_rest.acceleration).max() < 1e-6
    offset, velocity, acceleration = np.full(3, -0.002), np.full(3, -0.1), np.full(3, -5.0)
    rejoin = RejoinReference(rejoin_time, motion_time)
    rejoin.start(0.0, at_rest, at_rest.position + offset, velocity, acceleration)
    blend = [rejoin.apply(traj.reference(j), j * dt) for j in range(int(rejoin_time / dt))]
    np.testing.assert_allclose(blend[0].velocity, velocity, atol=1e-12)
    np.testing.assert_allclose(blend[0].acceleration, acceleration, atol=1e-6)
    np.testing.assert_allclose(blend[0].jerk, at_rest.jerk, atol=1e-6)        # the plan's: no step
    off_plan = np.array([r.position - traj.position[j] for j, r in enumerate(blend)])
    bound = np.abs(offset) + 3 * motion_time * np.abs(velocity) + 3 * motion_time ** 2 * np.abs(acceleration)
    assert np.all(np.abs(off_plan) <= bound + 1e-12), f"{np.abs(off_plan).max() * 1e3:.1f} mm off the plan"
    assert np.abs(off_plan).max() > 0.5 * bound.max(), "the reference ignored the rods' motion"
    np.testing.assert_array_equal(rejoin.apply(traj.reference(1000), 1.0).position, traj.position[1000])
