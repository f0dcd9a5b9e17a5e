"""The plant's numba kernel: the state derivative and the fixed-step RK4 loop (private).

Layout of the three arrays the kernel works on (all float64, built once by ``plant.PlantModel``):

* state ``x`` (N_STATE): O_B position (3), Tait-Bryan angles (3), velocity (3), angular velocity (3),
  per cylinder [p_a, m_a, p_b, m_b] (12), per valve [spool position V, spool rate V/s] (6),
  per cylinder LuGre bristle deflection z (3);
* constants ``k`` (N_CONST): the model, offsets ``K_*`` below;
* environment ``env`` (N_ENV): what a fault layer or the safety layer may change while running
  (supply pressure, per-chamber leak area to atmosphere, per-valve stuck flag, the supply shut-off
  valve): the seam for issue 5.

Diagnostics of each derivative evaluation (rod positions, forces, temperatures, constraint residual)
land in ``legs`` (N_LEG_FIELDS, 3) so that ground truth reads exactly what the integrator used.

Why one flat kernel: one 1 ms plant step is 40 derivative evaluations; any Python or NumPy-on-small-
array overhead per evaluation would cost more than the whole step budget (50 us).
"""
from __future__ import annotations

import math

from numba import njit

from .dynamics import (add_leg, add_plane_constraint, add_point_force, angle_rates,
                       rigid_body_block, rotation_into, solve_kkt)
from .friction import end_stop_force, lugre_bristle_rate, lugre_force, stribeck_force
from .pneumatics import (chamber_pressure_rate, chamber_volumes, closing_leakage,
                         heat_exchange_areas, metering_area, orifice_mass_flow, series_area,
                         spool_acceleration, spool_opening)

# --- state -------------------------------------------------------------------------------------
X_POS = 0
X_ANG = 3
X_VEL = 6
X_OMEGA = 9
X_CHAMBERS = 12          # + 4 i + (0 p_a, 1 m_a, 2 p_b, 3 m_b)
X_SPOOL = 24             # + 2 i + (0 position, 1 rate)
X_BRISTLE = 30           # + i
N_STATE = 33

# --- constants ---------------------------------------------------------------------------------
K_BASE = 0               # A_i, 3 x 3 row-major
K_PLAT = 9               # b_i
K_AXIS = 18              # u_i
K_L0 = 27
K_HALF = 28
K_AA = 29
K_AB = 30
K_DIAM = 31
K_V0 = 32
K_ROD_MASS = 33
K_GAS = 34
K_GAMMA = 35
K_TS = 36
K_PATM = 37
K_HEAT = 38
K_PR = 39
K_LAMBDA = 40
K_CD0 = 41
K_CD1 = 42
K_CA = 43
K_NULL = 44              # 3
K_DZ = 47                # 3
K_AMAX = 50              # 3
K_EXP = 53
K_LEAK = 54
K_WN = 55                # rad/s
K_ZETA = 56
K_VMIN = 57
K_VMAX = 58
K_FMODEL = 59            # 0 LuGre, 1 Stribeck
K_FC = 60                # 3
K_FS = 63                # 3
K_VS = 66
K_FV = 67                # 3
K_SIGMA0 = 70
K_SIGMA1 = 71
K_VEPS = 72
K_STOP_K = 73
K_STOP_C = 74
K_MASS = 75
K_FIRST = 76             # 3, board frame
K_INERTIA = 79           # 9, board frame, about O_B
K_GRAV = 88
K_BAUM = 89
K_DT = 90
K_SHUTOFF_AREA = 91       # the shut-off block's throttle, per valve path
N_CONST = 92

# --- environment (fault seam) ------------------------------------------------------------------
E_SUPPLY = 0
E_LEAK_A = 1             # 3: leak area chamber a -> atmosphere
E_LEAK_B = 4             # 3
E_STUCK = 7              # 3: 1.0 = spool frozen where it is
E_SHUTOFF = 10           # 1.0 = the supply shut-off valve closed
N_ENV = 11

# --- per-leg diagnostics ------------------------------------------------------------------------
L_LENGTH = 0
L_ROD = 1
L_ROD_RATE = 2
L_PRESSURE_FORCE = 3
L_FRICTION = 4
L_STOP = 5
L_TEMP_A = 6
L_TEMP_B = 7
L_PLANE = 8
L_PLANE_RATE = 9
N_LEG_FIELDS = 10


