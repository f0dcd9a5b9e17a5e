"""Valve flow (Eq. 5), chamber thermodynamics (Eq. 4) and spool of the simulated plant, against physics.

The flow functions are the numba kernels the plant integrates (called from Python here).
"""
import math

import numpy as np
import pytest

from rps3.config.platform import load_platform_config
from rps3.plant import Plant, ValveInputError
from rps3.pneumatics import (balance_pressure, flow_factor, orifice_mass_flow, sonic_flow_constant,
                             spool_opening)

CFG = load_platform_config()
ORI, AIR = CFG.orifice, CFG.air
C_A = sonic_flow_constant(AIR.heat_capacity_ratio, AIR.gas_constant)
T_S = AIR.supply_temperature
AREA = 20e-6


def flow(p_up, p_down, area=AREA, t_up=T_S, t_down=T_S):
    return orifice_mass_flow(p_up, t_up, p_down, t_down, area, ORI.critical_ratio, ORI.laminar_ratio,
                             ORI.discharge_offset, ORI.discharge_slope, C_A)


def test_choked_flow_is_the_textbook_sonic_flow():
    """Below p_r the flow is A C_d p_u sqrt(gamma/(R T)) (2/(gamma+1))^((gamma+1)/(2(gamma-1)))."""
    g, r = AIR.heat_capacity_ratio, AIR.gas_constant
    p_up, p_down = 7e5, 1.013e5
    cd = ORI.discharge_offset - ORI.discharge_slope * p_down / p_up
    textbook = AREA * cd * p_up * math.sqrt(g / (r * T_S)) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1)))
    assert flow(p_up, p_down) == pytest.approx(textbook, rel=1e-12)


@pytest.mark.parametrize("boundary", [ORI.critical_ratio, ORI.laminar_ratio])
def test_flow_is_continuous_at_the_regime_boundaries(boundary):
    """No jump: the printed C_c would jump by a factor of ~470 at lambda (notes, Eq. 5)."""
    p_up = 6e5
    eps = 1e-12
    below, above = flow(p_up, p_up * (boundary - eps)), flow(p_up, p_up * (boundary + eps))
    assert above == pytest.approx(below, rel=1e-8)
    assert flow_factor(boundary - eps, ORI.critical_ratio, ORI.laminar_ratio) == pytest.approx(
        flow_factor(boundary + eps, ORI.critical_ratio, ORI.laminar_ratio), abs=1e-6)


def test_flow_vanishes_at_equal_pressures_and_reverses_beyond():
    p = 5e5
    assert flow(p, p) == 0.0
    forward, backward = flow(p, 0.9 * p), flow(0.9 * p, p)
    assert forward > 0.0 and backward < 0.0
    assert backward == pytest.approx(-forward, rel=1e-12)   # same temperature on both sides


def test_flow_falls_monotonically_as_downstream_pressure_rises():
    ratios = np.linspace(0.0, 1.0, 2001)
    flows = np.array([flow(6e5, 6e5 * r) for r in ratios])
    assert np.all(np.diff(flows) <= 1e-15)
    assert flows[-1] == 0.0


def test_hotter_upstream_air_flows_less():
    """q ~ 1/sqrt(T_u) at the same pressures."""
    cold, hot = flow(6e5, 2e5, t_up=295.0), flow(6e5, 2e5, t_up=4 * 295.0)
    assert hot == pytest.approx(cold / 2.0, rel=1e-12)


def test_balance_pressure_of_two_equal_orifices_is_near_the_papers_08077():
    """A chamber between equal supply and exhaust orifices settles near p_bal = 0.8077 p_s (Eq. 4).

    With the constant-C_d form the balance is 0.806 p_s; the ratio-dependent C_d of Eq. (5)
    (1.099 - 0.1075 P_d/P_u) lowers it to about 0.79 p_s, because the choked exhaust sees the larger
    coefficient.
    """
    p_s, p_0 = AIR.supply_pressure, AIR.atmospheric_pressure
    constant_cd = balance_pressure(p_s, p_0, T_S, ORI.critical_ratio, ORI.laminar_ratio, 1.0, 0.0, C_A)
    assert constant_cd / p_s == pytest.approx(0.8077, abs=0.003)
    with_cd = balance_pressure(p_s, p_0, T_S, ORI.critical_ratio, ORI.laminar_ratio,
                               ORI.discharge_offset, ORI.discharge_slope, C_A)
    assert with_cd / p_s == pytest.approx(0.8077, rel=0.03)


