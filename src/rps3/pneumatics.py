"""Pneumatics of the simulated plant: valve mass flow (Eq. 5), chamber thermodynamics (Eq. 4), spool.

Every function here is a scalar ``numba.njit`` kernel: the plant's RK4 loop calls them ~10^5 times a
second, and plain NumPy on scalars is two orders of magnitude too slow (docs/equations.md,
"Simulation cost"). They are ordinary callables from Python too, which is how the tests exercise
them.

Departures from the print (docs/equations.md, Eqs. 4 and 5):

* Eq. (5)'s laminar factor C_c is replaced by the ISO 6358 / Simscape form
  ``C_c = (1 - r)/(1 - lambda) * sqrt(1 - ((lambda - p_r)/(1 - p_r))^2)``, so that the flow is
  continuous at ``r = lambda`` and vanishes at ``r = P_d/P_u = 1``;
* the flow is bidirectional: when the chamber is above the supply (or below the atmosphere) the air
  flows back, with the upstream side's pressure and temperature;
* Eq. (4) is used with the chamber's own temperature ``T = p V / (m R)`` carried by the state
  (pressure and mass), not the polytropic shortcut ``T_s (p / p_bal)^((gamma-1)/gamma)``: the
  energy balance with heat exchange ``Q = h S (T_s - T)`` is the physics that shortcut stands for;
  chamber b uses ``V_b = V_0 + A_b (L/2 - x)`` and ``S_hb = 2 A_b + pi D (L/2 - x)``;
* the valve's spool is a second-order system (the paper neglects it; it matters:
  docs/equations.md, Eq. 5).
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def sonic_flow_constant(gamma: float, gas_constant: float) -> float:
    """Eq. (5) C_a = sqrt(gamma/R (2/(gamma+1))^((gamma+1)/(gamma-1))) (choked-flow constant).

    Parameters
    ----------
    gamma : float
        Heat capacity ratio gamma_a (1).
    gas_constant : float
        R (J/(kg K)).

    Returns
    -------
    float
        C_a in sqrt(K) s/m (so that C_a A p_u / sqrt(T_u) is in kg/s).
    """
    return math.sqrt(gamma / gas_constant * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (gamma - 1.0)))


@njit(cache=True, error_model="numpy")
def discharge_coefficient(ratio: float, offset: float, slope: float) -> float:
    """Eq. (5) C_d = 1.099 - 0.1075 P_d/P_u (config ``orifice.discharge_offset/slope``).

    Parameters
    ----------
    ratio : float
        P_d/P_u (1).
    offset, slope : float
        The constants of the linear law (1).

    Returns
    -------
    float
        C_d (1).
    """
    return offset - slope * ratio


@njit(cache=True, error_model="numpy")
def flow_factor(ratio: float, critical_ratio: float, laminar_ratio: float) -> float:
    """The regime factor of Eq. (5): 1 (choked), C_b (subsonic) or the corrected C_c (laminar).

    Continuous at p_r and at lambda, zero at 1 (docs/equations.md, Eq. 5).

    Parameters
    ----------
    ratio : float
        P_d/P_u in [0, 1].
    critical_ratio : float
        p_r, the critical pressure ratio (1).
    laminar_ratio : float
        lambda, the start of the laminar branch (1).

    Returns
    -------
    float
        The factor in [0, 1].
    """
    if ratio <= critical_ratio:
        return 1.0
    span = 1.0 - critical_ratio
    if ratio < laminar_ratio:
        s = (ratio - critical_ratio) / span
        return math.sqrt(1.0 - s * s)
    s = (laminar_ratio - critical_ratio) / span
    return (1.0 - ratio) / (1.0 - laminar_ratio) * math.sqrt(1.0 - s * s)


@njit(cache=True, error_model="numpy")
def series_area(area_1: float, area_2: float) -> float:
    """Effective area of two orifices in series: A_1 A_2 / sqrt(A_1^2 + A_2^2), exact for
    incompressible flow and the usual lumping for air (the smaller orifice dominates).

    Parameters
    ----------
    area_1, area_2 : float
        The two effective areas (m^2); either at most zero closes the path.

    Returns
    -------
    float
        The effective area of the pair (m^2).
    """
    if area_1 <= 0.0 or area_2 <= 0.0:
        return 0.0
    return area_1 * area_2 / math.sqrt(area_1 * area_1 + area_2 * area_2)


@njit(cache=True, error_model="numpy")
def orifice_mass_flow(p_1: float, temperature_1: float, p_2: float, temperature_2: float,
                      area: float, critical_ratio: float, laminar_ratio: float,
                      cd_offset: float, cd_slope: float, sonic_constant: float) -> float:
    """Eq. (5): mass flow through an orifice of effective area ``area`` from side 1 to side 2.

    Negative when side 2 is at the higher pressure (reverse flow); the upstream side's temperature
    enters as sqrt(T_u).

    Parameters
    ----------
    p_1, temperature_1 : float
        Pressure (Pa, absolute) and temperature (K) on side 1.
    p_2, temperature_2 : float
        Pressure (Pa, absolute) and temperature (K) on side 2.
    area : float
        Effective area A(u) (m^2); zero or negative gives no flow.
    critical_ratio : float
        p_r, the critical pressure ratio (1).
    laminar_ratio : float
        lambda, the start of the laminar branch (1).
    cd_offset, cd_slope : float
        C_d = cd_offset - cd_slope P_d/P_u (1).
    sonic_constant : float
        C_a of :func:`sonic_flow_constant`.

    Returns
    -------
    float
        Mass flow from side 1 to side 2 (kg/s).
    """
    if area <= 0.0:
        return 0.0
    if p_1 >= p_2:
        upstream, downstream, t_up, sign = p_1, p_2, temperature_1, 1.0
    else:
        upstream, downstream, t_up, sign = p_2, p_1, temperature_2, -1.0
    if upstream <= 0.0:
        return 0.0
    ratio = downstream / upstream
    return sign * (area * discharge_coefficient(ratio, cd_offset, cd_slope) * sonic_constant
                   * upstream / math.sqrt(t_up) * flow_factor(ratio, critical_ratio, laminar_ratio))


@njit(cache=True, error_model="numpy")
def chamber_pressure_rate(pressure: float, volume: float, volume_rate: float,
                          enthalpy_flow_in: float, mass_flow_out: float, temperature: float,
                          heat_flow: float, gamma: float, gas_constant: float) -> float:
    """Eq. (4): dp/dt of one chamber.

    Parameters
    ----------
    pressure : float
        Chamber pressure p (Pa, absolute).
    volume, volume_rate : float
        Chamber volume V (m^3) and dV/dt (m^3/s).
    enthalpy_flow_in : float
        Sum of (inflow times upstream temperature), kg K/s.
    mass_flow_out : float
        Outflow (kg/s); it leaves at the chamber temperature.
    temperature : float
        Chamber temperature T (K).
    heat_flow : float
        Q = h S (T_s - T) (W).
    gamma : float
        Heat capacity ratio (1).
    gas_constant : float
        R (J/(kg K)).

    Returns
    -------
    float
        dp/dt (Pa/s).
    """
    return (gamma * gas_constant / volume * (enthalpy_flow_in - mass_flow_out * temperature)
            - gamma * pressure / volume * volume_rate + (gamma - 1.0) / volume * heat_flow)


@njit(cache=True, error_model="numpy")
def chamber_volumes(x: float, bore_area: float, annulus_area: float, half_stroke: float,
                    dead_volume: float) -> tuple:
    """Eq. (4): V_a = V_0 + A_a (L/2 + x), V_b = V_0 + A_b (L/2 - x).

    Chamber b's sign is corrected: docs/equations.md, Eq. 4.

    Parameters
    ----------
    x : float
        Rod position (m), 0 at mid-stroke.
    bore_area, annulus_area : float
        A_a and A_b (m^2).
    half_stroke : float
        L/2 (m).
    dead_volume : float
        V_0 of each chamber (m^3).

    Returns
    -------
    tuple of float
        (V_a, V_b) in m^3.
    """
    return (dead_volume + bore_area * (half_stroke + x),
            dead_volume + annulus_area * (half_stroke - x))


@njit(cache=True, error_model="numpy")
def heat_exchange_areas(x: float, bore_area: float, annulus_area: float, half_stroke: float,
                        bore_diameter: float) -> tuple:
    """Eq. (4): S_ha = 2 A_a + pi D (L/2 + x), S_hb = 2 A_b + pi D (L/2 - x); wall length >= 0.

    Parameters
    ----------
    x : float
        Rod position (m), 0 at mid-stroke.
    bore_area, annulus_area : float
        A_a and A_b (m^2).
    half_stroke : float
        L/2 (m).
    bore_diameter : float
        D (m).

    Returns
    -------
    tuple of float
        (S_ha, S_hb) in m^2.
    """
    length_a = max(half_stroke + x, 0.0)
    length_b = max(half_stroke - x, 0.0)
    return (2.0 * bore_area + math.pi * bore_diameter * length_a,
            2.0 * annulus_area + math.pi * bore_diameter * length_b)


@njit(cache=True, error_model="numpy")
def spool_opening(spool: float, null_voltage: float, dead_zone: float, voltage_min: float,
                  voltage_max: float) -> float:
    """Signed normalised opening of a 5/3 proportional valve whose spool sits at ``spool`` V.

    Zero inside the dead zone |spool - null| <= dead_zone; +1 at the upper rail, -1 at the lower
    rail (each side scaled to its own distance from the null, so 0 V and 10 V both open fully). Positive
    opens P->A and B->R (the rod extends).

    Parameters
    ----------
    spool : float
        Spool position expressed as a voltage (V).
    null_voltage, dead_zone : float
        The valve's null and dead-zone half-width (V).
    voltage_min, voltage_max : float
        The rails (V).

    Returns
    -------
    float
        Opening in [-1, 1].
    """
    offset = spool - null_voltage
    if offset > dead_zone:
        opening = (offset - dead_zone) / (voltage_max - null_voltage - dead_zone)
        return min(opening, 1.0)
    if offset < -dead_zone:
        opening = (-offset - dead_zone) / (null_voltage - voltage_min - dead_zone)
        return -min(opening, 1.0)
    return 0.0


@njit(cache=True, error_model="numpy")
def metering_area(opening: float, max_area: float, exponent: float) -> float:
    """Effective metering area of the opened path: max_area |opening|^exponent (Fig. 4's curve).

    Parameters
    ----------
    opening : float
        Signed opening of :func:`spool_opening` (1).
    max_area : float
        Effective area at full opening (m^2).
    exponent : float
        Curvature of the area curve (1; > 1 is convex).

    Returns
    -------
    float
        Area (m^2), >= 0.
    """
    magnitude = abs(opening)
    if magnitude <= 0.0:
        return 0.0
    return max_area * magnitude ** exponent


@njit(cache=True, error_model="numpy")
def closing_leakage(spool: float, null_voltage: float, dead_zone: float, leakage_area: float,
                    direction: float) -> float:
    """Leakage area of a path that the spool closes when it moves in ``direction`` (+1 or -1).

    At the null every path leaks ``leakage_area``; the overlap grows as the spool moves away, so a
    closing path's leakage falls linearly to zero over the dead zone. This is what gives a real
    valve its high pressure gain around the null while its flow gain there is nil.

    Parameters
    ----------
    spool : float
        Spool position expressed as a voltage (V).
    null_voltage, dead_zone : float
        The valve's null and dead-zone half-width (V).
    leakage_area : float
        Leakage area of each path at the null (m^2).
    direction : float
        +1 or -1: the spool travel that closes this path.

    Returns
    -------
    float
        Leakage area (m^2).
    """
    travel = direction * (spool - null_voltage)
    if travel <= 0.0:
        return leakage_area
    if dead_zone <= 0.0 or travel >= dead_zone:
        return 0.0
    return leakage_area * (1.0 - travel / dead_zone)


@njit(cache=True, error_model="numpy")
def spool_acceleration(spool: float, spool_rate: float, command: float, natural_frequency: float,
                       damping_ratio: float) -> float:
    """Second-order spool: s'' = w^2 (u - s) - 2 zeta w s'.

    Parameters
    ----------
    spool, spool_rate : float
        Spool position s (V) and its rate (V/s).
    command : float
        Commanded voltage u (V).
    natural_frequency : float
        w (rad/s).
    damping_ratio : float
        zeta (1).

    Returns
    -------
    float
        s'' (V/s^2).
    """
    return natural_frequency * natural_frequency * (command - spool) - 2.0 * damping_ratio * natural_frequency * spool_rate


def balance_pressure(supply_pressure: float, atmospheric_pressure: float, temperature: float,
                     critical_ratio: float, laminar_ratio: float, cd_offset: float,
                     cd_slope: float, sonic_constant: float, tol: float = 1e-3) -> float:
    """Pressure of a chamber fed and drained by two equal orifices (valve at null), T = T_s.

    The paper's p_bal = 0.8077 p_s (Eq. 4); here it is computed from Eq. (5) by bisection.

    Parameters
    ----------
    supply_pressure, atmospheric_pressure : float
        p_s and p_atm (Pa, absolute).
    temperature : float
        Gas temperature on both sides (K).
    critical_ratio : float
        p_r, the critical pressure ratio (1).
    laminar_ratio : float
        lambda, the start of the laminar branch (1).
    cd_offset, cd_slope : float
        C_d = cd_offset - cd_slope P_d/P_u (1).
    sonic_constant : float
        C_a of :func:`sonic_flow_constant`.
    tol : float
        Bisection tolerance (Pa).

    Returns
    -------
    float
        The equilibrium pressure (Pa, absolute).
    """
    def net_inflow(p: float) -> float:
        inflow = orifice_mass_flow(supply_pressure, temperature, p, temperature, 1.0, critical_ratio,
                                   laminar_ratio, cd_offset, cd_slope, sonic_constant)
        outflow = orifice_mass_flow(p, temperature, atmospheric_pressure, temperature, 1.0,
                                    critical_ratio, laminar_ratio, cd_offset, cd_slope, sonic_constant)
        return inflow - outflow

    low, high = atmospheric_pressure, supply_pressure
    while high - low > tol:
        middle = 0.5 * (low + high)
        if net_inflow(middle) > 0.0:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)