@njit(cache=True, error_model="numpy")
def _chamber(pressure, mass, volume, volume_rate, temperature, supply_flow, exhaust_flow, leak_flow,
             heat_area, k, supply_temperature):
    """dp/dt and dm/dt of one chamber from its three signed inflows (kg/s, positive into it).

    Inflow from the supply comes at T_s; inflow from the exhaust or a leak comes from the room, also
    taken at T_s; outflow leaves at the chamber temperature.
    """
    enthalpy_in = 0.0
    mass_out = 0.0
    if supply_flow >= 0.0:
        enthalpy_in += supply_flow * supply_temperature
    else:
        mass_out -= supply_flow
    if exhaust_flow >= 0.0:
        enthalpy_in += exhaust_flow * supply_temperature
    else:
        mass_out -= exhaust_flow
    if leak_flow >= 0.0:
        enthalpy_in += leak_flow * supply_temperature
    else:
        mass_out -= leak_flow
    mass_rate = supply_flow + exhaust_flow + leak_flow
    heat = k[K_HEAT] * heat_area * (supply_temperature - temperature)
    pressure_rate = chamber_pressure_rate(pressure, volume, volume_rate, enthalpy_in, mass_out,
                                          temperature, heat, k[K_GAMMA], k[K_GAS])
    return pressure_rate, mass_rate


