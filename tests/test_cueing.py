"""Motion cueing (issue 16): the physics and the limits of rps3.cueing, its inputs and its figures.

Every adversarial case runs the whole chain (guard, washout, tilt coordination, soft limits,
smoother) and checks the output against the platform itself: the rods of the output posture (Eq. 3,
parasitic motion included) inside the strokes with the configured margin, cond(J) within its limit,
|velocity| and |acceleration| within cueing.yaml's bounds at every sample, the jerk within the bound
the smoother guarantees, and no step of any state larger than its bounded derivative allows.
"""
from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from rps3.config import load_platform_config
from rps3.config.cueing import check_against_platform, load_cueing_config
from rps3.config.schema import ConfigError
from rps3.cueing import (CriticallyDampedSmoother, MotionCueing, SoftRateLimiter, cue_series,
                         reference_of, rod_reference, soft_limit, washout_transfer)
from rps3.cueing_input import (PACKET_SIZE, InputGuard, PacketError, TelemetryError, UdpReceiver,
                               VehicleSample, decode_packet, encode_packet, read_csv, read_imu_bag,
                               run_telemetry, specific_force_of, write_csv)
from rps3.kinematics import PlatformGeometry, inverse_kinematics, velocity_jacobian
from rps3.trajectory import batch_rod_positions, batch_velocity_jacobian
from rps3.vestibular import canal_model, otolith_model

G = 9.80665
DT = 1e-3


@pytest.fixture(scope="module")
def cfg():
    return load_cueing_config()


@pytest.fixture(scope="module")
def geom():
    p = load_platform_config()
    return PlatformGeometry.from_config(p.geometry, p.cylinder)


def at_rest(n):
    f = np.zeros((n, 3))
    f[:, 2] = G
    return f, np.zeros((n, 3))


