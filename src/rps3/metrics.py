"""Error analysis of Sec. 4 (Eq. 52) and the health figures that tracking error alone hides.

* e_F = max |e| and e_rms = sqrt(1/10 int e^2 dt) over the last 10 s (Eq. 52), per workspace axis
  (roll and pitch in rad, heave in m), e = actual posture - desired posture.
* Relative errors are e / A_m with A_m the AMPLITUDE of the desired posture on that axis, half its
  peak-to-peak range over the run: the paper's definition (Sec. 4: "A_m is the amplitude of the
  trajectory"). ``e_F_rel``/``e_rms_rel`` are on that basis (``*_rel_amplitude`` are the same
  values under an explicit name); the same errors relative to the peak-to-peak range, half as
  large, come second (``*_rel_peak_to_peak``), as the README reported them before issue 15. An axis
  that does not move has no relative error (None).
* Valve rail share: the fraction of samples at which a valve command sits on its 0 V or 10 V rail;
  a pressure loop that limit-cycles against the valve shows here first (notes, H_2).
* Chamber-pressure ripple: RMS of p_L = p_a - k_area p_b above 20 Hz (4th-order Butterworth
  high-pass, run forwards and backwards), in Pa; the trajectories are below 2 Hz, so this band
  holds only oscillation and noise.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, sosfiltfilt

AXES = ("roll", "pitch", "heave")
WINDOW = 10.0          # s, Eq. (52)
RIPPLE_CUTOFF = 20.0   # Hz


def analysis_window(time, window: float = WINDOW) -> np.ndarray:
    """Boolean mask of the samples with T_f - window <= t <= T_f."""
    time = np.asarray(time, float)
    if time.size == 0:
        raise ValueError("time: empty record")
    if time[-1] - time[0] < window - 1e-9:
        raise ValueError(f"record of {time[-1] - time[0]:g} s: Eq. (52) needs at least {window:g} s")
    return time >= time[-1] - window - 1e-9


def tracking_errors(time, error, peak_to_peak, window: float = WINDOW) -> dict:
    """Eq. (52) per axis: {axis: {e_F, e_rms, e_F_rel, e_rms_rel, amplitude, ...}} (SI, fractions).

    ``error`` (N,3) actual - desired posture; ``peak_to_peak`` (3,) the desired posture's range per
    axis. ``amplitude`` = A_m = peak_to_peak / 2, the paper's basis of ``*_rel`` (module docstring);
    ``*_rel_peak_to_peak`` = e / peak_to_peak. e_rms integrates with the trapezoidal rule over the
    window (Eq. 52's integral).
    """
    time = np.asarray(time, float)
    error = np.asarray(error, float)
    mask = analysis_window(time, window)
    t, e = time[mask], error[mask]
    span = t[-1] - t[0]
    out = {}
    for i, axis in enumerate(AXES):
        e_f = float(np.max(np.abs(e[:, i])))
        e_rms = float(math.sqrt(np.trapezoid(e[:, i] ** 2, t) / span)) if span > 0 else e_f
        ptp = float(peak_to_peak[i])
        a_m = 0.5 * ptp
        moving = ptp > 1e-9
        out[axis] = {
            "e_F": e_f,
            "e_rms": e_rms,
            "e_F_rel": e_f / a_m if moving else None,
            "e_rms_rel": e_rms / a_m if moving else None,
            "amplitude": a_m,
            "normalisation": "amplitude",
            "e_F_rel_amplitude": e_f / a_m if moving else None,
            "e_rms_rel_amplitude": e_rms / a_m if moving else None,
            "peak_to_peak": ptp,
            "e_F_rel_peak_to_peak": e_f / ptp if moving else None,
            "e_rms_rel_peak_to_peak": e_rms / ptp if moving else None,
        }
    return out


def rail_share(time, voltage, low: float = 0.0, high: float = 10.0, window: float = WINDOW,
               tolerance: float = 1e-6) -> np.ndarray:
    """Per valve, the fraction of window samples with the command at a rail (within tolerance)."""
    mask = analysis_window(time, window)
    v = np.asarray(voltage, float)[mask]
    at_rail = (v <= low + tolerance) | (v >= high - tolerance)
    return at_rail.mean(axis=0)


def pressure_ripple(time, load_pressure, cutoff: float = RIPPLE_CUTOFF, window: float = WINDOW) -> np.ndarray:
    """Per cylinder, RMS (same unit as ``load_pressure``) of p_L above ``cutoff`` Hz in the window."""
    time = np.asarray(time, float)
    mask = analysis_window(time, window)
    dt = float(np.median(np.diff(time)))
    fs = 1.0 / dt
    if cutoff >= fs / 2.0:
        raise ValueError(f"cutoff = {cutoff:g} Hz: must be below the Nyquist frequency {fs / 2:g} Hz")
    sos = butter(4, cutoff, btype="highpass", fs=fs, output="sos")
    high = sosfiltfilt(sos, np.asarray(load_pressure, float)[mask], axis=0)
    return np.sqrt(np.mean(high ** 2, axis=0))