@njit(cache=True, error_model="numpy")
def derivative(x, u, k, env, dx, rot, arm, direction, legs, kkt):
    """dx/dt of the whole plant at state ``x`` under held valve commands ``u`` (V)."""
    rotation_into(x[X_ANG], x[X_ANG + 1], x[X_ANG + 2], rot)
    vx, vy, vz = x[X_VEL], x[X_VEL + 1], x[X_VEL + 2]
    wx, wy, wz = x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2]
    omega = x[X_OMEGA:X_OMEGA + 3]
    rigid_body_block(kkt, rot, k[K_MASS], k[K_FIRST:K_FIRST + 3],
                     k[K_INERTIA:K_INERTIA + 9].reshape((3, 3)), omega, k[K_GRAV])

    p_atm = k[K_PATM]
    # the supply shut-off closed: no air from the supply (the gallery's own volume neglected), and
    # the exhaust runs through the block's throttle
    shut = env[E_SHUTOFF] != 0.0
    supply = env[E_SUPPLY]
    throttle = k[K_SHUTOFF_AREA]
    t_s = k[K_TS]
    area_a, area_b = k[K_AA], k[K_AB]
    p_r, lam, cd0, cd1, c_a = k[K_PR], k[K_LAMBDA], k[K_CD0], k[K_CD1], k[K_CA]
    baum = k[K_BAUM]
    rod_mass = k[K_ROD_MASS]
    rod_weight = rod_mass * k[K_GRAV]
    for i in range(3):
        # leg geometry: r_i = R b_i, L_i = P + r_i - A_i
        for a in range(3):
            arm[i, a] = (rot[a, 0] * k[K_PLAT + 3 * i] + rot[a, 1] * k[K_PLAT + 3 * i + 1]
                         + rot[a, 2] * k[K_PLAT + 3 * i + 2])
        rx, ry, rz = arm[i, 0], arm[i, 1], arm[i, 2]
        lx = x[X_POS] + rx - k[K_BASE + 3 * i]
        ly = x[X_POS + 1] + ry - k[K_BASE + 3 * i + 1]
        lz = x[X_POS + 2] + rz - k[K_BASE + 3 * i + 2]
        length = math.sqrt(lx * lx + ly * ly + lz * lz)
        nx, ny, nz = lx / length, ly / length, lz / length
        direction[i, 0], direction[i, 1], direction[i, 2] = nx, ny, nz
        # velocity of B_i = v + omega x r_i
        bx = vx + wy * rz - wz * ry
        by = vy + wz * rx - wx * rz
        bz = vz + wx * ry - wy * rx
        rod = length - k[K_L0]
        rod_rate = nx * bx + ny * by + nz * bz
        # omega x (omega x r_i) = omega (omega . r) - r |omega|^2
        w_dot_r = wx * rx + wy * ry + wz * rz
        w2 = wx * wx + wy * wy + wz * wz
        cx, cy, cz = wx * w_dot_r - rx * w2, wy * w_dot_r - ry * w2, wz * w_dot_r - rz * w2
        rod_bias = (nx * cx + ny * cy + nz * cz
                    + (bx * bx + by * by + bz * bz - rod_rate * rod_rate) / length)

        # chambers
        base = X_CHAMBERS + 4 * i
        p_a, m_a, p_b, m_b = x[base], x[base + 1], x[base + 2], x[base + 3]
        vol_a, vol_b = chamber_volumes(rod, area_a, area_b, k[K_HALF], k[K_V0])
        temp_a = p_a * vol_a / (m_a * k[K_GAS])
        temp_b = p_b * vol_b / (m_b * k[K_GAS])
        heat_a, heat_b = heat_exchange_areas(rod, area_a, area_b, k[K_HALF], k[K_DIAM])

        # valve i: spool -> four metering paths (P->A, A->R, P->B, B->R), each leaking at null
        spool = x[X_SPOOL + 2 * i]
        null, dead = k[K_NULL + i], k[K_DZ + i]
        opening = spool_opening(spool, null, dead, k[K_VMIN], k[K_VMAX])
        meter = metering_area(opening, k[K_AMAX + i], k[K_EXP])
        leak = k[K_LEAK]
        extend_leak = closing_leakage(spool, null, dead, leak, -1.0)   # paths opened by spool > null
        retract_leak = closing_leakage(spool, null, dead, leak, 1.0)   # paths opened by spool < null
        if opening > 0.0:
            area_extend, area_retract = extend_leak + meter, retract_leak
        else:
            area_extend, area_retract = extend_leak, retract_leak + meter
        if shut:
            q_pa = q_pb = 0.0
            exhaust_a, exhaust_b = series_area(area_retract, throttle), series_area(area_extend, throttle)
        else:
            q_pa = orifice_mass_flow(supply, t_s, p_a, temp_a, area_extend, p_r, lam, cd0, cd1, c_a)
            q_pb = orifice_mass_flow(supply, t_s, p_b, temp_b, area_retract, p_r, lam, cd0, cd1, c_a)
            exhaust_a, exhaust_b = area_retract, area_extend
        q_ar = orifice_mass_flow(p_atm, t_s, p_a, temp_a, exhaust_a, p_r, lam, cd0, cd1, c_a)
        q_al = orifice_mass_flow(p_atm, t_s, p_a, temp_a, env[E_LEAK_A + i], p_r, lam, cd0, cd1, c_a)
        q_br = orifice_mass_flow(p_atm, t_s, p_b, temp_b, exhaust_b, p_r, lam, cd0, cd1, c_a)
        q_bl = orifice_mass_flow(p_atm, t_s, p_b, temp_b, env[E_LEAK_B + i], p_r, lam, cd0, cd1, c_a)
        dp_a, dm_a = _chamber(p_a, m_a, vol_a, area_a * rod_rate, temp_a, q_pa, q_ar, q_al, heat_a,
                              k, t_s)
        dp_b, dm_b = _chamber(p_b, m_b, vol_b, -area_b * rod_rate, temp_b, q_pb, q_br, q_bl, heat_b,
                              k, t_s)
        dx[base], dx[base + 1], dx[base + 2], dx[base + 3] = dp_a, dm_a, dp_b, dm_b

        # spool dynamics (a stuck spool stays where it is)
        if env[E_STUCK + i] != 0.0:
            dx[X_SPOOL + 2 * i] = 0.0
            dx[X_SPOOL + 2 * i + 1] = 0.0
        else:
            dx[X_SPOOL + 2 * i] = x[X_SPOOL + 2 * i + 1]
            dx[X_SPOOL + 2 * i + 1] = spool_acceleration(spool, x[X_SPOOL + 2 * i + 1], u[i],
                                                         k[K_WN], k[K_ZETA])

        # leg force: pressure - friction + end stop
        pressure_force = p_a * area_a - p_b * area_b - p_atm * (area_a - area_b)
        bristle = x[X_BRISTLE + i]
        if k[K_FMODEL] == 0.0:
            bristle_rate = lugre_bristle_rate(bristle, rod_rate, k[K_FC + i], k[K_FS + i], k[K_VS],
                                              k[K_SIGMA0])
            friction = lugre_force(bristle, bristle_rate, rod_rate, k[K_SIGMA0], k[K_SIGMA1],
                                   k[K_FV + i], k[K_FC + i], k[K_FS + i])
        else:
            bristle_rate = 0.0
            friction = stribeck_force(rod_rate, k[K_FC + i], k[K_FS + i], k[K_VS], k[K_FV + i],
                                      k[K_VEPS])
        dx[X_BRISTLE + i] = bristle_rate
        stop = end_stop_force(rod, rod_rate, k[K_HALF], k[K_STOP_K], k[K_STOP_C])
        add_leg(kkt, arm[i], direction[i], pressure_force - friction + stop, rod_mass, rod_bias)
        add_point_force(kkt, arm[i], 0.0, 0.0, -rod_weight)

        # leg-plane constraint u_i . B_i = 0, Baumgarte: phi'' + 2 k phi' + k^2 phi = 0
        ux, uy, uz = k[K_AXIS + 3 * i], k[K_AXIS + 3 * i + 1], k[K_AXIS + 3 * i + 2]
        plane = ux * (x[X_POS] + rx) + uy * (x[X_POS + 1] + ry) + uz * (x[X_POS + 2] + rz)
        plane_rate = ux * bx + uy * by + uz * bz
        rhs = -(ux * cx + uy * cy + uz * cz) - 2.0 * baum * plane_rate - baum * baum * plane
        add_plane_constraint(kkt, i, arm[i], k[K_AXIS + 3 * i:K_AXIS + 3 * i + 3], rhs)

        legs[L_LENGTH, i] = length
        legs[L_ROD, i] = rod
        legs[L_ROD_RATE, i] = rod_rate
        legs[L_PRESSURE_FORCE, i] = pressure_force
        legs[L_FRICTION, i] = friction
        legs[L_STOP, i] = stop
        legs[L_TEMP_A, i] = temp_a
        legs[L_TEMP_B, i] = temp_b
        legs[L_PLANE, i] = plane
        legs[L_PLANE_RATE, i] = plane_rate

    solve_kkt(kkt)
    dx[X_POS], dx[X_POS + 1], dx[X_POS + 2] = vx, vy, vz
    rates = angle_rates(x[X_ANG], x[X_ANG + 1], wx, wy, wz)
    dx[X_ANG], dx[X_ANG + 1], dx[X_ANG + 2] = rates[0], rates[1], rates[2]
    last = kkt.shape[1] - 1
    for a in range(6):
        dx[X_VEL + a] = kkt[a, last]


