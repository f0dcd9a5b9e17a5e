"""`rps3 simulate` end to end, and the JointPID baseline it runs."""
import re

import numpy as np
import pytest

from rps3.cli import main
from rps3.config.pid import load_pid_config
from rps3.config.platform import load_platform_config
from rps3.config.simulate import load_demo_config
from rps3.control.pid import JointPID

CFG = load_platform_config()
NULL = CFG.valve.null_voltage


def _rms_by_axis(text):
    """{axis: RMS in mrad or mm} from the report."""
    return {axis: float(value) for axis, value in re.findall(r"(roll|pitch|heave)\s*: RMS\s+([\d.]+)", text)}


def test_pid_tracks_the_demo_far_better_than_open_loop(capsys):
    assert main(["simulate", "--controller", "pid", "--duration", "4", "--load", "50kg"]) == 0
    closed = capsys.readouterr()
    assert main(["simulate", "--controller", "open", "--duration", "4", "--load", "50kg"]) == 0
    opened = capsys.readouterr()
    pid, open_loop = _rms_by_axis(closed.out), _rms_by_axis(opened.out)
    assert set(pid) == {"roll", "pitch", "heave"}
    amplitude = np.abs(load_demo_config().amplitude) * 1e3       # mrad, mrad, mm
    for i, axis in enumerate(("roll", "pitch", "heave")):
        assert pid[axis] < 0.3 * amplitude[i]
        assert pid[axis] < 0.5 * open_loop[axis]
    for needle in ("pressures measured", "valve rail share", "real-time factor"):
        assert needle in closed.out
    assert "t =" in closed.err            # progress on stderr


def test_simulate_refuses_an_unknown_load_and_an_out_of_range_voltage(capsys):
    with pytest.raises(SystemExit, match="loads.heavy"):
        main(["simulate", "--load", "heavy", "--duration", "0.01"])
    with pytest.raises(SystemExit, match="voltage"):
        main(["simulate", "--controller", "open", "--voltage", "11", "--duration", "0.01"])


def test_pid_holds_null_at_zero_error_and_saturates_without_winding_up():
    cfg = load_pid_config()
    pid = JointPID(cfg, NULL).reset()
    u = pid.step(np.zeros(3), np.zeros(3), np.zeros(3), 1e-3)
    np.testing.assert_array_equal(u, np.full(3, NULL))
    big = np.array([0.3, -0.3, 0.0])
    for _ in range(3000):                                   # 3 s on the rails
        u = pid.step(np.zeros(3), big, np.zeros(3), 1e-3)
        assert np.all((u >= 0.0) & (u <= 10.0))
    assert u[0] == 10.0 and u[1] == 0.0
    assert np.all(np.abs(pid.integral) <= cfg.integral_limit)
    # the error reverses: without wind-up the output leaves the rail at once
    u = pid.step(np.zeros(3), -0.2 * big, np.zeros(3), 1e-3)
    assert u[0] < NULL < u[1]


def test_pid_refuses_a_null_outside_the_voltage_range():
    with pytest.raises(ValueError, match="nominal_null_voltage"):
        JointPID(load_pid_config(), 10.5)
