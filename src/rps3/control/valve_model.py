"""The controller's valve: the nominal area map of Eq. (48), its inverse (Eq. 49) and the flow
inversion of Eq. (47), fitted to platform.yaml ``valve`` (the datasheet), never ``valve_plant``.

Eq. (48) as used here (docs/equations.md, Eqs. 48-49): u_cd = (u - u_m)/10 is normalised, the
dead zone u_dz = 0.64 V is compared with |u - u_m|, and the map is sign-symmetric about the null u_m:

* |u - u_m| >= u_dz:  |A| = K_A d^2 + K_B d + K_C, d = |u_cd|, from ``band_area`` at the dead-zone
  edge to ``max_area`` at the nearer rail (a mildly convex curve, ``curvature``);
* |u - u_m| <  u_dz:  |A| = (K_D d + K_E) / (K_F d + K_G) with K_E = K_F = 0, K_G = 1: a narrow
  linear band from 0 to ``band_area``. The exact dead-zone inverse jumps by 2 x 0.64 V when the
  demanded area changes sign; through the band the voltage crosses the dead zone continuously
  while the area changes by only +-band_area (docs/equations.md, Eqs. 48-49).

Both branches have explicit inverses. The area is signed: A > 0 opens supply -> chamber a.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..config.control import ValveMapConfig
from ..config.platform import PlatformConfig
from .nominal import (N_PNEUMATIC, P_AA as P_AA_INDEX, P_HP as P_HP_INDEX, P_K as P_K_INDEX,
                      flow_coefficients, load_pressure_rate_terms, pack_pneumatics)

# Indices of the valve map, appended after the pneumatic constants.
V_UM, V_DDZ, V_DFULL, V_KA, V_KB, V_KC, V_KD, V_KE, V_KF, V_KG, V_UMIN, V_UMAX, V_AMAX = \
    range(N_PNEUMATIC, N_PNEUMATIC + 13)
N_MODEL = N_PNEUMATIC + 13


@dataclass(frozen=True)
class AreaMapCoefficients:
    """K_A..K_G of Eq. (48) and the voltages they refer to.

    Attributes
    ----------
    null_voltage : float
        u_m (V).
    dead_zone_norm : float
        u_dz / 10 (1).
    full_norm : float
        |u - u_m| / 10 at the nearer rail (1).
    k_a, k_b, k_c : float
        The quadratic branch: |A| = K_A d^2 + K_B d + K_C (m^2), d = |u_cd|.
    k_d, k_e, k_f, k_g : float
        The rational branch inside the dead zone: |A| = (K_D d + K_E) / (K_F d + K_G).
    """
    null_voltage: float
    dead_zone_norm: float     # u_dz / 10
    full_norm: float          # |u - u_m| / 10 at the nearer rail
    k_a: float
    k_b: float
    k_c: float
    k_d: float
    k_e: float
    k_f: float
    k_g: float


def fit_area_map(platform: PlatformConfig, cfg: ValveMapConfig) -> AreaMapCoefficients:
    """Choose K_A..K_G from the nominal valve: A(edge) = band_area, A(rail) = max_area.

    Parameters
    ----------
    platform : PlatformConfig
        platform.yaml ``valve`` (the datasheet) and the pneumatics.
    cfg : ValveMapConfig
        control.yaml ``valve_map``: curvature and band area.

    Returns
    -------
    AreaMapCoefficients
        The sign-symmetric map of docs/equations.md, Eqs. 48-49.

    Raises
    ------
    ValueError
        If the band area is not below the full area, or the dead zone reaches a rail.
    """
    valve = platform.valve
    if cfg.band_area >= valve.max_area:
        raise ValueError(f"valve_map.band_area = {cfg.band_area:g} m^2: must be < valve.max_area "
                         f"= {valve.max_area:g} m^2")
    d_dz = valve.dead_zone / 10.0
    d_full = min(valve.voltage_max - valve.null_voltage, valve.null_voltage - valve.voltage_min) / 10.0
    if d_full <= d_dz:
        raise ValueError(f"valve.dead_zone = {valve.dead_zone:g} V: must be smaller than the "
                         f"distance from the null to the nearer rail ({d_full * 10:g} V)")
    width = d_full - d_dz
    span = valve.max_area - cfg.band_area
    c = cfg.curvature
    k_a = span * c / width ** 2
    k_b = span * (1.0 - c) / width - 2.0 * d_dz * k_a
    k_c = cfg.band_area - span * (1.0 - c) * d_dz / width + k_a * d_dz ** 2
    k_d = cfg.band_area / d_dz if d_dz > 0.0 else 0.0
    return AreaMapCoefficients(valve.null_voltage, d_dz, d_full, k_a, k_b, k_c, k_d, 0.0, 0.0, 1.0)


def pack_model(platform: PlatformConfig, cfg: ValveMapConfig) -> np.ndarray:
    """Pneumatic constants (P_*) followed by the valve map (V_*): the kernels' one model vector.

    Parameters
    ----------
    platform : PlatformConfig
        platform.yaml ``valve`` (the datasheet) and the pneumatics.
    cfg : ValveMapConfig
        control.yaml ``valve_map``: curvature and band area.

    Returns
    -------
    ndarray, shape (N_MODEL,)
        SI values.
    """
    coeffs = fit_area_map(platform, cfg)
    out = np.zeros(N_MODEL)
    out[:N_PNEUMATIC] = pack_pneumatics(platform)
    out[V_UM], out[V_DDZ], out[V_DFULL] = coeffs.null_voltage, coeffs.dead_zone_norm, coeffs.full_norm
    out[V_KA], out[V_KB], out[V_KC] = coeffs.k_a, coeffs.k_b, coeffs.k_c
    out[V_KD], out[V_KE], out[V_KF], out[V_KG] = coeffs.k_d, coeffs.k_e, coeffs.k_f, coeffs.k_g
    out[V_UMIN], out[V_UMAX] = platform.valve.voltage_min, platform.valve.voltage_max
    out[V_AMAX] = platform.valve.max_area
    return out


@numba.njit(cache=True)
def area_of_voltage(m, u):
    """Eq. (48): nominal signed effective area for a valve voltage.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    u : float
        Valve voltage (V).

    Returns
    -------
    float
        Signed area (m^2); positive opens supply -> chamber a.
    """
    d_signed = (u - m[V_UM]) / 10.0
    d = abs(d_signed)
    if d >= m[V_DDZ]:
        area = m[V_KA] * d * d + m[V_KB] * d + m[V_KC]
    else:
        area = (m[V_KD] * d + m[V_KE]) / (m[V_KF] * d + m[V_KG])
    return area if d_signed >= 0.0 else -area


@numba.njit(cache=True)
def voltage_of_area(m, area):
    """Eq. (49): u = J^-1(A), the explicit inverse of both branches, clipped to the rails.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    area : float
        Signed effective area (m^2).

    Returns
    -------
    float
        Valve voltage (V), within the rails.
    """
    a = abs(area)
    edge = (m[V_KD] * m[V_DDZ] + m[V_KE]) / (m[V_KF] * m[V_DDZ] + m[V_KG])
    if a >= edge:
        rest = a - m[V_KC]
        d = 2.0 * rest / (m[V_KB] + math.sqrt(max(m[V_KB] * m[V_KB] + 4.0 * m[V_KA] * rest, 0.0)))
    else:
        d = (m[V_KG] * a - m[V_KE]) / (m[V_KD] - m[V_KF] * a)
    u = m[V_UM] + 10.0 * d if area >= 0.0 else m[V_UM] - 10.0 * d
    return min(max(u, m[V_UMIN]), m[V_UMAX])


@numba.njit(cache=True)
def area_for_flow(m, q_l, x, pa, pb):
    """Eq. (47), corrected: the signed area that gives the demanded q_L (bar/s).

    See docs/equations.md, Eq. 47.

    The coefficient is the magnitude of the active direction's flow coefficient; the sign comes
    from q_L. A direction that cannot flow (coefficient ~ 0) asks for the full opening.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    q_l : float
        Demanded q_L (bar/s).
    x : float
        Rod position (m).
    pa, pb : float
        Chamber pressures (Pa, absolute).

    Returns
    -------
    float
        Signed area (m^2).
    """
    c_pos, c_neg = flow_coefficients(m, x, pa, pb)
    coeff = c_pos if q_l >= 0.0 else c_neg
    if coeff * m[V_AMAX] * 1e3 <= abs(q_l):
        return math.copysign(m[V_AMAX] * 1e3, q_l)
    return q_l / coeff


@numba.njit(cache=True)
def invert_flow(m, q_l, x, pa, pb):
    """Eqs. (47)-(49): valve voltage for a demanded q_L.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    q_l : float
        Demanded q_L (bar/s).
    x : float
        Rod position (m).
    pa, pb : float
        Chamber pressures (Pa, absolute).

    Returns
    -------
    float
        Valve voltage (V), within the rails.
    """
    return voltage_of_area(m, area_for_flow(m, q_l, x, pa, pb))


@numba.njit(cache=True)
def nominal_flow(m, u, x, pa, pb):
    """Forward model: the q_L the controller expects from voltage u at this state (Eq. 7).

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    u : float
        Valve voltage (V).
    x : float
        Rod position (m).
    pa, pb : float
        Chamber pressures (Pa, absolute).

    Returns
    -------
    float
        q_L (bar/s).
    """
    area = area_of_voltage(m, u)
    c_pos, c_neg = flow_coefficients(m, x, pa, pb)
    return area * (c_pos if area >= 0.0 else c_neg)


class NominalValve:
    """Convenience wrapper: the packed model plus vectorised forward/inverse maps for 3 valves.

    Parameters
    ----------
    platform : PlatformConfig
        platform.yaml ``valve`` (the datasheet) and the pneumatics.
    cfg : ValveMapConfig
        control.yaml ``valve_map``: curvature and band area.
    """

    def __init__(self, platform: PlatformConfig, cfg: ValveMapConfig):
        self.model = pack_model(platform, cfg)
        self.coefficients = fit_area_map(platform, cfg)

    def area(self, voltage) -> np.ndarray:
        """Eq. (48) for each voltage.

        Parameters
        ----------
        voltage : array_like
            Valve voltages (V).

        Returns
        -------
        ndarray
            Signed areas (m^2), one per voltage.
        """
        return np.array([area_of_voltage(self.model, float(u)) for u in np.atleast_1d(voltage)])

    def voltage(self, area) -> np.ndarray:
        """Eq. (49) for each area.

        Parameters
        ----------
        area : array_like
            Signed areas (m^2).

        Returns
        -------
        ndarray
            Valve voltages (V), one per area.
        """
        return np.array([voltage_of_area(self.model, float(a)) for a in np.atleast_1d(area)])

    def flow(self, voltage, rod_position, pressure_a, pressure_b) -> np.ndarray:
        """Nominal q_L of the applied voltages: what the estimator's caller feeds in.

        Parameters
        ----------
        voltage : array_like, shape (3,)
            Applied valve voltages (V).
        rod_position : array_like, shape (3,)
            Rod positions (m).
        pressure_a, pressure_b : array_like, shape (3,)
            Chamber pressures (Pa, absolute).

        Returns
        -------
        ndarray, shape (3,)
            q_L (bar/s).
        """
        return np.array([nominal_flow(self.model, float(u), float(x), float(pa), float(pb))
                         for u, x, pa, pb in zip(voltage, rod_position, pressure_a, pressure_b)])

    def command(self, q_l, rod_position, pressure_a, pressure_b) -> np.ndarray:
        """Voltages that the nominal model says give the demanded q_L.

        Parameters
        ----------
        q_l : array_like, shape (3,)
            Demanded q_L (bar/s).
        rod_position : array_like, shape (3,)
            Rod positions (m).
        pressure_a, pressure_b : array_like, shape (3,)
            Chamber pressures (Pa, absolute).

        Returns
        -------
        ndarray, shape (3,)
            Valve voltages (V).
        """
        return np.array([invert_flow(self.model, float(q), float(x), float(pa), float(pb))
                         for q, x, pa, pb in zip(q_l, rod_position, pressure_a, pressure_b)])


@numba.njit(cache=True)
def estimator_inputs(m, u_applied, x, xdot, pa, pb, static_force, p_l, q_l, f_p):
    """What the online estimator is fed at one sample (in place, (3,) each, bar and bar/s).

    p_l = p_L - F_static / A_a_bar (the load pressure less the part the rigid-body model already
    explains, so that theta_3 is the residual: zero F_static gives the paper's p_L), q_l the
    nominal flow of the voltage applied over the last period (Eq. 7 through Eq. 48), f_p Eq. 7's
    F_p at the estimated velocity.

    Parameters
    ----------
    m : ndarray, shape (N_MODEL,)
        The packed model of :func:`pack_model`.
    u_applied : ndarray, shape (3,)
        Voltages applied over the last period (V).
    x, xdot : ndarray, shape (3,)
        Rod positions (m) and estimated velocities (m/s).
    pa, pb : ndarray, shape (3,)
        Chamber pressures (Pa, absolute).
    static_force : ndarray, shape (3,)
        F_static of the rigid-body model (N); zeros for the paper's p_L.
    p_l : ndarray, shape (3,)
        Receives p_L less F_static / A_a_bar (bar).
    q_l : ndarray, shape (3,)
        Receives the nominal q_L (bar/s).
    f_p : ndarray, shape (3,)
        Receives F_p (bar/s).
    """
    abar = m[P_HP_INDEX] * m[P_AA_INDEX]
    k = m[P_K_INDEX]
    for i in range(3):
        p_l[i] = (pa[i] - k * pb[i]) / m[P_HP_INDEX] - static_force[i] / abar
        q_l[i] = nominal_flow(m, u_applied[i], x[i], pa[i], pb[i])
        f_p[i] = load_pressure_rate_terms(m, x[i], xdot[i], pa[i], pb[i])