@njit(cache=True, error_model="numpy")
def advance(x, u, k, env, substeps, stages, rot, arm, direction, legs, kkt):
    """Integrate ``substeps`` classic RK4 steps of k[K_DT] with the valve commands held (ZOH).

    ``stages`` (5, N_STATE) is scratch: k1..k4 and the trial state. ``x`` is updated in place.
    Returns False if the state became non-finite.
    """
    dt = k[K_DT]
    n = x.shape[0]
    k1, k2, k3, k4, trial = stages[0], stages[1], stages[2], stages[3], stages[4]
    for _ in range(substeps):
        derivative(x, u, k, env, k1, rot, arm, direction, legs, kkt)
        for j in range(n):
            trial[j] = x[j] + 0.5 * dt * k1[j]
        derivative(trial, u, k, env, k2, rot, arm, direction, legs, kkt)
        for j in range(n):
            trial[j] = x[j] + 0.5 * dt * k2[j]
        derivative(trial, u, k, env, k3, rot, arm, direction, legs, kkt)
        for j in range(n):
            trial[j] = x[j] + dt * k3[j]
        derivative(trial, u, k, env, k4, rot, arm, direction, legs, kkt)
        for j in range(n):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
    # leave the diagnostics consistent with the final state
    derivative(x, u, k, env, k1, rot, arm, direction, legs, kkt)
    for j in range(n):
        if not math.isfinite(x[j]):
            return False
    return True