def test_opening_is_zero_in_the_true_dead_zone_and_full_at_both_rails():
    vp = CFG.valve_plant
    for null, dead in zip(vp.null_voltage, vp.dead_zone):
        assert spool_opening(null + 0.99 * dead, null, dead, 0.0, 10.0) == 0.0
        assert spool_opening(null - 0.99 * dead, null, dead, 0.0, 10.0) == 0.0
        assert spool_opening(null + 1.01 * dead, null, dead, 0.0, 10.0) > 0.0
        assert spool_opening(10.0, null, dead, 0.0, 10.0) == 1.0
        assert spool_opening(0.0, null, dead, 0.0, 10.0) == -1.0
        assert spool_opening(10.4, null, dead, 0.0, 10.0) == 1.0   # spool overshoot: no extra area


@pytest.fixture(scope="module")
def plant():
    return Plant(CFG, "50kg", seed=1)


@pytest.mark.parametrize("bad", [10.5, -0.1, float("nan"), float("inf"), -float("inf")])
def test_out_of_range_valve_voltage_is_refused_naming_the_valve_and_the_range(plant, bad):
    u = np.full(3, 5.0)
    u[1] = bad
    before = plant.state.x.copy()
    with pytest.raises(ValveInputError, match=r"valve_voltage\[1\].*0-10 V"):
        plant.step(u)
    assert np.array_equal(plant.state.x, before, equal_nan=True)   # nothing was integrated


def test_valve_voltage_of_the_wrong_shape_is_refused(plant):
    with pytest.raises(ValueError, match="valve_voltage"):
        plant.step([5.0, 5.0])


def _spool_gain(frequency: float) -> float:
    """Amplitude ratio of spool position to a 1 V sine command (1 ms ZOH), after the transient."""
    plant = Plant(CFG, "50kg", seed=0)
    null = np.asarray(CFG.valve_plant.null_voltage)
    times, spool = [], []
    period = 1.0 / frequency
    for k in range(int(round((4 * period + 0.05) / 1e-3))):
        t = plant.time
        plant.step(np.clip(null + np.array([1.0, 0.0, 0.0]) * np.sin(2 * np.pi * frequency * t), 0, 10))
        if plant.time > 0.05:
            times.append(plant.time)
            spool.append(plant.ground_truth().spool_position[0] - null[0])
    t, s = np.asarray(times), np.asarray(spool)
    basis = np.column_stack([np.sin(2 * np.pi * frequency * t), np.cos(2 * np.pi * frequency * t),
                             np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, s, rcond=None)
    return float(np.hypot(coef[0], coef[1]))


def test_spool_follows_slow_commands_and_is_3_db_down_near_100_hz():
    """Second-order spool, f_n = 100 Hz, zeta = 0.7: gain ~1 at 5 Hz and 1/(2 zeta) ~ 0.71 at f_n.

    The command is a 1 kHz zero-order hold, whose fundamental is sinc(f T) = 0.98 at 100 Hz.
    """
    assert _spool_gain(5.0) == pytest.approx(1.0, abs=0.02)
    gain_100 = _spool_gain(100.0)
    assert 0.6 < gain_100 < 0.8


def test_rail_commands_drive_the_spool_to_full_opening(plant):
    plant.reset()
    for _ in range(30):
        plant.step([10.0, 0.0, 10.0])
    truth = plant.ground_truth()
    vp = CFG.valve_plant
    for i, rail in enumerate((10.0, 0.0, 10.0)):
        assert truth.spool_position[i] == pytest.approx(rail, abs=0.05)
        expected = 1.0 if rail > 5 else -1.0
        assert spool_opening(truth.spool_position[i], vp.null_voltage[i], vp.dead_zone[i], 0.0,
                             10.0) == pytest.approx(expected, abs=0.02)


@pytest.mark.parametrize("velocity", [0.004, -0.004, 0.02, 0.3])
def test_lugre_settles_on_the_stribeck_curve_during_steady_sliding(velocity):
    """At constant sliding speed the bristle ODE settles and F = g(v) sign(v) + sigma_2 v, with
    g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2): above F_c at low speed (Stribeck), F_c + viscous fast."""
    from scipy.integrate import solve_ivp

    from rps3.friction import lugre_bristle_rate, lugre_force
    fp = CFG.friction_plant
    fc, fs, fv = fp.coulomb[0], fp.static[0], fp.viscous[0]
    rate = lambda t, z: [lugre_bristle_rate(z[0], velocity, fc, fs, fp.stribeck_velocity,
                                            fp.bristle_stiffness)]
    z = solve_ivp(rate, (0.0, 0.5), [0.0], method="LSODA", rtol=1e-10, atol=1e-14).y[0, -1]
    force = lugre_force(z, rate(0.0, [z])[0], velocity, fp.bristle_stiffness, fp.bristle_damping,
                        fv, fc, fs)
    level = fc + (fs - fc) * math.exp(-(velocity / fp.stribeck_velocity) ** 2)
    assert force == pytest.approx(math.copysign(level, velocity) + fv * velocity, rel=1e-6)