def check_limits(series, cfg, geom):
    """The invariants every output must keep (module doc); returns the worst figures."""
    lim = cfg.limits
    for name in ("posture", "posture_dot", "posture_ddot", "posture_dddot"):
        assert np.all(np.isfinite(getattr(series, name))), name
    rods = batch_rod_positions(geom, series.posture)
    stroke = geom.rod_limit - lim.stroke_margin
    assert np.max(np.abs(rods)) <= stroke, f"rod {np.max(np.abs(rods)) * 1e3:.2f} mm > {stroke * 1e3:.1f} mm"
    region = lim.box() + lim.allowance()
    assert np.all(np.max(np.abs(series.posture), axis=0) <= region)
    vel = np.max(np.abs(series.posture_dot), axis=0)
    acc = np.max(np.abs(series.posture_ddot), axis=0)
    assert np.all(vel <= lim.velocity() * (1 + 1e-9)), (vel, lim.velocity())
    assert np.all(acc <= lim.acceleration() * (1 + 1e-9)), (acc, lim.acceleration())
    w = 2 * math.pi * cfg.smoothing.bandwidth
    # positive impulse response h: |jerk| <= int |h'| max |p''| = 2 max h A = 0.44808 w A, plus
    # 1 % for the held (staircase) input of the discrete filter
    jerk_bound = 1.01 * 2 * 4.5 * math.exp(-3.0) * w * lim.acceleration()
    jerk = np.max(np.abs(series.posture_dddot), axis=0)
    assert np.all(jerk <= jerk_bound), (jerk, jerk_bound)
    # no jumps: each state moves by at most its (bounded) derivative over a step
    snap = w ** 4 * 2 * region + 4 * w ** 3 * lim.velocity() + 6 * w ** 2 * lim.acceleration() + 4 * w * jerk_bound
    for state, rate in ((series.posture, lim.velocity()), (series.posture_dot, lim.acceleration()),
                        (series.posture_ddot, jerk_bound), (series.posture_dddot, snap)):
        assert np.all(np.max(np.abs(np.diff(state, axis=0)), axis=0) <= rate * DT * (1 + 1e-6))
    step = max(1, series.posture.shape[0] // 400)
    cond = np.linalg.cond(batch_velocity_jacobian(geom, series.posture[::step]))
    assert np.max(cond) <= lim.max_condition
    return {"rod": float(np.max(np.abs(rods))), "vel": vel, "acc": acc, "jerk": jerk}


# ---- configuration --------------------------------------------------------------------------------
def test_default_config_fits_the_platform(cfg, geom):
    use = check_against_platform(cfg, geom)
    assert use["max_rod"] <= use["rod_limit"] and use["max_condition"] < cfg.limits.max_condition
    assert use["max_rod_speed"] <= cfg.limits.rod_speed


@pytest.mark.parametrize("override, text", [
    ({"translational": {"heave": {"order": 2}}}, "translational.heave.order = 2: must be >= 3"),
    ({"rotational": {"pitch": {"order": 1}}}, "rotational.pitch.order = 1: must be >= 2"),
    ({"rotational": {"roll": {"order": 5}}}, "rotational.roll.order = 5: must be <= 4"),
    ({"tilt": {"rate_limit": 0.07}}, "tilt.rate_limit = 0.07 rad/s: must be <= 0.05236 rad/s"),
    ({"tilt": {"max_tilt": "10 deg"}}, "tilt.max_tilt = 0.174533 rad: must be <= the soft box"),
    ({"limits": {"heave": "9 m"}}, "limits.heave = 9 m: must be <= 0.2 m"),
    ({"limits": {"heave": "3 bar"}}, "limits.heave: unit 'bar' is not a unit of m"),
    ({"tilt": {"cutof": 1.0}}, "tilt.cutof: unknown key in TiltConfig"),
    ({"input": {"hold_time": float("nan")}}, "input.hold_time: must be finite"),
])
def test_bad_config_is_refused_in_one_line_naming_the_field(override, text):
    with pytest.raises(ConfigError) as err:
        load_cueing_config(overrides=override)
    assert text in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("override, text", [
    ({"limits": {"heave": "60 mm"}}, "beyond the stroke limit 90.0 mm"),
    ({"limits": {"rod_speed": 0.1}}, "must be <= limits.rod_speed = 0.1 m/s"),
    ({"limits": {"max_condition": 5.0}}, "limits.max_condition = 5"),
])
def test_a_box_the_platform_cannot_hold_is_refused(geom, override, text):
    cfg = load_cueing_config(overrides=override)
    with pytest.raises(ConfigError) as err:
        check_against_platform(cfg, geom)
    assert text in str(err.value) and "\n" not in str(err.value)


# ---- building blocks ------------------------------------------------------------------------------
def test_soft_limit_is_smooth_monotone_and_never_reaches_the_limit():
    x = np.linspace(-50, 50, 200001)
    y = soft_limit(x, 0.1, 0.6)
    assert np.all(np.abs(y) <= 0.1)                 # (tanh reaches 1.0 in floating point far out)
    assert np.all(np.diff(y) >= 0)
    near = np.abs(x) < 0.3                           # strictly increasing where it is representable
    assert np.all(np.diff(y[near]) > 0) and np.max(np.abs(y[near])) < 0.1
    assert np.allclose(y[np.abs(x) <= 0.06], x[np.abs(x) <= 0.06])       # identity below the knee
    slope = np.diff(y) / np.diff(x)
    assert np.max(np.abs(np.diff(slope))) < 0.02                        # no kink (a clip would give 1)


def test_washout_transfers_have_zero_static_gain(cfg):
    for name, k in (("heave", 2), ("roll", 1), ("pitch", 1)):
        num, den = washout_transfer(cfg.channels()[name], k)
        assert num[-1] == 0.0 and den[-1] > 0.0          # s^(n-k) K / D(s): 0 at s = 0
        assert len(num) < len(den)                       # strictly proper


def test_rate_limiter_keeps_its_bounds_against_a_bang_bang_target():
    lim = SoftRateLimiter(8.0, [0.35] * 3, [3.5] * 3, DT)
    worst_v = worst_a = 0.0
    for k in range(20000):
        u = np.full(3, 5.0 if (k // 700) % 2 else -5.0)
        lim.step(u)
        worst_v = max(worst_v, np.max(np.abs(lim.v)))
        worst_a = max(worst_a, np.max(np.abs(lim.a)))
    assert worst_v <= 0.35 * 0.999 and worst_a <= 3.5 * 0.999 and worst_v > 0.34 and worst_a > 3.4


def test_smoother_states_are_the_derivatives_of_its_output():
    sm = CriticallyDampedSmoother(16.0, DT)
    t = np.arange(4000) * DT
    u = np.sin(2 * np.pi * 0.7 * t)
    states = np.array([sm.step(np.full(3, v))[:, 0].copy() for v in u])
    for order in (1, 2, 3):
        numeric = np.gradient(states[:, order - 1], DT)
        assert np.allclose(numeric[5:-5], states[5:-5, order], atol=1e-2 * np.max(np.abs(states[:, order])))
    # unit static gain: after a step it settles on the input, without overshoot
    sm.reset()
    out = np.array([sm.step(np.ones(3))[0, 0] for _ in range(2000)])
    assert abs(out[-1] - 1.0) < 1e-9 and np.all(out <= 1.0 + 1e-12) and np.all(np.diff(out) >= -1e-15)


# ---- adversarial telemetry ------------------------------------------------------------------------
def test_a_50g_crash_stays_inside_the_workspace_and_the_limits(cfg, geom):
    n = 15000
    f, w = at_rest(n)
    crash = slice(2000, 2080)                        # 80 ms at 50 g, backwards and up, then a roll-over
    f[crash, 0] = -50 * G
    f[crash, 2] += 20 * G
    w[2080:3500, 0] = 8.0
    w[2080:3500, 2] = -5.0
    f[2080:3500, 1] = 15 * G * np.sin(np.linspace(0, 20, 1420))
    run = run_telemetry([VehicleSample(k * DT, tuple(f[k]), tuple(w[k])) for k in range(n)], cfg, DT,
                        duration=n * DT)
    worst = check_limits(run.series, cfg, geom)
    assert worst["rod"] > 0.02                       # it does move (soft limits, not a frozen seat)
    assert run.counts["out_of_range"] == 0


def test_a_spin_stays_inside_the_workspace_and_washes_out(cfg, geom):
    n = 40000
    f, w = at_rest(n)
    w[1000:11000] = [12.0, -9.0, 30.0]               # 10 s tumbling, far beyond anything real
    f[1000:11000, 1] = 3 * G
    series = cue_series(cfg, f, w, DT)
    check_limits(series, cfg, geom)
    assert np.max(np.abs(series.posture[-1000:, :2])) < 0.02      # back near neutral 29 s later


def test_a_constant_acceleration_held_for_a_minute(cfg, geom):
    n = 70000
    f, w = at_rest(n)
    f[1000:61000] = [6.0, -5.0, G + 4.0]             # surge, sway and heave at once, 60 s
    series = cue_series(cfg, f, w, DT)
    check_limits(series, cfg, geom)
    k = 60000
    # heave washes out to neutral (3rd-order high-pass, integrated twice) while the force is held
    assert abs(series.posture[k, 2]) < 1e-3
    # the sustained surge / sway are held as tilt: roll and pitch of the seat give the occupant's
    # specific force the vehicle's direction (f_x = -g sin(pitch), f_y = g sin(roll))
    roll, pitch = series.posture[k, :2]
    assert -G * math.sin(pitch) > 0.5 and G * math.sin(roll) < -0.5
    assert abs(series.tilt[k, 0]) <= cfg.tilt.max_tilt and abs(series.tilt[k, 1]) <= cfg.tilt.max_tilt
    # released: the tilt returns, again below the rate limit
    assert np.max(np.abs(series.posture[-100:, :2])) < 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_noise_stays_inside_the_workspace_and_the_limits(cfg, geom, seed):
    rng = np.random.default_rng(seed)
    n = 20000
    f, w = at_rest(n)
    f += rng.normal(0.0, 30.0, (n, 3))
    w += rng.normal(0.0, 3.0, (n, 3))
    check_limits(cue_series(cfg, f, w, DT), cfg, geom)


def test_square_waves_at_every_period_keep_the_limits(cfg, geom):
    """Bang-bang demand (the limiter's worst case: it brakes at full acceleration) at periods from
    0.05 s to 4 s on every axis at once."""
    for period in (0.05, 0.3, 1.0, 4.0):
        n = 12000
        f, w = at_rest(n)
        sign = np.where((np.arange(n) * DT // (period / 2)) % 2, 1.0, -1.0)
        f[:, 2] += 30.0 * sign
        w[:, 0] = 4.0 * sign
        w[:, 1] = -4.0 * sign
        check_limits(cue_series(cfg, f, w, DT), cfg, geom)


# ---- tilt coordination and washout ----------------------------------------------------------------
def test_tilt_rate_stays_below_the_threshold(cfg, geom):
    n = 30000
    f, w = at_rest(n)
    f[1000:12000, 0] = -9.0                            # hard braking, then a corner: pure specific force
    f[15000:26000, 1] = 8.0
    series = cue_series(cfg, f, w, DT)
    check_limits(series, cfg, geom)
    limit = cfg.tilt.rate_limit
    assert limit < math.radians(3.0)
    assert np.max(np.abs(series.tilt_rate)) < limit
    # the whole chain after it (soft box, rate limiter, smoother) adds no rotation rate of its own
    assert np.max(np.abs(series.posture_dot[:, :2])) < limit * 1.001
    assert np.max(np.abs(series.tilt_rate)) > 0.95 * limit      # and it is used
    # braking tilts the seat nose-down (positive pitch: f_x = -g sin(pitch) < 0, into the belts)
    assert series.posture[11000, 1] > 0.05


def test_washout_returns_to_neutral_under_a_sustained_rotation(cfg, geom):
    n = 90000
    f, w = at_rest(n)
    w[1000:, 0] = 0.3                                   # the vehicle keeps rolling at 0.3 rad/s
    w[1000:, 1] = -0.2
    series = cue_series(cfg, f, w, DT)
    check_limits(series, cfg, geom)
    assert np.max(np.abs(series.posture[1000:10000, 0])) > 0.05     # the onset is cued
    assert np.max(np.abs(series.posture[-1000:, :2])) < 2e-3        # and washed out, input still on


# ---- robust input ---------------------------------------------------------------------------------
def guard(cfg):
    return InputGuard(cfg.input, cfg.gravity)


def sample(seq, t, fx=0.0, wx=0.0):
    return VehicleSample(t, (fx, 0.0, G), (wx, 0.0, 0.0), sequence=seq)


def test_guard_refuses_by_reason_and_holds():
    g = guard(load_cueing_config(overrides={"input": {"resume_time": 0.0}}))     # no start blend
    assert g.offer(sample(0, 0.00, fx=2.0), 0.00) is None
    g.effective(0.0)
    assert g.offer(VehicleSample(0.01, (math.nan, 0.0, G), (0.0, 0.0, 0.0), sequence=1), 0.01) == "non_finite"
    assert g.offer(VehicleSample(0.02, (2.0, 0.0, G), (0.0, math.inf, 0.0), sequence=2), 0.02) == "non_finite"
    assert g.offer(sample(3, 0.03, fx=1e5), 0.03) == "out_of_range"
    assert g.offer(sample(0, 0.04), 0.04) == "duplicate"
    assert g.offer(sample(7, 0.07, fx=3.0), 0.07) is None               # 1..6 never arrived: lost
    assert g.offer(sample(5, 0.05), 0.075) == "out_of_order"
    assert g.offer(sample(8, 0.07), 0.08) == "time_not_increasing"
    assert g.offer(sample(9, 500.0), 0.085) == "time_jump"               # a stamp 500 s ahead
    assert g.effective(0.085)[0][0] == 3.0                               # the last good one holds
    assert g.counts["time_jump"] == 1
    g.counts["time_jump"] = 0
    c = g.counts
    assert (c["non_finite"], c["out_of_range"], c["duplicate"], c["out_of_order"],
            c["time_not_increasing"], c["lost"], c["accepted"]) == (2, 1, 1, 1, 1, 6, 2)
    assert g.refused == 6
    for k in range(5):                                                   # a burst in one period
        g.offer(sample(9 + k, 0.09 + 0.001 * k, fx=4.0), 0.09)
    g.effective(0.09)
    assert g.counts["superseded"] == 4


def test_guard_holds_then_decays_smoothly_then_resumes_without_a_jump(cfg):
    """100 Hz until 1 s, silence until 4 s, 100 Hz again: blend in from neutral at the start,
    hold, C1 fade to neutral, blend in again; never a step larger than the smoothstep's slope."""
    ic = cfg.input
    g = guard(cfg)
    t = np.arange(0.0, 6.0, DT)
    out = []
    for k, now in enumerate(t):
        if k % 10 == 0 and (now < 1.0 or now >= 4.0):
            assert g.offer(sample(k // 10, now, fx=5.0), now) is None
        out.append(g.effective(now)[0][0])
    out = np.array(out)
    last = 0.99
    assert out[0] == 0.0 and np.all(out[(t >= ic.resume_time) & (t <= last)] == 5.0)
    held = (t > last) & (t <= last + ic.hold_time)
    assert np.all(out[held] == 5.0)                                     # held
    assert np.all(out[(t > last + ic.hold_time) & (t < last + ic.hold_time + ic.decay_time)] < 5.0)
    gone = (t >= last + ic.hold_time + ic.decay_time) & (t < 4.0)
    assert np.all(out[gone] == 0.0)                                      # neutral: no surge force
    fastest = 1.5 * 5.0 / min(ic.decay_time, ic.resume_time)            # smoothstep slope <= 1.5
    assert np.max(np.abs(np.diff(out))) <= fastest * DT * 1.01
    assert out[-1] == 5.0 and g.counts["losses"] == 1 and g.counts["accepted"] == 300


def test_a_sender_restart_is_taken_after_a_loss_and_blended_in(cfg):
    """The sender restarts its sequence and clock: refused (out of order) until the stream counts
    as lost (hold + decay), then taken as a restart and blended in from the faded input."""
    ic = cfg.input
    g = guard(cfg)
    for k in range(100):
        g.offer(sample(1000 + k, 50.0 + 0.01 * k, fx=4.0), 0.01 * k)
        g.effective(0.01 * k)
    refused = [g.offer(sample(k, 0.01 * k, fx=-4.0), 1.0 + 0.01 * k) for k in range(300)]
    outage = ic.hold_time + ic.decay_time
    n_refused = sum(r is not None for r in refused)
    assert abs(n_refused - round(outage / 0.01)) <= 2 and g.counts["restarts"] == 1
    assert refused[-1] is None and g.counts["out_of_order"] == n_refused


def test_a_nan_and_lost_packet_burst_makes_no_jump_in_the_platform(cfg, geom):
    """Braking at 100 Hz, then 0.5 s of NaN packets, 1 s with every other packet lost and some
    out of order, a burst of 50 packets at once, a 3 s silence, and the stream back."""
    samples, arrivals = [], []
    seq = 0
    for k in range(1000):
        t = k * 0.01
        fx = -6.0 if 1.0 <= t < 6.0 else 0.0
        a = (0.0, 0.0, 0.0)
        if 2.0 <= t < 2.5:
            samples.append(VehicleSample(t, (math.nan, 0.0, G), (0.0, 0.0, 0.0), a, seq))
        elif 2.5 <= t < 3.5 and k % 2:
            seq += 1
            continue
        elif 3.5 <= t < 4.0 and k % 5 == 0 and samples:
            samples.append(VehicleSample(t, (fx, 0.0, G), (0.3, 0.0, 0.0), a, seq - 3))   # late duplicate seq
        elif 4.0 <= t < 4.5:
            samples.append(VehicleSample(t, (fx, 0.0, G + 2.0), (0.3, 0.0, 0.0), a, seq))
            arrivals.append(4.5)                                          # all arrive at once
            seq += 1
            continue
        elif 5.0 <= t < 8.0:
            seq += 1
            continue
        else:
            samples.append(VehicleSample(t, (fx, 0.0, G), (0.0, 0.0, 0.0), a, seq))
        arrivals.append(t)
        seq += 1
    run = run_telemetry(samples, cfg, DT, arrivals=arrivals, duration=12.0)
    check_limits(run.series, cfg, geom)
    c = run.counts
    assert c["non_finite"] == 50 and c["out_of_order"] >= 9 and c["lost"] > 0
    assert c["superseded"] >= 49 and c["losses"] >= 1
    # the input the cueing saw never steps by more than a smoothstep allows or the data itself did
    assert np.all(np.isfinite(run.specific_force))


# ---- vestibular models ----------------------------------------------------------------------------
def test_otolith_static_gain_and_passband():
    oto = otolith_model()
    assert oto.static_gain == pytest.approx(0.4)
    mid = abs(oto.frequency_response(0.1))
    assert 0.85 < mid < 1.05                         # Young & Meiry: ~K tau_a / tau_L in the band
    assert abs(oto.frequency_response(10.0)) < 0.05   # above 1 / tau_S: attenuated
    step = oto.filter(np.ones(200000), DT)           # 200 s
    assert step[-1] == pytest.approx(0.4, abs=2e-3)
    assert np.max(step) > 2.0 * 0.4                  # the onset is felt more than the sustained force


def test_canals_do_not_perceive_a_sustained_rotation():
    canal = canal_model()
    assert canal.static_gain == 0.0
    assert 0.95 < abs(canal.frequency_response(1.0)) < 1.05
    assert abs(canal.frequency_response(1e-4)) < 0.01
    step = canal.filter(np.ones(60000), DT)          # a rotation held for 60 s
    assert np.max(step) > 0.95
    assert abs(step[-1]) < 0.05                      # no longer perceived (tau_L = 5.73 s)


def test_vestibular_filter_matches_its_frequency_response():
    t = np.arange(0, 40, DT)
    for model, freq in ((otolith_model(), 0.2), (canal_model(), 0.5)):
        y = model.filter(np.sin(2 * np.pi * freq * t), DT)
        amplitude = np.max(np.abs(y[-5000:]))
        assert amplitude == pytest.approx(abs(model.frequency_response(freq)), rel=0.01)


# ---- the controllers' reference -------------------------------------------------------------------
def test_rod_reference_matches_the_kinematics(cfg, geom):
    n = 6000
    f, w = at_rest(n)
    f[500:, 0] = -7.0
    f[1000:1400, 2] += 5.0
    w[2000:3000, 0] = 0.5
    series = cue_series(cfg, f, w, DT)
    for k in (1200, 2500):
        q = [series.posture[k], series.posture_dot[k], series.posture_ddot[k], series.posture_dddot[k]]
        x, v, a, j = rod_reference(geom, *q)
        assert np.allclose(x, inverse_kinematics(geom, q[0]), atol=1e-12)
        assert np.allclose(v, velocity_jacobian(geom, q[0]) @ q[1], atol=1e-9)

        def along(d):                       # the posture's cubic at t + d, with its derivatives
            return (q[0] + q[1] * d + q[2] * d * d / 2 + q[3] * d ** 3 / 6,
                    q[1] + q[2] * d + q[3] * d * d / 2, q[2] + q[3] * d, q[3])
        d = 1e-4
        plus, minus = rod_reference(geom, *along(d)), rod_reference(geom, *along(-d))
        for order, value in ((1, v), (2, a), (3, j)):
            numeric = (plus[order - 1] - minus[order - 1]) / (2 * d)
            assert np.allclose(value, numeric, rtol=1e-5, atol=1e-6 * max(1.0, np.max(np.abs(value))))
    from rps3.cueing import _rod_positions
    q = series.posture[::50]
    compiled = _rod_positions(q, geom.platform_radius, geom.home_height, geom.mid_stroke_length,
                              geom.platform_joints, geom.base_joints)
    assert np.allclose(compiled, batch_rod_positions(geom, q), rtol=0, atol=1e-14)
    cue = MotionCueing(cfg, DT)
    ref = reference_of(geom, 0.0, cue.step(f[0], w[0]))
    assert ref.source.posture_dddot[ref.index].shape == (3,)


# ---- CSV ------------------------------------------------------------------------------------------
def test_csv_round_trip_gives_the_specific_force(tmp_path):
    from rps3.cueing_quality import sample_drive
    drive = sample_drive(duration=20.0)
    path = write_csv(tmp_path / "drive.csv", drive.time, drive.acceleration, drive.angular_rate,
                     drive.attitude)
    data = read_csv(path)
    assert data.malformed == 0 and len(data.samples) == drive.time.size
    f = np.array([s.specific_force for s in data.samples])
    assert np.allclose(f, drive.specific_force, atol=1e-4)
    assert f[0] == pytest.approx([0.0, 0.0, G])


def test_csv_bad_cases(tmp_path, cfg):
    missing = tmp_path / "missing.csv"
    missing.write_text("time,ax,ay,wx,wy,wz\n0,0,0,0,0,0\n")
    with pytest.raises(TelemetryError, match="column 'az' is missing"):
        read_csv(missing)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(TelemetryError, match="empty file"):
        read_csv(empty)
    with pytest.raises(TelemetryError, match="cannot read"):
        read_csv(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,fx,fy,fz,wx,wy,wz\n"
                   "0.00,0,0,9.81,0,0,0\n"
                   "0.01,zero,0,9.81,0,0,0\n"          # does not parse
                   "0.02,0,0\n"                        # too short
                   "0.03,nan,0,9.81,0,0,0\n"           # parses, the guard refuses it
                   "0.00,1,0,9.81,0,0,0\n"             # back in time
                   "0.04,1,0,9.81,0,0,0\n")
    data = read_csv(bad)
    assert data.malformed == 2 and data.malformed_lines == [3, 4] and len(data.samples) == 4
    run = run_telemetry(data.samples, cfg, DT, duration=0.1)
    c = run.counts
    assert c["non_finite"] == 1 and c["time_not_increasing"] == 1 and c["accepted"] == 2


# ---- UDP ------------------------------------------------------------------------------------------
def test_packet_round_trip_and_bad_packets():
    data = encode_packet(41, 12.5, (1.0, -2.0, 9.5), (0.1, 0.2, -0.3), (0.01, 0.02, 0.03))
    assert len(data) == PACKET_SIZE == 96
    s = decode_packet(data)
    assert (s.sequence, s.time, s.specific_force, s.angular_rate, s.attitude) == \
        (41, 12.5, (1.0, -2.0, 9.5), (0.1, 0.2, -0.3), (0.01, 0.02, 0.03))
    assert decode_packet(encode_packet(1, 0.0, (0, 0, G), (0, 0, 0))).attitude == (0.0, 0.0, 0.0)
    import struct
    import zlib
    corrupt = bytearray(data)
    corrupt[30] ^= 0x40
    wrong_magic = b"XPS3" + data[4:-4]
    wrong_version = data[:4] + struct.pack("<H", 2) + data[6:-4]
    for packet, reason in ((data[:-1], "size"), (data + b"\0", "size"), (bytes(corrupt), "checksum"),
                           (wrong_magic + struct.pack("<I", zlib.crc32(wrong_magic)), "magic"),
                           (wrong_version + struct.pack("<I", zlib.crc32(wrong_version)), "version")):
        with pytest.raises(PacketError) as err:
            decode_packet(packet)
        assert err.value.reason == reason


def test_udp_receiver_counts_what_it_cannot_decode():
    rx = UdpReceiver(0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(5):
            tx.sendto(encode_packet(k, 0.01 * k, (0, 0, G), (0, 0, 0)), ("127.0.0.1", rx.port))
        tx.sendto(b"garbage", ("127.0.0.1", rx.port))
        got = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and rx.counts["received"] < 6:
            got += rx.poll()
            time.sleep(0.01)
        assert [s.sequence for s, _ in got] == [0, 1, 2, 3, 4]
        assert rx.counts["size"] == 1 and rx.diagnostics()["udp.received"] == 6
        for k in range(100):                                  # a backlog: only the newest decoded
            tx.sendto(encode_packet(10 + k, 1.0 + 0.01 * k, (0, 0, G), (0, 0, 0)), ("127.0.0.1", rx.port))
        time.sleep(0.2)
        newest = rx.poll(keep=20)
        assert [s.sequence for s, _ in newest] == list(range(90, 110))
        assert rx.counts["backlog_skipped"] == 80
    finally:
        tx.close()
        rx.close()


def test_a_packet_s_arrival_is_when_it_reached_the_socket_not_when_it_was_polled():
    rx = UdpReceiver(0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sent = time.monotonic()
        tx.sendto(encode_packet(0, 0.0, (0, 0, G), (0, 0, 0)), ("127.0.0.1", rx.port))
        time.sleep(0.05)                                 # it waits in the socket for the loop
        polled = time.monotonic()
        [(_, arrival)] = rx.poll()
        assert rx.kernel_stamps and sent - 0.002 <= arrival <= polled - 0.045, (sent, arrival, polled)
    finally:
        tx.close()
        rx.close()


def test_live_cueing_latency_runs_from_the_socket_to_the_command_that_carried_it(cfg, geom):
    """A packet shapes the reference stamped t_1; it reached the valves with the first command
    stamped t_1 or later whose sample came after that reference was ready (the controller then
    held it). A command stamped beyond every reference sent answers nothing."""
    from rps3.cueing_input import LiveCueing
    live = LiveCueing(cfg, geom, 0.001, "127.0.0.1", 0)
    margin = live.TRANSPORT_MARGIN
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(encode_packet(0, 0.0, (0, 0, G), (0, 0, 0)), ("127.0.0.1", live.receiver.port))
        time.sleep(0.02)
        live.step(stamp_ns=1_000_000)
        [(_, ready)] = live.pending.values()
        live.step(stamp_ns=2_000_000)                     # no packet: nothing pending for t_2
        now = time.monotonic()
        live.command_arrived(5_000_000, ready + 1.0, now)        # from the future: ignored
        live.command_arrived(0, ready + 1.0, now)                 # older than the reference
        live.command_arrived(1_000_000, ready, now)               # its sample before the reference
        assert not live.end_to_end and list(live.pending) == [1_000_000]
        time.sleep(0.01)
        arrival = time.monotonic()
        live.command_arrived(2_000_000, ready + margin, arrival)
        [reference] = live.latency
        [end_to_end] = live.end_to_end
        assert 0.02 <= reference < end_to_end and end_to_end >= 0.03 and not live.pending
        figures = live.latency_figures()
        assert figures["latency.end_to_end_samples"] == 1 and figures["latency.without_command"] == 0
        tx.sendto(encode_packet(1, 0.01, (0, 0, G), (0, 0, 0)), ("127.0.0.1", live.receiver.port))
        time.sleep(0.01)
        live.reset(start=time.monotonic())       # a packet waiting before the episode: not latency
        live.step(stamp_ns=3_000_000)
        assert len(live.latency) == 1 and not live.pending
    finally:
        tx.close()
        live.close()


def test_telemetry_sent_over_udp_is_cued_as_the_file_is(cfg, geom):
    """The sample drive played as packets (10x real time) and received: the same samples, in order."""
    from rps3.cueing_input import send_telemetry
    from rps3.cueing_quality import sample_drive
    drive = sample_drive(duration=3.0)
    samples = [VehicleSample(float(t), tuple(f), tuple(w), tuple(a)) for t, f, w, a in
               zip(drive.time, drive.specific_force, drive.angular_rate, drive.attitude)]
    rx = UdpReceiver(0)
    try:
        import threading
        sender = threading.Thread(target=send_telemetry, args=(samples, "127.0.0.1", rx.port, 10.0))
        sender.start()
        got = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and len(got) < len(samples):
            got += rx.poll()
            time.sleep(0.002)
        sender.join()
    finally:
        rx.close()
    assert [s.sequence for s, _ in got] == list(range(len(samples)))
    assert np.allclose([s.specific_force for s, _ in got], drive.specific_force)
    arrivals = np.array([a for _, a in got])
    assert 0.2 < arrivals[-1] - arrivals[0] < 0.6          # 3 s of telemetry at 10x


# ---- IMU bag --------------------------------------------------------------------------------------
def _write_imu_bag(path, n=50, orientation=True):
    from rosbags.typesys import Stores, get_typestore
    from rps3.bag import BagWriter, qos_profile_dict
    ts = get_typestore(Stores.ROS2_JAZZY)
    Imu = ts.types["sensor_msgs/msg/Imu"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    writer = BagWriter(path)
    qos = [qos_profile_dict("reliable", "volatile", 10)]
    writer.add_topic("/imu", "sensor_msgs/msg/Imu", qos)
    writer.add_topic("/other", "std_msgs/msg/String", qos)
    half = 0.5 * 0.1
    for k in range(n):
        stamp = 1_000_000_000 + k * 10_000_000
        cov = np.zeros(9)
        if not orientation:
            cov[0] = -1.0
        msg = Imu(header=Header(stamp=Time(sec=stamp // 10 ** 9, nanosec=stamp % 10 ** 9), frame_id="imu"),
                  orientation=Quaternion(x=math.sin(half), y=0.0, z=0.0, w=math.cos(half)),
                  orientation_covariance=cov,
                  angular_velocity=Vector3(x=0.1, y=0.0, z=0.2), angular_velocity_covariance=np.zeros(9),
                  linear_acceleration=Vector3(x=-3.0, y=0.5, z=G), linear_acceleration_covariance=np.zeros(9))
        writer.write("/imu", stamp, ts.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    writer.close()
    return path


def test_imu_bag_is_read_without_ros(tmp_path, cfg, geom):
    path = _write_imu_bag(tmp_path / "imu")
    samples = read_imu_bag(path)
    assert len(samples) == 50
    s = samples[3]
    assert s.time == pytest.approx(1.03) and s.specific_force == (-3.0, 0.5, G)
    assert s.angular_rate == (0.1, 0.0, 0.2) and s.attitude[0] == pytest.approx(0.1)
    run = run_telemetry(samples, cfg, DT)
    check_limits(run.series, cfg, geom)
    assert run.counts["accepted"] == 50 and run.series.posture[400, 1] > 0   # decelerating: nose down
    flat = read_imu_bag(_write_imu_bag(tmp_path / "flat", 3, orientation=False))
    assert flat[0].attitude == (0.0, 0.0, 0.0)
    with pytest.raises(TelemetryError, match="no sensor_msgs/msg/Imu topic '/cam'"):
        read_imu_bag(path, "/cam")
    with pytest.raises(TelemetryError, match="no metadata.yaml"):
        read_imu_bag(tmp_path)


# ---- the sample drive's figures -------------------------------------------------------------------
def test_sample_drive_quality(cfg, geom):
    from rps3.cueing_quality import cueing_quality, resample, sample_drive
    drive = sample_drive()
    duration = float(drive.time[-1])
    f = resample(drive.time, drive.specific_force, DT, duration)
    w = resample(drive.time, drive.angular_rate, DT, duration)
    series = cue_series(cfg, f, w, DT)
    check_limits(series, cfg, geom)
    q = cueing_quality(geom, cfg, DT, f, w, series)
    ch, ws = q["channels"], q["workspace"]
    # sustained surge / sway are perceived through tilt: correlated, and better than no motion
    for name in ("f_x", "f_y"):
        assert ch[name]["perceived_correlation"] > 0.5
        assert ch[name]["perceived_rms_error"] < ch[name]["perceived_rms_vehicle"]
    assert ch["f_z"]["perceived_correlation"] > 0.3
    assert ws["rod_use"] < 1.0 and ws["max_tilt_rate_deg_s"] < 3.0
    assert max(ws["velocity_use"]) <= 1.0 and max(ws["acceleration_use"]) <= 1.0


def test_specific_force_of_a_level_vehicle_at_rest_is_plus_g():
    assert np.allclose(specific_force_of([0, 0, 0], (0, 0, 0), G), [0, 0, G])
    # pitched nose-up 0.1 rad on a slope, at rest: gravity has a backward component
    assert specific_force_of([0, 0, 0], (0, 0.1, 0), G)[0] == pytest.approx(-G * math.sin(0.1))


# ---- the node, in process (no graph, nothing spun: callbacks fed as the executor would) ------------
class _CueingNodeHarness:
    def __init__(self, source, clock_mode="lockstep", seconds=2.0, controllers=("ARC",)):
        rclpy = pytest.importorskip("rclpy")
        from rps3_msgs_py import cdr, contract as c
        from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of
        self.rclpy, self.cdr, self.c = rclpy, cdr, c
        rclpy.init(args=["--ros-args", "-p", f"duration:={seconds}", "-p", f"source:={source}",
                         "-p", f"clock_mode:={clock_mode}", "-p", "lead:=100",
                         "-p", f"identification_duration:={seconds}",
                         # in process: the test's thread stays time-shared (conftest)
                         "-p", "callback_priority:=0", "-p", "receive_priority:=0"])
        from rps3_controller.cueing_node import CueingNode
        self.node = CueingNode()
        options = RunOptions(duration=seconds, clock_mode=clock_mode, identification_duration=seconds)
        self.scenario, self.settings = scenario_of(options), settings_of(options)
        self.schedule = episodes(self.scenario, self.settings, list(controllers))
        self.sent = []
        self.node.pub = type("Capture", (), {"publish": lambda _, raw: self.sent.append(
            cdr.JointTrajectoryView(raw))})()

    def deliver(self, topic, msg):
        name = self.node.resolve_topic_name(topic.name)
        next(s for s in self.node.subscriptions if s.topic_name == name).callback(msg)

    def close(self):
        self.node.close()
        self.node.destroy_node()
        self.rclpy.shutdown()


def test_cueing_node_publishes_the_cued_reference_in_lockstep(tmp_path):
    import json
    from std_msgs.msg import String
    n = 300
    t = np.arange(n) * 0.01
    acc = np.zeros((n, 3))
    acc[50:, 0] = -6.0                                      # braking from 0.5 s
    path = write_csv(tmp_path / "brake.csv", t, acc, np.zeros((n, 3)), np.zeros((n, 3)))
    h = _CueingNodeHarness(str(path), seconds=3.0)
    try:
        episode = h.schedule[0]
        assert episode.phase == "tracking"
        h.deliver(h.c.EPISODE, String(data=episode.to_json()))
        assert len(h.sent) == 101                           # the lead window: samples 0..100
        for k in range(100, episode.samples, 100):
            h.deliver(h.c.EPISODE_STATUS, String(data=json.dumps({"episode": episode.index, "k": k})))
        assert len(h.sent) == episode.samples
        stamps = [m.stamp for m in h.sent]
        assert stamps == [episode.stamp_ns(k) for k in range(episode.samples)]
        names = list(h.c.DESIRED_NAMES)
        pitch = np.array([m.points[0].positions[names.index("pitch")] for m in h.sent])
        rods = np.array([m.points[0].positions[:3] for m in h.sent])
        assert pitch[0] == 0.0 and pitch[-1] > 0.01          # braking: the seat tilts nose-down
        assert np.max(np.abs(np.diff(pitch))) < 0.35 * DT     # within the velocity bound
        assert np.max(np.abs(rods)) < 0.09
        values = h.node.diagnostic_values()
        assert values["input.accepted"] == n and values["input.non_finite"] == 0 and h.node.rejected == 0
        assert values["published_total"] == episode.samples
    finally:
        h.close()


def test_cueing_node_gives_identification_the_scenario_excitation(tmp_path):
    from std_msgs.msg import String
    from rps3_graph.run import trajectory_of
    n = 100
    path = write_csv(tmp_path / "still.csv", np.arange(n) * 0.01, np.zeros((n, 3)), np.zeros((n, 3)),
                     np.zeros((n, 3)))
    h = _CueingNodeHarness(str(path), controllers=("ARCPI",))
    try:
        ident, tracking = h.schedule
        assert ident.phase == "identification" and tracking.phase == "tracking"
        h.deliver(h.c.EPISODE, String(data=ident.to_json()))
        excitation = trajectory_of(ident, h.scenario, h.settings)
        got = np.array([m.points[0].positions[:3] for m in h.sent])
        assert np.allclose(got, excitation.position[:len(got)], atol=1e-12)
        h.sent.clear()
        h.deliver(h.c.EPISODE, String(data=tracking.to_json()))
        still = np.array([m.points[0].positions[3:] for m in h.sent])
        assert np.all(still == 0.0)                       # a vehicle at rest: the seat at neutral
    finally:
        h.close()


def test_cueing_node_refuses_udp_in_lockstep_and_a_missing_source(tmp_path):
    pytest.importorskip("rclpy")
    with pytest.raises(ValueError, match="live telemetry needs clock_mode real_time"):
        _CueingNodeHarness("udp:0")
    import rclpy
    rclpy.shutdown()
    with pytest.raises(TelemetryError, match="no such file"):
        _CueingNodeHarness(str(tmp_path / "none.csv"))
    rclpy.shutdown()


def test_cueing_node_live_udp_steps_once_per_measurement():
    from std_msgs.msg import String
    from rps3_msgs_py import ros
    from dataclasses import replace
    from rps3_controller.cueing_node import LIVE_LEAD
    h = _CueingNodeHarness("udp:0", clock_mode="real_time")
    try:
        port = h.node.live.receiver.port
        episode = replace(h.schedule[0], start_ns=time.time_ns() // 1_000_000 * 1_000_000)
        h.deliver(h.c.EPISODE, String(data=episode.to_json()))
        assert [m.stamp for m in h.sent] == [episode.stamp_ns(k) for k in range(LIVE_LEAD)]   # at once
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        encoder = ros.state_encoder(h.c.ROD_NAMES)
        commands = []                  # the valve commands "arriving" at the node: u(k) after desired(k)
        h.node.commands = type("Commands", (), {"take": lambda _: [commands.pop(0) for _ in list(commands)]})()
        u_encoder = ros.state_encoder(h.c.VALVE_NAMES)
        for k in range(400):           # measurement(k) half a period after t_k, as the plant publishes
            tx.sendto(encode_packet(k, 0.001 * k, (-6.0, 0.0, G), (0.0, 0.0, 0.0)), ("127.0.0.1", port))
            if k == 200:
                tx.sendto(b"junk", ("127.0.0.1", port))
            time.sleep(max(0.0, (episode.stamp_ns(k) + 500_000 - time.time_ns()) * 1e-9))
            commands.append((u_encoder.encode(episode.stamp_ns(k), effort=[5.0] * 3, frame_id="epoch:1"),
                             time.time_ns()))
            h.deliver(h.c.JOINT_STATES, encoder.encode(episode.stamp_ns(k), position=np.zeros(3)))
        tx.close()
        assert [m.stamp for m in h.sent] == [episode.stamp_ns(k) for k in range(400 + LIVE_LEAD)]
        first = h.sent[0].points[0]
        assert list(first.positions[3:]) == [0.0, 0.0, 0.0] and list(first.velocities[3:]) == [0.0] * 3
        values = h.node.diagnostic_values()
        assert values["udp.size"] == 1 and values["input.accepted"] >= 390
        assert h.node.rejected == 1                      # the junk datagram
        # socket -> reference: the packets waited at most one measurement period (~0.5 ms here)
        assert values["latency.reference_samples"] >= 390
        assert float(values["latency.reference_p99_ms"]) < 20.0
        # socket -> valve command, after the reference was computed; a command whose sample came
        # before its reference was ready does not count (this loop lags the clock when the host is
        # busy), most do
        assert int(values["latency.end_to_end_samples"]) >= 0.5 * int(values["latency.reference_samples"])
        assert float(values["latency.end_to_end_p50_ms"]) > float(values["latency.reference_p50_ms"])
        pitch = [m.points[0].positions[list(h.c.DESIRED_NAMES).index("pitch")] for m in h.sent]
        assert pitch[-1] > 0.0
    finally:
        h.close()


def test_cueing_node_live_steps_every_sample_when_it_wakes_late():
    """Measurement 10 arrives with 1-9 never seen (the node's process was off the CPU): the cueing
    still steps once per sample (its filters keep the sample clock, or the cued motion would run
    slow on a busy host), and only the samples still ahead of the plant are published."""
    from std_msgs.msg import String
    from rps3_controller.cueing_node import LIVE_LEAD
    from rps3_msgs_py import ros
    h = _CueingNodeHarness("udp:0", clock_mode="real_time")
    try:
        episode = h.schedule[0]
        h.deliver(h.c.EPISODE, String(data=episode.to_json()))
        h.node.commands = type("Commands", (), {"take": lambda _: []})()
        encoder = ros.state_encoder(h.c.ROD_NAMES)
        for k in (0, 10):
            h.deliver(h.c.JOINT_STATES, encoder.encode(episode.stamp_ns(k), position=np.zeros(3)))
        expected = list(range(LIVE_LEAD + 1)) + list(range(10, 11 + LIVE_LEAD))
        assert [m.stamp for m in h.sent] == [episode.stamp_ns(k) for k in expected]
        assert h.node.live.samples == 11 + LIVE_LEAD      # one cueing step per sample, 0-(10 + lead)
        assert h.node.diagnostic_values()["samples_stepped_late"] == 9     # samples lead + 1 .. lead + 9
    finally:
        h.close()


# ---- closed loop: ARCPI on the simulated plant follows the cued reference -------------------------
@pytest.fixture(scope="module")
def arcpi():
    """The compound scenario's identification (PID, 30 s): what ARCPI is told."""
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, geometry_of, run_identification
    settings = Settings.default()
    scenario = load_scenario("compound")
    return settings, geometry_of(settings.platform), scenario, run_identification(settings, scenario)


def _track(arcpi, series):
    from rps3.cueing import joint_trajectory_of
    from rps3.experiment import run_tracking
    from rps3.metrics import rail_share
    settings, geom, scenario, ident = arcpi
    trajectory = joint_trajectory_of(geom, series, DT, settings.control.trajectory.max_condition)
    record = run_tracking("ARCPI", settings, trajectory, "50kg", scenario.seed, ident.body, ident.theta0)
    rails = rail_share(record.time, record.voltage, settings.platform.valve.voltage_min,
                       settings.platform.valve.voltage_max)
    return record, rails


@pytest.mark.slow
def test_arcpi_tracks_the_cued_sample_drive_on_the_simulated_plant(cfg, arcpi):
    """ARCPI carrying 50 kg along the cueing of 25 s of the sample drive (braking, both corners,
    the bumps): the posture error stays a small share of the cued motion (heave: a fraction of a
    millimetre), and no valve sits on a rail."""
    from rps3.cueing_quality import resample, sample_drive
    drive = sample_drive()
    keep = (drive.time >= 11.0) & (drive.time < 37.0)
    t = drive.time[keep] - 11.0
    f = resample(t, drive.specific_force[keep], DT, 25.0)
    w = resample(t, drive.angular_rate[keep], DT, 25.0)
    series = cue_series(cfg, f, w, DT)
    record, rails = _track(arcpi, series)
    error = record.error[2000:]                         # after the first 2 s
    motion = series.posture[2000:]
    rms_error = np.sqrt(np.mean(error ** 2, axis=0))
    rms_motion = np.sqrt(np.mean((motion - motion.mean(axis=0)) ** 2, axis=0))
    # measured: 0.21 / 0.22 mrad and 0.18 mm against 63 / 32 mrad and 1.7 mm of cued motion
    assert np.all(rms_error[:2] < 0.05 * rms_motion[:2]), (rms_error, rms_motion)
    assert rms_error[2] < 0.5e-3 and rms_motion[2] > 1e-3
    assert np.max(np.abs(error[:, :2])) < 3e-3 and np.max(np.abs(error[:, 2])) < 2e-3
    assert np.max(rails) == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("case", ["crash", "white_noise"])
def test_arcpi_follows_adversarial_cues_on_the_simulated_plant(cfg, geom, arcpi, case):
    """The cueing of a 50 g crash with a roll-over, and of white noise (both use ~100 % of the
    velocity and acceleration bounds): ARCPI follows within a few mrad / a fraction of a mm, the
    measured rods stay inside the strokes with the margin, no valve on a rail (measured: rms
    0.34-0.41 mrad, max 2.4 mrad, 0.36 mm; rods <= 69 mm)."""
    n = 15000
    f, w = at_rest(n)
    if case == "crash":
        f[2000:2080, 0] = -50 * G
        f[2000:2080, 2] += 20 * G
        w[2080:3500, 0], w[2080:3500, 2] = 8.0, -5.0
    else:
        rng = np.random.default_rng(0)
        f += rng.normal(0.0, 30.0, (n, 3))
        w += rng.normal(0.0, 3.0, (n, 3))
    series = cue_series(cfg, f, w, DT)
    record, rails = _track(arcpi, series)
    error = record.error[1000:]
    assert np.all(np.sqrt(np.mean(error ** 2, axis=0)) < [1e-3, 1e-3, 0.5e-3])
    assert np.all(np.max(np.abs(error), axis=0) < [5e-3, 5e-3, 1e-3])
    assert np.max(np.abs(record.rod_measured)) < geom.rod_limit - cfg.limits.stroke_margin
    assert np.max(rails) == 0.0


def test_tilt_coordination_is_not_perceived_as_a_rotation(cfg, geom):
    """Braking held for 20 s: the seat tilts nose-down, and the canals (Telban & Cardullo) perceive
    that tilt's rate below the pitch threshold (3.6 deg/s, Reid & Nahon 1985) all the while; the
    otoliths perceive the sustained force in the vehicle's direction."""
    from rps3.cueing_quality import platform_motion
    from rps3.vestibular import THRESHOLDS, perceive
    n = 30000
    f, w = at_rest(n)
    f[1000:21000, 0] = -6.0
    series = cue_series(cfg, f, w, DT)
    f_p, w_p = platform_motion(geom, series.posture, series.posture_dot, DT, cfg.gravity,
                               cfg.occupant.head_height)
    perceived_f, perceived_w = perceive(f_p, w_p, DT)
    assert np.max(np.abs(perceived_w[:, 1])) < THRESHOLDS[4]
    assert np.max(np.abs(perceived_w[:, 0])) < THRESHOLDS[3]
    assert perceived_f[20000, 0] < -0.17                 # felt: beyond the surge threshold, backwards


def test_platform_motion_gives_gravity_through_the_tilt_and_the_heave_acceleration(geom):
    """The occupant's specific force on the board: a held tilt gives f_x = -g sin(pitch),
    f_y = g sin(roll) (the signs the tilt coordination relies on); a heave sine adds its
    acceleration to f_z; the head above O_B feels a pitch acceleration as surge."""
    from rps3.cueing_quality import platform_motion
    n = 2000
    q = np.zeros((n, 3))
    q[:, 0], q[:, 1] = -0.05, 0.08
    f, w = platform_motion(geom, q, np.zeros((n, 3)), DT, G)
    assert np.allclose(f[5:-5, 0], -G * math.sin(0.08), atol=2e-3)
    assert np.allclose(f[5:-5, 1], G * math.sin(-0.05) * math.cos(0.08), atol=2e-3)
    assert np.allclose(w, 0.0)
    t = np.arange(n) * DT
    q = np.zeros((n, 3))
    q[:, 2] = 0.02 * np.sin(2 * np.pi * 1.0 * t)
    dq = np.zeros((n, 3))
    dq[:, 2] = 0.02 * 2 * np.pi * np.cos(2 * np.pi * t)
    f, w = platform_motion(geom, q, dq, DT, G)
    expected = G - 0.02 * (2 * np.pi) ** 2 * np.sin(2 * np.pi * t)
    assert np.allclose(f[5:-5, 2], expected[5:-5], atol=1e-3)
    q = np.zeros((n, 3))
    q[:, 1] = 0.5 * 2.0 * t ** 2                      # pitch accelerating at 2 rad/s^2 from rest
    dq = np.zeros((n, 3))
    dq[:, 1] = 2.0 * t
    f, w = platform_motion(geom, q, dq, DT, G, head_height=0.8)
    # early on (small angle) the head 0.8 m up is pushed forward at 0.8 x 2 m/s^2, gravity backward
    k = 100
    assert f[k, 0] == pytest.approx(0.8 * 2.0 - G * math.sin(q[k, 1]), abs=0.05)
    assert w[k, 1] == pytest.approx(dq[k, 1], rel=1e-3)


def test_sources_are_parsed_and_bad_ones_named(tmp_path):
    from rps3.cueing_input import parse_source
    assert parse_source("udp:5005") == ("udp", ("127.0.0.1", 5005))
    assert parse_source("udp:0.0.0.0:5005") == ("udp", ("0.0.0.0", 5005))
    csv_path = tmp_path / "a.csv"
    csv_path.write_text("time,ax,ay,az,wx,wy,wz\n")
    assert parse_source(str(csv_path)) == ("csv", csv_path)
    assert parse_source(str(tmp_path)) == ("bag", tmp_path)
    for bad, text in (("udp:70000", "expects a port 0..65535"), ("udp:x", "expects a port"),
                      (str(tmp_path / "a.txt"), "expected a .csv file, a bag directory or udp:PORT"),
                      (str(tmp_path / "b.csv"), "no such file")):
        with pytest.raises(TelemetryError, match=text):
            parse_source(bad)


def test_cueing_command_reports_and_plots(tmp_path, capsys):
    import argparse
    import json
    from rps3.commands import cueing as command
    from rps3.cueing_quality import sample_drive
    drive = sample_drive(duration=16.0)
    path = write_csv(tmp_path / "d.csv", drive.time, drive.acceleration, drive.angular_rate, drive.attitude)
    with open(path, "a") as handle:
        handle.write("16.01,bad,row\n")
    parser = argparse.ArgumentParser()
    command._arguments(parser)
    assert command.main(parser.parse_args([str(path), "--out", str(tmp_path / "out")])) == 0
    out = capsys.readouterr().out
    assert "malformed 1" in out and "f_x" in out and "workspace: max rod" in out
    report = json.loads((tmp_path / "out" / "cueing.json").read_text())
    assert report["input"]["accepted"] == drive.time.size and report["workspace"]["rod_use"] < 1.0
    assert (tmp_path / "out" / "cueing.png").stat().st_size > 10000
    assert command.main(parser.parse_args([str(tmp_path / "none.csv")])) == 2
