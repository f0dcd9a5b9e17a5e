"""Eq. (52) and the health metrics on signals with known answers."""
import math

import numpy as np
import pytest

from rps3.metrics import pressure_ripple, rail_share, tracking_errors

DT = 1e-3


def test_sine_error_has_known_peak_and_rms():
    t = np.arange(0.0, 20.0 + DT / 2, DT)
    amp = np.array([0.002, 0.001, 5e-4])
    error = amp * np.sin(2 * math.pi * 0.5 * t)[:, None]          # 5 full periods in 10 s
    ptp = np.array([0.28, 0.32, 0.09])
    out = tracking_errors(t, error, ptp)
    for i, axis in enumerate(("roll", "pitch", "heave")):
        assert out[axis]["e_F"] == pytest.approx(amp[i], rel=1e-6)
        assert out[axis]["e_rms"] == pytest.approx(amp[i] / math.sqrt(2), rel=1e-4)
        # the paper's definition first: relative to the amplitude A_m, half the peak-to-peak range
        assert out[axis]["amplitude"] == pytest.approx(ptp[i] / 2)
        assert out[axis]["e_rms_rel"] == pytest.approx(amp[i] / math.sqrt(2) / (ptp[i] / 2), rel=1e-4)
        assert out[axis]["e_F_rel"] == pytest.approx(amp[i] / (ptp[i] / 2), rel=1e-6)
        assert out[axis]["e_rms_rel_amplitude"] == out[axis]["e_rms_rel"]
        assert out[axis]["peak_to_peak"] == ptp[i]
        assert out[axis]["e_rms_rel_peak_to_peak"] == pytest.approx(out[axis]["e_rms_rel"] / 2)
        assert out[axis]["e_F_rel_peak_to_peak"] == pytest.approx(out[axis]["e_F_rel"] / 2)


def test_only_the_last_ten_seconds_count_and_still_axes_have_no_relative_error():
    t = np.arange(0.0, 30.0 + DT / 2, DT)
    error = np.zeros((t.size, 3))
    error[t < 19.9, :] = 1.0          # a large early transient is outside Eq. (52)'s window
    error[t >= 25.0, 0] = 0.01
    out = tracking_errors(t, error, np.array([0.28, 0.0, 0.09]))
    assert out["roll"]["e_F"] == pytest.approx(0.01)
    assert out["roll"]["e_rms"] == pytest.approx(0.01 * math.sqrt(0.5), rel=1e-3)
    assert out["pitch"]["e_rms_rel"] is None and out["pitch"]["e_F"] == 0.0
    assert out["pitch"]["e_rms_rel_peak_to_peak"] is None


def test_too_short_a_record_is_refused():
    t = np.arange(0.0, 5.0, DT)
    with pytest.raises(ValueError, match="10 s"):
        tracking_errors(t, np.zeros((t.size, 3)), np.ones(3))


def test_rail_share_counts_time_on_either_rail():
    t = np.arange(0.0, 10.0 + DT / 2, DT)
    u = np.full((t.size, 3), 5.0)
    u[: t.size // 4, 0] = 10.0
    u[t.size // 2: t.size // 2 + t.size // 10, 1] = 0.0
    share = rail_share(t, u)
    assert share[0] == pytest.approx(0.25, abs=1e-3)
    assert share[1] == pytest.approx(0.10, abs=1e-3)
    assert share[2] == 0.0


def test_ripple_sees_only_the_band_above_20_hz():
    t = np.arange(0.0, 12.0, DT)
    slow = 2e5 * np.sin(2 * math.pi * 0.3 * t)                 # 2 bar of tracking motion
    fast = 1000.0 * np.sin(2 * math.pi * 80.0 * t)             # 10 mbar of 80 Hz ripple
    p = np.column_stack([slow, slow + fast, slow + 1000.0 * np.sin(2 * math.pi * 5.0 * t)])
    ripple = pressure_ripple(t, p)
    assert ripple[0] < 20.0          # 0.2 mbar: edge leakage of 2 bar, far below 3 mbar sensor noise
    assert ripple[1] == pytest.approx(1000.0 / math.sqrt(2), rel=0.02)
    assert ripple[2] < 0.05 * 1000.0                          # 5 Hz is below the band
