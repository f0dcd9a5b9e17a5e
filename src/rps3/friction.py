"""Friction and end stops of the simulated cylinders (scalar ``numba.njit`` kernels).

The controller's model (Eq. 6, Eq. 27) is viscous + a smooth Coulomb term, b x_dot + A_f S_f(x_dot).
The plant must be richer (issue 2), so it uses LuGre (Canudas de Wit et al. 1995) by default:
pre-sliding (bristle) compliance, a Stribeck dip from F_s to F_c and viscous friction, or, with
``friction_plant.model: stribeck``, the static Stribeck + viscous curve with a tanh sign.

Sign convention: the friction force opposes the rod velocity x_dot; a positive value acts against a
positive x_dot (it is subtracted from the pressure force).
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def stribeck_level(velocity: float, coulomb: float, static: float, stribeck_velocity: float) -> float:
    """g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2): the sliding friction level at speed v.

    Parameters
    ----------
    velocity : float
        Rod velocity v (m/s).
    coulomb, static : float
        Coulomb level F_c and static (breakaway) level F_s (N).
    stribeck_velocity : float
        v_s (m/s).

    Returns
    -------
    float
        g(v) (N), >= 0.
    """
    s = velocity / stribeck_velocity
    return coulomb + (static - coulomb) * math.exp(-s * s)


@njit(cache=True, error_model="numpy")
def lugre_bristle_rate(bristle: float, velocity: float, coulomb: float, static: float,
                       stribeck_velocity: float, stiffness: float) -> float:
    """LuGre dz/dt = v - sigma_0 |v| z / g(v); with no friction (g = 0) the bristles stay relaxed.

    Parameters
    ----------
    bristle : float
        Bristle deflection z (m).
    velocity : float
        Rod velocity v (m/s).
    coulomb, static : float
        Coulomb level F_c and static (breakaway) level F_s (N).
    stribeck_velocity : float
        v_s (m/s).
    stiffness : float
        sigma_0 (N/m).

    Returns
    -------
    float
        dz/dt (m/s).
    """
    level = stribeck_level(velocity, coulomb, static, stribeck_velocity)
    if level <= 0.0:
        return 0.0  # no dry friction: the bristles carry no force (see lugre_force)
    return velocity - stiffness * abs(velocity) * bristle / level


@njit(cache=True, error_model="numpy")
def lugre_force(bristle: float, bristle_rate: float, velocity: float, stiffness: float,
                damping: float, viscous: float, coulomb: float, static: float) -> float:
    """LuGre F = sigma_0 z + sigma_1 dz/dt + sigma_2 v.

    Steady state: F = g(v) sign(v) + sigma_2 v. The bristle terms vanish when the cylinder has no
    dry friction at all (F_c = F_s = 0), so ``friction off`` is exactly frictionless.

    Parameters
    ----------
    bristle, bristle_rate : float
        Bristle deflection z (m) and dz/dt (m/s).
    velocity : float
        Rod velocity v (m/s).
    stiffness, damping : float
        sigma_0 (N/m) and sigma_1 (N s/m).
    viscous : float
        sigma_2 (N s/m).
    coulomb, static : float
        F_c and F_s (N); both zero means no dry friction.

    Returns
    -------
    float
        Friction force (N), positive against a positive velocity.
    """
    if coulomb <= 0.0 and static <= 0.0:
        return viscous * velocity
    return stiffness * bristle + damping * bristle_rate + viscous * velocity


@njit(cache=True, error_model="numpy")
def stribeck_force(velocity: float, coulomb: float, static: float, stribeck_velocity: float,
                   viscous: float, smoothing_velocity: float) -> float:
    """Static Stribeck + viscous: g(v) tanh(v / v_eps) + sigma_2 v.

    Parameters
    ----------
    velocity : float
        Rod velocity v (m/s).
    coulomb, static : float
        Coulomb level F_c and static (breakaway) level F_s (N).
    stribeck_velocity : float
        v_s (m/s).
    viscous : float
        sigma_2 (N s/m).
    smoothing_velocity : float
        v_eps of the smooth sign (m/s).

    Returns
    -------
    float
        Friction force (N), positive against a positive velocity.
    """
    level = stribeck_level(velocity, coulomb, static, stribeck_velocity)
    return level * math.tanh(velocity / smoothing_velocity) + viscous * velocity


@njit(cache=True, error_model="numpy")
def end_stop_force(position: float, velocity: float, half_stroke: float, stiffness: float,
                   damping: float) -> float:
    """Cushion force beyond |x| = L/2: spring + damper.

    It only pushes back, never pulls (no sticking to the stop when the rod leaves it).

    Parameters
    ----------
    position, velocity : float
        Rod position (m, 0 at mid-stroke) and velocity (m/s).
    half_stroke : float
        L/2 (m).
    stiffness, damping : float
        Cushion stiffness (N/m) and damping (N s/m).

    Returns
    -------
    float
        Force on the rod (N), positive outwards.
    """
    if position > half_stroke:
        return min(0.0, -stiffness * (position - half_stroke) - damping * velocity)
    if position < -half_stroke:
        return max(0.0, -stiffness * (position + half_stroke) - damping * velocity)
    return 0.0
